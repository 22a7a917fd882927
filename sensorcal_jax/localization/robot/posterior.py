"""The result of a robot-assisted localization (Ch.7): sensor-map and path draws that summarise, plot and save
themselves."""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass

import numpy as np

from ...figstyle import DRAWS_LABEL, legend_right
from .metrics import apply_rigid, cloud_gaussian, ellipse_coverage, gaussian_draws, rigid_align

__all__ = ["RobotPosterior", "score_map"]


def score_map(mean, cov, truth, truth_frame: str, samples=None, level: float = 0.95) -> dict:
    """Error of a Gaussian sensor map (mean (n, 2), cov (n, 2, 2)) against the truth: in the start frame
    directly, otherwise after the rigid alignment of the mean onto the truth (the same transform is applied to
    the covariances and to ``samples`` (..., n, 2), which are returned aligned)."""
    mean, cov, truth = (np.asarray(a, float) for a in (mean, cov, truth))
    truth = truth[:, :2]
    if truth_frame == "start":
        R, t = np.eye(2), np.zeros(2)
    else:
        R, t = rigid_align(mean, truth)
    m = apply_rigid(mean, R, t)
    c = R @ cov @ R.T
    err = np.linalg.norm(m - truth, axis=1)
    out = {
        "sensor_rmse" + ("" if truth_frame == "start" else "_aligned"): float(np.sqrt(np.mean(err**2))),
        f"coverage_{int(round(level * 100))}": float(ellipse_coverage(m, c, truth, level)),
        "per_sensor_error": err.tolist(),
        "alignment": {"R": R.tolist(), "t": t.tolist()},
    }
    if samples is not None:
        out["_aligned_samples"] = apply_rigid(np.asarray(samples, float), R, t)
    return out


@dataclass
class RobotPosterior:
    sensor_samples: np.ndarray  # (restarts, draws, n, 2)
    pose_samples: np.ndarray  # (restarts, kept draws, T + 1, 3)
    pose_draw_index: np.ndarray  # which draws the pose samples are
    logdensity: np.ndarray  # (restarts, draws) log density of the sampled state (RB: of the path)
    log: object  # RobotLog
    settings: object
    noise: object
    map_result: object  # MAPResult
    psrf_trace: list
    converged: bool
    n_proposals: int  # per restart
    runtime_s: float
    scales: np.ndarray
    acceptance: np.ndarray  # (n_moves, n_sites) sampling-phase acceptance, pooled over restarts
    block_acceptance: float | None = None  # the whole-path Laplace moves' acceptance (None: not used)
    seed: int = 0
    draw_acceptance: np.ndarray | None = None  # (restarts, draws) share of proposals accepted in the draw's steps

    def __repr__(self) -> str:
        r, d, n, _ = self.sensor_samples.shape
        return (
            f"RobotPosterior({n} sensors, {self.pose_samples.shape[2] - 1} steps, {r} restarts x {d} draws, "
            f"{'converged' if self.converged else 'not converged'}, {self.runtime_s:.1f} s)"
        )

    @classmethod
    def from_draws(
        cls,
        *,
        log,
        noise,
        settings,
        draws,
        map_result,
        psrf_trace,
        converged,
        n_proposals,
        runtime_s,
        scales,
        acceptance,
        seed,
        block_acceptance=None,
        draw_acceptance=None,
    ):
        chains_first = lambda x: np.moveaxis(np.asarray(x), -1, 0)  # (draw, ..., chain) -> (chain, draw, ...)
        mean = chains_first(draws["sensor"])  # (C, D, n, 2)
        if "sensor_cov" in draws:  # Rao-Blackwellized: one draw from each sample's Gaussian conditional
            cov = chains_first(draws["sensor_cov"])
            eps = np.random.default_rng([seed, 7]).standard_normal(mean.shape)
            sensors = gaussian_draws(mean, cov, eps)
        else:
            sensors = mean.astype(float)
        n_draws = mean.shape[1]
        keep = np.unique(np.linspace(0, n_draws - 1, min(n_draws, settings.max_pose_draws)).round().astype(int))
        poses = chains_first(draws["poses"])[:, keep]
        return cls(
            sensors,
            poses.astype(float),
            keep,
            chains_first(draws["logdensity"]).astype(float),
            log,
            settings,
            noise,
            map_result,
            list(psrf_trace),
            bool(converged),
            int(n_proposals),
            float(runtime_s),
            scales,
            acceptance,
            block_acceptance,
            int(seed),
            None if draw_acceptance is None else np.asarray(draw_acceptance, float),
        )

    # -- statistics -------------------------------------------------------------
    @property
    def flat_sensors(self) -> np.ndarray:
        return self.sensor_samples.reshape(-1, *self.sensor_samples.shape[2:])

    @property
    def mean(self) -> np.ndarray:
        return self.flat_sensors.mean(0)

    @property
    def cov(self) -> np.ndarray:
        return cloud_gaussian(self.flat_sensors)[1]

    @property
    def psrf_max(self) -> float:
        return float(self.psrf_trace[-1]) if self.psrf_trace else float("nan")

    def score(self, level: float = 0.95) -> dict | None:
        if self.log.truth_sensors is None:
            return None
        out = score_map(self.mean, self.cov, self.log.truth_sensors, self.log.truth_frame, level=level)
        out.pop("alignment")
        return out

    def summary(self) -> dict:
        ids = [str(i) for i in self.log.sensor_ids]
        out = {
            "n_steps": self.log.n_steps,
            "n_sensors": self.log.n_sensors,
            "n_sightings": self.log.n_sightings,
            "n_restarts": int(self.sensor_samples.shape[0]),
            "n_draws": int(self.sensor_samples.shape[1]),
            "psrf_max": self.psrf_max,
            "stop_rule": self.settings.stop,
            "converged": self.converged,
            "psrf_trace": [float(v) for v in self.psrf_trace],
            "n_proposals": self.n_proposals,
            "runtime_s": self.runtime_s,
            "kind": self.log.kind,
            "blocking": self.settings.blocking,
            "rao_blackwell": self.settings.rao_blackwell,
            "mean_acceptance": float(np.mean(self.acceptance[0][self.acceptance[0] > 0]))
            if np.any(self.acceptance[0] > 0)
            else None,
            "sensor_mean": {k: v.tolist() for k, v in zip(ids, self.mean)},
            "sensor_cov": {k: v.tolist() for k, v in zip(ids, self.cov)},
            "block_acceptance": self.block_acceptance,
            "block_moves": self.settings.block_moves,
            "map_sensor": {k: v[:2].tolist() for k, v in zip(ids, self.map_result.sensors)},
            "dropped": dict(self.log.dropped),
        }
        sc = self.score()
        if sc is not None:
            out.update(sc)
        return out

    # -- output -----------------------------------------------------------------
    def to_inference_data(self):
        import arviz as az  # deferred: arviz (xarray, netCDF: about 1 s) only for InferenceData

        T1 = self.pose_samples.shape[2]
        constant, cdims = {}, {}
        if self.log.truth_sensors is not None:  # a notebook can score the run without the simulator
            constant["truth_sensor"] = np.asarray(self.log.truth_sensors, float)[:, :2]
            cdims["truth_sensor"] = ["sensor_id", "coord"]
        if self.log.truth_poses is not None:
            constant["truth_pose"] = np.asarray(self.log.truth_poses, float)
            cdims["truth_pose"] = ["step", "pose_coord"]
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="More chains")
            idata = az.from_dict(
                posterior={"sensor": self.sensor_samples[:, self.pose_draw_index], "pose": self.pose_samples},
                sample_stats={
                    "lp": self.logdensity[:, self.pose_draw_index],
                    **(
                        {}
                        if self.draw_acceptance is None
                        else {"acceptance_rate": self.draw_acceptance[:, self.pose_draw_index]}
                    ),
                },
                constant_data=constant or None,
                dims={"sensor": ["sensor_id", "coord"], "pose": ["step", "pose_coord"], **cdims},
                coords={
                    "sensor_id": [str(i) for i in self.log.sensor_ids],
                    "coord": ["x", "y"],
                    "step": np.arange(T1),
                    "pose_coord": ["x", "y", "theta"],
                },
                attrs={
                    "draws_thinned_to": int(len(self.pose_draw_index)),
                    "draws_total": int(self.sensor_samples.shape[1]),
                    "truth_frame": str(self.log.truth_frame),
                    "block_acceptance": float("nan") if self.block_acceptance is None else float(self.block_acceptance),
                },
            )
        return idata

    def to_netcdf(self, path) -> None:
        """ArviZ: ``sensor`` (chain, draw, sensor_id, coord) and ``pose`` (chain, draw, step, pose_coord), both at
        the kept (evenly thinned) draws; ``sample_stats.lp`` (the sampled state's log density) and
        ``acceptance_rate`` (the share of proposals accepted in the steps before each kept draw); where known
        ``constant_data.truth_sensor`` / ``truth_pose`` (in the frame ``attrs["truth_frame"]`` names); the
        summary is computed from every draw."""
        self.to_inference_data().to_netcdf(str(path))

    def save_summary(self, path) -> None:
        with open(path, "w") as f:
            json.dump(self.summary(), f, indent=1)

    def plot(self, ax=None, ekf=None, title: str | None = None, max_points: int = 4000):
        """Sample clouds (Figs. 7.4-7.11): each sensor's draws, the truth (crosses), the posterior-mean path;
        ``ekf``: an object with ``sensor_mean``/``sensor_cov`` drawn as 3-sigma ellipses.  Axes in metres, the
        legend right of the axes."""
        import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

        if ax is None:
            _, ax = plt.subplots(figsize=(7.5, 6))
        sc = None
        aligned = self.flat_sensors
        if self.log.truth_sensors is not None:
            sc = score_map(self.mean, self.cov, self.log.truth_sensors, self.log.truth_frame, samples=aligned)
            aligned = sc["_aligned_samples"]
        R = np.asarray(sc["alignment"]["R"]) if sc else np.eye(2)
        t = np.asarray(sc["alignment"]["t"]) if sc else np.zeros(2)
        idx = np.random.default_rng(0).permutation(aligned.shape[0])[:max_points]
        for i in range(aligned.shape[1]):
            ax.plot(aligned[idx, i, 0], aligned[idx, i, 1], ".", ms=1.5, alpha=0.4, label=DRAWS_LABEL)
        path = self.pose_samples.reshape(-1, *self.pose_samples.shape[2:]).mean(0)[:, :2] @ R.T + t
        ax.plot(path[:, 0], path[:, 1], "-", color="0.5", lw=0.8, label="posterior-mean robot path")
        if self.log.truth_poses is not None and self.log.truth_frame == "start":
            tp = self.log.truth_poses
            ax.plot(tp[:, 0], tp[:, 1], ":", color="k", lw=0.8, label="truth (robot path)")
        if self.log.truth_sensors is not None:
            tr = np.asarray(self.log.truth_sensors)[:, :2]
            ax.plot(tr[:, 0], tr[:, 1], "rx", ms=8, mew=2, label="truth (sensor position)")
        if ekf is not None:
            for m, c in zip(np.asarray(ekf.sensor_mean), np.asarray(ekf.sensor_cov)):
                _ellipse(ax, m @ R.T + t, R @ c @ R.T, n_sd=3.0, color="b", label="EKF 3-sigma ellipse")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        legend_right(ax)
        restarts = self.sensor_samples.shape[0]
        ax.set_title(title or f"sensor positions: MCMC, {restarts} restarts (max PSRF {self.psrf_max:.2f})")
        return ax


def _ellipse(ax, mean, cov, n_sd=3.0, **kw):
    from matplotlib.patches import Ellipse  # deferred: matplotlib only when plotting

    vals, vecs = np.linalg.eigh(np.asarray(cov, float))
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    w, h = 2 * n_sd * np.sqrt(np.maximum(vals[::-1], 0))
    ax.add_patch(Ellipse(tuple(mean), w, h, angle=angle, fill=False, lw=1.0, **kw))
