"""Range data sets at the boundary: ``validate_range_data``, ``load_ranges``, ``save_ranges``.

Contract tested: a valid data set survives save -> load unchanged, and every bad
input raises ValueError whose message names the offending field (or, for a bad
file, the file).
"""

from __future__ import annotations

import numpy as np
import pytest

from sensorcal_jax.io.ranges import RangeProblem, load_ranges, save_ranges, validate_range_data
from sensorcal_jax.sim import simulate_range_network


def _sim(directional=True, sensing_range=15.0, seed=0):
    return simulate_range_network(
        seed=seed, n_sensors=6, n_beacons=3, area=20.0, sensing_range=sensing_range, directional=directional
    )


def _with(data, **changes):
    """A copy of ``data`` with fields replaced (value ``...`` deletes the field)."""
    out = dict(data)
    for k, v in changes.items():
        if v is ...:
            out.pop(k, None)
        else:
            out[k] = v
    return out


def _assert_same_problem(a: RangeProblem, b: RangeProblem):
    np.testing.assert_array_equal(a.ranges, b.ranges)  # NaN == NaN here
    np.testing.assert_array_equal(a.anchors, b.anchors)
    np.testing.assert_array_equal(a.anchor_positions, b.anchor_positions)
    if a.positions is None:
        assert b.positions is None
    else:
        np.testing.assert_array_equal(a.positions, b.positions)
    assert a.max_range == b.max_range
    assert a.directional == b.directional
    np.testing.assert_array_equal(a.area, b.area)


# ---------------------------------------------------------------------------
# round trip
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("directional, sensing_range", [(True, 15.0), (False, 15.0), (True, None)])
def test_save_load_round_trip(tmp_path, directional, sensing_range):
    data = _sim(directional, sensing_range)
    path = tmp_path / "net.npz"
    save_ranges(path, data)
    prob = load_ranges(path)
    assert isinstance(prob, RangeProblem)
    assert prob.n_nodes == 9
    assert prob.directional is directional
    assert prob.max_range == (np.inf if sensing_range is None else sensing_range)
    assert prob.anchors.dtype.kind == "i"
    # the loaded problem is exactly the validated input ...
    _assert_same_problem(prob, validate_range_data(data))
    # ... which is the simulator's data (its diagonal is already NaN)
    np.testing.assert_array_equal(prob.ranges, data["ranges"])
    np.testing.assert_array_equal(prob.anchors, data["anchors"])
    np.testing.assert_array_equal(prob.anchor_positions, data["anchor_positions"])
    np.testing.assert_array_equal(prob.positions, data["positions"])
    np.testing.assert_array_equal(prob.area, data["area"])
    if sensing_range is not None:
        assert np.isnan(prob.ranges).sum() > 9  # some pairs out of range: NaN survives the round trip
    # and saving the loaded problem again changes nothing
    path2 = tmp_path / "again.npz"
    save_ranges(path2, prob.to_dict())
    _assert_same_problem(load_ranges(path2), prob)


def test_round_trip_without_optional_fields(tmp_path):
    data = _with(_sim(), positions=..., area=..., max_range=..., directional=...)
    data["ranges"] = np.where(np.isnan(data["ranges"]), np.nan, 5.0)  # symmetric (default directional=False)
    path = tmp_path / "minimal.npz"
    save_ranges(path, data)
    prob = load_ranges(path)
    assert prob.positions is None and prob.max_range == np.inf and prob.directional is False
    # default area: the beacons' bounding box grown by the longest reading
    ap = data["anchor_positions"]
    np.testing.assert_allclose(prob.area, [ap.min(0) - 5.0, ap.max(0) + 5.0])
    _assert_same_problem(load_ranges(path), validate_range_data(data))


def test_no_anchors_needs_allow_no_anchors(tmp_path):
    data = _with(_sim(), anchors=np.array([], int), anchor_positions=np.zeros((0, 2)))
    with pytest.raises(ValueError, match="anchors"):
        validate_range_data(data)
    prob = validate_range_data(data, allow_no_anchors=True)
    assert prob.anchors.size == 0 and prob.anchor_positions.shape == (0, 2)
    # save_ranges allows it (beacon-free data sets are valid files); load_ranges passes the flag on
    path = tmp_path / "free.npz"
    save_ranges(path, data)
    with pytest.raises(ValueError, match="anchors"):
        load_ranges(path)
    _assert_same_problem(load_ranges(path, allow_no_anchors=True), prob)


def test_accepted_edge_cases():
    data = _sim()
    r = data["ranges"].copy()
    r[np.diag_indices(9)] = -5.0  # the diagonal is ignored, even a negative or inf one
    r[0, 0] = np.inf
    r[3, 4] = 0.0  # a censored (truncated) reading is a valid reading
    prob = validate_range_data(_with(data, ranges=r))
    assert np.all(np.isnan(np.diag(prob.ranges)))
    assert prob.ranges[3, 4] == 0.0
    assert not np.shares_memory(prob.ranges, r)  # the caller's array is not modified
    assert r[1, 1] == -5.0
    # anchors given as integral floats are indices
    prob = validate_range_data(_with(data, anchors=np.array([0.0, 1.0, 2.0])))
    np.testing.assert_array_equal(prob.anchors, [0, 1, 2])
    # a symmetric matrix within symmetric_tol is symmetric
    sym = _sim(directional=False)
    rs = sym["ranges"].copy()
    i, j = np.argwhere(np.isfinite(rs) & ~np.eye(9, dtype=bool))[0]
    rs[i, j] *= 1 + 1e-8
    assert validate_range_data(_with(sym, ranges=rs)).directional is False
    with pytest.raises(ValueError, match="symmetric"):
        validate_range_data(_with(sym, ranges=rs), symmetric_tol=1e-12)


# ---------------------------------------------------------------------------
# every bad input: ValueError naming the field
# ---------------------------------------------------------------------------


def _bad_cases():
    d = _sim()  # directional simulated network, 9 nodes, 3 beacons
    s = _sim(directional=False)
    r = d["ranges"]
    neg = r.copy()
    neg[2, 5] = -1.0
    inf = r.copy()
    inf[4, 1] = np.inf
    asym_pattern = s["ranges"].copy()
    i, j = np.argwhere(np.isfinite(asym_pattern) & ~np.eye(9, dtype=bool))[0]
    asym_pattern[i, j] = np.nan
    return {
        "ranges non-square": (_with(d, ranges=np.ones((9, 8))), "ranges"),
        "ranges 1-D": (_with(d, ranges=np.ones(9)), "ranges"),
        "ranges 3-D": (_with(d, ranges=np.ones((9, 9, 1))), "ranges"),
        "ranges non-numeric": (_with(d, ranges=[["a", "b"], ["c", "d"]]), "ranges"),
        "ranges one node": (_with(d, ranges=np.full((1, 1), np.nan)), "ranges"),
        "ranges negative": (_with(d, ranges=neg), "ranges"),
        "ranges inf": (_with(d, ranges=inf), "ranges"),
        "ranges asymmetric values, not directional": (_with(d, directional=False), "ranges"),
        "ranges asymmetric values, directional missing": (_with(d, directional=...), "ranges"),
        "ranges asymmetric NaN pattern": (_with(s, ranges=asym_pattern), "ranges"),
        "anchors out of range": (_with(d, anchors=np.array([0, 1, 9])), "anchors"),
        "anchors negative": (_with(d, anchors=np.array([0, -1, 2])), "anchors"),
        "anchors duplicate": (_with(d, anchors=np.array([0, 1, 1])), "anchors"),
        "anchors non-integer": (_with(d, anchors=np.array([0, 1.5, 2])), "anchors"),
        "anchors strings": (_with(d, anchors=np.array(["a", "b", "c"])), "anchors"),
        "anchors empty": (_with(d, anchors=np.array([], int), anchor_positions=np.zeros((0, 2))), "anchors"),
        "anchor_positions too few rows": (_with(d, anchor_positions=d["anchor_positions"][:2]), "anchor_positions"),
        "anchor_positions transposed": (_with(d, anchor_positions=np.zeros((2, 3)) + 10), "anchor_positions"),
        "anchor_positions 3-D": (_with(d, anchor_positions=d["anchor_positions"][..., None]), "anchor_positions"),
        "anchor_positions NaN": (
            _with(d, anchor_positions=np.where([[0, 0], [1, 0], [0, 0]], np.nan, d["anchor_positions"])),
            "anchor_positions",
        ),
        "anchor_positions inf": (_with(d, anchor_positions=np.full((3, 2), np.inf)), "anchor_positions"),
        "anchor_positions non-numeric": (_with(d, anchor_positions=[["a", "b"]] * 3), "anchor_positions"),
        "anchor_positions outside area": (
            _with(d, anchor_positions=d["anchor_positions"] + [30.0, 0.0]),
            "anchor_positions",
        ),
        "positions wrong rows": (_with(d, positions=d["positions"][:8]), "positions"),
        "positions wrong columns": (_with(d, positions=np.zeros((9, 3))), "positions"),
        "positions 1-D": (_with(d, positions=np.zeros(18)), "positions"),
        "positions NaN": (_with(d, positions=np.full((9, 2), np.nan)), "positions"),
        "max_range zero": (_with(d, max_range=0.0), "max_range"),
        "max_range negative": (_with(d, max_range=-3.0), "max_range"),
        "max_range NaN": (_with(d, max_range=np.nan), "max_range"),
        "max_range -inf": (_with(d, max_range=-np.inf), "max_range"),
        "max_range far below the readings": (_with(d, max_range=1.0), "max_range"),
        "area flat": (_with(d, area=np.zeros(4)), "area"),
        "area 2x3": (_with(d, area=np.zeros((2, 3))), "area"),
        "area max < min": (_with(d, area=np.array([[20.0, 20.0], [0.0, 0.0]])), "area"),
        "area max == min": (_with(d, area=np.array([[0.0, 0.0], [0.0, 20.0]])), "area"),
        "area NaN": (_with(d, area=np.array([[0.0, np.nan], [20.0, 20.0]])), "area"),
        "area inf": (_with(d, area=np.array([[-np.inf, 0.0], [20.0, 20.0]])), "area"),
        "area non-numeric": (_with(d, area=[["a", "b"], ["c", "d"]]), "area"),
        "unknown field": (_with(d, sensing_range=15.0), "sensing_range"),
        "missing ranges": (_with(d, ranges=...), "ranges"),
        "missing anchors": (_with(d, anchors=...), "anchors"),
        "missing anchor_positions": (_with(d, anchor_positions=...), "anchor_positions"),
    }


BAD = _bad_cases()


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_raises_valueerror_naming_field(case):
    data, field = BAD[case]
    with pytest.raises(ValueError) as info:
        validate_range_data(data)
    assert field in str(info.value), f"{case}: message {str(info.value)!r} does not name {field!r}"


@pytest.mark.parametrize(
    "case",
    ["ranges negative", "anchors duplicate", "positions NaN", "area flat", "ranges asymmetric values, not directional"],
)
def test_bad_input_is_refused_by_save_and_load(tmp_path, case):
    data, field = BAD[case]
    path = tmp_path / "bad.npz"
    with pytest.raises(ValueError, match=field):
        save_ranges(path, data)
    assert not path.exists()  # validated before anything is written
    np.savez(path, **{k: np.asarray(v) for k, v in data.items()})  # written raw, bypassing save_ranges
    with pytest.raises(ValueError, match=field):
        load_ranges(path)


def test_asymmetric_matrix_accepted_when_directional():
    d = _sim(directional=True)
    r = d["ranges"]
    assert not np.array_equal(np.nan_to_num(r), np.nan_to_num(r.T))  # really asymmetric
    with pytest.raises(ValueError, match="directional=True"):  # the message says how to fix it
        validate_range_data(_with(d, directional=False))
    prob = validate_range_data(d)
    assert prob.directional is True
    # directional also admits a one-sided pattern (i measured j, j did not measure i)
    r1 = r.copy()
    i, j = np.argwhere(np.isfinite(r1) & ~np.eye(9, dtype=bool))[0]
    r1[j, i] = np.nan
    assert validate_range_data(_with(d, ranges=r1)).directional is True
    with pytest.raises(ValueError, match="ranges"):
        validate_range_data(_with(d, ranges=r1, directional=False))


def test_anchor_positions_odd_size_names_field():
    with pytest.raises(ValueError, match="anchor_positions"):
        validate_range_data(_with(_sim(), anchor_positions=np.arange(5.0)))


@pytest.mark.parametrize("value", ["abc", np.array([1.0, 2.0]), None], ids=["str", "array", "None"])
def test_malformed_max_range_names_field(value):
    try:
        prob = validate_range_data(_with(_sim(), max_range=value))
    except ValueError as e:
        assert "max_range" in str(e)
    else:  # the only acceptable non-error: None meaning unlimited
        assert value is None and prob.max_range == np.inf


# ---------------------------------------------------------------------------
# bad files
# ---------------------------------------------------------------------------


def test_missing_file(tmp_path):
    path = tmp_path / "nope.npz"
    with pytest.raises(ValueError, match="does not exist") as info:
        load_ranges(path)
    assert "nope.npz" in str(info.value)


def test_directory_is_not_a_data_file(tmp_path):
    with pytest.raises(ValueError, match="not a readable .npz"):
        load_ranges(tmp_path)


@pytest.mark.parametrize(
    "content",
    [b"this is not an npz file\x00\x01\x02" * 10, b"", b"PK\x03\x04 truncated zip"],
    ids=["garbage", "empty", "truncated-zip"],
)
def test_garbage_file(tmp_path, content):
    path = tmp_path / "garbage.npz"
    path.write_bytes(content)
    with pytest.raises(ValueError, match="not a readable .npz") as info:
        load_ranges(path)
    assert "garbage.npz" in str(info.value)


def test_npy_file_is_not_an_npz(tmp_path):
    path = tmp_path / "ranges.npy"
    np.save(path, _sim()["ranges"])
    with pytest.raises(ValueError, match="not a readable .npz"):
        load_ranges(path)


def test_npz_with_object_array_is_refused_without_unpickling(tmp_path):
    """An object array is stored pickled; load_ranges uses allow_pickle=False and refuses it."""
    d = _sim()
    obj = np.empty(3, dtype=object)
    obj[:] = [0, 1, 2]
    path = tmp_path / "pickled.npz"
    np.savez(path, **_with(d, anchors=obj))  # np.savez pickles object arrays
    with np.load(path, allow_pickle=True) as z:  # the file really holds a (pickled) object array
        assert z["anchors"].dtype == object
    with pytest.raises(ValueError, match="not a readable .npz") as info:
        load_ranges(path)
    assert "allow_pickle" in str(info.value) and "pickled.npz" in str(info.value)


def test_npz_with_unknown_or_missing_field(tmp_path):
    d = _sim()
    path = tmp_path / "extra.npz"
    np.savez(path, **{k: np.asarray(v) for k, v in _with(d, notes=np.array("hello")).items()})
    with pytest.raises(ValueError, match="notes"):
        load_ranges(path)
    path = tmp_path / "missing.npz"
    np.savez(path, **{k: np.asarray(v) for k, v in _with(d, anchor_positions=...).items()})
    with pytest.raises(ValueError, match="anchor_positions"):
        load_ranges(path)
