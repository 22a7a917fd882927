"""``python -m sensorcal_jax.runs compare A/points.csv B/points.csv`` (two sweep tables equal but for their timing
columns?) | ``python -m sensorcal_jax.runs docs [FILE] [--write | --check]`` (docs/configs.md's generated tables)."""

from __future__ import annotations

import sys

from .settings import docs_main
from .store import main as compare_main


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: python -m sensorcal_jax.runs {{compare,docs}} ...\n\n{__doc__}")
        return 0 if argv else 2
    if argv[0] == "docs":
        return docs_main(argv[1:])

    return compare_main(argv)


if __name__ == "__main__":
    sys.exit(main())
