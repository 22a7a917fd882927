"""How much the data support each edge of a ``TopologyResult``: counts and posterior edge probabilities
from the stored samples of the last E-step.

The result keeps the last E-step's ownership samples (K per chain, ``n_chains`` chains).
Each sample is one explanation of the detections as agent trajectories; decomposed into
transitions and classified under the fitted theta (direct i -> j, or an outlier through
the source/sink; ``mstep.transition_stats``), it gives

* ``transitions[s, i, j]``: the number of direct i -> j transitions in sample s, and
* ``sample_A[s]``: the transition matrix the M-step fits from sample s alone (with the
  run's pseudo-counts), the quantity the edge R-hat is computed from.

Summaries per edge (``edge_support``): ``transitions`` is the mean count over the samples
(how many observed delays the edge's fit rests on), ``posterior_probability`` the share of
samples whose own transition matrix has the edge (a_ij > threshold).  An edge inferred from
one or two transitions, or present in half the samples, is weakly supported however large
its a_ij; these are the numbers ``topology.json`` carries next to each edge.

The classification uses the final theta (the E-step ran under the previous one; after
convergence the two agree to ``tol``), as ``TopologyResult.edge_delays`` does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..models.ownership import OwnershipParams, make_data
from .metrics import THRESHOLD
from .mstep import mstep, numpy_mstep, numpy_transition_stats, transition_stats

__all__ = ["sample_edge_stats", "edge_support", "numpy_sample_edge_stats"]


def _setup(result):
    m = result.n_sensors
    data = make_data(result.times, result.sensor, m)
    theta = OwnershipParams(*(np.asarray(x, np.float64) for x in result.theta))
    samples = np.asarray(result.samples)  # (K, n, C)
    k, n, c = samples.shape
    pooled = np.transpose(samples, (1, 0, 2)).reshape(n, k * c)  # column k * C + chain
    return data, theta, pooled


def sample_edge_stats(result) -> tuple[np.ndarray, np.ndarray]:
    """(transitions (S, M, M), sample_A (S, M+1, M+1)) for the S = K * n_chains stored samples (sample
    k of chain c is row k * n_chains + c); float64 NumPy."""
    data, theta, pooled = _setup(result)
    st = result.settings or {}
    th = type(theta)(*(jnp.asarray(x) for x in theta))
    min_sd = float(st.get("min_sd", 1e-6))
    a_pc, ss_pc = float(st.get("a_pseudocount", 0.0)), float(st.get("ss_pseudocount", 0.0))

    def one(o):
        stats = transition_stats(data, th, o, n_agents=result.n_agents, family=result.family)
        return stats.n_direct, mstep(stats, th, min_sd, a_pc, ss_pc).A

    nd, A = jax.vmap(one, in_axes=1)(jnp.asarray(pooled))
    return np.asarray(nd, np.float64), np.asarray(A, np.float64)


def numpy_sample_edge_stats(result) -> tuple[np.ndarray, np.ndarray]:
    """Plain-loop reference of :func:`sample_edge_stats` (``mstep.numpy_transition_stats`` per sample)."""
    _, theta, pooled = _setup(result)
    data = make_data(result.times, result.sensor, result.n_sensors, xp=np)
    st = result.settings or {}
    m = result.n_sensors
    trans, As = [], []
    for s in range(pooled.shape[1]):
        stats = numpy_transition_stats(data, theta, [pooled[:, s]], result.n_agents, result.family)
        t = np.zeros((m, m))
        for (i, j), d in stats["delays"].items():
            t[i, j] = len(d)
        trans.append(t)
        As.append(
            numpy_mstep(
                stats,
                theta,
                float(st.get("min_sd", 1e-6)),
                float(st.get("a_pseudocount", 0.0)),
                float(st.get("ss_pseudocount", 0.0)),
            ).A
        )
    return np.array(trans), np.array(As)


def edge_support(result, threshold: float = THRESHOLD) -> dict:
    """``transitions`` (M, M) mean direct transitions per sample, ``posterior_probability`` (M+1, M+1) share of
    samples with a_ij > ``threshold`` in their own transition matrix, ``n_samples``; None entries when the
    result holds no samples."""
    if result.samples is None or np.asarray(result.samples).size == 0:
        return {"transitions": None, "posterior_probability": None, "n_samples": 0, "threshold": threshold}
    trans, A = sample_edge_stats(result)
    return {
        "transitions": trans.mean(0),
        "posterior_probability": (A > threshold).mean(0),
        "n_samples": int(trans.shape[0]),
        "threshold": threshold,
    }
