"""posterior.nc for large networks: thinned draws, the summary from all draws, and the file says so."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from sensorcal_jax.io.ranges import validate_range_data
from sensorcal_jax.localization.range import metrics
from sensorcal_jax.localization.range.posterior import RangePosterior
from sensorcal_jax.localization.range.pslp import PSLPSettings
from sensorcal_jax.models.range import MeasurementModel
from sensorcal_jax.sim import simulate_range_network


def _posterior(format="sparse"):
    prob = validate_range_data(
        simulate_range_network(seed=1, n_sensors=30, area=60.0, sensing_range=30.0, format=format)
    )
    rng = np.random.default_rng(0)
    n = prob.n_nodes
    fixed = np.zeros(n, bool)
    fixed[prob.anchors] = True
    samples = prob.positions + rng.normal(0, 1.0, (3, 41, n, 2)) * ~fixed[:, None]
    return RangePosterior(
        samples=samples,
        problem=prob,
        truth=prob.positions,
        fixed=fixed,
        model=MeasurementModel("gaussian_sqrt"),
        settings=PSLPSettings(),
        n_proposals=100,
        runtime_s=1.0,
        log_density=rng.normal(size=(3, 41)),
        draw_acceptance=rng.uniform(size=(3, 41)),
    )


def test_thinned_file_keeps_the_summary_of_all_draws(tmp_path):
    post = _posterior()
    path = tmp_path / "posterior.nc"
    post.to_netcdf(path, max_draws=10)
    with (
        xr.open_dataset(path, group="posterior") as p,
        xr.open_dataset(path, group="constant_data") as c,
        xr.open_dataset(path, group="sample_stats") as s,
    ):
        assert p.position.shape == (3, 9, post.n_nodes, 2)  # 41 draws, at most 10: every 5th (0, 5, ..., 40)
        np.testing.assert_array_equal(p.position.values, post.samples[:, ::5])
        assert (p.attrs["thinned"], p.attrs["thin_step"], p.attrs["draws_total"], p.attrs["draws_kept"]) == (
            1,
            5,
            41,
            9,
        )
        np.testing.assert_array_equal(s.lp.values, post.log_density[:, ::5])
        np.testing.assert_array_equal(s.acceptance_rate.values, post.draw_acceptance[:, ::5])
        # the summary is of all 3 x 41 draws, not of the kept ones
        np.testing.assert_allclose(c.posterior_mean.values, post.flat_samples.mean(0))
        assert not np.allclose(c.posterior_mean.values, post.samples[:, ::5].reshape(-1, post.n_nodes, 2).mean(0))
        np.testing.assert_allclose(c.posterior_cov.values, post.cov)
        np.testing.assert_array_equal(c.covered_90.values, metrics.coverage_mask(post.flat_samples, post.truth, 0.9))
        # the ellipse: semi-axes^2 = chi2_2(0.9) x eigenvalues of the covariance
        from scipy import stats

        free = ~post.fixed
        ev = np.linalg.eigvalsh(post.cov[free])
        np.testing.assert_allclose(c.ellipse_90.values[free, :2] ** 2, stats.chi2.ppf(0.9, 2) * ev[:, ::-1], rtol=1e-9)


def test_unthinned_file_says_so_and_bad_options_are_refused(tmp_path):
    post = _posterior(format="dense")
    path = tmp_path / "p.nc"
    post.to_netcdf(path)
    with xr.open_dataset(path, group="posterior") as p:
        assert p.position.shape[1] == 41 and p.attrs["thinned"] == 0 and p.attrs["thin_step"] == 1
    post.to_netcdf(path, thin=4)
    with xr.open_dataset(path, group="posterior") as p:
        assert p.position.shape[1] == 11 and p.attrs["thin_step"] == 4
    with pytest.raises(ValueError, match="max_draws"):
        post.to_netcdf(path, max_draws=0)


def test_posterior_crlb_from_coo_equals_the_dense_weights():
    """RangePosterior.crlb reads the COO readings; on a dense problem it equals the former dense call."""
    from sensorcal_jax.models.range import observation_weights

    for fmt in ("dense", "sparse"):
        post = _posterior(format=fmt)
        w = observation_weights(post.problem.ranges, post.problem.directional)
        ref = metrics.crlb(post.truth, np.flatnonzero(post.fixed), w, post.model)
        got = post.crlb()
        np.testing.assert_array_equal(got["cov"], ref["cov"])
        assert got is post.crlb()  # computed once
