"""Part (c) of ``experiments.bench_robot``: wall time of ``localize_robot`` (defaults) to PSRF < 1.2, per call, in a
fresh process, so that "first call" means a cold start of the compiled programs.

    python -m experiments._bench_robot_psrf --out FILE [--steps 50] [--sensors 6] [--seed 0] [--calls 2] [--cache DIR]

``--cache DIR``: JAX's persistent compile cache in DIR (what ``experiments.robot`` and the tests use, via
``sensorcal_jax.runs.config.enable_compile_cache``); without it, no persistent cache.  Each call runs on the same
simulated log (moderate noise, relative-pose sightings: configs/robot/default.yaml's data) with the same seed,
and records its wall time and this process's CPU time (all threads: on the shared machine wall time
includes waiting for a core), ``localize_robot``'s own runtime and MAP time, the stop rule's trace, and JAX's
compile-pipeline time spent inside it (tracing, lowering, backend compile; persistent-cache hits).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def calls(n_steps: int, n_sensors: int, seed: int, n_calls: int) -> dict:
    t0 = time.perf_counter()
    import jax

    from experiments._bench_robot_samplers import CompileMeter
    from sensorcal_jax.localization.robot.sampler import RobotSettings, localize_robot
    from sensorcal_jax.sim import simulate_robot

    import_s = time.perf_counter() - t0
    meter = CompileMeter()
    log = simulate_robot(n_sensors=n_sensors, n_steps=n_steps, noise="moderate", kind="relative_pose", seed=seed)
    out = []
    for i in range(n_calls):
        snap, t1, c1 = meter.snapshot(), time.perf_counter(), time.process_time()
        post = localize_robot(log, RobotSettings(), seed=seed)
        wall, cpu = time.perf_counter() - t1, time.process_time() - c1
        out.append(
            {
                "call": i + 1,
                "wall_s": wall,
                "cpu_s": cpu,
                "runtime_s": post.runtime_s,
                "map_s": post.map_result.runtime_s,
                "converged": post.converged,
                "psrf_trace": [float(v) for v in post.psrf_trace],
                "draws_per_restart": int(post.sensor_samples.shape[1]),
                "n_proposals": post.n_proposals,
                "compile": meter.since(snap),
                "load_average_after": list(os.getloadavg()),
            }
        )
        print(f"call {i + 1}: {wall:.1f}s, PSRF {post.psrf_trace}, compile {out[-1]['compile']}", flush=True)
    return {
        "import_s": import_s,
        "n_steps": log.n_steps,
        "n_sensors": log.n_sensors,
        "seed": seed,
        "compilation_cache_dir": jax.config.jax_compilation_cache_dir,
        "calls": out,
    }


def run_variants(cfg: dict, seed: int, log=print) -> dict:
    """Fresh processes: ``no_cache`` (2 calls, no persistent cache: the second call shows what stays compiled in
    memory), ``fresh_cache`` (an empty persistent cache: the first call fills it, the second reads it) and
    ``warm_cache`` (a new process on that filled cache: a later run of the driver)."""
    res = {}
    with tempfile.TemporaryDirectory(prefix="bench_robot_cache_") as cache:
        for variant in cfg["psrf_variants"]:
            n_calls = 1 if variant == "warm_cache" else cfg["psrf_calls"]
            fd, path = tempfile.mkstemp(suffix=".json")
            os.close(fd)
            cmd = [
                sys.executable,
                "-m",
                "experiments._bench_robot_psrf",
                "--out",
                path,
                "--steps",
                str(cfg["n_steps"]),
                "--sensors",
                str(cfg["n_sensors"]),
                "--seed",
                str(seed),
                "--calls",
                str(n_calls),
            ]
            env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR",)}
            if variant != "no_cache":
                cmd += ["--cache", cache]
            log(f"(c) {variant}: {n_calls} call(s) of localize_robot in a fresh process ...")
            t0 = time.perf_counter()
            p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=cfg["psrf_timeout"])
            if p.returncode != 0:
                raise RuntimeError(f"bench_robot (c) {variant} failed:\n{p.stderr[-3000:]}")
            with open(path) as f:
                res[variant] = json.load(f)
            os.remove(path)
            res[variant]["process_wall_s"] = time.perf_counter() - t0
            log(
                "  "
                + ", ".join(
                    f"call {c['call']}: {c['wall_s']:.1f}s (backend compile "
                    f"{c['compile']['backend_compile_s']:.1f}s, PSRF {c['psrf_trace'][-1]:.3f})"
                    for c in res[variant]["calls"]
                )
            )
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--sensors", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--calls", type=int, default=2)
    ap.add_argument("--cache", default=None, help="persistent compile cache directory (default: none)")
    a = ap.parse_args(argv)
    if a.cache:
        os.environ["SENSORCAL_JAX_CACHE"] = a.cache
        os.environ.pop("SENSORCAL_NO_JAX_CACHE", None)
        from sensorcal_jax.runs.config import enable_compile_cache

        enable_compile_cache()
    out = calls(a.steps, a.sensors, a.seed, a.calls)
    with open(a.out, "w") as f:
        json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
