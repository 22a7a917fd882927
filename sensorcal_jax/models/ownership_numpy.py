"""NumPy oracles (float64, plain loops) of the semi-Markov ownership log likelihood in :mod:`.ownership`:
the same edge scores, trajectories and local changes, written the slow obvious way for the tests and the
reference implementations.  Re-exported by :mod:`.ownership`."""

from __future__ import annotations

import math

import numpy as np
import scipy.special

from . import ownership_types as ot


def numpy_delay_logpdf(dt: float, mu: float, sd: float, family: str = "truncnorm") -> float:
    ot._check_family(family)
    if dt < 0:
        return -math.inf
    if family == "truncnorm":
        z = (dt - mu) / sd
        return -0.5 * z * z - math.log(sd) - ot._LOG_SQRT_2PI - float(scipy.special.log_ndtr(mu / sd))
    k = (mu / sd) ** 2
    scale = sd * sd / mu
    x = max(dt, ot._GAMMA_DT_FLOOR * mu)
    return (k - 1.0) * math.log(x) - x / scale - k * math.log(scale) - math.lgamma(k)


def _log(a: float) -> float:
    return math.log(a) if a > 0 else -math.inf


def numpy_edge(data: ot.OwnershipData, theta: ot.OwnershipParams, u: int, v: int, family: str = "truncnorm"):
    """(score, kind) of the edge u -> v, as in ``edge_terms``; plain Python floats."""
    n = len(data.times)
    A = theta.A
    m = A.shape[0] - 1
    ln_ssl = float(theta.ln_ssl)
    if u < 0 and v >= n:
        return 0.0, ot.KIND_EMPTY
    if u < 0:
        return _log(A[m, data.sensor[v]]), ot.KIND_START
    if v >= n:
        return _log(A[data.sensor[u], m]), ot.KIND_END
    i, j = int(data.sensor[u]), int(data.sensor[v])
    dt = float(data.times[v]) - float(data.times[u])
    lf = numpy_delay_logpdf(dt, float(theta.mu[i, j]), float(theta.sd[i, j]), family)
    if A[i, j] > 0 and lf >= ln_ssl:
        return _log(A[i, j]) + lf, ot.KIND_DIRECT
    return _log(A[i, m]) + ln_ssl + _log(A[m, j]), ot.KIND_OUTLIER


def numpy_trajectories(owner, n_agents: int) -> list[np.ndarray]:
    """Each agent's observations in time order."""
    owner = np.asarray(owner)
    if owner.ndim != 1:
        raise ValueError(f"owner must be 1-d for the NumPy oracle, got shape {owner.shape}")
    if owner.size and (owner.min() < 0 or owner.max() >= n_agents):
        raise ValueError(f"owner: agent labels must lie in 0..{n_agents - 1}")
    return [np.flatnonzero(owner == a) for a in range(n_agents)]


def numpy_loglik(
    data: ot.OwnershipData,
    theta: ot.OwnershipParams,
    owner,
    n_agents: int,
    family: str = "truncnorm",
    return_edges: bool = False,
):
    """The oracle: build every agent's trajectory and score SS -> first, each transition, last -> SS.

    ``return_edges=True`` also returns the list of (agent, u, v, score, kind).
    """
    n = len(data.times)
    total = 0.0
    edges = []
    for a, traj in enumerate(numpy_trajectories(owner, n_agents)):
        path = [-1] + [int(k) for k in traj] + [n]
        for u, v in zip(path[:-1], path[1:]):
            sc, kind = numpy_edge(data, theta, u, v, family)
            total += sc
            edges.append((a, u, v, sc, kind))
    return (total, edges) if return_edges else total


def numpy_neighbours(owner, k: int, n_agents: int):
    """(prev, next) lists over agents: last observation before k (-1), first after k (n), k itself excluded."""
    owner = np.asarray(owner)
    n = owner.shape[0]
    prev, nxt = [], []
    for a in range(n_agents):
        before = np.flatnonzero(owner[:k] == a)
        after = np.flatnonzero(owner[k + 1 :] == a)
        prev.append(int(before[-1]) if before.size else -1)
        nxt.append(int(after[0]) + k + 1 if after.size else n)
    return prev, nxt


def numpy_local_delta(data, theta, owner, k: int, x: int, n_agents: int, family: str = "truncnorm") -> float:
    """The six-edge local change of Eq. 3.2 for moving observation k to agent x (0 if x owns it)."""
    owner = np.asarray(owner)
    y = int(owner[k])
    if y == x:
        return 0.0
    prev, nxt = numpy_neighbours(owner, k, n_agents)

    def e(a, b):
        return numpy_edge(data, theta, a, b, family)[0]

    p_y, n_y, p_x, n_x = prev[y], nxt[y], prev[x], nxt[x]
    removed = -e(p_y, k) - e(k, n_y) + e(p_y, n_y)
    added = e(p_x, k) + e(k, n_x) - e(p_x, n_x)
    return removed + added


def numpy_swap_delta(data, theta, owner, cut: int, x: int, y: int, n_agents: int, family: str = "truncnorm") -> float:
    """Change of the log likelihood when agents x and y exchange every observation at index >= cut (full search)."""
    owner = np.asarray(owner)
    n = owner.shape[0]
    if x == y:
        return 0.0

    def last_first(a):
        before = np.flatnonzero(owner[:cut] == a)
        after = np.flatnonzero(owner[cut:] == a)
        return (int(before[-1]) if before.size else -1), (int(after[0]) + cut if after.size else n)

    (p_x, f_x), (p_y, f_y) = last_first(x), last_first(y)

    def e(a, b):
        return numpy_edge(data, theta, a, b, family)[0]

    return (e(p_x, f_y) + e(p_y, f_x)) - (e(p_x, f_x) + e(p_y, f_y))
