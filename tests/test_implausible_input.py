"""Issue 29 points 1 and 7 (range, events and ordering files): physically impossible input is refused with what
is wrong -- a range beyond any plausible sensing range given the others, an events row with extra fields, a
decimal comma, every time equal, labels differing only in case, an empty row between ordered detections.
Each case is written to disk and read by the loader or by the driver's load step."""

import numpy as np
import pytest
import yaml

from experiments import ordering, pslp, topology
from sensorcal_jax.io.events import EventsWarning, load_events
from sensorcal_jax.io.ordering import load_order
from sensorcal_jax.io.ranges import load_ranges, save_ranges, validate_range_data
from sensorcal_jax.models.range import MeasurementModel
from sensorcal_jax.sim import simulate_range_network

BEYOND = "is beyond any plausible sensing range"


def _net44(**kw):
    """The issue's case: a simulated 44-node network (4 beacons), dense, without 'area'."""
    d = simulate_range_network(seed=1, n_sensors=40, n_beacons=4, format="dense", **kw)
    d = {k: np.asarray(v) for k, v in d.items()}
    d.pop("area")
    return d


def _driver(module, tmp_path, cfg, capsys):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg))
    rc = module.main([str(p), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"])
    return rc, capsys.readouterr().err


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text, newline="")
    return str(p)


# -- ranges -----------------------------------------------------------------------------------------------------
def test_a_1e6_reading_without_area_is_refused_naming_file_pair_and_bound(tmp_path):
    d = _net44(directional=False)
    assert d["ranges"].shape == (44, 44)
    r = d["ranges"].copy()
    r[5, 7] = r[7, 5] = 1e6
    np.savez(tmp_path / "net.npz", **{**d, "ranges": r})
    with pytest.raises(ValueError) as e:
        load_ranges(tmp_path / "net.npz")
    msg = str(e.value)
    assert "net.npz" in msg and "ranges[5, 7] (= ranges[7, 5]) = 1e+06" in msg and BEYOND in msg
    assert "given the other readings" in msg and "plausible_ratio = 10" in msg and "1 of " in msg
    assert "\n" not in msg
    prob = load_ranges(tmp_path / "net.npz", plausible_ratio=None)  # the key relaxes it
    assert prob.ranges[5, 7] == 1e6
    np.savez(tmp_path / "ok.npz", **d)  # the same network without the slip loads
    assert load_ranges(tmp_path / "ok.npz").n_nodes == 44


def test_the_pslp_driver_refuses_it_before_sampling_and_data_plausible_ratio_relaxes_it(tmp_path, capsys):
    d = _net44(directional=True)
    r = d["ranges"].copy()
    r[5, 7] = 1e6  # directional: only this reading is wrong; r[7, 5] is a fine reading of the same pair
    path = tmp_path / "net.npz"
    np.savez(path, **{**d, "ranges": r})
    rc, err = _driver(pslp, tmp_path, {"data": {"file": str(path)}}, capsys)
    assert rc == 2 and "ranges[5, 7] = 1e+06" in err and "ranges[7, 5]" not in err and BEYOND in err
    assert "data.plausible_ratio" in err
    cfg = pslp.resolve_config({"data": {"file": str(path), "plausible_ratio": None}})  # not a simulator key
    assert cfg["data"]["plausible_ratio"] is None
    assert pslp._problems(cfg, None)[0].ranges[5, 7] == 1e6
    rc, err = _driver(pslp, tmp_path, {"data": {"file": str(path), "plausible_ratio": 0.5}}, capsys)
    assert rc == 2 and "data.plausible_ratio" in err


def test_sparse_form_names_the_row_and_area_bounds_every_reading(tmp_path):
    d = simulate_range_network(seed=2, n_sensors=60, n_beacons=4, sensing_range=40.0, format="sparse")
    d = {k: np.asarray(v) for k, v in d.items()}
    k = 17
    i, j = d["pairs"][k]
    for with_area, what in ((False, "given the other readings"), (True, "the prior box 'area'")):
        bad = dict(d, readings=d["readings"].copy(), max_range=np.inf)
        bad["readings"][k] = 1e6
        if not with_area:
            bad.pop("area")
        np.savez(tmp_path / "s.npz", **bad)
        with pytest.raises(ValueError, match=f"readings: row {k} \\(pair {i} -> {j}\\) = 1e\\+06 {BEYOND}") as e:
            load_ranges(tmp_path / "s.npz")
        assert what in str(e.value) and "s.npz" in str(e.value)
    # 'area' alone bounds a reading the others cannot: 10 x the box's diagonal (100 x 100 box: 1414)
    two = {"ranges": np.array([[np.nan, 2000.0], [2000.0, np.nan]]), "anchors": np.array([0])}
    two.update(anchor_positions=np.array([[50.0, 50.0]]), area=np.array([[0.0, 0.0], [100.0, 100.0]]))
    with pytest.raises(ValueError, match=f"ranges\\[0, 1\\] \\(= ranges\\[1, 0\\]\\) = 2000 {BEYOND}: the prior box"):
        validate_range_data(two, allow_no_anchors=True)
    assert validate_range_data(two, allow_no_anchors=True, plausible_ratio=20).ranges[0, 1] == 2000.0


@pytest.mark.parametrize(
    "kind, params",
    [("gaussian_sqrt", {}), ("gaussian_prop", {"k": 0.5}), ("lognormal", {"sigma_log": 0.5}), ("gaussian_const", {})],
)
def test_honest_noisy_networks_pass_the_plausibility_check(tmp_path, kind, params):
    """No false alarm on what the models simulate, at their noisiest here (50 % proportional noise, RSS-like
    lognormal ranging), dense and limited-range, both file forms."""
    model = MeasurementModel.from_config({"kind": kind, **params})
    for seed in range(4):
        for sr, form in ((None, "dense"), (45.0, "sparse")):
            d = simulate_range_network(seed=seed, n_sensors=50, sensing_range=sr, measurement=model, format=form)
            d = {k: v for k, v in d.items() if k not in ("area", "max_range")}  # the data-derived bound alone
            save_ranges(tmp_path / "n.npz", validate_range_data(d, plausible_ratio=None))
            assert load_ranges(tmp_path / "n.npz").n_readings > 0


@pytest.mark.parametrize("bad", [0.5, "ten", True, -1.0, float("nan")])
def test_plausible_ratio_must_be_a_number_at_least_one(bad):
    with pytest.raises(ValueError, match="plausible_ratio: must be None"):
        validate_range_data(_net44(), plausible_ratio=bad)


# -- events -----------------------------------------------------------------------------------------------------
def test_an_events_row_with_extra_fields_is_refused_like_a_short_row(tmp_path):
    extra = _write(tmp_path, "extra.csv", "time,sensor\n1.0,cam-1\n12.3,cam-2,extra,more\n2.0,cam-2\n")
    short = _write(tmp_path, "short.csv", "time,sensor\n1.0,cam-1\n12.3\n2.0,cam-2\n")
    with pytest.raises(ValueError, match=r"short.csv' line 3: expected 2 fields, got 1$"):
        load_events(short)
    with pytest.raises(ValueError, match=r"extra.csv' line 3: expected 2 fields, got 4 \(extra field\(s\) \['extra'"):
        load_events(extra)
    declared = _write(tmp_path, "ok.csv", "time,sensor,note\n1.0,cam-1,x\n12.3,cam-2,y\n2.0,cam-2,\n")
    assert load_events(declared).sensor_labels() == ["cam-1", "cam-2", "cam-2"]  # columns the header names


@pytest.mark.parametrize(
    "text, match",
    [
        ("time,sensor\n12,3,cam-1\n13,5,cam-2\n", r"line 2: expected 2 fields, got 3 \(decimal comma\? the time 12,3 "),
        (
            'time,sensor\n"12,3",cam-1\n"13,5",cam-2\n',
            r"line 2: time '12,3' is not a number \(decimal comma\? write 12.3",
        ),
        ("time;sensor\n12,3;cam-1\n13,5;cam-2\n", r"header \['time;sensor'\] \(the file is ';'-separated"),
        ("sensor,time\ncam-1,12,3\ncam-2,13,5\n", r"line 2: expected 2 fields, got 3 \(decimal comma\?"),
    ],
)
def test_comma_decimals_say_decimal_comma(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        load_events(_write(tmp_path, "comma.csv", text), min_events=5)


def test_every_time_equal_is_named_not_min_events(tmp_path):
    rows = "".join(f"0.0,cam-{k}\n" for k in range(3) for _ in range(6))
    with pytest.raises(ValueError, match=r"every time is equal \(0.0 in all 18 rows, 3 sensors\)"):
        load_events(_write(tmp_path, "eq.csv", "time,sensor\n" + rows), min_events=5)
    batch = _write(tmp_path, "batch.csv", "time,sensor\n5.0,a\n5.0,b\n5.0,c\n")  # one instant, one row each
    assert load_events(batch).labels == ("a", "b", "c")
    few = _write(tmp_path, "few.csv", "time,sensor\n1.0,a\n2.0,b\n3.0,a\n")  # the remaining case says why
    with pytest.raises(ValueError, match=r"no sensor has min_events = 5 detections \(the most of one sensor is 2, "):
        with pytest.warns(EventsWarning, match="left out 2 sensor"):
            load_events(few, min_events=5)


def test_labels_differing_only_in_case_name_both_and_a_key_keeps_them_apart(tmp_path):
    p = _write(tmp_path, "case.csv", "time,sensor\n1.0,CAM-1\n2.0,cam-1\n3.0,cam-2\n4.0,cam-1\n")
    with pytest.raises(ValueError, match=r"sensor labels 'CAM-1' \(1 detection\(s\)\) and 'cam-1' \(2\) differ only"):
        load_events(p)
    assert load_events(p, allow_case_variants=True).labels == ("CAM-1", "cam-1", "cam-2")
    for form in ("sensor\nA\nb\na\n", "time,sensor\n1,A\n2,b\n3,a\n"):
        q = _write(tmp_path, "o.csv", form)
        with pytest.raises(ValueError, match="'A' .* and 'a' .* differ only in case"):
            load_order(q)
        assert load_order(q, allow_case_variants=True).n_sensors == 3


# -- ordering ---------------------------------------------------------------------------------------------------
def test_an_empty_row_between_ordered_detections_is_an_error_naming_its_line(tmp_path):
    p = _write(tmp_path, "seq.csv", "sensor\na\nb\n\n\nc\na\n")
    with pytest.raises(ValueError, match=r"seq.csv' line 4: an empty row between the detections of lines 3 and 6"):
        load_order(p)
    for ok in ("sensor\n\na\nb\nc\na\n\n", "time,sensor\n1,a\n2,b\n\n3,c\n4,a\n"):  # outside, or with times
        o = load_order(_write(tmp_path, "ok.csv", ok))
        assert [o.labels[i] for i in o.sensor] == ["a", "b", "c", "a"]
    with pytest.raises(ValueError, match=r"line 3: expected 1 fields, got 2 \(extra field\(s\) \['x'\]"):
        load_order(_write(tmp_path, "x.csv", "sensor\na\nb,x\n"))


# -- the drivers' load steps ------------------------------------------------------------------------------------
def test_the_topology_and_ordering_drivers_report_the_real_problem(tmp_path, capsys):
    rows = "".join(f"{10 + i},{k},cam-{k % 3}\n" for i in range(12) for k in (1, 5))
    comma = _write(tmp_path, "comma.csv", "time,sensor\n" + rows)
    rc, err = _driver(topology, tmp_path, {"data": {"file": comma}}, capsys)
    assert rc == 2 and "decimal comma?" in err and "min_events" not in err
    case = _write(
        tmp_path, "case.csv", "time,sensor\n" + "".join(f"{i}.5,{'CAM-1' if i % 2 else 'cam-1'}\n" for i in range(9))
    )
    rc, err = _driver(topology, tmp_path, {"data": {"file": case}}, capsys)
    assert rc == 2 and "'CAM-1'" in err and "'cam-1'" in err
    seq = _write(tmp_path, "seq.csv", "sensor\n" + "a\nb\nc\n" * 5 + "\n" + "a\nb\nc\n" * 5)
    rc, err = _driver(ordering, tmp_path, {"data": {"file": seq}}, capsys)
    assert rc == 2 and "line 17: an empty row" in err
    cfg = ordering.resolve_config({"data": {"file": seq, "allow_case_variants": True}})  # a file key, accepted
    assert cfg["data"]["allow_case_variants"] is True
    assert topology.resolve_config({"data": {"file": case, "allow_case_variants": True}})["data"]["allow_case_variants"]
