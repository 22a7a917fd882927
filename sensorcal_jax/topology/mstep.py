"""M-step: closed-form updates of A and D from K sampled ownership vectors (Ch.3 §2.1, §2.3).

Every sampled trajectory is decomposed into edges, each classified under the
theta that defined the E-step's target (``edge_terms``):

  SS -> first obs          counts[SS, j] += 1
  direct i -> j            counts[i, j] += 1, and its delay enters edge (i, j)'s delay fit
  outlier i -> j (via SS)  counts[i, SS] += 1, counts[SS, j] += 1 (delay NOT used: Fig. 3.4)
  last obs -> SS           counts[i, SS] += 1

summed over the K samples (and chains).  Then

  A[i, :] = counts[i, :] / sum_j counts[i, j]      (maximum likelihood; a row with no
                                                    counts keeps its previous value)
  mu_ij   = mean of the direct delays on (i, j)
  sd_ij   = max(their standard deviation (1/n_ij, the ML form), min_sd)

An edge with no direct delay keeps its previous (mu, sd) -- it has a_ij = 0, so
they are never used -- and one with a single direct delay (n_ij = 1) keeps its
previous sd.  For the truncated normal, the sample mean/sd are the ML
estimates of the *untruncated* normal: exact ML of the truncated family has no
closed form; the two agree when mu/sd is large (the simulator's edges have
mu/sd = sqrt(mu)).  For the gamma family the same moments give the
method-of-moments fit (shape (mu/sd)^2, scale sd^2/mu), again closed form where
ML is not.  Delay moments are accumulated about the previous mu (shifted sums)
so float32 keeps its precision.

Pseudo-counts (a deviation from pure ML; the thesis does not say how the
source/sink probabilities of sensors that no sampled trajectory left from are
set): ``ss_pseudocount`` (default 1 in ``infer_topology``) is added to every
i -> SS and SS -> j entry, so the outlier branch of the delay mixture stays
open at every sensor and no ownership vector has zero likelihood once
ln_ssl > -inf (with pure ML a sensor no agent happened to leave from in the K
samples would get a_{i,SS} = 0, and a later delay below the SSL there would
make the true trajectories impossible).  With ~10^4 counts per row it moves
a_{i,SS} by ~1e-4.  ``a_pseudocount`` (default 0) does the same for the
sensor-to-sensor entries.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..models.ownership import (
    KIND_DIRECT,
    KIND_END,
    KIND_OUTLIER,
    KIND_START,
    OwnershipData,
    OwnershipParams,
    edge_terms,
    numpy_loglik,
    successors,
)

__all__ = ["TransitionStats", "transition_stats", "mstep", "theta_change", "numpy_transition_stats", "numpy_mstep"]


class TransitionStats(NamedTuple):
    counts: jax.Array  # (M+1, M+1)
    n_direct: jax.Array  # (M, M)
    s1: jax.Array  # (M, M) sum of (dt - mu_ref) over direct delays
    s2: jax.Array  # (M, M) sum of (dt - mu_ref)^2
    mu_ref: jax.Array  # (M, M) the shift
    n_inner: jax.Array  # scalar: sensor-to-sensor transitions (direct + outlier)
    n_outlier: jax.Array  # scalar


@partial(jax.jit, static_argnames=("n_agents", "family"))
def transition_stats(
    data: OwnershipData, theta: OwnershipParams, owner, *, n_agents: int, family: str = "truncnorm"
) -> TransitionStats:
    """Sufficient statistics of the sampled ownerships ``owner`` (n, *samples), summed over the samples."""
    owner = jnp.asarray(owner)
    n = owner.shape[0]
    m = theta.A.shape[0] - 1
    succ, first = successors(owner, n_agents)
    idx = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32).reshape((n,) + (1,) * (owner.ndim - 1)), owner.shape)
    u = jnp.concatenate([idx.reshape(-1), jnp.full((first.size,), -1, jnp.int32)])
    v = jnp.concatenate([succ.reshape(-1), first.reshape(-1)])
    _, kind, i, j, dt = edge_terms(data, theta, u, v, family)
    direct = kind == KIND_DIRECT
    outl = kind == KIND_OUTLIER
    # first count: row i (direct -> column j, outlier/end -> column SS)
    w1 = (direct | outl | (kind == KIND_END)).astype(dt.dtype)
    idx1 = i * (m + 1) + jnp.where(outl, m, j)
    # second count: row SS (start, and the SS -> j half of an outlier)
    w2 = (outl | (kind == KIND_START)).astype(dt.dtype)
    idx2 = m * (m + 1) + j
    counts = jnp.zeros(((m + 1) * (m + 1),), dt.dtype).at[idx1].add(w1).at[idx2].add(w2).reshape(m + 1, m + 1)
    ic, jc = jnp.clip(i, 0, m - 1), jnp.clip(j, 0, m - 1)
    e = ic * m + jc
    wd = direct.astype(dt.dtype)
    dev = jnp.where(direct, dt - theta.mu[ic, jc], 0.0)
    nd = jnp.zeros((m * m,), dt.dtype).at[e].add(wd).reshape(m, m)
    s1 = jnp.zeros((m * m,), dt.dtype).at[e].add(dev).reshape(m, m)
    s2 = jnp.zeros((m * m,), dt.dtype).at[e].add(dev * dev).reshape(m, m)
    return TransitionStats(counts, nd, s1, s2, theta.mu, jnp.sum(direct | outl), jnp.sum(outl))


@jax.jit
def mstep(
    stats: TransitionStats, theta: OwnershipParams, min_sd, a_pseudocount=0.0, ss_pseudocount=0.0
) -> OwnershipParams:
    """theta' from the statistics (see module docstring); ln_ssl is carried over."""
    m = theta.A.shape[0] - 1
    pc = _pseudo(m, a_pseudocount, ss_pseudocount).astype(stats.counts.dtype)
    c = stats.counts + pc
    rows = c.sum(1, keepdims=True)
    A = jnp.where(rows > 0, c / jnp.where(rows > 0, rows, 1.0), theta.A)
    nd = stats.n_direct
    safe = jnp.where(nd > 0, nd, 1.0)
    mean_dev = stats.s1 / safe
    mu = jnp.where(nd > 0, stats.mu_ref + mean_dev, theta.mu)
    var = jnp.maximum(stats.s2 / safe - mean_dev * mean_dev, 0.0)
    sd = jnp.where(nd >= 2, jnp.maximum(jnp.sqrt(var), min_sd), theta.sd)
    mu = jnp.maximum(mu, 1e-6 * jnp.max(jnp.abs(theta.mu)))  # a mean delay stays > 0 (all dt >= 0)
    return OwnershipParams(A, mu, sd, theta.ln_ssl)


def _pseudo(m, a_pc, ss_pc):
    """Pseudo-count matrix: ss_pc on i -> SS and SS -> j, a_pc on sensor pairs, 0 on SS -> SS."""
    ss = np.zeros((m + 1, m + 1), dtype=bool)
    ss[m, :m] = True
    ss[:m, m] = True
    corner = np.zeros((m + 1, m + 1), dtype=bool)
    corner[m, m] = True
    return jnp.where(jnp.asarray(ss), ss_pc, jnp.where(jnp.asarray(corner), 0.0, a_pc))


def theta_change(old: OwnershipParams, new: OwnershipParams) -> float:
    """max over the sensor rows of |a'_ij - a_ij| (SS column included) and of max(a_ij, a'_ij) |mu'_ij - mu_ij| / mu_ij.

    The source/sink ROW (where agents enter) is left out: it rests on the N
    trajectory starts per sample (plus outliers), so its Monte Carlo noise
    (~0.1 for N = 4, K = 20) would dominate the measure without saying anything
    about the topology.  The delay term is weighted by the edge's probability: a
    rarely used edge (a few sampled transitions, a ~ 1e-3) may move its mean a
    lot between E-steps by Monte Carlo noise alone without changing the model.
    """
    A0, A1 = np.asarray(old.A, np.float64), np.asarray(new.A, np.float64)
    m = A0.shape[0] - 1
    w = np.maximum(A0[:m, :m], A1[:m, :m])
    mu0, mu1 = np.asarray(old.mu, np.float64), np.asarray(new.mu, np.float64)
    dmu = w * np.abs(mu1 - mu0) / mu0
    return float(max(np.max(np.abs(A1[:m] - A0[:m])), np.max(dmu)))


# ---------------------------------------------------------------------------------------------
# NumPy reference
# ---------------------------------------------------------------------------------------------
def numpy_transition_stats(data, theta, samples, n_agents: int, family: str = "truncnorm") -> dict:
    """Plain-loop statistics over a list of ownership vectors: counts, and the raw direct delays per edge."""
    m = np.asarray(theta.A).shape[0] - 1
    counts = np.zeros((m + 1, m + 1))
    delays = {}
    n_inner = n_out = 0
    for owner in samples:
        _, edges = numpy_loglik(data, theta, owner, n_agents, family, return_edges=True)
        for _, u, v, _, kind in edges:
            i = int(data.sensor[u]) if u >= 0 else m
            j = int(data.sensor[v]) if v < len(data.times) else m
            if kind == KIND_START:
                counts[m, j] += 1
            elif kind == KIND_END:
                counts[i, m] += 1
            elif kind == KIND_DIRECT:
                counts[i, j] += 1
                delays.setdefault((i, j), []).append(float(data.times[v]) - float(data.times[u]))
                n_inner += 1
            elif kind == KIND_OUTLIER:
                counts[i, m] += 1
                counts[m, j] += 1
                n_inner += 1
                n_out += 1
    return {"counts": counts, "delays": delays, "n_inner": n_inner, "n_outlier": n_out}


def numpy_mstep(
    stats: dict, theta, min_sd: float, a_pseudocount: float = 0.0, ss_pseudocount: float = 0.0
) -> OwnershipParams:
    A_old = np.asarray(theta.A, np.float64)
    m = A_old.shape[0] - 1
    c = stats["counts"].copy()
    for r in range(m + 1):
        for q in range(m + 1):
            if r == m and q == m:
                continue
            c[r, q] += ss_pseudocount if (r == m or q == m) else a_pseudocount
    A = A_old.copy()
    for r in range(m + 1):
        if c[r].sum() > 0:
            A[r] = c[r] / c[r].sum()
    mu = np.array(theta.mu, np.float64)
    sd = np.array(theta.sd, np.float64)
    for (i, j), d in stats["delays"].items():
        d = np.asarray(d)
        mu[i, j] = d.mean()
        if len(d) >= 2:
            sd[i, j] = max(d.std(), min_sd)
    mu = np.maximum(mu, 1e-6 * np.max(np.abs(np.asarray(theta.mu))))
    return OwnershipParams(A, mu, sd, np.asarray(theta.ln_ssl, np.float64))
