"""NICO (Rabbat, Figueiredo & Nowak 2008) on co-occurrence sets: E-step against a plain-Python likelihood,
EM monotone, its own model's graph recovered; on the Ch.4 windows it runs end to end."""

import numpy as np

from sensorcal_jax.topology.ordering.infer import order_topology
from sensorcal_jax.topology.ordering.nico import _estep, _orderings, nico_em, nico_loglik_reference, window_sets


def test_window_sets_are_the_distinct_sensors_of_each_window():
    rng = np.random.default_rng(0)
    seq = rng.integers(0, 5, size=60)
    groups, K = window_sets(seq, 4, 5)
    from collections import Counter

    ref = Counter(tuple(sorted(set(seq[t : t + 4].tolist()))) for t in range(len(seq) - 3))
    got = Counter()
    for T, (sets, w) in groups.items():
        for row, c in zip(sets, w):
            assert len(row) == T
            got[tuple(row.tolist())] += int(c)
    assert got == ref and K == len(seq) - 3


def test_estep_loglik_matches_reference():
    rng = np.random.default_rng(1)
    V = 5
    seq = rng.integers(0, V, size=40)
    groups, _ = window_sets(seq, 4, V)
    pi = rng.dirichlet(np.ones(V))
    A = rng.dirichlet(np.ones(V), size=V)
    orders = {T: _orderings(T, 7, 0, rng) for T in groups}
    _, _, ll = _estep(groups, np.log(pi), np.log(A), V, orders)
    sets = [tuple(seq[t : t + 4].tolist()) for t in range(len(seq) - 3)]
    assert np.isclose(ll, nico_loglik_reference([set(s) for s in sets], pi, A))


def _nico_paths(rng, n_sets=3000, T=3):
    """Sets from NICO's own setting: a walk on a 6-node line that never revisits a node, order dropped."""
    nbr = {0: [1], 1: [0, 2], 2: [1, 3], 3: [2, 4], 4: [3, 5], 5: [4]}  # a line: 0 - 1 - ... - 5
    seq = []
    for _ in range(n_sets):
        z = [int(rng.integers(6))]
        while len(z) < T:
            c = [v for v in nbr[z[-1]] if v not in z]
            if not c:
                break
            z.append(int(rng.choice(c)))
        seq.append(z)
    truth = np.zeros((6, 6), bool)
    for a, bs in nbr.items():
        truth[a, bs] = True
    return seq, truth


def test_em_recovers_its_own_model_and_increases_loglik():
    rng = np.random.default_rng(2)
    paths, truth = _nico_paths(rng)
    # feed the sets as windows: concatenate each set padded into its own window of 4 (no overlap used)
    fit_groups = {}
    for z in paths:
        key = tuple(sorted(z))
        fit_groups[key] = fit_groups.get(key, 0) + 1
    from sensorcal_jax.topology.ordering import nico as nm

    groups = {}
    for key, c in fit_groups.items():
        groups.setdefault(len(key), ([], []))
        groups[len(key)][0].append(key)
        groups[len(key)][1].append(c)
    groups = {T: (np.array(s, np.int64), np.array(w, float)) for T, (s, w) in groups.items()}
    orig = nm.window_sets
    try:
        nm.window_sets = lambda seq, window, V: (groups, len(paths))
        fit = nico_em(np.zeros(10, np.int64), 4, 6, max_iter=300)
    finally:
        nm.window_sets = orig
    ll = np.asarray(fit.loglik)
    assert np.all(np.diff(ll) >= -1e-6 * np.abs(ll[1:]))
    assert np.array_equal(fit.adjacency(), truth)  # symmetrised: the direction is not identified
    directed = fit.A > fit.threshold
    assert not np.array_equal(directed, truth) and np.all(truth[directed])  # one orientation, no false edge


def test_nico_on_ordering_windows_end_to_end():
    rng = np.random.default_rng(3)
    seq = rng.integers(0, 6, size=500)
    r = order_topology(seq, 2, method="nico")
    assert r.nico is not None and r.nico.A.shape == (6, 6)
    assert np.allclose(r.nico.A.sum(1), 1.0) and not r.adjacency.diagonal().any()
    assert r.n_edges == int(r.adjacency.sum())
