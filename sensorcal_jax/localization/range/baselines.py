"""Classical baseline for range-only localization (thesis Ch.6): multi-start weighted least squares.

``least_squares_localize`` fits the free sensors' positions (beacons pinned at
their known positions) by minimising

    sum over every reading that counts of  ((t(r_ij) - t(d_ij)) / sd(d_ij))^2

with ``sd`` the measurement model's noise scale ``model.sd(d)`` and ``t`` the
identity, or ``t = log`` for kinds whose readings are modelled in log space
(``model.log_readings``: ``lognormal``, where sd is that of log r).  For
``gaussian_sqrt`` the residual is (r - d) / sqrt(c d).  ``d_ij = sqrt(|x_i - x_j|^2 +
1e-6)`` keeps the residual smooth at coincident nodes.  Readings are used as
they are: a censored reading of 0 (Gaussian kinds) counts as a reading of 0.
The fit is ``scipy.optimize.least_squares`` (Levenberg-Marquardt with an
analytic Jacobian, or the trust-region method when there are fewer readings
than unknowns) from several starts; the lowest cost is kept.

Starts (``init``): ``"uniform"`` draws ``n_starts`` configurations uniformly in
the prior area (``numpy.random.default_rng(seed)``); ``"beacons"`` is one start
where each sensor is first trilaterated from its own beacon readings alone
(best of four starts around the beacons' centroid); an array gives the starts
explicitly.
"""

from __future__ import annotations

import numbers
import time
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ...io.ranges import RangeProblem, validate_range_data
from ...models.range import MeasurementModel, observation_weights

__all__ = ["LeastSquaresResult", "least_squares_localize"]

_EPS_D2 = 1e-6  # added to squared distances
_SD_STEP = 1e-5  # relative step of the central difference for d sd / d d


@dataclass(frozen=True)
class LeastSquaresResult:
    """Every start's fit; ``positions`` is the lowest-cost one (N, 2), beacons at their known positions."""

    positions: np.ndarray  # (N, 2)
    cost: float  # 0.5 * sum of squared weighted residuals at ``positions``
    positions_per_start: np.ndarray  # (S, N, 2)
    cost_per_start: np.ndarray  # (S,)
    nfev_per_start: np.ndarray  # (S,)
    starts: np.ndarray  # (S, N, 2) initial configurations
    free: np.ndarray  # indices of the fitted (non-beacon) nodes
    runtime_s: float  # wall time of all starts (and the trilateration for init="beacons")
    truth: np.ndarray | None = None  # ground-truth positions (N, 2) where the data carry them

    @property
    def n_starts_reaching_best(self) -> int:
        """Starts whose cost is within 1e-3 (relative, or absolute below 1) of the lowest cost."""
        tol = 1e-3 * max(1.0, self.cost)
        return int(np.sum(np.abs(self.cost_per_start - self.cost) < tol))

    def rmse(self, positions=None) -> float:
        """Per-sensor 2-D RMSE sqrt(mean_i ||x_i - x_i*||^2) over the fitted nodes (default: the best fit)."""
        if self.truth is None:
            raise ValueError("truth: the data carry no ground-truth positions")
        x = self.positions if positions is None else np.asarray(positions, float)
        diff = x[self.free] - self.truth[self.free]
        return float(np.sqrt(np.mean(np.sum(diff**2, axis=-1))))

    def summary(self) -> dict:
        """JSON-ready dict: costs, function evaluations, runtime, and RMSEs where the truth is known."""
        out = {
            "n_starts": int(self.cost_per_start.size),
            "cost": float(self.cost),
            "cost_per_start": self.cost_per_start.tolist(),
            "nfev_per_start": self.nfev_per_start.tolist(),
            "n_starts_reaching_best": self.n_starts_reaching_best,
            "runtime_s": float(self.runtime_s),
            "positions": self.positions.tolist(),
        }
        if self.truth is not None:
            out["rmse"] = self.rmse()
            out["rmse_per_start"] = [self.rmse(x) for x in self.positions_per_start]
            out["rmse_per_initial_start"] = [self.rmse(x) for x in self.starts]
        return out


class _Residuals:
    """Weighted residuals of all readings as a function of the free coordinates, and their Jacobian."""

    def __init__(self, model: MeasurementModel, ranges, directional, base, free):
        obs = observation_weights(ranges, directional) > 0
        self.ii, self.jj = np.nonzero(obs)
        self.model, self.base, self.free = model, base, free
        self.log_space = model.log_readings
        self.tr = self._t(ranges[self.ii, self.jj])
        col = np.full(base.shape[0], -1)
        col[free] = np.arange(free.size)
        self.col_i, self.col_j = col[self.ii], col[self.jj]

    @property
    def n(self) -> int:
        return int(self.ii.size)

    def _t(self, v):
        return np.log(v) if self.log_space else v

    def _weighted(self, tr, d):
        """(t(r) - t(d)) / sd(d) and its derivative in d."""
        s = self.model.sd(d, np)
        h = _SD_STEP * d
        ds = (self.model.sd(d + h, np) - self.model.sd(d - h, np)) / (2 * h)
        e = tr - self._t(d)
        dt = 1.0 / d if self.log_space else 1.0
        return e / s, -dt / s - e * ds / s**2

    def full(self, z):
        """All positions, the free coordinates ``z`` filled in."""
        x = self.base.copy()
        x[self.free] = np.reshape(z, (-1, 2))
        return x

    def _geometry(self, z):
        x = self.full(z)
        diff = x[self.ii] - x[self.jj]
        return diff, np.sqrt(np.sum(diff * diff, 1) + _EPS_D2)

    def __call__(self, z):  # scipy's residual function: no derivative needed here
        _, d = self._geometry(z)
        return (self.tr - self._t(d)) / self.model.sd(d, np)

    def jacobian(self, z):
        diff, d = self._geometry(z)
        g = (self._weighted(self.tr, d)[1] / d)[:, None] * diff  # d res / d x_i ; d res / d x_j = -g
        jac = np.zeros((self.n, 2 * self.free.size))
        rows = np.arange(self.n)
        for c, sign in ((self.col_i, 1.0), (self.col_j, -1.0)):
            m = c >= 0
            jac[rows[m], 2 * c[m]] += sign * g[m, 0]
            jac[rows[m], 2 * c[m] + 1] += sign * g[m, 1]
        return jac

    def trilaterate(self, ranges, beacons, i, width):
        """Sensor i from its own readings to and from the beacons alone (best of 4 starts)."""
        rb = np.concatenate([ranges[i, beacons], ranges[beacons, i]])
        pb = np.concatenate([self.base[beacons], self.base[beacons]])
        ok = np.isfinite(rb)
        centre = self.base[beacons].mean(0)
        if not ok.any():
            return centre
        tr, pb = self._t(rb[ok]), pb[ok]

        def res(x):
            d = np.sqrt(np.sum((pb - x) ** 2, 1) + _EPS_D2)
            return (tr - self._t(d)) / self.model.sd(d, np)

        method = "lm" if tr.size >= 2 else "trf"
        off = width / 10.0
        fits = [
            scipy.optimize.least_squares(res, centre + o, method=method)
            for o in ((off, off), (-off, off), (-off, -off), (off, -off))
        ]
        return min(fits, key=lambda f: f.cost).x


def _validate(problem, model, n_starts, seed, init):
    if isinstance(problem, dict):
        problem = validate_range_data(problem)
    if not isinstance(problem, RangeProblem):
        raise ValueError(f"problem: expected a RangeProblem or a range data dict, got {type(problem).__name__}")
    if problem.anchors.size == 0:
        raise ValueError("problem.anchors: least squares needs at least one beacon to fix the frame")
    model = MeasurementModel() if model is None else model
    if not isinstance(model, MeasurementModel):
        raise ValueError(f"model: expected a MeasurementModel, got {type(model).__name__}")
    if model.log_readings and np.any(problem.ranges[np.isfinite(problem.ranges)] <= 0):
        raise ValueError(f"problem.ranges: a reading of 0 is impossible under the {model.kind} model")
    if isinstance(n_starts, bool) or not isinstance(n_starts, numbers.Integral) or n_starts < 1:
        raise ValueError(f"n_starts: must be a positive integer, got {n_starts!r}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise ValueError(f"seed: must be an integer, got {seed!r}")
    n = problem.n_nodes
    if isinstance(init, str):
        if init not in ("uniform", "beacons"):
            raise ValueError(f"init: must be 'uniform', 'beacons' or an (S, {n}, 2) array, got {init!r}")
    else:
        init = np.asarray(init, float)
        if init.ndim != 3 or init.shape[1:] != (n, 2) or init.shape[0] < 1 or not np.all(np.isfinite(init)):
            raise ValueError(f"init: expected a finite (S, {n}, 2) array of starts, got shape {init.shape}")
    return problem, model, init


def least_squares_localize(
    problem, model: MeasurementModel | None = None, n_starts: int = 10, seed: int = 0, *, init="uniform"
) -> LeastSquaresResult:
    """Multi-start weighted least-squares positions of the non-beacon nodes (see the module docstring).

    problem: a ``RangeProblem`` or a range data dict (validated); model: default ``gaussian_sqrt``;
    n_starts, seed: the uniform starts (``init="uniform"`` only); init: ``"uniform"``, ``"beacons"``
    or an (S, N, 2) array of starting configurations (beacon rows are ignored).
    """
    problem, model, init = _validate(problem, model, n_starts, seed, init)
    n = problem.n_nodes
    fixed = np.zeros(n, bool)
    fixed[problem.anchors] = True
    base = np.zeros((n, 2))
    base[problem.anchors] = problem.anchor_positions
    free, beacons = np.flatnonzero(~fixed), np.flatnonzero(fixed)
    res = _Residuals(model, problem.ranges, problem.directional, base, free)
    method = "lm" if res.n >= 2 * free.size else "trf"
    t0 = time.perf_counter()
    if isinstance(init, str) and init == "uniform":
        rng = np.random.default_rng(seed)
        starts = [rng.uniform(problem.area[0], problem.area[1], size=(free.size, 2)) for _ in range(n_starts)]
    elif isinstance(init, str):
        width = float(np.max(problem.area[1] - problem.area[0]))
        starts = [np.stack([res.trilaterate(problem.ranges, beacons, i, width) for i in free])]
    else:
        starts = [s[free] for s in init]
    fits = [scipy.optimize.least_squares(res, s.reshape(-1), jac=res.jacobian, method=method) for s in starts]
    runtime = time.perf_counter() - t0

    costs = np.array([float(f.cost) for f in fits])
    fitted = np.stack([res.full(f.x) for f in fits])
    best = int(np.argmin(costs))
    truth = None if problem.positions is None else np.asarray(problem.positions, float)
    return LeastSquaresResult(
        positions=fitted[best],
        cost=float(costs[best]),
        positions_per_start=fitted,
        cost_per_start=costs,
        nfev_per_start=np.array([int(f.nfev) for f in fits]),
        starts=np.stack([res.full(s) for s in starts]),
        free=free,
        runtime_s=runtime,
        truth=truth,
    )
