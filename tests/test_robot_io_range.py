"""Range-only robot logs: the Plaza loader (sensorcal_jax.io.plaza) on the real Plaza2 files in /work/shared
(skipped when they are not there) and on small files, the generic folder's ``step,sensor,range`` sightings, and
the plausibility checks of both (sensorcal_jax.io.robot_checks)."""

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from experiments._robot_config import file_log, resolve_config
from sensorcal_jax.io.plaza import load_plaza
from sensorcal_jax.io.robot import RobotLog
from sensorcal_jax.io.robot_files import load_robot_folder, save_robot_folder
from sensorcal_jax.runs.config import ConfigError
from sensorcal_jax.sim.robot import simulate_robot

PLAZA = Path(__file__).resolve().parents[2] / "shared" / "data" / "plaza2"
needs_plaza = pytest.mark.skipif(not (PLAZA / "Plaza2_DR.txt").is_file(), reason=f"Plaza2 not found at {PLAZA}")


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


# ------------------------------------------------------------------------------------------------ Plaza2, real
@pytest.fixture(scope="module")
def plaza():
    return load_plaza(PLAZA, "Plaza2")


@needs_plaza
def test_plaza2_counts_odometry_and_times(plaza):
    log = plaza
    dr, td = np.loadtxt(PLAZA / "Plaza2_DR.txt"), np.loadtxt(PLAZA / "Plaza2_TD.txt")
    assert log.kind == "range" and log.n_steps == 4090 == len(dr) and log.noise is None
    assert log.n_sightings + sum(log.dropped.values()) == 1816 == len(td)
    assert log.dropped == {"before_first_pose": 0, "after_last_odometry": 0}  # TD lies inside DR's times
    assert log.n_sensors == 4 and sorted(log.sensor_ids) == ["0", "1", "5", "6"]
    assert log.sensor_ids == tuple(dict.fromkeys(str(int(b)) for b in td[:, 2]))  # order of first sighting
    np.testing.assert_array_equal(log.z[:, 0], td[:, 3])
    np.testing.assert_array_equal(log.odometry, np.column_stack([np.zeros(len(dr)), dr[:, 1], dr[:, 2]]))
    np.testing.assert_array_equal(log.pose_times[1:], dr[:, 0])
    assert log.pose_times[0] == dr[0, 0] - (dr[1, 0] - dr[0, 0])
    assert log.notes == {"sensors_sighted_once": [], "vehicle_radios": [2]}
    # the attachment, as GTSAM's example loops: after odometry row i, every range with time <= row i's time
    k, expect = 0, []
    for i, t in enumerate(dr[:, 0]):
        while k < len(td) and t >= td[k, 0]:
            expect.append(i + 1)
            k += 1
    np.testing.assert_array_equal(log.step, expect)
    part = log.first(100)  # pose times and notes survive the prefix
    assert part.pose_times.shape == (part.n_steps + 1,) and part.notes == log.notes


@needs_plaza
def test_plaza2_truth_is_in_the_start_frame(plaza):
    """The truth path starts at (0, 0, 0) and first moves along +x.

    Measured: the truth path's first pose beyond 1 m of the start lies at -0.028 rad, beyond 2 m at -0.041
    rad (the vehicle turns right: GT heading -0.025 / -0.076 rad there).  The tolerance 0.15 rad covers that
    turn and GT's heading scatter about the direction of motion (90 % under 0.048 rad); without the pi
    correction of GT's heading the same points lie at pi - 0.03."""
    P = plaza.truth_poses
    assert plaza.truth_frame == "start" and P.shape == (4091, 3)
    np.testing.assert_array_equal(P[0], [0.0, 0.0, 0.0])
    r = np.hypot(P[:, 0], P[:, 1])
    for metres in (1.0, 2.0):
        k = int(np.argmax(r > metres))
        assert abs(math.atan2(P[k, 1], P[k, 0])) < 0.15 and abs(P[k, 2]) < 0.15, (metres, P[k])
    # direction of motion = heading along the whole path (GT steps longer than 5 cm)
    d = np.diff(P[:, :2], axis=0)
    moving = np.hypot(d[:, 0], d[:, 1]) > 0.05
    err = _wrap(np.arctan2(d[moving, 1], d[moving, 0]) - P[:-1][moving, 2])
    assert moving.sum() > 3000 and np.median(np.abs(err)) < 0.05
    # the DR heading changes are the truth's with a per-row bias (measured: median -6.4e-4 rad, sd 3.1e-4), the
    # DR distances the truth's steps (measured: all but 2 of 4,090 within 2 mm, the worst 3.5 mm): the odometry
    # convention (translate, then turn) and the frame agree
    dth = np.diff(np.unwrap(P[:, 2]))
    assert np.corrcoef(dth, plaza.odometry[:, 2])[0, 1] > 0.99
    assert -1e-3 < np.median(plaza.odometry[:, 2] - dth) < 0
    np.testing.assert_allclose(np.hypot(d[:, 0], d[:, 1]), plaza.odometry[:, 1], atol=5e-3)


@needs_plaza
def test_plaza2_truth_beacons_agree_with_the_ranges(plaza):
    """Range minus the truth distance (pose at the range's step to its beacon), over all 1,816 ranges.

    Measured: median 2.80 m LONG (the README: biased radios; per beacon 1.9 / 3.3 / 3.8 / 3.3 m), 96.4 % within
    3 m of that median, 88.2 % within 5 m of the truth distance.  A frame error (the beacons not moved with the
    path) would scatter these over tens of metres."""
    log = plaza
    mat = scipy.io.loadmat(PLAZA / "Plaza2_.mat")
    d = np.hypot(*(log.truth_poses[log.step, :2] - log.truth_sensors[log.sensor]).T)
    # a rigid transform: distances equal those in GT / TL's own frame
    tl = {int(row[0]): row[1:3] for row in mat["TL"]}
    raw = np.hypot(*(mat["GT"][log.step, 1:3] - np.array([tl[int(s)] for s in np.array(log.sensor_ids)[log.sensor]])).T)
    np.testing.assert_allclose(d, raw, rtol=0, atol=1e-9)
    e = log.z[:, 0] - d
    med = float(np.median(e))
    assert 2.0 < med < 3.5, med
    assert np.mean(np.abs(e - med) < 3.0) > 0.95
    assert np.mean(np.abs(e) < 5.0) > 0.85


@needs_plaza
def test_plaza_config_section_builds_the_log():
    cfg = resolve_config({"data": {"plaza": {"path": str(PLAZA), "name": "Plaza2"}}})
    assert cfg["data"]["source"] == "plaza" and cfg["data"]["plaza"]["max_speed"] is None
    log = file_log(cfg)
    assert log.kind == "range" and log.n_steps == 4090 and log.truth_poses is not None


# ------------------------------------------------------------------------------------------- Plaza, small files
N = 20  # DR rows: 0.1 s apart, 0.35 m and a 0.01 rad left turn each


def _dr_lines():
    return [f"{10 + 0.1 * (i + 1):.6f}\t0.35\t0.01" for i in range(N)]


def _td_lines():
    return [f"{10 + 0.1 * i + 0.05:.6f}\t2\t{b}\t{5.0 + i:.3f}" for i, b in enumerate([1, 0, 1, 0, 1, 7, 0, 1])]


def _true_path():
    """The small log's true path in the start frame: straight along +x, turning left 0.01 rad a row."""
    P = np.zeros((N + 1, 3))
    for i in range(N):
        P[i + 1] = P[i, 0] + 0.35 * math.cos(P[i, 2]), P[i, 1] + 0.35 * math.sin(P[i, 2]), P[i, 2] + 0.01
    return P


def _write_plaza(folder, dr=None, td=None, gt=None, tl=None, mat=True):
    folder.mkdir(exist_ok=True)
    (folder / "P_DR.txt").write_text("\n".join(_dr_lines() if dr is None else dr) + "\n")
    (folder / "P_TD.txt").write_text("\n".join(_td_lines() if td is None else td) + "\n")
    if mat:
        phi, x0 = 2.0, np.array([30.0, -5.0])  # a world frame: rotated by 2 rad, shifted; GT heading points back
        P, R = _true_path(), np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        times = np.concatenate([[10.0], 10 + 0.1 * np.arange(1, N + 1)])
        world = np.column_stack([times, P[:, :2] @ R.T + x0, _wrap(P[:, 2] + phi - np.pi)])
        beacons = np.array([[1, 4.0, 3.0], [0, -2.0, 6.0], [7, 1.0, -1.0]])
        tlw = np.column_stack([beacons[:, 0], beacons[:, 1:] @ R.T + x0])
        scipy.io.savemat(folder / "P_.mat", {"GT": world if gt is None else gt, "TL": tlw if tl is None else tl})
    return folder


def test_plaza_small_log_attachment_frame_and_notes(tmp_path):
    log = load_plaza(_write_plaza(tmp_path), "P")
    assert log.n_steps == N and log.n_sightings == 8 and log.sensor_ids == ("1", "0", "7")
    np.testing.assert_array_equal(log.step, [1, 2, 3, 4, 5, 6, 7, 8])  # 10.05 -> row 0 (10.1) -> pose 1, ...
    np.testing.assert_allclose(log.pose_times, np.concatenate([[10.0], 10 + 0.1 * np.arange(1, N + 1)]), atol=1e-9)
    np.testing.assert_allclose(log.truth_poses, _true_path(), atol=1e-9)
    np.testing.assert_allclose(log.truth_sensors, [[4.0, 3.0], [-2.0, 6.0], [1.0, -1.0]], atol=1e-9)
    assert log.notes["sensors_sighted_once"] == ["7"]  # kept, and counted
    bare = load_plaza(_write_plaza(tmp_path / "bare", mat=False), "P")
    assert bare.truth_poses is None and bare.truth_sensors is None and bare.n_sightings == 8
    one = load_plaza(_write_plaza(tmp_path / "one", dr=["10.1\t0.35\t0.01"], td=["10.1\t2\t4\t3.0"], mat=False), "P")
    assert one.n_steps == 1 and np.array_equal(one.step, [1]) and np.array_equal(one.pose_times, [10.1, 10.1])


def test_plaza_ranges_outside_the_odometry_are_dropped_and_counted(tmp_path):
    td = ["9.000\t2\t1\t5.0"] + _td_lines() + ["12.5\t2\t0\t4.0", "13.0\t2\t1\t4.0"]
    log = load_plaza(_write_plaza(tmp_path, td=td), "P")
    assert log.dropped == {"before_first_pose": 1, "after_last_odometry": 2} and log.n_sightings == 8


def _edit(lines, k, text):
    out = list(lines)
    out[k] = text
    return out


PLAZA_BAD = [  # (DR lines, TD lines, extra .mat arrays, message pieces)
    (None, _edit(_td_lines(), 2, "10.25\t2\t1\t0.0"), {}, ["P_TD.txt", "line 3", "'range'", "> 0"]),
    (None, _edit(_td_lines(), 2, "10.25\t2\t1\t-3.5"), {}, ["P_TD.txt", "line 3", "'range'", "> 0"]),
    (None, _edit(_td_lines(), 2, "10.25\t2\t1\tnan"), {}, ["P_TD.txt", "line 3", "'range'", "not finite"]),
    (None, _edit(_td_lines(), 2, "10.25\t2\t1\tinf"), {}, ["P_TD.txt", "line 3", "'range'", "not finite"]),
    (None, _edit(_td_lines(), 4, "10.45\t2\t1"), {}, ["P_TD.txt", "line 5", "3 fields, expected 4"]),
    (None, _edit(_td_lines(), 4, "10.45\t2\t1\t5\t9"), {}, ["P_TD.txt", "line 5", "5 fields, expected 4"]),
    (_edit(_dr_lines(), 6, "10.7\t0.35"), None, {}, ["P_DR.txt", "line 7", "2 fields, expected 3"]),
    (_edit(_dr_lines(), 6, "10.7\t0.35\t0.01\t1"), None, {}, ["P_DR.txt", "line 7", "4 fields, expected 3"]),
    (_edit(_dr_lines(), 6, "10.0\t0.35\t0.01"), None, {}, ["P_DR.txt", "line 7", "'time'", "earlier than line 6"]),
    (None, _edit(_td_lines(), 3, "10.0\t2\t0\t5"), {}, ["P_TD.txt", "line 4", "'time'", "earlier than line 3"]),
    (_edit(_dr_lines(), 1, "10.2\tfast\t0.01"), None, {}, ["P_DR.txt", "line 2", "'distance'", "not a number"]),
    (None, _edit(_td_lines(), 0, "10.05\t2\tB\t5"), {}, ["P_TD.txt", "line 1", "'beacon'", "not an integer"]),
    (None, _edit(_td_lines(), 0, "10.05\t2\t1.5\t5"), {}, ["P_TD.txt", "line 1", "'beacon'", "not an integer"]),
    (_edit(_dr_lines(), 3, "10.4\t0.35\t45.0"), None, {}, ["P_DR.txt", "line 4", "'heading_change'", "degrees?"]),
    (
        _edit(_dr_lines(), 9, "11.0\t1e9\t0.01"),
        None,
        {},
        ["P_DR.txt", "line 10", "'distance'", "longer than the robot could move", "35 m/s", "max_speed"],
    ),
    (None, ["30.0\t2\t1\t5.0"], {}, ["P_TD.txt", "line 1", "first range", "after the last odometry row", "P_DR.txt"]),
    (None, ["1.0\t2\t1\t5.0"], {}, ["P_TD.txt", "no range within the odometry's times"]),
    (None, None, {"GT": np.zeros((N, 4))}, ["P_.mat", "GT has shape (20, 4)", "(21, 4)"]),
    (None, None, {"GT": np.column_stack([np.arange(N + 1.0), np.zeros((N + 1, 3))])}, ["P_.mat", "GT row 1"]),
    (None, None, {"TL": np.array([[1, 0, 0], [0, 1, 1]])}, ["P_.mat", "no row for beacon(s) ['7']"]),
    (None, None, {"TL": np.array([[1, 0, 0], [0, 1, 1], [1, 2, 2], [7, 0, 0]])}, ["TL row 3", "repeated"]),
]


@pytest.mark.parametrize("dr,td,mat,pieces", PLAZA_BAD, ids=[f"plaza-{i}" for i in range(len(PLAZA_BAD))])
def test_plaza_bad_input_names_file_line_and_field(tmp_path, dr, td, mat, pieces):
    folder = _write_plaza(tmp_path, dr=dr, td=td, **{k.lower(): v for k, v in mat.items()})
    with pytest.raises(ValueError) as e:
        load_plaza(folder, "P")
    msg = str(e.value)
    assert "\n" not in msg
    for piece in pieces:
        assert piece in msg, (piece, msg)


def test_plaza_speed_bound_is_derived_and_relaxed_by_a_key(tmp_path):
    dr = _edit(_dr_lines(), 9, "11.0\t2.0\t0.01")  # 20 m/s: 5.7 x the others' 3.5 m/s, under the bound 35 m/s
    assert load_plaza(_write_plaza(tmp_path, dr=dr, mat=False), "P").odometry[9, 1] == 2.0
    dr = _edit(_dr_lines(), 9, "11.0\t5.0\t0.01")  # 50 m/s: beyond it
    folder = _write_plaza(tmp_path, dr=dr, mat=False)
    with pytest.raises(ValueError, match=r"line 10: field 'distance'.* 10 x the log's 99th-percentile speed 3\.5 m/s"):
        load_plaza(folder, "P")
    assert load_plaza(folder, "P", max_speed=60.0).odometry[9, 1] == 5.0
    assert load_plaza(folder, "P", max_speed=math.inf).n_steps == N
    with pytest.raises(ValueError, match=r"line 1: .*the bound 1 m/s given"):
        load_plaza(folder, "P", max_speed=1.0)
    cfg = resolve_config({"data": {"plaza": {"path": str(folder), "name": "P", "max_speed": float("inf")}}})
    assert file_log(cfg).odometry[9, 1] == 5.0


def test_plaza_bad_arguments_and_missing_files(tmp_path):
    with pytest.raises(ValueError, match="Plaza log folder not found"):
        load_plaza(tmp_path / "nope")
    folder = _write_plaza(tmp_path)
    with pytest.raises(ValueError, match="Plaza2_DR.txt: file not found"):
        load_plaza(folder)
    for name in ("", "../P", 3):
        with pytest.raises(ValueError, match="name must be"):
            load_plaza(folder, name)
    for v in (0, -1.0, "fast", True, float("nan")):
        with pytest.raises(ValueError, match="max_speed must be"):
            load_plaza(folder, "P", max_speed=v)
    (folder / "P_.mat").write_bytes(b"not a mat file")
    with pytest.raises(ValueError, match="P_.mat: not a readable MATLAB file"):
        load_plaza(folder, "P")
    scipy.io.savemat(folder / "P_.mat", {"GT": np.zeros((N + 1, 4))})
    with pytest.raises(ValueError, match=r"P_.mat: no variable \['TL'\]"):
        load_plaza(folder, "P")


def test_plaza_config_keys_are_checked():
    for data, piece in [
        ({"plaza": {"path": "x", "nmae": "P"}}, "unknown key 'data.plaza.nmae'"),
        ({"plaza": {"name": "P"}}, "data.plaza needs 'path'"),
        ({"plaza": {"path": "x", "max_speed": 0}}, "data.plaza.max_speed must be"),
        ({"plaza": {"path": "x"}, "folder": "y"}, "several sources"),
        ({"plaza": {"path": "x"}, "folder_max_step": 3.0}, "folder_max_step applies to data.folder only"),
    ]:
        with pytest.raises(ConfigError, match=piece):
            resolve_config({"data": data})


# --------------------------------------------------------------------------------------- generic folder, range
def _range_log(seed=3):
    rb = simulate_robot(n_sensors=5, n_steps=25, kind="range_bearing", seed=seed)
    return RobotLog(
        odometry=rb.odometry,
        step=rb.step,
        sensor=rb.sensor,
        z=rb.z[:, :1].copy(),
        kind="range",
        sensor_ids=rb.sensor_ids,
        truth_sensors=rb.truth_sensors,
        truth_poses=rb.truth_poses,
    )


def test_folder_range_round_trip_is_bit_for_bit(tmp_path):
    log = _range_log()
    save_robot_folder(log, tmp_path)
    assert (tmp_path / "sightings.csv").read_text().splitlines()[0] == "step,sensor,range"
    back = load_robot_folder(tmp_path, truth_frame="start")
    assert back.kind == "range" and back.z.shape == (log.n_sightings, 1)
    for f in ("odometry", "step", "sensor", "z", "truth_sensors", "truth_poses"):
        assert np.array_equal(getattr(back, f), getattr(log, f)), f
    assert back.sensor_ids == tuple(map(str, log.sensor_ids))
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    save_robot_folder(back, tmp_path)  # and back again: the same bytes
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_folder_sensor_sighted_once_is_kept_and_counted(tmp_path):
    (tmp_path / "odometry.csv").write_text("step,rotation,translation\n1,0,1\n2,0,1\n")
    (tmp_path / "sightings.csv").write_text("step,sensor,range\n0,a,2.0\n1,b,1.5\n2,a,1.0\n")
    log = load_robot_folder(tmp_path)
    assert log.kind == "range" and log.sensor_ids == ("a", "b") and log.notes == {"sensors_sighted_once": ["b"]}


ODO = "step,rotation,translation\n" + "".join(f"{t},0.1,1.0\n" for t in range(1, 6))
FOLDER_BAD = [  # (file, content, message pieces); the other file as in ODO / a good range sightings.csv
    ("sightings.csv", "step,sensor,range\n0,a,1\n2,a,0\n", ["sightings.csv", "line 3", "'range'", "> 0"]),
    ("sightings.csv", "step,sensor,range\n0,a,-2\n", ["line 2", "'range'", "> 0"]),
    ("sightings.csv", "step,sensor,range\n0,a,nan\n", ["line 2", "'range'", "not finite"]),
    ("sightings.csv", "step,sensor,range\n0,a,1,2\n", ["line 2", "4 fields, the header has 3"]),
    ("sightings.csv", "step,sensor,range\n0,a\n", ["line 2", "2 fields, the header has 3"]),
    ("sightings.csv", "step,sensor,range\n0,a,1e\n", ["line 2", "'range'", "not a number"]),
    ("sightings.csv", "step,sensor,range\n3,a,1\n1,a,1\n", ["line 3", "'step'", "non-decreasing"]),
    ("sightings.csv", "step,sensor,range,bearing\n0,0,0.5266,194.1\n", ["line 2", "'bearing'", "degrees?"]),
    ("sightings.csv", "step,sensor,range,bearing\n0,0,0.5,-6.3\n", ["line 2", "'bearing'", "2 pi"]),
    ("sightings.csv", "step,sensor,dx,dy,dtheta\n0,0,0.5,1,90\n", ["line 2", "'dtheta'", "degrees?"]),
    (
        "odometry.csv",
        "step,rotation,translation\n1,0.1,1.0\n2,0.1,1.0\n3,0.1,1e9\n4,0.1,1.0\n5,0.1,1.0\n",
        ["odometry.csv", "line 4", "'translation'", "longer than the robot could move", "100 m", "max_step"],
    ),
    ("odometry.csv", "step,rotation,translation\n1,0.1,1.0\n2,0.1,1.0,3\n", ["line 3", "4 fields"]),
]


@pytest.mark.parametrize("name,content,pieces", FOLDER_BAD, ids=[f"folder-{i}" for i in range(len(FOLDER_BAD))])
def test_folder_bad_input_names_file_line_and_field(tmp_path, name, content, pieces):
    (tmp_path / "odometry.csv").write_text(ODO)
    (tmp_path / "sightings.csv").write_text("step,sensor,range\n0,a,1\n2,b,2\n5,a,1.5\n")
    load_robot_folder(tmp_path)  # the good folder loads
    (tmp_path / name).write_text(content)
    with pytest.raises(ValueError) as e:
        load_robot_folder(tmp_path)
    msg = str(e.value)
    assert "\n" not in msg
    for piece in pieces:
        assert piece in msg, (piece, msg)


def test_folder_step_bound_is_derived_and_relaxed_by_a_key(tmp_path):
    (tmp_path / "sightings.csv").write_text("step,sensor,range\n0,a,1\n5,a,1.5\n")
    (tmp_path / "odometry.csv").write_text(ODO.replace("3,0.1,1.0", "3,0.1,90.0"))  # 90 x the others: plausible
    assert load_robot_folder(tmp_path).odometry[2, 1] == 90.0
    (tmp_path / "odometry.csv").write_text(ODO.replace("3,0.1,1.0", "3,0.1,150.0"))
    with pytest.raises(
        ValueError, match=r"line 4: field 'translation'.*100 x the log's 99th-percentile step 1 m = 100 m"
    ):
        load_robot_folder(tmp_path)
    assert load_robot_folder(tmp_path, max_step=200.0).odometry[2, 1] == 150.0
    assert load_robot_folder(tmp_path, max_step=math.inf).n_steps == 5
    with pytest.raises(ValueError, match=r"the bound 0\.5 m given"):
        load_robot_folder(tmp_path, max_step=0.5)
    with pytest.raises(ValueError, match="max_step must be"):
        load_robot_folder(tmp_path, max_step=-1)
    cfg = resolve_config({"data": {"folder": str(tmp_path), "folder_max_step": 200.0}})
    assert file_log(cfg).odometry[2, 1] == 150.0


@pytest.mark.parametrize("kind", ["relative_pose", "range_bearing"])
def test_folder_step_bound_passes_simulated_logs(tmp_path, kind):
    log = simulate_robot(n_sensors=6, n_steps=200, kind=kind, seed=1)
    save_robot_folder(log, tmp_path)
    assert load_robot_folder(tmp_path).n_steps == 200


def test_robot_log_pose_times_and_notes_are_validated():
    log = _range_log()
    T = log.n_steps
    ok = RobotLog(**{**_fields(log), "pose_times": np.arange(T + 1.0), "notes": {"x": 1}})
    assert ok.first(3).pose_times.shape == (ok.first(3).n_steps + 1,) and ok.first(3).notes == {"x": 1}
    for times, piece in [
        (np.arange(T + 0.0), f"shape \\({T + 1},\\)"),
        (np.r_[np.arange(T + 0.0), np.nan], "non-finite"),
        (np.r_[np.arange(T + 0.0), 0.5], f"pose {T} at 0.5 after"),
    ]:
        with pytest.raises(ValueError, match=piece):
            RobotLog(**{**_fields(log), "pose_times": times})
    with pytest.raises(ValueError, match="notes must be a dict"):
        RobotLog(**{**_fields(log), "notes": ["b"]})


def _fields(log):
    return {f: getattr(log, f) for f in ("odometry", "step", "sensor", "z", "kind", "sensor_ids")}
