"""Baseline topology estimators to compare Level One against (thesis Ch.2 §1.4, Ch.3 §4.2.2).

Both return an (M, M) sensor-only transition matrix in the order of
``TopologyResult`` (sensor i = ``labels[i]``; neither has a source/sink node),
so ``metrics.topology_metrics`` / ``hamming_error_per_edge`` score them as they
score ``TopologyResult.theta.A`` (``sensor_block`` accepts M x M).

1. ``ellis_topology`` -- the threshold-based delay-histogram method of Ellis,
   Makris & Black (2003) [thesis ref. 37], as the thesis describes it (Ch.2 §1.4,
   thesis.md lines 170-172): "all entrance appearances occurring within a time
   window from the exit event are collected in a discrete-time buffer; i.e. a
   histogram of delay times is constructed ... The detection of a peak in this
   temporal distribution of travel times between the pair suggests that a ...
   topological link exists ... a threshold-based heuristic ... setting a threshold
   based on a weighted sum of the mean and standard deviation of the transition
   time probability distribution function."  Implemented for sensors (a sensor is
   both the "exit" and the "entrance" zone):

       h_ij[b] = #{(k, l): k < l, s_k = i, s_l = j, t_l - t_k in bin b of [0, window]}
       T_ij    = mean_b h_ij[b] + weight * std_b h_ij[b]        (population std)
       link i -> j  iff  max_b h_ij[b] > T_ij

   For uncorrelated (uniform) arrivals h_ij is flat at its mean, so the mean is
   the "level expected from uncorrelated arrivals" and the std sets how far a
   bin must stand above it.  Parameters the thesis does not give (our choices,
   all overridable): ``window`` (default 4 M (t_n - t_1) / n: four times the mean
   time between two detections at one sensor), ``bin_width`` (default window / 50),
   ``weight`` (default 3.0), self pairs i -> i excluded (``self_loops=False``,
   the simulator has none).  The defaults were picked on simulated traffic (4 random
   8-node planar graphs, 32 directed edges each, 3000 observations; window in
   {1, 2, 4} x M span / n, {50, 100, 200} bins, weight in {3, 4, 5}): they gave
   the fewest Hamming errors, 18 / 128 edges with 1 agent, 24 / 128 with 3.
   Short windows do worse: the true peak then dominates the histogram and
   inflates its std, so the threshold rises above the peak.  The method gives links, not probabilities: the
   returned ``A`` spreads each row uniformly over its detected links (the
   simulator's own model: uniform choice among out-edges); ``peak_excess``
   (the counts above the mean in the supra-threshold bins) is kept beside it;
   ``mu`` is the excess-weighted mean delay of those bins.

2. ``mpz_transition_matrix`` -- the anonymous-Markov-chain estimator of Martin,
   Pryer & Zanetti (arXiv 2501.17532, 2025) for k indistinguishable walkers whose
   merged observation sequence s_1..s_n is observed.  With N(u, v) = #{t: s_t = u,
   s_{t+1} = v}, N(u) = sum_v N(u, v) (u as the first element of a pair) and
   Pi(v) = #{t: s_t = v} / n (empirical stationary distribution):

       P(u, v) = k N(u, v) / N(u) - (k - 1) Pi(v)

   NOTE the factor k on the first term: the brief we were given wrote
   N(u,v)/N(u) - (k-1) Pi(v), whose rows sum to 2 - k (negative for k > 2).  The
   form above is what the merged-sequence model gives -- the next observation is
   the same walker's next step with probability 1/k, else another walker's
   position, stationary and independent:  E[N(u,v)/N(u)] = P(u,v)/k + (1 - 1/k) Pi(v)
   -- its rows sum to 1, and it equals the brief's for k = 1.  Negatives are
   clipped to 0 and rows renormalised (``clip=True``; the unclipped estimate is
   ``raw``); a row with no pair, or one clipped to all zeros, stays zero.
   Applied to the time-ordered observation sequence (the simulator's
   interleaving is by timing, not uniformly random, so there the estimator is an
   approximation).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from .em import as_events
from .metrics import THRESHOLD, topology_metrics

__all__ = ["delay_histograms", "ellis_topology", "EllisResult", "mpz_transition_matrix", "MPZResult"]


def _positive(name, v):
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    return float(v)


def delay_histograms(times, sensor, n_sensors: int, window: float, bin_width: float):
    """(H (M, M, B) int64, bin_edges (B+1,)): delays from every observation to every later one within ``window``.

    "Later" is later in the time-sorted sequence (so ties, delay 0, count once, in
    sequence order); bin b is [b w, (b+1) w), the last bin closed at ``window``.
    """
    t = np.asarray(times, np.float64)
    s = np.asarray(sensor, np.int64)
    window, bin_width = _positive("window", window), _positive("bin_width", bin_width)
    nb = max(1, int(math.ceil(window / bin_width - 1e-12)))
    m = int(n_sensors)
    H = np.zeros(m * m * nb, np.int64)
    n = t.shape[0]
    for o in range(1, n):
        d = t[o:] - t[:-o]
        ok = d <= window
        if not ok.any():
            break  # times are sorted: larger offsets only give longer delays
        k = np.flatnonzero(ok)
        b = np.minimum((d[k] / bin_width).astype(np.int64), nb - 1)
        H += np.bincount((s[k] * m + s[k + o]) * nb + b, minlength=m * m * nb)
    return H.reshape(m, m, nb), np.minimum(np.arange(nb + 1) * bin_width, window)


class _MatrixEstimate:
    """What both baselines offer: ``A`` (M, M) in the result's sensor order, scored like Level One."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.n_sensors} sensors, {int(self.adjacency().sum())} edges)"

    @property
    def n_sensors(self) -> int:
        return len(self.labels)

    def transition_matrix(self) -> np.ndarray:
        return self.A

    def adjacency(self, threshold: float = THRESHOLD) -> np.ndarray:
        return self.A > threshold

    def metrics(self, true_graph, threshold: float = THRESHOLD) -> dict:
        """Hamming per edge, Err_A and delay error against the true graph (as for Level One)."""
        if true_graph.n_nodes != self.n_sensors:
            raise ValueError(f"true_graph has {true_graph.n_nodes} vertices, the result {self.n_sensors} sensors")
        return topology_metrics(true_graph, self.A, self._delay_means(), threshold)


@dataclass(repr=False)  # _MatrixEstimate's one-line repr
class EllisResult(_MatrixEstimate):
    """Ellis et al. delay-histogram topology: ``A`` (M, M), ``links`` (M, M) bool, the histograms."""

    labels: tuple
    A: np.ndarray
    links: np.ndarray
    mu: np.ndarray
    peak_excess: np.ndarray
    threshold: np.ndarray
    histograms: np.ndarray
    bin_edges: np.ndarray
    settings: dict = field(default_factory=dict)

    def _delay_means(self) -> np.ndarray:
        return self.mu


def ellis_topology(
    events,
    window: float | None = None,
    bin_width: float | None = None,
    weight: float = 3.0,
    *,
    self_loops: bool = False,
    labels=None,
) -> EllisResult:
    """Threshold-based delay-histogram topology (Ellis, Makris & Black 2003); see the module docstring."""
    ev = as_events(events, labels)
    n, m = len(ev), ev.n_sensors
    if m < 2:
        raise ValueError(f"events: only {m} distinct sensor(s); topology inference needs at least 2")
    span = float(ev.times[-1] - ev.times[0])
    if not span > 0:
        raise ValueError("events: all events have the same time; delays cannot be estimated")
    window = 4.0 * m * span / n if window is None else _positive("window", window)
    bin_width = window / 50.0 if bin_width is None else _positive("bin_width", bin_width)
    if bin_width > window:
        raise ValueError(f"bin_width ({bin_width}) must not exceed window ({window})")
    if (
        isinstance(weight, (bool, np.bool_))
        or not isinstance(weight, numbers.Real)
        or not math.isfinite(weight)
        or weight < 0
    ):
        raise ValueError(f"weight must be a finite number >= 0, got {weight!r}")
    H, edges = delay_histograms(ev.times, ev.sensor, m, window, bin_width)
    Hf = H.astype(np.float64)
    mean = Hf.mean(-1)
    thr = mean + float(weight) * Hf.std(-1)
    above = Hf > thr[..., None]
    links = above.any(-1)
    if not self_loops:
        links[np.arange(m), np.arange(m)] = False
    excess = np.where(above, Hf - mean[..., None], 0.0)
    peak = np.where(links, excess.sum(-1), 0.0)
    centres = 0.5 * (edges[:-1] + edges[1:])
    with np.errstate(invalid="ignore", divide="ignore"):
        mu = np.where(links, (excess * centres).sum(-1) / excess.sum(-1), np.nan)
    deg = links.sum(1, keepdims=True)
    A = np.where(links, 1.0 / np.maximum(deg, 1), 0.0)
    return EllisResult(
        labels=tuple(ev.labels),
        A=A,
        links=links,
        mu=mu,
        peak_excess=peak,
        threshold=thr,
        histograms=H,
        bin_edges=edges,
        settings=dict(
            window=float(window),
            bin_width=float(bin_width),
            weight=float(weight),
            self_loops=bool(self_loops),
            n_observations=int(n),
        ),
    )


@dataclass(repr=False)
class MPZResult(_MatrixEstimate):
    """Anonymous-Markov-chain estimate: ``A`` (M, M, clipped + renormalised), ``raw`` (unclipped), the counts."""

    labels: tuple
    k: int
    A: np.ndarray
    raw: np.ndarray
    pair_counts: np.ndarray
    first_counts: np.ndarray
    pi: np.ndarray

    def _delay_means(self) -> np.ndarray:
        return np.full_like(self.A, np.nan)  # the estimator has no delays: delay_mse is nan


def mpz_transition_matrix(events, k: int, *, clip: bool = True, labels=None) -> MPZResult:
    """P(u, v) = k N(u, v) / N(u) - (k - 1) Pi(v) from the time-ordered sequence (see the module docstring).

    ``events``: anything ``as_events`` takes, or a plain 1-d integer state sequence.
    """
    if isinstance(k, (bool, np.bool_)) or not isinstance(k, (numbers.Integral, np.integer)) or k < 1:
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    if isinstance(events, np.ndarray) and events.ndim == 1 and np.issubdtype(events.dtype, np.integer):
        if events.size and events.min() < 0:
            raise ValueError("state sequence: states must be >= 0")
        seq = events.astype(np.int64)
        m = int(seq.max()) + 1 if seq.size else 0
        lab = tuple(str(i) for i in range(m)) if labels is None else tuple(str(x) for x in labels)
        if len(lab) < m:
            raise ValueError(f"labels: {len(lab)} given for {m} states")
        m = len(lab)
    else:
        ev = as_events(events, labels)
        seq, lab, m = np.asarray(ev.sensor, np.int64), tuple(ev.labels), ev.n_sensors
    n = seq.shape[0]
    if n < 2:
        raise ValueError(f"need at least 2 observations, got {n}")
    if m < 1:
        raise ValueError("no states")
    Nuv = np.bincount(seq[:-1] * m + seq[1:], minlength=m * m).reshape(m, m).astype(np.float64)
    Nu = Nuv.sum(1)
    pi = np.bincount(seq, minlength=m).astype(np.float64) / n
    with np.errstate(invalid="ignore", divide="ignore"):
        raw = np.where(Nu[:, None] > 0, k * Nuv / np.where(Nu > 0, Nu, 1.0)[:, None] - (k - 1) * pi[None, :], 0.0)
    if clip:
        A = np.maximum(raw, 0.0)
        rs = A.sum(1, keepdims=True)
        A = np.where(rs > 0, A / np.where(rs > 0, rs, 1.0), 0.0)
    else:
        A = raw.copy()
    return MPZResult(labels=lab, k=int(k), A=A, raw=raw, pair_counts=Nuv, first_counts=Nu, pi=pi)
