"""Where does the noise model fail on real data?  Residuals of each log with the sensors held at their true positions.

    python -m experiments.robot_oracle configs/robot/mrclam.yaml [--out DIR] [--chunk 20]

An oracle check (it uses the truth, so it diagnoses, it does not fit anything): for every trial of a Ch.7
config whose log has true sensor positions, GTSAM's batch ML map is aligned to the truth, the truth is mapped
into the start-pose frame, and the path is re-solved with the sensors pinned there and the start pose free
(GTSAM, the log's noise model).  Given that path it reports

* per sensor, the mean range and bearing residual of its sightings and their standard errors: a white
  measurement noise puts those means within a few standard errors of 0;
* the odometry over consecutive stretches of ``--chunk`` steps: the oracle path's translation over the
  odometry's, and its heading change minus the odometry's (a white odometry noise keeps those near 1 and 0);
* ``solve_ok``: whether that path fits the sightings at all (residual sds under 3x the model's); it does not
  when GTSAM's map, the starting point, is far off (seen on simulated logs where Levenberg-Marquardt stops at
  its first iteration), and then nothing else in the row means anything;
* the chi-square of GTSAM's map against the truth after the generalised (covariance-weighted) alignment,
  beside the chi-square quantile that a calibrated Gaussian would stay under 95 % of the time.

Writes ``oracle.json``; needs GTSAM (``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

from experiments._scripts import script_parser


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def gls_chi2(mean, cov, truth) -> np.ndarray:
    """Per-sensor squared Mahalanobis distance of the map (mean, cov) from the truth after the rigid transform of
    the truth that minimises their sum (the truth's frame is unknown); starts from the unweighted alignment."""
    from scipy.optimize import least_squares

    from sensorcal_jax.localization.robot.metrics import rigid_align

    Li = np.linalg.inv(np.linalg.cholesky(cov))
    R0, t0 = rigid_align(truth, mean)

    def res(p):
        c, s = np.cos(p[0]), np.sin(p[0])
        return np.einsum("nij,nj->ni", Li, mean - truth @ np.array([[c, -s], [s, c]]).T - p[1:]).ravel()

    sol = least_squares(res, np.r_[np.arctan2(R0[1, 0], R0[0, 0]), t0])
    return np.sum(res(sol.x).reshape(-1, 2) ** 2, axis=1)


def oracle_residuals(log, noise, chunk: int = 20) -> dict:
    """The module docstring's report for one range-bearing log with ``truth_sensors``."""
    import gtsam
    from gtsam.symbol_shorthand import L, X
    from scipy.stats import chi2

    from sensorcal_jax.io.mrclam import _relative_odometry
    from sensorcal_jax.localization.robot.gtsam_ml import build_graph, gtsam_batch_ml
    from sensorcal_jax.localization.robot.metrics import apply_rigid, rigid_align

    if log.kind != "range_bearing" or log.truth_sensors is None:
        raise ValueError("the oracle check needs a range-bearing log with true sensor positions")
    ml = gtsam_batch_ml(log, noise)
    R, t = rigid_align(log.truth_sensors, ml.sensor_mean)
    truth = apply_rigid(log.truth_sensors, R, t)
    graph, values = build_graph(log, noise, initial={"poses": ml.pose_mean, "sensors": truth})
    graph.remove(0)  # the prior pinning pose 0 at the origin: the pinned sensors define the frame now
    for i in range(log.n_sensors):
        graph.add(gtsam.PriorFactorPoint2(L(i), truth[i], gtsam.noiseModel.Isotropic.Sigma(2, 1e-4)))
    sol = gtsam.LevenbergMarquardtOptimizer(graph, values, gtsam.LevenbergMarquardtParams()).optimize()
    poses = np.array([[p.x(), p.y(), p.theta()] for p in (sol.atPose2(X(k)) for k in range(log.n_steps + 1))])
    z, s = np.asarray(log.z, float), poses[log.step]
    d = truth[log.sensor] - s[:, :2]
    r_res = z[:, 0] - np.hypot(d[:, 0], d[:, 1])
    b_res = _wrap(z[:, 1] - _wrap(np.arctan2(d[:, 1], d[:, 0]) - s[:, 2]))
    per_sensor = []
    for i in range(log.n_sensors):
        k = log.sensor == i
        n = int(k.sum())
        row = {"sensor": log.sensor_ids[i], "sightings": n}
        if n >= 2:
            for name, x in (("range", r_res[k]), ("bearing", b_res[k])):
                se = float(x.std(ddof=1) / np.sqrt(n))
                row[f"{name}_mean"], row[f"{name}_se"] = float(x.mean()), se
                row[f"{name}_z"] = float(x.mean() / se) if se > 0 else None
        per_sensor.append(row)
    inc = _relative_odometry(np.column_stack([poses[:, :2], np.unwrap(poses[:, 2])]))
    u = np.asarray(log.odometry, float)
    chunks = []
    for a in range(0, log.n_steps - chunk + 1, chunk):
        sl = slice(a, a + chunk)
        heading = lambda v, sl=sl: np.sum(_wrap(v[sl, 0] + (v[sl, 2] if v.shape[1] > 2 else 0.0)))
        chunks.append(
            {
                "steps": [a, a + chunk],
                "translation_ratio": float(inc[sl, 1].sum() / max(u[sl, 1].sum(), 1e-9)),
                "heading_error": float(heading(inc) - heading(u)),
            }
        )
    d2 = gls_chi2(ml.sensor_mean, ml.sensor_cov, log.truth_sensors)
    dof = 2 * log.n_sensors - 3
    zs = [abs(r[k]) for r in per_sensor for k in ("range_z", "bearing_z") if r.get(k) is not None]
    ok = bool(r_res.std() < 3 * noise.meas_pos_sd and b_res.std() < 3 * noise.meas_ang_sd)
    if not ok:
        import warnings

        warnings.warn(
            f"{log.source}: the pinned-sensor path solve did not fit the sightings (residual sds "
            f"{r_res.std():.3g} m, {b_res.std():.3g} rad against the model's {noise.meas_pos_sd:g}, "
            f"{noise.meas_ang_sd:g}): GTSAM's map, its starting point, is likely wrong; the report is not "
            f"meaningful",
            stacklevel=2,
        )
    return {
        "solve_ok": ok,
        "gtsam_iterations": ml.iterations,
        "per_sensor": per_sensor,
        "odometry_chunks": chunks,
        "range_residual_sd": float(r_res.std()),
        "bearing_residual_sd": float(b_res.std()),
        "max_abs_mean_z": float(max(zs)) if zs else None,
        "gtsam_gls_chi2": float(d2.sum()),
        "chi2_dof": dof,
        "chi2_q95": float(chi2.ppf(0.95, dof)),
        "gtsam_gls_coverage_95": float(np.mean(d2 < chi2.ppf(0.95, 2))),
    }


def main(argv=None) -> int:
    ap = script_parser("robot_oracle", __doc__)
    ap.add_argument("config")
    ap.add_argument("--out", help="output directory (default runs/<config name>_oracle)")
    ap.add_argument("--chunk", type=int, default=20, help="odometry stretch length in steps (default 20)")
    a = ap.parse_args(argv)
    from experiments import robot as driver
    from sensorcal_jax.models.robot import NoiseModel
    from sensorcal_jax.runs.config import ConfigError, load_config

    if a.chunk < 1:
        print("error: --chunk must be >= 1", file=sys.stderr)
        return 2
    try:
        import gtsam  # noqa: F401
    except ImportError:
        print('error: the oracle check needs GTSAM: pip install -e ".[bench]"', file=sys.stderr)
        return 2
    try:
        cfg = driver.resolve_config(load_config(a.config))
        rows = []
        for trial in range(cfg["trials"]):
            log = driver.load_data(cfg, trial)
            noise = driver.noise_of(cfg) or log.noise or NoiseModel()
            row = {"trial": trial, "source": log.source, **oracle_residuals(log, noise, a.chunk)}
            rows.append(row)
            ratios = [c["translation_ratio"] for c in row["odometry_chunks"]]
            print(
                f"trial {trial}: |mean residual| up to {row['max_abs_mean_z']:.1f} standard errors; "
                f"{a.chunk}-step translation ratios {min(ratios):.2f}-{max(ratios):.2f}; GTSAM chi2 "
                f"{row['gtsam_gls_chi2']:.0f} (95% of a calibrated map under {row['chi2_q95']:.0f})",
                flush=True,
            )
    except (ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = a.out or os.path.join("runs", os.path.splitext(os.path.basename(a.config))[0] + "_oracle")
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "oracle.json"), "w") as f:
        json.dump({"config": a.config, "chunk": a.chunk, "trials": rows}, f, indent=1)
    print(f"wrote {out}/oracle.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
