"""Figures of the exploration experiments (rows as in experiments/exploration.py's summary.json): each is saved
to ``path`` with a tight box and returned; every mark is in a legend outside the axes."""

from __future__ import annotations

import numpy as np

from ..figstyle import legend_below, legend_right, save_figure

__all__ = ["plot_sweep", "plot_dst_vs_beam", "plot_doubling", "plot_model_sizes", "plot_cover_time"]

RATIO = "edge to node ratio (edges per node)"


def _save(fig, path):
    """Lay ``fig`` out, save it with a tight box (legends outside the axes kept) and close it in pyplot."""
    fig.tight_layout()
    save_figure(fig, path, close=True)


def _finish_axes(ax, xlabel, ylabel, legend=True, **grid):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if legend:
        legend_right(ax, fontsize=8)
    ax.grid(alpha=0.3, **grid)


def _colours(labels):
    """One colour per strategy label, the same in every panel."""
    cyc = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    return {l: cyc[i % len(cyc)] for i, l in enumerate(dict.fromkeys(labels))}


def plot_sweep(rows, path, *, x: str, n: int, trials: int):
    """Figs. 5.7 / 5.9: fraction solved (Wilson 95% bars) along ``x`` ('edge_ratio' or 'n'), one panel per
    ``row["panel"]``, one line per strategy; one legend below the panels."""
    import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

    panels = sorted({r["panel"] for r in rows})
    col = _colours(r["strategy"] for r in rows)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4), squeeze=False)
    for ax, pi in zip(axes[0], panels):
        rr = [r for r in rows if r["panel"] == pi]
        for lab in dict.fromkeys(r["strategy"] for r in rr):
            s = [r for r in rr if r["strategy"] == lab]
            lo = [max(0.0, r["fraction"] - r["ci95"][0]) for r in s]
            hi = [max(0.0, r["ci95"][1] - r["fraction"]) for r in s]
            ax.errorbar(
                [r["x"] for r in s],
                [r["fraction"] for r in s],
                yerr=[lo, hi],
                marker="o",
                capsize=3,
                label=f"{lab} (95% interval)",
                color=col[lab],
            )
        if x == "n":
            ax.set_xscale("log")
        ax.set_ylim(-0.02, 1.02)
        xlabel = RATIO if x == "edge_ratio" else "hypotheses maintained N (hypotheses)"
        _finish_axes(ax, xlabel, "fraction of trials solved (0 to 1)", legend=False)
        sub = f"{rr[0]['n_nodes']} nodes" + ("" if x == "edge_ratio" else f", edge ratio {rr[0]['edge_ratio']}")
        extra = f", N = {n}" if x == "edge_ratio" else ""
        ax.set_title(f"{chr(ord('a') + pi)}) {sub}{extra}, {trials} trials", fontsize=10)
    fig.tight_layout()
    legend_below(fig)
    _save(fig, path)
    return fig


def plot_dst_vs_beam(rows, path):
    """Table 5.1: trials solved by DST and by the weighted search at DST's memory; DST's memory."""
    import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.6))
    x = [r["edge_ratio"] for r in rows]
    a1.plot(x, [r["dst_solved"] for r in rows], "o-", label="DST (gamma=1.05, C=2)")
    a1.plot(x, [r["beam_solved"] for r in rows], "s-", label="weighted search, same memory")
    _finish_axes(a1, RATIO, f"trials solved, of {rows[0]['trials']} (trials)")
    a1.set_title("trials solved at equal memory", fontsize=10)
    a2.semilogy(x, [r["dst_memory_mean"] for r in rows], "o-", label="mean over trials")
    a2.semilogy(x, [r["dst_memory_median"] for r in rows], "s--", label="median over trials")
    _finish_axes(a2, RATIO, "DST memory, most models at a level (models)")
    a2.set_title("memory DST needed", fontsize=10)
    _save(fig, path)
    return fig


def plot_doubling(rows, labels, path):
    """Table 5.3: mean effort N x |O| over the trials solved by every strategy."""
    import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

    fig, ax = plt.subplots(figsize=(6.6, 3.8))
    x = [r["edge_ratio"] for r in rows]
    col = _colours(labels)
    for l in labels:
        ax.semilogy(x, [r[l]["mean_effort_common"] for r in rows], "o-", label=l, color=col[l])
    _finish_axes(ax, RATIO, "mean effort N x |O|, trials solved by all (hypothesis-steps)")
    ax.set_title("search effort, doubling N until solved", fontsize=10)
    _save(fig, path)
    return fig


def plot_model_sizes(recs, labels, n_nodes, path):
    """Fig. 5.11: histogram of model sizes in the un-pruned tree, one panel per strategy (``None`` skipped)."""
    import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

    recs = [(r, l) for r, l in zip(recs, labels) if r is not None]
    fig, axes = plt.subplots(1, len(recs), figsize=(4 * len(recs), 3.3), squeeze=False)
    for ax, (r, l) in zip(axes[0], recs):
        sz = np.array(r["sizes"])
        ax.hist(sz, bins=np.arange(sz.min() - 0.5, sz.max() + 1.5), color="tab:blue", label="hypotheses of each size")
        ax.set_title(f"{l}: coverage {r['node_coverage']} of {n_nodes} nodes", fontsize=9)
        ax.set_xlabel("model size (vertices)")
        ax.set_ylabel("hypotheses (count)")
    fig.tight_layout()
    legend_below(fig)
    _save(fig, path)
    return fig


def plot_cover_time(rows, path):
    """Fig. 5.12: mean steps to edge coverage against the number of nodes, per strategy."""
    import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    col = _colours(r["strategy"] for r in rows)
    for lab in col:
        s = [r for r in rows if r["strategy"] == lab and r["mean"] is not None]
        ax.semilogy([r["n_nodes"] for r in s], [r["mean"] for r in s], "o-", label=lab, color=col[lab])
    _finish_axes(ax, "world size (nodes)", "mean steps to edge coverage (steps)", which="both")
    ax.set_title("time until every edge has been seen", fontsize=10)
    _save(fig, path)
    return fig
