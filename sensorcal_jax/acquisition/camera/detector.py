"""The motion detector (thesis Ch.3 §5.1): background, thresholds, trigger, debouncing.

Pure numpy + OpenCV on frames handed in; :mod:`.capture` reads them from a source.

Design (what this implementation does, beyond the thesis text)
---------------------------------------------------------------
*Working image.*  Every frame is downscaled (``cv2.resize`` INTER_AREA) to
``proc_width`` pixels wide (default 160, aspect kept; smaller frames are left as
they are) and blurred with a ``blur_ksize`` x ``blur_ksize`` Gaussian (default
5).  Downscaling + blurring averages sensor noise and JPEG artefacts away and
makes a 640x480 frame cost well under a millisecond.  The background Gamma is a
float32 image of that size.

*Calibration.*  Gamma is the mean of the first ``n_calib`` working frames
(default 25); ``std_c`` is the standard deviation of ``f_i - Gamma`` over all
pixels of all calibration frames, per channel; ``theta_c = C * std_c`` (default
C = 4.5), then clipped to ``[min_threshold, max_threshold]`` (defaults 8 and 40
grey levels).  The thesis reports both failure ends and we guard both:

- a very uniform / very clean scene gives std ~ 0, hence theta ~ 0, and then
  every quantisation step would trigger: the *floor* ``min_threshold`` keeps
  sensor noise and compression artefacts (a few grey levels, further reduced
  by the blur) below threshold while a passing object (tens of grey levels of
  contrast) still exceeds it;
- a noisy calibration (camera auto-exposure still settling, flicker, someone
  walking through the calibration frames) gives a threshold so high that
  subtle activity is missed -- the failure the thesis saw with its uniform
  background: the *cap* ``max_threshold`` bounds it (set it to ``None`` to
  disable).  A warning is logged whenever the floor or the cap is applied.

*Trigger rule.*  A working-image pixel is *changed* when ``|f - Gamma - o|``
exceeds ``theta_c`` in any channel, where ``o`` is the global brightness offset
below.  The frame shows *motion* when the fraction of changed pixels exceeds
``min_area`` (default 0.005 = 0.5 % of the frame).  With ``confirm_frames`` > 1
(default 1) that many consecutive motion frames are needed, which rejects single
corrupted frames; the event time is then that of the first frame of the run.

*Debouncing.*  The detector starts armed.  An armed detector that sees motion
emits ONE :class:`Detection` and disarms; it re-arms once ``quiet_s`` (default
2 s) have passed since the last motion frame, i.e. after ``quiet_s`` of
consecutive non-motion frames.  So one passage -- however long it lingers or
jitters -- is one event.

*Global lighting changes are not motion.*  Two mechanisms, each sufficient for
slow drift on its own:

1. the background tracks the scene (below), so slow drift never accumulates;
2. ``normalize_brightness`` (default on): before thresholding, the per-channel
   *median* of ``f - Gamma`` (over a 1-in-4 pixel subsample) is subtracted.  A
   global offset change -- lights dimming, auto-exposure stepping after an
   object entered, a cloud -- is removed exactly, a global gain change to first
   order (exactly at the median brightness).  The median, unlike the mean, is
   not pulled by the object itself as long as it covers < 50 % of the view.
   This also fixes the thesis' "changes in brightness sometimes triggered
   subsequent events following a real event".

*Background update.*  ``Gamma' = alpha f + (1 - alpha) Gamma`` with
``alpha = 0.03`` per frame (``cv2.accumulateWeighted``), applied

- to the whole frame on frames without motion, and
- during motion only to the pixels that are *not* changed (masked update):
  the lighting keeps being tracked around a slow walker, but the walker itself
  is never absorbed into the background.

A lasting change of the scene (a door left open, a chair moved into view) would
then count as motion forever and keep the sensor disarmed, so after
``relearn_s`` (default 60 s) of uninterrupted busy state the background is
replaced by the current frame (``None`` disables this).  Expect one extra event
when such an object is later removed again.

"""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["DetectorConfig", "Calibration", "Detection", "MotionDetector"]

log = logging.getLogger("sensorcal_jax.acquisition.camera")


# --------------------------------------------------------------------------- config


def _is_real(x: object) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(float(x))


def _is_int(x: object) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of :class:`MotionDetector`; invalid values raise ValueError naming the field.

    C:               sensitivity, theta_c = C * std_c (> 0).
    alpha:           background update rate per frame, 0 < alpha < 1.
    quiet_s:         seconds without motion before re-arming (>= 0).
    min_area:        fraction of working-image pixels that must change to count
                     as motion, 0 <= min_area < 1 (0.005 = 0.5 %).
    min_threshold:   per-channel threshold floor in grey levels (>= 0).
    max_threshold:   per-channel threshold cap in grey levels (>= min_threshold), or None.
    n_calib:         number of calibration frames (>= 2).
    proc_width:      working-image width in pixels (>= 8), or None for full resolution.
    blur_ksize:      Gaussian blur kernel size: 0 or 1 (off) or an odd number >= 3.
    confirm_frames:  consecutive motion frames needed to trigger (>= 1).
    relearn_s:       busy seconds after which the background is re-learnt (> 0), or None.
    normalize_brightness: subtract the per-channel median difference (global lighting).
    warmup_frames:   frames discarded by :func:`run_camera` before calibrating (and
                     after each reconnect); None = 10 for live sources, 0 for files.
    snapshot_size:   (width, height) of snapshot JPEGs.
    snapshot_quality: JPEG quality 1..100 of snapshots.
    """

    C: float = 4.5
    alpha: float = 0.03
    quiet_s: float = 2.0
    min_area: float = 0.005
    min_threshold: float = 8.0
    max_threshold: float | None = 40.0
    n_calib: int = 25
    proc_width: int | None = 160
    blur_ksize: int = 5
    confirm_frames: int = 1
    relearn_s: float | None = 60.0
    normalize_brightness: bool = True
    warmup_frames: int | None = None
    snapshot_size: tuple[int, int] = (160, 120)
    snapshot_quality: int = 70

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise ValueError(f"DetectorConfig.{name} {why}, got {getattr(self, name)!r}")

        if not _is_real(self.C) or self.C <= 0:
            bad("C", "must be a finite number > 0")
        if not _is_real(self.alpha) or not 0.0 < self.alpha < 1.0:
            bad("alpha", "must be a number with 0 < alpha < 1")
        if not _is_real(self.quiet_s) or self.quiet_s < 0:
            bad("quiet_s", "must be a finite number >= 0")
        if not _is_real(self.min_area) or not 0.0 <= self.min_area < 1.0:
            bad("min_area", "must be a fraction with 0 <= min_area < 1")
        if not _is_real(self.min_threshold) or self.min_threshold < 0:
            bad("min_threshold", "must be a finite number >= 0")
        if self.max_threshold is not None and (
            not _is_real(self.max_threshold) or self.max_threshold <= 0 or self.max_threshold < self.min_threshold
        ):
            bad("max_threshold", "must be None or a finite number > 0 and >= min_threshold")
        if not _is_int(self.n_calib) or self.n_calib < 2:
            bad("n_calib", "must be an integer >= 2")
        if self.proc_width is not None and (not _is_int(self.proc_width) or self.proc_width < 8):
            bad("proc_width", "must be None or an integer >= 8")
        if not _is_int(self.blur_ksize) or self.blur_ksize < 0 or (self.blur_ksize > 1 and self.blur_ksize % 2 == 0):
            bad("blur_ksize", "must be 0 or 1 (no blur) or an odd integer >= 3")
        if not _is_int(self.confirm_frames) or self.confirm_frames < 1:
            bad("confirm_frames", "must be an integer >= 1")
        if self.relearn_s is not None and (not _is_real(self.relearn_s) or self.relearn_s <= 0):
            bad("relearn_s", "must be None or a finite number > 0")
        if not isinstance(self.normalize_brightness, bool):
            bad("normalize_brightness", "must be a bool")
        if self.warmup_frames is not None and (not _is_int(self.warmup_frames) or self.warmup_frames < 0):
            bad("warmup_frames", "must be None or an integer >= 0")
        ss = self.snapshot_size
        if not (isinstance(ss, (tuple, list)) and len(ss) == 2 and all(_is_int(v) and v >= 1 for v in ss)):
            bad("snapshot_size", "must be a (width, height) pair of integers >= 1")
        if not _is_int(self.snapshot_quality) or not 1 <= self.snapshot_quality <= 100:
            bad("snapshot_quality", "must be an integer in 1..100")


# --------------------------------------------------------------------------- records


@dataclass(frozen=True)
class Calibration:
    """Result of :meth:`MotionDetector.calibrate` (per-channel arrays, grey levels)."""

    n_frames: int
    work_shape: tuple[int, ...]  # shape of the working image (h, w[, c])
    std: tuple[float, ...]  # std{f_i - Gamma} per channel
    threshold: tuple[float, ...]  # theta_c after floor / cap
    floored: tuple[bool, ...]  # True where min_threshold was imposed
    capped: tuple[bool, ...]  # True where max_threshold was imposed


@dataclass(frozen=True)
class Detection:
    """One detection event.

    frame_index:      index of the (first) triggering frame -- for :func:`run_camera`
                      the index among all frames read from the source.
    t:                its time (the clock is explained in :mod:`.capture`).
    changed_fraction: fraction of working-image pixels changed in that frame.
    seq:              sequence number returned by ``sink.submit`` (run_camera only).
    snapshot:         path of the snapshot JPEG, if one was written.
    """

    frame_index: int
    t: float
    changed_fraction: float
    seq: int | None = None
    snapshot: str | None = None


# --------------------------------------------------------------------------- detector


class MotionDetector:
    """Background-difference motion detector with debouncing (pure; numpy frames in).

    >>> det = MotionDetector(DetectorConfig())
    >>> det.calibrate(first_frames)            # doctest: +SKIP
    >>> ev = det.process(frame, t)             # doctest: +SKIP  Detection or None

    Frames are uint8 arrays ``(h, w)`` or ``(h, w, c)`` (BGR as OpenCV delivers
    them); other dtypes are clipped to 0..255.  All frames must have the shape of
    the calibration frames.
    """

    def __init__(self, config: DetectorConfig | None = None) -> None:
        if config is None:
            config = DetectorConfig()
        if not isinstance(config, DetectorConfig):
            raise TypeError(f"config must be a DetectorConfig, got {type(config).__name__}")
        self.config = config
        self._in_shape: tuple[int, ...] | None = None
        self._work_size: tuple[int, int] | None = None  # (w, h) for cv2.resize, None = as is
        self._bg: np.ndarray | None = None
        self._theta: np.ndarray | None = None
        self.calibration: Calibration | None = None
        self._reset_state()

    # ---- state

    def _reset_state(self) -> None:
        self._armed = True
        self._last_motion_t = -math.inf
        self._busy_since: float | None = None
        self._run = 0
        self._run_start: tuple[int, float] = (0, 0.0)
        self._last_t: float | None = None
        self._n = 0
        self.last_fraction = 0.0
        self.relearn_count = 0

    @property
    def calibrated(self) -> bool:
        return self._bg is not None

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def threshold(self) -> np.ndarray:
        """Per-channel thresholds theta_c (copy)."""
        self._need_calibration()
        return self._theta.copy()

    @property
    def background(self) -> np.ndarray:
        """The current background Gamma (float32 working image, copy)."""
        self._need_calibration()
        return self._bg.copy()

    @property
    def input_shape(self) -> tuple[int, ...] | None:
        return self._in_shape

    def _need_calibration(self) -> None:
        if self._bg is None:
            raise RuntimeError("MotionDetector is not calibrated: call calibrate(frames) first")

    # ---- working image

    @staticmethod
    def _as_u8(frame: np.ndarray) -> np.ndarray:
        a = np.asarray(frame)
        if a.ndim not in (2, 3) or (a.ndim == 3 and not 1 <= a.shape[2] <= 4):
            raise ValueError(f"frame must have shape (h, w) or (h, w, c) with c <= 4, got {a.shape}")
        if a.ndim == 3 and a.shape[2] == 1:
            a = a[:, :, 0]
        if a.dtype != np.uint8:
            a = np.clip(a, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(a)

    def _setup_geometry(self, shape: tuple[int, ...]) -> None:
        h, w = shape[:2]
        if h < 2 or w < 2:
            raise ValueError(f"frame is too small: {shape}")
        pw = self.config.proc_width
        if pw is not None and w > pw:
            self._work_size = (pw, max(2, int(round(h * pw / w))))
        else:
            self._work_size = None
        self._in_shape = tuple(shape)

    def _work(self, a: np.ndarray) -> np.ndarray:
        if self._work_size is not None:
            tw, th = self._work_size
            # Exact 2x INTER_AREA halvings are several times faster than one big
            # INTER_AREA step and give the same box average (to rounding).
            while a.shape[1] >= 2 * tw and a.shape[0] >= 2 * th:
                a = cv2.resize(a, (a.shape[1] // 2, a.shape[0] // 2), interpolation=cv2.INTER_AREA)
            if (a.shape[1], a.shape[0]) != (tw, th):
                a = cv2.resize(a, (tw, th), interpolation=cv2.INTER_AREA)
        k = self.config.blur_ksize
        if k > 1:
            a = cv2.GaussianBlur(a, (k, k), 0)
        return a

    # ---- calibration

    def calibrate(self, frames: Iterable[np.ndarray]) -> Calibration:
        """Learn the background and thresholds from ``frames`` (all of them are used).

        Resets the debouncing state (armed).  Needs at least 2 frames of one shape.
        """
        work: list[np.ndarray] = []
        shape: tuple[int, ...] | None = None
        for f in frames:
            a = self._as_u8(f)
            if shape is None:
                shape = a.shape
                self._setup_geometry(shape)
            elif a.shape != shape:
                raise ValueError(f"calibration frames differ in shape: {a.shape} after {shape}")
            work.append(self._work(a))
        if len(work) < 2:
            raise ValueError(f"calibrate needs at least 2 frames, got {len(work)}")
        stack = np.stack(work).astype(np.float32)
        if stack.ndim == 3:
            stack = stack[..., None]
        bg = stack.mean(axis=0, dtype=np.float64)
        resid = stack - bg.astype(np.float32)
        std = resid.reshape(-1, resid.shape[-1]).std(axis=0, dtype=np.float64)
        cfg = self.config
        raw = cfg.C * std
        theta = np.maximum(raw, cfg.min_threshold)
        floored = raw < cfg.min_threshold
        if cfg.max_threshold is not None:
            capped = theta > cfg.max_threshold
            theta = np.minimum(theta, cfg.max_threshold)
        else:
            capped = np.zeros_like(floored)
        bg = bg.astype(np.float32)
        if bg.shape[-1] == 1:
            bg = bg[..., 0]
        self._bg = np.ascontiguousarray(bg)
        self._theta = theta.astype(np.float32)
        if self._bg.ndim == 2:  # cv2.inRange bounds: scalars / per-channel tuples
            self._lo, self._hi = 0.0, float(theta[0])
        else:
            self._lo = (0.0,) * len(theta)
            self._hi = tuple(float(v) for v in theta)
        self.calibration = Calibration(
            n_frames=len(work),
            work_shape=tuple(self._bg.shape),
            std=tuple(float(s) for s in std),
            threshold=tuple(float(t) for t in theta),
            floored=tuple(bool(b) for b in floored),
            capped=tuple(bool(b) for b in capped),
        )
        if floored.any():
            log.info(
                "calibration: C*std %s below the floor; threshold raised to min_threshold=%g",
                np.round(raw, 2).tolist(),
                cfg.min_threshold,
            )
        if capped.any():
            log.warning(
                "calibration: C*std %s above the cap (noisy scene or motion during "
                "calibration?); threshold lowered to max_threshold=%g",
                np.round(raw, 2).tolist(),
                cfg.max_threshold,
            )
        self._reset_state()
        return self.calibration

    # ---- per frame

    def changed_mask(self, frame: np.ndarray) -> np.ndarray:
        """Boolean working-image mask of changed pixels (for inspection; no state change)."""
        self._need_calibration()
        a = self._as_u8(frame)
        self._check_shape(a)
        return self._unchanged(self._work(a).astype(np.float32)) == 0

    def _check_shape(self, a: np.ndarray) -> None:
        if a.shape != self._in_shape:
            raise ValueError(
                f"frame shape {a.shape} differs from the calibration frames' {self._in_shape}; re-calibrate"
            )

    def _unchanged(self, f: np.ndarray) -> np.ndarray:
        """uint8 mask, 255 where |f - Gamma - offset| <= theta_c in every channel."""
        diff = f - self._bg
        if self.config.normalize_brightness:
            sub = diff[::4, ::4]
            if sub.ndim == 2:
                diff -= np.float32(np.median(sub))
            else:
                diff -= np.median(sub.reshape(-1, sub.shape[-1]), axis=0).astype(np.float32)
        np.abs(diff, out=diff)
        return cv2.inRange(diff, self._lo, self._hi)

    def process(self, frame: np.ndarray, t: float, frame_index: int | None = None) -> Detection | None:
        """Feed one frame taken at time ``t``; return a Detection when it triggers.

        ``frame_index`` defaults to the count of frames processed since calibration.
        """
        self._need_calibration()
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"frame time t must be finite, got {t!r}")
        idx = self._n if frame_index is None else int(frame_index)
        self._n += 1
        a = self._as_u8(frame)
        self._check_shape(a)

        if self._last_t is not None and t < self._last_t:
            # The clock stepped backwards: shift our reference times with it.
            step = t - self._last_t
            self._last_motion_t += step
            if self._busy_since is not None:
                self._busy_since += step
            self._run_start = (self._run_start[0], self._run_start[1] + step)
        self._last_t = t

        f = self._work(a).astype(np.float32)
        keep = self._unchanged(f)
        frac = 1.0 - cv2.countNonZero(keep) / keep.size
        self.last_fraction = frac
        motion = frac > self.config.min_area
        cfg = self.config

        # Background update: whole frame when quiet, unchanged pixels only during motion.
        if motion:
            cv2.accumulateWeighted(f, self._bg, cfg.alpha, keep)
        else:
            cv2.accumulateWeighted(f, self._bg, cfg.alpha)

        if motion:
            if self._run == 0:
                self._run_start = (idx, t)
            self._run += 1
            self._last_motion_t = t
        else:
            self._run = 0

        det: Detection | None = None
        if self._armed:
            if motion and self._run >= cfg.confirm_frames:
                i0, t0 = self._run_start
                det = Detection(frame_index=i0, t=t0, changed_fraction=frac)
                self._armed = False
                self._busy_since = t0
        elif not motion:
            if t - self._last_motion_t >= cfg.quiet_s:
                self._armed = True
                self._busy_since = None
        elif cfg.relearn_s is not None and self._busy_since is not None and t - self._busy_since >= cfg.relearn_s:
            log.warning(
                "motion for %.1f s without a quiet gap: re-learning the background",
                t - self._busy_since,
            )
            self._bg[...] = f
            self._busy_since = t
            self.relearn_count += 1
        return det
