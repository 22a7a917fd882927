"""The result of a range-only localization: a particle posterior that summarises, plots and saves itself."""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from .. import metrics
from ..models.range import MeasurementModel, observation_weights

__all__ = ["RangePosterior"]


@dataclass
class RangePosterior:
    samples: np.ndarray  # (particles, draws, N, 2): chains = particles
    problem: object  # RangeProblem
    truth: np.ndarray | None  # ground truth in the posterior's frame (None if unknown)
    fixed: np.ndarray  # (N,) bool
    model: MeasurementModel
    settings: object
    n_proposals: int  # per particle
    runtime_s: float
    stage_history: list = field(default_factory=list)
    trace: np.ndarray | None = None  # mean log density per window/draw
    acceptance: np.ndarray | None = None  # (N,) final-stage acceptance rates
    scales: np.ndarray | None = None  # (N,) final proposal scales
    kernel_info: dict | None = None  # final stage run by NUTS: acceptance, divergences, step size...

    # -- basic statistics -------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self.samples.shape[2]

    @property
    def flat_samples(self) -> np.ndarray:
        return self.samples.reshape(-1, self.n_nodes, 2)

    @property
    def mean(self) -> np.ndarray:
        return self.flat_samples.mean(0)

    @property
    def cov(self) -> np.ndarray:
        x = self.flat_samples - self.mean
        return np.einsum("snc,snd->ncd", x, x) / max(x.shape[0] - 1, 1)

    def crlb(self) -> dict | None:
        if self.truth is None or self.settings.frame is not None:
            return None
        w = observation_weights(self.problem.ranges, self.problem.directional)
        return metrics.crlb(self.truth, np.flatnonzero(self.fixed), w, self.model)

    def initial_errors(self) -> np.ndarray | None:
        """Per-sensor Eq. 6.3 error after the beacon-only stage (iterative algorithms only)."""
        if self.truth is None or not self.stage_history or self.settings.algorithm == "standard":
            return None
        first = self.stage_history[0]["positions"]
        return metrics.per_sensor_error(first, self.truth)

    def initial_error(self) -> float | None:
        """Mean Eq. 6.3 error after the beacon-only stage (iterative algorithms only)."""
        e = self.initial_errors()
        return None if e is None else float(np.mean(e[~self.fixed]))

    def error_curve(self) -> list[tuple[int, float]]:
        """(proposals per particle, mean Eq. 6.3 error) after every stage (Fig. 6.2)."""
        if self.truth is None:
            return []
        return [(h["proposals"], float(np.mean(metrics.per_sensor_error(h["positions"], self.truth)[~self.fixed])))
                for h in self.stage_history]

    def summary(self) -> dict:
        """JSON-ready dict: sizes, runtime, posterior mean/cov, and scores where the truth is known."""
        from ..mcmc import diagnostics

        out = {
            "n_nodes": int(self.n_nodes),
            "n_particles": int(self.samples.shape[0]),
            "n_draws": int(self.samples.shape[1]),
            "n_proposals": int(self.n_proposals),
            "runtime_s": float(self.runtime_s),
            "algorithm": self.settings.algorithm,
            "measurement_model": self.model.kind,
            "posterior_mean": self.mean.tolist(),
            "posterior_cov": self.cov.tolist(),
        }
        free = ~self.fixed
        if self.samples.shape[1] >= 4:
            rh = diagnostics.split_rhat(self.samples[:, :, free, :])
            out["max_split_rhat"] = float(np.max(rh))
        if self.acceptance is not None:
            out["mean_acceptance"] = float(np.mean(self.acceptance[free]))
        if self.kernel_info is not None:
            out["final_kernel"] = dict(self.kernel_info)
        if self.truth is not None:
            cr = self.crlb()
            summ = metrics.localization_summary(self.flat_samples, self.truth, np.flatnonzero(self.fixed),
                                                crlb_cov=cr if (cr is not None and cr["identifiable"]) else None)
            out.update({k: summ[k] for k in ("mean_error", "worst_error", "rmse", "coverage_90", "coverage_50",
                                             "mean_variance_metric", "per_sensor_error")})
            if cr is not None:
                out["crlb_rmse"] = float(cr["rmse"])
            ie_all = self.initial_errors()
            if ie_all is not None:
                ie = float(np.mean(ie_all[free]))
                out["initial_error"] = ie
                out["initial_worst_error"] = float(np.max(ie_all[free]))
                out["final_initial_ratio"] = float(out["mean_error"] / ie) if ie > 0 else None
        return out

    # -- output -----------------------------------------------------------------
    def to_inference_data(self):
        import warnings

        import arviz as az

        with warnings.catch_warnings():  # fewer draws than particles is normal here
            warnings.filterwarnings("ignore", message="More chains")
            return az.from_dict(
                posterior={"position": self.samples},
                dims={"position": ["node", "coord"]},
                coords={"node": np.arange(self.n_nodes), "coord": ["x", "y"]},
            )

    def to_netcdf(self, path) -> None:
        """ArviZ posterior group: ``position`` with dims (chain, draw, node, coord); chains = particles."""
        self.to_inference_data().to_netcdf(str(path))

    def plot(self, ax=None, show_truth: bool = True, title: str | None = None):
        from ..plots import plot_range_posterior

        return plot_range_posterior(self, ax=ax, show_truth=show_truth, title=title)

    def save_summary(self, path) -> None:
        with open(path, "w") as f:
            json.dump(self.summary(), f, indent=1)
