"""The result of an RSS localization: draws of the positions and of the channel, and what a reader asks of them
(``summary()``, ``to_netcdf()``, the figures in ``rss_plots``)."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import scipy.stats

from ...mcmc import diagnostics
from ...models import rss

__all__ = ["RSSPosterior", "CHANNEL_PARAMS"]

CHANNEL_PARAMS = ("p0", "n", "sigma", "rho", "nu")
_CHI2_90 = float(scipy.stats.chi2.ppf(0.9, 2))


@dataclass(eq=False)
class RSSPosterior:
    problem: object  # io.rss.RSSProblem
    variant: rss.RSSVariant
    layout: rss.ChannelLayout
    prior: rss.RSSPrior
    run: object  # rss_sampler.SamplerRun
    mode: object  # rss_map.MapResult of the chosen variant
    evidence: list  # one row per variant evaluated, largest evidence first
    peers: dict
    oracle: dict | None
    runtime_s: float
    timing: dict = field(default_factory=dict)
    prior_box: dict = field(default_factory=dict)  # the unknown nodes' box, the nodes the start put far outside

    # -- draws -------------------------------------------------------------------------------------------
    @property
    def samples(self) -> np.ndarray:
        """(chain, draw, N, 2) position draws (anchors at their positions)."""
        return self.run.positions

    def channel_draws(self) -> dict:
        """Each channel parameter's draws (chain, draw); gains t, r (chain, draw, N) with ``gains``."""
        return self._channel_draws

    @functools.cached_property
    def _channel_draws(self) -> dict:  # the summary, its checks and the files all read them: computed once
        z = np.moveaxis(self.run.channel_z, -1, 0)  # (K, C, D)
        vals = rss.channel_values(z, self.layout, self.prior, xp=np)
        out = {k: np.asarray(vals[k], float) for k in CHANNEL_PARAMS if self._active(k)}
        if self.variant.gains:
            out["gain_tx"] = np.moveaxis(np.asarray(vals["t"]), 0, -1)
            out["gain_rx"] = np.moveaxis(np.asarray(vals["r"]), 0, -1)
        return out

    def _active(self, k) -> bool:
        return k in ("p0", "n", "sigma") or k in self.layout.names

    def mean(self) -> np.ndarray:
        """(N, 2) posterior mean over every draw."""
        return self._moments[0]

    def cov(self) -> np.ndarray:
        """(N, 2, 2) posterior covariance over every draw."""
        return self._moments[1]

    @functools.cached_property
    def _moments(self):
        x = self.samples.reshape(-1, self.problem.n_nodes, 2)
        m = x.mean(0)
        d = x - m
        return m, np.einsum("sni,snj->nij", d, d) / max(len(x) - 1, 1)

    # -- scores ------------------------------------------------------------------------------------------
    def _scored(self):
        t = self.problem.truth
        if t is None:
            return None
        unknown = np.asarray(self.problem.unknown)
        return unknown[np.all(np.isfinite(np.asarray(t)[unknown]), axis=1)]

    def rmse(self, positions) -> float | None:
        idx = self._scored()
        if idx is None or not len(idx):
            return None
        e = np.asarray(positions, float)[idx] - np.asarray(self.problem.truth)[idx]
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))

    def covered_90(self) -> np.ndarray | None:
        """Per scored node: whether the truth is inside its 90% ellipse (posterior mean and covariance)."""
        idx = self._scored()
        if idx is None:
            return None
        m, C = self.mean()[idx], self.cov()[idx]
        e = np.asarray(self.problem.truth)[idx] - m
        return np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e) <= _CHI2_90

    def crlb(self) -> dict | None:
        """The CRLB with the channel fitted on the truth (an oracle; shared shadowing, Patwari et al. 2003)."""
        if self.oracle is None:
            return None
        from .rss_peers import crlb_rss  # deferred: scoring only

        ch = self.oracle["least_squares"]
        rho = ch["rho"] if np.isfinite(ch["rho"]) else 0.0
        p = self.problem
        return crlb_rss(p.truth, p.anchors, p.tx, p.rx, ch["n"], ch["sigma"], rho=rho, shared=True)

    def channel_summary(self) -> dict:
        out = {}
        for k, v in self.channel_draws().items():
            if v.ndim != 2:
                continue
            f = v.reshape(-1)
            out[k] = {
                "mean": float(f.mean()),
                "sd": float(f.std(ddof=1)),
                "q05": float(np.quantile(f, 0.05)),
                "q95": float(np.quantile(f, 0.95)),
            }
        if self.variant.gains:
            draws = self.channel_draws()
            g = np.concatenate([draws["gain_tx"], draws["gain_rx"]], axis=-1)
            out["gains_sd_across_radios"] = float(np.std(g.reshape(-1, g.shape[-1]).mean(0)))
        return out

    def max_split_rhat(self) -> float:
        free = self.samples[:, :, self.problem.unknown].reshape(self.samples.shape[:2] + (-1,))
        x = np.concatenate([free, self.run.channel_z], axis=-1)
        return float(np.max(diagnostics.split_rhat(x)))

    def summary(self) -> dict:
        p = self.problem
        mean, cov = self.mean(), self.cov()
        names = list(p.names)
        s = {
            "kind": "rss",
            "n_nodes": int(p.n_nodes),
            "n_anchors": int(p.n_anchors),
            "n_readings": int(p.n_readings),
            "variant": self.variant.name,
            "evidence": self.evidence,
            "channel": self.channel_summary(),
            "sensor_mean": {n: mean[i].tolist() for i, n in enumerate(names)},
            "sensor_cov": {n: cov[i].tolist() for i, n in enumerate(names)},
            "posterior_mean": mean.tolist(),
            "posterior_cov": cov.tolist(),
            "n_chains": int(self.samples.shape[0]),
            "n_draws": int(self.samples.shape[1]),
            "n_sweeps": int(self.run.n_sweeps),
            "max_split_rhat": self.max_split_rhat(),
            "converged": bool(self.run.converged),
            "rhat_trace": [float(v) for v in self.run.rhat_trace],
            "acceptance": self.run.acceptance,
            "runtime_s": float(self.runtime_s),
            "timing": self.timing,
            "unconnected_nodes": list(getattr(p, "unconnected", ())),
            "prior_box": self.prior_box,
        }
        s.update(self._truth_summary())
        return s

    def _truth_summary(self) -> dict:
        if self._scored() is None:
            return {}
        out = {"rmse": self.rmse(self.mean()), "map_rmse": self.rmse(self.mode.positions)}
        cov = self.covered_90()
        out["coverage_90"] = float(np.mean(cov))
        out["covered_90"] = {self.problem.names[i]: bool(c) for i, c in zip(self._scored(), cov)}
        out["peers"] = {
            "mds_map": {"rmse": self.rmse(self.peers["mds_map"])},
            "ml": {
                "rmse": self.rmse(self.peers["ml"]["positions"]),
                "n": float(self.peers["ml"]["n"]),
                "sigma": float(self.peers["ml"]["sigma"]),
            },
        }
        cr = self.crlb()
        if cr is not None:
            out["crlb_rmse"] = float(cr["crlb_rmse"])
            out["rmse_over_crlb"] = out["rmse"] / out["crlb_rmse"] if np.isfinite(cr["crlb_rmse"]) else None
        if self.oracle is not None:
            out["oracle_channel"] = self.oracle
            out["channel_covers_oracle"] = self._covers(self.oracle["variant"])
        return out

    def _covers(self, ref: dict) -> dict:
        """Whether each channel parameter's 90% posterior interval holds the oracle's value."""
        out = {}
        for k, v in self.channel_draws().items():
            if v.ndim == 2 and k in ref and np.isfinite(ref[k]):
                lo, hi = np.quantile(v.reshape(-1), [0.05, 0.95])
                out[k] = bool(lo <= ref[k] <= hi)
        return out

    # -- files -------------------------------------------------------------------------------------------
    def to_netcdf(self, path: str, max_draws: int | None = None) -> str:
        """ArviZ InferenceData: posterior ``position`` (chain, draw, node, coord) and each channel parameter
        (gains with a node dim), ``sample_stats`` ``lp``, ``constant_data`` ``anchor`` and, known, ``truth``."""
        import arviz as az  # deferred: files only

        keep = slice(None)
        D = self.samples.shape[1]
        if max_draws is not None and D > max_draws:
            keep = np.linspace(0, D - 1, max_draws).round().astype(int)
        post = {"position": self.samples[:, keep]}
        dims = {"position": ["node", "coord"]}
        for k, v in self.channel_draws().items():
            post[k] = v[:, keep]
            if v.ndim == 3:
                dims[k] = ["node"]
        const = {"anchor": np.asarray(self.problem.anchors, bool)}
        if self.problem.truth is not None:
            const["truth"] = np.asarray(self.problem.truth, float)
        idata = az.from_dict(
            posterior=post,
            sample_stats={"lp": self.run.logdensity[:, keep]},
            constant_data=const,
            coords={"node": list(self.problem.names), "coord": ["x", "y"]},
            dims={**dims, "anchor": ["node"], "truth": ["node", "coord"]},
            attrs={"variant": self.variant.name, "kind": "rss"},
        )
        idata.to_netcdf(path)
        return path
