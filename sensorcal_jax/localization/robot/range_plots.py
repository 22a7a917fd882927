"""Figures of a range-only robot posterior: the path and the beacons over the truth; the ranges' residuals."""

from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np

from ...figstyle import legend_right, save_figure
from ...models import robot_range as rr
from .range_only import RangeRobotPosterior, align

__all__ = ["figure_map", "figure_residuals", "save_figures"]


def figure_map(post: RangeRobotPosterior, max_draws: int = 400):
    """The posterior mean path and beacon clouds, aligned to the truth (rotation + translation) where it exists."""
    import matplotlib.pyplot as plt  # deferred: pyplot picks a backend; only a figure needs it

    path = post.path_mean
    m = np.asarray(post.parts.m, float)
    m = m[np.linspace(0, len(m) - 1, min(max_draws, len(m))).astype(int)]
    move = lambda x: x
    truth = post.log.truth_poses
    if truth is not None:
        R, ce, ct = align(path[:, :2], np.asarray(truth, float)[:, :2])
        move = lambda x: (x - ce) @ R.T + ct
    fig, ax = plt.subplots(figsize=(7.5, 6))
    if truth is not None:
        ax.plot(truth[:, 0], truth[:, 1], color="0.6", lw=1.0, label="truth (robot path, GPS)")
    p = move(path[:, :2])
    ax.plot(p[:, 0], p[:, 1], color="C0", lw=0.8, label="posterior mean path")
    cloud = move(m.reshape(-1, 2)).reshape(m.shape)
    flat = cloud.reshape(-1, 2)
    ax.scatter(flat[:, 0], flat[:, 1], s=2, alpha=0.3, color="C1", label="beacon posterior draws")
    if post.log.truth_sensors is not None:
        tb = np.asarray(post.log.truth_sensors, float)
        ax.scatter(tb[:, 0], tb[:, 1], marker="*", s=120, color="k", label="truth (surveyed beacons)")
    for j, name in enumerate(post.log.sensor_ids):
        c = cloud[:, j].mean(0)
        ax.annotate(str(name), c, textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"path and beacons ({post.variant.name})")
    legend_right(ax)
    fig.tight_layout()
    return fig


def figure_residuals(post: RangeRobotPosterior):
    """Each range minus its posterior-mean prediction, over the log's time (s) or pose index."""
    import matplotlib.pyplot as plt  # deferred: pyplot picks a backend; only a figure needs it

    mean = jnp.asarray(post.flat.mean(0), jnp.float32)
    res = np.asarray(post.data.r - rr.predicted_ranges(mean, post.data, post.variant), float)
    step = np.asarray(post.log.step)
    times = post.log.pose_times
    t, xl = (
        (np.asarray(times)[step] - np.asarray(times)[0], "time since the start (s)")
        if times is not None
        else (
            step,
            "pose index (odometry rows)",
        )
    )
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j, name in enumerate(post.log.sensor_ids):
        k = np.asarray(post.log.sensor) == j
        ax.scatter(t[k], res[k], s=3, label=f"beacon {name}")
    ax.axhline(0.0, color="k", lw=0.6, label="zero residual")
    ax.set_xlabel(xl)
    ax.set_ylabel("range - predicted (m)")
    ax.set_title("range residuals at the posterior mean")
    legend_right(ax)
    fig.tight_layout()
    return fig


def save_figures(post: RangeRobotPosterior, out: str) -> list:
    import matplotlib.pyplot as plt  # deferred: pyplot picks a backend; only a figure needs it

    paths = []
    for name, fn in (("range_map.png", figure_map), ("range_residuals.png", figure_residuals)):
        fig = fn(post)
        p = os.path.join(out, name)
        save_figure(fig, p)
        plt.close(fig)
        paths.append(p)
    return paths
