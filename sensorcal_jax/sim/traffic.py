"""Agent traffic through a graph of sensors (thesis Ch.3 §4.1).

Agents random-walk on a directed graph, choosing the next edge uniformly among
the out-edges of the vertex they arrive at; each arrival at a vertex is an
observation ``(time, vertex)`` with no agent identity.  Transit times are normal
with the edge's mean and ``sd = sqrt(mean)``, negative draws rejected.  Noise:

- *white*: a fraction of the correct observations is removed and replaced by as
  many spurious ones (uniform time over the observed span, uniform sensor);
- *systematic*: a fraction of the transitions gets an extra delay
  ``U(0, factor * mean)`` with ``factor = 20`` (the thesis: "from 0 to 20 times the
  average normal delay time"; we read "average" as the edge's own mean delay).

Everything is seeded through a NumPy ``Generator``.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

__all__ = ["TrafficGraph", "Traffic", "graph_from_undirected", "simulate_traffic"]


@dataclass(frozen=True)
class TrafficGraph:
    """Directed edges ``edges[k] = (i, j)`` with mean transit time ``mean_delay[k]``."""

    n_nodes: int
    edges: np.ndarray  # (m, 2) int
    mean_delay: np.ndarray  # (m,)

    def __post_init__(self):
        e = np.asarray(self.edges)
        if e.ndim != 2 or e.shape[1] != 2:
            raise ValueError(f"edges must have shape (m, 2), got {e.shape}")
        if e.size and (e.min() < 0 or e.max() >= self.n_nodes):
            raise ValueError(f"edges reference vertices outside 0..{self.n_nodes - 1}")
        if np.any(e[:, 0] == e[:, 1]):
            raise ValueError("edges contain a self-loop")
        if len({(int(a), int(b)) for a, b in e}) != len(e):
            raise ValueError("edges contain a duplicate directed edge")
        md = np.asarray(self.mean_delay, dtype=float)
        if md.shape != (e.shape[0],):
            raise ValueError(f"mean_delay must have shape ({e.shape[0]},), got {md.shape}")
        if not np.all(np.isfinite(md)) or np.any(md <= 0):
            raise ValueError("mean_delay must be finite and > 0")
        outdeg = np.bincount(e[:, 0], minlength=self.n_nodes)
        if np.any(outdeg == 0):
            raise ValueError(
                f"vertices {np.flatnonzero(outdeg == 0)[:5].tolist()} have no out-edge (agents would stop)"
            )

    @property
    def n_edges(self) -> int:
        return int(self.edges.shape[0])

    def transition_matrix(self) -> np.ndarray:
        """True A (n x n): uniform choice among out-edges."""
        a = np.zeros((self.n_nodes, self.n_nodes))
        outdeg = np.bincount(self.edges[:, 0], minlength=self.n_nodes)
        a[self.edges[:, 0], self.edges[:, 1]] = 1.0 / outdeg[self.edges[:, 0]]
        return a

    def delay_matrix(self) -> np.ndarray:
        d = np.full((self.n_nodes, self.n_nodes), np.nan)
        d[self.edges[:, 0], self.edges[:, 1]] = self.mean_delay
        return d


def graph_from_undirected(positions, edges, speed: float = 1.0) -> TrafficGraph:
    """Both directions of every undirected edge, mean transit time = length / speed."""
    pos = np.asarray(positions, dtype=float)
    e = np.asarray(edges, dtype=int).reshape(-1, 2)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2), got {pos.shape}")
    if not speed > 0:
        raise ValueError("speed must be > 0")
    d = np.concatenate([e, e[:, ::-1]])
    length = np.linalg.norm(pos[d[:, 0]] - pos[d[:, 1]], axis=1)
    return TrafficGraph(pos.shape[0], d, length / speed)


@dataclass(frozen=True)
class Traffic:
    times: np.ndarray  # (n,) sorted
    sensor: np.ndarray  # (n,) vertex index
    agent: np.ndarray  # (n,) true owner, -1 for a spurious observation
    delayed: np.ndarray  # (n,) True if the transition INTO this observation got systematic noise
    graph: TrafficGraph
    n_agents: int


def _truncated_normal(rng, mean, sd):
    while True:
        x = rng.normal(mean, sd)
        if x >= 0:
            return x


def simulate_traffic(
    graph: TrafficGraph,
    n_agents: int,
    n_observations: int,
    rng=None,
    white_noise: float = 0.0,
    systematic_noise: float = 0.0,
    systematic_factor: float = 20.0,
    start_spread: float | None = None,
) -> Traffic:
    """The first ``n_observations`` observations (in time) of ``n_agents`` random walkers.

    Agents start at uniformly random vertices at times ``U(0, start_spread)``
    (default: the mean edge delay).
    """
    rng = np.random.default_rng(rng)
    if int(n_agents) < 1:
        raise ValueError(f"n_agents must be >= 1, got {n_agents}")
    if int(n_observations) < 1:
        raise ValueError(f"n_observations must be >= 1, got {n_observations}")
    for name, v in (("white_noise", white_noise), ("systematic_noise", systematic_noise)):
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {v}")
    n_agents, n_obs = int(n_agents), int(n_observations)
    order = np.argsort(graph.edges[:, 0], kind="stable")
    starts = np.searchsorted(graph.edges[order, 0], np.arange(graph.n_nodes + 1))
    spread = float(np.mean(graph.mean_delay)) if start_spread is None else float(start_spread)
    heap = []
    for a in range(n_agents):
        heapq.heappush(heap, (rng.uniform(0, spread), a, int(rng.integers(graph.n_nodes)), False))
    times = np.empty(n_obs)
    sensor = np.empty(n_obs, dtype=np.int32)
    agent = np.empty(n_obs, dtype=np.int32)
    delayed = np.zeros(n_obs, dtype=bool)
    for k in range(n_obs):
        t, a, v, was_delayed = heapq.heappop(heap)
        times[k], sensor[k], agent[k], delayed[k] = t, v, a, was_delayed
        lo, hi = starts[v], starts[v + 1]
        e = order[lo + int(rng.integers(hi - lo))]
        mu = graph.mean_delay[e]
        dt = _truncated_normal(rng, mu, np.sqrt(mu))
        extra = systematic_noise > 0 and rng.random() < systematic_noise
        if extra:
            dt += rng.uniform(0, systematic_factor * mu)
        heapq.heappush(heap, (t + dt, a, int(graph.edges[e, 1]), bool(extra)))
    if white_noise > 0:
        n_bad = int(round(white_noise * n_obs))
        idx = rng.choice(n_obs, size=n_bad, replace=False)
        times[idx] = rng.uniform(times[0], times[-1], size=n_bad)
        sensor[idx] = rng.integers(graph.n_nodes, size=n_bad)
        agent[idx] = -1
        delayed[idx] = False
        o = np.argsort(times, kind="stable")
        times, sensor, agent, delayed = times[o], sensor[o], agent[o], delayed[o]
    return Traffic(times, sensor, agent, delayed, graph, n_agents)
