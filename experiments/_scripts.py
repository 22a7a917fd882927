"""The command line of the experiments' plain scripts (the benches, report, plot and one-off drivers that are not
``sensorcal_jax.runs`` drivers)."""

import argparse


def script_parser(module: str, doc: str) -> argparse.ArgumentParser:
    """The parser of ``python -m experiments.MODULE``, its whole docstring as the help text."""
    return argparse.ArgumentParser(
        prog=f"python -m experiments.{module}",
        description=doc,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
