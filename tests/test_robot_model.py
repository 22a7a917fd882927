"""The Ch.7 robot model (sensorcal_jax.models.robot) against its plain NumPy reference (models.robot_reference),
and its Rao-Blackwellized marginal against grid quadrature of the exact sighting likelihood.

Relative-pose sightings are linear-Gaussian in the sensor: the RB marginal matches the quadrature to < 1e-8.

Range-bearing RB approximation error (``_rb_errors``): rb_logmarginal minus the log of the quadrature of the
exact likelihood, for a 3-sensor, 12-step log with one sighting per pose (``_true_log``, seed 11), at the true
path ("truth"), and its spread (max - min) over the RB posterior's mode and 4 draws from its Laplace
approximation (the paths the sampler visits: a constant error leaves the posterior alone, its variation does
not).  Ranges: "near" 0.2-0.5 m (the simulator's: it stops within area / 20 = 0.5 m of a sensor), "mid"
0.5-1 m, "far" 2-4 m.  Measured (nats)::

    level      near: truth  spread     mid: truth  spread     far: truth  spread
    low          7.8e-02     2.8         1.1e-01    0.76        2.8e-02    6.7e-02
    moderate       --         --         1.4e-01    2.2         5.0e-02    1.3e-01
    high           --         --           --        --         7.6e-02    2.8e-01

(-- : not measured, see RB_CASES.)  The error does not grow with r * ang_sd / pos_sd (models.robot's
docstring): it is largest at *short* range.  The linearised Gaussian's tangential sd is r_k * ang_sd at the
*measured* range r_k, the exact likelihood's is |m - s| * ang_sd, so every sighting's tangential term is off by
the factor |m - s| / r_k, an error of first order in pos_sd / r on the direction that is the precise one; and
the Gaussian's symmetric radial tail reaches through the robot, where the exact bearing likelihood vanishes.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import logsumexp

from sensorcal_jax.models import robot as rm
from sensorcal_jax.models import robot_reference as ref

NOISE = rm.NoiseModel(
    rot_frac=0.04, trans_frac=0.06, rot_floor=2e-3, trans_floor=3e-3, meas_pos_sd=0.12, meas_ang_sd=0.03
)


def _random_problem(kind, d, chains, seed=0, T=5, n=3, K=9):
    """Random increments (with chains: small perturbations of one path, one chain's rotation shifted by 2 pi),
    sensors, and readings near the prediction (sensor 0's orientation near pi so its readings straddle the cut)."""
    rng = np.random.default_rng(seed)
    base = np.column_stack(
        [rng.normal(0, 0.8, T), rng.uniform(0.3, 2.0, T)] + ([rng.normal(0, 0.5, T)] if d == 3 else [])
    )
    u = base + 0.05 * rng.standard_normal(base.shape)
    step = np.sort(rng.integers(0, T + 1, K))
    sensor = np.concatenate([np.arange(n), rng.integers(0, n, K - n)])
    rng.shuffle(sensor)
    poses = ref.poses_from_increments(base)
    sensors = np.column_stack([rng.uniform(-3, 3, (n, 2)) + poses[:, :2].mean(0), rng.uniform(-3, 3, n)])
    sensors[0, 2] = math.pi - 0.01
    for k in range(K):  # keep ranges away from 0
        while np.hypot(*(sensors[sensor[k], :2] - poses[step[k], :2])) < 0.5:
            sensors[sensor[k], :2] += 1.0
    sdim = 3 if kind == "relative_pose" else 2
    z = ref.predict_measurement(poses, sensors[:, :sdim], step, sensor, kind)
    z += rng.normal(0, 0.05, z.shape)
    z[:, -1] = ref.wrap(z[:, -1])
    data = ref.RefData(u, step, sensor, z, kind, n)
    if chains:
        inc = base[..., None] + 0.03 * rng.standard_normal(base.shape + chains)
        inc[0, 0, 0] += 2 * math.pi
        S = sensors[:, :sdim, None] + 0.2 * rng.standard_normal((n, sdim) + chains)
    else:
        inc, S = base.copy(), sensors[:, :sdim].copy()
    return data, inc, S


def _model(data, noise=NOISE):
    return rm.prepare(
        data.odometry, data.step, data.sensor, data.z, data.kind, data.n_sensors, noise, dtype=jnp.float64
    )


# the library's kernels compiled (the model is a pytree argument), for the quadrature's large grids
J_poses_from_increments = jax.jit(rm.poses_from_increments)
J_increments_from_poses = jax.jit(rm.increments_from_poses, static_argnums=1)
J_odometry_logdensity = jax.jit(rm.odometry_logdensity)
J_predict_measurement = jax.jit(rm.predict_measurement)
J_measurement_logdensity = jax.jit(rm.measurement_logdensity)
J_joint_logdensity = jax.jit(rm.joint_logdensity)
J_sensor_conditional = jax.jit(rm.sensor_conditional)
J_rb_logmarginal = jax.jit(rm.rb_logmarginal)
J_rb_logdensity = jax.jit(rm.rb_logdensity)

CASES = [(k, d, c) for k in rm.RB_KINDS for d in (2, 3) for c in ((), (4,))]


@pytest.mark.parametrize("kind,d,chains", CASES)
def test_model_matches_numpy_reference(kind, d, chains):
    data, inc, S = _random_problem(kind, d, chains, seed=len(chains) + d)
    with jax.enable_x64(True):
        m = _model(data)
        assert np.allclose(np.asarray(m.odometry_sd), ref.odometry_sd(data.odometry, NOISE), rtol=1e-14)
        J = jnp.asarray(inc)
        poses = ref.poses_from_increments(inc)
        np.testing.assert_allclose(np.asarray(rm.poses_from_increments(J)), poses, rtol=0, atol=1e-12)
        back = np.asarray(rm.increments_from_poses(jnp.asarray(poses), d))
        np.testing.assert_allclose(back, ref.increments_from_poses(poses, d), rtol=0, atol=1e-12)
        P, Sj = jnp.asarray(poses), jnp.asarray(S)
        np.testing.assert_allclose(
            np.asarray(rm.odometry_logdensity(J, m)), ref.odometry_logdensity(inc, data.odometry, NOISE), rtol=1e-12
        )
        pred_j = np.asarray(rm.predict_measurement(P, Sj, m))
        pred_r = ref.predict_measurement(poses, S, data.step, data.sensor, kind)
        np.testing.assert_allclose(pred_j[:, :-1], pred_r[:, :-1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(ref.wrap(pred_j[:, -1] - pred_r[:, -1]), 0.0, atol=1e-12)
        np.testing.assert_allclose(
            np.asarray(rm.measurement_logdensity(P, Sj, m)),
            ref.measurement_logdensity(poses, S, data, NOISE),
            rtol=1e-12,
        )
        np.testing.assert_allclose(
            np.asarray(rm.joint_logdensity(J, Sj, m)), ref.joint_logdensity(inc, S, data, NOISE), rtol=1e-12
        )
        cj = [np.asarray(x) for x in rm.sensor_conditional(P, m)]
        cr = ref.sensor_conditional(poses, data, NOISE)
        assert len(cj) == len(cr) == (4 if kind == "relative_pose" else 2)
        np.testing.assert_allclose(cj[0], cr[0], rtol=0, atol=1e-10)
        np.testing.assert_allclose(cj[1], cr[1], rtol=1e-10, atol=1e-14)
        if kind == "relative_pose":
            np.testing.assert_allclose(ref.wrap(cj[2] - cr[2]), 0.0, atol=1e-12)
            np.testing.assert_allclose(cj[3], cr[3], rtol=1e-12)
        np.testing.assert_allclose(
            np.asarray(rm.rb_logmarginal(P, m)), ref.rb_logmarginal(poses, data, NOISE), rtol=1e-10
        )
        np.testing.assert_allclose(np.asarray(rm.rb_logdensity(J, m)), ref.rb_logdensity(inc, data, NOISE), rtol=1e-10)


def test_reference_checks_are_sharp():
    """The comparison above would catch a real slip: the reference differs from a model with another noise,
    and the RB marginal from one with a sighting's sensor swapped."""
    data, inc, S = _random_problem("range_bearing", 2, ())
    with jax.enable_x64(True):
        other = _model(data, rm.NoiseModel(**{**NOISE.to_dict(), "meas_ang_sd": 0.031}))
        poses = ref.poses_from_increments(inc)
        assert abs(float(J_rb_logmarginal(jnp.asarray(poses), other)) - ref.rb_logmarginal(poses, data, NOISE)) > 1e-3
        swapped = data._replace(sensor=np.roll(data.sensor, 1))
        assert (
            abs(float(J_rb_logmarginal(jnp.asarray(poses), _model(data))) - ref.rb_logmarginal(poses, swapped, NOISE))
            > 1e-3
        )


@pytest.mark.parametrize("d", [2, 3])
def test_increments_from_poses_inverts_poses_from_increments(d):
    rng = np.random.default_rng(d)
    T, C = 7, 5
    inc = np.stack(
        [rng.uniform(-3.1, 3.1, (T, C)), rng.uniform(0.05, 3.0, (T, C))]
        + ([rng.uniform(-3.1, 3.1, (T, C))] if d == 3 else []),
        axis=1,
    )
    with jax.enable_x64(True):
        back = np.asarray(J_increments_from_poses(J_poses_from_increments(jnp.asarray(inc)), d))
    np.testing.assert_allclose(back, inc, rtol=0, atol=1e-12)
    # and a path's poses come back from its increments (headings up to 2 pi)
    poses = ref.poses_from_increments(inc)
    with jax.enable_x64(True):
        again = np.asarray(J_poses_from_increments(J_increments_from_poses(jnp.asarray(poses), d)))
    np.testing.assert_allclose(again[:, :2], poses[:, :2], atol=1e-12)
    np.testing.assert_allclose(ref.wrap(again[:, 2] - poses[:, 2]), 0.0, atol=1e-12)


# --- Rao-Blackwellization against quadrature ------------------------------------------------------------


def _true_log(kind, noise, T=12, n=3, r_range=(0.2, 0.5), seed=0):
    """A log drawn from a true configuration: the robot walks sensors 0, 1, ..., n-1, 0, ... stopping at a
    range in r_range of each and sighting it (one sighting per pose; a range drawn <= 0 is redrawn, as the
    simulator does)."""
    rng = np.random.default_rng(seed)
    sens = np.array([[0.0, 0.0], [4.0, 1.0], [1.5, 4.0], [5.0, 5.0]])[:n] + rng.normal(0, 0.3, (n, 2))
    order = np.arange(T + 1) % n
    rho, ang = rng.uniform(*r_range, T + 1), rng.uniform(-np.pi, np.pi, T + 1)
    world = sens[order] + np.column_stack([rho * np.cos(ang), rho * np.sin(ang)])
    world = np.column_stack([world, np.zeros(T + 1)])
    sens = sens - world[0, :2]
    world[:, :2] -= world[0, :2]
    inc = ref.increments_from_poses(world, 2)
    poses = ref.poses_from_increments(inc)
    u = inc + noise.odometry_sd(inc) * rng.standard_normal(inc.shape)
    truth = np.column_stack([sens, rng.uniform(-np.pi, np.pi, n)]) if kind == "relative_pose" else sens
    step, sensor = np.arange(T + 1), order
    clean = ref.predict_measurement(poses, truth, step, sensor, kind)
    sd = np.array([noise.meas_pos_sd] * (clean.shape[1] - 1) + [noise.meas_ang_sd])
    z = clean + rng.standard_normal(clean.shape) * sd
    while kind == "range_bearing" and np.any(z[:, 0] <= 0):
        bad = z[:, 0] <= 0
        z[bad, 0] = clean[bad, 0] + sd[0] * rng.standard_normal(int(bad.sum()))
    z[:, -1] = ref.wrap(z[:, -1])
    return ref.RefData(u, step, sensor, z, kind, n), inc, truth


def _block(v, P, S, i, coords, model):  # the exact likelihood with sensor i's coords of S replaced by v
    return rm.measurement_logdensity(P, S.at[i, coords].set(v), model)


# compiled once per shape (the model is a pytree argument; its kind and n_sensors are static)
_MLL = jax.jit(rm.measurement_logdensity)
_RB = jax.jit(rm.rb_logdensity)
_RB_GRAD = jax.jit(jax.grad(rm.rb_logdensity))
_RB_HESS = jax.jit(jax.hessian(rm.rb_logdensity))
_BLOCK_GRAD = jax.jit(jax.grad(_block), static_argnums=(4,))
_BLOCK_HESS = jax.jit(jax.hessian(_block), static_argnums=(4,))


def _block_mode(P, S0, i, coords, model):
    """Mode and negative Hessian of the exact likelihood in sensor i's coords (damped Newton from S0)."""
    P, S = jnp.asarray(P), jnp.asarray(S0)
    f = lambda v: float(_MLL(P[..., None], S.at[i, coords].set(v)[..., None], model)[0])
    v = np.asarray(S0[i, list(coords)], float)
    fv = f(v)
    for _ in range(100):
        g = np.asarray(_BLOCK_GRAD(jnp.asarray(v), P, S, i, coords, model))
        H = np.asarray(_BLOCK_HESS(jnp.asarray(v), P, S, i, coords, model))
        ev = np.linalg.eigvalsh(H)
        if ev.max() > -1e-8 * abs(ev).max():
            H = H - (ev.max() + abs(ev).max()) * np.eye(len(v))
        step = -np.linalg.solve(H, g)
        for _ in range(60):
            fn = f(v + step)
            if fn >= fv:
                break
            step = step / 2
        v, fv = v + step, max(fn, fv)
        if np.max(np.abs(step)) < 1e-12:
            break
    return v, -np.asarray(_BLOCK_HESS(jnp.asarray(v), P, S, i, coords, model))


def _quadrature_logmarginal(poses, data, noise, width=12.0, n_grid=241, tol=1e-7):
    """log of the integral over every sensor (position, and orientation for relative pose) of
    exp(measurement_logdensity), by trapezoid grids (the grid points are trailing chains).

    The exact likelihood is a sum of one term per sensor and, for relative pose, of a position and an
    orientation term, so the integral is a product of 2-D (position) and 1-D (orientation) integrals: vary one
    block at a time about a reference configuration (the RB conditional means) and subtract the reference's log
    likelihood for every block but one.  Each block's grid is centred on the *exact* likelihood's mode, in the
    eigenbasis of its Hessian there (of the RB conditional's where that Hessian is not definite), +-width sds;
    it is widened until the grid's edge is 30 nats below its peak and refined until halving the resolution
    changes the result by less than tol (so the quadrature does not lean on the Gaussian approximation it is
    testing)."""
    m = _model(data, noise)
    P = jnp.asarray(poses)
    cond = [np.asarray(x) for x in J_sensor_conditional(P, m)]
    sdim = 3 if data.kind == "relative_pose" else 2
    S0 = cond[0] if sdim == 2 else np.column_stack([cond[0], cond[2]])
    blocks = [(i, c) for i in range(data.n_sensors) for c in ([(0, 1)] + ([(2,)] if sdim == 3 else []))]
    ll0 = float(_MLL(P[..., None], jnp.asarray(S0)[..., None], m)[0])
    total = -(len(blocks) - 1) * ll0
    for i, coords in blocks:
        mode, H = _block_mode(poses, S0, i, coords, m)
        if np.linalg.eigvalsh(H).min() <= 0:  # not a clean maximum (a reading within ~pos_sd of the robot):
            H = np.linalg.inv(cond[1][i]) if len(coords) == 2 else np.array([[cond[3][i] ** -2]])  # RB's basis
        lam, V = np.linalg.eigh(H)
        A = V / np.sqrt(lam)  # grid unit -> coords
        w, ng = width, n_grid
        for _ in range(6):
            if ng ** len(coords) > 801**2:
                raise AssertionError(f"quadrature of sensor {i} {coords}: grid too large")
            g = np.linspace(-w, w, ng)
            G = np.stack([a.ravel() for a in np.meshgrid(*([g] * len(coords)), indexing="ij")])
            pts = mode[:, None] + A @ G
            C = pts.shape[1]
            S = np.repeat(S0[..., None], C, axis=-1)
            S[i, list(coords)] = pts
            ll = np.asarray(_MLL(jnp.broadcast_to(P[..., None], P.shape + (C,)), jnp.asarray(S), m))
            edge = np.max(np.abs(G), axis=0) >= w * (1 - 1e-12)
            lvol = len(coords) * math.log(g[1] - g[0]) + math.log(abs(np.linalg.det(A)))
            fine = logsumexp(ll) + lvol
            half = np.all(np.round((G + w) / (g[1] - g[0])).astype(int) % 2 == 0, axis=0)
            coarse = logsumexp(ll[half]) + lvol + len(coords) * math.log(2.0)
            if ll[edge].max() > ll.max() - 30:
                w, ng = 1.6 * w, int(1.6 * ng) | 1
            elif abs(fine - coarse) > tol:
                ng = 2 * ng - 1
            else:
                break
        else:
            raise AssertionError(f"quadrature of sensor {i} {coords} did not settle")
        total += fine
    return total


def _laplace(data, noise, inc0):
    """Mode (damped Newton from inc0: the Hessian shifted to negative definite, steps halved until the density
    rises) and covariance (inverse negative Hessian there) of the RB path density."""
    m = _model(data, noise)
    x = np.asarray(inc0, float)
    fx = float(_RB(jnp.asarray(x), m))
    for _ in range(100):
        g = np.asarray(_RB_GRAD(jnp.asarray(x), m)).ravel()
        H = np.asarray(_RB_HESS(jnp.asarray(x), m)).reshape(g.size, g.size)
        top = np.linalg.eigvalsh(H).max()
        if top > -1e-8:
            H = H - (top + 1.0) * np.eye(g.size)
        step = -np.linalg.solve(H, g).reshape(x.shape)
        for _ in range(60):
            fn = float(_RB(jnp.asarray(x + step), m))
            if fn >= fx:
                break
            step = step / 2
        x, fx = x + step, max(fn, fx)
        if np.max(np.abs(step)) < 1e-11:
            break
    H = np.asarray(_RB_HESS(jnp.asarray(x), m)).reshape(x.size, x.size)
    assert np.linalg.eigvalsh(H).max() < 0, "no maximum found"
    return x, np.linalg.inv(-H)


def test_relative_pose_rb_marginal_is_exact():
    """relative pose: rb_logmarginal == log of the quadrature of the exact likelihood (to 1e-8), at the true
    path and at a path 2 odometry sds away (the equality holds for any path)."""
    noise = rm.NoiseModel.table7_1("moderate")
    data, inc, _ = _true_log("relative_pose", noise, seed=3)
    rng = np.random.default_rng(1)
    with jax.enable_x64(True):
        m = _model(data, noise)
        for path in (inc, inc + 2 * noise.odometry_sd(inc) * rng.standard_normal(inc.shape)):
            poses = ref.poses_from_increments(path)
            rb = float(J_rb_logmarginal(jnp.asarray(poses), m))
            quad = _quadrature_logmarginal(poses, data, noise)
            assert abs(rb - quad) < 1e-8, (rb, quad)


def test_quadrature_detects_a_wrong_marginal():
    """The quadrature is sensitive: the same check against a model whose angular sd is 5 % off fails by far."""
    noise = rm.NoiseModel.table7_1("moderate")
    data, inc, _ = _true_log("relative_pose", noise, seed=3)
    poses = ref.poses_from_increments(inc)
    with jax.enable_x64(True):
        off = _model(data, rm.NoiseModel(**{**noise.to_dict(), "meas_ang_sd": noise.meas_ang_sd * 1.05}))
        rb = float(J_rb_logmarginal(jnp.asarray(poses), off))
        assert abs(rb - _quadrature_logmarginal(poses, data, noise)) > 0.1


def _rb_errors(level, r_range, n_draws, seed=11):
    """RB marginal minus quadrature at the true path, and the spread (max - min) of that error over the RB
    posterior's mode and n_draws draws from its Laplace approximation (the paths the sampler visits: a constant
    error does not change the posterior, its variation does)."""
    noise = rm.NoiseModel.table7_1(level)
    data, inc, _ = _true_log("range_bearing", noise, r_range=r_range, seed=seed)
    m = _model(data, noise)
    mode, cov = _laplace(data, noise, inc)
    L = np.linalg.cholesky(cov)
    rng = np.random.default_rng(seed)
    paths = [inc, mode] + [mode + (L @ rng.standard_normal(mode.size)).reshape(mode.shape) for _ in range(n_draws)]
    err = []
    for path in paths:
        poses = ref.poses_from_increments(path)
        err.append(float(J_rb_logmarginal(jnp.asarray(poses), m)) - _quadrature_logmarginal(poses, data, noise))
    err = np.array(err)
    return err[0], float(err[1:].max() - err[1:].min())


# (level, geometry) -> (ranges in m, bound on |error at truth|, bound on the spread): the bounds are ~3x the
# numbers measured (module docstring).  Not measured: near at moderate / high and mid at high, where readings
# within ~pos_sd of the robot put the exact likelihood's wedge apex next to the sensor and no finite grid in the
# test's budget settles (the quadrature raises instead of reporting a number).
RB_CASES = {
    ("low", "near"): ((0.2, 0.5), 0.3, 8.0),
    ("low", "mid"): ((0.5, 1.0), 0.4, 2.5),
    ("low", "far"): ((2.0, 4.0), 0.1, 0.2),
    ("moderate", "mid"): ((0.5, 1.0), 0.5, 7.0),
    ("moderate", "far"): ((2.0, 4.0), 0.15, 0.4),
    ("high", "far"): ((2.0, 4.0), 0.25, 0.9),
}


def _check_rb_case(level, geom, n_draws):
    r_range, b_truth, b_spread = RB_CASES[level, geom]
    with jax.enable_x64(True):
        at_truth, spread = _rb_errors(level, r_range, n_draws=n_draws)
    print(f"range_bearing RB error, {level}, {geom}: at truth {at_truth:.3e}, spread {spread:.3e}")
    assert abs(at_truth) < b_truth and spread < b_spread, (level, geom, at_truth, spread)
    return at_truth, spread


@pytest.mark.slow
def test_range_bearing_rb_error_low_noise():
    """range-bearing at the low level: the linearised-Gaussian RB marginal against quadrature of the exact
    likelihood (prepare() folds the polar Jacobian log r into the constant, so the two are on one scale).
    At 2-4 m ranges the error is below 0.1 nats and varies by less than 0.2 over the posterior; at the
    simulator's 0.2-0.5 m it is larger (see the module docstring)."""
    at_truth, spread = _check_rb_case("low", "far", n_draws=2)
    assert abs(at_truth) < 0.1 and spread < 0.2
    _check_rb_case("low", "near", n_draws=2)


@pytest.mark.slow
@pytest.mark.parametrize("level,geom", list(RB_CASES))
def test_range_bearing_rb_error_levels(level, geom):
    """The Table 7.1 levels and three range bands, four posterior draws (prints the numbers; run with -s)."""
    _check_rb_case(level, geom, n_draws=4)
