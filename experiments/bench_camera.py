"""Throughput of the camera motion detector (thesis Ch.3 §5.1), one core.

    python -m experiments.bench_camera [--frames 600] [--width 640 --height 480] [--threads 1]

Two figures: the detector alone on synthetic 640x480 BGR frames
(:func:`benchmark_fps`), and the whole loop of ``run_camera`` on a real 640x480
MJPG file (capture, JPEG decode, calibration, detection; :func:`bench_camera`,
also part 4 of ``python -m experiments.bench_acquisition``).  Target: 30 frames/s.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time

import cv2
import numpy as np

from experiments._scripts import script_parser
from sensorcal_jax.acquisition.camera import DetectorConfig, MotionDetector, run_camera
from sensorcal_jax.acquisition.sink import ListSink

TARGET_FPS = 30.0


def _synthetic_frames(width, height, n_calib, rng, n_pool=16):
    """A textured background with sensor noise; a blob on every odd frame of the pool."""
    tex = rng.uniform(40, 200, size=(height // 8 + 1, width // 8 + 1, 3)).astype(np.float32)
    bg = cv2.resize(tex, (width, height), interpolation=cv2.INTER_CUBIC)

    def noise() -> np.ndarray:
        return 3.0 * rng.standard_normal(size=bg.shape, dtype=np.float32)

    pool = []
    for i in range(n_pool):
        f = bg + noise()
        if i % 2 == 1:  # a blob on every other frame, so both code paths are timed
            cx = int((i / n_pool) * width)
            cv2.circle(f, (cx, height // 2), max(4, height // 10), (20, 20, 230), -1)
        pool.append(np.clip(f, 0, 255).astype(np.uint8))
    calib = [np.clip(bg + noise(), 0, 255).astype(np.uint8) for _ in range(n_calib)]
    return pool, calib


def benchmark_fps(
    width: int = 640,
    height: int = 480,
    n_frames: int = 600,
    threads: int = 1,
    config: DetectorConfig | None = None,
    seed: int = 0,
) -> dict:
    """Time :meth:`MotionDetector.process` on synthetic ``width`` x ``height`` BGR frames.

    Frames (textured background + sensor noise + a blob on every other frame) are
    generated beforehand; only ``process`` is timed, with ``cv2.setNumThreads(threads)``
    (restored afterwards), after 20 warm-up frames.  Returns fps, ms_per_frame, the
    setup, the working-image shape, ``motion_frames`` (timed frames the detector saw
    motion in) and ``events`` (detections among the timed frames).
    """
    for name, v, lo in (("width", width, 8), ("height", height, 8), ("n_frames", n_frames, 1), ("threads", threads, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    cfg = DetectorConfig() if config is None else config
    pool, calib = _synthetic_frames(width, height, cfg.n_calib, np.random.default_rng(seed))
    n_pool = len(pool)
    old = cv2.getNumThreads()
    cv2.setNumThreads(int(threads))
    try:
        det = MotionDetector(cfg)
        det.calibrate(calib)
        for i in range(min(20, n_frames)):  # warm-up
            det.process(pool[i % n_pool], i / 30.0)
        events = motion = 0
        t_start = time.perf_counter()
        for i in range(n_frames):
            if det.process(pool[i % n_pool], 1.0 + i / 30.0) is not None:
                events += 1
            motion += det.last_fraction > cfg.min_area
        elapsed = time.perf_counter() - t_start
    finally:
        cv2.setNumThreads(old)
    return {
        "fps": n_frames / elapsed,
        "ms_per_frame": 1000.0 * elapsed / n_frames,
        "width": width,
        "height": height,
        "n_frames": n_frames,
        "threads": threads,
        "work_shape": tuple(det.background.shape),
        "motion_frames": int(motion),
        "events": events,
    }


def bench_camera(n_file_frames: int = 450) -> dict:
    """The detector alone (:func:`benchmark_fps`, 640x480, one thread) and the whole
    ``run_camera`` loop on a 640x480 MJPG file with one object crossing; passed when
    both reach 30 frames/s and the crossing gives exactly one event."""
    r = dict(detector_only=benchmark_fps(width=640, height=480, threads=1))
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "v.avi")
        rng = np.random.default_rng(0)
        bg = cv2.resize(rng.uniform(40, 180, (60, 80, 3)).astype(np.float32), (640, 480))
        wr = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
        for i in range(n_file_frames):
            f = bg + 3 * rng.standard_normal(bg.shape).astype(np.float32)
            if 200 <= i < 240:  # one object crossing
                cv2.circle(f, (int(16 * (i - 200)), 240), 40, (30, 220, 60), -1)
            wr.write(np.clip(f, 0, 255).astype(np.uint8))
        wr.release()
        sink = ListSink()
        t0 = time.perf_counter()
        res = run_camera(path, "bench-cam", sink, DetectorConfig())
        dt = time.perf_counter() - t0
    r["file_loop"] = dict(
        frames=res.frames,
        fps=res.frames / dt,
        events=len(sink.events),
        note="cv2.VideoCapture of a 640x480 MJPG file, decode + calibration + detection, 1 thread",
    )
    r["fps"] = min(r["detector_only"]["fps"], r["file_loop"]["fps"])
    r["passed"] = bool(r["fps"] >= TARGET_FPS and len(sink.events) == 1)
    return r


def main(argv=None) -> int:
    ap = script_parser("bench_camera", __doc__)
    ap.add_argument("--frames", type=int, default=600, help="timed frames of the detector-only figure")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    r = benchmark_fps(a.width, a.height, n_frames=a.frames, threads=a.threads)
    print(json.dumps(r, default=float))
    print(f"detector alone: {r['fps']:.0f} frames/s ({r['ms_per_frame']:.2f} ms/frame), target {TARGET_FPS:g}")
    return 0 if r["fps"] >= TARGET_FPS else 1


if __name__ == "__main__":
    sys.exit(main())
