"""docs/architecture.md's example of a new move runs as written and samples its target.

The block is executed from the page itself, so the page cannot drift from the contract it shows.
Target N(1, 1) in each of 6 coordinates, 500 chains x 40 draws, each draw 5 independence steps after the
last. With acceptance a per step a draw repeats the previous one with probability <= (1 - a)^5 = rho, so
the draws' integrated autocorrelation is <= tau = (1 + rho) / (1 - rho) and the pooled mean of a
coordinate has Monte Carlo sd <= sqrt(tau / 20000); the test allows 5 of those sd (false alarm < 1e-5
per coordinate), and for the variance 5 sd of a sample variance, sqrt(2 tau / 20000).
"""

from __future__ import annotations

import pathlib
import re

import numpy as np

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "architecture.md"


def test_the_new_move_example_runs_and_samples_its_target():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) == 1, f"{DOC}: expected one python example, found {len(blocks)}"
    ns: dict = {}
    exec(compile(blocks[0], str(DOC), "exec"), ns)
    draws = np.asarray(ns["draws"])
    assert draws.shape == (40, 3, 2, 500)
    acc, prop = (np.asarray(x).sum() for x in ns["res"].stats)
    a = acc / prop
    assert 0.0 < a < 1.0  # the move both accepts and rejects
    rho = (1.0 - a) ** 5
    tau = (1.0 + rho) / (1.0 - rho)
    n = draws.shape[0] * draws.shape[3]
    mean, var = draws.mean(axis=(0, 3)), draws.var(axis=(0, 3))
    assert np.all(np.abs(mean - 1.0) < 5 * np.sqrt(tau / n)), (mean, a)
    assert np.all(np.abs(var - 1.0) < 5 * np.sqrt(2 * tau / n)), (var, a)
