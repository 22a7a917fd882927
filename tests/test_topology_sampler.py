"""The E-step samplers against the exact target, by exhaustive enumeration.

The target is the posterior over LABELLED ownership vectors,
pi(L) = p(L, O | theta) / sum_L' p(L', O | theta), for a fixed theta; it is
symmetric under relabelling the agents, and we compare the full labelled
distribution (no quotient by relabelling), which is the stronger test.

Statistical tests.  C chains (trailing axis) run with their own uniforms; for a
fixed schedule of candidate sets (shared by the chains) their final states are
i.i.d.  Started from exact draws of pi, after T sweeps of a pi-invariant kernel
they are i.i.d. pi *exactly*, so a chi-square goodness-of-fit test on the C
final states (cells with expected count < 5 pooled) has exactly its nominal
false-alarm rate: we reject at p < 1e-3, i.e. a correct kernel fails this test
for one random seed in a thousand; the seeds are fixed, so the test is
deterministic.  The same test rejects (p < 1e-9) the naive simultaneous update
without the gap check, which shows it has the power to catch a wrong kernel.
The convergence test (start from one fixed state, 40 sweeps) also has a bias
term from incomplete mixing; on these 256- / 729-state problems it is far below
the Monte Carlo error.  The total-variation distance is reported with its
expected value under exact sampling (simulated).

The optional tail-swap move (not in the thesis) gets the same invariance test,
alone and inside full sweeps.

Also: the JAX sweep (both moves) reproduces, move for move, the sequential
NumPy reference fed with the same random numbers (float64), and the burn-in
heuristic of §2.1.
"""

from __future__ import annotations

import functools
import itertools
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from sensorcal_jax.mcmc import moves
from sensorcal_jax.models import ownership as ow
from sensorcal_jax.topology import sampler as sp
from sensorcal_jax.topology.reference import (
    NumpyOwnershipSampler,
    numpy_blocked_step,
    numpy_swap_step,
    numpy_sweep_replay,
    numpy_updatable,
)

C = 4000


@functools.cache
def _tiny(n: int, n_agents: int, seed: int = 1):
    """n observations at 2 sensors, a fixed theta with the SSL branch active (ln_ssl = -2.5)."""
    rng = np.random.default_rng(seed)
    m = 2
    t = np.sort(rng.uniform(0, 8, n))
    s = rng.integers(0, m, n)
    A = np.array([[0.2, 0.5, 0.3], [0.45, 0.25, 0.3], [0.5, 0.5, 0.0]])
    mu = np.array([[1.5, 2.5], [2.0, 1.0]])
    sd = np.array([[0.8, 1.2], [1.0, 0.6]])
    th = ow.make_params(A, mu, sd, -2.5, xp=np)
    d = ow.make_data(t, s, m, xp=np)
    states = np.array(list(itertools.product(range(n_agents), repeat=n)))
    ll = np.array([ow.numpy_loglik(d, th, x, n_agents) for x in states])
    p = np.exp(ll - ll.max())
    p /= p.sum()
    # mass of the states that use the SSL branch (an outlier transition through SS)
    has_out = np.array(
        [
            any(e[4] == ow.KIND_OUTLIER for e in ow.numpy_loglik(d, th, x, n_agents, return_edges=True)[1])
            for x in states
        ]
    )
    return d, th, states, p, float(p[has_out].sum())


def _encode(owners: np.ndarray, n_agents: int) -> np.ndarray:
    """(C, n) ownership vectors -> index into itertools.product(range(N), repeat=n)."""
    n = owners.shape[1]
    return (owners * (n_agents ** np.arange(n)[::-1])).sum(1)


def _gof(codes, p, seed=0):
    """(chi-square p-value, TV distance, TV expected under exact sampling)."""
    c = len(codes)
    obs = np.bincount(codes, minlength=len(p))
    e = c * p
    big = e >= 5
    o2 = np.append(obs[big], obs[~big].sum())
    e2 = np.append(e[big], e[~big].sum())
    stat = float(((o2 - e2) ** 2 / e2).sum())
    pval = float(scipy.stats.chi2.sf(stat, len(o2) - 1))
    tv = 0.5 * float(np.abs(obs / c - p).sum())
    rng = np.random.default_rng(seed)
    tv0 = float(np.mean([0.5 * np.abs(rng.multinomial(c, p) / c - p).sum() for _ in range(50)]))
    return pval, tv, tv0


_MAX_T = 40  # the longest run below: every run pads its sweep keys to this many (one program for any T)


@partial(jax.jit, static_argnames=("n_agents", "stride", "n_single", "n_swap", "swap_only"))
def _sweeps(dj, thj, key_data, n_sweeps, own, check_gaps, *, n_agents, stride, n_single, n_swap, swap_only):
    """``n_sweeps`` (traced) sweeps with keys ``key_data[:n_sweeps]``; returns (owner, info summed over the
    sweeps).  Module level, with the step count and ``check_gaps`` traced, so the runs that differ only in those
    share one compiled program (a compilation costs seconds; a run of 4000 chains on 8 observations, little)."""
    n, c = own.shape

    def body(t, carry):
        o, tot = carry
        rnd = sp.sweep_randomness(
            jax.random.wrap_key_data(key_data[t]), n, c, stride=stride, n_single=n_single, n_swap=max(n_swap, 1)
        )
        if swap_only:  # the tail-swap steps alone
            info = None
            for s in range(n_swap):
                o, info = sp.swap_step(
                    dj,
                    thj,
                    o,
                    rnd.swap_offsets[s],
                    rnd.swap_u[s],
                    rnd.swap_log_u[s],
                    n_agents=n_agents,
                    stride=stride,
                )
            return o, moves.add_info(tot, info)
        if not n_swap:
            rnd = rnd._replace(swap_offsets=rnd.swap_offsets[:0], swap_u=rnd.swap_u[:0], swap_log_u=rnd.swap_log_u[:0])
        o, info = sp.sweep(dj, thj, o, rnd, n_agents=n_agents, stride=stride, check_gaps=check_gaps)
        return o, moves.add_info(tot, info)

    return jax.lax.fori_loop(0, n_sweeps, body, (own, moves.zero_info(sp.N_MOVES, (c,))))


def _run_jax(d, th, states, p, n_agents, stride, n_single, check_gaps, T, start, seed, n_swap=0, swap_only=False):
    """T sweeps of C chains; returns (final owners (C, n), MoveInfo summed over the sweeps)."""
    n = len(d.times)
    dj = ow.make_data(d.times, d.sensor, 2)
    thj = ow.make_params(*th)
    rng = np.random.default_rng(seed)
    if start == "exact":
        own = states[rng.choice(len(p), size=C, p=p)].T
    else:
        own = np.zeros((n, C), int)
    keys = np.asarray(jax.random.key_data(jax.random.split(jax.random.key(seed), T)))
    keys = np.concatenate([keys, np.zeros((_MAX_T - T,) + keys.shape[1:], keys.dtype)])
    kw = dict(n_agents=n_agents, stride=stride, n_single=n_single, n_swap=n_swap, swap_only=swap_only)
    final, info = _sweeps(dj, thj, keys, jnp.int32(T), jnp.asarray(own, jnp.int32), jnp.bool_(check_gaps), **kw)
    return np.asarray(final).T, info


CASES = [  # (n, N, stride): stride 3 leaves gaps of 2 (N = 2), stride 4 gaps of 3 (N = 3): many skips
    (8, 2, 3),
    (6, 3, 4),
]


def _one_case_slow(slow_index):
    """CASES with one of them in the slow run only: each property keeps a case in the default run (each costs
    20-40 s of compilation on 2 cores), the other gap structure is checked with ``-m slow``."""
    return [pytest.param(*c, marks=pytest.mark.slow) if i == slow_index else c for i, c in enumerate(CASES)]


@pytest.mark.parametrize("n,n_agents,stride", _one_case_slow(1))
def test_blocked_sampler_leaves_exact_target_invariant(n, n_agents, stride):
    d, th, states, p, p_outlier = _tiny(n, n_agents)
    assert 0.05 < p_outlier < 0.95  # the target really mixes direct and through-SS explanations
    for n_single in (0, 2):  # the blocked steps alone, and with the single-site steps
        final, info = _run_jax(
            d, th, states, p, n_agents, stride, n_single, True, T=3, start="exact", seed=10 + n_single
        )
        prop = np.asarray(info.proposed[sp.EXCHANGE])
        cand = np.asarray(info.candidates[sp.EXCHANGE])
        assert np.all(prop <= cand) and 0 < prop.mean() < cand.mean()  # some candidates were skipped
        pval, tv, tv0 = _gof(_encode(final, n_agents), p)
        assert pval > 1e-3, f"chi-square p = {pval:.2e}, TV = {tv:.4f} (expected under exact sampling {tv0:.4f})"


@pytest.mark.parametrize("n,n_agents,stride", _one_case_slow(0))
def test_tail_swaps_leave_exact_target_invariant(n, n_agents, stride):
    """The optional tail-swap steps, alone and inside full sweeps."""
    d, th, states, p, _ = _tiny(n, n_agents)
    for swap_only in (True, False):
        final, info = _run_jax(
            d,
            th,
            states,
            p,
            n_agents,
            stride,
            1,
            True,
            T=3,
            start="exact",
            seed=50 + swap_only,
            n_swap=2,
            swap_only=swap_only,
        )
        sprop, sacc = np.asarray(info.proposed[sp.SWAP]), np.asarray(info.accepted[sp.SWAP])
        assert sprop.mean() > 0 and 0 < sacc.sum() < sprop.sum()
        pval, tv, tv0 = _gof(_encode(final, n_agents), p)
        assert pval > 1e-3, f"chi-square p = {pval:.2e}, TV = {tv:.4f} (expected under exact sampling {tv0:.4f})"


@pytest.mark.parametrize("n,n_agents,stride", CASES)
def test_naive_parallel_update_is_detected(n, n_agents, stride):
    """Without the gap check the simultaneous update is wrong, and the same test sees it."""
    d, th, states, p, _ = _tiny(n, n_agents)
    final, _ = _run_jax(d, th, states, p, n_agents, stride, 0, False, T=3, start="exact", seed=20)
    pval, tv, tv0 = _gof(_encode(final, n_agents), p)
    assert pval < 1e-9, (pval, tv, tv0)


@pytest.mark.parametrize(
    "n,n_agents,stride,n_swap",
    [
        (*CASES[0], 0),
        (*CASES[1], 1),  # each gap structure once, with and without tail swaps; the rest slow
        pytest.param(*CASES[0], 1, marks=pytest.mark.slow),
        pytest.param(*CASES[1], 0, marks=pytest.mark.slow),
    ],
)
def test_blocked_sampler_converges_to_exact_target(n, n_agents, stride, n_swap):
    d, th, states, p, _ = _tiny(n, n_agents)
    final, _ = _run_jax(d, th, states, p, n_agents, stride, 2, True, T=40, start="zero", seed=30, n_swap=n_swap)
    pval, tv, tv0 = _gof(_encode(final, n_agents), p)
    assert pval > 1e-3, f"chi-square p = {pval:.2e}, TV = {tv:.4f} (expected under exact sampling {tv0:.4f})"


def test_numpy_reference_sampler_leaves_exact_target_invariant():
    """The thesis' sampler (every observation once per sweep, random order), 1500 chains one by one."""
    n, n_agents = 8, 2
    d, th, states, p, _ = _tiny(n, n_agents)
    rng = np.random.default_rng(40)
    start = states[rng.choice(len(p), size=1500, p=p)]
    finals = []
    for x in start:
        smp = NumpyOwnershipSampler(d, th, x, n_agents)
        for _ in range(3):
            smp.sweep(rng)
        assert smp.logp == pytest.approx(ow.numpy_loglik(d, th, smp.owner, n_agents), abs=1e-9)
        finals.append(smp.owner.copy())
    pval, tv, tv0 = _gof(_encode(np.array(finals), n_agents), p)
    assert pval > 1e-3, f"chi-square p = {pval:.2e}, TV = {tv:.4f} (expected {tv0:.4f})"


@pytest.mark.parametrize(
    "family,stride,n_agents",
    [("truncnorm", 5, 3), ("gamma", 7, 4), pytest.param("truncnorm", 2, 2, marks=pytest.mark.slow)],
)
def test_jax_sweep_equals_sequential_numpy_replay(family, stride, n_agents):
    """Simultaneous (JAX) == one-after-the-other (NumPy) for the updatable candidates, same random numbers."""
    rng = np.random.default_rng(stride)
    n, m, c = 60, 3, 4
    t = np.sort(rng.uniform(0, 80, n))
    s = rng.integers(0, m, n)
    A = rng.dirichlet(np.ones(m + 1), size=m + 1)
    th = ow.make_params(A, rng.uniform(1, 5, (m, m)), rng.uniform(0.5, 3, (m, m)), -4.0, xp=np)
    dn = ow.make_data(t, s, m, xp=np)
    own = rng.integers(0, n_agents, (n, c)).astype(np.int32)
    with jax.enable_x64(True):
        dj = ow.make_data(t, s, m)
        thj = ow.make_params(*th)
        rnd = sp.sweep_randomness(jax.random.key(stride), n, c, stride=stride, n_single=3, n_swap=3, dtype=jnp.float64)
        out, info = sp.sweep(dj, thj, jnp.asarray(own), rnd, n_agents=n_agents, stride=stride, family=family)
        out = np.asarray(out)
        rnd = jax.tree_util.tree_map(np.asarray, rnd)
    total = np.zeros(2, int)
    for ch in range(c):
        ref, prop, acc, sprop, sacc = numpy_sweep_replay(dn, th, own[:, ch], rnd, ch, n_agents, stride, family)
        np.testing.assert_array_equal(ref, out[:, ch])
        assert (prop, acc, sprop, sacc) == tuple(
            int(x[ch])
            for x in (
                info.proposed[sp.EXCHANGE],
                info.accepted[sp.EXCHANGE],
                info.proposed[sp.SWAP],
                info.accepted[sp.SWAP],
            )
        )
        total += (acc, sacc)
    assert np.all(total > 0)  # both moves were accepted somewhere


def test_updatable_rule():
    owner = np.array([0, 1, 0, 1, 1, 1, 0, 0, 1])
    # candidates 0, 3, 6: gap (1, 2) = {1, 0} ok; gap (4, 5) = {1, 1} misses agent 0
    assert numpy_updatable(owner, [0, 3, 6], 2) == [True, False, False]
    assert numpy_updatable(owner, [4], 2) == [True]  # a single candidate is always updatable
    # a single-candidate step is plain single-site Metropolis at that site
    d, th, *_ = _tiny(9, 2)
    o2, prop, acc = numpy_blocked_step(d, th, owner, 4, 9, np.zeros(4), np.full(4, -np.inf), 2)
    assert (prop, acc) == (1, 1) and o2[4] == 0 and np.array_equal(np.delete(o2, 4), np.delete(owner, 4))
    # tail swap at cut 5 (stride 10: the only cut; first and last segment, so always updatable), accepted
    o3, prop, acc = numpy_swap_step(d, th, owner, 5, 10, np.zeros((2, 4)), np.full(4, -np.inf), 2)
    assert (prop, acc) == (1, 1)
    np.testing.assert_array_equal(o3, np.concatenate([owner[:5], 1 - owner[5:]]))


# One E-step problem and one E-step setting for the two E-step tests below (each distinct setting is a
# compilation of the whole burn-in-and-draw loop, ~10 s on 2 cores): 120 observations at 3 sensors, 2 agents,
# 2 chains, with the single-site and the tail-swap steps in every sweep.
ESTEP = dict(n_agents=2, K=5, stride=4, n_single=2, n_swap=1, max_burnin=50)


@functools.cache
def _estep_problem():
    """(data, theta, initial owner (n, 2), the E-step of ESTEP from key 0)."""
    rng = np.random.default_rng(3)
    n, m = 120, 3
    t = np.sort(rng.uniform(0, 150, n))
    s = rng.integers(0, m, n)
    dj = ow.make_data(t, s, m)
    th = ow.initial_params(m, 2.5, 2.0, -6.0)
    own = jnp.asarray(rng.integers(0, ESTEP["n_agents"], (n, 2)), jnp.int32)
    return dj, th, own, sp.estep(jax.random.key(0), own, dj, th, **ESTEP)


def test_estep_burnin_heuristic_and_samples():
    dj, th, own, res = _estep_problem()
    n, K, mb = own.shape[0], ESTEP["K"], ESTEP["max_burnin"]
    nb = int(res.n_burnin)
    trace = np.asarray(res.burnin_loglik).mean(1)
    assert 1 <= nb <= mb, nb
    assert np.all(np.isfinite(trace[: nb + 1])) and np.all(np.isnan(trace[nb + 1 :]))  # unused sweeps stay nan
    # discarded while the (chain-mean) log likelihood increased; the last burn-in sweep did not increase it
    assert np.all(np.diff(trace[:nb]) > 0)
    assert nb < mb and trace[nb] <= trace[nb - 1]
    assert res.samples.shape == (K, n, 2)
    ll = np.asarray(jax.jit(jax.vmap(lambda o: ow.loglik(dj, th, o, ESTEP["n_agents"])))(res.samples))
    np.testing.assert_allclose(ll, np.asarray(res.sample_loglik), rtol=1e-6)
    assert not np.array_equal(np.asarray(res.samples[0]), np.asarray(res.samples[-1]))
    acc = np.asarray(res.accepted).sum() / np.asarray(res.proposed).sum()
    assert 0 < acc < 1
    # restarts vmapped: the batched E-step equals the unbatched one key by key
    keys = jax.random.split(jax.random.key(1), 2)
    batched = jax.vmap(lambda k: sp.estep(k, own, dj, th, **ESTEP).samples)(keys)
    one = sp.estep(keys[1], own, dj, th, **ESTEP).samples
    np.testing.assert_array_equal(np.asarray(batched[1]), np.asarray(one))


def test_default_stride():
    assert sp.default_stride(4) == math.ceil(4 * math.log(80)) + 1
    assert sp.default_stride(1) >= 2


@pytest.mark.parametrize("n,n_agents,stride", CASES[:1])
def test_exchange_and_swap_kernels_leave_exact_target_invariant(n, n_agents, stride):
    """The moves as ``(key, owner) -> (owner, MoveInfo)`` kernels (random offset each step), alternated from
    exact draws: the final states are still exact draws (chi-square at p < 1e-3, as above)."""
    d, th, states, p, _ = _tiny(n, n_agents)
    dj, thj = ow.make_data(d.times, d.sensor, 2), ow.make_params(*th)
    kw = dict(n_agents=n_agents, stride=stride)
    exch, swap = sp.exchange_kernel(dj, thj, **kw), sp.swap_kernel(dj, thj, **kw)
    own = states[np.random.default_rng(60).choice(len(p), size=C, p=p)].T

    @jax.jit
    def go(key, own):
        def body(o, k):
            k1, k2 = jax.random.split(k)
            o, i1 = exch(k1, o)
            o, i2 = swap(k2, o)
            return o, (i1, i2)

        return jax.lax.scan(body, own, jax.random.split(key, 6))

    final, (i1, i2) = go(jax.random.key(61), jnp.asarray(own, jnp.int32))
    assert i1.proposed.shape == (6, sp.N_MOVES, C)
    assert np.all(np.asarray(i1.proposed[:, sp.SWAP]) == 0) and np.all(np.asarray(i2.proposed[:, sp.EXCHANGE]) == 0)
    for info, move in ((i1, sp.EXCHANGE), (i2, sp.SWAP)):
        acc, prop, cand = (np.asarray(x[:, move]).sum() for x in (info.accepted, info.proposed, info.candidates))
        assert 0 < acc < prop <= cand
    pval, tv, tv0 = _gof(_encode(np.asarray(final).T, n_agents), p)
    assert pval > 1e-3, f"chi-square p = {pval:.2e}, TV = {tv:.4f} (expected under exact sampling {tv0:.4f})"


def test_estep_runs_several_chains_like_one():
    """C = 2 chains in the trailing axis: each chain's sweeps do not depend on the other chain's state."""
    dj, th, own, res = _estep_problem()
    n_agents, (n, c) = ESTEP["n_agents"], own.shape
    tab = ow.edge_tables(th)
    kern = jax.jit(sp.sweep_kernel(dj, tab, n_agents=n_agents, stride=4, n_single=1, n_swap=1))
    loglik = jax.jit(partial(ow.loglik, n_agents=n_agents))  # one program, not one per operation
    st2, info2 = kern(jax.random.key(2), sp.OwnershipState(own, loglik(dj, tab, own)))
    other = own.at[:, 1].set(1 - own[:, 1])  # change chain 1 only
    st2b, info2b = kern(jax.random.key(2), sp.OwnershipState(other, loglik(dj, tab, other)))
    np.testing.assert_array_equal(np.asarray(st2.owner[:, 0]), np.asarray(st2b.owner[:, 0]))
    np.testing.assert_array_equal(np.asarray(info2.proposed[:, 0]), np.asarray(info2b.proposed[:, 0]))
    np.testing.assert_allclose(np.asarray(st2.logdensity), np.asarray(loglik(dj, tab, st2.owner)), rtol=1e-6)
    # the E-step of the same two chains (ESTEP: single-site and tail-swap steps in every sweep)
    assert res.samples.shape == (ESTEP["K"], n, c) and res.burnin_loglik.shape == (ESTEP["max_burnin"] + 1, c)
    assert np.all(np.asarray(res.proposed) > 0) and np.all(np.asarray(res.swap_proposed) > 0)
    with pytest.raises(ValueError, match="owner"):
        sp.estep(jax.random.key(0), own[:, 0], dj, th, n_agents=n_agents, K=4)


def test_estep_traces_the_sweep_once(monkeypatch):
    """Burn-in and sampling share one while_loop: one trace of the sweep per compilation."""
    calls = []
    real = sp.sweep
    monkeypatch.setattr(sp, "sweep", lambda *a, **k: calls.append(1) or real(*a, **k))
    rng = np.random.default_rng(5)
    n, m = 37, 3  # a shape no other test compiles
    dj = ow.make_data(np.sort(rng.uniform(0, 40, n)), rng.integers(0, m, n), m)
    own = jnp.asarray(rng.integers(0, 2, (n, 2)), jnp.int32)
    sp.estep.lower(jax.random.key(0), own, dj, ow.initial_params(m, 2.0, 2.0, -6.0), n_agents=2, K=3, stride=5)
    assert len(calls) == 1
