"""The command line of the motion detector (``python -m sensorcal_jax.acquisition.camera``).

Server address, token, sinks and signals follow :mod:`sensorcal_jax.acquisition.cmdline`
(``--server``, ``--events-csv`` or both; one of them is required).  SIGINT or SIGTERM
finishes the current frame, closes the sinks and prints the summary.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence

from ..cmdline import ArgumentParser, add_log_level, run_program, stop_on_signals
from ..sink import validate_sensor_label
from ..sink_cli import add_sink_args, open_sink, sink_error
from .capture import run_camera
from .detector import DetectorConfig

__all__ = ["main"]


def _build_parser() -> argparse.ArgumentParser:
    d = DetectorConfig()
    p = ArgumentParser(
        prog="python -m sensorcal_jax.acquisition.camera",
        description="Camera motion detector (thesis Ch.3 §5.1): one event per passage, "
        "sent to an event server (--server) or appended to a CSV (--events-csv).",
    )
    p.add_argument("source", help="camera index (0, 1, ...), video file path or stream URL")
    p.add_argument("--sensor", required=True, metavar="LABEL", help="this sensor's label")
    add_sink_args(p, "offline mode: append 'time,sensor' rows to this CSV")
    detector_options = (  # (flag, default, metavar, help) of the detector's real-valued settings
        ("--C", d.C, None, f"sensitivity, theta = C*std (default {d.C})"),
        ("--alpha", d.alpha, None, f"background update rate per frame (default {d.alpha})"),
        ("--quiet", d.quiet_s, "SECONDS", f"inactivity before re-arming (default {d.quiet_s})"),
        (
            "--min-area",
            d.min_area,
            "FRACTION",
            f"changed-pixel fraction that counts as motion (default {d.min_area} = {100 * d.min_area:g} %%)",
        ),
        ("--min-threshold", d.min_threshold, None, f"threshold floor in grey levels (default {d.min_threshold})"),
        (
            "--max-threshold",
            d.max_threshold,
            None,
            f"threshold cap in grey levels, 0 = no cap (default {d.max_threshold})",
        ),
    )
    for flag, default, metavar, text in detector_options:
        p.add_argument(flag, type=float, default=default, metavar=metavar, help=text)
    p.add_argument("--n-calib", type=int, default=d.n_calib, help=f"calibration frames (default {d.n_calib})")
    p.add_argument("--snapshot-dir", metavar="DIR", help="write <sensor>_<seq>.jpg snapshots here")
    p.add_argument(
        "--upload-snapshots",
        action="store_true",
        help="send a low-resolution JPEG of each triggering frame to the server (with --server)",
    )
    p.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")
    p.add_argument(
        "--live",
        action="store_true",
        default=None,
        help="treat SOURCE as live, reopened when it stops delivering frames "
        "(default: camera indices, /dev/* and URLs are live, files are not)",
    )
    p.add_argument("--t0", type=float, default=0.0, help="video files: time of the first frame, seconds (default 0)")
    add_log_level(p)
    return p


def _run(args: argparse.Namespace) -> int:
    validate_sensor_label(args.sensor)
    cfg = DetectorConfig(
        C=args.C,
        alpha=args.alpha,
        quiet_s=args.quiet,
        min_area=args.min_area,
        min_threshold=args.min_threshold,
        max_threshold=args.max_threshold if args.max_threshold > 0 else None,
        n_calib=args.n_calib,
    )
    stop = threading.Event()
    sink = open_sink(args, args.sensor, on_fatal=lambda e: stop.set())  # a wrong token stops the camera
    try:
        with stop_on_signals(stop.set):
            res = run_camera(
                args.source,
                args.sensor,
                sink,
                cfg,
                max_frames=args.max_frames,
                stop_event=stop,
                snapshot_dir=args.snapshot_dir,
                upload_snapshots=args.upload_snapshots,
                t0=args.t0,
                live=args.live,
            )
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except RuntimeError as exc:  # a camera or stream that cannot be opened
        raise ValueError(str(exc)) from None
    finally:
        sink.close()
    print(
        f"{args.sensor}: {len(res.detections)} events in {res.frames} frames ({res.stopped_by or 'stopped'})",
        file=sys.stderr,
    )
    error = sink_error(sink)
    if error is not None:
        raise ValueError(error)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_program(_build_parser(), _run, argv)
