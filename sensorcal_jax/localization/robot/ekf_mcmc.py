"""The MCMC-corrected EKF (thesis Ch.7 §4, Fig. 7.3; measured in Fig. 7.16): a composition of existing pieces.

The EKF (:mod:`.ekf`) runs along the log; after step ``t = every_k, 2 every_k, ...`` (``t <= T``) the Ch.7
MCMC (the kernel :mod:`.sampler` composes: odometry-blocked, Rao-Blackwellized single-site sweeps plus the
whole-path Laplace block move, here run by ``mcmc.runner.run``) is run on the log so far (odometry into poses
``1..t``, the sightings at poses ``0..t``), bootstrapped with the filter's path and "only run until shortly
after the probability of the samples levels off"; its *final sample* replaces the EKF mean (the current pose
and every sensor seen so far), the covariance is kept (the thesis corrects the mean only), and the EKF
continues.

Choices (the thesis gives the idea, not these details):

* **The path the MCMC starts from.**  The EKF keeps only the current pose, so the filter's path is the pose
  it held at each step: the last correction's path up to that correction, then the filtered poses since.
  ``settings.init_spread = 0`` (:data:`DEFAULT_SETTINGS`): every chain starts exactly there ("bootstrapped
  with the EKF mean"); a larger value over-disperses the starts around it (Laplace draws, as the sampler's
  restarts around its MAP).
* **How long.**  In windows of ``settings.window_sweeps`` sweeps: ``settings.tune_windows`` tuning windows,
  then a burn-in until a window does not raise the chains' mean log density of the prefix (``runner.Plateau``
  over windows, at most ``settings.burn_in`` sweeps: one sweep's rise is often below its noise while the
  chains still climb), then ``settings.max_draws`` draws every ``settings.thin`` windows ("shortly after";
  the last draw is the final sample).  ``chunk_draws``, ``stop`` and ``threshold`` are not used.
* **The final sample.**  Of the ``n_restarts >= 2`` chains' last draws, the one with the highest prefix log
  density (the MCMC used "as an optimizer"); its sensors are the Gaussian conditional means given its path
  (``models.robot.sensor_conditional``; relative pose: orientations too).  A single draw carries the
  posterior's spread: while that is wide (early in a path) it lies further from the truth than the EKF mean
  (the 30 fig7_16.yaml logs at step 20, from the EKF path: a draw 0.58 m, EKF 0.50 m, posterior mean 0.39 m).
* **One compiled program per log shape.**  Every prefix is *padded* to one shape (a fresh prefix length would
  cost a compile, about a minute on 2 cores): ``T + 1`` odometry rows, ``K + n + 1`` sightings, ``n + 1``
  sensors.  Padding rows are a dummy motion ``(0, 1 m[, 0])``; every padding sighting is made at the last
  pose, of a sensor not yet seen (one each) or of a phantom sensor ``n``.  A sensor whose sightings all come
  from one pose has a constant Rao-Blackwellized marginal, and a padding increment enters only its own
  odometry factor, so the padded posterior is the prefix's times independent standard normals on the
  whitened padding increments (exact; they start in that law, and the prefix log density leaves them out).
* **The error trace** (truth known in the start frame): at each step the mean Euclidean error (m) of the
  sensors seen so far (Eq. 6.3's measure on the filter's mean), after the correction at a correction step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ...io.robot import RobotLog
from ...mcmc import runner
from ...mcmc.adaptation import scale_adaptation
from ...models import robot as rm
from .ekf import EKFResult, EKFState, ekf_init, ekf_localize, ekf_replace_mean, ekf_run, filter_arrays, resolve_noise
from .laplace import MAX_DENSE_LAPLACE, laplace_draws, laplace_sqrt_cov
from .sampler import RobotSettings, build_target, model_of
from .sampler import _kernel as robot_kernel

__all__ = ["DEFAULT_SETTINGS", "CorrectedEKFResult", "corrected_ekf", "padded_prefix", "sensor_error_trace"]

# a short MCMC per correction from the filter's path: 2 chains, windows of 5 sweeps: 4 tuning windows, a burn-in
# until a window does not raise the log density (at most 200 sweeps), then 4 draws a window apart (the last: the
# final sample); RobotSettings asks max_draws >= 4
DEFAULT_SETTINGS = RobotSettings(
    n_restarts=2, tune_windows=4, window_sweeps=5, burn_in=200, chunk_draws=4, max_draws=4, init_spread=0.0
)


@dataclass(frozen=True)
class CorrectedEKFResult:
    """The corrected filter's final estimate and history (NumPy), the plain EKF on the same log, and counts."""

    sensor_mean: np.ndarray  # (n, 2) final
    sensor_cov: np.ndarray  # (n, 2, 2) final (the EKF's covariance: only the mean is corrected)
    state: EKFState  # final joint mean and covariance
    pose_mean: np.ndarray  # (T + 1, 3) the pose the filter held after each step (post-correction)
    path: np.ndarray  # (T + 1, 3) the final path: the last correction's path, then the filter's poses
    sensor_mean_history: np.ndarray  # (T + 1, n, 2), post-correction at correction steps
    seen_history: np.ndarray  # (T + 1, n) bool
    every_k: int
    correction_steps: tuple  # the steps after which the MCMC corrected the mean
    corrections: tuple  # per correction: dict(step, chain, logdensity_start / _first_draw / _final, runtime_s)
    error_trace: np.ndarray | None  # (T + 1,) mean sensor error (m) per step; None without start-frame truth
    ekf: EKFResult  # the plain EKF on the same log
    ekf_error_trace: np.ndarray | None
    runtime_s: float  # the corrected filter (EKF windows + MCMC runs)
    mcmc_runtime_s: float
    ekf_runtime_s: float  # the plain EKF
    settings: RobotSettings

    def __repr__(self) -> str:
        return (
            f"CorrectedEKFResult({self.sensor_mean.shape[0]} sensors, {self.path.shape[0] - 1} steps, every "
            f"{self.every_k}: {len(self.correction_steps)} corrections, {self.runtime_s:.1f} s)"
        )

    @property
    def n_corrections(self) -> int:
        return len(self.correction_steps)

    @property
    def final_error(self) -> float | None:
        return None if self.error_trace is None else float(self.error_trace[-1])

    @property
    def ekf_final_error(self) -> float | None:
        return None if self.ekf_error_trace is None else float(self.ekf_error_trace[-1])


def sensor_error_trace(log: RobotLog, sensor_mean_history, seen_history) -> np.ndarray | None:
    """(T + 1,) mean Euclidean error (m) over the sensors seen by each step (NaN before any); None unless
    the log's truth is in the start frame."""
    if log.truth_sensors is None or log.truth_frame != "start":
        return None
    err = np.linalg.norm(np.asarray(sensor_mean_history, float) - np.asarray(log.truth_sensors, float)[:, :2], axis=-1)
    seen = np.asarray(seen_history, bool)
    with np.errstate(invalid="ignore"):
        return np.where(seen.any(1), np.sum(err * seen, 1) / np.maximum(seen.sum(1), 1), np.nan)


def padded_prefix(log: RobotLog, t: int) -> RobotLog:
    """The log through pose ``t`` padded to one shape per log (see the module docstring): ``T + 1`` odometry
    rows, ``K + n + 1`` sightings, sensors ``0..n-1`` as in ``log`` plus a phantom sensor ``n``."""
    T, K, n = log.n_steps, log.n_sightings, log.n_sensors
    if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or not 1 <= t <= T:
        raise ValueError(f"t must be an integer in [1, {T}], got {t!r}")
    u = np.asarray(log.odometry, float)
    dummy = np.zeros((T + 1 - t, u.shape[1]))
    dummy[:, 1] = 1.0
    rows = np.flatnonzero(np.asarray(log.step) <= t)
    unseen = np.setdiff1d(np.arange(n), np.asarray(log.sensor)[rows])
    n_pad = K + n + 1 - rows.size
    pad_sensor = np.concatenate([unseen, np.full(n_pad - unseen.size, n)])
    pad_z = np.zeros((n_pad, log.z.shape[1]))
    pad_z[:, 0] = 1.0  # range 1 m, bearing 0 / (dx, dy, dtheta) = (1, 0, 0)
    return replace(
        log,
        odometry=np.concatenate([u[:t], dummy]),
        step=np.concatenate([np.asarray(log.step)[rows], np.full(n_pad, T + 1)]),
        sensor=np.concatenate([np.asarray(log.sensor)[rows], pad_sensor]).astype(int),
        z=np.concatenate([np.asarray(log.z, float)[rows], pad_z]),
        sensor_ids=tuple(log.sensor_ids) + ("__phantom__",),
        truth_sensors=None,
        truth_poses=None,
        dropped={},
        source=f"padded prefix through pose {t} of {log.source}",
    )


def _kernel(settings, model, sqrt_cov):
    """``robot.localize_robot``'s kernel (odometry-blocked Rao-Blackwellized sweeps, then ``block_moves``
    whole-path moves along ``sqrt_cov`` when given) as ``(key, state, scales)``, with its tuning counts."""
    kernel, _, tune_counts = robot_kernel(settings, "sweep" if sqrt_cov is None else "sweep+rw")
    return (lambda k, st, sc: kernel(k, st, (sc, (model, sqrt_cov)))), tune_counts


@partial(jax.jit, static_argnums=(0,))
def _short_mcmc(settings, key, w0, model, sqrt_cov, pad):
    """One ``runner.run`` (compiled once per shape) in windows of ``settings.window_sweeps`` sweeps: the tuning
    windows, a burn-in until a window does not raise the chains' mean log density of the *prefix* (the padded
    density less the padding increments' standard normals; ``runner.Plateau``, at most ``settings.burn_in``
    sweeps), then ``settings.max_draws`` draws every ``settings.thin`` windows.  Returns the last draw of every
    chain and the traces."""
    T, d = w0.shape[:2]
    target = build_target(model, True, True)
    kernel, counts = _kernel(settings, model, sqrt_cov)
    window = lambda k, st, sc: runner.run_steps(kernel, k, st, sc, settings.window_sweeps, counts)
    same = lambda c: c
    scales0 = target.scales
    if sqrt_cov is not None:
        scales0 = jnp.concatenate([scales0, jnp.full((1,), 2.38 / math.sqrt(T * d), scales0.dtype)])
    prefix_lp = lambda st: st.logdensity + 0.5 * jnp.sum(pad[:, :, None] * st.position[:T, :d] ** 2, axis=(0, 1))
    score = lambda st: jnp.mean(prefix_lp(st))
    tuning = (
        runner.Tuning(scale_adaptation(target=settings.target_accept), settings.tune_windows, 1, same)
        if settings.tune_windows
        else None
    )
    n_burn = settings.burn_in // settings.window_sweeps
    extract = lambda st: {"poses": rm.poses_from_increments(target.increments(st.position)), "lp": prefix_lp(st)}
    state0 = target.algorithm.init(w0)
    res = runner.run(
        window,
        key,
        state0,
        scales0,
        n_draws=settings.max_draws,
        thin=settings.thin,
        burn_in=runner.Plateau(min(1, n_burn), n_burn, score),
        tuning=tuning,
        counts=same,
        extract=extract,
        trace_fn=score,
    )
    poses = res.draws["poses"][-1]
    acc, prop = res.stats
    return {
        "poses": poses,
        "sensors": _sensors(poses, model),
        "lp": res.draws["lp"],
        "lp0": score(state0),
        "tune_trace": res.tune_trace,
        "burn_in_sweeps": res.n_burnin * settings.window_sweeps,
        "acceptance": jnp.sum(acc) / jnp.sum(prop),
    }


def _correct(log, noise, settings, path, t, seed):
    """One short MCMC on the padded prefix through pose ``t``, started from ``path`` (t + 1, 3): the final
    sample's poses (t + 1, 3), sensors (n, q), and a record of the run."""
    t_start = time.perf_counter()
    padded = padded_prefix(log, t)
    model = model_of(padded, noise)
    T1, d = padded.odometry.shape
    u, sd = np.asarray(model.odometry, float), np.asarray(model.odometry_sd, float)
    inc = np.concatenate([np.asarray(rm.increments_from_poses(jnp.asarray(path, jnp.float32), d)), u[t:]])
    dense = T1 * d <= MAX_DENSE_LAPLACE
    sqrt_cov = (
        laplace_sqrt_cov(model, inc) if dense and (settings.block_moves > 0 or settings.init_spread > 0) else None
    )
    rng = np.random.default_rng(seed)
    w = np.repeat(((inc - u) / sd)[..., None], settings.n_restarts, axis=-1)
    if settings.init_spread > 0 and dense:  # over-dispersed around the filter's path (as robot._starts)
        w = w + settings.init_spread * (laplace_draws(model, inc, settings.n_restarts, rng, sqrt_cov) - w)
        if d == 2:
            w[:, 1] = (np.abs(u[:, 1, None] + sd[:, 1, None] * w[:, 1]) - u[:, 1, None]) / sd[:, 1, None]
    w[t:] = rng.standard_normal(w[t:].shape)  # the padding starts in its (independent) stationary law
    pad = np.zeros((T1, d), np.float32)
    pad[t:] = 1.0
    dt = model.odometry.dtype
    out = _short_mcmc(
        settings,
        jax.random.PRNGKey(seed),
        jnp.asarray(w, dt),
        model,
        jnp.asarray(sqrt_cov, dt) if sqrt_cov is not None and settings.block_moves > 0 else None,
        jnp.asarray(pad),
    )
    out = jax.tree_util.tree_map(np.asarray, out)
    c = int(np.argmax(out["lp"][-1]))
    rec = {
        "step": int(t),
        "chain": c,
        "logdensity_start": float(out["lp0"]),
        "logdensity_after_tuning": float(out["tune_trace"][-1]) if out["tune_trace"].size else None,
        "burn_in_sweeps": int(out["burn_in_sweeps"]),
        "logdensity_first_draw": float(out["lp"][0].mean()),
        "logdensity_final": float(out["lp"][-1, c]),
        "acceptance": float(out["acceptance"]),
        "runtime_s": time.perf_counter() - t_start,
    }
    return out["poses"][: t + 1, :, c].astype(float), out["sensors"][: log.n_sensors, :, c].astype(float), rec


def _sensors(poses, model):
    cond = rm.sensor_conditional(poses, model)
    return cond[0] if model.kind != "relative_pose" else jnp.concatenate([cond[0], cond[2][:, None]], axis=1)


def corrected_ekf(
    log: RobotLog,
    every_k: int,
    settings: RobotSettings = DEFAULT_SETTINGS,
    noise: rm.NoiseModel | None = None,
    seed: int = 0,
) -> CorrectedEKFResult:
    """Run the MCMC-corrected EKF over ``log`` (module docstring); the MCMC of the ``j``-th correction
    (``j = 0, 1, ...``) uses seed ``seed * 1009 + j``.  ``every_k > T``: no correction, the plain EKF."""
    noise = resolve_noise(log, noise)
    if isinstance(every_k, bool) or not isinstance(every_k, (int, np.integer)) or every_k < 1:
        raise ValueError(f"every_k must be a positive integer, got {every_k!r}")
    if not isinstance(settings, RobotSettings):
        raise ValueError(f"settings must be a RobotSettings, got {type(settings).__name__}")
    for k in ("blocking", "rao_blackwell"):
        if not getattr(settings, k):
            raise ValueError(
                f"settings.{k} must be true: the correction runs the odometry-blocked, "
                f"Rao-Blackwellized sampler (the padding is exact for it)"
            )
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    t_ekf = time.perf_counter()
    plain = ekf_localize(log, noise)
    t_ekf = time.perf_counter() - t_ekf

    t0 = time.perf_counter()
    arrays = filter_arrays(log, noise)
    T, n = arrays.n_steps, arrays.n_sensors
    steps = tuple(range(int(every_k), T + 1, int(every_k)))
    state = ekf_init(arrays)
    pose_mean, path = np.zeros((T + 1, 3)), np.zeros((T + 1, 3))
    s_hist, seen_hist = np.zeros((T + 1, n, 2)), np.zeros((T + 1, n), bool)
    records, mcmc_s, start = [], 0.0, 0
    for j, stop in enumerate(steps + (T,)):
        if stop >= start:  # steps [start, stop]
            state, h = ekf_run(arrays, state, start, stop - start + 1)
            pose_mean[start : stop + 1] = path[start : stop + 1] = np.asarray(h.pose_mean)
            s_hist[start : stop + 1], seen_hist[start : stop + 1] = np.asarray(h.sensor_mean), np.asarray(h.seen)
        if j == len(steps):
            break
        tc = time.perf_counter()
        poses, sensors, rec = _correct(log, noise, settings, path[: stop + 1], stop, int(seed) * 1009 + j)
        mcmc_s += time.perf_counter() - tc
        state = ekf_replace_mean(arrays, state, pose=poses[-1], sensors=sensors)
        path[: stop + 1] = poses
        pose_mean[stop] = np.asarray(state.mean[:3])
        s_hist[stop] = np.where(seen_hist[stop][:, None], sensors[:, :2], 0.0)
        records.append(rec)
        start = stop + 1
    runtime = time.perf_counter() - t0
    q = arrays.q
    idx = 3 + q * np.arange(n)[:, None] + np.arange(2)
    cov = np.asarray(state.cov)
    return CorrectedEKFResult(
        sensor_mean=s_hist[-1].copy(),
        sensor_cov=cov[idx[:, :, None], idx[:, None, :]],
        state=state,
        pose_mean=pose_mean,
        path=path,
        sensor_mean_history=s_hist,
        seen_history=seen_hist,
        every_k=int(every_k),
        correction_steps=steps,
        corrections=tuple(records),
        error_trace=sensor_error_trace(log, s_hist, seen_hist),
        ekf=plain,
        ekf_error_trace=sensor_error_trace(log, plain.sensor_mean_history, plain.seen_history),
        runtime_s=runtime,
        mcmc_runtime_s=mcmc_s,
        ekf_runtime_s=t_ekf,
        settings=settings,
    )
