"""What every figure the project draws must show a reader (issue 29): checked on a rendered (Agg) figure.

- each axes has an x and a y label with a unit in parentheses ("x (m)", "delay (s)", "graphs (count)"),
  unless the caller lists it as a colour bar or a graph drawing (no coordinates: its axis is off);
- every artist that carries data (``ax.collections``, ``ax.lines``, ``ax.patches``; an errorbar's or a
  histogram's pieces through their container) has a label, and that label is a text of a legend of the figure;
- no legend covers a data point of any axes of the figure (points in display coordinates after a draw);
- a drawn truth says "truth" in the legend; no title uses thesis jargon.
"""

from __future__ import annotations

import re

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import Collection, PathCollection
from matplotlib.lines import Line2D

UNIT = re.compile(r"\(.+\)")
JARGON = ("LocNodes", "NonLocNodes")


def legend_texts(fig) -> list[str]:
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
    return [t.get_text() for leg in legends for t in leg.get_texts()]


def _ok(label) -> bool:
    return bool(label) and not label.startswith("_")


def _container_labels(ax) -> dict:
    """{id(artist): label} for the pieces of a labelled container (an errorbar's lines; a histogram's bars,
    whose first bar carries the label)."""
    out = {}
    for c in ax.containers:
        children = c.get_children()
        lab = next((x for x in [c.get_label(), *(ch.get_label() for ch in children)] if _ok(x)), None)
        if lab:
            out.update({id(ch): lab for ch in children})
    return out


def _has_data(artist) -> bool:
    if isinstance(artist, Line2D):
        return len(artist.get_xydata()) > 0
    if isinstance(artist, PathCollection):  # scatter: one marker at each offset
        return len(artist.get_offsets()) > 0
    if isinstance(artist, Collection):  # fill_between, errorbar bars: data paths
        return any(len(p.vertices) for p in artist.get_paths())
    return True  # a patch is its own data


def data_artists(ax) -> list:
    return [a for a in (*ax.collections, *ax.lines, *ax.patches) if a.get_visible() and _has_data(a)]


def _points(artist) -> np.ndarray:
    """The artist's data points in display coordinates."""
    if isinstance(artist, Line2D):
        return artist.get_transform().transform(artist.get_xydata())
    if isinstance(artist, PathCollection):
        return artist.get_offset_transform().transform(artist.get_offsets())
    if isinstance(artist, Collection):
        paths = [p.vertices for p in artist.get_paths() if len(p.vertices)]
        return artist.get_transform().transform(np.vstack(paths)) if paths else np.zeros((0, 2))
    return artist.get_transform().transform(artist.get_path().vertices)


def check_figure(fig, exempt: dict | None = None, truth: bool | None = None) -> list[str]:
    """Assert the rules above on ``fig``; ``exempt``: {axes index: "colorbar" or "graph"} (a colour bar is
    skipped, a graph drawing needs no axis labels); ``truth``: True (a truth is drawn: "truth" must be in the
    legend), False (none may be), None (not checked).  Returns the legend texts."""
    exempt = exempt or {}
    if not hasattr(fig.canvas, "get_renderer"):  # closed in pyplot after saving: draw it on a fresh Agg canvas
        FigureCanvasAgg(fig)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = legend_texts(fig)
    for i, ax in enumerate(fig.axes):
        kind = exempt.get(i)
        if kind == "colorbar":
            continue
        where = f"axes {i} ({ax.get_title()!r})"
        if kind != "graph":
            for name, label in (("x", ax.get_xlabel()), ("y", ax.get_ylabel())):
                assert label.strip(), f"{where}: no {name} label"
                assert UNIT.search(label), f"{where}: the {name} label {label!r} gives no unit in parentheses"
        inherited = _container_labels(ax)
        for a in data_artists(ax):
            lab = a.get_label()
            lab = lab if _ok(lab) else inherited.get(id(a))
            assert lab, f"{where}: a {type(a).__name__} with data has no label"
            assert lab in texts, f"{where}: {lab!r} ({type(a).__name__}) is not in a legend {texts}"
    for j, ax in enumerate(fig.axes):
        if exempt.get(j) == "colorbar":
            continue
        inside_axes = ax.get_window_extent(renderer)
        pts = [_points(a) for a in data_artists(ax)]
        pts = np.vstack(pts) if pts else np.zeros((0, 2))
        pts = pts[np.isfinite(pts).all(axis=1)]
        pts = pts[[inside_axes.contains(*p) for p in pts]] if len(pts) else pts  # clipped points are not shown
        legends = [a.get_legend() for a in fig.axes if a.get_legend() is not None] + list(fig.legends)
        for leg in legends:
            box = leg.get_window_extent(renderer)
            covered = [p for p in pts if box.x0 < p[0] < box.x1 and box.y0 < p[1] < box.y1]
            assert not covered, f"a legend {box} covers {len(covered)} data points of axes {j}"
    titles = [ax.get_title() for ax in fig.axes] + ([fig._suptitle.get_text()] if fig._suptitle else [])
    for t in titles:
        assert not any(w in t for w in JARGON), f"title {t!r} uses thesis jargon"
    if truth is not None:
        assert any("truth" in t for t in texts) == truth, f"truth drawn: {truth}, legend: {texts}"
    return texts
