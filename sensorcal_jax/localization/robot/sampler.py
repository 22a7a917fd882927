"""Network localization with a mobile robot (thesis Ch.7 §3): MCMC over the path and the sensor map.

A composition of the core's pieces, not a new loop:

* the state is a ``(n_sites, site_dim, restarts)`` array for ``mcmc.single_site``; restarts
  are chains in the trailing axis;
* **odometry blocking** (§3.1, ``blocking=True``): the path is parameterised by its
  odometry increments, whitened as ``w = (inc - u) / sd``; a single-site move on
  increment ``j`` moves pose ``j`` and carries every later pose rigidly with it.  Sites
  are visited in rounds without replacement (``order="shuffle"``).  ``blocking=False``
  is single-component MH on the poses themselves (positions for the two-component
  odometry model, where the heading is the direction of travel; full poses otherwise),
  with the Jacobian of the pose-to-increment map (``-sum log translation``) so both
  parameterisations sample the same posterior (Fig. 7.14's baseline);
* **sensors** (``rao_blackwell=False``): one site per sensor, proposed from the
  linearised Gaussian of its sightings given the current path (Eq. 7.3), an
  independence proposal with its Hastings ratio; **Rao-Blackwellization**
  (``rao_blackwell=True``, §3.2, Eq. 7.4): the sensors are integrated out in closed form
  (``models.robot.rb_logmarginal``; exact for relative-pose sightings, the linearised
  range-bearing Gaussian otherwise) and drawn from their Gaussian conditional for every
  draw afterwards (the thesis' footnote to §5.2);
* **tuning** (§3.3): ``mcmc.scale_adaptation`` per site (pooled over restarts) in windows;
* **restarts** from over-dispersed starts around the optax MAP (``init_spread`` times a draw of
  the Laplace approximation there, the full Hessian of the path density), and **the stopping rule**
  of §3.4: ``mcmc.sample_until`` with max PSRF over the sensors' x and y below 1.2 (or rank-normalised
  split R-hat < 1.01).
  With Rao-Blackwellization the PSRF is taken over the sensors' conditional means;
* our addition (``block_moves > 0``, blocked and Rao-Blackwellized): whole-path moves along the
  Laplace covariance after each sweep (``mcmc.block.block_rw_step``); on a long path (over
  ``MAX_DENSE_LAPLACE`` path coordinates, e.g. a whole MRCLAM log) a draw is ``block_moves``
  preconditioned Crank-Nicolson moves around the Laplace Gaussian (``mcmc.block.block_pcn_step``,
  Cholesky factor of the Hessian, :mod:`.laplace`) and no single-site sweep, which would cost
  O(T K) per draw there.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ...io.robot import RobotLog
from ...mcmc import block, runner, single_site
from ...mcmc.adaptation import scale_adaptation
from ...mcmc.sharding import shard_axis
from ...models import robot as rm
from .laplace import MAX_DENSE_LAPLACE, laplace_draws, laplace_pcn_factors, laplace_sqrt_cov
from .optimize import map_estimate
from .posterior import RobotPosterior

__all__ = ["RobotSettings", "RobotTarget", "build_target", "model_of", "localize_robot"]


@dataclass(frozen=True)
class RobotSettings:
    blocking: bool = True
    rao_blackwell: bool = True
    n_restarts: int = 4
    tune_windows: int = 10
    window_sweeps: int = 5
    target_accept: float = 0.35
    burn_in: int = 20  # sweeps after the tuning
    stop: str = "psrf"  # or "split_rhat"
    threshold: float | None = None  # default 1.2 (psrf) / 1.01 (split_rhat)
    chunk_draws: int = 250  # draws per restart between stop-rule checks (the first check comes after these)
    max_draws: int = 4000
    thin: int = 1  # sweeps per draw
    init_spread: float = 2.0  # restarts: MAP + init_spread * (Laplace draw - MAP)
    map_optimizer: str = "lbfgs"
    map_steps: int = 2000
    max_pose_draws: int = 200  # pose draws kept per restart (evenly thinned)
    block_moves: int = 10  # per sweep: whole-path Laplace moves (0: the thesis' sampler); a long path's whole draw

    def __post_init__(self):
        for k in ("blocking", "rao_blackwell"):
            if not isinstance(getattr(self, k), bool):
                raise ValueError(f"settings.{k} must be true or false, got {getattr(self, k)!r}")
        for k, lo in (
            ("n_restarts", 2),
            ("tune_windows", 0),
            ("window_sweeps", 1),
            ("burn_in", 0),
            ("chunk_draws", 4),
            ("max_draws", 4),
            ("thin", 1),
            ("map_steps", 1),
            ("max_pose_draws", 1),
            ("block_moves", 0),
        ):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"settings.{k} must be an integer >= {lo}, got {v!r}")
        if self.max_draws < self.chunk_draws:
            raise ValueError(f"settings.max_draws ({self.max_draws}) must be >= chunk_draws ({self.chunk_draws})")
        if not 0.0 < self.target_accept < 1.0:
            raise ValueError(f"settings.target_accept must be in (0, 1), got {self.target_accept!r}")
        if (
            isinstance(self.init_spread, bool)
            or not isinstance(self.init_spread, (int, float))
            or not math.isfinite(self.init_spread)
            or self.init_spread < 0
        ):
            raise ValueError(f"settings.init_spread must be a number >= 0, got {self.init_spread!r}")
        if self.stop not in ("psrf", "split_rhat"):
            raise ValueError(f"settings.stop must be 'psrf' or 'split_rhat', got {self.stop!r}")
        try:
            runner.stop_rule(self.stop, self.threshold, chunk_draws=self.chunk_draws, max_draws=self.max_draws)
        except ValueError as e:
            raise ValueError(f"settings.threshold: {e}") from None
        if self.map_optimizer not in ("lbfgs", "adam"):
            raise ValueError(f"settings.map_optimizer must be 'lbfgs' or 'adam', got {self.map_optimizer!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def model_of(log: RobotLog, noise: rm.NoiseModel | None = None) -> rm.RobotModel:
    """The model arrays of a log, with ``noise`` or the log's own noise model."""
    if not isinstance(log, RobotLog):
        raise ValueError(f"log must be a RobotLog, got {type(log).__name__}")
    noise = noise if noise is not None else log.noise
    if noise is None:
        raise ValueError("no noise model: the log carries none, pass noise=NoiseModel(...)")
    return rm.prepare(log.odometry, log.step, log.sensor, log.z, log.kind, log.n_sensors, noise)


class RobotTarget(NamedTuple):
    """A sampler variant as the pieces ``mcmc.single_site`` and ``mcmc.runner`` take."""

    logdensity: Callable  # position (n_sites, D, *c) -> (*c,)
    algorithm: single_site.SamplingAlgorithm
    sites: jax.Array
    coord_mask: jax.Array
    scales: jax.Array  # initial proposal scale per site
    increments: Callable  # position -> (T, d, *c) increments
    extract: Callable  # state -> dict of what a draw records
    position: Callable  # (increments (T, d, *c), sensors (n, sdim, *c) | None) -> position


def _chol2(cov):
    a, b, d = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    la = jnp.sqrt(a)
    return la, b / la, jnp.sqrt(jnp.maximum(d - b * b / a, 0.0))


def _sensor_move(model: rm.RobotModel, increments, T: int, sdim: int, D: int):
    """``build_target``'s sensor move (no RB): ``(position, site, current, noise) -> (new, log_h)``."""

    def sensor_move(position, site, current, noise):
        """Eq. 7.3: the sensor's linearised Gaussian given the current path (independence proposal)."""
        cond = rm.sensor_conditional(rm.poses_from_increments(increments(position)), model)
        i = jnp.clip(site - T, 0, model.n_sensors - 1)
        mean, cov = cond[0][i], cond[1][i]  # (2, *c), (2, 2, *c)
        l11, l21, l22 = _chol2(cov[None])
        l11, l21, l22 = l11[0], l21[0], l22[0]
        new_xy = jnp.stack([mean[0] + l11 * noise[0], mean[1] + l21 * noise[0] + l22 * noise[1]])

        def logq(x):
            r0 = (x[0] - mean[0]) / l11
            r1 = (x[1] - mean[1] - l21 * r0) / l22
            return -0.5 * (r0 * r0 + r1 * r1)

        log_h = logq(current[:2]) - logq(new_xy)
        parts = [new_xy]
        if sdim == 3:
            phi, phi_sd = cond[2][i], cond[3][i]
            new_phi = rm.wrap(phi + phi_sd * noise[2])
            log_h = log_h - 0.5 * (rm.wrap(current[2] - phi) / phi_sd) ** 2 + 0.5 * (noise[2]) ** 2
            parts.append(new_phi[None])
        if D > sdim:
            parts.append(current[sdim:])
        new = jnp.concatenate(parts, axis=0)
        return new, log_h

    return sensor_move


def _target_extract(model: rm.RobotModel, increments, T: int, rao_blackwell: bool):
    """``build_target``'s extractor: poses, log density, sensors (conditional mean and covariance with RB)."""

    def extract(state):
        inc = increments(state.position)
        poses = rm.poses_from_increments(inc)
        out = {"poses": poses, "logdensity": state.logdensity}
        if rao_blackwell:
            cond = rm.sensor_conditional(poses, model)
            out["sensor"], out["sensor_cov"] = cond[0], cond[1]
        else:
            out["sensor"] = state.position[T:, :2]
        return out

    return extract


def build_target(model: rm.RobotModel, blocking: bool = True, rao_blackwell: bool = True) -> RobotTarget:
    T, d = model.odometry.shape
    n = model.n_sensors
    sdim = 3 if model.kind == "relative_pose" else 2
    u, sd = model.odometry, model.odometry_sd
    pdim = d if blocking else (2 if d == 2 else 3)
    D = pdim if rao_blackwell else max(pdim, sdim)
    unit = jnp.asarray([jnp.median(sd[:, 1])] * 2 + [jnp.median(sd[:, 0])], u.dtype)[:pdim]  # pose whitening

    def bc(a, ref):
        return a.reshape(a.shape + (1,) * (ref.ndim - a.ndim))

    def increments(position):
        p = position[:T, :pdim]
        if blocking:
            return u.reshape(u.shape + (1,) * (p.ndim - 2)) + bc(sd, p) * p
        xy = p * unit.reshape((1, -1) + (1,) * (p.ndim - 2))
        if pdim == 2:
            xy = jnp.concatenate([xy, jnp.zeros_like(xy[:, :1])], axis=1)
        poses = jnp.concatenate([jnp.zeros_like(xy[:1]), xy], axis=0)
        return rm.increments_from_poses(poses, d)

    def log_jacobian(inc):
        return 0.0 if blocking else -jnp.sum(jnp.log(inc[:, 1]), axis=0)

    def logdensity(position):
        inc = increments(position)
        if rao_blackwell:
            return rm.rb_logdensity(inc, model) + log_jacobian(inc)
        return rm.joint_logdensity(inc, position[T:, :sdim], model) + log_jacobian(inc)

    def position_of(inc, sensors=None):
        if blocking:
            p = (inc - bc(u, inc)) / bc(sd, inc)
        else:
            poses = rm.poses_from_increments(inc)[1:, :pdim]
            p = poses / unit.reshape((1, -1) + (1,) * (poses.ndim - 2))
        if p.shape[1] < D:
            p = jnp.concatenate([p, jnp.zeros((T, D - p.shape[1]) + p.shape[2:], p.dtype)], axis=1)
        if rao_blackwell:
            return p
        s = (
            sensors
            if sensors.shape[1] == D
            else jnp.concatenate(
                [sensors, jnp.zeros((n, D - sensors.shape[1]) + sensors.shape[2:], sensors.dtype)], axis=1
            )
        )
        return jnp.concatenate([p, s], axis=0)

    sensor_move = _sensor_move(model, increments, T, sdim, D)

    def fn(position, site, current, noise, aux, scale, coord_mask):
        rw = single_site.random_walk_move(current, noise, scale, coord_mask)
        zero = jnp.zeros(current.shape[1:], current.dtype)
        if rao_blackwell:
            return rw, zero, zero.astype(jnp.int32)
        is_sensor = site >= T
        new, log_h = jax.lax.cond(is_sensor, lambda: sensor_move(position, site, current, noise), lambda: (rw, zero))
        return new, log_h, jnp.broadcast_to(is_sensor.astype(jnp.int32), zero.shape)

    proposal = single_site.SiteProposal(fn, n_aux=0, n_moves=1 if rao_blackwell else 2)
    algorithm = single_site.single_site(None, logdensity, order="shuffle", proposal=proposal)
    n_sites = T if rao_blackwell else T + n
    mask = np.zeros((n_sites, D), np.float32)
    mask[:T, :pdim] = 1.0
    mask[T:, :sdim] = 1.0
    scales = jnp.full((n_sites,), 0.5, u.dtype)

    extract = _target_extract(model, increments, T, rao_blackwell)

    return RobotTarget(
        logdensity,
        algorithm,
        jnp.arange(n_sites, dtype=jnp.int32),
        jnp.asarray(mask),
        scales,
        increments,
        extract,
        position_of,
    )


def _starts(target, model, mapres, n_restarts, spread, rng, rao_blackwell, sqrt_cov):
    """Over-dispersed restarts: MAP + spread x (a Laplace draw - MAP), from the full Hessian of the path density
    (``sqrt_cov``: its eigen square root, or ``L^-T`` of its Cholesky factor on a long path)."""
    T, d = model.odometry.shape
    sd = np.asarray(model.odometry_sd)
    w_map = (mapres.increments - np.asarray(model.odometry)) / sd
    draws = laplace_draws(model, mapres.increments, n_restarts, rng, sqrt_cov)
    w = w_map[..., None] + spread * (draws - w_map[..., None])
    inc = np.asarray(model.odometry)[..., None] + sd[..., None] * w
    if d == 2:  # keep translations positive (a reversed step is another mode of the pose parameterisation)
        inc[:, 1] = np.abs(inc[:, 1])
    inc = jnp.asarray(inc, model.odometry.dtype)
    if rao_blackwell:
        return target.position(inc)
    cond = rm.sensor_conditional(rm.poses_from_increments(inc), model)
    eps = rng.standard_normal((model.n_sensors, 2, n_restarts))
    L = np.linalg.cholesky(np.moveaxis(np.asarray(cond[1]), -1, 1))  # (n, c, 2, 2)
    xy = np.asarray(cond[0]) + spread * np.einsum("ncij,njc->nic", L, eps)
    parts = [xy]
    if model.kind == "relative_pose":
        parts.append(
            (
                np.asarray(cond[2])
                + spread * np.asarray(cond[3])[:, None] * rng.standard_normal(np.asarray(cond[2]).shape)
            )[:, None]
        )
    return target.position(inc, jnp.asarray(np.concatenate(parts, axis=1), model.odometry.dtype))


def _per_restart_counts(info):
    """(accepted, proposed) per restart (the trailing chain axis), pooled over every move and site of a step: a
    sweep's SweepInfo, a block move's MoveInfo, or the (sweep, block) pair of ``sweep+rw``."""
    parts = (info,) if hasattr(info, "accepted") else tuple(info)
    a = sum(i.accepted.reshape(-1, i.accepted.shape[-1]).sum(0).astype(jnp.float32) for i in parts)
    p = sum(i.proposed.reshape(-1, i.proposed.shape[-1]).sum(0).astype(jnp.float32) for i in parts)
    return a, p


def _kernel(settings, mode):
    """The sampler's kernel ``(key, state, (scales, (model, block_args)))`` and its counts (sampling, tuning):
    the target is built from the model *argument*, so one compiled program serves every log of a shape.
    mode: "sweep" (single-site sweeps), "sweep+rw" (a sweep, then block random-walk moves along the Laplace
    square root ``block_args``) or "pcn" (a long path: only block pCN moves around the Laplace Gaussian,
    ``block_args = (center, S, W)``: a sweep costs O(T K) there).  Cached on the settings it reads: runs differing
    only in their schedule (draws, windows, stop rule) share its compiled warm-up program."""
    return _kernel_of(settings.blocking, settings.rao_blackwell, settings.block_moves, mode)


@functools.lru_cache(maxsize=16)
def _kernel_of(blocking: bool, rao_blackwell: bool, block_moves: int, mode: str):
    def kernel(key, st, params):
        scales, (model, block_args) = params
        target = build_target(model, blocking, rao_blackwell)

        def sweep(k, s, sc):
            return target.algorithm.step(k, s, sc, target.sites, target.coord_mask)

        if mode == "sweep":
            return sweep(key, st, scales)
        if mode == "pcn":
            center, S, W = block_args
            return block.block_pcn_kernel(target.logdensity, center, S, W, block_moves)(key, st, scales[-1])
        return block.sweep_then_block(sweep, block.block_rw_kernel(target.logdensity, block_args, block_moves))(
            key, st, scales
        )

    if mode == "sweep+rw":
        return kernel, block.counts, block.counts
    if mode == "pcn":

        def pcn_counts(info):
            a, p = info.accepted.reshape(1, -1).sum(-1), info.proposed.reshape(1, -1).sum(-1)
            return a.astype(jnp.float32), p.astype(jnp.float32)

        return kernel, pcn_counts, pcn_counts

    def counts(info):  # (n_moves, n_sites) accepted / proposed, pooled over restarts
        return info.accepted.sum(-1), info.proposed.sum(-1)

    return kernel, counts, runner.acceptance_counts(0, pool_axes=-1)


@functools.lru_cache(maxsize=16)
def _extractor(blocking: bool, rao_blackwell: bool):
    """``extract(state, model)``: what a draw records (the model an argument of the compiled chunk)."""

    def extract(state, model):
        return build_target(model, blocking, rao_blackwell).extract(state)

    return extract


def _initial_scales(mode, target, model, mapres, sqrt_cov, whiten):
    """The kernel's initial scales and its extra arguments (model, the block move's factors) for ``mode``."""
    T, d = model.odometry.shape
    dt = model.odometry.dtype
    if mode == "sweep+rw":
        rw_scale = jnp.asarray([2.38 / math.sqrt(T * d)], dt)
        return jnp.concatenate([target.scales, rw_scale]), (model, jnp.asarray(sqrt_cov, dt))
    if mode == "pcn":  # scale: beta
        start = target.position(jnp.asarray(mapres.increments, dt))
        return jnp.asarray([0.5], dt), (model, (start, jnp.asarray(sqrt_cov, dt), jnp.asarray(whiten, dt)))
    return target.scales, (model, None)


def _acceptance(mode, until):
    """(per-site acceptance rates, the block move's rate or None) of a ``sample_until`` run."""
    acc, prop = (np.asarray(x) for x in until.stats)
    rates = acc / np.maximum(prop, 1)
    if mode == "sweep":
        return rates, None
    return (rates[None, :-1] if mode == "sweep+rw" else np.zeros((1, 0))), float(rates[-1])


def _n_proposals(settings, mode, n_chunks: int, n_sites: int) -> int:
    """Proposals made per restart: every sweep of tuning, burn-in and the ``n_chunks`` chunks of draws."""
    s = settings
    sweeps = s.tune_windows * s.window_sweeps + s.burn_in + n_chunks * s.chunk_draws * s.thin
    per_sweep = {"sweep": n_sites, "sweep+rw": n_sites + s.block_moves, "pcn": s.block_moves}[mode]
    return sweeps * per_sweep


def localize_robot(
    log: RobotLog,
    settings: RobotSettings = RobotSettings(),
    noise: rm.NoiseModel | None = None,
    seed: int = 0,
    progress: Callable | None = None,
    map_result=None,
):
    """Sample p(map, path | z, u) with the Ch.7 MCMC; returns a :class:`RobotPosterior`.

    progress(n_draws, value): called after every chunk of draws with the stop rule's current value.
    map_result: a :class:`MAPResult` to start from (computed here when None)."""
    if not isinstance(settings, RobotSettings):
        raise ValueError(f"settings must be a RobotSettings, got {type(settings).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    t0 = time.perf_counter()
    model = model_of(log, noise)
    mapres = map_result if map_result is not None else map_estimate(model, settings.map_optimizer, settings.map_steps)
    target = build_target(model, settings.blocking, settings.rao_blackwell)
    T, d = model.odometry.shape
    dense = T * d <= MAX_DENSE_LAPLACE
    blockable = settings.block_moves > 0 and settings.blocking and settings.rao_blackwell
    mode = "sweep" if not blockable else ("sweep+rw" if dense else "pcn")
    whiten = None
    if dense:
        sqrt_cov = laplace_sqrt_cov(model, mapres.increments)
    else:
        sqrt_cov, whiten, _ = laplace_pcn_factors(model, mapres.increments)
    rng = np.random.default_rng(seed)
    pos0 = _starts(
        target, model, mapres, settings.n_restarts, settings.init_spread, rng, settings.rao_blackwell, sqrt_cov
    )
    state = target.algorithm.init(pos0)  # several devices: the restarts (trailing axis) split over them
    state = shard_axis(state, -1, size=settings.n_restarts, what="the robot restarts (n_restarts)")
    sites = target.sites
    kernel, counts, tune_counts = _kernel(settings, mode)
    scales0, extra = _initial_scales(mode, target, model, mapres, sqrt_cov, whiten)
    tuning = (
        runner.Tuning(
            scale_adaptation(target=settings.target_accept), settings.tune_windows, settings.window_sweeps, tune_counts
        )
        if settings.tune_windows
        else None
    )
    key = jax.random.PRNGKey(seed)
    k_run, k_draw = jax.random.split(key)
    state, scales, _ = runner.warm_up(kernel, k_run, state, scales0, tuning, settings.burn_in, extra)
    if mode == "pcn":
        scales = jnp.minimum(scales, 1.0)  # beta: the tuning may push it past 1 (the move clips it there)
    rule = runner.stop_rule(
        settings.stop,
        settings.threshold,
        select=lambda d: runner.chains_last(d["sensor"]),
        chunk_draws=settings.chunk_draws,
        max_draws=settings.max_draws,
    )
    until = runner.sample_until(
        kernel,
        k_draw,
        state,
        (scales, extra),
        rule,
        thin=settings.thin,
        counts=counts,
        extract=_extractor(settings.blocking, settings.rao_blackwell),
        callback=progress,
        extract_args=model,
        draw_counts=_per_restart_counts,
    )
    d_acc, d_prop = (np.asarray(x, float) for x in until.draw_stats)  # (draws, restarts)
    draw_rate = np.where(d_prop > 0, d_acc / np.maximum(d_prop, 1.0), np.nan)
    rates, block_rate = _acceptance(mode, until)
    return RobotPosterior.from_draws(
        log=log,
        noise=noise if noise is not None else log.noise,
        settings=settings,
        draws=until.draws,
        map_result=mapres,
        psrf_trace=until.values,
        converged=until.converged,
        n_proposals=_n_proposals(settings, mode, len(until.values), int(sites.shape[0])),
        runtime_s=time.perf_counter() - t0,
        scales=np.asarray(scales),
        acceptance=rates,
        block_acceptance=block_rate,
        seed=seed,
        draw_acceptance=draw_rate.T,
    )
