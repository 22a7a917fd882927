"""Range-only robot logs end to end (Ch.7 with UWB / time-of-flight beacons): model choice, mode, sampler, scores.

``localize_range_robot(log, noise, settings)``:

1. the log in the model's form (:mod:`sensorcal_jax.models.robot_range`: keyframed odometry, ranges);
2. starts from nothing (``range_map.starts``: the dead-reckoned path with the profiled heading bias, beacons
   multilaterated from it, over-dispersed copies);
3. every candidate noise model's mode (``range_map.fit_map``) and Laplace evidence; the best evidence is the
   model used (no truth anywhere; the table is in the summary);
4. the sampler (``range_sampler.run_sampler``) on that model;
5. :class:`RangeRobotPosterior`: the path (every pose, start included, in the log's own frame), beacons,
   offsets and globals, with scores against the truth where the log carries one.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from ...io.robot import RobotLog
from ...models import robot_range as rr
from ...models.robot import NoiseModel
from . import range_map
from .range_sampler import RangeSamplerSettings, run_sampler

__all__ = ["RangeOnlySettings", "RangeRobotPosterior", "localize_range_robot", "align", "DEFAULT_CANDIDATES"]

DEFAULT_CANDIDATES = tuple(v.name for v in rr.VARIANTS)


@dataclass(frozen=True)
class RangeOnlySettings:
    """keyframe_rows: odometry rows per keyframe at least (``models.robot_range.keyframes``); candidates: the
    noise models the evidence chooses from (``NOISE+ODOMETRY[+offsets][+bias][+scale][+correlated]``);
    n_starts: starts of the first candidate's mode search (later candidates start from the best mode so far);
    prior: ``models.robot_range.RangePrior`` keys; sampler: ``RangeSamplerSettings`` keys."""

    keyframe_rows: int = 30
    candidates: tuple = DEFAULT_CANDIDATES
    n_starts: int = 2
    prior: dict = field(default_factory=dict)
    sampler: dict = field(default_factory=dict)

    def __post_init__(self):
        rr.keyframes([0], 0, self.keyframe_rows)  # validates keyframe_rows
        if isinstance(self.candidates, str) or not self.candidates:
            raise ValueError("range_only.candidates must be a non-empty list of variant names")
        object.__setattr__(self, "candidates", tuple(rr.RangeVariant.parse(c).name for c in self.candidates))
        if isinstance(self.n_starts, bool) or not isinstance(self.n_starts, int) or self.n_starts < 1:
            raise ValueError(f"range_only.n_starts must be a positive integer, got {self.n_starts!r}")
        try:
            rr.RangePrior(**dict(self.prior))
            RangeSamplerSettings(**dict(self.sampler))
        except TypeError as e:
            raise ValueError(f"range_only: {e}") from None

    @property
    def range_prior(self) -> rr.RangePrior:
        return rr.RangePrior(**dict(self.prior))

    @property
    def sampler_settings(self) -> RangeSamplerSettings:
        return RangeSamplerSettings(**dict(self.sampler))


def align(est, truth):
    """Rotation R and translations (ce, ct) that best map est (N, 2) onto truth (N, 2): x -> (x - ce) R^T + ct."""
    ce, ct = est.mean(0), truth.mean(0)
    U, _, Vt = np.linalg.svd((est - ce).T @ (truth - ct))
    d = np.sign(np.linalg.det(U @ Vt))
    R = (U @ np.diag([1.0, d]) @ Vt).T
    return R, ce, ct


def _full_path(log: RobotLog, kfs, kf_poses, bias: float):
    """Every pose (T + 1, 3): each keyframe pose composed with the rows' measured motion (heading bias added)."""
    u = np.asarray(log.odometry, float).copy()
    u[:, -1 if u.shape[1] > 2 else 0] += bias
    rel, Q = rr._row_motion(u, np.ones_like(u))
    out = np.zeros((log.n_steps + 1, 3))
    ends = list(kfs[1:]) + [log.n_steps]
    for k, (a, b) in enumerate(zip(kfs, ends)):
        _, _, run = rr.compose_rows(rel[a:b], Q[a:b])
        x, y, h = kf_poses[k]
        c, s = np.cos(h), np.sin(h)
        out[a : b + 1] = np.c_[x + c * run[:, 0] - s * run[:, 1], y + s * run[:, 0] + c * run[:, 1], h + run[:, 2]]
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out


@dataclass
class RangeRobotPosterior:
    """Draws of a range-only log's posterior and what a user reads from them (``summary()``)."""

    log: RobotLog
    variant: rr.RangeVariant
    evidence: dict  # variant name -> Laplace log evidence
    theta: np.ndarray  # (chain, draw, dim)
    keyframes: np.ndarray  # pose indices
    data: rr.RangeData
    run: object  # range_sampler.RangeRun
    runtime_s: float
    map_theta: np.ndarray

    @property
    def flat(self) -> np.ndarray:
        return self.theta.reshape(-1, self.theta.shape[-1])

    @functools.cached_property
    def parts(self) -> rr.Parts:
        """The draws' parts (derived once from ``theta``)."""
        return rr.unpack(jnp.asarray(self.flat, jnp.float32), self.data)

    @functools.cached_property
    def keyframe_draws(self) -> np.ndarray:
        """(draws, Tk + 1, 3) keyframe poses (derived once)."""
        p = self.parts
        return np.asarray(_keyframe_poses(p.w, p.bias, self.data), float)

    @functools.cached_property
    def path_mean(self) -> np.ndarray:
        """(T + 1, 3) every pose of the mean path (derived once)."""
        kp = self.keyframe_draws
        mean = kp.mean(0)
        mean[:, 2] = np.arctan2(np.sin(kp[..., 2]).mean(0), np.cos(kp[..., 2]).mean(0))
        return _full_path(self.log, self.keyframes, mean, float(np.mean(self.parts.bias)) / float(self.data.rows))

    def summary(self) -> dict:
        p = self.parts
        m = np.asarray(p.m, float)
        ids = [str(i) for i in self.log.sensor_ids]
        path = self.path_mean
        s = {
            "kind": "range",
            "variant": self.variant.name,
            "evidence": {k: round(v, 2) for k, v in self.evidence.items()},
            "n_draws": int(self.flat.shape[0]),
            "max_split_rhat": float(self.run.rhat_trace[-1]) if self.run.rhat_trace else None,
            "converged": self.run.converged,
            "acceptance": self.run.acceptance,
            "runtime_s": round(self.runtime_s, 2),
            "n_keyframes": int(len(self.keyframes)),
            "sensor_mean": {i: m[:, j].mean(0).tolist() for j, i in enumerate(ids)},
            "sensor_cov": {i: np.cov(m[:, j].T).tolist() for j, i in enumerate(ids)},
            "path_mean": path.tolist(),
            "range_sigma": _ms(np.exp(np.asarray(p.log_sigma, float))),
            "odometry_scale": float(np.exp(np.mean(np.asarray(p.log_scale, float)))),
            "heading_bias": _ms(np.asarray(p.bias, float) / float(self.data.rows)),  # rad per odometry row
            "range_scale": _ms(1.0 + rr.KAPPA_UNIT * np.asarray(p.kappa, float)) if self.variant.scale else None,
            "range_corr_rows": _ms(np.exp(np.asarray(p.log_tau, float))) if self.variant.correlated else None,
        }
        if self.variant.offsets:
            b = np.asarray(p.b, float)
            s["range_offset"] = {i: _ms(b[:, j]) for j, i in enumerate(ids)}
        if self.log.truth_poses is not None and self.log.truth_sensors is not None:
            s.update(self.scores(path, m))
        return s

    def scores(self, path, m) -> dict:
        """ATE of the path aligned to the truth (rotation + translation), beacons' RMSE in that alignment, and
        95% coverage of the beacons and of the keyframe poses (their draws' covariances, rotated alike)."""
        truth = np.asarray(self.log.truth_poses, float)
        R, ce, ct = align(path[:, :2], truth[:, :2])
        to_truth = lambda x: (x - ce) @ R.T + ct
        ate = float(np.sqrt(np.mean(np.sum((to_truth(path[:, :2]) - truth[:, :2]) ** 2, 1))))
        tb = np.asarray(self.log.truth_sensors, float)[:, :2]
        bm = to_truth(m.mean(0))
        rmse = float(np.sqrt(np.mean(np.sum((bm - tb) ** 2, 1))))
        chi95 = 5.991464547107979
        inside_b = [_inside(to_truth(m[:, j]), tb[j], chi95) for j in range(len(tb))]
        kp = self.keyframe_draws[:, 1:, :2]  # pose 0 is fixed
        tk = truth[self.keyframes[1:], :2]
        kp_t = to_truth(kp.reshape(-1, 2)).reshape(kp.shape)
        inside_p = [_inside(kp_t[:, k], tk[k], chi95) for k in range(kp.shape[1])]
        return {
            "ate": round(ate, 4),
            "sensor_rmse": round(rmse, 4),
            "sensor_error": {
                str(i): round(float(e), 4) for i, e in zip(self.log.sensor_ids, np.linalg.norm(bm - tb, axis=1))
            },
            "coverage_95_sensors": float(np.mean(inside_b)),
            "n_sensors_inside_95": int(np.sum(inside_b)),
            "coverage_95_poses": float(np.mean(inside_p)),
        }


_keyframe_poses = jax.jit(rr.keyframe_poses)  # compiled once per shape, not once per call


def _inside(draws, point, chi2) -> bool:
    mu = draws.mean(0)
    C = np.cov(draws.T) + 1e-12 * np.eye(2)
    d = point - mu
    return bool(d @ np.linalg.solve(C, d) <= chi2)


def _ms(v) -> dict:
    return {"mean": float(np.mean(v)), "sd": float(np.std(v))}


def localize_range_robot(log: RobotLog, noise: NoiseModel, settings: RangeOnlySettings = RangeOnlySettings(), seed=0):
    """Sample a range-only log's posterior (see the module docstring); returns a :class:`RangeRobotPosterior`."""
    if not isinstance(log, RobotLog) or log.kind != "range":
        raise ValueError("localize_range_robot takes a RobotLog of kind 'range'")
    if not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    t0 = time.perf_counter()
    prior = settings.range_prior
    data, kfs = rr.build_data(log, noise, settings.keyframe_rows, prior)
    rng = np.random.default_rng(seed)
    starts = range_map.starts(data, settings.n_starts, rng, prior)
    evidence, fits = {}, {}
    best_theta = None
    for name in settings.candidates:
        variant = rr.RangeVariant.parse(name)
        if best_theta is None:
            fit, _ = range_map.best_fit(data, variant, prior, starts)
        else:
            fit = range_map.fit_map(data, variant, prior, best_theta)
        lap = range_map.laplace(data, variant, prior, fit.theta)
        evidence[name] = lap.log_evidence
        fits[name] = (fit, lap)
        if best_theta is None or lap.log_evidence >= max(evidence.values()):
            best_theta = fit.theta
    chosen = max(evidence, key=evidence.get)
    fit, lap = fits[chosen]
    variant = rr.RangeVariant.parse(chosen)
    run = run_sampler(data, variant, prior, fit.theta, lap.cov, settings.sampler_settings, seed=seed)
    return RangeRobotPosterior(
        log, variant, evidence, run.theta, kfs, data, run, time.perf_counter() - t0, np.asarray(fit.theta)
    )
