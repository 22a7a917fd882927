"""The figures of an RSS localization (an ``rss_posterior.RSSPosterior``), in the house style of ``plots``.

- :func:`plot_rss_map`: every unknown node's posterior mean and 90% ellipse, the anchors, the truth where
  known (and a line from it to the mean), the ML peer's positions;
- :func:`plot_rss_distance`: every reading against distance with the channel posterior's path-loss line, the
  90% band of its mean and the 90% predictive band of one reading;
- :func:`save_rss_figures`: both as PNG files (Agg canvases, nothing left open in pyplot).

Matplotlib is imported on first use only (``plots._plt`` keeps a notebook's backend).
"""

from __future__ import annotations

import os

import numpy as np
import scipy.stats

from ...figstyle import legend_right
from .plots import _plt

__all__ = ["plot_rss_map", "plot_rss_distance", "save_rss_figures"]

_CHI2_90 = float(scipy.stats.chi2.ppf(0.9, 2))
_DPI = 110


def _axes(ax, figsize):
    if ax is None:
        _, ax = _plt().subplots(figsize=figsize)
    return ax


def _known_truth(problem) -> np.ndarray | None:
    """(N, 2) truth with NaN rows for the nodes whose truth is not known; None when none is known."""
    if problem.truth is None:
        return None
    t = np.asarray(problem.truth, float)
    return t if np.isfinite(t).all(axis=1).any() else None


def _ellipse(mean, cov, **kw):
    """The 90% ellipse (chi-square, 2 dof) of N(mean, cov) as a matplotlib patch."""
    from matplotlib.patches import Ellipse  # deferred: matplotlib only when something is plotted

    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    w = np.clip(w, 0.0, None)
    angle = float(np.degrees(np.arctan2(v[1, 1], v[0, 1])))
    return Ellipse(tuple(mean), 2 * np.sqrt(_CHI2_90 * w[1]), 2 * np.sqrt(_CHI2_90 * w[0]), angle=angle, **kw)


def _map_title(post, truth) -> str:
    title = f"node positions from received power, {post.variant.name}"
    rmse = post.rmse(post.mean()) if truth is not None else None
    if rmse is None:
        return title
    cov = post.covered_90()
    cover = f", coverage_90 {float(np.mean(cov)):.2f}" if cov is not None and len(cov) else ""
    return f"{title}\nRMSE {rmse:.2f} m{cover}"


def plot_rss_map(post, ax=None):
    """The posterior mean of every unknown node with its 90% ellipse (chi-square 2 dof on the posterior
    covariance), the anchors (gold stars), the truth where known (black x, a thin line to the mean), the ML
    peer's positions (small grey crosses); the legend sits right of the axes.  Returns the axes."""
    ax = _axes(ax, (7.2, 5.2))
    p = post.problem
    unknown = np.asarray(p.unknown)
    anchors = np.asarray(p.anchors, bool)
    mean, cov = post.mean(), post.cov()
    truth = _known_truth(p)
    for i in unknown:
        ax.add_patch(
            _ellipse(
                mean[i],
                cov[i],
                facecolor="tab:blue",
                alpha=0.15,
                edgecolor="tab:blue",
                lw=0.8,
                label="90% ellipse",
            )
        )
    if truth is not None:
        known = unknown[np.isfinite(truth[unknown]).all(axis=1)]
        for i in known:
            ax.plot(
                *np.stack([truth[i], mean[i]]).T,
                color="0.4",
                lw=0.6,
                zorder=2,
                label="truth to mean",
            )
        ax.scatter(truth[known, 0], truth[known, 1], marker="x", s=30, color="k", lw=1.1, zorder=4, label="truth")
    ml = np.asarray(post.peers["ml"]["positions"], float)
    ax.scatter(ml[unknown, 0], ml[unknown, 1], marker="+", s=22, color="tab:red", lw=0.9, zorder=3, label="ML peer")
    ax.scatter(mean[unknown, 0], mean[unknown, 1], s=16, color="tab:blue", zorder=5, label="posterior mean")
    ap = np.asarray(p.anchor_positions, float)[anchors]
    ax.scatter(ap[:, 0], ap[:, 1], marker="*", s=140, color="gold", edgecolor="k", lw=0.7, zorder=6, label="anchor")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title(_map_title(post, truth), fontsize=9)
    legend_right(ax)
    return ax


def _distances(post) -> tuple[np.ndarray, str]:
    """Each reading's distance (M,), and what positions gave it: the truth where known (anchors included),
    else the posterior mean."""
    p = post.problem
    pos = np.array(post.mean(), float)
    truth = _known_truth(p)
    where = "posterior-mean positions"
    if truth is not None:
        known = np.isfinite(truth).all(axis=1)
        pos[known] = truth[known]
        where = "true positions" if known.all() else "true positions where known, else posterior mean"
    tx, rx = np.asarray(p.tx), np.asarray(p.rx)
    return np.linalg.norm(pos[tx] - pos[rx], axis=1), where


def _mixture_quantile(mu, scale, q, nu=None, iters=60):
    """The q-quantile of the mixture over draws s of mu[s] + scale[s] * e (e standard normal, or Student-t with
    nu[s] dof), for each column of mu (S, G); bisection on the mixture's CDF."""
    cdf = scipy.stats.norm.cdf if nu is None else (lambda z: scipy.stats.t.cdf(z, nu[:, None]))
    span = 10.0 * scale.max() if nu is None else 50.0 * scale.max()
    lo, hi = mu.min(0) - span, mu.max(0) + span
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        below = cdf((mid[None] - mu) / scale[:, None]).mean(0) < q
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def channel_bands(post, d_grid) -> dict:
    """On a grid of distances (G,): the median and 5-95% quantiles over draws of P0 - 10 n log10 d, and the 90%
    predictive band of one reading (the 5% and 95% quantiles of the posterior predictive: each draw's
    mean with its sigma, Gaussian, or Student-t with its nu under heavy tails)."""
    ch = post.channel_draws()
    p0, n, sigma = (np.asarray(ch[k], float).reshape(-1) for k in ("p0", "n", "sigma"))
    mu = p0[:, None] - 10.0 * n[:, None] * np.log10(np.asarray(d_grid, float))[None]
    nu = np.asarray(ch["nu"], float).reshape(-1) if "nu" in ch else None
    if nu is not None and not np.isfinite(nu).all():
        nu = None
    lo, med, hi = np.quantile(mu, [0.05, 0.5, 0.95], axis=0)
    pred_lo = _mixture_quantile(mu, sigma, 0.05, nu)
    pred_hi = _mixture_quantile(mu, sigma, 0.95, nu)
    return {"median": med, "mean_lo": lo, "mean_hi": hi, "pred_lo": pred_lo, "pred_hi": pred_hi}


def _metre_ticks(axis):
    """A log axis labelled in plain metres (1, 2, 5, 10 ...), not powers of ten."""
    from matplotlib.ticker import FuncFormatter  # deferred: matplotlib only when something is plotted

    def minor(v, _):
        lead = round(v / 10 ** np.floor(np.log10(v))) if v > 0 else 0
        return f"{v:g}" if lead in (2, 5) else ""

    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(FuncFormatter(minor))


def plot_rss_distance(post, ax=None):
    """Every reading's dB against distance (log axis, metres; true distances when the truth is known, the
    axis label says which), the channel posterior's median path-loss line, the 90% band of its mean and,
    lighter, the 90% predictive band of one reading; the legend right of the axes.  Returns the axes."""
    ax = _axes(ax, (7.6, 4.4))
    d, where = _distances(post)
    y = np.asarray(post.problem.rss_db, float)
    ok = d > 0
    lo_d, hi_d = np.min(d[ok]), np.max(d[ok])
    grid = np.geomspace(lo_d / 1.15, hi_d * 1.15, 80)
    b = channel_bands(post, grid)
    ax.fill_between(grid, b["pred_lo"], b["pred_hi"], color="tab:orange", alpha=0.15, lw=0, label="90% predictive band")
    ax.fill_between(
        grid, b["mean_lo"], b["mean_hi"], color="tab:orange", alpha=0.45, lw=0, label="90% band of the mean"
    )
    ax.plot(grid, b["median"], color="tab:red", lw=1.4, label="posterior median")
    ax.scatter(d[ok], y[ok], s=8, color="k", alpha=0.6, lw=0, zorder=3, label=f"readings ({int(ok.sum())})")
    ax.set_xscale("log")
    _metre_ticks(ax.xaxis)
    ax.set_xlabel(f"distance (m), {where}")
    ax.set_ylabel("received power (dB)")
    ch = post.channel_summary()
    ax.set_title(
        f"received power against distance, {post.variant.name}: path-loss exponent {ch['n']['mean']:.2f}, "
        f"noise sd {ch['sigma']['mean']:.2f} dB",
        fontsize=9,
    )
    legend_right(ax)
    return ax


def save_rss_figures(post, out_dir) -> list[str]:
    """``rss_map.png`` and ``rss_distance.png`` in ``out_dir`` (created if needed), dpi 110, drawn on Agg
    canvases outside pyplot (the session's backend is left alone, no figure stays open).  Returns the paths."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # deferred: matplotlib only when plotting
    from matplotlib.figure import Figure  # deferred: matplotlib only when plotting

    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, plot, size in (
        ("rss_map.png", plot_rss_map, (7.2, 5.2)),
        ("rss_distance.png", plot_rss_distance, (7.6, 4.4)),
    ):
        fig = Figure(figsize=size)
        FigureCanvasAgg(fig)
        plot(post, fig.add_subplot())
        path = os.path.join(os.fspath(out_dir), name)
        fig.savefig(path, dpi=_DPI, bbox_inches="tight")
        fig.clear()
        paths.append(path)
    return paths
