"""Issue 15 items 3, 4, 6, 7, 8, 11 (localization): too few or collinear beacons, nodes no reading links to an
anchor, the split R-hat reading, the complete posterior.nc, config value types; a property test of the
range .npz reader (with issue 29's physically impossible reading)."""

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiments import pslp
from sensorcal_jax.io.ranges import load_ranges, save_ranges, validate_range_data
from sensorcal_jax.localization.range.pslp import PSLPSettings, check_anchoring
from sensorcal_jax.sim import simulate_range_network

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = {
    "n_particles": 6,
    "sweeps_per_stage": 20,
    "final_sweeps": 20,
    "n_draws": 4,
    "thin": 1,
    "tune_windows": 1,
    "tune_window_sweeps": 5,
}


def _cfg(tmp_path, cfg, name="c.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(cfg))
    return str(p)


def _run(tmp_path, cfg, capsys):
    rc = pslp.main([_cfg(tmp_path, cfg), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"])
    out = capsys.readouterr()
    return rc, out.out, out.err


# -- item 3: one or two beacons, collinear beacons ------------------------------------------------------------
def test_one_beacon_is_refused_by_the_cli_pointing_at_the_beacon_free_mode(tmp_path):
    cfg = {"data": {"n_sensors": 6, "n_beacons": 1}, "algorithm": TINY, "output": {"plots": False}}
    p = subprocess.run(
        [sys.executable, "-m", "experiments.pslp", _cfg(tmp_path, cfg), "--out", str(tmp_path / "o"), "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2
    lines = [l for l in p.stderr.splitlines() if l.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert "anchors: 1 beacon(s) (node 0) cannot fix a 2-D frame" in lines[0]
    assert "beacon-free mode (algorithm.frame: [a, b, c]" in lines[0]
    assert not (tmp_path / "o" / "summary.json").exists()


@pytest.mark.parametrize("n_beacons,match", [(2, r"2 beacon\(s\) \(node 0, 1\).*reflect across the line")])
def test_two_beacons_are_refused(n_beacons, match):
    prob = validate_range_data(simulate_range_network(seed=1, n_sensors=5, n_beacons=n_beacons))
    with pytest.raises(ValueError, match=match):
        check_anchoring(prob, PSLPSettings())


def test_collinear_beacons_from_a_file_are_refused(tmp_path, capsys):
    data = simulate_range_network(seed=2, n_sensors=5, n_beacons=3)
    data["anchor_positions"] = np.array([[10.0, 50.0], [50.0, 50.0], [90.0, 50.0]])
    save_ranges(tmp_path / "net.npz", data)
    rc, _, err = _run(tmp_path, {"data": {"file": str(tmp_path / "net.npz")}, "algorithm": TINY}, capsys)
    assert rc == 2 and "anchor_positions: the 3 beacons (nodes 0, 1, 2) are collinear" in err


# -- item 4: no readings, unconnected groups --------------------------------------------------------------------
def test_all_nan_ranges_name_the_nodes(tmp_path, capsys):
    data = simulate_range_network(seed=3, n_sensors=5, n_beacons=3)
    data["ranges"] = np.full_like(data["ranges"], np.nan)
    save_ranges(tmp_path / "nan.npz", data)
    rc, _, err = _run(tmp_path, {"data": {"file": str(tmp_path / "nan.npz")}, "algorithm": TINY}, capsys)
    # the beacons 0-2 need no reading (their positions are given); the sensors 3-7 do
    assert rc == 2 and err.startswith("error: ranges: node(s) 3, 4, 5, 6, 7 have no reading to any node")
    assert "allow_unconnected: true" in err


def test_an_island_of_sensors_is_named_and_allow_unconnected_gives_the_prior_box(tmp_path, capsys):
    data = simulate_range_network(seed=4, n_sensors=6, n_beacons=3, directional=False)
    r = data["ranges"]
    island = [7, 8]  # they read each other only
    for i in island:
        r[i, :] = np.nan
        r[:, i] = np.nan
    r[7, 8] = r[8, 7] = 5.0
    r[5, :] = r[:, 5] = np.nan  # and node 5 reads nothing
    save_ranges(tmp_path / "island.npz", data)
    cfg = {"data": {"file": str(tmp_path / "island.npz")}, "algorithm": TINY}
    rc, _, err = _run(tmp_path, cfg, capsys)
    assert rc == 2
    assert "node(s) 5 have no reading to any node; node(s) 7, 8 are linked by readings to no beacon" in err
    cfg["algorithm"] = dict(TINY, allow_unconnected=True)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        rc, out, err = _run(tmp_path, cfg, capsys)
    assert rc == 0
    # the library's UserWarning reaches the user once, as one line without its source line (issue 29)
    assert not any("their posterior is the prior box" in str(x.message) for x in w)
    lines = [line for line in (out + err).splitlines() if "their posterior is the prior box" in line]
    assert lines == [
        "warning: ranges: node(s) 5 have no reading to any node; node(s) 7, 8 are linked by readings to no "
        "beacon; allow_unconnected: their posterior is the prior box (no data)"
    ]
    assert "UserWarning" not in err and "warnings.warn" not in err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["unconnected_nodes"] == [5, 7, 8]
    assert [w["kind"] for w in s["warnings"]].count("UserWarning") == 1
    import xarray as xr

    cd = xr.open_dataset(tmp_path / "o" / "posterior.nc", group="constant_data")
    assert cd["unconnected"].values.tolist() == [i in (5, 7, 8) for i in range(9)]
    pos = xr.open_dataset(tmp_path / "o" / "posterior.nc", group="posterior")["position"].values
    box = data["area"]
    x = pos[:, :, 5, :].reshape(-1, 2)  # no data: anywhere in the prior box
    assert np.all((x >= box[0]) & (x <= box[1]))


# -- items 6, 7, 8, 11 on one small run --------------------------------------------------------------------------
def test_rhat_reading_and_complete_posterior_file(tmp_path, capsys):
    import arviz as az

    from sensorcal_jax.models.range import MeasurementModel, numpy_logdensity

    cfg = {"data": {"n_sensors": 6, "n_beacons": 4}, "algorithm": TINY}
    rc, out, err = _run(tmp_path, cfg, capsys)
    assert rc == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    r = s["max_split_rhat"]
    assert f"max_split_rhat = {r:.3g} (node {s['max_split_rhat_node']})" in out
    assert "each particle its own chain started from the previous stage" in out
    assert ("warning: max_split_rhat" in err) == (not r <= 1.1)
    if not r <= 1.1:
        assert "algorithm.final_sweeps" in err and "algorithm.final_rhat" in err
    path = tmp_path / "o" / "posterior.nc"
    idata = az.from_netcdf(path)
    assert {"posterior", "sample_stats", "constant_data"} <= set(idata.groups())
    post = idata.posterior
    assert post["beacon"].values.tolist() == [True] * 4 + [False] * 6
    lp = idata.sample_stats["lp"].values
    assert lp.shape == (6, 4) and np.all(np.isfinite(lp))
    # lp is the full log density of each draw: against the dense NumPy reference, up to one constant
    data = simulate_range_network(seed=0, n_sensors=6, n_beacons=4)  # the driver's trial 0 (seed 0 * 100003)
    cd = idata.constant_data
    np.testing.assert_allclose(cd["truth"].values, data["positions"])
    np.testing.assert_allclose(cd["anchor_positions"].values[:4], data["anchor_positions"], atol=1e-5)
    assert np.all(np.isnan(cd["anchor_positions"].values[4:]))
    X = post["position"].values
    ref = np.array(
        [
            [
                numpy_logdensity(
                    MeasurementModel("gaussian_sqrt"),
                    X[c, d],
                    data["ranges"],
                    directional=True,
                    lower=np.tile(data["area"][0], (10, 1)),
                    upper=np.tile(data["area"][1], (10, 1)),
                )
                for d in range(4)
            ]
            for c in range(6)
        ]
    )
    diff = lp - ref
    np.testing.assert_allclose(diff, diff.flat[0], atol=2e-2 * max(1.0, np.abs(ref).max() * 1e-4))
    mf = idata.sample_stats["moved_fraction"].values
    assert np.all(np.isnan(mf[:, 0])) and np.all((mf[:, 1:] >= 0) & (mf[:, 1:] <= 1))
    # acceptance per draw (the runner's per-draw counts): a rate, and a particle that moved accepted something
    acc = idata.sample_stats["acceptance_rate"].values
    assert acc.shape == (6, 4) and np.all((acc >= 0) & (acc <= 1)) and 0 < acc.mean() < 1
    assert np.all(acc[:, 1:][mf[:, 1:] > 0] > 0) and np.all(mf[:, 1:][acc[:, 1:] == 0] == 0)
    # az.summary over the sensors only: no beacon rows
    free = post.node.values[~post["beacon"].values]
    summ = az.summary(idata, var_names=["position"], coords={"node": free})
    assert len(summ) == 6 * 2
    assert {i.split("[")[1].split(",")[0] for i in summ.index} == {str(k) for k in free}  # one row pair a sensor


def test_mcmc_exports_and_short_reprs():
    from sensorcal_jax.localization import localize
    from sensorcal_jax.mcmc import diagnostics, ess, psrf, split_rhat

    assert split_rhat is diagnostics.split_rhat and ess is diagnostics.ess and psrf is diagnostics.psrf
    post = localize(simulate_range_network(seed=5, n_sensors=6), settings=PSLPSettings(**TINY), progress=False)
    r = repr(post)
    assert r.startswith("RangePosterior(10 nodes (4 fixed), 6 particles x 4 draws, iterative") and len(r) < 200


@pytest.mark.parametrize(
    "cfg,msg",
    [
        ({"algorithm": {"n_particles": True}}, "algorithm.n_particles must be an integer, got true/false"),
        ({"data": {"n_sensors": "12"}}, "data.n_sensors must be an integer, got text '12' (quoted"),
        ({"data": {"area": "big"}}, "data.area must be a number, got text 'big'"),
        ({"data": {"directional": 1}}, "data.directional must be true or false, got int"),
        ({"algorithm": {"target_accept": "0.4"}}, "algorithm.target_accept must be a number"),
        ({"trials": 2.0}, "trials must be an integer, got float"),
        ({"data": {"beacon_spread": [30, 5]}}, "data.beacon_spread must be [lo, hi]"),
        ({"data": {"sensing_range": -1}}, "data.sensing_range must be null"),
    ],
)
def test_config_values_of_the_wrong_type_name_the_key(tmp_path, capsys, cfg, msg):
    rc, _, err = _run(tmp_path, cfg, capsys)
    assert rc == 2 and err.startswith("error: ") and err.split(": ")[1].endswith(".yaml") and msg in err, err


def test_text_passed_as_npz_names_the_format(tmp_path, capsys):
    (tmp_path / "net.npz").write_text("ranges: 1 2 3\n")
    rc, _, err = _run(tmp_path, {"data": {"file": str(tmp_path / "net.npz")}}, capsys)
    msg = "is not a readable .npz archive (it is text or another format"
    assert rc == 2
    assert msg in err
    assert "pickle" not in err


# -- the property test of the range .npz reader -----------------------------------------------------------------
_FIELDS = ("ranges", "anchors", "anchor_positions", "positions", "max_range", "directional", "area")


def _valid():
    d = simulate_range_network(seed=11, n_sensors=4, n_beacons=3, sensing_range=80.0)
    return {k: np.asarray(v) for k, v in d.items()}


@st.composite
def _npz_mutation(draw):
    d = _valid()
    kind = draw(
        st.sampled_from(
            [
                "anchors_float",
                "reorder",
                "drop",
                "text",
                "shape",
                "value",
                "bool",
                "object",
                "unknown",
                "anchor_index",
                "scalar",
                "implausible",
            ]
        )
    )
    if kind == "implausible":  # issue 29: one reading far beyond what the others (and area) allow
        r = d["ranges"].copy()
        i, j = draw(st.sampled_from([(a, b) for a in range(r.shape[0]) for b in range(r.shape[0]) if a != b]))
        r[i, j] = draw(st.sampled_from([5e4, 999999.0, 1e6, 1e9]))
        if not d["directional"] or draw(st.booleans()):
            r[j, i] = r[i, j]
        d.update(ranges=r, max_range=np.float64(np.inf))  # (a finite max_range refuses it by another rule)
        if draw(st.booleans()):
            d.pop("area")
        return "refused", d
    if kind == "anchors_float":
        d["anchors"] = d["anchors"].astype(float)
        return True, d
    if kind == "reorder":
        return True, dict(reversed(list(d.items())))
    field = draw(st.sampled_from(_FIELDS))
    if kind == "drop":
        d.pop(field)
    elif kind == "text":
        d[field] = np.asarray(d[field]).astype(str)
    elif kind == "shape":
        d[field] = np.zeros(draw(st.lists(st.integers(0, 4), min_size=0, max_size=3)))
    elif kind == "value" and np.asarray(d[field]).size:
        a = np.array(d[field], dtype=float)
        idx = draw(st.integers(0, a.size - 1))
        a.flat[idx] = draw(st.sampled_from([np.nan, np.inf, -np.inf, -1.0, 0.0, 1e300, 2.5]))
        d[field] = a
    elif kind == "bool":
        d[field] = np.ones(np.shape(d[field]), bool)
    elif kind == "object":
        d[field] = np.array([{"x": 1}], dtype=object)
    elif kind == "unknown":
        d["rangez"] = d["ranges"]
    elif kind == "anchor_index":
        d["anchors"] = np.array(draw(st.lists(st.integers(-3, 12), min_size=0, max_size=4)))
        d["anchor_positions"] = np.zeros((len(d["anchors"]), 2)) + 50.0
    elif kind == "scalar":
        d[field] = np.float64(draw(st.sampled_from([0.0, 1.0, -2.0, np.nan])))
    return False, d


@settings(
    max_examples=120, deadline=3000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(_npz_mutation())
def test_npz_mutations_give_a_clean_error_naming_a_field_or_the_same_problem(tmp_path, mutation):
    same, d = mutation
    path = tmp_path / "m.npz"
    np.savez(path, **d)  # object arrays are pickled into the file: the reader must refuse them by name
    base = validate_range_data(_valid())
    try:
        prob = load_ranges(path)
        check_anchoring(prob, PSLPSettings())
    except ValueError as e:
        msg = str(e)
        assert same is not True, f"a harmless change was refused: {msg}"
        assert any(f in msg for f in _FIELDS + ("rangez", "data file")), msg
        if same == "refused":
            assert "m.npz" in msg and "is beyond any plausible sensing range" in msg, msg
        return
    assert same != "refused", "a physically impossible reading was accepted"
    if same:
        for k in ("ranges", "anchors", "anchor_positions", "positions", "area"):
            np.testing.assert_array_equal(getattr(prob, k), getattr(base, k), err_msg=k)
        assert (prob.max_range, prob.directional) == (base.max_range, base.directional)
    else:  # a change the reader accepts must be one the model can use
        assert np.all(np.isfinite(prob.anchor_positions)) and prob.anchors.size >= 3
        fin = prob.ranges[np.isfinite(prob.ranges)]
        assert np.all(fin >= 0)
