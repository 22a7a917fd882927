"""Ch.4 solver wall time: the greedy set cover (and the threshold tally and NICO beside it) on 10^6 ordered
detections from 20 nodes, N = 4 (issue 12's target: the greedy under 10 s on 2 cores).

    python -m experiments.bench_ordering [--out DIR] [--set bench.n_observations=100000 ...]

The ordering driver's bench mode on ``configs/ordering/bench.yaml`` (any of the drivers' options pass through);
writes ``DIR/summary.json`` (default ``runs/bench``) with each method's best-of-repeats wall time and the check.
"""

from __future__ import annotations

import os
import sys

from experiments import ordering

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "ordering", "bench.yaml")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    return ordering.main([CONFIG] + argv)


if __name__ == "__main__":
    sys.exit(main())
