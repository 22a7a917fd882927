"""The Ch.7 sampler (localization.robot), its MAP (localization.robot.optimize) and its result (RobotPosterior).

The correctness check: on a tiny relative-pose log (2 sensors, 3 steps, moderate noise, sim seed 0) the RB
conditional is exact, so the sensors' posterior mean and variance are E_path[conditional mean] and
E_path[conditional variance] + Var_path[conditional mean] over the 6-D path posterior, which is integrated by
importance sampling from a Gaussian (1.2 x the Laplace sds at the mode; 2e5 draws, effective sample size
~1e5; the reference's Monte Carlo error is computed from the weights and enters every tolerance).
The samplers' errors are ESS-based (``mcmc.ess``, bulk) and every comparison is
|MCMC - reference| < Z * sqrt(se_mcmc^2 + se_ref^2), Z = 4 (8 or 16 comparisons per variant).
"""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from summary_keys import ROBOT_SUMMARY_KEYS

from sensorcal_jax.io.robot import RobotLog
from sensorcal_jax.localization.robot.optimize import map_estimate
from sensorcal_jax.localization.robot.sampler import RobotSettings, build_target, localize_robot, model_of
from sensorcal_jax.mcmc import ess, psrf
from sensorcal_jax.models import robot as rm
from sensorcal_jax.models import robot_reference as ref
from sensorcal_jax.sim import simulate_robot

Z = 4.0


@pytest.fixture(scope="module")
def tiny_log():
    return simulate_robot(n_sensors=2, n_steps=3, noise="moderate", kind="relative_pose", seed=0)


@pytest.fixture(scope="module")
def tiny_map(tiny_log):
    """The MAP every run below starts from (map_result=: one MAP solve for the module, not one per run)."""
    return map_estimate(model_of(tiny_log), "lbfgs")


def _model64(log):
    return rm.prepare(log.odometry, log.step, log.sensor, log.z, log.kind, log.n_sensors, log.noise, dtype=jnp.float64)


# the model an argument, not a closure constant: one program per model shape for every Newton solve here
_rb_grad, _rb_hessian = jax.jit(jax.grad(rm.rb_logdensity)), jax.jit(jax.hessian(rm.rb_logdensity))
_rb_logdensity = jax.jit(rm.rb_logdensity)


def _newton_mode(model, x0, iters=50):
    """Maximum of rm.rb_logdensity(., model) (float64) by Newton from x0 (T, d); returns mode, Hessian."""
    x = jnp.asarray(x0)
    for _ in range(iters):
        gr = np.asarray(_rb_grad(x, model)).ravel()
        Hm = np.asarray(_rb_hessian(x, model)).reshape(gr.size, gr.size)
        step = np.linalg.solve(Hm, gr).reshape(x.shape)
        x = x - step
        if np.max(np.abs(step)) < 1e-13:
            break
    Hm = np.asarray(_rb_hessian(x, model)).reshape(x.size, x.size)
    assert np.linalg.eigvalsh(Hm).max() < 0
    return np.asarray(x), Hm


def importance_reference(log, n=200_000, inflate=1.2, seed=0):
    """Sensor posterior mean (n, 2), variance (n, 2) and their Monte Carlo sds, by importance sampling of the
    path posterior from N(mode, inflate^2 Laplace cov); relative pose only (the RB conditional is exact)."""
    assert log.kind == "relative_pose"
    with jax.enable_x64(True):
        m = _model64(log)
        mode, H = _newton_mode(m, log.odometry)
        L = np.linalg.cholesky(np.linalg.inv(-H)) * inflate
        eps = np.random.default_rng(seed).standard_normal((mode.size, n))
        x = mode.reshape(-1, 1) + L @ eps
        inc = jnp.asarray(x.reshape(mode.shape + (n,)))
        logq = -0.5 * np.sum(eps * eps, axis=0)
        lp = np.asarray(_rb_logdensity(inc, m))
        cond = jax.jit(rm.sensor_conditional)(rm.poses_from_increments(inc), m)
        cm, cc = np.asarray(cond[0]), np.asarray(cond[1])
    lw = lp - logq
    w = np.exp(lw - lw.max())
    W = w / w.sum()
    ess_is = 1.0 / np.sum(W * W)
    mean = np.sum(cm * W, axis=-1)
    se_mean = np.sqrt(np.sum(W * W * (cm - mean[..., None]) ** 2, axis=-1))
    h = np.stack([cc[:, 0, 0], cc[:, 1, 1]], axis=1) + (cm - mean[..., None]) ** 2
    var = np.sum(h * W, axis=-1)
    se_var = np.sqrt(np.sum(W * W * (h - var[..., None]) ** 2, axis=-1))
    return {"mean": mean, "se_mean": se_mean, "var": var, "se_var": se_var, "ess": ess_is, "mode": mode}


@pytest.fixture(scope="module")
def reference(tiny_log):
    return importance_reference(tiny_log)


def test_importance_reference_is_precise(reference, tiny_log):
    """The reference is far more precise than the MCMC checks need, and it is not the Laplace answer itself
    (its IS weights are not constant: the path posterior is not Gaussian)."""
    r = reference
    assert r["ess"] > 0.25 * 200_000
    assert np.all(r["se_mean"] < 0.01 * np.sqrt(r["var"]))
    assert np.all(r["se_var"] < 0.01 * r["var"])
    # a second independent reference agrees within its error
    r2 = importance_reference(tiny_log, seed=1)
    assert np.all(np.abs(r2["mean"] - r["mean"]) < Z * np.hypot(r2["se_mean"], r["se_mean"]))
    assert np.all(np.abs(r2["var"] - r["var"]) < Z * np.hypot(r2["se_var"], r["se_var"]))


def _mcmc_moments(post):
    """Posterior mean and variance of the sensors' x, y from a RobotPosterior, with ESS-based sds."""
    x = np.asarray(post.sensor_samples, float)  # (chain, draw, n, 2)
    mean = x.mean(axis=(0, 1))
    sd = x.std(axis=(0, 1), ddof=1)
    se_mean = sd / np.sqrt(ess(x))
    sq = (x - mean) ** 2
    var = sq.mean(axis=(0, 1))
    se_var = sq.std(axis=(0, 1), ddof=1) / np.sqrt(ess(sq))
    return mean, se_mean, var, se_var, ess(x)


def _check_against_reference(post, r, z=Z):
    mean, se_mean, var, se_var, n_eff = _mcmc_moments(post)
    dm = np.abs(mean - r["mean"]) / np.hypot(se_mean, r["se_mean"])
    dv = np.abs(var - r["var"]) / np.hypot(se_var, r["se_var"])
    msg = (
        f"mean {mean.tolist()} ref {r['mean'].tolist()} (z {dm.round(2).tolist()}); var {var.tolist()} ref "
        f"{r['var'].tolist()} (z {dv.round(2).tolist()}); ess {n_eff.round(0).tolist()}"
    )
    assert np.all(dm < z) and np.all(dv < z), msg
    return dm, dv, n_eff


def _fixed_length(n_draws, **kw):
    """A run of exactly n_draws draws per restart: one chunk (the stop rule is checked once, at the end)."""
    return RobotSettings(chunk_draws=n_draws, max_draws=n_draws, **kw)


@pytest.fixture(scope="module")
def rb_run(tiny_log, tiny_map):
    """The default sampler (RB, odometry-blocked, with its whole-path Laplace moves), 4 restarts x 1000 draws."""
    return localize_robot(tiny_log, _fixed_length(1000), seed=3, map_result=tiny_map)


def test_rb_blocked_sampler_matches_reference(rb_run, reference):
    """Default run: mean and variance of both sensors' x, y within Z = 4 combined sds of the reference."""
    _, _, n_eff = _check_against_reference(rb_run, reference)
    assert np.all(n_eff > 500)


def test_long_path_mode_matches_reference(tiny_log, tiny_map, reference, monkeypatch):
    """Above MAX_DENSE_LAPLACE path coordinates a draw is block pCN moves around the Cholesky Laplace (no
    single-site sweep): forced here on the tiny log, it samples the same posterior (Z = 4 combined sds)."""
    import sensorcal_jax.localization.robot.sampler as robot_mod

    monkeypatch.setattr(robot_mod, "MAX_DENSE_LAPLACE", 0)
    post = localize_robot(tiny_log, _fixed_length(1000), seed=5, map_result=tiny_map)
    assert (
        post.n_proposals
        == (RobotSettings().tune_windows * RobotSettings().window_sweeps + RobotSettings().burn_in + 1000)
        * RobotSettings().block_moves
    )
    assert 0.2 < post.block_acceptance <= 1.0 and post.scales.shape == (1,) and 0 < float(post.scales[0]) <= 1
    _, _, n_eff = _check_against_reference(post, reference)
    assert np.all(n_eff > 500)


@pytest.mark.parametrize(
    "noise_kw",
    [
        pytest.param({"odo_bias_sd": 1.5, "odo_bias_corr": 0.8}, id="bias"),
        pytest.param({"odo_slip_p": 0.2, "odo_slip_k": 3.0}, id="slip"),
    ],
)
def test_non_white_odometry_sampler_matches_reference(tiny_log, reference, noise_kw):
    """With the slowly varying odometry bias (models.odometry_bias: sd 1.5 step sds, correlation 0.8) or the
    slip-aware mixture (models.odometry_slip: p 0.2, k 3, wide enough to change this tiny log's posterior) the
    default sampler samples that model's posterior: Z = 4 combined sds of its own importance-sampling reference
    (the RB sensor conditional is unchanged, only the odometry term is)."""
    from dataclasses import replace

    log = replace(tiny_log, noise=replace(tiny_log.noise, **noise_kw))
    r = importance_reference(log)
    white = reference  # the white model's own (importance_reference(tiny_log), computed once for the module)
    assert np.any(np.abs(r["var"] - white["var"]) > 10 * np.hypot(r["se_var"], white["se_var"]))  # a different model
    post = localize_robot(log, _fixed_length(1000), seed=7)
    _, _, n_eff = _check_against_reference(post, r)
    assert np.all(n_eff > 500)


def test_hessian_columns_and_cholesky_match_the_dense_hessian(tiny_log, tiny_map):
    from sensorcal_jax.localization.robot import laplace as rl

    model = model_of(tiny_log)
    u, sd = model.odometry, model.odometry_sd
    w = ((jnp.asarray(tiny_map.increments, u.dtype) - u) / sd).reshape(-1)
    dense = np.asarray(rl._hessian(w, model), float)
    H = rl.hessian_columns(model, tiny_map.increments, batch=4)  # P = 9: three blocks, the last one partial
    np.testing.assert_allclose(H, 0.5 * (dense + dense.T), rtol=1e-4, atol=1e-4 * np.abs(dense).max())
    L, shift = rl.laplace_cholesky(model, tiny_map.increments, batch=4)
    assert shift == 0.0
    np.testing.assert_allclose(L @ L.T, H, rtol=1e-10, atol=1e-10 * np.abs(H).max())
    S, W, _ = rl.laplace_pcn_factors(model, tiny_map.increments, batch=4)
    np.testing.assert_allclose(S @ W, np.eye(H.shape[0]), atol=1e-9)
    np.testing.assert_allclose(W, L.T)
    draws = rl.laplace_draws(model, tiny_map.increments, 20000, np.random.default_rng(0), S)  # (T, d, n)
    x = draws.reshape(-1, 20000)
    cov = np.cov(x)
    target = np.linalg.inv(H)
    se = np.sqrt((target**2 + np.outer(np.diag(target), np.diag(target))) / 20000)  # Wishart sd of each entry
    assert np.all(np.abs(cov - target) < 5 * se), np.abs(cov - target) / se


VARIANTS = [dict(blocking=b, rao_blackwell=r, block_moves=0) for b in (True, False) for r in (True, False)]


@pytest.mark.slow
@pytest.mark.parametrize(
    "variant",
    VARIANTS + [dict(blocking=True, rao_blackwell=True, block_moves=10)],
    ids=lambda v: f"blocking={v['blocking']},rb={v['rao_blackwell']},block={v['block_moves']}",
)
def test_each_variant_matches_reference(tiny_log, tiny_map, reference, variant):
    """The thesis' four samplers (block_moves=0: single-site moves only) and the default, 4 restarts x 20000
    draws (thin 2): every mean and variance within Z = 4 combined sds of the importance-sampling reference."""
    post = localize_robot(tiny_log, _fixed_length(20000, thin=2, **variant), seed=11, map_result=tiny_map)
    _, _, n_eff = _check_against_reference(post, reference)
    assert np.all(n_eff > 200)


# --- the two parameterisations -----------------------------------------------------------------------


def _random_model(d, kind, seed=0, T=4, n=2):
    rng = np.random.default_rng(seed)
    u = np.column_stack([rng.normal(0, 0.7, T), rng.uniform(0.5, 2.0, T)] + ([rng.normal(0, 0.5, T)] if d == 3 else []))
    step = np.arange(T + 1)
    sensor = np.arange(T + 1) % n
    poses = ref.poses_from_increments(u)
    sdim = 3 if kind == "relative_pose" else 2
    truth = np.column_stack([rng.uniform(-2, 4, (n, 2)), rng.uniform(-3, 3, n)])[:, :sdim]
    z = ref.predict_measurement(poses, truth, step, sensor, kind) + rng.normal(0, 0.05, (T + 1, truth.shape[1]))
    noise = rm.NoiseModel.table7_1("moderate")
    return rm.prepare(u, step, sensor, z, kind, n, noise, dtype=jnp.float64), truth


@pytest.mark.parametrize(
    "d,rao_blackwell",
    [
        (2, True),
        (3, False),
        pytest.param(2, False, marks=pytest.mark.slow),
        pytest.param(3, True, marks=pytest.mark.slow),
    ],
)
def test_single_component_target_is_blocked_target_plus_jacobian(d, rao_blackwell):
    """blocking=False's log density = blocking=True's at the same path + the Jacobian term -sum log translation,
    and that term is right: differences of it between paths equal differences of log |det d w / d x| (w the
    blocked whitened increments, x the single-component pose coordinates), computed by autodiff."""
    kind = "relative_pose" if d == 2 else "range_bearing"
    C = 3
    with jax.enable_x64(True):
        model, truth = _random_model(d, kind, seed=d)
        rng = np.random.default_rng(5)
        inc = np.asarray(model.odometry)[..., None] + 0.05 * rng.standard_normal(model.odometry.shape + (C,))
        S = truth[..., None] + 0.05 * rng.standard_normal(truth.shape + (C,))
        single = build_target(model, blocking=False, rao_blackwell=rao_blackwell)
        blocked = build_target(model, blocking=True, rao_blackwell=rao_blackwell)
        J, Sj = jnp.asarray(inc), jnp.asarray(S)
        xs = single.position(J, None if rao_blackwell else Sj)
        xb = blocked.position(J, None if rao_blackwell else Sj)
        np.testing.assert_allclose(np.asarray(single.increments(xs)), inc, atol=1e-12)
        np.testing.assert_allclose(np.asarray(blocked.increments(xb)), inc, atol=1e-12)
        diff = np.asarray(jax.jit(single.logdensity)(xs)) - np.asarray(jax.jit(blocked.logdensity)(xb))
        np.testing.assert_allclose(diff, -np.log(inc[:, 1]).sum(0), rtol=0, atol=1e-10)
        if rao_blackwell:
            np.testing.assert_allclose(
                np.asarray(jax.jit(blocked.logdensity)(xb)),
                ref.rb_logdensity(
                    inc,
                    ref.RefData(
                        np.asarray(model.odometry),
                        np.asarray(model.step),
                        np.asarray(model.sensor),
                        np.asarray(model.z),
                        kind,
                        model.n_sensors,
                    ),
                    rm.NoiseModel.table7_1("moderate"),
                ),
                rtol=1e-10,
            )
        T = model.n_steps
        pdim = 2 if d == 2 else 3

        def w_of_x(flat):  # single-component pose coordinates of one chain -> blocked whitened increments
            x = jnp.zeros(xs.shape[:2], flat.dtype).at[:T, :pdim].set(flat.reshape(T, pdim))
            return blocked.position(single.increments(x[..., None]), Sj[..., :1])[:T, :d, 0].ravel()

        logdets = []
        jac = jax.jit(jax.jacfwd(w_of_x))
        for c in range(C):
            logdets.append(np.linalg.slogdet(np.asarray(jac(xs[:T, :pdim, c].ravel())))[1])
        logdets = np.array(logdets)
        np.testing.assert_allclose(diff - diff[0], logdets - logdets[0], atol=1e-9)


# --- stop rule and settings ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def converged_run(tiny_log, tiny_map):
    """Non-RB, blocked (the sensor draws are the chain's own states, so the trace can be recomputed)."""
    return localize_robot(
        tiny_log,
        RobotSettings(rao_blackwell=False, threshold=1.1, chunk_draws=100, max_draws=3000),
        seed=2,
        map_result=tiny_map,
    )


def test_stop_rule_converges_below_threshold(converged_run):
    post = converged_run
    assert post.converged
    assert post.psrf_trace[-1] < 1.1 and post.psrf_max == post.psrf_trace[-1]
    assert not any(v < 1.1 for v in post.psrf_trace[:-1])  # it stopped at the first pass (nan/inf: not a pass)
    assert post.sensor_samples.shape[1] == 100 * len(post.psrf_trace)
    # the trace is the max classic PSRF over the sensors' x and y of the draws so far
    x = post.sensor_samples.reshape(post.sensor_samples.shape[:2] + (-1,))
    assert abs(float(np.max(psrf(x))) - post.psrf_trace[-1]) < 1e-9


def test_stop_rule_split_rhat(tiny_log, tiny_map):
    """stop="split_rhat" (RB: the rule reads the sensors' conditional means, which the result does not keep, so
    only the bookkeeping is checked here, at threshold 1.004 with 250-draw chunks: two chunks for this seed, ~10 s):
    converged, the last value below the threshold, the earlier ones not."""
    post = localize_robot(
        tiny_log,
        RobotSettings(stop="split_rhat", threshold=1.004, chunk_draws=250, max_draws=3000),
        seed=4,
        map_result=tiny_map,
    )
    assert post.converged and post.psrf_trace[-1] < 1.004
    assert all(v >= 1.004 for v in post.psrf_trace[:-1])
    assert post.sensor_samples.shape[1] == 250 * len(post.psrf_trace)
    assert post.summary()["stop_rule"] == "split_rhat"


def test_unconverged_run_reports_it(tiny_log, tiny_map):
    post = localize_robot(
        tiny_log,
        RobotSettings(rao_blackwell=False, threshold=1.0000001, chunk_draws=100, max_draws=200),
        seed=0,
        map_result=tiny_map,
    )
    # 100 draws rarely get every PSRF below 1 + 1e-7: either way the flag matches the trace
    assert post.converged == (post.psrf_trace[-1] < 1.0000001)
    assert len(post.psrf_trace) == post.sensor_samples.shape[1] // 100
    if not post.converged:
        assert post.sensor_samples.shape[1] == 200 and not post.summary()["converged"]


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(n_restarts=1), "n_restarts"),
        (dict(n_restarts=2.5), "n_restarts"),
        (dict(n_restarts=True), "n_restarts"),
        (dict(blocking=1), "blocking"),
        (dict(rao_blackwell="yes"), "rao_blackwell"),
        (dict(thin=0), "thin"),
        (dict(chunk_draws=100, max_draws=50), "max_draws"),
        (dict(target_accept=1.5), "target_accept"),
        (dict(init_spread=-1.0), "init_spread"),
        (dict(map_optimizer="sgd"), "map_optimizer"),
        (dict(block_moves=-1), "block_moves"),
        (dict(threshold=0.9), "threshold"),
    ],
)
def test_settings_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        RobotSettings(**kwargs)


def test_settings_bad_stop_name_names_the_field():
    """A bad stop-rule name is reported as the settings field it came from (``settings.stop``)."""
    with pytest.raises(ValueError, match=r"settings\.stop"):
        RobotSettings(stop="gelman")


def test_localize_robot_input_errors(tiny_log):
    bare = RobotLog(tiny_log.odometry, tiny_log.step, tiny_log.sensor, tiny_log.z, tiny_log.kind, tiny_log.sensor_ids)
    with pytest.raises(ValueError, match="noise"):
        localize_robot(bare)
    with pytest.raises(ValueError, match="settings"):
        localize_robot(tiny_log, settings={"blocking": True})
    with pytest.raises(ValueError, match="seed"):
        localize_robot(tiny_log, seed=1.5)
    with pytest.raises(ValueError, match="log"):
        localize_robot(tiny_log.odometry)


# --- MAP ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_log():
    return simulate_robot(n_sensors=3, n_steps=8, noise="moderate", kind="range_bearing", seed=1)


def test_map_optimum_beats_dead_reckoning(tiny_log, tiny_map):
    """The L-BFGS MAP (tiny relative-pose log), checked on the NumPy reference joint density (float64): the
    reported log density is the reference's at the solution (within 1e-3 nats) and above dead reckoning's, and
    the reference's central-difference gradient there (whitened units: increments / odometry sd, sensors /
    sighting sd) is below 0.01, as is the reported one."""
    a, log = tiny_map, tiny_log
    noise = log.noise
    u = log.odometry
    sd = noise.odometry_sd(u)
    sunit = noise.meas_pos_sd
    cond = ref.sensor_conditional(ref.poses_from_increments(u), log, noise)
    dead = np.column_stack([cond[0], cond[2]])
    f = lambda w, v: float(ref.joint_logdensity(u + sd * w, v * sunit, log, noise))
    w0, v0 = (a.increments - u) / sd, a.sensors / sunit
    ld_map = f(w0, v0)
    assert abs(ld_map - a.logdensity) < 1e-3
    assert ld_map > float(ref.joint_logdensity(u, dead, log, noise))
    h, grad = 1e-5, []
    for which, x in ((0, w0), (1, v0)):
        for idx in np.ndindex(*x.shape):
            e = np.zeros_like(x)
            e[idx] = h
            args_p, args_m = [w0, v0], [w0, v0]
            args_p[which], args_m[which] = x + e, x - e
            grad.append((f(*args_p) - f(*args_m)) / (2 * h))
    assert np.max(np.abs(grad)) < 0.01, grad
    assert a.grad_norm < 0.01


@pytest.mark.slow
def test_map_lbfgs_and_adam_agree(tiny_log, tiny_map):
    """Adam (lr 0.05, up to 5000 steps) reaches L-BFGS's optimum: increments within 1e-3 odometry sds, sensors
    within 1e-3 (m, rad), log density within 1e-3 nats, gradient max-norm below 0.01."""
    model = model_of(tiny_log)
    a = tiny_map
    b = map_estimate(model, "adam", max_steps=5000, learning_rate=0.05)
    sd = np.asarray(model.odometry_sd)
    assert np.max(np.abs(a.increments - b.increments) / sd) < 1e-3
    assert np.max(np.abs(a.sensors - b.sensors)) < 1e-3
    assert abs(a.logdensity - b.logdensity) < 1e-3
    assert b.grad_norm < 0.01


def _scipy_map(log, start_inc, start_sensors):
    """scipy BFGS on the NumPy reference joint density (float64), whitened increments and sensors."""
    from scipy.optimize import minimize

    u, sd = log.odometry, log.noise.odometry_sd(log.odometry)
    T, d = u.shape
    n, sdim = start_sensors.shape

    def f(p):
        inc = u + sd * p[: T * d].reshape(T, d)
        return -float(ref.joint_logdensity(inc, p[T * d :].reshape(n, sdim), log, log.noise))

    p0 = np.concatenate([((start_inc - u) / sd).ravel(), start_sensors.ravel()])
    res = minimize(f, p0, method="BFGS", options={"gtol": 1e-6})
    return u + sd * res.x[: T * d].reshape(T, d), res.x[T * d :].reshape(n, sdim), -res.fun


def _check_map_against_scipy(log, a):
    """Started 0.3 sds / 2 cm away from the MAP, scipy lands on it: increments within 0.02 sds, sensors
    within 2 mm (and 2 mrad), log density not higher by more than 1e-2."""
    rng = np.random.default_rng(0)
    sd = log.noise.odometry_sd(log.odometry)
    inc, sens, value = _scipy_map(
        log,
        a.increments + 0.3 * sd * rng.standard_normal(sd.shape),
        a.sensors + 0.02 * rng.standard_normal(a.sensors.shape),
    )
    assert np.max(np.abs(inc - a.increments) / sd) < 0.02
    assert np.max(np.abs(sens[:, :2] - a.sensors[:, :2])) < 2e-3
    if sens.shape[1] == 3:
        assert np.max(np.abs(ref.wrap(sens[:, 2] - a.sensors[:, 2]))) < 2e-3
    assert value <= a.logdensity + 1e-2


def test_map_matches_scipy_on_the_numpy_reference(tiny_log, tiny_map):
    _check_map_against_scipy(tiny_log, tiny_map)


def _check_rb_map(log, stationary: bool = True):
    model = model_of(log)
    r = map_estimate(model, "lbfgs", exact=False)
    cond = rm.sensor_conditional(jnp.asarray(r.poses, jnp.float32), model)
    np.testing.assert_allclose(r.sensors[:, :2], np.asarray(cond[0]), atol=1e-5)
    if log.kind == "relative_pose":
        np.testing.assert_allclose(ref.wrap(r.sensors[:, 2] - np.asarray(cond[2])), 0.0, atol=1e-5)
    np.testing.assert_allclose(r.poses, np.asarray(rm.poses_from_increments(jnp.asarray(r.increments))), atol=1e-5)
    assert r.logdensity >= float(rm.rb_logdensity(model.odometry, model))
    if stationary:
        assert r.grad_norm < 1e-2
    else:  # float32 L-BFGS can stall short of tol: the float64 solve of the same objective says how far that is
        with jax.enable_x64(True):
            r64 = map_estimate(_model64(log), "lbfgs", max_steps=5000, tol=1e-8, exact=False)
        assert r64.grad_norm < 1e-6
        sd = log.noise.odometry_sd(log.odometry)
        assert np.max(np.abs(r.increments - r64.increments) / sd) < 0.05
    return r


def test_map_rb_objective_gives_conditional_means(tiny_log):
    _check_rb_map(tiny_log)


@pytest.mark.slow
def test_map_range_bearing(small_log):
    """The same MAP checks on an 8-step, 3-sensor range-bearing log, with localize_robot's map_steps = 2000
    (L-BFGS stops at max_steps there: its float32 gradient does not get below tol = 1e-4, and on the
    Rao-Blackwellized objective it stalls at gradient max-norm ~0.035: checked instead to be within 0.05 odometry
    sds of the float64 solve, which does reach a stationary point)."""
    a = map_estimate(model_of(small_log), "lbfgs", max_steps=2000)
    _check_map_against_scipy(small_log, a)
    _check_rb_map(small_log, stationary=False)


def test_map_input_errors(tiny_log):
    model = model_of(tiny_log)
    with pytest.raises(ValueError, match="optimizer"):
        map_estimate(model, "sgd")
    with pytest.raises(ValueError, match="max_steps"):
        map_estimate(model, max_steps=0)


# --- RobotPosterior ------------------------------------------------------------------------------------


def test_posterior_summary(converged_run, tiny_log):
    s = converged_run.summary()
    r = repr(converged_run)  # one line, not every array
    assert r.startswith("RobotPosterior(2 sensors, 3 steps, 4 restarts") and "\n" not in r and len(r) < 200
    for k in (*ROBOT_SUMMARY_KEYS, "sensor_mean", "sensor_cov"):
        assert k in s, k
    assert s["n_steps"] == 3 and s["n_sensors"] == 2 and s["n_restarts"] == 4
    assert s["psrf_max"] == converged_run.psrf_trace[-1]
    assert s["n_proposals"] > 0 and s["runtime_s"] > 0
    assert set(s["sensor_mean"]) == set(s["sensor_cov"]) == {str(i) for i in tiny_log.sensor_ids}
    for k, v in s["sensor_mean"].items():
        i = list(tiny_log.sensor_ids).index(k)
        assert len(v) == 2 and np.allclose(v, converged_run.mean[i])
        c = np.asarray(s["sensor_cov"][k])
        assert c.shape == (2, 2) and np.allclose(c, c.T) and np.all(np.linalg.eigvalsh(c) > 0)
    import json

    json.dumps(s)  # serialisable as it stands


def test_posterior_netcdf_round_trip(converged_run, tmp_path, tiny_log):
    import arviz as az
    import xarray as xr

    path = tmp_path / "post.nc"
    converged_run.to_netcdf(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        idata = az.from_netcdf(str(path))
    sensor, pose = idata.posterior["sensor"], idata.posterior["pose"]
    assert sensor.dims == ("chain", "draw", "sensor_id", "coord")
    assert pose.dims == ("chain", "draw", "step", "pose_coord")
    assert list(sensor.coords["sensor_id"].values) == [str(i) for i in tiny_log.sensor_ids]
    assert list(sensor.coords["coord"].values) == ["x", "y"]
    assert list(pose.coords["pose_coord"].values) == ["x", "y", "theta"]
    keep = converged_run.pose_draw_index
    np.testing.assert_allclose(sensor.values, converged_run.sensor_samples[:, keep])
    np.testing.assert_allclose(pose.values, converged_run.pose_samples)
    ds = xr.open_dataset(str(path), group="posterior")
    np.testing.assert_allclose(ds["sensor"].values, sensor.values)
    ds.close()
    # the truth travels with the run (scoring without the simulator), and the log density per kept draw
    np.testing.assert_allclose(idata.constant_data["truth_sensor"].values, tiny_log.truth_sensors[:, :2])
    np.testing.assert_allclose(idata.constant_data["truth_pose"].values, tiny_log.truth_poses)
    np.testing.assert_allclose(idata.sample_stats["lp"].values, converged_run.logdensity[:, keep])
    # acceptance per draw (the runner's per-draw counts): a rate; a restart whose state changed accepted something
    acc = converged_run.draw_acceptance
    assert acc.shape == converged_run.logdensity.shape and np.all((acc >= 0) & (acc <= 1)) and 0 < acc.mean() < 1
    moved = converged_run.logdensity[:, 1:] != converged_run.logdensity[:, :-1]
    assert np.all(acc[:, 1:][moved] > 0)
    np.testing.assert_allclose(idata.sample_stats["acceptance_rate"].values, acc[:, keep])
    assert any(getattr(idata, g).attrs.get("truth_frame") == "start" for g in idata.groups())


def test_posterior_plot_headless(converged_run):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ax = converged_run.plot()
    assert len(ax.lines) >= converged_run.log.n_sensors + 1
    plt.close("all")


def test_laplace_log_evidence_matches_importance_sampling(tiny_log, tiny_map):
    """log p(z, u) by Laplace vs importance sampling of the path integral (2e5 draws from 1.5x the Laplace
    Gaussian, float64; its MC error from the weights' spread): within 0.05 nat on this near-Gaussian log; and the
    evidence prefers the simulator's own noise level to 3x or 1/3x it."""
    from sensorcal_jax.localization.robot import laplace as rl

    with jax.enable_x64(True):
        model = _model64(tiny_log)
        mode, _ = _newton_mode(model, jnp.asarray(tiny_map.increments, jnp.float64))
        ev = rl.laplace_log_evidence(model, mode)
        S = np.asarray(rl.laplace_sqrt_cov(model, mode), float) * 1.5  # whitened units
        sd = np.asarray(model.odometry_sd, float)
        rng = np.random.default_rng(0)
        eps = rng.standard_normal((S.shape[0], 200_000))
        w = ((np.asarray(mode) - np.asarray(model.odometry)) / sd).reshape(-1, 1) + S @ eps
        inc = np.asarray(model.odometry)[..., None] + sd[..., None] * w.reshape(mode.shape + (-1,))
        lp = np.asarray(_rb_logdensity(jnp.asarray(inc), model), float)  # importance_reference's program
        _, logdet_S = np.linalg.slogdet(S)
        logq = -0.5 * np.sum(eps**2, 0) - 0.5 * S.shape[0] * np.log(2 * np.pi) - logdet_S - np.sum(np.log(sd))
        lw = lp - logq
        m = lw.max()
        is_ev = m + np.log(np.mean(np.exp(lw - m)))
        se = np.std(np.exp(lw - m)) / np.mean(np.exp(lw - m)) / np.sqrt(lw.size)
        assert se < 0.01 and abs(ev - is_ev) < 0.05 + 4 * se, (ev, is_ev, se)
    from sensorcal_jax.localization.robot.compare import scaled_noise as scaled

    evs = {}
    for k in (1 / 3, 1.0, 3.0):
        m = model_of(tiny_log, scaled(tiny_log.noise, k, k))
        evs[k] = rl.laplace_log_evidence(m, map_estimate(m, "lbfgs").increments)
    assert evs[1.0] > max(evs[1 / 3], evs[3.0]), evs
