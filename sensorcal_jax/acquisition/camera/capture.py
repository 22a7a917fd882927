"""Frames from a camera, stream or video file through the detector to a sink.

*Time.*  :meth:`MotionDetector.process` takes the frame time ``t`` in seconds in
any clock; ``quiet_s`` and ``relearn_s`` are measured in that clock.
:func:`run_camera` passes, for a video file, ``t0 + `` the frame's timestamp
(``CAP_PROP_POS_MSEC``, or the previous one + 1/fps where the container gives
none) with ``t0 = 0`` by default, and for a live camera / stream
``time.time()`` when the frame was read.  If the clock steps backwards (NTP
correction) the detector's internal times are shifted by the same step, so
debouncing is not stuck.

*Live sources.*  Camera indices, ``/dev/video*`` devices and URLs (``scheme://``)
are live: when they stop delivering frames the capture is released and reopened
with exponential backoff (1 s doubling to 30 s, reset after a good frame) until
``stop_event`` is set, and after each reconnect the detector is re-calibrated
(exposure and framing may have changed).  A video file that ends stops the run.

"""

from __future__ import annotations

import dataclasses
import logging
import numbers
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..sink import EventSink, validate_sensor_label
from .detector import Calibration, Detection, DetectorConfig, MotionDetector, _is_int, _is_real

__all__ = ["RunResult", "open_capture", "is_live_source", "run_camera"]

log = logging.getLogger("sensorcal_jax.acquisition.camera")


def _camera_index(source: object) -> int | None:
    if isinstance(source, bool):
        return None
    if isinstance(source, numbers.Integral):
        return int(source)
    if isinstance(source, str) and source.strip().isascii() and source.strip().isdigit():
        return int(source.strip())
    return None


def is_live_source(source: object) -> bool:
    """True for camera indices, ``/dev/*`` devices and URLs; False for video files."""
    if _camera_index(source) is not None:
        return True
    s = os.fspath(source) if isinstance(source, (str, os.PathLike)) else str(source)
    return "://" in s or s.startswith("/dev/")


def open_capture(source: int | str | os.PathLike, *, timeout_ms: int = 10000) -> cv2.VideoCapture:
    """Open ``source`` with cv2.VideoCapture or raise an error naming it.

    Video files: ValueError when the file is missing, not a regular file, or not
    a readable video.  Cameras / streams: RuntimeError when they cannot be opened.
    The returned capture is positioned at the first frame.
    """
    idx = _camera_index(source)
    if idx is not None:
        cap = cv2.VideoCapture(idx)
        if not cap.isOpened():
            cap.release()
            raise RuntimeError(f"cannot open camera {idx} (source {source!r})")
        return cap
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError(f"video source must be a camera index, path or URL, got {source!r}")
    s = os.fspath(source)
    if is_live_source(s):
        cap = None
        if "://" in s:
            try:  # bounded open / read times, so a stalled stream cannot hang the loop
                cap = cv2.VideoCapture(
                    s,
                    cv2.CAP_FFMPEG,
                    [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(timeout_ms), cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(timeout_ms)],
                )
            except (cv2.error, AttributeError, TypeError):  # pragma: no cover - old builds
                cap = None
        if cap is None or not cap.isOpened():
            if cap is not None:
                cap.release()
            cap = cv2.VideoCapture(s)
        if not cap.isOpened():
            cap.release()
            raise RuntimeError(f"cannot open video stream/device {s!r}")
        return cap
    p = Path(s)
    if not p.exists():
        raise ValueError(f"video file not found: {s!r}")
    if not p.is_file():
        raise ValueError(f"video source {s!r} is not a regular file")
    cap = cv2.VideoCapture(s)
    if not cap.isOpened():
        cap.release()
        raise ValueError(f"cannot open {s!r} as a video (not a video file, or unsupported codec)")
    ok, frame = cap.read()
    if not ok or frame is None:
        cap.release()
        raise ValueError(f"{s!r} opened but no frame could be read: not a readable video")
    cap.release()
    cap = cv2.VideoCapture(s)  # reopen to start at frame 0 (seeking is not reliable)
    if not cap.isOpened():  # pragma: no cover - raced with deletion
        cap.release()
        raise ValueError(f"cannot reopen video file {s!r}")
    return cap


@dataclass
class RunResult:
    """What :func:`run_camera` did."""

    source: str
    sensor: str
    live: bool
    detections: list[Detection] = field(default_factory=list)
    frames: int = 0  # frames read from the source
    processed: int = 0  # frames fed to MotionDetector.process
    calibrations: int = 0
    reconnects: int = 0
    calibration: Calibration | None = None  # the latest one
    stopped_by: str = ""  # "end", "max_frames" or "stop_event"
    t_first: float | None = None  # time of the first / last frame read
    t_last: float | None = None


def _encode_snapshot(frame: np.ndarray, cfg: DetectorConfig) -> bytes | None:
    """The low-resolution JPEG of a frame, for upload to the server (thesis Ch.3 §5.1)."""
    try:
        small = cv2.resize(frame, tuple(cfg.snapshot_size), interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, int(cfg.snapshot_quality)])
        return bytes(buf) if ok else None
    except cv2.error as exc:
        log.warning("could not encode snapshot: %s", exc)
        return None


def _write_snapshot(frame: np.ndarray, path: Path, cfg: DetectorConfig) -> bool:
    try:
        small = cv2.resize(frame, tuple(cfg.snapshot_size), interpolation=cv2.INTER_AREA)
        path.parent.mkdir(parents=True, exist_ok=True)
        ok = cv2.imwrite(str(path), small, [cv2.IMWRITE_JPEG_QUALITY, int(cfg.snapshot_quality)])
        if not ok:
            log.warning("could not write snapshot %s", path)
        return bool(ok)
    except (cv2.error, OSError) as exc:
        log.warning("could not write snapshot %s: %s", path, exc)
        return False


def _check_run(sensor, config, max_frames, t0, reconnect_initial_s, reconnect_max_s) -> DetectorConfig:
    validate_sensor_label(sensor)
    cfg = DetectorConfig() if config is None else config
    if not isinstance(cfg, DetectorConfig):
        raise TypeError(f"config must be a DetectorConfig, got {type(cfg).__name__}")
    if max_frames is not None and (not _is_int(max_frames) or max_frames < 0):
        raise ValueError(f"max_frames must be None or an integer >= 0, got {max_frames!r}")
    if not _is_real(t0):
        raise ValueError(f"t0 must be a finite number, got {t0!r}")
    if not (_is_real(reconnect_initial_s) and reconnect_initial_s > 0):
        raise ValueError(f"reconnect_initial_s must be > 0, got {reconnect_initial_s!r}")
    if not (_is_real(reconnect_max_s) and reconnect_max_s >= reconnect_initial_s):
        raise ValueError(f"reconnect_max_s must be >= reconnect_initial_s, got {reconnect_max_s!r}")
    return cfg


class _FileClock:
    """Frame times of a video file: ``CAP_PROP_POS_MSEC``, or the previous time + 1/fps
    (0.1 s without an fps) where the container gives none or no increase."""

    def __init__(self, fps: float) -> None:
        self.fps = fps
        self.last: float | None = None

    def __call__(self, cap: cv2.VideoCapture) -> float:
        ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        t = ms / 1000.0 if ms == ms else -1.0
        if self.last is not None and not t > self.last:
            t = self.last + (1.0 / self.fps if self.fps > 0 else 0.1)
        elif self.last is None and t < 0:
            t = 0.0
        self.last = t
        return t


def _reopen(source, stop: threading.Event, backoff: float, backoff_max: float, res: RunResult):
    """Reopen a live source that stopped delivering, waiting ``backoff`` (doubling up to
    ``backoff_max``) before each try; returns ``(capture or None if stopped, next backoff)``."""
    while not stop.is_set():
        log.warning("source %r delivers no frames; reopening in %.3g s", source, backoff)
        if stop.wait(backoff):
            break
        backoff = min(backoff * 2.0, backoff_max)
        try:
            cap = open_capture(source)
        except (ValueError, RuntimeError) as exc:
            log.warning("reopen failed: %s", exc)
            continue
        res.reconnects += 1
        log.info("source %r reopened; re-calibrating", source)
        return cap, backoff
    return None, backoff


def _report(
    ev: Detection,
    frame: np.ndarray,
    sensor: str,
    sink: EventSink,
    cfg: DetectorConfig,
    snap_dir: Path | None,
    upload: bool,
    n_before: int,
) -> Detection:
    """Submit a detection, write / upload its snapshot; the Detection with its seq and snapshot."""
    seq: int | None = None
    try:
        seq = sink.submit(sensor, ev.t)
    except Exception:
        log.exception("sink.submit failed for event at t=%.3f", ev.t)
    snap: str | None = None
    if snap_dir is not None:
        n = seq if _is_int(seq) else n_before
        p = snap_dir / f"{sensor}_{n}.jpg"
        if _write_snapshot(frame, p, cfg):
            snap = str(p)
    if upload and _is_int(seq) and hasattr(sink, "submit_snapshot"):
        jpeg = _encode_snapshot(frame, cfg)
        if jpeg is not None:
            try:
                sink.submit_snapshot(sensor, seq, jpeg)
            except Exception:
                log.exception("snapshot upload failed for event %s", seq)
    log.info("detection %s at t=%.3f (%.2f %% changed)", seq, ev.t, 100 * ev.changed_fraction)
    return dataclasses.replace(ev, seq=seq if _is_int(seq) else None, snapshot=snap)


def _stop_reason(stop: threading.Event, max_frames: int | None, res: RunResult) -> str | None:
    """Why the loop stops before reading the next frame (None: it goes on)."""
    if stop.is_set():
        return "stop_event"
    if max_frames is not None and res.frames >= max_frames:
        return "max_frames"
    return None


class _Startup:
    """The frames before detection: ``warmup`` dropped, then ``n_calib`` collected to calibrate the detector;
    again after a reopen (``restart``), and a re-calibration when the frame shape changes."""

    def __init__(self, warmup: int):
        self.warmup = warmup
        self.calib: list[np.ndarray] = []
        self.need_calib = True
        self.skip = warmup

    def restart(self) -> None:
        self.calib, self.skip, self.need_calib = [], self.warmup, True

    def consume(self, frame, det: MotionDetector, cfg: DetectorConfig, res: RunResult) -> bool:
        """True when ``frame`` went to the warm-up or the calibration, not to the detector."""
        if self.skip > 0:
            self.skip -= 1
            return True
        if self.need_calib:
            if self.calib and frame.shape != self.calib[0].shape:
                self.calib = []
            self.calib.append(frame.copy())
            if len(self.calib) >= cfg.n_calib:
                res.calibration = det.calibrate(self.calib)
                res.calibrations += 1
                self.calib, self.need_calib = [], False
            return True
        if frame.shape != det.input_shape:
            log.warning("frame shape changed to %s: re-calibrating", frame.shape)
            self.calib, self.need_calib = [frame.copy()], True
            return True
        return False


def run_camera(
    source: int | str | os.PathLike,
    sensor: str,
    sink: EventSink,
    config: DetectorConfig | None = None,
    max_frames: int | None = None,
    stop_event: threading.Event | None = None,
    *,
    snapshot_dir: str | os.PathLike | None = None,
    upload_snapshots: bool = False,
    t0: float = 0.0,
    live: bool | None = None,
    reconnect_initial_s: float = 1.0,
    reconnect_max_s: float = 30.0,
) -> RunResult:
    """Run the motion detector on a camera, stream or video file until it ends.

    Every detection calls ``sink.submit(sensor, t)`` and, with ``snapshot_dir``,
    writes ``<snapshot_dir>/<sensor>_<seq>.jpg`` (``config.snapshot_size``); with
    ``upload_snapshots`` and a sink that has ``submit_snapshot`` (the
    :class:`~sensorcal_jax.acquisition.client.EventClient`), the same low-resolution
    JPEG is sent to the server (best effort, not kept in the outbox).
    The first ``warmup_frames`` frames are discarded, the next ``n_calib`` calibrate
    the detector, then every frame is processed.

    max_frames:  stop after this many frames read from the source (all of them:
                 warm-up, calibration and processed), None = no limit.
    stop_event:  a ``threading.Event``; the loop stops soon after it is set.
    t0:          for video files, event time = t0 + frame timestamp (seconds).
                 Live sources use ``time.time()``.
    live:        override the live/file classification of ``source`` (a live source
                 is reopened with backoff when it stops; a file run stops at its end).
    reconnect_initial_s, reconnect_max_s: exponential backoff of live reopen attempts.

    Raises ValueError / RuntimeError (naming the source) when the source cannot
    be opened at the start; later failures of live sources are retried.
    Errors raised by ``sink.submit`` are logged and the run goes on.
    """
    cfg = _check_run(sensor, config, max_frames, t0, reconnect_initial_s, reconnect_max_s)
    is_live = is_live_source(source) if live is None else bool(live)
    warmup = cfg.warmup_frames if cfg.warmup_frames is not None else (10 if is_live else 0)
    snap_dir = Path(snapshot_dir) if snapshot_dir is not None else None
    if snap_dir is not None:
        snap_dir.mkdir(parents=True, exist_ok=True)

    res = RunResult(source=str(source), sensor=sensor, live=is_live)
    det = MotionDetector(cfg)
    stop = stop_event if stop_event is not None else threading.Event()

    cap = open_capture(source)
    fps = cap.get(cv2.CAP_PROP_FPS)
    file_time = _FileClock(fps if (fps == fps and 0 < fps < 1000) else 0.0)
    backoff = float(reconnect_initial_s)
    startup = _Startup(warmup)

    try:
        while True:
            why = _stop_reason(stop, max_frames, res)
            if why is not None:
                res.stopped_by = why
                break
            ok, frame = cap.read()
            if not ok or frame is None:
                if not is_live:
                    res.stopped_by = "end"
                    break
                cap.release()
                new_cap, backoff = _reopen(source, stop, backoff, float(reconnect_max_s), res)
                if new_cap is not None:
                    cap = new_cap
                startup.restart()
                continue
            t = time.time() if is_live else float(t0) + file_time(cap)
            idx = res.frames
            res.frames += 1
            if res.t_first is None:
                res.t_first = t
            res.t_last = t
            backoff = float(reconnect_initial_s)
            if startup.consume(frame, det, cfg, res):
                continue
            ev = det.process(frame, t, frame_index=idx)
            res.processed += 1
            if ev is not None:
                res.detections.append(
                    _report(ev, frame, sensor, sink, cfg, snap_dir, upload_snapshots, len(res.detections))
                )
    finally:
        cap.release()
    return res
