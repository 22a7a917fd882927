"""Topology error metrics (thesis Ch.3 §4.1).

With the true transition matrix A (M x M, sensors only: the simulator has no
source/sink node) and the inferred A' (its sensor block when given M+1 x M+1):

* Hamming error per directed edge (thresholded graphs, theta = 0.1):

      HamErr_A = (1/m) sum_{i,j} [psi(a_ij) - psi(a'_ij)]^2,   psi(a) = 1 if a > theta else 0

  over all M x M sensor pairs (an inferred self-loop above the threshold is an
  error too), m = the number of directed edges of the true graph.  It is the
  number of directed edges on which the two thresholded graphs differ, over m.
* Err_A = sum_{i,j} (a_ij - a'_ij)^2 over the same M x M entries (A' used as
  inferred, not renormalised after dropping its source/sink column).
* Delay error: the thesis reports Err_D (Table 3.1, Fig. 3.16b) without
  defining it.  Ours: the mean over the true directed edges of the squared
  error of the inferred mean delay, (d_ij - mu'_ij)^2, over the true edges the
  inference also has (a'_ij > 0); the count of true edges without an estimate
  is returned beside it.  This is our definition, labelled as such.

Convergence across chains (``edge_rhat``): each of the K ownership samples of a
chain gives a transition matrix, the one the M-step fits from that sample
alone; the Gelman-Rubin PSRF (``mcmc.diagnostics.psrf``) of every entry across
the chains is the edge R-hat.  Entries far below the threshold that change in
a few samples only are often constant within a chain (R-hat inf), so the
summary (``max_edge_rhat``) takes the largest over the inferred edges.
"""

from __future__ import annotations

import numpy as np

from ..mcmc.diagnostics import MIN_DRAWS as MIN_RHAT_DRAWS
from ..mcmc.diagnostics import psrf

__all__ = [
    "THRESHOLD",
    "sensor_block",
    "hamming_error_per_edge",
    "err_a",
    "delay_error",
    "topology_metrics",
    "edge_rhat",
    "max_edge_rhat",
]

THRESHOLD = 0.1  # an edge is in the inferred graph when its transition probability is above this


def sensor_block(A_est, n_sensors: int) -> np.ndarray:
    A_est = np.asarray(A_est, np.float64)
    if A_est.shape == (n_sensors + 1, n_sensors + 1):
        return A_est[:n_sensors, :n_sensors]
    if A_est.shape == (n_sensors, n_sensors):
        return A_est
    raise ValueError(
        f"A_est must have shape ({n_sensors}, {n_sensors}) or ({n_sensors + 1}, {n_sensors + 1}), got {A_est.shape}"
    )


def _true(A_true) -> np.ndarray:
    A = np.asarray(A_true, np.float64)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A_true must be square (M, M), got shape {A.shape}")
    return A


def hamming_error_per_edge(A_true, A_est, threshold: float = THRESHOLD) -> float:
    A = _true(A_true)
    B = sensor_block(A_est, A.shape[0])
    m = int(np.sum(A > 0))
    if m == 0:
        raise ValueError("A_true has no directed edge")
    return float(np.sum((A > threshold) != (B > threshold)) / m)


def err_a(A_true, A_est) -> float:
    A = _true(A_true)
    B = sensor_block(A_est, A.shape[0])
    return float(np.sum((A - B) ** 2))


def delay_error(D_true, mu_est, A_est) -> tuple[float, int]:
    """(mean squared error of the mean delay over the true edges with an estimate, number without one)."""
    D = np.asarray(D_true, np.float64)
    M = D.shape[0]
    mu = np.asarray(mu_est, np.float64)
    if mu.shape != (M, M):
        raise ValueError(f"mu_est must have shape ({M}, {M}), got {mu.shape}")
    B = sensor_block(A_est, M)
    true_edges = np.isfinite(D)
    have = true_edges & (B > 0)
    err = float(np.mean((D[have] - mu[have]) ** 2)) if have.any() else float("nan")
    return err, int(np.sum(true_edges & ~have))


def topology_metrics(graph, A_est, mu_est, threshold: float = THRESHOLD) -> dict:
    """All three against a ``sensorcal_jax.sim.traffic.TrafficGraph``."""
    A = graph.transition_matrix()
    d_err, d_missing = delay_error(graph.delay_matrix(), mu_est, A_est)
    B = sensor_block(A_est, A.shape[0])
    return {
        "hamming_per_edge": hamming_error_per_edge(A, A_est, threshold),
        "hamming_edges": int(np.sum((A > threshold) != (B > threshold))),
        "n_true_edges": int(np.sum(A > 0)),
        "err_a": err_a(A, A_est),
        "delay_mse": d_err,
        "delay_missing_edges": d_missing,
        "threshold": threshold,
    }


def edge_rhat(edge_probs) -> np.ndarray | None:
    """PSRF across chains of every entry of per-sample transition matrices ``edge_probs`` (C, K, M+1, M+1).

    None when there are fewer than 2 chains or fewer than ``MIN_RHAT_DRAWS`` samples per chain; an entry
    constant over all samples is nan, one constant within each chain but not across them inf."""
    p = np.asarray(edge_probs, np.float64)
    if p.ndim != 4 or p.shape[2] != p.shape[3]:
        raise ValueError(f"edge_probs must have shape (C, K, M+1, M+1), got {p.shape}")
    if p.shape[0] < 2 or p.shape[1] < MIN_RHAT_DRAWS:
        return None
    return psrf(p)


def max_edge_rhat(rhat, A_est, threshold: float = THRESHOLD) -> float:
    """The largest edge R-hat over the inferred edges (sensor pairs with a'_ij > threshold; an inf counts,
    a nan is skipped); nan when there is none or ``rhat`` is None."""
    if rhat is None:
        return float("nan")
    r = np.asarray(rhat, np.float64)
    m = r.shape[0] - 1
    r = r[:m, :m][sensor_block(A_est, m) > threshold]
    r = r[~np.isnan(r)]
    return float(r.max()) if r.size else float("nan")
