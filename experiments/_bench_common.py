"""The pieces the sampler benchmarks (bench_pslp, bench_robot) share: the command line, the interleaved sampling
phases, the environment record and the wall-time / load record."""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np


def bench_args(name: str, doc: str, quick_help: str, argv=None) -> argparse.Namespace:
    """``--out`` (default runs/NAME), ``--seed`` and ``--quick`` of a sampler benchmark, parsed; DIR is created."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--out", default=f"runs/{name}", help=f"output directory (default runs/{name})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help=quick_help)
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    return a


def log_line(m):
    print(m, flush=True)


def interleave(samplers, segments: int, log) -> None:
    """Segment s of every sampler, round-robin, until every sampling phase is done: load from other processes on
    the shared machine hits every sampler alike."""
    log(f"sampling: {len(samplers)} samplers x {segments} interleaved segments ...")
    for _ in range(segments + 1):
        for s in samplers:
            next(s.phase, None)


def environment(dtype: str, *, scipy: bool = False, devices: bool = False, **extra) -> dict:
    """The software and machine a benchmark ran on (with ``scipy`` / ``devices``: those too), then ``extra``."""
    import blackjax
    import jax

    env = {"python": sys.version.split()[0], "jax": jax.__version__, "blackjax": blackjax.__version__}
    env["numpy"] = np.__version__
    if scipy:
        import scipy as sp

        env["scipy"] = sp.__version__
    env["backend"] = jax.default_backend()
    if devices:
        env["devices"] = [str(d) for d in jax.devices()]
    env.update(cpu_count=os.cpu_count(), platform=platform.platform(), dtype=dtype, **extra)
    return env


def wall_and_load(t_start: float, load_start) -> dict:
    """``total_wall_s`` since ``t_start`` and the load average at the start and now."""
    return {
        "total_wall_s": time.perf_counter() - t_start,
        "load_average_start_end": [list(load_start), list(os.getloadavg())],
    }
