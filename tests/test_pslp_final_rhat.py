"""``PSLPSettings.final_rhat``: the final stage draws chunks of ``n_draws`` more until the particles agree.

One small network (12 sensors, 3 beacons) and one compiled stage shape serve every case: without the setting
the draws are the fixed ``n_draws``; with an unreachable target every chunk is drawn and the first chunk is the
run without the setting, draw for draw (the extension only appends); with a reachable one the run stops as soon
as the R-hat over all draws so far is at or below it."""

import numpy as np
import pytest

from sensorcal_jax.localization.range.pslp import PSLPSettings, localize
from sensorcal_jax.mcmc import diagnostics
from sensorcal_jax.sim.range_network import simulate_range_network

BASE = dict(
    algorithm="standard", n_particles=4, final_sweeps=4, n_draws=4, thin=1, tune_windows=1, tune_window_sweeps=2
)


@pytest.fixture(scope="module")
def problem():
    return simulate_range_network(seed=5, n_sensors=12, n_beacons=3, area=30.0)


def _rhat(post):
    return _rhat_of(post.samples, post.fixed)


@pytest.fixture(scope="module")
def runs(problem):
    plain = localize(problem, settings=PSLPSettings(**BASE), seed=2, progress=False)
    capped = localize(
        problem, settings=PSLPSettings(**BASE, final_rhat=1.0001, final_max_chunks=3), seed=2, progress=False
    )
    return plain, capped


def test_an_unreachable_target_draws_every_chunk_and_appends_to_the_plain_run(runs):
    plain, capped = runs
    assert plain.samples.shape[1] == 4 and capped.samples.shape[1] == 3 * 4
    np.testing.assert_array_equal(capped.samples[:, :4], plain.samples)  # the first chunk is the plain run
    assert not np.array_equal(capped.samples[:, 4:8], capped.samples[:, 8:])  # later chunks move on
    assert capped.draw_acceptance.shape == (4, 12)
    assert capped.summary()["max_split_rhat"] == pytest.approx(_rhat(capped))
    assert capped.n_proposals > plain.n_proposals


def test_a_reachable_target_stops_at_the_first_chunk_that_meets_it(problem, runs):
    _, capped = runs
    # the R-hat over the first c chunks of the capped run (same seed, same chunks), c = 1, 2, 3
    values = [_rhat_of(capped.samples[:, : 4 * c], capped.fixed) for c in (1, 2, 3)]
    finite = [v for v in values if np.isfinite(v)]
    assert finite, values
    target = min(finite) + 1e-9  # met first after `want` chunks
    want = next(c for c, v in enumerate(values, 1) if v <= target)
    post = localize(
        problem, settings=PSLPSettings(**BASE, final_rhat=target, final_max_chunks=3), seed=2, progress=False
    )
    assert post.samples.shape[1] == 4 * want
    np.testing.assert_array_equal(post.samples, capped.samples[:, : 4 * want])


def _rhat_of(samples, fixed):
    return float(np.max(diagnostics.split_rhat(samples[:, :, ~fixed, :])))


@pytest.mark.parametrize(
    "bad, msg",
    [
        (dict(final_rhat=1.0), "final_rhat must be null or a number > 1"),
        (dict(final_rhat=float("nan")), "final_rhat must be null or a number > 1"),
        (dict(final_rhat=True), "final_rhat must be null or a number > 1"),
        (dict(final_rhat=1.05, final_moves="nuts"), "final_rhat extends the ring"),
        (dict(final_max_chunks=0), "final_max_chunks must be a positive integer"),
    ],
)
def test_bad_final_rhat_settings_are_refused(bad, msg):
    with pytest.raises(ValueError, match=msg):
        PSLPSettings(**bad)
