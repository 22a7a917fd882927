"""Run the Ch.7 MCMC and the filters people use on one log, and score them the same way.

Every method is reduced to a Gaussian sensor map (mean (n, 2), covariance (n, 2, 2)) in the
start-pose frame and scored by :func:`.posterior.score_map` (rigid alignment when the truth
lives in another frame, credible-ellipse coverage at each level).  The MCMC and the RBPF are
sample clouds: their Gaussian is the clouds' mean and covariance.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np

from ...models import robot as rm
from ...models.robot import NoiseModel
from .ekf import ekf_localize
from .gtsam_ml import gtsam_batch_ml
from .laplace import laplace_draws, laplace_log_evidence
from .metrics import cloud_gaussian, gaussian_draws, hausdorff_score, within_cloud_calibration
from .optimize import map_estimate
from .posterior import score_map
from .rbpf import rbpf_localize
from .sampler import model_of

__all__ = [
    "METHODS",
    "run_baselines",
    "score_gaussian",
    "score_all",
    "hausdorff_table",
    "laplace_sensor_samples",
    "scaled_noise",
    "noise_evidence_grid",
    "check_bias_pairs",
    "check_slip_pairs",
    "relative_loglik",
    "rbpf_configurations",
]

METHODS = ("ekf", "rbpf", "map", "laplace", "gtsam")


def score_gaussian(log, mean, cov, levels=(0.90, 0.95)) -> dict | None:
    if log.truth_sensors is None:
        return None
    out = {}
    for lv in levels:
        s = score_map(mean, cov, log.truth_sensors, log.truth_frame, level=lv)
        s.pop("alignment")
        out.update(s)
    return out


def run_baselines(log, noise, methods: dict, seed: int = 0, map_result=None) -> dict:
    """methods: ``{"ekf": {}, "rbpf": {"particles": [1000, 5000], "proposal": "motion"}, "map": {}, "gtsam": {}}``
    (any subset). Returns ``{name: {"result": obj, "mean", "cov", "runtime_s"[, "samples"]}}``; RBPF entries are
    named ``rbpf_K``.  gtsam is skipped (entry ``{"skipped": reason}``) when the package is not installed.
    With a correlated or slip-aware odometry noise (``not noise.white``) the filters and GTSAM, whose motion models
    are white, run its white part (a warning says so; the MAP and the Laplace oracle use the whole model)."""
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise ValueError(f"unknown baseline(s) {unknown}; known: {list(METHODS)}")
    if not noise.white and set(methods) & {"ekf", "rbpf", "gtsam"}:
        what = (
            f"correlated bias (odo_bias_sd {noise.odo_bias_sd:g}, odo_bias_corr {noise.odo_bias_corr:g})"
            if noise.correlated
            else f"slip events (odo_slip_p {noise.odo_slip_p:g}, odo_slip_k {noise.odo_slip_k:g}: the nominal sds)"
        )
        warnings.warn(
            f"the EKF, RBPF and GTSAM baselines model white odometry noise: they run without the {what}",
            stacklevel=2,
        )
    out = {}
    if "ekf" in methods:
        t0 = time.perf_counter()
        r = ekf_localize(log, noise)
        out["ekf"] = {"result": r, "mean": r.sensor_mean, "cov": r.sensor_cov, "runtime_s": time.perf_counter() - t0}
    if "rbpf" in methods:
        opts = dict(methods["rbpf"] or {})
        ks = opts.pop("particles", [1000])
        ks = [ks] if isinstance(ks, int) else list(ks)
        n_samples = int(opts.pop("n_samples", 4000))
        for k in ks:
            t0 = time.perf_counter()
            r = rbpf_localize(log, n_particles=int(k), noise=noise, seed=seed, **opts)
            samples = r.sample_sensors(seed, n_samples)
            m, c = cloud_gaussian(samples)
            out[f"rbpf_{k}"] = {
                "result": r,
                "mean": m,
                "cov": c,
                "samples": samples,
                "runtime_s": time.perf_counter() - t0,
            }
    if "map" in methods and map_result is not None:
        out["map"] = {
            "result": map_result,
            "mean": map_result.sensors[:, :2],
            "cov": None,
            "runtime_s": map_result.runtime_s,
        }
    if "laplace" in methods and map_result is not None:
        t0 = time.perf_counter()
        opts = methods["laplace"] if isinstance(methods["laplace"], dict) else {}
        samples = laplace_sensor_samples(log, noise, map_result, int(opts.get("n_samples", 4000)), seed)
        m, c = cloud_gaussian(samples)
        out["laplace"] = {
            "result": None,
            "mean": m,
            "cov": c,
            "samples": samples,
            "runtime_s": time.perf_counter() - t0 + map_result.runtime_s,
        }
    if "gtsam" in methods:
        try:
            t0 = time.perf_counter()
            r = gtsam_batch_ml(log, noise)
            out["gtsam"] = {
                "result": r,
                "mean": r.sensor_mean,
                "cov": r.sensor_cov,
                "runtime_s": time.perf_counter() - t0,
            }
        except ImportError as e:
            out["gtsam"] = {"skipped": str(e)}
    return out


def laplace_sensor_samples(log, noise, map_result, n: int = 4000, seed: int = 0) -> np.ndarray:
    """A Gaussian oracle (n, n_sensors, 2): paths from the Laplace approximation of the path density at the MAP
    (its full Hessian), each path's sensors drawn from their Gaussian conditional (Eq. 7.4), as the MCMC's are.
    What a perfect linearisation at the mode gives: the distance of the MCMC cloud from it measures how far the
    posterior is from Gaussian on these data."""
    model = model_of(log, noise)
    rng = np.random.default_rng(seed)
    w = laplace_draws(model, map_result.increments, n, rng)
    inc = np.asarray(model.odometry)[..., None] + np.asarray(model.odometry_sd)[..., None] * w
    mean, cov = rm.sensor_conditional(rm.poses_from_increments(jnp.asarray(inc, model.odometry.dtype)), model)[:2]
    mean, cov = np.moveaxis(np.asarray(mean, float), -1, 0), np.moveaxis(np.asarray(cov, float), -1, 0)
    return gaussian_draws(mean, cov, rng.standard_normal(mean.shape))


def score_all(log, baselines: dict, levels=(0.90, 0.95)) -> dict:
    """JSON-ready scores of every baseline (point estimates get an error only)."""
    out = {}
    for name, b in baselines.items():
        if "skipped" in b:
            out[name] = {"skipped": b["skipped"]}
            continue
        row = {
            "runtime_s": float(b["runtime_s"]),
            "sensor_mean": {str(i): np.asarray(v).tolist() for i, v in zip(log.sensor_ids, b["mean"])},
        }
        if b["cov"] is not None:
            row["sensor_cov"] = {str(i): np.asarray(v).tolist() for i, v in zip(log.sensor_ids, b["cov"])}
        if log.truth_sensors is not None:
            cov = b["cov"] if b["cov"] is not None else np.broadcast_to(np.eye(2) * 1e-12, (log.n_sensors, 2, 2))
            s = score_gaussian(log, b["mean"], cov, levels)
            if b["cov"] is None:
                s = {k: v for k, v in s.items() if not k.startswith("coverage")}
            row.update(s)
        out[name] = row
    return out


def hausdorff_table(
    mcmc_samples, baselines: dict, ekf_samples: int = 4000, M: int = 5, N: int = 480, q: float = 0.95, seed: int = 0
) -> dict:
    """Table 7.2: within-cloud calibration of the MCMC cloud and each baseline's distance to it in sd units."""
    mu, sigma, _ = within_cloud_calibration(mcmc_samples, M=M, N=N, q=q, seed=seed)
    rows = {"mcmc_within_cloud": {"mu": float(mu), "sigma": float(sigma), "M": M, "N": N}}
    for name, b in baselines.items():
        if "skipped" in b:
            continue
        if "samples" in b:
            cloud = b["samples"]
        elif name == "ekf":
            cloud = b["result"].sample_sensors(seed, ekf_samples)
        else:
            continue
        s = hausdorff_score(mcmc_samples, cloud, M=M, N=N, q=q, seed=seed)
        rows[name] = {"distance": float(s["distance"]), "z": float(s["z"])}
    return rows


def scaled_noise(
    noise,
    k_odo: float,
    k_meas: float,
    bias_sd: float | None = None,
    bias_corr: float | None = None,
    slip_p: float | None = None,
    slip_k: float | None = None,
):
    """The noise model with its odometry sds (fractions and floors) x k_odo and its sighting sds x k_meas; with
    ``bias_sd`` / ``bias_corr`` also the correlated odometry bias of ``models.odometry_bias`` set to them, with
    ``slip_p`` / ``slip_k`` the slip events of ``models.odometry_slip``."""
    out = replace(
        noise,
        rot_frac=noise.rot_frac * k_odo,
        trans_frac=noise.trans_frac * k_odo,
        rot_floor=noise.rot_floor * k_odo,
        trans_floor=noise.trans_floor * k_odo,
        meas_pos_sd=noise.meas_pos_sd * k_meas,
        meas_ang_sd=noise.meas_ang_sd * k_meas,
    )
    if bias_sd is not None:
        out = replace(out, odo_bias_sd=float(bias_sd), odo_bias_corr=float(bias_corr or 0.0))
    if slip_p is not None:
        out = replace(out, odo_slip_p=float(slip_p), odo_slip_k=float(slip_k if slip_k is not None else out.odo_slip_k))
    return out


def check_bias_pairs(pairs) -> None:
    """ValueError (naming the field) unless every ``(sd, corr)`` is a valid correlated odometry bias: the noise
    model's own check (``NoiseModel.odo_bias_sd`` >= 0, ``odo_bias_corr`` in [0, 1), finite numbers)."""
    for sd, corr in pairs:
        NoiseModel(odo_bias_sd=sd, odo_bias_corr=corr)


def check_slip_pairs(pairs) -> None:
    """ValueError (naming the field) unless every ``(p, k)`` is a valid slip mixture (``NoiseModel.odo_slip_p``
    in [0, 1), ``odo_slip_k`` >= 1, finite numbers)."""
    for p, k in pairs:
        NoiseModel(odo_slip_p=p, odo_slip_k=k)


def _evidence_points(k_odo, k_meas, bias, slip) -> list[tuple]:
    """The grid of :func:`noise_evidence_grid`: (k_odo, k_meas[, bias sd, corr][, slip p, k]) per point."""
    points = [(float(ko), float(km)) for ko in k_odo for km in k_meas]
    if slip is None:
        return points if bias is None else [p + (float(sd), float(rho)) for p in points for sd, rho in bias]
    # three odometry models as alternatives: white (0, 0, 0, 1), each bias (sd, corr, 0, 1), each slip (0, 0, p, k)
    models = [(0.0, 0.0, 0.0, 1.0)]
    models += [(float(sd), float(rho), 0.0, 1.0) for sd, rho in (bias or []) if sd > 0]
    models += [(0.0, 0.0, float(sp), float(sk)) for sp, sk in slip if sp > 0]
    return [p + m for p in points for m in dict.fromkeys(models)]


def noise_evidence_grid(log, noise, k_odo, k_meas, map_steps: int = 2000, bias=None, slip=None) -> dict:
    """The Laplace log evidence (:func:`.laplace.laplace_log_evidence`, at the Rao-Blackwellized path density's
    mode) of ``log`` under ``noise`` scaled by every pair of factors (``scaled_noise``): {"log_evidence":
    {"k_odo,k_meas": value}, "best": [k_odo, k_meas], "best_minus_given": nats of the best over the unscaled
    model, "margin": nats of the best over the runner-up}.  bias: optional ``[(sd, corr), ...]`` of the correlated
    odometry bias, crossed with the factors (keys and ``best`` then carry ``sd, corr`` too; ``(0, 0)`` is the
    white model).  slip: optional ``[(p, k), ...]`` of the slip-aware mixture (``models.odometry_slip``); then
    every key carries ``bias sd, corr, slip p, k`` and the white model (``0,0,0,1``), each bias and each slip are
    the alternatives compared (the slip mixture's Laplace evidence is approximate: see ``models.odometry_slip``).
    No truth is used."""
    grid = {}
    for p in _evidence_points(k_odo, k_meas, bias, slip):
        model = model_of(log, scaled_noise(noise, *p))
        mode = map_estimate(model, "lbfgs", map_steps, exact=False).increments
        grid[",".join(f"{x:g}" for x in p)] = laplace_log_evidence(model, mode)
    ranked = sorted(grid, key=grid.get, reverse=True)
    best = ranked[0]
    if slip is not None:
        given = "1,1,0,0,0,1"
    else:
        given = "1,1,0,0" if bias is not None else "1,1"
    out = {
        "log_evidence": grid,
        "best": [float(x) for x in best.split(",")],
        "best_minus_given": grid[best] - grid.get(given, float("nan")),
        "margin": grid[best] - grid[ranked[1]] if len(ranked) > 1 else float("nan"),
    }
    if slip is not None or bias is not None:  # the best point of each odometry model, and the chosen one's lead
        family = {k: _odometry_family(k) for k in grid}
        out["by_model"] = {f: max(grid[k] for k in grid if family[k] == f) for f in dict.fromkeys(family.values())}
        out["model"] = family[best]
        others = [v for f, v in out["by_model"].items() if f != out["model"]]
        out["model_margin"] = grid[best] - max(others) if others else float("nan")
    return out


def _odometry_family(key: str) -> str:
    """'white', 'bias' or 'slip': the odometry model of a :func:`noise_evidence_grid` key."""
    x = [float(v) for v in key.split(",")]
    if len(x) > 2 and x[2] > 0:
        return "bias"
    return "slip" if len(x) > 4 and x[4] > 0 else "white"


def relative_loglik(log, noise, poses, sensors) -> np.ndarray:
    """Fig. 7.12: the log likelihood of configurations (path and map) minus that of the ground truth, (S,).

    poses (S, T + 1, 3) with pose 0 at the origin, sensors (S, n, 2), in the start frame; the log needs
    ``truth_poses`` and start-frame ``truth_sensors``.  The likelihood is the model's exact joint density
    (Eq. 7.1, float64); for relative-pose logs, whose sensor orientations are not part of the truth, every
    configuration's (the truth's too) orientations are those of its path's sensor conditional."""
    if log.truth_poses is None or log.truth_sensors is None or log.truth_frame != "start":
        raise ValueError("relative_loglik needs the true path and the true sensors in the start frame")
    poses, sensors = np.asarray(poses, float), np.asarray(sensors, float)
    S = poses.shape[0]
    if poses.shape != (S, log.n_steps + 1, 3) or sensors.shape != (S, log.n_sensors, 2):
        raise ValueError(
            f"poses must be (S, {log.n_steps + 1}, 3) and sensors (S, {log.n_sensors}, 2), got "
            f"{poses.shape} and {sensors.shape}"
        )
    with jax.enable_x64(True):
        model = rm.prepare(log.odometry, log.step, log.sensor, log.z, log.kind, log.n_sensors, noise, dtype=jnp.float64)
        # the truth as one more chain: one program per log shape, shared by every trial and method
        p = np.concatenate([poses, np.asarray(log.truth_poses, float)[None]])
        m = np.concatenate([sensors, np.asarray(log.truth_sensors, float)[None, :, :2]])
        values = np.asarray(
            _configuration_loglik(jnp.moveaxis(jnp.asarray(p), 0, -1), jnp.moveaxis(jnp.asarray(m), 0, -1), model)
        )
    return values[:-1] - values[-1]


@jax.jit
def _configuration_loglik(poses, sensors, model):
    """Exact joint log density of configurations: poses (T + 1, 3, c), sensors (n, 2, c) -> (c,)."""
    inc = rm.increments_from_poses(poses, model.odometry.shape[1])
    if model.kind == "relative_pose":
        phi = rm.sensor_conditional(rm.poses_from_increments(inc), model)[2]
        sensors = jnp.concatenate([sensors, phi[:, None]], axis=1)
    return rm.joint_logdensity(inc, sensors, model)


def rbpf_configurations(result, n: int, seed: int = 0):
    """n final RBPF configurations (paths (n, T + 1, 3), sensors (n, n_sensors, 2)): particles drawn on their
    weights, each with its path traced back through the resampling and its sensors drawn from its Gaussians."""
    rng = np.random.default_rng(seed)
    w = np.exp(result.log_weights - np.max(result.log_weights))
    idx = rng.choice(w.size, size=n, p=w / w.sum())
    paths = result.paths()[idx]
    mean, cov = result.sensor_mean[idx], result.sensor_cov[idx]
    return paths, gaussian_draws(mean, cov, rng.standard_normal(mean.shape))
