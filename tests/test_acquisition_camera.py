"""Tests of the camera motion detector (sensorcal_jax.acquisition.camera).

Scenes are written as real MJPG .avi files with cv2.VideoWriter and read back
through run_camera (real cv2.VideoCapture); no mocks.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from experiments.bench_camera import benchmark_fps  # noqa: E402
from sensorcal_jax.acquisition.camera import (  # noqa: E402
    CsvSink,
    DetectorConfig,
    MotionDetector,
    is_live_source,
    run_camera,
)
from sensorcal_jax.acquisition.sink import ListSink  # noqa: E402

W, H, FPS = 160, 120, 10.0
REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- scene helpers


def texture(seed: int = 0, lo: float = 40, hi: float = 180) -> np.ndarray:
    """A smooth, varied colour background (float32 HxWx3)."""
    rng = np.random.default_rng(seed)
    coarse = rng.uniform(lo, hi, size=(H // 8, W // 8, 3)).astype(np.float32)
    return cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC).clip(lo, hi)


def blob(img: np.ndarray, x: float, y: float, r: int = 12, color=(30, 220, 60)) -> None:
    cv2.circle(img, (int(round(x)), int(round(y))), r, color, -1)


def crossing_x(t: float, t_start: float, dur: float = 1.5, r: int = 12) -> float | None:
    """x of a blob crossing left to right during [t_start, t_start + dur], else None."""
    if not t_start <= t <= t_start + dur:
        return None
    return -r + (W + 2 * r) * (t - t_start) / dur


def write_video(path: Path, n_frames: int, render, fps: float = FPS, noise: float = 3.0, seed: int = 1) -> Path:
    """render(i, t) -> float32 HxWx3 frame; Gaussian sensor noise is added."""
    rng = np.random.default_rng(seed)
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    assert wr.isOpened()
    try:
        for i in range(n_frames):
            f = render(i, i / fps)
            if noise > 0:
                f = f + noise * rng.standard_normal(size=f.shape, dtype=np.float32)
            wr.write(np.clip(f, 0, 255).astype(np.uint8))
    finally:
        wr.release()
    return path


def crossings_video(path: Path, starts: list[float], duration: float, seed: int = 0, **kw) -> Path:
    bg = texture(seed)

    def render(i, t):
        f = bg.copy()
        for s in starts:
            x = crossing_x(t, s)
            if x is not None:
                blob(f, x, H / 2)
        return f

    return write_video(path, int(duration * FPS), render, **kw)


# --------------------------------------------------------------------------- end-to-end on video files


@pytest.mark.parametrize("n, t0", [(3, 0.0), (5, 1.7e9)])
def test_n_crossings_give_n_events_at_the_right_times(tmp_path, n, t0):
    starts = [5.0 + 5.0 * k for k in range(n)]  # 3.5 s quiet gaps > quiet_s = 2
    video = crossings_video(tmp_path / "cross.avi", starts, duration=starts[-1] + 4.0)
    sink = ListSink()
    res = run_camera(video, "cam1", sink, DetectorConfig(), t0=t0)

    assert res.stopped_by == "end" and not res.live
    assert res.frames == int((starts[-1] + 4.0) * FPS)
    assert res.calibrations == 1 and res.processed == res.frames - DetectorConfig().n_calib
    assert res.t_first == pytest.approx(t0) and res.t_last == pytest.approx(t0 + (res.frames - 1) / FPS)
    assert len(res.detections) == n
    assert [e.t_detect for e in sink.events] == [d.t for d in res.detections]
    assert [e.seq for e in sink.events] == list(range(n)) == [d.seq for d in res.detections]
    for d, s in zip(res.detections, starts):
        assert 0.0 <= d.t - (t0 + s) <= 0.4, (d.t - t0, s)
        assert d.frame_index == pytest.approx((d.t - t0) * FPS, abs=1e-6)
        assert d.changed_fraction > DetectorConfig().min_area
    # Every crossing flags a plausible fraction: the blob is ~2.4 % of the view.
    assert max(d.changed_fraction for d in res.detections) < 0.2


@pytest.fixture(scope="module")
def drift_video(tmp_path_factory):
    """60 s, brightness +40 levels linearly over the video, per-pixel noise sigma 4."""
    bg = texture(3, lo=40, hi=170)
    n = int(60 * FPS)
    path = tmp_path_factory.mktemp("drift") / "drift.avi"
    return write_video(path, n, lambda i, t: bg + 40.0 * i / (n - 1), noise=4.0, seed=7)


@pytest.mark.parametrize(
    "normalize, alpha",
    [(True, 0.03), (False, 0.05), (True, 1e-4)],
    ids=["default", "tracking-only", "normalisation-only"],
)
def test_slow_lighting_drift_with_noise_gives_no_event(drift_video, normalize, alpha):
    cfg = DetectorConfig(normalize_brightness=normalize, alpha=alpha)
    res = run_camera(drift_video, "cam1", ListSink(), cfg)
    assert res.frames == 600
    assert res.detections == []


def test_drift_control_without_adaptation_does_trigger(drift_video):
    # Neither background tracking nor normalisation: the drift must show up, which
    # shows the drift video really exercises the two mechanisms above.
    cfg = DetectorConfig(normalize_brightness=False, alpha=1e-4)
    res = run_camera(drift_video, "cam1", ListSink(), cfg)
    assert len(res.detections) >= 1
    assert res.detections[0].t > 5.0  # only after the drift has accumulated


def test_uniform_background_detects_crossing_and_ignores_noise(tmp_path):
    flat = np.full((H, W, 3), 128.0, np.float32)
    grey_blob = (150, 150, 150)  # only +22 levels of contrast

    def render(i, t):
        f = flat.copy()
        x = crossing_x(t, 6.0)
        if x is not None:
            blob(f, x, H / 2, color=grey_blob)
        return f

    video = write_video(tmp_path / "flat.avi", 120, render, noise=2.0)
    res = run_camera(video, "flat", ListSink(), DetectorConfig())
    cal = res.calibration
    assert cal is not None and all(cal.floored) and not any(cal.capped)
    assert cal.threshold == (8.0, 8.0, 8.0)
    assert [round(d.t, 1) for d in res.detections] == [pytest.approx(6.1, abs=0.35)]

    quiet = write_video(tmp_path / "flat_noise.avi", 120, lambda i, t: flat, noise=2.0)
    assert run_camera(quiet, "flat", ListSink(), DetectorConfig()).detections == []


def test_lingering_jittering_blob_gives_one_event(tmp_path):
    bg = texture(5)
    rng = np.random.default_rng(11)
    jit = rng.uniform(-6, 6, size=(200, 2))

    def render(i, t):
        f = bg.copy()
        # in view for 6.5 s, jumping around, and hidden for 0.5 s (< quiet_s) once
        if 5.0 <= t < 11.5 and not 8.0 <= t < 8.5:
            blob(f, W / 2 + jit[i, 0], H / 2 + jit[i, 1], r=14)
        return f

    video = write_video(tmp_path / "linger.avi", 160, render)
    res = run_camera(video, "cam1", ListSink(), DetectorConfig())
    assert len(res.detections) == 1
    assert res.detections[0].t == pytest.approx(5.0, abs=0.15)


@pytest.mark.parametrize("gap, expected", [(1.0, 1), (3.0, 2)])
def test_quiet_gap_decides_rearming(tmp_path, gap, expected):
    starts = [5.0, 5.0 + 1.5 + gap]  # quiet_s = 2: a 1 s gap is one passage, 3 s two
    video = crossings_video(tmp_path / "gap.avi", starts, duration=starts[-1] + 4.0)
    res = run_camera(video, "cam1", ListSink(), DetectorConfig(quiet_s=2.0))
    assert len(res.detections) == expected


@pytest.mark.parametrize("relearn_s, expected", [(4.0, 2), (None, 1)])
def test_lasting_scene_change_is_relearnt(tmp_path, relearn_s, expected):
    bg = texture(8)

    def render(i, t):
        f = bg.copy()
        if t >= 5.0:  # a "door" opens and stays open
            cv2.rectangle(f, (10, 10), (40, 80), (230, 230, 230), -1)
        x = crossing_x(t, 16.0)
        if x is not None:
            blob(f, x, 100, r=10)
        return f

    video = write_video(tmp_path / "door.avi", 220, render)
    res = run_camera(video, "cam1", ListSink(), DetectorConfig(relearn_s=relearn_s))
    assert len(res.detections) == expected
    assert res.detections[0].t == pytest.approx(5.0, abs=0.15)
    if expected == 2:
        assert res.detections[1].t == pytest.approx(16.0, abs=0.4)


def test_snapshots_are_small_jpegs(tmp_path):
    starts = [4.0, 9.0]
    video = crossings_video(tmp_path / "snap.avi", starts, duration=13.0)
    snaps = tmp_path / "snaps"
    res = run_camera(video, "door-1", ListSink(), DetectorConfig(), snapshot_dir=snaps)
    assert len(res.detections) == 2
    files = sorted(p.name for p in snaps.iterdir())
    assert files == ["door-1_0.jpg", "door-1_1.jpg"]
    for d in res.detections:
        p = Path(d.snapshot)
        assert p.parent == snaps and p.stat().st_size < 15_000
        img = cv2.imread(str(p))
        assert img is not None and img.shape == (120, 160, 3)
        # the snapshot shows the blob (green dominates somewhere)
        g = img[..., 1].astype(int) - img[..., 2].astype(int)
        assert (g > 100).sum() > 50


def test_max_frames_and_stop_event(tmp_path):
    video = crossings_video(tmp_path / "v.avi", [5.0], duration=10.0)
    res = run_camera(video, "cam1", ListSink(), max_frames=30)
    assert res.frames == 30 and res.stopped_by == "max_frames" and res.processed == 5
    ev = threading.Event()
    ev.set()
    res = run_camera(video, "cam1", ListSink(), stop_event=ev)
    assert res.frames == 0 and res.stopped_by == "stop_event"


def test_live_source_that_stops_is_reopened_with_backoff(tmp_path):
    # A file treated as a live source "stops delivering" at its end: it must be
    # reopened (and the detector re-calibrated) instead of ending the run.
    video = crossings_video(tmp_path / "live.avi", [4.0], duration=6.0)
    res = run_camera(
        video,
        "cam1",
        ListSink(),
        live=True,
        max_frames=160,
        reconnect_initial_s=0.01,
        reconnect_max_s=0.02,
    )
    assert res.live and res.frames == 160 and res.stopped_by == "max_frames"
    assert res.reconnects == 2 and res.calibrations == 3
    # live time is the wall clock
    import time

    assert abs(res.t_last - time.time()) < 60


def test_source_classification():
    assert is_live_source(0) and is_live_source("1") and is_live_source("rtsp://cam/x")
    assert is_live_source("/dev/video0")
    assert not is_live_source("clip.avi") and not is_live_source(Path("clip.avi"))


# --------------------------------------------------------------------------- bad input


def test_missing_file_raises_valueerror_naming_it(tmp_path):
    p = tmp_path / "nope.avi"
    with pytest.raises(ValueError, match="nope.avi"):
        run_camera(p, "cam1", ListSink())


def test_non_video_file_raises_valueerror_naming_it(tmp_path):
    p = tmp_path / "notes.avi"
    p.write_text("this is not a video\n" * 50)
    with pytest.raises(ValueError, match="notes.avi"):
        run_camera(p, "cam1", ListSink())
    with pytest.raises(ValueError, match="not a regular file"):
        run_camera(tmp_path, "cam1", ListSink())


def test_camera_that_cannot_be_opened_raises_runtimeerror():
    with pytest.raises(RuntimeError, match="camera 97"):
        run_camera(97, "cam1", ListSink())


def test_invalid_sensor_label(tmp_path):
    with pytest.raises(ValueError, match="sensor label"):
        run_camera(tmp_path / "x.avi", "bad label", ListSink())


@pytest.mark.parametrize(
    "field, value",
    [
        ("C", 0.0),
        ("C", -1.0),
        ("C", float("nan")),
        ("alpha", 0.0),
        ("alpha", 1.0),
        ("alpha", 1.5),
        ("quiet_s", -0.1),
        ("min_area", 1.0),
        ("min_area", -0.01),
        ("min_threshold", -1.0),
        ("max_threshold", 4.0),  # below min_threshold 8
        ("n_calib", 1),
        ("n_calib", 2.5),
        ("proc_width", 4),
        ("blur_ksize", 4),
        ("confirm_frames", 0),
        ("relearn_s", 0.0),
        ("warmup_frames", -1),
        ("normalize_brightness", 1),
        ("snapshot_size", (0, 10)),
        ("snapshot_quality", 101),
    ],
)
def test_invalid_config_raises_valueerror_naming_field(field, value):
    with pytest.raises(ValueError, match=rf"DetectorConfig\.{field}\b"):
        DetectorConfig(**{field: value})


def test_detector_misuse():
    det = MotionDetector()
    frame = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(RuntimeError, match="calibrate"):
        det.process(frame, 0.0)
    with pytest.raises(ValueError, match="at least 2"):
        det.calibrate([frame])
    det.calibrate([frame, frame])
    with pytest.raises(ValueError, match="shape"):
        det.process(np.zeros((H, W + 2, 3), np.uint8), 0.0)
    with pytest.raises(ValueError, match="finite"):
        det.process(frame, float("inf"))


# --------------------------------------------------------------------------- detector units (numpy)


def _noisy(base: np.ndarray, rng, sigma: float) -> np.ndarray:
    n = sigma * rng.standard_normal(size=base.shape, dtype=np.float32)
    return np.clip(base + n, 0, 255).astype(np.uint8)


def test_threshold_floor_and_cap():
    rng = np.random.default_rng(0)
    flat = np.full((H, W, 3), 128.0)
    frames = [flat.astype(np.uint8)] * 5  # perfectly uniform: std = 0

    low = np.clip(flat + rng.integers(-3, 4, flat.shape), 0, 255).astype(np.uint8)
    no_floor = MotionDetector(DetectorConfig(min_threshold=0.0))
    cal = no_floor.calibrate(frames)
    assert cal.std == (0.0, 0.0, 0.0) and cal.threshold == (0.0, 0.0, 0.0)
    assert no_floor.process(low, 0.0) is not None  # without a floor, a flicker triggers

    det = MotionDetector(DetectorConfig())
    cal = det.calibrate(frames)
    assert cal.threshold == (8.0, 8.0, 8.0) and all(cal.floored)
    assert det.process(low, 0.0) is None  # with the floor it does not ...
    obj = flat.copy()
    cv2.circle(obj, (80, 60), 12, (150, 150, 150), -1)
    assert det.process(obj.astype(np.uint8), 0.1) is not None  # ... but an object does

    wild = [_noisy(flat, rng, 60.0) for _ in range(5)]  # e.g. exposure still settling
    cal = MotionDetector(DetectorConfig(max_threshold=30.0)).calibrate(wild)
    assert all(cal.capped) and cal.threshold == (30.0, 30.0, 30.0)
    assert all(4.5 * s > 30.0 for s in cal.std)


def test_threshold_is_C_times_std_per_channel():
    rng = np.random.default_rng(1)
    base = np.full((H, W, 3), 100.0)
    sig = np.array([6.0, 12.0, 24.0])  # per-channel noise levels
    frames = [np.clip(base + rng.normal(0, 1, base.shape) * sig, 0, 255).astype(np.uint8) for _ in range(10)]
    cfg = DetectorConfig(C=3.0, min_threshold=0.0, max_threshold=None, blur_ksize=0, proc_width=None)
    cal = MotionDetector(cfg).calibrate(frames)
    stack = np.stack(frames).astype(np.float64)
    expect = 3.0 * (stack - stack.mean(0)).reshape(-1, 3).std(0)
    np.testing.assert_allclose(cal.threshold, expect, rtol=1e-4)
    assert cal.threshold[0] < cal.threshold[1] < cal.threshold[2]


def test_global_brightness_step_is_not_motion():
    rng = np.random.default_rng(2)
    bg = texture(2, lo=60, hi=160)
    calib = [_noisy(bg, rng, 2.0) for _ in range(10)]
    step = _noisy(bg + 25.0, rng, 2.0)  # lights switched a bit brighter, nothing moved
    det = MotionDetector(DetectorConfig())
    det.calibrate(calib)
    assert det.process(step, 0.0) is None
    assert det.last_fraction < 0.005
    raw = MotionDetector(DetectorConfig(normalize_brightness=False))
    raw.calibrate(calib)
    assert raw.process(step, 0.0) is not None and raw.last_fraction > 0.9


def test_object_is_not_absorbed_while_in_view():
    rng = np.random.default_rng(3)
    bg = texture(4)
    det = MotionDetector(DetectorConfig(alpha=0.05, relearn_s=None))
    det.calibrate([_noisy(bg, rng, 2.0) for _ in range(10)])
    still = bg.copy()
    blob(still, 80, 60, r=14)
    pool = [_noisy(still, rng, 2.0) for _ in range(8)]
    events = [det.process(pool[i % 8], 0.1 * i) for i in range(300)]  # 30 s
    assert sum(e is not None for e in events) == 1
    assert det.last_fraction > 0.02 and not det.armed  # still seen after 30 s


def test_clock_stepping_back_does_not_block_rearming():
    rng = np.random.default_rng(4)
    bg = texture(6)
    det = MotionDetector(DetectorConfig(quiet_s=2.0))
    det.calibrate([_noisy(bg, rng, 2.0) for _ in range(10)])
    obj = bg.copy()
    blob(obj, 80, 60)
    assert det.process(_noisy(obj, rng, 2.0), 1000.0) is not None
    t = 900.0  # clock stepped back 100 s (NTP)
    for _ in range(25):
        assert det.process(_noisy(bg, rng, 2.0), t) is None
        t += 0.1
    assert det.armed
    assert det.process(_noisy(obj, rng, 2.0), t) is not None


def test_confirm_frames_rejects_single_glitch_and_reports_first_frame():
    rng = np.random.default_rng(5)
    bg = texture(9)
    obj = bg.copy()
    blob(obj, 80, 60)
    det = MotionDetector(DetectorConfig(confirm_frames=2))
    det.calibrate([_noisy(bg, rng, 2.0) for _ in range(10)])
    assert det.process(_noisy(obj, rng, 2.0), 0.0) is None  # one glitch frame
    assert det.process(_noisy(bg, rng, 2.0), 0.1) is None
    assert det.process(_noisy(obj, rng, 2.0), 0.2) is None
    ev = det.process(_noisy(obj, rng, 2.0), 0.3)
    assert ev is not None and ev.t == pytest.approx(0.2) and ev.frame_index == 2


def test_grayscale_frames_work():
    rng = np.random.default_rng(6)
    bg = texture(1)[..., 0]
    det = MotionDetector()
    det.calibrate([_noisy(bg, rng, 2.0) for _ in range(5)])
    obj = bg.copy()
    cv2.circle(obj, (80, 60), 12, 250, -1)
    assert det.process(_noisy(bg, rng, 2.0), 0.0) is None
    assert det.process(_noisy(obj, rng, 2.0), 0.1) is not None
    assert det.threshold.shape == (1,)


def test_benchmark_fps_reports_what_it_timed():
    # the throughput figure itself is experiments/bench_camera.py's; here: what it measured
    r = benchmark_fps(640, 480, n_frames=60, threads=1)
    assert set(r) == {
        "fps",
        "ms_per_frame",
        "width",
        "height",
        "n_frames",
        "threads",
        "work_shape",
        "motion_frames",
        "events",
    }
    assert (r["width"], r["height"], r["n_frames"], r["threads"]) == (640, 480, 60, 1)
    assert r["work_shape"] == (120, 160, 3)  # 640x480 downscaled to proc_width 160
    # the blob is on every other frame, so half the timed frames are motion frames; the
    # detector triggered in the warm-up and never sees 2 s of quiet, so no timed event
    assert r["motion_frames"] == 30 and r["events"] == 0
    assert r["fps"] > 0 and r["ms_per_frame"] == pytest.approx(1000.0 / r["fps"])
    with pytest.raises(ValueError, match="n_frames"):
        benchmark_fps(n_frames=0)


# --------------------------------------------------------------------------- CSV sink and CLI


def test_csv_sink_appends_and_continues_sequence(tmp_path):
    p = tmp_path / "ev.csv"
    s = CsvSink(p)
    assert [s.submit("a", 1.5), s.submit("b", 2.0), s.submit("a", 3.25)] == [0, 0, 1]
    s.close()
    s = CsvSink(p)
    assert s.submit("a", 4.0) == 2
    s.close()
    rows = list(csv.reader(open(p)))
    assert rows[0] == ["time", "sensor"]
    assert [(float(t), n) for t, n in rows[1:]] == [(1.5, "a"), (2.0, "b"), (3.25, "a"), (4.0, "a")]
    (tmp_path / "other.csv").write_text("x,y\n1,2\n")
    with pytest.raises(ValueError, match="other.csv"):
        CsvSink(tmp_path / "other.csv")


def _cli(*args, **kw):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run(
        [sys.executable, "-m", "sensorcal_jax.acquisition.camera", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        cwd=kw.get("cwd"),
    )


def test_cli_help_and_no_jax_import():
    r = _cli("--help")
    assert r.returncode == 0, r.stderr
    for opt in (
        "--sensor",
        "--server",
        "--token",
        "--token-file",
        "--outbox",
        "--C",
        "--alpha",
        "--quiet",
        "--min-area",
        "--snapshot-dir",
        "--max-frames",
        "--events-csv",
    ):
        assert opt in r.stdout
    env = dict(os.environ, PYTHONPATH=str(REPO))
    code = "import sys, sensorcal_jax.acquisition.camera; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


def test_cli_offline_events_csv(tmp_path):
    starts = [4.0, 9.0, 14.0]
    video = crossings_video(tmp_path / "cli.avi", starts, duration=18.0)
    out = tmp_path / "events.csv"
    snaps = tmp_path / "snaps"
    r = _cli(str(video), "--sensor", "hall.cam", "--events-csv", str(out), "--snapshot-dir", str(snaps))
    assert r.returncode == 0, r.stderr
    rows = list(csv.reader(open(out)))
    assert rows[0] == ["time", "sensor"]
    times = [float(t) for t, _ in rows[1:]]
    assert [n for _, n in rows[1:]] == ["hall.cam"] * 3
    assert all(0 <= t - s <= 0.4 for t, s in zip(times, starts))
    # a second run appends (header once) and continues the snapshot numbering
    r = _cli(
        str(video),
        "--sensor",
        "hall.cam",
        "--events-csv",
        str(out),
        "--snapshot-dir",
        str(snaps),
        "--max-frames",
        "100",
    )
    assert r.returncode == 0, r.stderr
    rows = list(csv.reader(open(out)))
    assert rows[0] == ["time", "sensor"] and len(rows) == 1 + 3 + 2
    assert sorted(p.name for p in snaps.iterdir()) == [f"hall.cam_{i}.jpg" for i in range(5)]


def test_cli_errors(tmp_path):
    r = _cli(str(tmp_path / "missing.avi"), "--sensor", "c1", "--events-csv", str(tmp_path / "e.csv"))
    assert r.returncode == 2 and "missing.avi" in r.stderr
    r = _cli("x.avi", "--sensor", "c1")  # neither --server nor --events-csv
    assert r.returncode == 2 and "--server" in r.stderr and "--events-csv" in r.stderr
    r = _cli("x.avi", "--sensor", "c1", "--events-csv", "e.csv", "--alpha", "2")
    assert r.returncode == 2 and "alpha" in r.stderr
