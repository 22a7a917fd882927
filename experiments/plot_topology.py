"""Thesis-style figures from ``experiments.topology`` run directories (their ``summary.json``).

    python -m experiments.plot_topology fig3_8 RUN_12n_4a RUN_12n_10a RUN_20n_4a RUN_20n_10a --out docs/fig3_8.png
    python -m experiments.plot_topology fig3_14 RUN_12n_10a RUN_20n_10a --out docs/fig3_14.png

fig3_8: one histogram of the Hamming error per directed edge per run (Fig. 3.8);
fig3_14: ours against the Ellis et al. baseline on the same trials (Fig. 3.14; the runs must have
``baselines: [ellis, ...]``).
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

from experiments._scripts import script_parser
from sensorcal_jax.figstyle import legend_below, save_figure


def _load(run_dir):
    path = os.path.join(run_dir, "summary.json")
    try:
        with open(path) as f:
            s = json.load(f)
    except FileNotFoundError:
        raise SystemExit(f"error: {path} does not exist (not an experiments.topology output directory)") from None
    rows = [r for r in s["per_trial"] if "hamming_per_edge" in r]
    if not rows:
        raise SystemExit(f"error: {path} has no trial scored against a true graph")
    return s, rows


def _title(s):
    return s.get("config_name") or "run"


def _panels(runs, out, size, draw):
    """One histogram panel per run directory, side by side: ``draw(ax, run_dir, summary, rows)`` fills each;
    one legend below; saved at ``out`` and returned."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(runs)
    fig, axes = plt.subplots(1, n, figsize=(size[0] * n, size[1]), squeeze=False)
    for ax, d in zip(axes[0], runs):
        s, rows = _load(d)
        draw(ax, d, s, rows)
        ax.set_xlabel("Hamming error per edge (wrong edges / true edges)")
        ax.set_ylabel("graphs (count)")
    fig.tight_layout()
    legend_below(fig)
    save_figure(fig, out, dpi=110, close=True)
    return fig


def fig3_8(runs, out):
    def draw(ax, d, s, rows):
        h = np.array([r["hamming_per_edge"] for r in rows])
        bins = np.arange(0, max(0.2, h.max()) + 0.0125, 0.0125)
        ax.hist(h, bins=bins, color="tab:blue", label="graphs inferred (MCEM)")
        ax.set_title(f"{_title(s)}\n{np.mean(h == 0) * 100:.0f}% perfect, worst {h.max():.3f}", fontsize=9)

    return _panels(runs, out, (3.2, 3.0), draw)


def fig3_14(runs, out):
    def draw(ax, d, s, rows):
        if not all("ellis" in r.get("baselines", {}) for r in rows):
            raise SystemExit(f"error: {d}: the run has no Ellis baseline (baselines: [ellis])")
        ours = np.array([r["hamming_per_edge"] for r in rows])
        ell = np.array([r["baselines"]["ellis"]["hamming_per_edge"] for r in rows])
        bins = np.linspace(0, max(ell.max(), ours.max()) + 1e-9, 30)
        ax.hist(ell, bins=bins, alpha=0.6, label="Ellis et al. baseline", color="tab:red")
        ax.hist(ours, bins=bins, alpha=0.8, label="MCEM (ours)", color="tab:blue")
        ax.set_title(
            f"{_title(s)}: {len(rows)} graphs\nmean error: Ellis {ell.mean():.3f}, ours {ours.mean():.4f}", fontsize=9
        )

    return _panels(runs, out, (4.2, 3.2), draw)


def main(argv=None):
    ap = script_parser("plot_topology", __doc__)
    ap.add_argument("figure", choices=["fig3_8", "fig3_14"])
    ap.add_argument("runs", nargs="+", help="experiments.topology output directories")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    (fig3_8 if a.figure == "fig3_8" else fig3_14)(a.runs, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
