"""The sparse (COO) range format end to end, each fast path against the dense NumPy reference.

Contract tested: a sparse file (pairs, readings, n_nodes) validates like the dense one (every bad input names the
key and the row), converts to and from the dense form without loss, and every consumer (build_range_data, the
anchoring checks, MDS-MAP, the CRLB) gives on it exactly what the dense reference gives on the same data.
"""

from __future__ import annotations

import numpy as np
import pytest

from sensorcal_jax.io.ranges import DENSE_LIMIT, RangeProblem, load_ranges, save_ranges, validate_range_data
from sensorcal_jax.models.range import build_range_data, build_range_data_coo
from sensorcal_jax.sim import simulate_range_network


def _random_dense(rng, directional, n=None, p_read=0.4, zeros=True):
    """A random validated-style dense data dict: random pattern, some censored (0) readings."""
    n = n or int(rng.integers(4, 25))
    pos = rng.uniform(0, 30, (n, 2))
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    r = d + rng.normal(0, 1, d.shape) * np.sqrt(d)
    r = np.maximum(r, 0.0) if zeros else np.abs(r) + 0.1
    if zeros:
        r[rng.random(r.shape) < 0.05] = 0.0
    r[rng.random(r.shape) > p_read] = np.nan
    if not directional:
        r = np.where(np.triu(np.ones((n, n), bool), 1), r, r.T)
    np.fill_diagonal(r, np.nan)
    b = 3
    return {
        "ranges": r,
        "anchors": np.arange(b),
        "anchor_positions": pos[:b],
        "positions": pos,
        "max_range": np.inf,
        "directional": directional,
        "area": np.array([[-5.0, -5.0], [35.0, 35.0]]),
    }


def _sparse_of(data, rng=None, swap=False):
    """The same data set in the sparse form, rows shuffled (and, non-directional, orientations swapped)."""
    prob = validate_range_data(data)
    d = prob.to_dict("sparse")
    p, r = d["pairs"].copy(), d["readings"].copy()
    if rng is not None:
        k = rng.permutation(len(r))
        p, r = p[k], r[k]
        if swap and not prob.directional:
            flip = rng.random(len(r)) < 0.5
            p[flip] = p[flip][:, ::-1]
    d["pairs"], d["readings"] = p, r
    return d


def _assert_same_data(a, b):
    for name in a._fields:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.shape == y.shape and x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)


# ---------------------------------------------------------------------------
# build_range_data: COO against the dense reference
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("directional", [True, False])
@pytest.mark.parametrize("lognormal", [False, True])
def test_coo_builder_equals_dense_builder(seed, directional, lognormal):
    rng = np.random.default_rng(seed + 100 * directional + 1000 * lognormal)
    data = _random_dense(rng, directional, zeros=not lognormal)
    prob = validate_range_data(data)
    n = prob.n_nodes
    fixed = np.zeros(n, bool)
    fixed[:3] = True
    lo, hi = np.full((n, 2), -5.0), np.full((n, 2), 35.0)
    ref = build_range_data(prob.ranges, fixed, lo, hi, directional=directional, lognormal=lognormal, max_range=50.0)
    got = build_range_data_coo(n, *prob.readings_coo(), fixed, lo, hi, lognormal=lognormal, max_range=50.0)
    _assert_same_data(ref, got)
    # and from the sparse file form, rows shuffled and (non-directional) turned round
    sp = validate_range_data(_sparse_of(data, rng, swap=True))
    assert sp.is_sparse
    _assert_same_data(
        ref, build_range_data_coo(n, *sp.readings_coo(), fixed, lo, hi, lognormal=lognormal, max_range=50.0)
    )
    if not lognormal:  # the censored list holds both ends of every zero reading (a symmetric pair once)
        zero = prob.ranges == 0
        n_zero = int(zero.sum() if directional else np.triu(zero, 1).sum())
        assert np.asarray(ref.ccount).sum() == 2 * n_zero


def test_coo_builder_pads_and_refuses_like_the_dense_one():
    rng = np.random.default_rng(7)
    prob = validate_range_data(_random_dense(rng, True, n=12, p_read=0.6))
    n = prob.n_nodes
    args = (np.zeros(n, bool), np.zeros((n, 2)), np.ones((n, 2)))
    ref = build_range_data(prob.ranges, *args, k_pad=20, kc_pad=9)
    _assert_same_data(ref, build_range_data_coo(n, *prob.readings_coo(), *args, k_pad=20, kc_pad=9))
    with pytest.raises(ValueError, match="k_pad=2 smaller"):
        build_range_data_coo(n, *prob.readings_coo(), *args, k_pad=2)
    with pytest.raises(ValueError, match="negative_information"):
        build_range_data_coo(n, *prob.readings_coo(), *args, negative_information=True, max_range=5.0)
    z = validate_range_data(_random_dense(rng, True, n=12, p_read=0.9))
    assert np.any(z.readings == 0)
    with pytest.raises(ValueError, match="lognormal") as e1:
        build_range_data(z.ranges, *args, lognormal=True)
    with pytest.raises(ValueError, match="lognormal") as e2:
        build_range_data_coo(n, *z.readings_coo(), *args, lognormal=True)
    assert str(e1.value) == str(e2.value)


# ---------------------------------------------------------------------------
# the file format
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("directional", [True, False])
def test_sparse_file_round_trip_and_dense_equivalence(tmp_path, directional):
    data = simulate_range_network(
        seed=3, n_sensors=30, n_beacons=4, area=60.0, sensing_range=25.0, directional=directional, format="dense"
    )
    dense = validate_range_data(data)
    save_ranges(tmp_path / "s.npz", data, form="sparse")
    with np.load(tmp_path / "s.npz") as z:
        assert "ranges" not in z.files and {"pairs", "readings", "n_nodes"} <= set(z.files)
    sp = load_ranges(tmp_path / "s.npz")
    assert sp.is_sparse and not dense.is_sparse and sp.n_nodes == dense.n_nodes == 34
    np.testing.assert_array_equal(sp.pairs, dense.pairs)
    np.testing.assert_array_equal(sp.readings, dense.readings)
    np.testing.assert_array_equal(sp.ranges, dense.ranges)  # built on request (small N)
    for k in ("anchors", "anchor_positions", "positions", "area"):
        np.testing.assert_array_equal(getattr(sp, k), getattr(dense, k))
    assert (sp.max_range, sp.directional) == (dense.max_range, dense.directional)
    # and back to a dense file: the same matrix
    save_ranges(tmp_path / "d.npz", sp, form="dense")
    np.testing.assert_array_equal(load_ranges(tmp_path / "d.npz").ranges, dense.ranges)
    # a non-directional pair counts once: half the directed entries of the symmetric matrix
    assert sp.n_readings == (np.isfinite(dense.ranges).sum() // (1 if directional else 2))


def test_sparse_ranges_guard_for_large_n():
    n = DENSE_LIMIT + 1
    prob = validate_range_data(
        {
            "pairs": np.array([[0, 1], [1, 2]]),
            "readings": np.array([1.0, 2.0]),
            "n_nodes": n,
            "anchors": np.arange(3),
            "anchor_positions": np.array([[0.0, 0], [1, 0], [0, 1]]),
            "directional": True,
        }
    )
    assert prob.n_nodes == n and prob.n_readings == 2
    with pytest.raises(ValueError, match=r"readings_coo\(\)"):
        _ = prob.ranges


def _sparse_base():
    return {
        "pairs": np.array([[0, 1], [1, 0], [2, 3], [3, 4]]),
        "readings": np.array([1.0, 1.1, 2.0, 0.0]),
        "n_nodes": 5,
        "anchors": np.arange(3),
        "anchor_positions": np.array([[0.0, 0], [1, 0], [0, 1]]),
        "directional": True,
        "area": np.array([[-5.0, -5], [5, 5]]),
    }


def _w(**ch):
    d = _sparse_base()
    for k, v in ch.items():
        if v is ...:
            d.pop(k)
        else:
            d[k] = v
    return d


SPARSE_BAD = {
    "index out of range": (
        _w(pairs=np.array([[0, 1], [1, 0], [2, 3], [3, 5]])),
        r"pairs: row 3 names node 5, out of range for n_nodes = 5",
    ),
    "negative index": (_w(pairs=np.array([[0, 1], [-1, 0], [2, 3], [3, 4]])), r"pairs: row 1 names node -1"),
    "self pair": (_w(pairs=np.array([[0, 1], [1, 0], [2, 2], [3, 4]])), r"pairs: row 2 pairs node 2 with itself"),
    "NaN reading": (_w(readings=np.array([1.0, np.nan, 2.0, 0.0])), r"readings: row 1 \(pair 1 -> 0\) is nan"),
    "inf reading": (_w(readings=np.array([1.0, 1.0, np.inf, 0.0])), r"readings: row 2 \(pair 2 -> 3\) is inf"),
    "negative reading": (_w(readings=np.array([1.0, 1.0, 2.0, -0.5])), r"readings: negative distance -0.5 at row 3"),
    "directed duplicate": (
        _w(pairs=np.array([[0, 1], [2, 3], [1, 0], [2, 3]])),
        r"pairs: rows 1 and 3 both hold the reading 2 -> 3",
    ),
    "undirected duplicate": (
        _w(directional=False, readings=np.array([1.0, 1.0, 2.0, 0.0])),
        r"pairs: rows 0 and 1 both hold the pair \{0, 1\} \(directional=False",
    ),
    "float pairs non-integer": (
        _w(pairs=np.array([[0, 1], [1, 0], [2, 3.5], [3, 4]])),
        r"pairs: row 2 holds the non-integer index 3.5",
    ),
    "string pairs": (_w(pairs=np.array([["a", "b"]] * 4)), r"pairs: must be integer node indices"),
    "pairs 1-D": (_w(pairs=np.arange(8)), r"pairs: expected an \(M, 2\) array"),
    "readings wrong length": (_w(readings=np.array([1.0, 2.0])), r"readings: expected shape \(4,\)"),
    "readings text": (_w(readings=np.array(["1", "2", "3", "4"])), r"readings: must be a numeric array"),
    "n_nodes missing": (_w(n_nodes=...), r"needs the field 'n_nodes'"),
    "readings missing": (_w(readings=...), r"needs the field 'readings'"),
    "n_nodes too small": (
        _w(n_nodes=4),
        r"pairs: row 3 names node 4, out of range for n_nodes = 4 \(n_nodes too small",
    ),
    "n_nodes not an integer": (_w(n_nodes=4.5), r"n_nodes: must be a single integer"),
    "n_nodes an array": (_w(n_nodes=np.array([5, 5])), r"n_nodes: must be a single integer"),
    "both forms": (_w(ranges=np.zeros((5, 5))), r"both the dense field 'ranges' and the sparse fields"),
    "positions wrong rows": (_w(positions=np.zeros((4, 2))), r"positions: expected shape \(5, 2\)"),
    "anchors out of range": (_w(anchors=np.array([0, 1, 7])), r"anchors: indices \[7\] out of range for N = 5"),
    "max_range below the readings": (_w(max_range=0.1), r"max_range: 0.1 but a reading of 2 exists"),
}


@pytest.mark.parametrize("case", list(SPARSE_BAD))
def test_sparse_bad_input_names_key_row_value(case, tmp_path):
    data, msg = SPARSE_BAD[case]
    with pytest.raises(ValueError, match=msg):
        validate_range_data(data)
    path = tmp_path / "bad.npz"
    np.savez(path, **{k: np.asarray(v) for k, v in data.items()})  # written raw: the loader refuses it too
    with pytest.raises(ValueError, match=msg):
        load_ranges(path)


def test_sparse_accepted_forms():
    ok = validate_range_data(_sparse_base())
    assert ok.is_sparse and ok.pairs.dtype == np.int64 and ok.readings[3] == 0.0  # 0 = a censored reading
    f = validate_range_data(_w(pairs=_sparse_base()["pairs"].astype(float), n_nodes=np.float64(5)))
    np.testing.assert_array_equal(f.pairs, ok.pairs)  # integral floats are indices
    und = validate_range_data(_w(directional=False, pairs=np.array([[0, 1], [2, 1], [3, 2], [4, 3]])))
    r = und.ranges
    assert r[1, 2] == r[2, 1] == 1.1 and np.isnan(r[0, 2])  # one reading per pair, stored both ways
    assert isinstance(und, RangeProblem) and und.n_readings == 4


# ---------------------------------------------------------------------------
# the simulator's sparse form and anchor layouts
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("directional", [True, False])
def test_sparse_simulator_same_network_as_dense(directional):
    kw = dict(seed=11, n_sensors=300, n_beacons=4, area=200.0, sensing_range=40.0, directional=directional)
    dense = validate_range_data(simulate_range_network(**kw, format="dense"))
    sp = validate_range_data(simulate_range_network(**kw, format="sparse"))
    np.testing.assert_array_equal(sp.positions, dense.positions)  # same seed, same nodes
    np.testing.assert_array_equal(sp.pairs, dense.pairs)  # the same measured pairs (row-major order)
    assert sp.is_sparse and not dense.is_sparse
    # the readings are another draw of the same distribution: standardised residuals ~ N(0, 1)
    p = sp.positions
    d = np.linalg.norm(p[sp.pairs[:, 0]] - p[sp.pairs[:, 1]], axis=1)
    z = (sp.readings - d) / np.sqrt(d)
    ok = sp.readings > 0
    assert abs(z[ok].mean()) < 5 / np.sqrt(ok.sum()) + 0.05  # truncation at 0 shifts the mean a little
    assert 0.85 < z[ok].std() < 1.1
    assert not np.array_equal(sp.readings, dense.readings)


def test_auto_format_and_anchor_layouts():
    small = simulate_range_network(seed=0, n_sensors=50, sensing_range=30.0)
    assert "ranges" in small  # auto: dense at small N
    big = simulate_range_network(
        seed=0, n_sensors=2100, area=640.0, sensing_range=50.0, anchor_layout="grid", anchor_fraction=0.02
    )
    assert "pairs" in big and "ranges" not in big and int(big["n_nodes"]) == 2100 + 42
    ap = big["anchor_positions"]
    # 42 anchors: 7 columns x 6 rows of cell centres over the area
    np.testing.assert_allclose(np.unique(ap[:, 0]), (np.arange(7) + 0.5) * 640.0 / 7)
    np.testing.assert_allclose(np.unique(ap[:, 1]), (np.arange(6) + 0.5) * 640.0 / 6)
    np.testing.assert_array_equal(big["anchors"], np.arange(42))
    rnd = simulate_range_network(seed=1, n_sensors=20, n_beacons=9, anchor_layout="random")
    assert rnd["anchor_positions"].shape == (9, 2) and np.all(
        (rnd["anchor_positions"] >= 0) & (rnd["anchor_positions"] <= 100)
    )
    with pytest.raises(ValueError, match="anchor_layout"):
        simulate_range_network(anchor_layout="ring")
    with pytest.raises(ValueError, match="anchor_fraction"):
        simulate_range_network(anchor_fraction=1.5)
    with pytest.raises(ValueError, match="format"):
        simulate_range_network(format="coo")


def test_sparse_path_never_builds_an_n_by_n_array():
    """5,000 sensors: simulate, validate, build the neighbour tables, check the anchoring; the N x N float
    matrix alone would be 200 MB, the traced peak stays far below."""
    import tracemalloc

    from sensorcal_jax.localization.range.pslp import PSLPSettings, prepare_problem

    tracemalloc.start()
    data = simulate_range_network(
        seed=2, n_sensors=5000, area=1000.0, sensing_range=50.0, anchor_layout="grid", anchor_fraction=0.02
    )
    prob = validate_range_data(data)
    prep = prepare_problem(prob, PSLPSettings())
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert prob.is_sparse and prep.data.nbr.shape[0] == prob.n_nodes
    assert peak < 60e6, f"traced peak {peak / 1e6:.0f} MB"


# ---------------------------------------------------------------------------
# anchoring checks from the sparse adjacency
# ---------------------------------------------------------------------------


def _dense_unconnected(r, roots):
    """The dense BFS reference (the former prepare.unconnected_nodes)."""
    n = r.shape[0]
    adj = np.isfinite(r) | np.isfinite(r.T)
    np.fill_diagonal(adj, False)
    reached = np.zeros(n, bool)
    reached[list(roots)] = True
    isolated = np.flatnonzero(~adj.any(1) & ~reached)
    frontier = reached.copy()
    while frontier.any():
        new = adj[frontier].any(0) & ~reached
        reached |= new
        frontier = new
    return isolated, np.flatnonzero(~reached & adj.any(1))


@pytest.mark.parametrize("seed", range(8))
def test_unconnected_nodes_and_messages_match_the_dense_reference(seed):
    from sensorcal_jax.localization.range.pslp import PSLPSettings, check_anchoring, unconnected_nodes

    rng = np.random.default_rng(seed)
    directional = bool(seed % 2)
    data = _random_dense(rng, directional, n=int(rng.integers(8, 30)), p_read=float(rng.uniform(0.03, 0.15)))
    dense = validate_range_data(data)
    sp = validate_range_data(_sparse_of(data, rng, swap=True))
    ref = _dense_unconnected(dense.ranges, dense.anchors)
    for prob in (dense, sp):
        got = unconnected_nodes(prob, prob.anchors)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])
    msgs = []
    for prob in (dense, sp):
        try:
            check_anchoring(prob, PSLPSettings())
            msgs.append(None)
        except ValueError as e:
            msgs.append(str(e))
    assert msgs[0] == msgs[1]
    assert (msgs[0] is None) == (not ref[0].size and not ref[1].size)


def test_frame_check_reads_the_sparse_pairs():
    from sensorcal_jax.localization.range.pslp import PSLPSettings, prepare_problem

    d = _w(
        anchors=np.array([], int),
        anchor_positions=np.zeros((0, 2)),
        pairs=np.array([[0, 1], [2, 1], [0, 2], [3, 4], [4, 0]]),
        readings=np.array([1.0, 1.0, 1.2, 2.0, 1.0]),
    )
    prob = validate_range_data(d, allow_no_anchors=True)
    prep = prepare_problem(prob, PSLPSettings(frame=(0, 1, 2)))
    assert prep.fixed[0] and not prep.fixed[1:].any()
    with pytest.raises(ValueError, match="frame: nodes 0 and 3 have no reading between them"):
        prepare_problem(prob, PSLPSettings(frame=(0, 1, 3)))


# ---------------------------------------------------------------------------
# MDS-MAP from COO
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_reading_graph_coo_equals_the_dense_graph(seed):
    from sensorcal_jax.localization.range.initial_map import reading_graph, reading_graph_coo

    rng = np.random.default_rng(seed)
    data = _random_dense(rng, bool(seed % 2), n=20, p_read=0.5)
    dense = validate_range_data(data)
    sp = validate_range_data(_sparse_of(data, rng, swap=True))
    ref = reading_graph(dense.ranges, dense.directional).toarray()
    for prob in (dense, sp):
        np.testing.assert_array_equal(reading_graph_coo(prob.n_nodes, *prob.readings_coo()).toarray(), ref)


def test_landmark_mds_map_computes_only_landmark_rows(monkeypatch):
    """Above landmark_above, every shortest-path call is one source (an (N,) row): no N x N distance matrix;
    the traced peak stays far below the 72 MB an N x N float matrix of 3,000 nodes takes."""
    import tracemalloc

    from sensorcal_jax.localization.range import initial_map as range_init

    data = simulate_range_network(
        seed=4,
        n_sensors=3000,
        area=775.0,
        sensing_range=50.0,
        anchor_layout="grid",
        anchor_fraction=0.02,
        format="sparse",
    )
    prob = validate_range_data(data)
    shapes = []
    real = range_init.dijkstra

    def spy(*a, **k):
        out = real(*a, **k)
        shapes.append(out.shape)
        return out

    monkeypatch.setattr(range_init, "dijkstra", spy)
    tracemalloc.start()
    X, anchored, used = range_init.mds_map(prob, landmark_above=1000, n_landmarks=30)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert anchored and used == 30 and X.shape == (prob.n_nodes, 2)
    assert len(shapes) == 30 and all(s == (prob.n_nodes,) for s in shapes)
    assert peak < 30e6, f"traced peak {peak / 1e6:.0f} MB"
    # and it is a usable start: the landmark MDS error is a small share of the 775-wide area
    err = np.sqrt(np.mean(np.sum((X - prob.positions) ** 2, axis=1)))
    assert err < 40.0, err


# ---------------------------------------------------------------------------
# the CRLB from COO: the sparse decomposition against the dense reference
# ---------------------------------------------------------------------------


def _crlb_case(seed, n=80, reach=35.0, p=0.8):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 100, (n, 2))
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    W = ((d < reach) & (rng.random((n, n)) < p)).astype(float)
    np.fill_diagonal(W, 0)
    return pos, W


@pytest.mark.parametrize("seed, kind", [(0, "gaussian_sqrt"), (1, "gaussian_sqrt"), (2, "lognormal")])
def test_sparse_crlb_equals_dense_reference(seed, kind):
    from sensorcal_jax.localization.range import metrics
    from sensorcal_jax.localization.range.metrics_sparse import crlb_sparse
    from sensorcal_jax.models.measurement import MeasurementModel

    model = MeasurementModel(kind) if kind == "gaussian_sqrt" else MeasurementModel(kind, sigma_log=0.1)
    pos, W = _crlb_case(seed)
    anchors = np.arange(5)
    ref = metrics.crlb(pos, anchors, W, model)
    assert ref["identifiable"]
    i, j = np.nonzero(W)
    unknown = np.ones(len(pos), bool)
    unknown[anchors] = False
    for tiles in (1, 3, 4):  # one tile = the plain dense inverse; 3 x 3, 4 x 4: real separators
        got = crlb_sparse(
            pos, unknown, i, j, W[i, j], lambda x: metrics.fisher_information_range(x, model), tiles=tiles
        )
        assert got["identifiable"]
        np.testing.assert_allclose(got["cov"], ref["cov"], rtol=1e-9, atol=1e-12 * np.abs(ref["cov"]).max())
        assert got["rmse"] == pytest.approx(ref["rmse"], rel=1e-10)
        assert got["cond"] == pytest.approx(ref["cond"], rel=1e-6)
        np.testing.assert_allclose(got["fim"].toarray(), ref["fim"], rtol=1e-12, atol=1e-12 * np.abs(ref["fim"]).max())
        x = np.random.default_rng(1).standard_normal(ref["fim"].shape[0])
        np.testing.assert_allclose(got["solve"](x), np.linalg.solve(ref["fim"], x), rtol=1e-8, atol=1e-10)
    # the public entry point: COO measured, forced sparse; and auto (small: the dense path itself)
    pairs = np.stack([i, j], 1)
    via = metrics.crlb(pos, anchors, (pairs, W[i, j]), model, method="sparse")
    np.testing.assert_allclose(via["cov"], ref["cov"], rtol=1e-9, atol=1e-12 * np.abs(ref["cov"]).max())
    auto = metrics.crlb(pos, anchors, (pairs, W[i, j]), model)
    np.testing.assert_array_equal(auto["cov"], ref["cov"])


def test_sparse_crlb_non_identifiable_like_dense():
    from sensorcal_jax.localization.range import metrics
    from sensorcal_jax.models.measurement import MeasurementModel

    model = MeasurementModel("gaussian_sqrt")
    pos, W = _crlb_case(5, n=60, reach=35.0)
    leaf = 59  # one reading only: free to rotate about its partner
    W[leaf] = W[:, leaf] = 0
    W[leaf, 10] = 1
    ref = metrics.crlb(pos, np.arange(4), W, model)
    i, j = np.nonzero(W)
    got = metrics.crlb(pos, np.arange(4), (np.stack([i, j], 1), W[i, j]), model, method="sparse")
    assert not ref["identifiable"] and not got["identifiable"]
    assert got["rmse"] == ref["rmse"] == np.inf and np.all(np.isinf(got["cov"][4:]))


def test_sparse_crlb_draws_have_covariance_j_inverse():
    """ideal_posterior_scores' sparse draws J^-1 A^T e (e ~ N(0, I), J = A^T A) have covariance J^-1: the
    sample variances of 4000 draws within 5 sd (sd = sqrt(2 / 4000) relative) of diag(J^-1), every dof."""
    from sensorcal_jax.localization.range import metrics
    from sensorcal_jax.models.measurement import MeasurementModel

    model = MeasurementModel("gaussian_sqrt")
    pos, W = _crlb_case(2, n=60, reach=35.0)
    i, j = np.nonzero(W)
    ref = metrics.crlb(pos, np.arange(4), W, model)
    sp = metrics.crlb(pos, np.arange(4), (np.stack([i, j], 1), W[i, j]), model, method="sparse")
    A = sp["fim_sqrt"]
    rng = np.random.default_rng(0)
    draws = sp["solve"](A.T @ rng.standard_normal((A.shape[0], 4000)))
    var = draws.var(axis=1)
    c = np.diag(np.linalg.inv(ref["fim"]))
    assert np.all(np.abs(var / c - 1) < 5 * np.sqrt(2 / 4000))
    r = metrics.ideal_posterior_scores(pos, sp, n_data=5, n_samples=20, rng=1)
    assert np.isfinite(r["mean_error"]) and 0 < r["mean_error"] < 10


@pytest.mark.slow
def test_sparse_crlb_at_scale_equals_dense_reference():
    """2,448 nodes (the issue's density, 2% grid anchors): the default tiling (2 x 2 tiles) against the dense
    inverse of the 4,800 x 4,800 Fisher information."""
    from sensorcal_jax.localization.range import metrics
    from sensorcal_jax.models.measurement import MeasurementModel

    prob = validate_range_data(
        simulate_range_network(
            seed=8,
            n_sensors=2400,
            area=200 * np.sqrt(12),
            sensing_range=50.0,
            anchor_layout="grid",
            anchor_fraction=0.02,
            format="sparse",
        )
    )
    model = MeasurementModel("gaussian_sqrt")
    m = (prob.pairs, np.ones(prob.n_readings))
    sp = metrics.crlb(prob.positions, prob.anchors, m, model)
    ref = metrics.crlb(prob.positions, prob.anchors, m, model, method="dense")
    assert "solve" in sp and sp["identifiable"] and ref["identifiable"]
    np.testing.assert_allclose(sp["cov"], ref["cov"], rtol=1e-8, atol=1e-12 * np.abs(ref["cov"]).max())
    assert sp["rmse"] == pytest.approx(ref["rmse"], rel=1e-10)
    assert sp["cond"] == pytest.approx(ref["cond"], rel=1e-5)
