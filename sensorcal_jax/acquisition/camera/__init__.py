"""Camera motion detector (thesis Ch.3 §5.1).

A vision sensor node watches a scene and emits one *event* per passage of a
person (or anything else) through its view.  The thesis' detector captures a
background image Gamma during an initial period, calibrates a per-colour-channel
intensity threshold

    theta_c = C * std{f_0 - Gamma, ..., f_n - Gamma}

from the calibration frames, then, *armed*, compares every frame to the
background; a difference exceeding the threshold triggers a detection and the
sensor re-arms after a couple of seconds of inactivity.  The background is
slowly updated, Gamma' = alpha * f + (1 - alpha) * Gamma.

This package is pure Python + numpy + OpenCV (no JAX), so it runs on small boards.
By role: :mod:`.detector` (:class:`MotionDetector` and its design),
:mod:`.capture` (:func:`run_camera`: sources, reconnects, snapshots) and
:mod:`.cli` (the command line); everything is re-exported here.

Entry point: ``python -m sensorcal_jax.acquisition.camera --help``.
"""

from __future__ import annotations

from ..sink import CsvSink
from .capture import RunResult, is_live_source, open_capture, run_camera
from .cli import main
from .detector import Calibration, Detection, DetectorConfig, MotionDetector

__all__ = [
    "DetectorConfig",
    "Calibration",
    "Detection",
    "MotionDetector",
    "RunResult",
    "CsvSink",
    "open_capture",
    "is_live_source",
    "run_camera",
    "main",
]
