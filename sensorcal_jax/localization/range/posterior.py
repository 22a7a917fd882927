"""The result of a range-only localization: a particle posterior that summarises, plots and saves itself."""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ...mcmc import diagnostics
from ...models.range import MeasurementModel
from . import metrics
from .plots import plot_range_posterior

__all__ = ["RangePosterior", "free_split_rhat"]


def free_split_rhat(samples, fixed) -> np.ndarray:
    """Split R-hat across the particles of every free node's coordinates, (free nodes, 2); samples (P, D, N, 2),
    fixed (N,) bool (the anchors and the frame's nodes do not move)."""
    return diagnostics.split_rhat(np.asarray(samples)[:, :, ~np.asarray(fixed), :])


@dataclass
class RangePosterior(metrics.CloudMoments):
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
    log_density: np.ndarray | None = None  # (particles, draws) log density (up to a constant) of each draw
    unconnected: list = field(default_factory=list)  # nodes no reading links to an anchor: prior-box posterior
    draw_acceptance: np.ndarray | None = None  # (particles, draws) share of proposals accepted since the last draw
    _crlb: dict | None = field(default=None, repr=False, compare=False)  # crlb() computed once

    def __repr__(self) -> str:
        p, d, n, _ = self.samples.shape
        s = (
            f"RangePosterior({n} nodes ({int(self.fixed.sum())} fixed), {p} particles x {d} draws, "
            f"{self.settings.algorithm}, {self.model.kind}, {self.n_proposals} proposals/particle, "
            f"{self.runtime_s:.1f} s"
        )
        return s + (f", {len(self.unconnected)} unconnected" if self.unconnected else "") + ")"

    # -- basic statistics (n_nodes, flat_samples, mean, cov: metrics.CloudMoments) ---------

    def crlb(self) -> dict | None:
        """``metrics.crlb`` of the truth from the counted readings as COO (no N x N array; the dense reference
        up to ``metrics_sparse.SPARSE_CRLB_ABOVE`` unknown nodes), computed once."""
        if self.truth is None or self.settings.frame is not None:
            return None
        if self._crlb is None:
            pairs, _ = self.problem.readings_coo()
            self._crlb = metrics.crlb(self.truth, np.flatnonzero(self.fixed), (pairs, np.ones(len(pairs))), self.model)
        return self._crlb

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
        return [
            (h["proposals"], float(np.mean(metrics.per_sensor_error(h["positions"], self.truth)[~self.fixed])))
            for h in self.stage_history
        ]

    def summary(self) -> dict:
        """JSON-ready dict: sizes, runtime, posterior mean/cov, and scores where the truth is known."""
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
        # by node name too, as the RSS summaries (range files have no names: a node's name is its index)
        out["sensor_mean"] = {str(i): m for i, m in enumerate(out["posterior_mean"])}
        out["sensor_cov"] = {str(i): c for i, c in enumerate(out["posterior_cov"])}
        free = ~self.fixed
        if self.unconnected:
            out["unconnected_nodes"] = list(self.unconnected)
            out["unconnected_reading"] = "no reading links these nodes to an anchor: their posterior is the prior box"
        if self.samples.shape[1] >= 4:
            rh = free_split_rhat(self.samples, self.fixed)
            out["max_split_rhat"] = float(np.max(rh))
            out["max_split_rhat_node"] = int(np.flatnonzero(free)[np.argmax(np.max(rh, axis=-1))])
        if self.acceptance is not None:
            out["mean_acceptance"] = float(np.mean(self.acceptance[free]))
        if self.kernel_info is not None:
            out["final_kernel"] = dict(self.kernel_info)
        if self.truth is not None:
            cr = self.crlb()
            summ = metrics.localization_summary(
                self.flat_samples,
                self.truth,
                np.flatnonzero(self.fixed),
                crlb_cov=cr if (cr is not None and cr["identifiable"]) else None,
            )
            out.update(
                {
                    k: summ[k]
                    for k in (
                        "mean_error",
                        "worst_error",
                        "rmse",
                        "coverage_90",
                        "coverage_50",
                        "mean_variance_metric",
                        "per_sensor_error",
                    )
                }
            )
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
    def moved_fraction(self) -> np.ndarray:
        """(particles, draws): share of the free nodes whose position changed since the particle's previous
        draw (nan for the first draw) -- what the kept draws show of the acceptance (a lower bound of "some
        proposal of the node was accepted in between")."""
        free = ~self.fixed
        x = self.samples[:, :, free, :]
        out = np.full(self.samples.shape[:2], np.nan)
        if x.shape[1] > 1 and x.shape[2]:
            out[:, 1:] = np.mean(np.any(x[:, 1:] != x[:, :-1], axis=-1), axis=-1)
        return out

    def thin_step(self, max_draws: int | None = None, thin: int | None = None) -> int:
        """The draw step that keeps at most ``max_draws`` draws per particle (or every ``thin``-th draw)."""
        d = self.samples.shape[1]
        step = 1 if thin is None else int(thin)
        if max_draws is not None:
            if int(max_draws) < 1:
                raise ValueError(f"max_draws must be a positive integer, got {max_draws!r}")
            step = max(step, -(-d // int(max_draws)))
        if step < 1:
            raise ValueError(f"thin must be a positive integer, got {thin!r}")
        return step

    def summary_arrays(self, level: float = 0.9) -> dict:
        """Per-node posterior mean (N, 2), covariance (N, 2, 2), the ``level`` credible ellipse (N, 3: semi-major,
        semi-minor axis, angle of the major axis in radians) of the Gaussian fit, and, with a known truth, whether
        it covers the truth (N,) -- from all draws."""
        cov = self.cov
        w, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
        k = stats.chi2.ppf(level, 2)
        ell = np.stack(
            [
                np.sqrt(k * np.maximum(w[:, 1], 0)),
                np.sqrt(k * np.maximum(w[:, 0], 0)),
                np.arctan2(V[:, 1, 1], V[:, 0, 1]),
            ],
            1,
        )
        out = {"mean": self.mean, "cov": cov, "ellipse": ell}
        if self.truth is not None:
            out["covered"] = metrics.coverage_mask(self.flat_samples, self.truth, level)
        return out

    def to_inference_data(self, max_draws: int | None = None, thin: int | None = None):
        """ArviZ InferenceData: ``posterior.position`` (chain = particle, draw, node, coord) with a boolean
        ``beacon`` coordinate along ``node`` (``az.summary(idata, coords={"node": free_nodes})`` leaves the
        fixed nodes' NaN R-hat rows out); ``sample_stats``: ``lp`` (log density of each draw, up to a
        constant), ``acceptance_rate`` (per draw: the share of proposals accepted in the sweeps that led to
        it; not for a NUTS final stage, whose acceptance is in ``kernel_info``) and ``moved_fraction``;
        ``constant_data``: ``fixed``, ``anchor_positions`` (the fixed nodes' positions, NaN elsewhere),
        ``unconnected``, ``final_stage_acceptance`` per node and, where known, ``truth`` (in the posterior's
        frame), so a notebook can score a run without the simulator;
        and the summary of *all* draws (:meth:`summary_arrays`): ``posterior_mean``, ``posterior_cov``,
        ``ellipse_90`` (semi-major, semi-minor, angle) and, with a truth, ``covered_90``.

        ``max_draws`` / ``thin`` (large networks): keep every k-th draw of each particle (k = ``thin``, or the
        least k that keeps at most ``max_draws``); the per-draw ``sample_stats`` are thinned alike, the summary
        arrays are not, and ``posterior.attrs`` say ``thinned``, ``thin_step``, ``draws_total``, ``draws_kept``."""
        import arviz as az  # deferred: arviz (xarray, netCDF: about 1 s) only for InferenceData

        n = self.n_nodes
        step = self.thin_step(max_draws, thin)
        keep = slice(None, None, step)
        coords = {
            "node": np.arange(n),
            "coord": ["x", "y"],
            "coord_b": ["x", "y"],
            "ellipse": ["semi_major", "semi_minor", "angle"],
        }
        ss = {"moved_fraction": self.moved_fraction()[:, keep]}
        if self.draw_acceptance is not None:
            ss["acceptance_rate"] = np.asarray(self.draw_acceptance, float)[:, keep]
        if self.log_density is not None:
            ss["lp"] = np.asarray(self.log_density, float)[:, keep]
        anchors = np.full((n, 2), np.nan)
        fixed_idx = np.flatnonzero(self.fixed)
        anchors[fixed_idx] = self.samples[0, 0, fixed_idx]
        unc = np.zeros(n, bool)
        unc[list(self.unconnected)] = True
        const = {"fixed": np.asarray(self.fixed, bool), "anchor_positions": anchors, "unconnected": unc}
        cdims = {"fixed": ["node"], "anchor_positions": ["node", "coord"], "unconnected": ["node"]}
        if self.acceptance is not None:
            const["final_stage_acceptance"] = np.asarray(self.acceptance, float)
            cdims["final_stage_acceptance"] = ["node"]
        if self.truth is not None:
            const["truth"] = np.asarray(self.truth, float)
            cdims["truth"] = ["node", "coord"]
        sa = self.summary_arrays(0.9)
        const.update(posterior_mean=sa["mean"], posterior_cov=sa["cov"], ellipse_90=sa["ellipse"])
        cdims.update(
            posterior_mean=["node", "coord"], posterior_cov=["node", "coord", "coord_b"], ellipse_90=["node", "ellipse"]
        )
        if "covered" in sa:
            const["covered_90"] = np.asarray(sa["covered"], bool)
            cdims["covered_90"] = ["node"]
        with warnings.catch_warnings():  # fewer draws than particles is normal here
            warnings.filterwarnings("ignore", message="More chains")
            idata = az.from_dict(
                posterior={"position": self.samples[:, keep]},
                sample_stats=ss,
                constant_data=const,
                dims={"position": ["node", "coord"], **cdims},
                coords=coords,
            )
        idata.posterior = idata.posterior.assign_coords(beacon=("node", np.asarray(self.fixed, bool)))
        idata.posterior.attrs.update(
            chains="particles (each its own chain, started from the previous stage)",
            algorithm=self.settings.algorithm,
            measurement_model=self.model.kind,
            frame="beacon-free frame " + str(tuple(self.settings.frame))
            if self.settings.frame is not None
            else "beacons",
            thinned=int(step > 1),
            thin_step=int(step),
            draws_total=int(self.samples.shape[1]),
            draws_kept=int(self.samples[:, keep].shape[1]),
            summary="constant_data posterior_mean, posterior_cov, ellipse_90, covered_90: "
            "from all draws_total draws of every particle",
        )
        idata.sample_stats.attrs.update(
            moved_fraction="share of free nodes whose position changed since the "
            "previous draw of the particle (before any thinning; nan at the first draw)",
            acceptance_rate="share of the particle's proposals (every move type, every "
            "free node) accepted in the thin sweeps before the draw",
        )
        return idata

    def to_netcdf(self, path, max_draws: int | None = None, thin: int | None = None) -> None:
        """ArviZ groups (see :meth:`to_inference_data`): ``posterior`` (``position``: chain, draw, node, coord;
        chains = particles), ``sample_stats``, ``constant_data``; ``max_draws`` / ``thin`` thin the draws."""
        self.to_inference_data(max_draws, thin).to_netcdf(str(path))

    def plot(self, ax=None, show_truth: bool = True, title: str | None = None):
        return plot_range_posterior(self, ax=ax, show_truth=show_truth, title=title)

    def save_summary(self, path) -> None:
        with open(path, "w") as f:
            json.dump(self.summary(), f, indent=1)
