"""The graph panel of the topology figures (``TopologyResult.plot``, ``OrderingResult.plot``): sensors, the inferred
edges marked against the truth where it is known, and the truth's missed edges, each kind named in the legend."""

from __future__ import annotations

import networkx as nx
import numpy as np

__all__ = ["layout", "draw_topology", "EDGE_LABELS"]

EDGE_LABELS = {
    "inferred": "inferred edge",
    "right": "inferred edge, in the truth",
    "wrong": "inferred edge, not in the truth",
    "missed": "truth edge, not inferred",
}


def layout(g, positions, labels):
    """Node positions for a plot: ``positions`` (N, 2) by sensor index, or a circle when None."""
    if positions is None:
        return nx.circular_layout(g)
    return {lab: tuple(np.asarray(positions)[i]) for i, lab in enumerate(labels)}


def _labelled(artists, labels):
    """Set one label per drawn artist (networkx returns a list of arrows, or one collection without arrows)."""
    artists = artists if isinstance(artists, list) else [artists]
    for a, lab in zip(artists, labels):
        a.set_label(lab)


def draw_topology(ax, g, pos, wrong, missed, width=None, truth_known: bool = False):
    """Sensors grey, inferred edges blue, red dotted where ``wrong`` (one flag per ``g.edges``); ``missed`` true
    edges (label pairs) grey dashed; ``width``: per-edge widths (default 1).  Every mark is labelled (an edge
    "in the truth" / "not in the truth" when ``truth_known``); returns the legend's (handles, labels): line
    proxies in the marks' styles, one per kind drawn (arrows draw as boxes in a legend)."""
    from matplotlib.lines import Line2D  # deferred: matplotlib only when plotting

    nodes = nx.draw_networkx_nodes(g, pos, ax=ax, node_size=220, node_color="lightgray")
    nodes.set_label("sensor")
    nx.draw_networkx_labels(g, pos, ax=ax, font_size=7)
    kinds = [("wrong" if w else "right") if truth_known else "inferred" for w in wrong]
    if g.number_of_edges():
        drawn = nx.draw_networkx_edges(
            g,
            pos,
            ax=ax,
            edge_color=["tab:red" if w else "tab:blue" for w in wrong],
            style=["dotted" if w else "solid" for w in wrong],
            **({} if width is None else {"width": width}),
            connectionstyle="arc3,rad=0.12",
            arrows=True,
            arrowsize=8,
        )
        _labelled(drawn, [EDGE_LABELS[k] for k in kinds])
    if missed:
        drawn = nx.draw_networkx_edges(
            g,
            pos,
            edgelist=missed,
            ax=ax,
            edge_color="gray",
            style="dashed",
            connectionstyle="arc3,rad=0.12",
            arrows=True,
        )
        _labelled(drawn, [EDGE_LABELS["missed"]] * len(missed))
        kinds.append("missed")
    style = {
        "inferred": ("tab:blue", "-"),
        "right": ("tab:blue", "-"),
        "wrong": ("tab:red", ":"),
        "missed": ("gray", "--"),
    }
    handles = [Line2D([], [], ls="none", marker="o", ms=9, color="lightgray")]
    labels = ["sensor"]
    for k in dict.fromkeys(kinds):
        c, ls = style[k]
        handles.append(Line2D([], [], color=c, ls=ls, lw=1.5))
        labels.append(EDGE_LABELS[k])
    return handles, labels
