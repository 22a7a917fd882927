"""Plain NumPy reference of the single-site range-localization kernel (the oracle and the baseline).

``numpy_sweep`` performs exactly the sweep that
``sensorcal_jax.mcmc.build_sweep(local_delta, proposal=ring_proposal(...))``
performs, for ONE chain, from the same random numbers
(:func:`sensorcal_jax.mcmc.sweep_randomness`), with the dense N x N range
matrix instead of padded neighbour lists.  The tests compare the two chain by
chain; ``experiments/bench_pslp.py`` times both.
"""

from __future__ import annotations

import math

import numpy as np

from ...models.range import MeasurementModel, numpy_local_delta, pair_statistics
from .proposals import TRI_UNIFORM, circle_points, range_estimate, trilateration_log_q, uniform_in_box

__all__ = ["NumpyRangeKernel"]


class NumpyRangeKernel:
    """Dense NumPy single-site kernel for one chain.

    Precomputes the same pair statistics as the JAX model so each proposal is
    O(N) vectorised NumPy (the honest baseline), while ``numpy_local_delta``
    (slower, reading-by-reading) remains available as a second oracle.
    """

    def __init__(
        self,
        model: MeasurementModel,
        ranges,
        lower,
        upper,
        *,
        directional=True,
        active=None,
        p_rotate=0.0,
        p_reflect=0.0,
        p_trilat=0.0,
        coord_mask=None,
    ):
        self.model = model
        r = np.asarray(ranges, float)
        n = r.shape[0]
        self.n = n
        st = pair_statistics(r, directional, model.log_readings)
        self.w, self.rbar, self.q, self.lsum, self.cens = st.w, st.rbar, st.q, st.lsum, st.cens
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        self.active = np.ones(n) if active is None else np.asarray(active, float)
        self.p_rotate, self.p_reflect, self.p_trilat = p_rotate, p_reflect, p_trilat
        self.coord_mask = np.ones((n, 2)) if coord_mask is None else np.asarray(coord_mask, float)
        self.ranges, self.directional = r, directional

    def _row(self, i, xi, X):
        d = np.sqrt(np.sum((X - xi) ** 2, axis=1) + 1e-6)
        phi = self.model.pair_loglik(d, self.w[i], self.rbar[i], self.q[i], self.lsum[i], np)
        c = self.cens[i]
        if np.any(c > 0):
            phi = phi + self.model.censored_loglik(d, c, np)
        a = np.maximum(self.active[i], self.active)
        a[i] = 0.0
        return float(np.sum(a * phi))

    def local_delta(self, X, i, new):
        if np.any(new < self.lower[i]) or np.any(new > self.upper[i]):
            return -np.inf
        return self._row(i, new, X) - self._row(i, X[i], X)

    def propose(self, X, i, noise, aux, scale):
        """-> (new position, move type, log Hastings factor), the JAX ring_proposal's step for one chain."""
        cur = X[i]
        rw = cur + scale * self.coord_mask[i] * noise
        elig = np.flatnonzero((self.w[i] > 0) & (self.active > 0) & (np.arange(self.n) != i))
        n = len(elig)
        sel = aux[0]
        pr, pf, pt = self.p_rotate, self.p_reflect, self.p_trilat
        want_rot = (1.0 - pr - pf) <= sel < (1.0 - pf)
        want_ref = sel >= 1.0 - pf
        want_tri = (1.0 - pr - pf - pt) <= sel < (1.0 - pr - pf)
        if want_rot and n >= 1:
            j = elig[min(int(math.floor(aux[1] * n)), n - 1)]
            th = math.pi * (2.0 * aux[3] - 1.0)
            v = cur - X[j]
            c, s = math.cos(th), math.sin(th)
            return X[j] + np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]]), 1, 0.0
        if (want_ref or want_tri) and n >= 2 and not (want_tri and np.any(self.coord_mask[i] < 1)):
            a = min(int(math.floor(aux[1] * n)), n - 1)
            j = elig[a]
            rest = np.delete(elig, a)
            k = rest[min(int(math.floor(aux[2] * (n - 1))), n - 2)]
            if want_tri:
                rj, vj = range_estimate(self.model, self.rbar[i, j], self.w[i, j], np)
                rk, vk = range_estimate(self.model, self.rbar[i, k], self.w[i, k], np)
                cp, cm = circle_points(X[j], X[k], rj, rk, np)
                var = vj + vk
                lo, hi = self.lower[i], self.upper[i]
                if aux[3] < TRI_UNIFORM:
                    new = uniform_in_box(noise, lo, hi, np)
                else:
                    u = (aux[3] - TRI_UNIFORM) / (1.0 - TRI_UNIFORM)
                    new = (cp if u < 0.5 else cm) + math.sqrt(var) * noise
                log_h = float(
                    trilateration_log_q(cur, cp, cm, var, lo, hi, np)
                    - trilateration_log_q(new, cp, cm, var, lo, hi, np)
                )
                return new, 3, log_h
            u = X[k] - X[j]
            u = u / math.sqrt(float(u @ u) + 1e-12)
            v = cur - X[j]
            return X[j] + 2.0 * float(v @ u) * u - v, 2, 0.0
        return rw, 0, 0.0

    def sweep(self, X, site, noise, aux, log_u, scales):
        """One sweep for one chain.  X (N, 2) float64 is updated in place and returned.

        site (S,), noise (S, 2), aux (S, 4) or (S, 0), log_u (S,), scales (N,).
        Returns (X, accepted (N,), proposed (N,)).
        """
        acc = np.zeros(self.n)
        prop = np.zeros(self.n)
        for t in range(len(site)):
            i = int(site[t])
            a = aux[t] if aux.shape[1] else np.zeros(4)  # no aux draws: plain random walk (move 0)
            new, _, log_h = self.propose(X, i, noise[t], a, scales[i])
            delta = self.local_delta(X, i, new)
            prop[i] += 1
            if log_u[t] < delta + log_h:
                X[i] = new
                acc[i] += 1
        return X, acc, prop

    def oracle_delta(self, X, i, new):
        """The reading-by-reading oracle (models.range.numpy_local_delta) for the same change."""
        return numpy_local_delta(
            self.model,
            X,
            i,
            new,
            self.ranges,
            directional=self.directional,
            lower=self.lower,
            upper=self.upper,
            active=self.active,
        )
