"""Sparse range data at scale (issue 16): the data path of N-sensor networks, timed, with peak memory.

    python -m experiments.bench_sparse [--sizes 1000 4000 10000] [--out DIR] [--seed S] [--map] [--blas-threads K]

For each size N (sensors; density 200 per 200 x 200, so the square's side is 200 sqrt(N / 200); sensing range
50; directional readings; 2% anchors on a grid; ``gaussian_sqrt`` readings) one fresh Python process runs, each
step timed: simulate (sparse form), save_ranges, load_ranges (read + validate), validate_range_data (again, on
the dict), check_anchoring, build_range_data_coo (the neighbour tables), mds_map (landmark MDS above 1500 nodes)
and metrics.crlb (COO readings: sparse Fisher information, exact 2x2 blocks of J^-1); with ``--map`` also the
MAP refinement (optax L-BFGS, JAX).  Peak RSS is the process's own ``ru_maxrss`` (JAX imported, so ~0.3 GB of
it is the runtime).  Writes ``DIR/bench_sparse.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time


def one(n_sensors: int, seed: int, do_map: bool) -> dict:
    """Run the data path once for ``n_sensors`` in this process; returns timings (s), sizes and peak RSS."""
    import numpy as np

    from sensorcal_jax.io.ranges import load_ranges, save_ranges, validate_range_data
    from sensorcal_jax.localization.range import metrics
    from sensorcal_jax.localization.range.initial_map import mds_map, refine_map
    from sensorcal_jax.localization.range.prepare import check_anchoring
    from sensorcal_jax.localization.range.pslp import PSLPSettings
    from sensorcal_jax.models.range import MeasurementModel, build_range_data_coo
    from sensorcal_jax.sim import simulate_range_network

    t = {}
    side = 200.0 * math.sqrt(n_sensors / 200.0)
    model = MeasurementModel("gaussian_sqrt")

    def timed(name, f):
        t0 = time.perf_counter()
        out = f()
        t[name] = time.perf_counter() - t0
        return out

    data = timed(
        "simulate",
        lambda: simulate_range_network(
            seed=seed,
            n_sensors=n_sensors,
            area=side,
            sensing_range=50.0,
            directional=True,
            measurement=model,
            anchor_layout="grid",
            anchor_fraction=0.02,
            format="sparse",
        ),
    )
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "net.npz")
        timed("save", lambda: save_ranges(path, data))
        size = os.path.getsize(path)
        prob = timed("load_validate", lambda: load_ranges(path))
    timed("validate", lambda: validate_range_data(data))
    settings = PSLPSettings()
    timed("check_anchoring", lambda: check_anchoring(prob, settings))
    n = prob.n_nodes
    fixed = np.zeros(n, bool)
    fixed[prob.anchors] = True
    lo = np.tile(prob.area[0], (n, 1)).astype(float)
    hi = np.tile(prob.area[1], (n, 1)).astype(float)
    lo[fixed] = hi[fixed] = prob.anchor_positions
    rd = timed(
        "build_range_data",
        lambda: build_range_data_coo(n, *prob.readings_coo(), fixed, lo, hi, max_range=prob.max_range),
    )
    X, anchored, used = timed("mds_map", lambda: mds_map(prob))
    pairs = prob.pairs
    cr = timed("crlb", lambda: metrics.crlb(prob.positions, prob.anchors, (pairs, np.ones(len(pairs))), model))
    free = ~fixed
    rmse = lambda Y: float(np.sqrt(np.mean(np.sum((Y[free] - prob.positions[free]) ** 2, axis=1))))
    out = {
        "n_sensors": n_sensors,
        "n_nodes": n,
        "n_anchors": int(prob.anchors.size),
        "area_side": side,
        "n_readings": prob.n_readings,
        "k_neighbours": int(rd.nbr.shape[1]),
        "file_bytes": size,
        "landmarks": used,
        "anchored": anchored,
        "mds_rmse": rmse(X),
        "crlb_rmse": cr["rmse"],
        "crlb_cond": cr["cond"],
        "crlb_method": "sparse" if "solve" in cr else "dense",
    }
    if do_map:
        Y, it, g = timed("map_refine", lambda: refine_map(model, rd, X))
        out.update(map_rmse=rmse(Y), map_iterations=it)
    out["seconds"] = t
    out["total_s"] = sum(t.values())
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench_sparse", description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000, 10000])
    ap.add_argument("--out", default="runs/bench_sparse")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--map", action="store_true", help="also time the MAP refinement (JAX L-BFGS)")
    ap.add_argument(
        "--blas-threads",
        type=int,
        default=None,
        help="OPENBLAS/OMP/MKL_NUM_THREADS for the runs (default: as the environment says; on a "
        "shared machine 1 avoids spinning BLAS threads)",
    )
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)  # the per-size child process
    a = ap.parse_args(argv)
    if a.one is not None:
        print(json.dumps(one(a.one, a.seed, a.map)))
        return 0
    if any(s < 10 for s in a.sizes):
        ap.error("--sizes: every size must be at least 10 sensors")
    rows = []
    for n in a.sizes:
        cmd = [sys.executable, "-m", "experiments.bench_sparse", "--one", str(n), "--seed", str(a.seed)]
        env = dict(os.environ)
        if a.blas_threads is not None:
            for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
                env[k] = str(a.blas_threads)
        p = subprocess.run(cmd + (["--map"] if a.map else []), capture_output=True, text=True, env=env)
        if p.returncode != 0:
            print(p.stderr[-3000:], file=sys.stderr)
            return 1
        rows.append(json.loads(p.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        steps = "  ".join(f"{k} {v:.2f}" for k, v in r["seconds"].items())
        print(
            f"N={r['n_sensors']:6d} readings {r['n_readings']:7d}  total {r['total_s']:6.1f} s  peak RSS "
            f"{r['peak_rss_mb']:6.0f} MB  mds/crlb rmse {r['mds_rmse']:.2f}/{r['crlb_rmse']:.3f}  | {steps}",
            flush=True,
        )
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "bench_sparse.json"), "w") as f:
        json.dump(
            {
                "command": "python -m experiments.bench_sparse " + " ".join(argv or sys.argv[1:]),
                "blas_threads": a.blas_threads,
                "cpus": os.cpu_count(),
                "rows": rows,
            },
            f,
            indent=1,
        )
    print(f"wrote {os.path.join(a.out, 'bench_sparse.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
