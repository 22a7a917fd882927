"""Moved to :mod:`sensorcal_jax.runs.store`; this forward keeps the imports and
``python -m experiments._store compare A/points.csv B/points.csv`` (now ``python -m sensorcal_jax.runs compare``)."""

import sys

from sensorcal_jax.runs.store import (
    TIMING,
    RunStore,
    clear_point_dir,
    compare_tables,
    flatten,
    iso_time,
    new_record,
    provenance,
    read_table,
    write_json_atomic,
)
from sensorcal_jax.runs.store import main as _main

__all__ = ["flatten", "write_json_atomic", "provenance", "RunStore", "read_table", "compare_tables", "TIMING"]
__all__ += ["new_record", "clear_point_dir", "iso_time", "main"]


def main(argv=None) -> int:
    return _main(argv, prog="python -m experiments._store")


if __name__ == "__main__":
    sys.exit(main())
