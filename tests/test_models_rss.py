"""The RSS density (models/rss.py) against its exact SciPy reference (models/rss_reference.py) on random
networks, readings with repeats and one-way links, every variant; the local delta against the full density."""

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from sensorcal_jax.models import rss  # noqa: E402
from sensorcal_jax.models.rss_reference import reference_loglik, reference_logprior  # noqa: E402

# the density and the local delta as compiled programs (one per variant and shape; op by op every operation
# of every variant compiled at every shape)
_logdensity = jax.jit(rss.logdensity, static_argnums=(2, 3))
_local_delta = jax.jit(rss.local_delta, static_argnums=(4, 5))


def _network(seed, n=7, repeats=True):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 10, (n, 2))
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j and rng.uniform() < 0.7]
    tx, rx = [], []
    for i, j in pairs:
        k = rng.integers(1, 4) if repeats else 1
        tx += [i] * k
        rx += [j] * k
    tx, rx = np.array(tx), np.array(rx)
    y = -40 - 25 * np.log10(np.linalg.norm(x[tx] - x[rx], axis=1)) + rng.normal(0, 5, len(tx))
    return x, tx, rx, y


def _setup(x, tx, rx, y, variant):
    n = len(x)
    lower, upper = np.full((n, 2), -5.0), np.full((n, 2), 15.0)
    data, rho_active = rss.build_rss_data(tx, rx, y, n, variant.shared, lower, upper, np.zeros(n, bool))
    layout = rss.ChannelLayout(n, variant, rho_active)
    return data, layout


@pytest.mark.parametrize("variant", rss.VARIANTS, ids=lambda v: v.name)
@pytest.mark.parametrize("seed", [0, 1])
def test_density_equals_scipy_reference(variant, seed):
    x, tx, rx, y = _network(seed)
    data, layout = _setup(x, tx, rx, y, variant)
    prior = rss.RSSPrior()
    rng = np.random.default_rng(100 + seed)
    z = rng.normal(0, 1, layout.size)
    z[0] = rng.uniform(-60, -20)
    ch = {k: np.asarray(v, float) for k, v in rss.channel_values(jnp.asarray(z, jnp.float32), layout, prior).items()}
    ch = {k: (v if v.ndim else float(v)) for k, v in ch.items()}
    ref = reference_loglik(x, ch, tx, rx, y, variant) + reference_logprior(ch, prior, variant, layout.rho_active)
    pos = rss.pack(jnp.asarray(x, jnp.float32)[..., None], jnp.asarray(z, jnp.float32)[..., None])
    got = float(_logdensity(pos, data, layout, prior)[0])
    assert got == pytest.approx(ref, rel=2e-5, abs=2e-3)


def test_rho_active_only_with_repeats():
    x, tx, rx, y = _network(3, repeats=False)
    _, lay_dir = _setup(x, tx, rx, y, rss.RSSVariant(shared=False))
    _, lay_sh = _setup(x, tx, rx, y, rss.RSSVariant(shared=True))
    assert not lay_dir.rho_active and "rho" not in lay_dir.names
    assert lay_sh.rho_active  # some pair is measured both ways


@pytest.mark.parametrize("variant", [rss.RSSVariant(True, True, "student"), rss.RSSVariant(False, False)])
def test_local_delta_equals_difference_of_full_density(variant):
    x, tx, rx, y = _network(4)
    data, layout = _setup(x, tx, rx, y, variant)
    prior = rss.RSSPrior()
    rng = np.random.default_rng(5)
    C = 3
    z = rng.normal(0, 0.5, (layout.size, C))
    z[0] = -40
    pos = rss.pack(jnp.asarray(np.repeat(x[..., None], C, -1), jnp.float32), jnp.asarray(z, jnp.float32))
    base = _logdensity(pos, data, layout, prior)
    for site in range(len(x)):
        new = pos[site] + jnp.asarray(rng.normal(0, 1.0, (2, C)), jnp.float32)
        got = _local_delta(pos, site, new, data, layout, prior)
        want = _logdensity(pos.at[site].set(new), data, layout, prior) - base
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-4, atol=2e-3)
    out = _local_delta(pos, 0, pos[0] + 100.0, data, layout, prior)  # outside the prior box
    assert np.all(np.isneginf(np.asarray(out)))


def test_channel_roundtrip_and_bad_variant():
    layout = rss.ChannelLayout(4, rss.RSSVariant(True, True, "student"), True)
    prior = rss.RSSPrior()
    vals = {"p0": -37.0, "n": 2.4, "sigma": 5.4, "rho": 0.6, "nu": 7.0, "t": np.arange(4.0), "r": -np.arange(4.0)}
    z = rss.channel_to_z(vals, layout, prior)
    back = rss.channel_values(z, layout, prior, xp=np)
    for k in ("p0", "n", "sigma", "rho", "nu"):
        assert back[k] == pytest.approx(vals[k], rel=1e-9)
    np.testing.assert_allclose(back["t"], vals["t"])
    with pytest.raises(ValueError, match="tails"):
        rss.RSSVariant(tails="cauchy")
    with pytest.raises(ValueError, match="unknown name"):
        rss.RSSVariant.from_name("nope")
    assert {v.name for v in rss.VARIANTS} == {rss.RSSVariant.from_name(v.name).name for v in rss.VARIANTS}


def test_registry_rss_kind_is_the_iid_group_term():
    """measurement.py's rss kind (known channel, iid readings) equals models.rss' directed Gaussian groups with
    rho = 0, its logpdf scipy's, its Fisher information the CRLB peer's per-reading weight."""
    import scipy.stats

    from sensorcal_jax.localization.range.rss_peers import crlb_rss
    from sensorcal_jax.models.measurement import MeasurementModel

    m = MeasurementModel("rss", p0=-37.0, n=2.4, sigma_db=5.4)
    rng = np.random.default_rng(0)
    d = rng.uniform(1, 15, 50)
    r = m.sample(rng, d)
    np.testing.assert_allclose(m.logpdf(r, d, np), scipy.stats.norm(m.mean(d, np), 5.4).logpdf(r), rtol=1e-10)
    # a group of 3 readings at one distance, through the pair statistics
    y = np.array([-60.0, -57.5, -63.0])
    got = m.pair_loglik(7.0, 3.0, y.mean(), np.sum((y - y.mean()) ** 2), 0.0, np)
    ch = {"p0": -37.0, "n": 2.4, "sigma": 5.4, "rho": 0.0, "nu": np.inf, "t": np.zeros(2), "r": np.zeros(2)}
    stats = tuple(np.array([v]) for v in (3.0, y.mean(), np.sum((y - y.mean()) ** 2), 0.0, 0.0, 0.0))
    want = rss.group_loglik(np.array([7.0]), ch, stats, np.array([0]), np.array([1]), rss.RSSVariant(False), xp=np)
    assert got == pytest.approx(float(want[0]), rel=1e-12)
    # Fisher information of one reading = the CRLB's weight on one link (one anchor at distance 7, one unknown)
    x = np.array([[0.0, 0.0], [7.0, 0.0]])
    cr = crlb_rss(x, np.array([True, False]), np.array([0]), np.array([1]), 2.4, 5.4, rho=0.0, shared=False)
    fim = np.asarray(cr["fim"])  # one link along x: I(d) u u^T with u = (1, 0)
    assert fim[0, 0] == pytest.approx(float(m.fisher_information(7.0)), rel=1e-9) and abs(fim[1, 1]) < 1e-12
    assert m.range_estimate(float(m.mean(7.0, np)), 1.0, np)[0] == pytest.approx(7.0)
    with pytest.raises(ValueError, match="sigma_db must be a positive"):
        MeasurementModel("rss", sigma_db=-1.0)
