"""The ownership log likelihood p(L, O | theta) (thesis Ch.3 §2) against its NumPy oracle.

Properties:
* the six-edge local change of Eq. 3.2 (``numpy_local_delta``) equals the
  difference of two full oracle evaluations, on random small problems
  (hypothesis), both delay families, with the SSL branch active, zero entries
  in A and ln_ssl = -inf;
* the JAX ``loglik`` / ``local_delta`` (float32, chains in the trailing axis)
  equal the float64 oracle (relative tolerance 1e-5 of the magnitude);
* the same two properties for the optional tail-swap move (``swap_delta``);
* the thesis' NumPy reference sampler scores edges exactly like the oracle;
* the SSL rule on a hand-computed example.

Shapes are fixed (n = 9 observations, M = 3 sensors, N = 3 agents, 4 chains)
so each JAX function compiles once per family.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensorcal_jax.models import ownership as ow
from sensorcal_jax.topology.reference import NumpyOwnershipSampler

N_OBS, M, N_AG, C = 9, 3, 3, 4


def _problem(seed: int, family: str, ln_ssl: float, zero_frac: float):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 12.0, N_OBS))
    if seed % 3 == 0:
        t[3] = t[2]  # a tie: zero delay
    s = rng.integers(0, M, N_OBS)
    A = rng.dirichlet(np.ones(M + 1), size=M + 1)
    A[M, M] = 0.0
    kill = rng.random((M + 1, M + 1)) < zero_frac
    kill[:, M] = False  # keep the SS column/row positive so the outlier branch exists
    kill[M, :] = False
    A[kill] = 0.0
    A[M, M] = 0.0
    A /= A.sum(1, keepdims=True)
    mu = rng.uniform(0.5, 4.0, (M, M))
    sd = rng.uniform(0.3, 2.5, (M, M))
    th = ow.make_params(A, mu, sd, ln_ssl, xp=np)
    data = ow.make_data(t, s, M, xp=np)
    owner = rng.integers(0, N_AG, (N_OBS, C))
    return data, th, owner, rng


def _close(a, b, scale_tol=1e-5):
    a, b = float(a), float(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= scale_tol * max(1.0, abs(b))


_jit_loglik = jax.jit(ow.loglik, static_argnames=("n_agents", "family"))
_jit_delta = jax.jit(ow.local_delta, static_argnames=("n_agents", "family"))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10**6),
    family=st.sampled_from(ow.FAMILIES),
    ln_ssl=st.sampled_from([-math.inf, -6.0, -3.0, -1.5]),
    zero_frac=st.sampled_from([0.0, 0.3]),
    k=st.integers(0, N_OBS - 1),
    shift=st.integers(1, N_AG - 1),
)
def test_local_delta_equals_difference_of_full_logliks(seed, family, ln_ssl, zero_frac, k, shift):
    data, th, owner, _ = _problem(seed, family, ln_ssl, zero_frac)
    dj = ow.make_data(data.times, data.sensor, M)
    thj = ow.make_params(*th)
    for c in range(C):
        o = owner[:, c]
        x = (int(o[k]) + shift) % N_AG
        o2 = o.copy()
        o2[k] = x
        old = ow.numpy_loglik(data, th, o, N_AG, family)
        new = ow.numpy_loglik(data, th, o2, N_AG, family)
        d = ow.numpy_local_delta(data, th, o, k, x, N_AG, family)
        # the reference sampler's fast scorer agrees with the oracle
        smp = NumpyOwnershipSampler(data, th, o, N_AG, family)
        assert _close(smp.logp, old, 1e-9)
        if math.isfinite(old):  # the delta of a state of zero likelihood is undefined
            want = new - old
            assert _close(d, want, 1e-9), (d, want)
            assert _close(smp.delta(k, x), d, 1e-9)
    # JAX (float32) vs the oracle, all chains at once
    ll = np.asarray(_jit_loglik(dj, thj, jnp.asarray(owner, jnp.int32), n_agents=N_AG, family=family))
    for c in range(C):
        assert _close(ll[c], ow.numpy_loglik(data, th, owner[:, c], N_AG, family)), (c, ll[c])
    xs = (owner[k] + shift) % N_AG
    dl = np.asarray(
        _jit_delta(dj, thj, jnp.asarray(owner, jnp.int32), k, jnp.asarray(xs, jnp.int32), n_agents=N_AG, family=family)
    )
    for c in range(C):
        ref = ow.numpy_local_delta(data, th, owner[:, c], k, int(xs[c]), N_AG, family)
        if math.isfinite(ow.numpy_loglik(data, th, owner[:, c], N_AG, family)):
            assert _close(dl[c], ref, 1e-4), (c, dl[c], ref)


_jit_swap = jax.jit(ow.swap_delta, static_argnames=("family",))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10**6),
    family=st.sampled_from(ow.FAMILIES),
    ln_ssl=st.sampled_from([-math.inf, -4.0, -2.0]),
    cut=st.integers(0, N_OBS),
    x=st.integers(0, N_AG - 1),
    shift=st.integers(1, N_AG - 1),
)
def test_swap_delta_equals_difference_of_full_logliks(seed, family, ln_ssl, cut, x, shift):
    """Agents x and y exchange all their observations from index ``cut`` on (the optional tail-swap move)."""
    data, th, owner, _ = _problem(seed, family, ln_ssl, 0.3)
    y = (x + shift) % N_AG
    ends = []
    for c in range(C):
        o = owner[:, c]
        o2 = o.copy()
        tail = o2[cut:]
        ix, iy = tail == x, tail == y
        tail[ix], tail[iy] = y, x
        old = ow.numpy_loglik(data, th, o, N_AG, family)
        d = ow.numpy_swap_delta(data, th, o, cut, x, y, N_AG, family)
        if math.isfinite(old):
            assert _close(d, ow.numpy_loglik(data, th, o2, N_AG, family) - old, 1e-9)
        e = []
        for a in (x, y):
            before, after = np.flatnonzero(o[:cut] == a), np.flatnonzero(o[cut:] == a)
            e += [int(before[-1]) if before.size else -1, int(after[0]) + cut if after.size else N_OBS]
        ends.append(e)
    ends = np.array(ends).T  # (4, C): p_x, f_x, p_y, f_y
    dj = _jit_swap(ow.make_data(data.times, data.sensor, M), ow.make_params(*th), *jnp.asarray(ends), family=family)
    for c in range(C):
        if math.isfinite(ow.numpy_loglik(data, th, owner[:, c], N_AG, family)):
            assert _close(dj[c], ow.numpy_swap_delta(data, th, owner[:, c], cut, x, y, N_AG, family), 1e-4)


_jit_edge_terms = jax.jit(ow.edge_terms, static_argnums=4)  # one program, not one per operation


@pytest.mark.parametrize("family", ow.FAMILIES)
def test_edge_scores_jax_vs_numpy_all_pairs(family):
    data, th, _, _ = _problem(5, family, -2.0, 0.3)
    dj = ow.make_data(data.times, data.sensor, M)
    thj = ow.make_params(*th)
    us, vs = np.meshgrid(np.arange(-1, N_OBS + 1), np.arange(-1, N_OBS + 1), indexing="ij")
    keep = us < vs
    us, vs = us[keep], vs[keep]
    sc, kind, *_ = _jit_edge_terms(dj, thj, jnp.asarray(us), jnp.asarray(vs), family)
    sc, kind = np.asarray(sc), np.asarray(kind)
    for a, b, s_j, k_j in zip(us, vs, sc, kind):
        s_n, k_n = ow.numpy_edge(data, th, int(a), int(b), family)
        assert k_j == k_n
        assert _close(s_j, s_n, 1e-5)
    assert {ow.KIND_DIRECT, ow.KIND_OUTLIER, ow.KIND_START, ow.KIND_END, ow.KIND_EMPTY} <= set(kind.tolist())


def test_delay_densities_match_scipy():
    dt = np.array([0.0, 0.3, 1.0, 2.5, 7.0])
    for mu, sd in [(2.0, 1.0), (1.0, 2.0), (5.0, 0.5)]:
        tn = scipy.stats.truncnorm(-mu / sd, np.inf, loc=mu, scale=sd)
        ga = scipy.stats.gamma((mu / sd) ** 2, scale=sd * sd / mu)
        for x in dt:
            assert ow.numpy_delay_logpdf(x, mu, sd, "truncnorm") == pytest.approx(tn.logpdf(x), rel=1e-10)
            if x > 0:
                assert ow.numpy_delay_logpdf(x, mu, sd, "gamma") == pytest.approx(ga.logpdf(x), rel=1e-10)
        j = np.asarray(ow.delay_logpdf(jnp.asarray(dt[1:]), mu, sd, "truncnorm"))
        np.testing.assert_allclose(j, tn.logpdf(dt[1:]), rtol=1e-5)
    assert ow.numpy_delay_logpdf(-0.1, 1.0, 1.0) == -math.inf


def test_ssl_rule_by_hand():
    """Two sensors; one agent sees 0 -> 1 after 2.0 (likely) then 1 -> 0 after 30 (far in the tail)."""
    A = np.array([[0.1, 0.6, 0.3], [0.5, 0.2, 0.3], [0.4, 0.6, 0.0]])
    mu = np.full((2, 2), 2.0)
    sd = np.full((2, 2), 1.0)
    ln_ssl = -8.0
    th = ow.make_params(A, mu, sd, ln_ssl, xp=np)
    data = ow.make_data([0.0, 2.0, 32.0], [0, 1, 0], 2, xp=np)
    lf = lambda d: scipy.stats.truncnorm(-2.0, np.inf, loc=2.0, scale=1.0).logpdf(d)
    assert lf(30.0) < ln_ssl < lf(2.0)
    want = (
        math.log(0.4)  # SS -> sensor 0
        + math.log(0.6)
        + lf(2.0)  # direct 0 -> 1
        + math.log(0.3)
        + ln_ssl
        + math.log(0.4)  # 1 -> SS -> 0, delay scored at the SSL
        + math.log(0.3)
    )  # sensor 0 -> SS at the end
    ll, edges = ow.numpy_loglik(data, th, np.array([0, 0, 0]), 1, return_edges=True)
    assert ll == pytest.approx(want, rel=1e-12)
    assert [e[4] for e in edges] == [ow.KIND_START, ow.KIND_DIRECT, ow.KIND_OUTLIER, ow.KIND_END]
    j = _jit_loglik(
        ow.make_data(data.times, data.sensor, 2), ow.make_params(*th), jnp.zeros((3,), jnp.int32), n_agents=1
    )
    assert float(j) == pytest.approx(want, rel=1e-6)
    # SSL = 0 (ln = -inf): no discarding, the tail delay is scored by the density itself
    th0 = ow.make_params(A, mu, sd, -math.inf, xp=np)
    want0 = math.log(0.4) + math.log(0.6) + lf(2.0) + math.log(0.5) + lf(30.0) + math.log(0.3)
    assert ow.numpy_loglik(data, th0, np.array([0, 0, 0]), 1) == pytest.approx(want0, rel=1e-12)
    # an empty agent contributes 0; an edge with a_ij = 0 always goes through SS
    assert ow.numpy_loglik(data, th, np.array([0, 0, 0]), 2) == pytest.approx(want, rel=1e-12)
    A2 = A.copy()
    A2[0, 1], A2[0, 0] = 0.0, 0.7
    s, kind = ow.numpy_edge(data, ow.make_params(A2, mu, sd, ln_ssl, xp=np), 0, 1)
    assert kind == ow.KIND_OUTLIER and s == pytest.approx(math.log(0.3) + ln_ssl + math.log(0.6))


def test_validation_names_the_field():
    A = np.full((3, 3), 1 / 3)
    good = dict(A=A, mu=np.ones((2, 2)), sd=np.ones((2, 2)), ln_ssl=-5.0)
    ow.make_params(**good)
    for field, bad, match in [
        ("A", np.ones((3, 3)), "A rows"),
        ("A", np.ones((3, 2)), "A must be square"),
        ("mu", -np.ones((2, 2)), "mu"),
        ("sd", np.ones((3, 3)), "sd must have shape"),
        ("ln_ssl", float("nan"), "ln_ssl"),
        ("ln_ssl", math.inf, "ln_ssl"),
    ]:
        with pytest.raises(ValueError, match=match):
            ow.make_params(**{**good, field: bad})
    with pytest.raises(ValueError, match="times: not sorted"):
        ow.make_data([0.0, 2.0, 1.0], [0, 1, 0])
    with pytest.raises(ValueError, match="times: observation 1 is not finite"):
        ow.make_data([0.0, np.nan, 1.0], [0, 1, 0])
    with pytest.raises(ValueError, match="sensor: indices"):
        ow.make_data([0.0, 1.0], [0, 5], n_sensors=2)
    with pytest.raises(ValueError, match="sensor: 1 entries"):
        ow.make_data([0.0, 1.0], [0])
    with pytest.raises(ValueError, match="owner: agent labels"):
        ow.numpy_loglik(ow.make_data([0.0, 1.0], [0, 1], xp=np), ow.make_params(**good, xp=np), [0, 3], 2)
