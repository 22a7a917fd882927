"""The RSS oracle checks: no angular structure on the model's own noise, and the structure found where it was
put (readings shifted by a field over direction)."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("jax")

from sensorcal_jax.localization.range import rss_oracle
from sensorcal_jax.models import rss
from sensorcal_jax.sim.rss_network import simulate_rss_network


def test_no_angular_correlation_on_the_models_own_noise():
    p = simulate_rss_network(seed=11, n_nodes=30, area=(14.0, 13.0))
    for row in rss_oracle.angular_correlation(p):
        # removing each node's mean leaves a bias of about -1/(links - 1) ~ -0.035; 5 se beside it
        assert abs(row["correlation"] + 0.035) < 5 * row["se"] + 0.02, row


def test_directional_shadowing_is_found():
    p = simulate_rss_network(seed=12, n_nodes=30, area=(14.0, 13.0), sigma_db=3.0)
    rng = np.random.default_rng(0)
    t = p.truth
    # each node shadows the links leaving it towards a random direction (a wall on one side): +-6 dB lobes
    phase = rng.uniform(0, 2 * np.pi, p.n_nodes)
    v = t[p.rx] - t[p.tx]
    ang = np.arctan2(v[:, 1], v[:, 0])
    shift = 6.0 * np.cos(ang - phase[p.tx]) + 6.0 * np.cos(ang + np.pi - phase[p.rx])
    q = dataclasses.replace(p, rss_db=p.rss_db + shift)
    rows = rss_oracle.angular_correlation(q)
    # well outside the noise the first test bounds (5 se and the mean-removal bias)
    assert rows[0]["correlation"] > 5 * rows[0]["se"] + 0.05
    assert rows[-1]["correlation"] < -(5 * rows[-1]["se"] + 0.05)


def test_truth_is_plausible_under_the_right_model():
    p = simulate_rss_network(seed=13, n_nodes=20, area=(12.0, 12.0))
    r = rss_oracle.truth_vs_mode(p, rss.RSSVariant(shared=True), p.truth)
    assert r["chi2_dof"] == 2 * (p.n_nodes - 4)
    assert abs(r["z"]) < 4  # the chi-square's own spread: z is about standard normal under the model
