"""A saved sample posterior read back from a run folder (``load_run``): pslp positions or a robot run's sensor map,
read-only, with the ArviZ summary of its free nodes, credible ellipses and a plot."""

from __future__ import annotations

import math
import warnings
from types import SimpleNamespace

import numpy as np

from .figstyle import legend_right
from .localization.range.metrics import CloudMoments
from .localization.range.plots import plot_range_posterior

__all__ = ["PosteriorCloud", "ellipse_axes"]


def ellipse_axes(cov, level: float = 0.9):
    """(width, height, angle in degrees) of the ``level`` credible ellipse of a 2-D Gaussian with covariance
    ``cov``: the points at squared Mahalanobis distance -2 ln(1 - level) (the chi-square(2) quantile)."""
    r2 = -2.0 * math.log1p(-level)
    vals, vecs = np.linalg.eigh(np.asarray(cov, float))
    w, h = 2.0 * np.sqrt(r2 * np.maximum(vals[::-1], 0.0))
    return float(w), float(h), float(np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1])))


class PosteriorCloud(CloudMoments):
    """A saved sample posterior, read-only: pslp positions (``posterior.position``, beacons fixed) or a robot
    run's sensor map (``posterior.sensor``).  ``samples`` (chain, draw, node, 2); ``labels``, ``fixed``,
    ``truth`` (None when unknown or, for a robot run, not in the start frame), ``mean``, ``cov``, ``summary()``
    (the run's summary.json), ``az_summary()``, ``inside(level)``, ``plot(level)``."""

    def __init__(self, samples, labels, fixed, truth, *, var, dim, title, summary=None, idata=None, path=None):
        self.samples = np.asarray(samples, float)
        self.labels, self.fixed = list(labels), np.asarray(fixed, bool)
        self.truth = None if truth is None else np.asarray(truth, float)
        self.var, self.dim, self.title, self.idata, self.path = var, dim, title, idata, path
        self._summary = summary or {}
        self.settings = SimpleNamespace(algorithm=title)  # what plots.plot_range_posterior reads

    @classmethod
    def from_run(cls, run) -> PosteriorCloud:
        """From a :class:`sensorcal_jax.runs.Run` of kind pslp or robot."""
        idata = run.idata
        const = idata.constant_data if "constant_data" in idata.groups() else {}
        if run.kind == "pslp":
            pos = idata.posterior["position"]
            fixed = np.asarray(const["fixed"]) if "fixed" in const else np.asarray(pos["beacon"])
            truth = np.asarray(const["truth"]) if "truth" in const else None
            return cls(
                pos.values,
                pos["node"].values,
                fixed,
                truth,
                var="position",
                dim="node",
                idata=idata,
                title=f"{idata.posterior.attrs.get('algorithm', 'pslp')}: {pos.sizes['chain']} particles",
                summary=run.summary,
            )
        s = idata.posterior["sensor"]
        frame = next(
            (
                getattr(idata, g).attrs["truth_frame"]
                for g in idata.groups()
                if "truth_frame" in getattr(idata, g).attrs
            ),
            None,
        )
        truth = np.asarray(const["truth_sensor"]) if "truth_sensor" in const and frame == "start" else None
        path = idata.posterior["pose"].mean(("chain", "draw")).values[:, :2] if "pose" in idata.posterior else None
        return cls(
            s.values,
            s["sensor_id"].values,
            np.zeros(s.sizes["sensor_id"], bool),
            truth,
            var="sensor",
            dim="sensor_id",
            idata=idata,
            path=path,
            summary=run.summary,
            title=f"robot: {s.sizes['chain']} restarts x {s.sizes['draw']} draws",
        )

    def __repr__(self) -> str:
        c, d, n, _ = self.samples.shape
        return (
            f"PosteriorCloud({self.var}: {n} nodes ({int(self.fixed.sum())} fixed), {c} chains x {d} draws"
            f"{', truth known' if self.truth is not None else ''})"
        )

    @property
    def free(self) -> list:
        """Labels of the nodes that are sampled (not beacons)."""
        return [lab for lab, f in zip(self.labels, self.fixed) if not f]

    def summary(self) -> dict:
        return self._summary

    def az_summary(self, **kw):
        """``az.summary`` of the free nodes (beacons left out: their R-hat is undefined), one row per coordinate."""
        import arviz as az  # deferred: arviz (xarray, netCDF: about 1 s) only for InferenceData

        with warnings.catch_warnings():  # fewer draws than chains is normal for particles
            warnings.filterwarnings("ignore", message="More chains")
            return az.summary(self.idata, var_names=[self.var], coords={self.dim: self.free}, **kw)

    def inside(self, level: float = 0.9):
        """Per free node: is the truth inside its ``level`` credible ellipse (None without the truth)?"""
        if self.truth is None:
            return None
        free = ~self.fixed
        d = self.truth[free] - self.mean[free]
        m2 = np.einsum("nc,ncd,nd->n", d, np.linalg.inv(self.cov[free]), d)
        return m2 <= -2.0 * math.log1p(-level)

    def plot(self, ax=None, level: float | None = 0.9, show_truth: bool = True, title: str | None = None):
        """Each free node's draws (plots.plot_range_posterior), its ``level`` credible ellipse (Gaussian fit of
        the draws: a multimodal cloud's ellipse covers its modes), the truth (x) and beacons (*), a robot's
        posterior-mean path."""
        from matplotlib.patches import Ellipse  # deferred: matplotlib only when plotting

        ax = plot_range_posterior(self, ax=ax, show_truth=show_truth, title=title or self.title)
        if level is not None:
            for i in np.flatnonzero(~self.fixed):
                w, h, ang = ellipse_axes(self.cov[i], level)
                ell = Ellipse(tuple(self.mean[i]), w, h, angle=ang, fill=False, lw=0.8, color="0.3")
                ax.add_patch(ell).set_label(f"{level:.0%} credible ellipse")
        if self.path is not None:
            ax.plot(self.path[:, 0], self.path[:, 1], "-", color="0.5", lw=0.8, label="posterior-mean path")
        legend_right(ax)
        ax.autoscale_view()
        return ax
