"""Where does the noise model fail on real data?  Residuals of each log with the sensors held at their true positions.

    python -m experiments.robot_oracle configs/robot/mrclam.yaml [--out DIR] [--chunk 20]
                                       [--odometry-bias 1,0.9] [--odometry-slip 0.02,10]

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
  beside the chi-square quantile that a calibrated Gaussian would stay under 95 % of the time;
* ``odometry_steps``: the oracle path's per-step odometry residuals in nominal sds (translation, and heading
  change: rotation + rotation2, since the rotation towards a standing robot's next position is undefined), how
  large they get, how many pass 3 and 5 sds and their lag-1 autocorrelation; and the odometry log density
  log p(u | oracle path) under the white model and each ``--odometry-bias`` / ``--odometry-slip`` alternative
  (with the slip mixture's largest posterior slip probability over the steps): which odometry model the true
  path supports, and whether the slip component catches its large residuals.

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


def oracle_path(log, noise):
    """(GTSAM's batch ML, the true sensors in its frame, the oracle path (T + 1, 3)): GTSAM's map aligned to the
    truth, the path re-solved with the sensors pinned there and the start pose free (white odometry)."""
    import gtsam
    from gtsam.symbol_shorthand import L, X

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
    return ml, truth, poses


def oracle_increments(poses, u) -> np.ndarray:
    """The oracle path's increments (T, 3) in the model's (rotation, translation, rotation2) form nearest the
    odometry ``u``: a move against the heading is a negative translation (as the model's increments have it),
    not a half turn; and where the oracle moves under 5 mm the rotation is the odometry's and the translation the
    move along that direction (the direction of a sub-millimetre move is noise, and would read as a rotation of
    hundreds of sds)."""
    from sensorcal_jax.io.mrclam import _relative_odometry

    if u.shape[1] == 2:  # the two-component model: the rotation is the change of the direction of travel
        from sensorcal_jax.models.robot_reference import increments_from_poses

        return increments_from_poses(poses, 2)
    inc = _relative_odometry(np.column_stack([poses[:, :2], np.unwrap(poses[:, 2])]))
    turn = inc[:, 0] + inc[:, 2]
    back = np.abs(_wrap(inc[:, 0] - u[:, 0])) > np.pi / 2
    inc[back, 0] = _wrap(inc[back, 0] + np.pi)
    inc[back, 1] = -inc[back, 1]
    still = np.abs(inc[:, 1]) < 5e-3
    d = poses[1:, :2] - poses[:-1, :2]
    along = poses[:-1, 2] + u[:, 0]
    inc[still, 0] = u[still, 0]
    inc[still, 1] = (np.cos(along) * d[:, 0] + np.sin(along) * d[:, 1])[still]
    inc[:, 2] = _wrap(turn - inc[:, 0])
    return inc


def oracle_odometry(log, noise, poses, alternatives: dict) -> dict:
    """The module docstring's ``odometry_steps`` for the oracle path ``poses``; alternatives: {name: NoiseModel}."""
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.models import odometry_slip as osl
    from sensorcal_jax.models import robot as rm

    u = np.asarray(log.odometry, float)
    inc = oracle_increments(poses, u)
    sd = noise.odometry_sd(u)
    r_t = (inc[:, 1] - u[:, 1]) / sd[:, 1]
    rot = [0, 2][: u.shape[1] - 1]
    r_h = _wrap(inc[:, rot].sum(1) - u[:, rot].sum(1)) / np.sqrt(np.sum(sd[:, rot] ** 2, axis=1))
    out = {}
    for name, r in (("translation", r_t), ("heading", r_h)):
        a = np.abs(r)
        out[name] = {
            "rms": float(np.sqrt(np.mean(r * r))),
            "max": float(a.max()),
            "over_3": int(np.sum(a > 3)),
            "over_5": int(np.sum(a > 5)),
            "lag1_corr": float(np.corrcoef(r[:-1], r[1:])[0, 1]),
        }
    loglik = {}
    with jax.enable_x64(True):
        for name, nm in {"white": noise, **alternatives}.items():
            model = rm.prepare(u, log.step, log.sensor, log.z, log.kind, log.n_sensors, nm, dtype=jnp.float64)
            loglik[name] = float(rm.odometry_logdensity(jnp.asarray(inc), model))
            if nm.slip:
                resid = (inc - u) / sd
                resid[:, rot] = _wrap(inc[:, rot] - u[:, rot]) / sd[:, rot]
                resp = np.asarray(osl.slip_responsibility(jnp.asarray(resid), model.odo_slip))
                out[f"{name}_max_slip_probability"] = float(resp.max())
                out[f"{name}_steps_over_half"] = int(np.sum(resp.max(axis=1) > 0.5))
    out["odometry_loglik"] = loglik
    return out


def oracle_residuals(log, noise, chunk: int = 20, alternatives: dict | None = None) -> dict:
    """The module docstring's report for one range-bearing log with ``truth_sensors``."""
    from scipy.stats import chi2

    ml, truth, poses = oracle_path(log, noise)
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
    u = np.asarray(log.odometry, float)
    inc = oracle_increments(poses, u)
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
        "odometry_steps": oracle_odometry(log, noise, poses, alternatives or {}),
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
    ap.add_argument("--odometry-bias", nargs="+", metavar="SD,CORR", default=[], help="bias models to score")
    ap.add_argument("--odometry-slip", nargs="+", metavar="P,K", default=[], help="slip mixtures to score")
    a = ap.parse_args(argv)
    from dataclasses import replace

    from experiments import robot as driver
    from experiments.robot_evidence import _pairs
    from sensorcal_jax.localization.robot.compare import check_bias_pairs, check_slip_pairs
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
        bias = _pairs(a.odometry_bias, check_bias_pairs) or []
        slip = _pairs(a.odometry_slip, check_slip_pairs) or []
        cfg = driver.resolve_config(load_config(a.config))
        rows = []
        for trial in range(cfg["trials"]):
            log = driver.load_data(cfg, trial)
            noise = driver.noise_of(cfg) or log.noise or NoiseModel()
            alt = {f"bias {sd:g},{c:g}": replace(noise, odo_bias_sd=sd, odo_bias_corr=c) for sd, c in bias}
            alt.update({f"slip {p:g},{k:g}": replace(noise, odo_slip_p=p, odo_slip_k=k) for p, k in slip})
            row = {"trial": trial, "source": log.source, **oracle_residuals(log, noise, a.chunk, alt)}
            rows.append(row)
            ratios = [c["translation_ratio"] for c in row["odometry_chunks"]]
            print(
                f"trial {trial}: |mean residual| up to {row['max_abs_mean_z']:.1f} standard errors; "
                f"{a.chunk}-step translation ratios {min(ratios):.2f}-{max(ratios):.2f}; GTSAM chi2 "
                f"{row['gtsam_gls_chi2']:.0f} (95% of a calibrated map under {row['chi2_q95']:.0f})",
                flush=True,
            )
            o = row["odometry_steps"]
            print(
                f"  oracle path's odometry residuals (nominal sds): translation rms {o['translation']['rms']:.2f} "
                f"max {o['translation']['max']:.1f} lag-1 {o['translation']['lag1_corr']:.2f}; heading rms "
                f"{o['heading']['rms']:.2f} max {o['heading']['max']:.1f} lag-1 {o['heading']['lag1_corr']:.2f}; "
                "log p(u | oracle path) - white: "
                + ", ".join(f"{k} {v - o['odometry_loglik']['white']:+.1f}" for k, v in o["odometry_loglik"].items()),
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
