"""OrderingResult: what ``order_topology`` returns (Ch.4), shaped like ``TopologyResult`` for notebooks.

``summary()``, ``plot()``, ``graph`` (networkx DiGraph), ``record(true_graph)`` (the
``topology.json`` content), ``hamming(true_graph)``, and ``initial_A()``: a Ch.3
transition matrix with the source/sink last, the warm start of ``infer_topology``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from ...figstyle import legend_below, save_figure, unique_handles
from ..drawing import draw_topology, layout
from ..result import _json_default

__all__ = ["OrderingResult", "true_adjacency", "hamming_edges"]


def true_adjacency(true_graph, n_sensors: int) -> np.ndarray:
    """(V, V) bool adjacency of a ``TrafficGraph`` (vertex i = sensor i), or of a (V, V) array (nonzero = edge)."""
    if hasattr(true_graph, "edges") and hasattr(true_graph, "n_nodes"):
        if true_graph.n_nodes != n_sensors:
            raise ValueError(f"true_graph has {true_graph.n_nodes} vertices, the result {n_sensors} sensors")
        adj = np.zeros((n_sensors, n_sensors), bool)
        e = np.asarray(true_graph.edges, int)
        adj[e[:, 0], e[:, 1]] = True
        return adj
    adj = np.asarray(true_graph) != 0
    if adj.shape != (n_sensors, n_sensors):
        raise ValueError(f"true adjacency must have shape ({n_sensors}, {n_sensors}), got {adj.shape}")
    return adj


def hamming_edges(adj_true, adj_est) -> int:
    """Number of ordered sensor pairs (the diagonal included) on which two directed graphs differ."""
    return int(np.sum(np.asarray(adj_true, bool) != np.asarray(adj_est, bool)))


@dataclass
class OrderingResult:
    labels: tuple
    n_agents: int  # the N used (chosen by the search when ``searched``)
    method: str
    adjacency: np.ndarray  # (V, V) bool
    tally: np.ndarray  # (V, V) int: lists holding each edge
    greedy_order: np.ndarray | None  # edge ids i * V + j in the order the greedy took them
    greedy_gains: np.ndarray | None
    threshold: float | None
    n_observations: int
    n_windows: int
    n_empty: int
    n_lists: int
    self_loops: bool
    searched: bool
    search_stopped: bool | None
    curve: list  # [{n_agents, n_edges, seconds}] of every N tried
    wall_time_s: float
    settings: dict = field(default_factory=dict)
    positions: np.ndarray | None = None
    nico: object | None = None  # NicoFit for method "nico"
    cover: dict | None = None  # method "min_cover": optimal, greedy_size, size, status, time_s (cover.min_cover)

    @property
    def n_sensors(self) -> int:
        return len(self.labels)

    @property
    def n_edges(self) -> int:
        return int(np.sum(self.adjacency))

    @property
    def edges(self) -> list:
        return [(self.labels[i], self.labels[j]) for i, j in zip(*np.nonzero(self.adjacency))]

    @property
    def graph(self):
        return self.to_networkx()

    def to_networkx(self):
        """DiGraph of the inferred edges; nodes are the labels (attribute ``index``, ``pos`` when known),
        edges carry ``tally`` (and ``order``, the greedy pick number, for the greedy)."""
        g = nx.DiGraph(n_agents=self.n_agents, method=self.method)
        for i, lab in enumerate(self.labels):
            attrs = {"index": i}
            if self.positions is not None:
                attrs["pos"] = tuple(map(float, self.positions[i]))
            g.add_node(lab, **attrs)
        rank = {}
        if self.greedy_order is not None:
            rank = {int(e): k for k, e in enumerate(self.greedy_order)}
        V = self.n_sensors
        for i, j in zip(*np.nonzero(self.adjacency)):
            attrs = {"tally": int(self.tally[i, j])}
            if (i * V + j) in rank:
                attrs["order"] = rank[i * V + j]
            g.add_edge(self.labels[i], self.labels[j], **attrs)
        return g

    def hamming(self, true_graph) -> int:
        return hamming_edges(true_adjacency(true_graph, self.n_sensors), self.adjacency)

    def initial_A(self, edge_mass: float = 0.8, ss_mass: float | None = None) -> np.ndarray:
        """(V+1, V+1) transition matrix for the Ch.3 MCEM (source/sink last): each sensor row puts
        ``edge_mass`` uniformly on its inferred out-edges, ``ss_mass`` (default 1 / (V + 1), the uniform
        start's) on the source/sink and the rest uniformly on the other sensors (so EM can still find an
        edge the ordering missed); a row without inferred edges stays uniform.  The source/sink row is
        uniform over the sensors, as in ``ownership.initial_params``."""
        V = self.n_sensors
        ss = 1.0 / (V + 1) if ss_mass is None else float(ss_mass)
        if not (0 < edge_mass < 1 and 0 < ss < 1 and edge_mass + ss < 1):
            raise ValueError(f"edge_mass and ss_mass must be in (0, 1) with a sum < 1, got {edge_mass}, {ss}")
        A = np.zeros((V + 1, V + 1))
        for i in range(V):
            out = self.adjacency[i]
            k = int(out.sum())
            if k == 0 or k == V:
                A[i] = 1.0 / (V + 1)
                continue
            A[i, :V] = np.where(out, edge_mass / k, (1.0 - edge_mass - ss) / (V - k))
            A[i, V] = ss
        A[V, :V] = 1.0 / V
        return A

    def summary(self) -> dict:
        return {
            "n_observations": self.n_observations,
            "n_sensors": self.n_sensors,
            "n_agents": self.n_agents,
            "method": self.method,
            "searched": self.searched,
            "search_stopped": self.search_stopped,
            "n_edges": self.n_edges,
            "edges": self.edges,
            "n_windows": self.n_windows,
            "n_distinct_lists": self.n_lists,
            "n_empty_windows": self.n_empty,
            "threshold": self.threshold,
            "self_loops": self.self_loops,
            "n_curve": [(c["n_agents"], c["n_edges"]) for c in self.curve],
            "wall_time_s": float(self.wall_time_s),
            **({"cover": dict(self.cover)} if self.cover is not None else {}),
        }

    def record(self, true_graph=None) -> dict:
        """The ``topology.json`` content; with a true graph (``TrafficGraph``) also ``hamming``."""
        V = self.n_sensors
        rec = {
            "sensors": list(self.labels),
            "edges": [[a, b] for a, b in self.edges],
            "tally": {
                f"{self.labels[i]}->{self.labels[j]}": int(self.tally[i, j])
                for i, j in zip(*np.nonzero(self.adjacency))
            },
            "tally_matrix": self.tally.tolist(),
            "method": self.method,
            "n_agents": int(self.n_agents),
            "n_agents_searched": bool(self.searched),
            "search_stopped": self.search_stopped,
            "n_curve": self.curve,
            "threshold": self.threshold,
            "self_loops": self.self_loops,
            "n_observations": self.n_observations,
            "n_windows": self.n_windows,
            "n_empty_windows": self.n_empty,
            "runtime_s": float(self.wall_time_s),
        }
        if self.cover is not None:
            rec["cover"] = dict(self.cover)
        if self.greedy_order is not None:
            rec["greedy_order"] = [[self.labels[int(e) // V], self.labels[int(e) % V]] for e in self.greedy_order]
            rec["greedy_gains"] = [int(g) for g in self.greedy_gains]
        if true_graph is not None:
            ta = true_adjacency(true_graph, V)
            rec["hamming"] = hamming_edges(ta, self.adjacency)
            rec["n_true_edges"] = int(ta.sum())
            rec["missed_edges"] = int(np.sum(ta & ~self.adjacency))
            rec["extra_edges"] = int(np.sum(~ta & self.adjacency))
            rec["true_edges"] = [[self.labels[i], self.labels[j]] for i, j in zip(*np.nonzero(ta))]
        return rec

    def save(self, path, record: dict | None = None) -> str:
        os.makedirs(path, exist_ok=True)
        with open(os.path.join(path, "topology.json"), "w") as f:
            json.dump(self.record() if record is None else record, f, indent=1, default=_json_default)
        return path

    def plot(self, path=None, positions=None, true_graph=None):
        """Two panels: the inferred graph (red dotted: not in ``true_graph``; grey dashed: missed true
        edges) and the N curve (number of edges against the assumed number of agents); one legend below."""
        import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

        fig, (ax_g, ax_c) = plt.subplots(1, 2, figsize=(11, 4.6))
        g = self.to_networkx()
        pos = layout(g, positions if positions is not None else self.positions, self.labels)
        ta = None if true_graph is None else true_adjacency(true_graph, self.n_sensors)
        wrong = [ta is not None and not ta[g.nodes[u]["index"], g.nodes[v]["index"]] for u, v in g.edges]
        missed = None
        if ta is not None:
            missed = [(self.labels[i], self.labels[j]) for i, j in zip(*np.nonzero(ta & ~self.adjacency))]
        handles, labels = draw_topology(ax_g, g, pos, wrong, missed, truth_known=ta is not None)
        title = f"inferred topology, {self.method} method: {self.n_edges} edges, N = {self.n_agents} agents"
        if ta is not None:
            title += f", {hamming_edges(ta, self.adjacency)} edges wrong"
        ax_g.set_title(title, fontsize=9)
        ax_g.set_axis_off()
        ns = [c["n_agents"] for c in self.curve]
        ax_c.plot(ns, [c["n_edges"] for c in self.curve], "o-", label="edges inferred with N agents assumed")
        ax_c.axvline(self.n_agents, color="tab:red", ls="--", lw=1, label=f"N used = {self.n_agents}")
        if ta is not None:
            ax_c.axhline(int(ta.sum()), color="0.5", ls=":", lw=1, label="truth: edges of the true graph")
        ax_c.set_xlabel("assumed number of agents N (agents)")
        ax_c.set_ylabel("edges in the inferred graph (edges)")
        ax_c.set_title("graph size against the assumed number of agents", fontsize=9)
        fig.tight_layout()
        h2, l2 = unique_handles([ax_c])
        legend_below(fig, handles=handles + h2, labels=labels + l2, ncol=3)
        if path is not None:
            save_figure(fig, path, dpi=120)
        return fig
