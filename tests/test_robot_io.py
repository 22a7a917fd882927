"""Robot log files: the generic CSV folder format (sensorcal_jax.io.robot_files) and the MRCLAM loader
(sensorcal_jax.io.mrclam) on the real data in /work/shared (skipped when it is not there)."""

import math
import shutil

import numpy as np
import pytest
from mrclam_data import MRCLAM
from mrclam_data import needs_mrclam as needs_data

from sensorcal_jax.io.mrclam import MRCLAM_NOISE, SWAPPED, _relative_odometry, integrate_unicycle, load_mrclam
from sensorcal_jax.io.robot import RobotLog
from sensorcal_jax.io.robot_files import load_robot_folder, save_robot_folder
from sensorcal_jax.models.robot import NoiseModel
from sensorcal_jax.sim.robot import simulate_robot

FIELDS = ("odometry", "step", "sensor", "z", "truth_sensors", "truth_poses")
ROBOT_BARCODES = {5, 14, 41, 32, 23}


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _same(a: RobotLog, b: RobotLog):
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert (x is None) == (y is None), f
        if x is not None:
            assert np.array_equal(x, y) and np.asarray(x).dtype.kind == np.asarray(y).dtype.kind, f
    assert a.kind == b.kind and tuple(map(str, a.sensor_ids)) == b.sensor_ids


# ----------------------------------------------------------------------------------------------- folder format
@pytest.mark.parametrize("kind", ["relative_pose", "range_bearing"])
def test_folder_round_trip_is_exact(tmp_path, kind):
    log = simulate_robot(n_sensors=7, n_steps=30, kind=kind, seed=4)
    save_robot_folder(log, tmp_path / "log")
    back = load_robot_folder(tmp_path / "log", noise=log.noise, truth_frame="start")
    _same(log, back)
    assert back.noise == log.noise and back.truth_frame == "start"
    assert load_robot_folder(tmp_path / "log").truth_frame == "other"  # the default: score after alignment


def test_folder_round_trip_three_component_odometry_oriented_truth_and_no_truth(tmp_path):
    rng = np.random.default_rng(0)
    log = RobotLog(
        odometry=rng.normal(size=(4, 3)) * [1, 1e-7, 1e-300],
        step=np.array([0, 0, 2, 4]),
        sensor=np.array([0, 1, 0, 2]),
        z=rng.normal(size=(4, 3)),
        kind="relative_pose",
        sensor_ids=("b, with comma", 7, "a"),
        truth_sensors=rng.normal(size=(3, 3)) * 1e5,
    )
    save_robot_folder(log, tmp_path)
    _same(log, load_robot_folder(tmp_path))
    bare = RobotLog(
        odometry=log.odometry, step=log.step, sensor=log.sensor, z=log.z, kind=log.kind, sensor_ids=log.sensor_ids
    )
    save_robot_folder(bare, tmp_path)  # the stale truth file goes, so the folder reads back as `bare`
    assert not (tmp_path / "truth_sensors.csv").exists()
    _same(bare, load_robot_folder(tmp_path))


def test_folder_sensor_numbering_is_first_sighting(tmp_path):
    log = RobotLog(
        odometry=np.ones((2, 2)),
        step=np.array([0, 1, 2]),
        sensor=np.array([1, 0, 1]),
        z=np.ones((3, 2)),
        kind="range_bearing",
        sensor_ids=("x", "y"),
        truth_sensors=np.eye(2),
    )
    save_robot_folder(log, tmp_path)
    back = load_robot_folder(tmp_path)
    assert back.sensor_ids == ("y", "x") and np.array_equal(back.sensor, [0, 1, 0])
    np.testing.assert_array_equal(back.truth_sensors, np.eye(2)[::-1])


def test_folder_tolerates_spaces_and_blank_lines(tmp_path):
    (tmp_path / "odometry.csv").write_text("translation , step, rotation\n\n 1.5, 1, 0.25\n2.0,2,-0.5\n\n")
    (tmp_path / "sightings.csv").write_text("step,sensor,range,bearing\n0, s1 ,2.0,0.1\n2,s2,1.0,-0.1\n")
    log = load_robot_folder(tmp_path, noise=NoiseModel())
    np.testing.assert_array_equal(log.odometry, [[0.25, 1.5], [-0.5, 2.0]])
    assert log.sensor_ids == ("s1", "s2") and np.array_equal(log.step, [0, 2])


GOOD = {
    "odometry.csv": "step,rotation,translation\n1,0.1,1.0\n2,0.2,1.0\n3,0.3,1.0\n",
    "sightings.csv": "step,sensor,range,bearing\n0,a,1.0,0.1\n1,b,2.0,0.2\n1,a,1.5,0.0\n3,c,1.0,0.3\n",
    "truth_sensors.csv": "sensor,x,y\na,0,0\nb,1,0\nc,2,0\n",
}

BAD = [  # (file, replaced content, message pieces)
    ("odometry.csv", None, ["odometry.csv", "file not found"]),
    ("sightings.csv", None, ["sightings.csv", "file not found"]),
    ("odometry.csv", "", ["odometry.csv", "empty file"]),
    ("sightings.csv", "\n\n", ["sightings.csv", "empty file"]),
    ("odometry.csv", "step,rotation,translation\n", ["odometry.csv", "no data rows"]),
    ("odometry.csv", "step,rotation,translation,speed\n1,0,1,2\n", ["line 1", "unknown column", "speed"]),
    ("odometry.csv", "step,rotation\n1,0\n", ["odometry.csv", "line 1", "missing column", "translation"]),
    ("odometry.csv", "step,rotation,rotation,translation\n1,0,0,1\n", ["line 1", "repeated column"]),
    ("odometry.csv", "step,rotation,translation\n1,0.1,1.0\n2,0.2\n", ["odometry.csv", "line 3", "2 fields"]),
    ("odometry.csv", "step,rotation,translation\n1,0.1,1.0\n2,abc,1.0\n", ["line 3", "'rotation'", "not a number"]),
    ("odometry.csv", "step,rotation,translation\n1,0.1,nan\n", ["line 2", "'translation'", "not finite"]),
    ("odometry.csv", "step,rotation,translation\n1,inf,1\n", ["line 2", "'rotation'", "not finite"]),
    ("odometry.csv", "step,rotation,translation\n1.0,0.1,1\n", ["line 2", "'step'", "not an integer"]),
    ("odometry.csv", "step,rotation,translation\n2,0.1,1\n", ["line 2", "'step'", "expected 1"]),
    ("odometry.csv", "step,rotation,translation\n1,0,1\n3,0,1\n2,0,1\n", ["line 3", "'step'", "expected 2"]),
    ("odometry.csv", "step,rotation,translation\n1,0,1\n1,0,1\n", ["line 3", "'step'", "expected 2"]),
    ("sightings.csv", "step,sensor,range,bearing,dtheta\n0,a,1,0,0\n", ["sightings.csv", "unknown column", "dtheta"]),
    ("sightings.csv", "step,sensor,dx,dy\n0,a,1,0\n", ["sightings.csv", "missing column"]),
    ("sightings.csv", "step,sensor,range,bearing\n0,a,1,0\n2,b,1,0\n1,c,1,0\n", ["line 4", "'step'", "non-decreasing"]),
    ("sightings.csv", "step,sensor,range,bearing\n0,a,1,0\n4,b,1,0\n", ["line 3", "'step'", "0..3"]),
    ("sightings.csv", "step,sensor,range,bearing\n-1,a,1,0\n", ["line 2", "'step'", "0..3"]),
    ("sightings.csv", "step,sensor,range,bearing\n0,a,0.0,0\n", ["line 2", "'range'", "> 0"]),
    ("sightings.csv", "step,sensor,range,bearing\n0,,1.0,0\n", ["line 2", "'sensor'", "empty"]),
    ("sightings.csv", "step,sensor,dx,dy,dtheta\n0,a,1,x,0\n", ["line 2", "'dy'", "not a number"]),
    (
        "truth_sensors.csv",
        "sensor,x,y\na,0,0\nb,1,0\nc,2,0\nd,3,0\n",
        ["truth_sensors.csv", "line 5", "'sensor'", "'d'"],
    ),
    ("truth_sensors.csv", "sensor,x,y\na,0,0\nb,1,0\na,2,0\n", ["line 4", "repeated", "line 2"]),
    ("truth_sensors.csv", "sensor,x,y\na,0,0\n", ["truth_sensors.csv", "['b', 'c']"]),
    ("truth_sensors.csv", "sensor,x,y\na,0,0\nb,1,-inf\nc,2,0\n", ["line 3", "'y'", "not finite"]),
    ("truth_sensors.csv", "sensor,x,z\na,0,0\n", ["truth_sensors.csv", "unknown column", "'z'"]),
    ("truth_poses.csv", "step,x,y,theta\n0,0,0,0\n1,0,0,0\n", ["truth_poses.csv", "2 poses", "T + 1 = 4"]),
    ("truth_poses.csv", "step,x,y,theta\n1,0,0,0\n", ["truth_poses.csv", "line 2", "expected 0"]),
    ("odometry.csv", b"step,rotation,translation\n1,\xff\xfe,1\n", ["odometry.csv"]),
]


@pytest.mark.parametrize("name,content,pieces", BAD, ids=[f"{b[0]}-{i}" for i, b in enumerate(BAD)])
def test_folder_bad_input_names_file_line_and_field(tmp_path, name, content, pieces):
    for f, text in GOOD.items():
        (tmp_path / f).write_text(text)
    load_robot_folder(tmp_path)  # the good folder loads
    if content is None:
        (tmp_path / name).unlink()
    elif isinstance(content, bytes):
        (tmp_path / name).write_bytes(content)
    else:
        (tmp_path / name).write_text(content)
    with pytest.raises(ValueError) as e:
        load_robot_folder(tmp_path)
    for piece in pieces:
        assert piece in str(e.value), (piece, str(e.value))


def test_folder_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="folder not found"):
        load_robot_folder(tmp_path / "nope")
    for f, text in GOOD.items():
        (tmp_path / f).write_text(text)
    with pytest.raises(ValueError, match="noise"):
        load_robot_folder(tmp_path, noise="moderate")
    with pytest.raises(ValueError, match="truth_frame"):
        load_robot_folder(tmp_path, truth_frame="world")
    log = load_robot_folder(tmp_path)
    with pytest.raises(ValueError, match="sensor_ids"):
        save_robot_folder(RobotLog(log.odometry, log.step, log.sensor, log.z, log.kind, (" a", "b", "c")), tmp_path)


# ------------------------------------------------------------------------------------------ unicycle integration
def _unicycle_reference(cmd_t, v, w, times):
    """Plain loops: walk the commands in order, exact arc per constant piece (straight line when w == 0)."""
    x = y = th = 0.0
    out, t = [(0.0, 0.0, 0.0)], times[0]
    for target in times[1:]:
        while t < target:
            i = max(k for k in range(len(cmd_t)) if cmd_t[k] <= t)
            end = min(target, cmd_t[i + 1]) if i + 1 < len(cmd_t) else target
            dt = end - t
            if abs(w[i]) < 1e-6:  # straight (the arc formula cancels badly here); error < v dt^2 |w| / 2
                x, y = x + v[i] * dt * math.cos(th), y + v[i] * dt * math.sin(th)
            else:
                x += v[i] / w[i] * (math.sin(th + w[i] * dt) - math.sin(th))
                y -= v[i] / w[i] * (math.cos(th + w[i] * dt) - math.cos(th))
            th, t = th + w[i] * dt, end
        out.append((x, y, th))
    return np.array(out)


def test_integrate_unicycle_matches_the_loop_reference_and_fine_euler():
    rng = np.random.default_rng(3)
    cmd_t = np.cumsum(rng.uniform(0.005, 0.03, 300))
    v, w = rng.uniform(-0.1, 0.3, 300), rng.uniform(-1, 1, 300)
    w[::7], w[3::7] = 0.0, 1e-12  # straight pieces and the w -> 0 limit
    times = np.sort(np.concatenate([rng.uniform(cmd_t[0], cmd_t[-1], 40), cmd_t[[5, 6]], [cmd_t[0]]]))
    got = integrate_unicycle(cmd_t, v, w, times)
    np.testing.assert_allclose(got, _unicycle_reference(cmd_t, v, w, times), rtol=0, atol=1e-10)
    # independent of the arc formula: forward Euler on a 1e-5 s grid (error O(v w dt * duration) ~ 1e-5)
    grid = np.arange(times[0], times[-1], 1e-5)
    i = np.searchsorted(cmd_t, grid, side="right") - 1
    th = np.concatenate([[0.0], np.cumsum(w[i] * 1e-5)])
    x = np.concatenate([[0.0], np.cumsum(v[i] * np.cos(th[:-1]) * 1e-5)])
    k = np.minimum(np.searchsorted(grid, times), len(grid))
    np.testing.assert_allclose(got[:, 0], x[k], atol=2e-4)
    np.testing.assert_allclose(got[:, 2], th[k], atol=2e-4)


def test_relative_odometry_composes_back_to_the_poses():
    rng = np.random.default_rng(1)
    poses = np.cumsum(rng.normal(size=(30, 3)), axis=0)
    poses[0] = 0.0
    poses[5] = poses[4]  # a pose that did not move: rotation 0, rotation2 the full turn
    u = _relative_odometry(poses)
    assert u[4, 0] == 0.0 and u[4, 1] == 0.0
    back = _compose(u)
    np.testing.assert_allclose(back[:, :2], poses[:, :2], atol=1e-9)
    np.testing.assert_allclose(_wrap(back[:, 2] - poses[:, 2]), 0, atol=1e-9)


def _compose(u):
    s = np.zeros((len(u) + 1, 3))
    for t, (r1, tr, r2) in enumerate(u):
        h = s[t, 2] + r1
        s[t + 1] = (s[t, 0] + tr * math.cos(h), s[t, 1] + tr * math.sin(h), h + r2)
    return s


# ------------------------------------------------------------------------------------------------- MRCLAM data
def _kabsch_rmse(a, b):
    ca, cb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    R = Vt.T @ np.diag([1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    return float(np.sqrt(np.mean(np.sum(((a - ca) @ R.T + cb - b) ** 2, axis=1))))


def _dead_reckoning_map(log, bearing_sign=1.0):
    """Per-landmark mean of the sightings put in the world by the integrated odometry."""
    s = _compose(log.odometry)[log.step]
    a = s[:, 2] + bearing_sign * log.z[:, 1]
    pts = s[:, :2] + log.z[:, :1] * np.stack([np.cos(a), np.sin(a)], 1)
    return np.array([pts[log.sensor == j].mean(0) for j in range(log.n_sensors)])


@pytest.fixture(scope="module")
def robot1():
    return load_mrclam(MRCLAM, robot=1, max_sightings=300)


@needs_data
def test_mrclam_robot1_first_300_sightings(robot1):
    log = robot1
    raw = np.loadtxt(MRCLAM / "Robot1_Measurement.dat")
    landmark = ~np.isin(raw[:, 1].astype(int), list(ROBOT_BARCODES))
    assert log.n_sightings == 300 and log.kind == "range_bearing" and log.odometry.shape[1] == 3
    assert log.n_steps + 1 == 239 == len(np.unique(raw[landmark][:300, 0]))  # the data README's 239 poses
    # sightings share a pose exactly when they share a time stamp
    assert np.array_equal(log.step, np.unique(raw[landmark][:300, 0], return_inverse=True)[1])
    assert log.n_sensors == 11 and set(log.sensor_ids) <= {str(s) for s in range(6, 21)}
    assert log.dropped["other_robot"] == int((~landmark).sum()) > 0
    assert log.dropped["unknown_barcode"] == 0 and log.dropped["before_first_odometry"] == 0
    assert log.dropped["beyond_max_sightings"] == int(landmark.sum()) - 300
    np.testing.assert_array_equal(log.z, raw[landmark][:300, 2:4])
    assert log.step[0] == 0 and log.noise == MRCLAM_NOISE and log.truth_frame == "other"
    assert 8.0 < log.odometry[:, 1].sum() < 10.5  # path length 9.17 m
    # the 11 / 17 swap is applied to the ground truth
    gt = {int(r[0]): r[1:3] for r in np.loadtxt(MRCLAM / "Landmark_Groundtruth.dat")}
    assert SWAPPED == (11, 17) and {"11", "17"} <= set(log.sensor_ids)
    for i, sid in enumerate(log.sensor_ids):
        src = {11: 17, 17: 11}.get(int(sid), int(sid))
        np.testing.assert_array_equal(log.truth_sensors[i], gt[src])


@needs_data
def test_mrclam_dead_reckoning_map_aligns_with_the_swapped_ground_truth(robot1):
    """Integrated commands + raw sightings -> per-landmark means, rigidly aligned to the ground truth.

    Measured: 0.43 m (odometry from velocity commands drifts over the 9 m path; the worst landmark, 15,
    is seen last).  The bound 0.6 m lies between that and every convention error tried, each of which
    lands above 1 m: bearing sign flipped 1.40 m, angular rate 10 % high 1.07 m, landmarks 11 / 17 not
    swapped 2.62 m (the last two are asserted here)."""
    log = robot1
    means = _dead_reckoning_map(log)
    rmse = _kabsch_rmse(means, log.truth_sensors)
    assert rmse < 0.6, rmse
    assert _kabsch_rmse(_dead_reckoning_map(log, bearing_sign=-1.0), log.truth_sensors) > 1.0
    unswapped = log.truth_sensors.copy()
    i, j = log.sensor_ids.index("11"), log.sensor_ids.index("17")
    unswapped[[i, j]] = unswapped[[j, i]]
    assert _kabsch_rmse(means, unswapped) > 2.0
    plain = load_mrclam(MRCLAM, robot=1, max_sightings=300, swap=None)
    np.testing.assert_array_equal(plain.truth_sensors, unswapped)


@needs_data
def test_mrclam_round_trips_through_the_folder_format(robot1, tmp_path):
    save_robot_folder(robot1, tmp_path)
    _same(robot1, load_robot_folder(tmp_path, noise=MRCLAM_NOISE))


@needs_data
def test_mrclam_time_window_and_other_robots(tmp_path):
    full = load_mrclam(MRCLAM, robot=2)
    win = load_mrclam(MRCLAM, robot=2, time_window=(30.0, 90.0))
    t_first = np.loadtxt(MRCLAM / "Robot2_Odometry.dat", usecols=0)[0]
    raw = np.loadtxt(MRCLAM / "Robot2_Measurement.dat")
    rel = raw[:, 0] - t_first
    landmark = ~np.isin(raw[:, 1].astype(int), list(ROBOT_BARCODES))
    inside = landmark & (rel >= 30) & (rel <= 90)
    assert win.n_sightings == int(inside.sum()) > 0
    assert win.dropped["outside_time_window"] == full.n_sightings - win.n_sightings
    np.testing.assert_array_equal(win.z, raw[inside, 2:4])
    assert full.dropped["other_robot"] == int((~landmark).sum())


@needs_data
def test_mrclam_sightings_outside_the_odometry_are_dropped_and_counted(tmp_path):
    odo = (MRCLAM / "Robot1_Odometry.dat").read_text().splitlines(keepends=True)
    (tmp_path / "Robot1_Odometry.dat").write_text("".join(odo[:4] + odo[500:6000]))  # ~7 s to ~90 s
    for f in ("Barcodes.dat", "Landmark_Groundtruth.dat", "Robot1_Measurement.dat"):
        shutil.copy(MRCLAM / f, tmp_path / f)
    log = load_mrclam(tmp_path, robot=1)
    t = np.loadtxt(tmp_path / "Robot1_Odometry.dat", usecols=0)
    raw = np.loadtxt(MRCLAM / "Robot1_Measurement.dat")
    landmark = ~np.isin(raw[:, 1].astype(int), list(ROBOT_BARCODES))
    early, late = landmark & (raw[:, 0] < t[0]), landmark & (raw[:, 0] > t[-1])
    assert log.dropped["before_first_odometry"] == int(early.sum()) > 0
    assert log.dropped["after_last_odometry"] == int(late.sum()) > 0
    assert log.n_sightings == int(landmark.sum() - early.sum() - late.sum())


def _broken_copy(tmp_path, name=None, line=None, field=None, value=None, drop=None):
    """The data folder with its big files cut short (fast) and, in file ``name``, field ``field`` of line
    ``line`` replaced by ``value`` (removed when ``value`` is None)."""
    for f in MRCLAM.iterdir():
        if f.name == drop:
            continue
        lines = f.read_text().splitlines(keepends=True)
        lines = lines[:4000] if "Odometry" in f.name else lines[:300] if "Measurement" in f.name else lines
        if f.name == name:
            parts = lines[line - 1].split()
            parts[field : field + 1] = [] if value is None else [value]
            lines[line - 1] = " \t ".join(parts) + "\n"
        (tmp_path / f.name).write_text("".join(lines))
    return tmp_path


@needs_data
@pytest.mark.parametrize(
    "name,line,field,value,pieces",
    [
        ("Robot1_Measurement.dat", 10, 2, "abc", ["line 10", "'range'", "not a number"]),
        ("Robot1_Measurement.dat", 12, 1, "90.5", ["line 12", "'barcode'", "not an integer"]),
        ("Robot1_Measurement.dat", 20, 3, None, ["line 20", "3 fields"]),
        ("Robot1_Measurement.dat", 30, 0, "1248272270.0", ["line 30", "'time'", "earlier"]),
        ("Robot1_Measurement.dat", 31, 2, "-1.0", ["line 31", "'range'", "> 0"]),
        ("Robot1_Odometry.dat", 100, 2, "nan", ["line 100", "'angular_velocity'", "not finite"]),
        ("Robot1_Odometry.dat", 200, 0, "1248272200.0", ["line 200", "'time'", "earlier"]),
        ("Barcodes.dat", 8, 1, "xx", ["line 8", "'barcode'", "not an integer"]),
        ("Barcodes.dat", 9, 1, "72", ["line 10", "'barcode'", "72 repeated (first on line 9)"]),
        ("Landmark_Groundtruth.dat", 7, 0, "6", ["line 7", "'subject'", "6 repeated (first on line 5)"]),
        ("Landmark_Groundtruth.dat", 6, 2, "inf", ["line 6", "'y'", "not finite"]),
    ],
)
def test_mrclam_malformed_copies_name_file_and_line(tmp_path, name, line, field, value, pieces):
    folder = _broken_copy(tmp_path, name, line, field, value)
    with pytest.raises(ValueError) as e:
        load_mrclam(folder, robot=1)
    assert name in str(e.value)
    for piece in pieces:
        assert piece in str(e.value), (piece, str(e.value))


@needs_data
def test_mrclam_bad_arguments_and_missing_files(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_mrclam(tmp_path / "nope")
    for robot in (0, 6, "1", True, 1.0):
        with pytest.raises(ValueError, match="robot must be one of"):
            load_mrclam(MRCLAM, robot=robot)
    for kw in (
        {"max_sightings": 0},
        {"max_sightings": 2.5},
        {"max_sightings": "9"},
        {"time_window": (5, 1)},
        {"time_window": "x"},
        {"time_window": (0, float("inf"))},
        {"swap": (11,)},
        {"swap": (11, 11)},
        {"swap": "ab"},
        {"noise": "moderate"},
    ):
        with pytest.raises(ValueError, match=next(iter(kw))):
            load_mrclam(MRCLAM, **kw)
    with pytest.raises(ValueError, match="no row for subject 3"):
        load_mrclam(MRCLAM, swap=(3, 11))
    folder = _broken_copy(tmp_path, drop="Robot1_Measurement.dat")
    with pytest.raises(ValueError, match="Robot1_Measurement.dat: file not found"):
        load_mrclam(folder, robot=1)
    shutil.copy(MRCLAM / "Barcodes.dat", tmp_path / "Robot1_Measurement.dat")  # a file of the wrong shape
    with pytest.raises(ValueError, match="Robot1_Measurement.dat: line 5: 2 fields"):
        load_mrclam(folder, robot=1)
