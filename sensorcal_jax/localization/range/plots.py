"""Matplotlib figures for every result type (imported lazily; uses the Agg backend when headless)."""

from __future__ import annotations

import os

import numpy as np

from ...figstyle import DRAWS_LABEL, legend_below, legend_right, save_figure
from .metrics import per_sensor_error

__all__ = ["plot_range_posterior", "plot_fig6_1_stages", "plot_error_curves", "plot_fig6_3"]


def _plt():
    """pyplot, switched to Agg only when the backend is a GUI one that needs an X display and there is none (a
    notebook's inline backend, file backends and macOS's own are kept)."""
    import matplotlib  # deferred: the backend is chosen here, before pyplot loads

    if _needs_display(matplotlib.get_backend()) and not _has_display():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

    return plt


def _needs_display(backend: str) -> bool:
    """An X11 GUI backend (GTK, Qt, Tk, wx); not Agg / PDF / SVG, a notebook's inline or nbAgg, WebAgg, macOS."""
    return backend.lower().startswith(("gtk", "qt", "tk", "wx"))


def _has_display():
    return bool(os.environ.get("DISPLAY"))


def _scatter_particles(ax, particles, fixed, truth):
    """Each free node's draws in its own colour (one legend entry for all of them), the truth of the free nodes
    (x) and the beacons (*), axes in metres."""
    n = particles.shape[1]
    cmap = _plt().get_cmap("tab20")
    for i in range(n):
        if fixed[i]:
            continue
        ax.scatter(
            particles[:, i, 0],
            particles[:, i, 1],
            s=3 if len(particles) > 200 else 8,
            alpha=0.35 if len(particles) > 200 else 0.7,
            color=cmap(i % 20),
            lw=0,
            label=DRAWS_LABEL,
        )
    if truth is not None:
        free = ~fixed
        ax.scatter(truth[free, 0], truth[free, 1], marker="x", s=30, color="k", lw=1, label="truth (sensor position)")
        ax.scatter(
            truth[fixed, 0],
            truth[fixed, 1],
            marker="*",
            s=140,
            color="gold",
            edgecolor="k",
            lw=0.7,
            label="beacon (known position)",
            zorder=5,
        )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")


def plot_range_posterior(post, ax=None, show_truth=True, title=None):
    """Fig. 6.1(d)-style: particle clouds per sensor, true positions (x) and beacons (*); the legend right of
    the axes."""
    plt = _plt()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.8, 5.0))
    truth = post.truth if show_truth else None
    _scatter_particles(ax, post.flat_samples, post.fixed, truth)
    n = post.samples.shape[0]
    ax.set_title(title or f"sensor positions: {n} particles ({post.settings.algorithm} algorithm)")
    legend_right(ax)
    return ax


def plot_fig6_1_stages(post, path=None):
    """Fig. 6.1: beacon-only estimate, two intermediate stages, and the final posterior; one legend below."""
    plt = _plt()
    hist = post.stage_history
    n_nodes = post.fixed.shape[0]
    if len(hist) < 2:
        fig, ax = plt.subplots(figsize=(6.8, 5))
        plot_range_posterior(post, ax)
        fig.tight_layout()
    else:
        picks = [0, len(hist) // 3, 2 * len(hist) // 3]
        fig, axes = plt.subplots(1, 4, figsize=(18, 4.8))
        for ax, k, lab in zip(axes, picks, "abc"):
            h = hist[k]
            _scatter_particles(ax, h["positions"], post.fixed, post.truth)
            ax.set_title(f"({lab}) stage {k}: ranges of {h['n_active']} of {n_nodes} nodes used")
        plot_range_posterior(post, axes[3], title="(d) final: all ranges used")
        axes[3].get_legend().remove()
        fig.tight_layout()
        legend_below(fig)
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig


def plot_error_curves(curves: dict, path=None, ylabel="mean sensor error, Eq. 6.3 (m)"):
    """Fig. 6.2: error vs proposals. curves: label -> (proposals, mean, sd); the legend right of the axes."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (x, m, sd) in curves.items():
        ax.errorbar(x, m, yerr=sd, capsize=2, label=f"{label} (mean +- 1 sd)", marker="o", ms=3)
    ax.set_xlabel("Markov chain proposals per particle (proposals)")
    ax.set_ylabel(ylabel)
    ax.set_yscale("log")
    ax.set_title("sensor error against the work done, per algorithm")
    legend_right(ax)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig


def plot_fig6_3(posts, path=None):
    """Fig. 6.3: (a) final vs beacon-only error per network, (b) histogram of final sensor
    errors over all networks, (c) worst sensor per network, beacon-only vs final; one legend below."""
    plt = _plt()
    init, fin, worst_f, worst_i, all_e = [], [], [], [], []
    for p in posts:
        e = per_sensor_error(p.flat_samples, p.truth)[~p.fixed]
        fin.append(e.mean())
        worst_f.append(e.max())
        all_e.append(e)
        ie = p.initial_errors()
        init.append(ie[~p.fixed].mean() if ie is not None else np.nan)
        worst_i.append(ie[~p.fixed].max() if ie is not None else np.nan)
    init = np.array(init, float)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    ax = axes[0]
    ax.scatter(init, fin, s=12, label="network: final against beacon-only error")
    lim = np.nanmax(init) * 1.05 if np.any(np.isfinite(init)) else 1
    ax.plot([0, lim], [0, lim], "k:", lw=0.8, label="equal errors (no improvement)")
    ax.set_xlabel("beacon-only mean error (m)")
    ax.set_ylabel("final mean error (m)")
    ax.set_title(f"(a) {len(posts)} networks, ratio {np.mean(fin) / np.nanmean(init):.2f}")
    axes[1].hist(np.concatenate(all_e), bins=40, color="tab:green", label="sensors: final error")
    axes[1].set_xlabel("final sensor error (m)")
    axes[1].set_ylabel("sensors (count)")
    axes[1].set_title(f"(b) {sum(len(e) for e in all_e)} sensors, mean {np.mean(np.concatenate(all_e)):.2f} m")
    bins = np.linspace(0, max(np.nanmax(worst_i), np.max(worst_f)) * 1.02, 30)
    axes[2].hist(worst_i, bins=bins, alpha=0.6, color="tab:orange", label="worst sensor, beacon data only")
    axes[2].hist(worst_f, bins=bins, alpha=0.6, color="tab:purple", label="worst sensor, final")
    axes[2].axvline(5.0, color="k", ls=":", lw=0.8, label="5 m bound")
    axes[2].set_xlabel("error of the worst sensor per network (m)")
    axes[2].set_ylabel("networks (count)")
    axes[2].set_title(f"(c) worst < 5 m in {np.mean(np.array(worst_f) < 5) * 100:.0f}% of networks")
    fig.tight_layout()
    legend_below(fig)
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig
