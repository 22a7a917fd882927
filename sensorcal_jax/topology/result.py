"""TopologyResult: what ``infer_topology`` returns to a notebook user.

``save(dir)`` writes ``topology.json`` (``record()``: the graph for readers outside
Python) and ``result.npz`` (everything ``load(dir)`` needs to rebuild the result).
Every edge in ``topology.json`` carries its support (``support.edge_support``: the mean
number of direct transitions per stored sample and the share of the last E-step's
samples that have the edge), in ``edge_support`` beside ``edges`` and as full matrices
``edge_transitions`` / ``edge_posterior_probability``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from ..figstyle import legend_below, save_figure, unique_handles
from ..models.ownership import OwnershipParams, numpy_delay_logpdf
from .drawing import draw_topology, layout
from .metrics import THRESHOLD, max_edge_rhat, topology_metrics
from .support import edge_support

RECORD_FILE = "topology.json"
ARRAYS_FILE = "result.npz"
_ARRAY_FIELDS = ("samples", "times", "sensor", "positions", "edge_rhat")

__all__ = ["TopologyResult", "SOURCE_SINK"]

SOURCE_SINK = "source/sink"


@dataclass
class TopologyResult:
    """Level-One output: theta (float64 NumPy), the last E-step's samples, the EM history.

    ``theta.A`` is (M+1, M+1) with the source/sink node last; ``labels`` names the
    M sensors; ``samples`` (K, n, C) are the last E-step's ownership vectors;
    ``history`` has one dict per EM iteration; ``edge_rhat`` (M+1, M+1) is the last
    E-step's R-hat of the edge probabilities across chains (``metrics.edge_rhat``;
    None with one chain); ``summary()["max_edge_rhat"]`` is its largest value over the
    inferred edges.
    """

    theta: OwnershipParams
    labels: tuple
    n_agents: int
    family: str
    K: int
    n_chains: int
    history: list
    converged: bool
    wall_time_s: float
    samples: np.ndarray
    times: np.ndarray
    sensor: np.ndarray
    settings: dict = field(default_factory=dict)
    positions: np.ndarray | None = None
    edge_rhat: np.ndarray | None = None

    def __repr__(self) -> str:
        n_edges = int(self.adjacency().sum())
        return (
            f"TopologyResult({self.n_sensors} sensors, {len(self.times)} observations, N = {self.n_agents}, "
            f"ln SSL = {self.ln_ssl:g}, {n_edges} edges, {self.n_iterations} EM iterations, "
            f"{'converged' if self.converged else 'not converged'}, samples {tuple(np.shape(self.samples))})"
        )

    # -- accessors ---------------------------------------------------------------------------
    @property
    def n_sensors(self) -> int:
        return len(self.labels)

    @property
    def n_iterations(self) -> int:
        return len(self.history)

    @property
    def ln_ssl(self) -> float:
        return float(self.theta.ln_ssl)

    @property
    def r_data(self) -> float:
        """Share of the sensor-to-sensor transitions of the last samples explained directly (not via SS)."""
        return float(self.history[-1]["r_data"]) if self.history else float("nan")

    def transition_matrix(self, sensors_only: bool = True) -> np.ndarray:
        A = np.asarray(self.theta.A)
        return A[: self.n_sensors, : self.n_sensors] if sensors_only else A

    def adjacency(self, threshold: float = THRESHOLD) -> np.ndarray:
        """The inferred directed graph: a'_ij > threshold (sensors only)."""
        return self.transition_matrix() > threshold

    @property
    def graph(self):
        return self.to_networkx()

    def to_networkx(self, threshold: float = THRESHOLD, include_source_sink: bool = True):
        """networkx DiGraph of the edges with probability > threshold.

        Edge attributes: ``probability``; sensor-to-sensor edges also ``delay_mean``, ``delay_sd``.
        Nodes are the sensor labels (attribute ``index``) and, if included, ``SOURCE_SINK``.
        """
        A = np.asarray(self.theta.A)
        mu, sd = np.asarray(self.theta.mu), np.asarray(self.theta.sd)
        m = self.n_sensors
        g = nx.DiGraph(n_agents=self.n_agents, ln_ssl=self.ln_ssl, threshold=threshold, family=self.family)
        for i, lab in enumerate(self.labels):
            attrs = {"index": i, "kind": "sensor"}
            if self.positions is not None:
                attrs["pos"] = tuple(map(float, self.positions[i]))
            g.add_node(lab, **attrs)
        names = list(self.labels) + [SOURCE_SINK]
        if include_source_sink:
            g.add_node(SOURCE_SINK, index=m, kind="source_sink")
        for i in range(m + 1):
            for j in range(m + 1):
                if A[i, j] <= threshold or (not include_source_sink and (i == m or j == m)):
                    continue
                attrs = {"probability": float(A[i, j])}
                if i < m and j < m:
                    attrs.update(delay_mean=float(mu[i, j]), delay_sd=float(sd[i, j]))
                g.add_edge(names[i], names[j], **attrs)
        return g

    def metrics(self, true_graph, threshold: float = THRESHOLD) -> dict:
        """Hamming error per edge, Err_A, delay error against a ``TrafficGraph`` (sensor i = vertex i)."""
        if true_graph.n_nodes != self.n_sensors:
            raise ValueError(f"true_graph has {true_graph.n_nodes} vertices, the result {self.n_sensors} sensors")
        return topology_metrics(true_graph, self.theta.A, self.theta.mu, threshold)

    def summary(self) -> dict:
        last = self.history[-1] if self.history else {}
        adj = self.adjacency()
        return {
            "n_observations": int(len(self.times)),
            "n_sensors": self.n_sensors,
            "n_agents": self.n_agents,
            "ln_ssl": self.ln_ssl,
            "family": self.family,
            "K": self.K,
            "n_chains": self.n_chains,
            "n_iterations": self.n_iterations,
            "converged": bool(self.converged),
            "final_change": last.get("change"),
            "r_data": self.r_data,
            "n_edges_inferred": int(adj.sum()),
            "edges": [(self.labels[i], self.labels[j]) for i, j in zip(*np.nonzero(adj))],
            "mean_sample_loglik": last.get("mean_sample_loglik"),
            "acceptance_rate": last.get("acceptance_rate"),
            "max_edge_rhat": max_edge_rhat(self.edge_rhat, self.theta.A),
            "total_sweeps": int(sum(h["n_burnin"] + self.K for h in self.history)),
            "wall_time_s": float(self.wall_time_s),
        }

    # -- saving ----------------------------------------------------------------------------
    def record(self, true_graph=None, level_two=None) -> dict:
        """The ``topology.json`` content: sensors, the transition matrix (source/sink last), delays, the
        edges above ``THRESHOLD``, run facts; with a ``Level2Result`` its grid and Q_simp; with a true
        ``TrafficGraph`` the metrics against it and its edges."""
        m = self.n_sensors
        A = np.asarray(self.theta.A, np.float64)
        adj = A[:m, :m] > THRESHOLD
        s = self.summary()
        sup = edge_support(self, THRESHOLD)
        tr, pp = sup["transitions"], sup["posterior_probability"]
        rec = {
            "sensors": list(self.labels),
            "source_sink": "last row/column of transition_matrix",
            "transition_matrix": A.tolist(),
            "delay_mean": np.asarray(self.theta.mu, np.float64).tolist(),
            "delay_sd": np.asarray(self.theta.sd, np.float64).tolist(),
            "threshold": THRESHOLD,
            "edges": [[self.labels[i], self.labels[j]] for i, j in zip(*np.nonzero(adj))],
            "edge_support": [
                {
                    "from": self.labels[i],
                    "to": self.labels[j],
                    "probability": float(A[i, j]),
                    "transitions": None if tr is None else float(tr[i, j]),
                    "posterior_probability": None if pp is None else float(pp[i, j]),
                }
                for i, j in zip(*np.nonzero(adj))
            ],
            "edge_support_reading": (
                "transitions: mean direct i -> j transitions per sample of the last E-step; "
                "posterior_probability: share of its samples whose own transition matrix has "
                f"a_ij > {THRESHOLD}"
            ),
            "edge_support_samples": sup["n_samples"],
            "edge_transitions": None if tr is None else tr.tolist(),
            "edge_posterior_probability": None if pp is None else pp.tolist(),
            "n_agents": int(self.n_agents),
            "ln_ssl": float(self.ln_ssl),
            "data_ratio": float(self.r_data),
            "n_observations": int(len(self.times)),
            "n_iterations": int(self.n_iterations),
            "total_sweeps": s["total_sweeps"],
            "converged": bool(self.converged),
            "max_edge_rhat": s["max_edge_rhat"],
            "runtime_s": float(self.wall_time_s),
        }
        if level_two is not None:
            s = level_two.summary()
            rec["q_simp"] = float(level_two.q_simp[level_two.best_index])
            rec["level_two"] = {
                "n_agents_grid": s["n_agents_grid"],
                "ln_ssl_grid": s["ln_ssl_grid"],
                "q_simp": s["q_simp"],
                "r_data": np.asarray(level_two.r_data).tolist(),
                "best_n_agents": s["best_n_agents"],
                "best_ln_ssl": s["best_ln_ssl"],
                "runtime_s": s["wall_time_s"],
            }
            rec["runtime_s"] = float(level_two.wall_time_s)
        if true_graph is not None:
            met = self.metrics(true_graph, THRESHOLD)
            rec.update(
                {
                    k: met[k]
                    for k in (
                        "hamming_per_edge",
                        "hamming_edges",
                        "n_true_edges",
                        "err_a",
                        "delay_mse",
                        "delay_missing_edges",
                    )
                }
            )
            rec["true_edges"] = [[self.labels[int(i)], self.labels[int(j)]] for i, j in true_graph.edges]
        return rec

    def save(self, path, record: dict | None = None) -> str:
        """Write ``topology.json`` (``record``, default ``self.record()``) and ``result.npz`` into the
        directory ``path`` (created if missing); returns ``path``.  ``TopologyResult.load(path)`` reads it back."""
        os.makedirs(path, exist_ok=True)
        with open(os.path.join(path, RECORD_FILE), "w") as f:
            json.dump(self.record() if record is None else record, f, indent=1, default=_json_default)
        meta = {
            "labels": list(self.labels),
            "n_agents": int(self.n_agents),
            "family": self.family,
            "K": int(self.K),
            "n_chains": int(self.n_chains),
            "converged": bool(self.converged),
            "wall_time_s": float(self.wall_time_s),
            "settings": self.settings,
            "history": [{k: v for k, v in h.items() if k != "A"} for h in self.history],
        }
        arrays = {name: np.asarray(getattr(self, name)) for name in _ARRAY_FIELDS if getattr(self, name) is not None}
        arrays.update({f"theta_{k}": np.asarray(v, np.float64) for k, v in self.theta._asdict().items()})
        arrays["history_A"] = np.asarray([h["A"] for h in self.history], np.float64)
        np.savez_compressed(
            os.path.join(path, ARRAYS_FILE), meta=np.asarray(json.dumps(meta, default=_json_default)), **arrays
        )
        return path

    @classmethod
    def load(cls, path) -> TopologyResult:
        """The result ``save(path)`` wrote (ValueError when ``path`` holds none)."""
        f = os.path.join(path, ARRAYS_FILE)
        if not os.path.isfile(f):
            raise ValueError(f"path: {f} does not exist (not a TopologyResult.save directory)")
        with np.load(f, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in z.files if k != "meta"}
        theta = OwnershipParams(*(arrays.pop(f"theta_{k}") for k in OwnershipParams._fields))
        history_A = arrays.pop("history_A")
        history = [dict(h, A=a) for h, a in zip(meta.pop("history"), history_A)]
        return cls(
            theta=theta,
            labels=tuple(meta.pop("labels")),
            history=history,
            **{k: arrays.get(k) for k in _ARRAY_FIELDS},
            **meta,
        )

    # -- plotting ---------------------------------------------------------------------------
    def plot(self, path=None, positions=None, threshold: float = THRESHOLD, true_graph=None):
        """Two panels: the inferred graph (edge width ~ probability; dotted red = not in ``true_graph``,
        grey dashed = missed true edges) and the sample log likelihood per EM iteration (Fig. 3.11 style:
        burn-in sweeps, then the K kept samples); one legend below naming every mark."""
        import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

        fig, (ax_g, ax_l) = plt.subplots(1, 2, figsize=(11, 4.6))
        g = self.to_networkx(threshold, include_source_sink=False)
        pos = layout(g, positions if positions is not None else self.positions, self.labels)
        true_adj = None if true_graph is None else true_graph.transition_matrix() > threshold
        wrong, widths = [], []
        for u, v, d in g.edges(data=True):
            i, j = g.nodes[u]["index"], g.nodes[v]["index"]
            wrong.append(true_adj is not None and not true_adj[i, j])
            widths.append(0.5 + 3.0 * d["probability"])
        missed = None
        if true_adj is not None:
            adj = self.adjacency(threshold)
            missed = [(self.labels[i], self.labels[j]) for i, j in zip(*np.nonzero(true_adj & ~adj))]
        handles, labels = draw_topology(ax_g, g, pos, wrong, missed, width=widths, truth_known=true_adj is not None)
        ax_g.set_title(
            f"inferred topology: edges of probability > {threshold}, N = {self.n_agents} agents, "
            f"ln SSL = {self.ln_ssl:g}",
            fontsize=9,
        )
        ax_g.set_axis_off()
        x0 = 0
        for h in self.history:
            burn = np.asarray(h["burnin_loglik"])
            kept = np.asarray(h["sample_loglik"])
            nb = len(burn)
            ax_l.plot(np.arange(x0, x0 + nb), burn, color="0.6", lw=1, label="burn-in sweep (discarded)")
            ax_l.plot(
                np.arange(x0 + nb, x0 + nb + len(kept)),
                kept,
                color="tab:blue",
                lw=1,
                label=f"kept sample (K = {self.K})",
            )
            x0 += nb + len(kept)
        ax_l.set_xlabel("sweep, the EM iterations in turn (sweeps)")
        ax_l.set_ylabel("log p(L, O | theta), chain mean (nats)")
        ax_l.set_title("log likelihood of the sampled agent paths", fontsize=9)
        fig.tight_layout()
        h2, l2 = unique_handles([ax_l])
        legend_below(fig, handles=handles + h2, labels=labels + l2, ncol=3)
        if path is not None:
            save_figure(fig, path, dpi=120)
        return fig

    def edge_delays(self, sample: int = -1, chain: int = 0) -> dict:
        """{(i, j): observed delays} of the sensor-to-sensor transitions in one sampled ownership vector.

        Every pair of consecutive observations of one agent is a transition i -> j after dt; those the model
        explains through the source/sink (density below SSL under the fitted theta) are left out, as the
        M-step leaves them out of the delay fits.
        """
        own = np.asarray(self.samples)[sample, :, chain]
        t, s = np.asarray(self.times, float), np.asarray(self.sensor, int)
        mu, sd = np.asarray(self.theta.mu, float), np.asarray(self.theta.sd, float)
        ln_ssl = float(np.asarray(self.theta.ln_ssl))
        out: dict = {}
        for a in np.unique(own):
            idx = np.flatnonzero(own == a)  # time order: observations are sorted by time
            for u, v in zip(idx[:-1], idx[1:]):
                i, j, dt = int(s[u]), int(s[v]), float(t[v] - t[u])
                if numpy_delay_logpdf(dt, mu[i, j], sd[i, j], self.family) >= ln_ssl:
                    out.setdefault((i, j), []).append(dt)
        return {k: np.asarray(v) for k, v in out.items()}

    def plot_delays(self, path=None, threshold: float = THRESHOLD, max_edges: int = 12, sample: int = -1):
        """Delay histograms of the strongest inferred edges with their fitted densities (cf. thesis Fig. 3.28).

        The histogram is of the delays the final sampled ownership assigns to each edge (the data of the last
        M-step, without the source/sink transitions); the curve is the fitted delay density.
        """
        import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

        m = self.n_sensors
        A = np.asarray(self.theta.A, float)[:m, :m]
        mu, sd = np.asarray(self.theta.mu, float), np.asarray(self.theta.sd, float)
        edges = [(int(i), int(j)) for i, j in zip(*np.nonzero(A > threshold))]
        edges.sort(key=lambda e: -A[e])
        edges = edges[: int(max_edges)]
        delays = self.edge_delays(sample=sample)
        cols = min(4, max(1, len(edges)))
        rows = max(1, -(-len(edges) // cols))
        fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.4 * rows + 0.4), squeeze=False)
        for ax, (i, j) in zip(axes.flat, edges):
            d = delays.get((i, j), np.zeros(0))
            hi = max(mu[i, j] + 4 * sd[i, j], d.max() if d.size else 0.0)
            if d.size:
                ax.hist(d, bins=20, range=(0, hi), density=True, color="0.7", label="delays of the last sample")
            x = np.linspace(0, hi, 200)
            y = np.exp([numpy_delay_logpdf(v, mu[i, j], sd[i, j], self.family) for v in x])
            ax.plot(x, y, color="tab:red", lw=1.5, label=f"fitted {self.family} density")
            ax.set_title(
                f"{self.labels[i]} -> {self.labels[j]}: probability {A[i, j]:.2f}, {d.size} delays", fontsize=8
            )
            ax.set_xlabel("delay (s)", fontsize=7)
            ax.set_ylabel("density (1/s)", fontsize=7)
            ax.tick_params(labelsize=7)
        for ax in list(axes.flat)[len(edges) :]:
            ax.axis("off")
        fig.suptitle(f"time between sensors along the {len(edges)} most probable edges", fontsize=9)
        fig.tight_layout()
        legend_below(fig)
        if path is not None:
            save_figure(fig, path)
        return fig


def _json_default(o):
    """NumPy scalars and arrays as JSON numbers and lists."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")
