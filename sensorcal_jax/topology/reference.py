"""Plain NumPy references for the E-step (float64, Python loops).

* ``NumpyOwnershipSampler`` -- the thesis' sampler (Ch.3 §2.2): each sweep
  visits every observation once in random order, proposes moving it to an
  agent drawn uniformly from the other N - 1 (the Observation Exchange
  Proposal) and accepts with min(1, exp(delta)), delta from the six edges of
  Eq. 3.2.  Trajectories are kept as sorted Python lists, neighbours found by
  bisection, so a proposal costs O(log n) plus one list insertion/removal; the
  per-edge constants of theta (log a, the truncated normal's log Phi(mu/sd),
  ...) are pre-computed into Python lists, so an edge costs a few float
  operations (the scoring is checked against the oracle ``numpy_edge``).
* ``numpy_blocked_step`` -- the reference of one JAX ``blocked_step``: the same
  candidates, the same updatable set (decided from the non-candidates), and
  the same random numbers, but the moves are applied ONE AFTER THE OTHER with
  the full-search local delta of ``numpy_local_delta``.  The JAX step applies
  them simultaneously; the two must agree move for move.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
import scipy.special

from ..models.ownership import (
    _GAMMA_DT_FLOOR,
    OwnershipData,
    OwnershipParams,
    numpy_local_delta,
    numpy_loglik,
    numpy_swap_delta,
    numpy_trajectories,
)

__all__ = ["NumpyOwnershipSampler", "numpy_blocked_step", "numpy_updatable", "numpy_swap_step", "numpy_sweep_replay"]


class NumpyOwnershipSampler:
    """The thesis' Metropolis sampler over the ownership vector, one chain."""

    def __init__(self, data: OwnershipData, theta: OwnershipParams, owner, n_agents: int, family: str = "truncnorm"):
        self.data = OwnershipData(np.asarray(data.times, np.float64), np.asarray(data.sensor, np.int64))
        self.theta = OwnershipParams(*(np.asarray(x, np.float64) for x in theta))
        self.n_agents = int(n_agents)
        self.family = family
        self.owner = np.array(owner, dtype=np.int64)
        self.traj = [list(map(int, t)) for t in numpy_trajectories(self.owner, self.n_agents)]
        self.logp = numpy_loglik(self.data, self.theta, self.owner, self.n_agents, family)
        self.n = len(self.owner)
        self.proposed = 0
        self.accepted = 0
        self._tables()

    def _tables(self):
        th, fam = self.theta, self.family
        A = th.A
        m = A.shape[0] - 1
        with np.errstate(divide="ignore"):
            logA = np.log(A)
        mu, sd = th.mu, th.sd
        if fam == "truncnorm":
            c0 = -np.log(sd) - 0.5 * math.log(2 * math.pi) - scipy.special.log_ndtr(mu / sd)
            c1 = c2 = xf = np.zeros_like(mu)
            inv_sd = 1.0 / sd
        else:
            k = (mu / sd) ** 2
            scale = sd * sd / mu
            c0 = -k * np.log(scale) - scipy.special.gammaln(k)
            c1, c2, xf, inv_sd = k - 1.0, 1.0 / scale, _GAMMA_DT_FLOOR * mu, np.zeros_like(mu)
        self._m = m
        self._logA = logA.tolist()
        self._apos = (A > 0).tolist()
        self._mu, self._inv_sd = mu.tolist(), inv_sd.tolist()
        self._c0, self._c1, self._c2, self._xf = c0.tolist(), c1.tolist(), c2.tolist(), xf.tolist()
        self._ln_ssl = float(th.ln_ssl)
        self._t = self.data.times.tolist()
        self._s = self.data.sensor.tolist()
        self._gamma = fam == "gamma"

    def _e(self, u, v):
        """Edge score in plain Python floats (same rules as ``numpy_edge``)."""
        n, m, logA = self.n, self._m, self._logA
        if u < 0:
            return 0.0 if v >= n else logA[m][self._s[v]]
        i = self._s[u]
        if v >= n:
            return logA[i][m]
        j = self._s[v]
        dt = self._t[v] - self._t[u]
        if self._gamma:
            x = max(dt, self._xf[i][j])
            lf = self._c0[i][j] + self._c1[i][j] * math.log(x) - self._c2[i][j] * x
        else:
            z = (dt - self._mu[i][j]) * self._inv_sd[i][j]
            lf = self._c0[i][j] - 0.5 * z * z
        if self._apos[i][j] and lf >= self._ln_ssl:
            return logA[i][j] + lf
        return logA[i][m] + self._ln_ssl + logA[m][j]

    def _around(self, a, k):
        """(prev, next) of observation k in agent a's trajectory, k itself excluded."""
        t = self.traj[a]
        i = bisect.bisect_left(t, k)
        prev = t[i - 1] if i > 0 else -1
        j = i + 1 if (i < len(t) and t[i] == k) else i
        nxt = t[j] if j < len(t) else self.n
        return prev, nxt

    def delta(self, k: int, x: int) -> float:
        y = int(self.owner[k])
        if x == y:
            return 0.0
        e = self._e
        p_y, n_y = self._around(y, k)
        p_x, n_x = self._around(x, k)
        return (-e(p_y, k) - e(k, n_y) + e(p_y, n_y)) + (e(p_x, k) + e(k, n_x) - e(p_x, n_x))

    def propose(self, k: int, x: int, log_u: float) -> bool:
        d = self.delta(k, x)
        self.proposed += 1
        if log_u < d:  # NaN never accepts
            y = int(self.owner[k])
            self.traj[y].remove(k)
            bisect.insort(self.traj[x], k)
            self.owner[k] = x
            self.logp += d
            self.accepted += 1
            return True
        return False

    def sweep(self, rng: np.random.Generator) -> None:
        """Every observation once, in random order (thesis §2.2.1)."""
        if self.n_agents < 2:
            return
        order = rng.permutation(self.n)
        u = rng.random(self.n)
        lu = np.log(rng.random(self.n))
        for k, uu, l in zip(order.tolist(), u.tolist(), lu.tolist()):
            y = int(self.owner[k])
            x = (y + 1 + min(int(uu * (self.n_agents - 1)), self.n_agents - 2)) % self.n_agents
            self.propose(k, x, l)


def numpy_updatable(owner, candidates, n_agents: int) -> list[bool]:
    """Which candidates a blocked step may update (every agent present in both adjoining gaps)."""
    owner = np.asarray(owner)
    cands = list(candidates)
    out = []
    for i, c in enumerate(cands):
        ok = True
        if i > 0:
            gap = owner[cands[i - 1] + 1 : c]
            ok &= all(np.any(gap == a) for a in range(n_agents))
        if i < len(cands) - 1:
            gap = owner[c + 1 : cands[i + 1]]
            ok &= all(np.any(gap == a) for a in range(n_agents))
        out.append(bool(ok))
    return out


def numpy_blocked_step(
    data, theta, owner, offset: int, stride: int, u_x, log_u, n_agents: int, family: str = "truncnorm"
):
    """Sequential reference of ``sampler.blocked_step`` for one chain.

    u_x, log_u: (B - 2,) rows of the JAX layout (row b - 1 for block b).
    Returns (owner, n_proposed, n_accepted).
    """
    owner = np.array(owner, dtype=np.int64)
    n = len(owner)
    s = int(stride)
    r = (s - int(offset)) % s
    cands = list(range(int(offset), n, s))
    upd = numpy_updatable(owner, cands, n_agents)
    prop = acc = 0
    for c, ok in zip(cands, upd):
        if not ok:
            continue
        row = (c + s + r) // s - 1
        y = int(owner[c])
        x = (y + 1 + min(int(math.floor(float(u_x[row]) * (n_agents - 1))), n_agents - 2)) % n_agents
        d = numpy_local_delta(data, theta, owner, c, x, n_agents, family)
        prop += 1
        if float(log_u[row]) < d:
            owner[c] = x
            acc += 1
    return owner, prop, acc


def numpy_swap_step(
    data, theta, owner, offset: int, stride: int, u_pair, log_u, n_agents: int, family: str = "truncnorm"
):
    """Sequential reference of ``sampler.swap_step`` for one chain: the cuts one after the other.

    The updatable cuts are decided from the state the step starts from; at each
    updatable cut, in increasing order, the agents drawn (named in the starting
    labelling, translated to the current one) exchange their tails if
    log_u < ``numpy_swap_delta`` (full search in the current state).
    u_pair (2, B - 2), log_u (B - 2,) in the JAX layout (row b - 1 for the cut at block b's start).
    Returns (owner, n_proposed, n_accepted).
    """
    owner = np.array(owner, dtype=np.int64)
    n = len(owner)
    s = int(stride)
    r = (s - int(offset)) % s
    start = owner.copy()
    cuts = [c for c in range(int(offset), n, s) if c >= 1]
    f = list(range(n_agents))  # starting label -> current label, beyond the last cut processed
    prop = acc = 0
    for c in cuts:
        before, after = start[max(c - s, 0) : c], start[c : c + s]
        ok = (c - s <= 0 or all(np.any(before == a) for a in range(n_agents))) and (
            c + s >= n or all(np.any(after == a) for a in range(n_agents))
        )
        if not ok:
            continue
        row = (c + s + r) // s - 1
        x = min(int(math.floor(float(u_pair[0][row]) * n_agents)), n_agents - 1)
        y = (x + 1 + min(int(math.floor(float(u_pair[1][row]) * (n_agents - 1))), n_agents - 2)) % n_agents
        X, Y = f[x], f[y]
        d = numpy_swap_delta(data, theta, owner, c, X, Y, n_agents, family)
        prop += 1
        if float(log_u[row]) < d:
            tail = owner[c:]
            ix, iy = tail == X, tail == Y
            tail[ix], tail[iy] = Y, X
            f[x], f[y] = Y, X
            acc += 1
    return owner, prop, acc


def _replay_steps(step, own, starts, block, u, log_u, data, theta, chain, n_agents, family):
    """``step`` (``numpy_blocked_step`` or ``numpy_swap_step``) at each of ``starts`` in turn with block length
    ``block`` and chain ``chain``'s random numbers of that step (``u[t]``, ``log_u[t]``); returns
    (owner, proposed, accepted)."""
    prop = acc = 0
    for t, start in enumerate(np.asarray(starts).tolist()):
        own, p, a = step(
            data,
            theta,
            own,
            start,
            block,
            np.asarray(u)[t, ..., chain],
            np.asarray(log_u)[t, ..., chain],
            n_agents,
            family,
        )
        prop, acc = prop + p, acc + a
    return own, prop, acc


def numpy_sweep_replay(data, theta, owner, rnd, chain: int, n_agents: int, stride: int, family: str = "truncnorm"):
    """Replay one JAX sweep (``sampler.SweepRandomness``) for one chain with ``numpy_blocked_step``."""
    n = len(owner)
    own = np.array(owner, dtype=np.int64)
    args = (data, theta, chain, n_agents, family)
    own, prop, acc = _replay_steps(numpy_blocked_step, own, rnd.offsets, stride, rnd.u_x, rnd.log_u, *args)
    own, p, a = _replay_steps(numpy_blocked_step, own, rnd.sites, n, rnd.u_x1, rnd.log_u1, *args)
    prop, acc = prop + p, acc + a
    own, sprop, sacc = _replay_steps(numpy_swap_step, own, rnd.swap_offsets, stride, rnd.swap_u, rnd.swap_log_u, *args)
    return (own, prop, acc, sprop, sacc) if len(rnd.swap_offsets) else (own, prop, acc)
