"""Ch.6 localization: the ring proposal leaves the exact posterior invariant, and the algorithms run end to end."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr
from summary_keys import RANGE_SUMMARY_KEYS

from sensorcal_jax.localization import PSLPSettings, localize, localize_batch
from sensorcal_jax.localization.range.proposals import ring_proposal
from sensorcal_jax.mcmc.single_site import build_sweep, init
from sensorcal_jax.models.range import MeasurementModel, build_range_data, local_delta, logdensity, numpy_logdensity
from sensorcal_jax.sim import simulate_range_network


def _grid_posterior(model, ranges, fixed_pos, free, lo, hi, n=400, directional=True):
    """Exact posterior of one free node on a grid (other nodes fixed): mean, cov, P(y > line)."""
    xs = np.linspace(lo, hi, n)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel()], 1)
    lp = np.empty(len(pts))
    conf = fixed_pos.copy()
    for k, p in enumerate(pts):
        conf[free] = p
        lp[k] = numpy_logdensity(model, conf, ranges, directional=directional)
    w = np.exp(lp - lp.max())
    w /= w.sum()
    mean = w @ pts
    cov = (pts - mean).T @ ((pts - mean) * w[:, None])
    return mean, cov, pts, w


def _noisy_ranges(pos, seed, sigma=None):
    """Readings of every pair: N(d, sigma) when ``sigma`` is given, else N(d, sqrt(d)) truncated at 0."""
    rng = np.random.default_rng(seed)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    if sigma is None:
        ranges = np.maximum(d + rng.normal(0, 1, d.shape) * np.sqrt(d), 0)
    else:
        ranges = d + rng.normal(0, sigma, d.shape)
    np.fill_diagonal(ranges, np.nan)
    return ranges


def _moment_z(x, mean, cov):
    """|z| of the sample mean and variance of C iid draws x (C, 2) against the exact moments."""
    C = x.shape[0]
    zm = (x.mean(0) - mean) / np.sqrt(np.diag(cov) / C)
    zv = (x.var(0, ddof=1) - np.diag(cov)) / (np.diag(cov) * math.sqrt(2 / (C - 1)))
    return np.abs(zm), np.abs(zv)


def _chains(model, ranges, pos, free, lo, hi, p_rot, p_ref, C, n_sweeps, seed, x0, p_tri=0.0, drop_hastings=False):
    n = ranges.shape[0]
    fixed = np.ones(n, bool)
    fixed[free] = False
    lower = np.tile([lo, lo], (n, 1)).astype(float)
    upper = np.tile([hi, hi], (n, 1)).astype(float)
    lower[fixed] = pos[fixed]
    upper[fixed] = pos[fixed]
    data = build_range_data(ranges, fixed, lower, upper, directional=True)
    prop = ring_proposal(data, None, p_rot, p_ref, p_tri, model)
    if drop_hastings:  # a deliberately wrong kernel, for the power checks
        fn = prop.fn
        prop = prop._replace(fn=lambda *a: (lambda o: (o[0], 0.0 * o[1], o[2]))(fn(*a)))
    sweep = build_sweep(lambda x, i, new: local_delta(model, data, x, i, new), order="random", proposal=prop)
    start = np.repeat(pos[:, :, None], C, axis=2)
    start[free] = np.asarray(x0)[:, None]
    st = init(jnp.asarray(start, jnp.float32), lambda x: logdensity(model, data, x))
    sites = jnp.asarray([free], jnp.int32)

    @jax.jit
    def run(key, st):
        def body(s, k):
            s, info = sweep(k, s, jnp.full((n, 1), 3.0), sites)
            return s, None

        return jax.lax.scan(body, st, jax.random.split(key, n_sweeps))[0]

    return np.asarray(run(jax.random.key(seed), st).position)[free].T  # (C, 2)


@pytest.mark.slow
def test_ring_moves_keep_the_exact_posterior_two_beacon_mirror_modes():
    """Two beacons: the posterior of a sensor has two mirror modes across the beacon line.

    All chains start in the LOWER mode.  With the reflection move the chains must
    reach the grid-exact mode masses; a random walk alone stays in the start mode
    (checked too, so the test has power).  Final states of C independent chains
    are iid draws; P(upper) has binomial sd sqrt(p(1-p)/C).
    """
    model = MeasurementModel("gaussian_const", sigma=2.0)
    pos = np.array([[40.0, 50.0], [60.0, 50.0], [52.0, 62.0]])
    ranges = _noisy_ranges(pos, 0, sigma=2.0)
    ranges[0, 1] = ranges[1, 0] = np.nan
    mean, cov, pts, w = _grid_posterior(model, ranges, pos, 2, 0.0, 100.0, n=300)
    p_upper = float(w[pts[:, 1] > 50.0].sum())
    assert 0.3 < p_upper < 0.7  # genuinely bimodal
    C = 3000
    x = _chains(model, ranges, pos, 2, 0.0, 100.0, 0.2, 0.3, C, 150, 1, [52.0, 38.0])
    frac = float(np.mean(x[:, 1] > 50.0))
    sd = math.sqrt(p_upper * (1 - p_upper) / C)
    assert abs(frac - p_upper) < 4.5 * sd, (frac, p_upper, sd)
    # |y - 50| is unimodal: compare its mean with the grid (MC sd from the grid variance)
    a = np.abs(pts[:, 1] - 50.0)
    m_a, v_a = w @ a, w @ (a - w @ a) ** 2
    assert abs(np.mean(np.abs(x[:, 1] - 50.0)) - m_a) < 4.5 * math.sqrt(v_a / C)
    # power: without the ring moves, the chains stay in the lower mode
    x_rw = _chains(model, ranges, pos, 2, 0.0, 100.0, 0.0, 0.0, 500, 150, 2, [52.0, 38.0])
    assert np.mean(x_rw[:, 1] > 50.0) < 0.05


@pytest.mark.slow
def test_ring_moves_keep_the_exact_posterior_three_beacons():
    """Three beacons, sqrt-distance noise: mean and covariance of iid final states vs grid quadrature."""
    model = MeasurementModel("gaussian_sqrt")
    pos = np.array([[30.0, 30.0], [70.0, 35.0], [45.0, 75.0], [62.0, 58.0]])
    ranges = _noisy_ranges(pos, 4)
    for i in range(3):
        for j in range(3):
            ranges[i, j] = np.nan
    mean, cov, _, _ = _grid_posterior(model, ranges, pos, 3, 0.0, 100.0, n=300)
    C = 3000
    x = _chains(model, ranges, pos, 3, 0.0, 100.0, 0.25, 0.25, C, 120, 3, [20.0, 80.0])
    z, zv = _moment_z(x, mean, cov)
    assert np.all(z < 4.5), z
    assert np.all(zv < 4.5), zv


def _four_central_beacons(seed):
    """Ch.6 §3's first stage for one sensor: four beacons near the centre, the sensor near a
    corner; sqrt-distance noise.  Its box posterior has stranding local maxima in far corners."""
    pos = np.array([[64.7, 64.2], [42.6, 68.5], [44.5, 39.0], [73.1, 44.1], [92.0, 9.0]])
    ranges = _noisy_ranges(pos, seed)
    ranges[:4, :4] = np.nan
    return pos, ranges


@pytest.mark.slow
def test_trilateration_move_keeps_the_exact_posterior_and_escapes_a_far_corner():
    """Trilateration alone (no walk-breaking ring moves), all chains started in the OPPOSITE
    corner (2, 98), where the box makes a local maximum: the iid final states of C chains must
    match the grid posterior's mean and variance (z on the MC sd), and the plain random walk
    from the same start must stay stranded (the test has power)."""
    model = MeasurementModel("gaussian_sqrt")
    pos, ranges = _four_central_beacons(3)
    mean, cov, pts, w = _grid_posterior(model, ranges, pos, 4, 0.0, 100.0, n=300)
    C = 3000
    x = _chains(model, ranges, pos, 4, 0.0, 100.0, 0.0, 0.0, C, 150, 5, [2.0, 98.0], p_tri=0.3)
    z, zv = _moment_z(x, mean, cov)
    assert np.all(z < 4.5), z
    assert np.all(zv < 4.5), zv
    far = np.linalg.norm(pts - [2.0, 98.0], axis=1) < 40
    assert w[far].sum() < 1e-6  # the start corner holds no posterior mass
    x_rw = _chains(model, ranges, pos, 4, 0.0, 100.0, 0.0, 0.0, 500, 150, 6, [2.0, 98.0])
    assert np.mean(np.linalg.norm(x_rw - [2.0, 98.0], axis=1) < 40) > 0.9


@pytest.mark.slow
def test_trilateration_hastings_factor_on_an_elongated_posterior():
    """Two beacons seen almost head-on: the sensor's posterior is long across the beacon line
    (sd 0.56 x 5.0) while the trilateration proposal is a round Gaussian, so q varies strongly
    over the posterior.  With the Hastings factor the iid final states match the grid; with it
    dropped the y variance is off by > 5 MC sd (the test has power against a wrong factor)."""
    model = MeasurementModel("gaussian_const", sigma=1.0)
    pos = np.array([[40.0, 50.0], [60.0, 50.0], [50.0, 53.0]])
    ranges = _noisy_ranges(pos, 0, sigma=1.0)
    ranges[0, 1] = ranges[1, 0] = np.nan
    mean, cov, _, _ = _grid_posterior(model, ranges, pos, 2, 0.0, 100.0, n=400)
    C = 3000

    def z_scores(x):
        return np.concatenate(_moment_z(x, mean, cov))

    good = z_scores(_chains(model, ranges, pos, 2, 0.0, 100.0, 0.0, 0.0, C, 150, 5, [50.0, 40.0], p_tri=0.6))
    assert np.all(good < 4.5), good
    bad = z_scores(
        _chains(model, ranges, pos, 2, 0.0, 100.0, 0.0, 0.0, C, 150, 5, [50.0, 40.0], p_tri=0.6, drop_hastings=True)
    )
    assert bad.max() > 5.0, bad


def test_trilateration_proposal_density_is_normalised():
    """q of move 3 (two Gaussians plus the uniform defensive part) integrates to 1 over the box
    when the Gaussians sit well inside: the Hastings factor uses its exact constants."""
    from sensorcal_jax.localization.range.proposals import circle_points, trilateration_log_q

    xj, xk = np.array([40.0, 45.0]), np.array([60.0, 52.0])
    cp, cm = circle_points(xj, xk, 18.0, 15.0, np)
    assert abs(np.linalg.norm(cp - xj) - 18.0) < 1e-9 and abs(np.linalg.norm(cm - xk) - 15.0) < 1e-9
    lo, hi = np.zeros(2), np.full(2, 100.0)
    g = np.linspace(0.025, 99.975, 2000)
    X, Y = np.meshgrid(g, g, indexing="ij")
    y = np.stack([X.ravel(), Y.ravel()])
    q = np.exp(trilateration_log_q(y, cp[:, None], cm[:, None], 9.0, lo, hi, np))
    assert abs(q.sum() * 0.05**2 - 1.0) < 1e-3
    # circles that miss: both points are the radical-line foot, on the centre line
    a, b = circle_points(xj, xk, 5.0, 5.0, np)
    np.testing.assert_allclose(a, b)
    u = (xk - xj) / np.linalg.norm(xk - xj)
    assert abs(u[0] * (a - xj)[1] - u[1] * (a - xj)[0]) < 1e-9


def test_trilateration_settings_are_validated():
    with pytest.raises(ValueError, match="p_trilat"):
        PSLPSettings(p_trilat=1.2)
    with pytest.raises(ValueError, match="p_rotate \\+ p_reflect \\+ p_trilat"):
        PSLPSettings(p_rotate=0.4, p_reflect=0.4, p_trilat=0.3)


@pytest.mark.slow
def test_nuts_final_stage_samples_the_exact_box_truncated_posterior():
    """final_moves="nuts": the sigmoid transform of the box prior (with its Jacobian) is
    exact.  The box [0, 62]^2 cuts the posterior of a sensor at (62, 58), so a missing
    or wrong Jacobian, or ignoring the box, moves the mean/variance by many MC sd.
    The last draws of C independent chains are iid."""
    from sensorcal_jax.localization.range.pslp import _nuts_stage
    from sensorcal_jax.models.range import data_terms

    model = MeasurementModel("gaussian_sqrt")
    pos = np.array([[30.0, 30.0], [70.0, 35.0], [45.0, 75.0], [62.0, 58.0]])
    ranges = _noisy_ranges(pos, 4)
    ranges[:3, :3] = np.nan
    lo, hi = 0.0, 62.0
    mean, cov, _, _ = _grid_posterior(model, ranges, pos, 3, lo, hi, n=300)
    mean_wide, _, _, _ = _grid_posterior(model, ranges, pos, 3, 0.0, 100.0, n=300)
    C = 1500
    # the box matters: truncated and untruncated means differ by many MC sd
    assert np.max(np.abs(mean - mean_wide) / np.sqrt(np.diag(cov) / C)) > 15
    n = 4
    fixed = np.array([True, True, True, False])
    lower = np.tile([lo, lo], (n, 1)).astype(float)
    upper = np.tile([hi, hi], (n, 1)).astype(float)
    lower[fixed] = pos[fixed]
    upper[fixed] = pos[fixed]
    data = build_range_data(ranges, fixed, lower, upper, directional=True)
    start = np.repeat(pos[:, :, None], C, axis=2)
    # the final stage starts where the iterative stages left the particles: near the
    # posterior (a start far out on the steep tails would need its own warm-up)
    start[3] = np.random.default_rng(1).uniform([52.0, 50.0], [62.0, 62.0], size=(C, 2)).T
    f = jax.jit(lambda k, p: _nuts_stage(model, data_terms(data), 200, 25, 1, k, p, data))
    draws, (acc, div, lf, step) = f(jax.random.key(7), jnp.asarray(start, jnp.float32))
    x = np.asarray(draws)[-1, 3].T  # (C, 2)
    assert np.all(np.asarray(draws)[:, :3] == pos[:3, :, None])  # beacons untouched
    assert np.all((x >= lo) & (x <= hi))
    z, zv = _moment_z(x, mean, cov)
    assert np.all(z < 4.5), z
    assert np.all(zv < 4.5), zv
    assert float(np.mean(acc)) > 0.5


def test_nuts_final_stage_end_to_end():
    prob = simulate_range_network(seed=3, n_sensors=8, n_beacons=4)
    st = dict(n_particles=8, sensors_per_iteration=4, sweeps_per_stage=60, n_draws=6)
    post = localize(
        prob, settings=PSLPSettings(final_moves="nuts", nuts_warmup=100, nuts_thin=2, **st), seed=0, progress=False
    )
    assert post.samples.shape == (8, 6, 12, 2)
    summ = post.summary()
    k = summ["final_kernel"]
    assert k["kernel"] == "nuts" and k["steps_per_particle"] == 12 and 0 < k["acceptance"] <= 1
    # a weakly determined network (CRLB RMSE 4.7; the ring sampler gives RMSE 8.2-8.3 here);
    # a stuck or wrong NUTS stage sits near the prior's spread (~30)
    assert summ["rmse"] < 2.0 * summ["crlb_rmse"], (summ["rmse"], summ["crlb_rmse"])


@pytest.fixture(scope="module")
def small_runs():
    probs = [simulate_range_network(seed=s, n_sensors=10) for s in (11, 12)]
    st = PSLPSettings(n_particles=12, sensors_per_iteration=4, sweeps_per_stage=120, final_sweeps=80, n_draws=8, thin=3)
    posts = localize_batch(probs, settings=st, seed=5, progress=False)
    again = localize_batch(probs, settings=st, seed=5, progress=False)
    return probs, st, posts, again


def test_iterative_localizes_small_networks(small_runs):
    probs, st, posts, _ = small_runs
    for p in posts:
        s = p.summary()
        assert p.samples.shape == (12, 8, 14, 2)
        for key in (*RANGE_SUMMARY_KEYS, "initial_error"):
            assert key in s
        # beacons never move
        assert np.all(p.samples[:, :, :4, :] == p.truth[None, None, :4, :].astype(np.float32))
        # the range data improve on the beacon-only estimate and land near the truth
        assert s["mean_error"] < 0.7 * s["initial_error"], s
        assert s["mean_error"] < 6.0, s
        assert s["n_proposals"] == (3 * 120 + 60 + 80 + 8 * 3) * 10


def test_same_seed_same_numbers(small_runs):
    _, _, posts, again = small_runs
    for a, b in zip(posts, again):
        np.testing.assert_array_equal(a.samples, b.samples)


def test_posterior_file_and_plot(small_runs, tmp_path):
    post = small_runs[2][0]
    path = tmp_path / "posterior.nc"
    post.to_netcdf(path)
    ds = xr.open_dataset(path, group="posterior")
    assert ds["position"].dims == ("chain", "draw", "node", "coord")
    assert ds["position"].shape == (12, 8, 14, 2)
    np.testing.assert_allclose(ds["position"].values, post.samples)
    import matplotlib

    matplotlib.use("Agg")
    ax = post.plot()
    ax.figure.savefig(tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_other_algorithms_and_beacon_free_mode():
    prob = simulate_range_network(seed=3, n_sensors=8, n_beacons=4)
    st = dict(n_particles=8, sensors_per_iteration=4, sweeps_per_stage=60, final_sweeps=60, n_draws=4, thin=2)
    std = localize(
        prob, settings=PSLPSettings(algorithm="standard", final_moves="random_walk", **st), seed=0, progress=False
    )
    rnd = localize(prob, settings=PSLPSettings(algorithm="random_order", **st), seed=0, progress=False)
    assert std.n_proposals == rnd.n_proposals  # equal budgets
    assert "initial_error" not in std.summary()
    # beacon-free: the same network, beacons demoted to sensors; a well-conditioned frame:
    # a, b the farthest pair, c the node farthest from their line
    free = dict(prob)
    free["anchors"] = np.zeros(0, int)
    free["anchor_positions"] = np.zeros((0, 2))
    x = prob["positions"]
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    a, b = np.unravel_index(np.argmax(d), d.shape)
    u = (x[b] - x[a]) / d[a, b]
    off = np.abs((x - x[a]) @ np.array([-u[1], u[0]]))
    c = int(np.argmax(off))
    st_free = dict(st, sweeps_per_stage=300, final_sweeps=300)
    post = localize(free, settings=PSLPSettings(frame=(a, b, c), **st_free), seed=0, progress=False)
    s = post.samples
    assert np.all(s[:, :, a, :] == 0.0)  # a at the origin
    assert np.all(s[:, :, b, 1] == 0.0) and np.all(s[:, :, b, 0] >= 0)  # b on the +x axis
    assert np.all(s[:, :, c, 1] >= 0)  # c in the upper half plane
    summ = post.summary()
    # errors in the frame of (a, b, c) include the frame's own uncertainty (8.4 measured);
    # a sampler that failed would sit near the prior's spread (~60)
    assert summ["mean_error"] < 12.0, summ["mean_error"]


def test_bad_settings_and_inputs():
    with pytest.raises(ValueError, match="algorithm"):
        PSLPSettings(algorithm="gibbs")
    with pytest.raises(ValueError, match="final_moves"):
        PSLPSettings(final_moves="hmc")
    with pytest.raises(ValueError, match="nuts_thin"):
        PSLPSettings(final_moves="nuts", nuts_thin=0)
    with pytest.raises(ValueError, match="n_particles"):
        PSLPSettings(n_particles=1)
    with pytest.raises(ValueError, match="frame"):
        PSLPSettings(frame=(1, 1, 2))
    with pytest.raises(ValueError, match="tune_windows"):
        PSLPSettings(sweeps_per_stage=10, tune_windows=6, tune_window_sweeps=10)
    prob = simulate_range_network(seed=0, n_sensors=5)
    prob["ranges"][5, 6] = 0.0
    with pytest.raises(ValueError, match="lognormal"):
        localize(prob, model=MeasurementModel("lognormal"), progress=False)
    with pytest.raises(ValueError, match="same number of nodes"):
        localize_batch(
            [simulate_range_network(seed=0, n_sensors=5), simulate_range_network(seed=0, n_sensors=6)], progress=False
        )
    prob = simulate_range_network(seed=0, n_sensors=5)
    with pytest.raises(ValueError, match="frame"):
        localize(prob, settings=PSLPSettings(frame=(4, 5, 6)), progress=False)
