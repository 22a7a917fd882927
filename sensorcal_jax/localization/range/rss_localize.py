"""Localization from received signal strength with a self-calibrated channel: the whole pipeline.

1. **Start, no truth**: the channel fitted on the anchor-anchor links, MDS-MAP on the distances it gives, the
   channel refitted on every link at those positions, MDS-MAP again (``rss_peers``).
2. **The peers** a user would otherwise run, from that start: MDS-MAP alone and RSS maximum likelihood (the
   channel estimated jointly, SciPy least squares).
3. **The variant** (``models.rss.RSSVariant``): each candidate's posterior mode and Laplace evidence
   (``rss_map``); ``variant: auto`` samples the one with the largest evidence, a name samples that one.
4. **The sampler** (``rss_sampler``) from the chosen variant's mode.
5. **Scoring, where the truth is known** (never used above): the channel fitted on the truth (an oracle, the
   chosen variant's channel with the positions fixed at the truth, and the plain least-squares fit) and the
   CRLB with it (Patwari et al. 2003).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ...models import rss
from . import rss_peers
from .rss_map import build_model, fit_map
from .rss_posterior import RSSPosterior
from .rss_sampler import RSSSamplerSettings, run_sampler

__all__ = ["RSSSettings", "localize_rss", "start_point", "oracle_channel", "prior_box", "map_starts", "search_starts"]


@dataclass(frozen=True)
class RSSSettings:
    """``variant``: ``auto`` (the largest Laplace evidence among ``candidates``) or a variant name
    (``models.rss.VARIANTS``); the channel prior; the sampler's schedule."""

    variant: str = "auto"
    candidates: tuple = tuple(v.name for v in rss.VARIANTS)
    map_jitter: int = 4
    prior: rss.RSSPrior = field(default_factory=rss.RSSPrior)
    sampler: RSSSamplerSettings = field(default_factory=RSSSamplerSettings)

    def __post_init__(self):
        names = [v.name for v in rss.VARIANTS]
        if self.variant != "auto" and self.variant not in names:
            raise ValueError(f"rss: variant must be 'auto' or one of {names}, got {self.variant!r}")
        if isinstance(self.map_jitter, bool) or not isinstance(self.map_jitter, int) or self.map_jitter < 0:
            raise ValueError(f"rss: map_jitter must be a non-negative integer, got {self.map_jitter!r}")
        bad = [c for c in self.candidates if c not in names]
        if bad or not self.candidates:
            raise ValueError(f"rss: candidates must be a non-empty list of {names}, got {list(self.candidates)!r}")


def start_point(problem) -> dict:
    """The truth-free start: anchor channel -> MDS-MAP -> channel on every link -> MDS-MAP."""
    ch0 = rss_peers.anchor_channel(problem)
    x0 = rss_peers.mds_map_rss(problem, ch0)
    ch1 = rss_peers.fit_channel(problem.tx, problem.rx, problem.rss_db, x0)
    if not (np.isfinite(ch1["n"]) and ch1["n"] > 0):
        ch1 = dict(ch0)
    x1 = rss_peers.mds_map_rss(problem, ch1)
    return {"anchor_channel": ch0, "channel": ch1, "positions": x1}


def oracle_channel(problem, variant: rss.RSSVariant, prior: rss.RSSPrior) -> dict | None:
    """The channel fitted on the truth (scoring only): least squares, and the variant's channel by maximum
    likelihood with every node held at its true position."""
    if problem.truth is None or np.isnan(problem.truth).any():
        return None
    ols = rss_peers.fit_channel(problem.tx, problem.rx, problem.rss_db, problem.truth)
    truth_problem = _all_anchors(problem)
    m = build_model(truth_problem, variant, prior)
    r = fit_map(m, problem.truth, _channel0(ols))
    vals = rss.channel_values(r.z, m.layout, m.prior, xp=np)
    fitted = {k: float(vals[k]) for k in ("p0", "n", "sigma", "rho", "nu")}
    return {"least_squares": {k: float(ols[k]) for k in ("p0", "n", "sigma", "rho")}, "variant": fitted}


def _all_anchors(problem):
    """The problem with every node an anchor at its true position (the channel alone is then free)."""
    truth = np.asarray(problem.truth, float)
    area = np.array([truth.min(0) - 1.0, truth.max(0) + 1.0])
    return dataclasses.replace(problem, anchors=np.ones(problem.n_nodes, bool), anchor_positions=truth, area=area)


def _channel0(ch: dict) -> dict:
    rho = ch.get("rho", 0.3)
    return {"p0": ch["p0"], "n": ch["n"], "sigma": ch["sigma"], "rho": 0.3 if not np.isfinite(rho) else rho, "nu": 10.0}


def prior_box(problem, start_positions) -> tuple[np.ndarray, list]:
    """The unknown nodes' prior box (the problem's: ``area.csv`` / ``data.rss.area`` or the anchors' box grown by
    25% of its larger side) and the names of the unknown nodes the MDS-MAP start puts outside it by more than
    that margin again: a hint that the anchors do not span the network and a box should be given.  The box is
    not grown from the start: on Utah44 MDS-MAP's noise (RMSE 3.4 m) put its start past the default box on two
    sides although every true position lies inside, and the box grown from it let chains wander off
    (split R-hat 1.40 against 1.03)."""
    area = np.asarray(problem.area, float)
    m = 0.25 * float(np.max(area[1] - area[0])) / 1.5  # the default box's margin: 25% of the anchors' side
    x = np.asarray(start_positions, float)
    out = np.any((x < area[0] - m) | (x > area[1] + m), axis=1) & ~np.asarray(problem.anchors, bool)
    return area, [problem.names[i] for i in np.flatnonzero(out)]


def map_starts(problem, start, ml, n_jitter: int, seed: int) -> list:
    """Where the mode is searched from (the likelihood has local optima: on Utah44 one L-BFGS run from MDS-MAP
    ends 9 log units below the best mode found): MDS-MAP, the ML peer, and ``n_jitter`` copies of the ML peer
    with the unknown nodes moved by N(0, (10% of the prior box side)^2)."""
    rng = np.random.default_rng(seed)
    area = np.asarray(problem.area, float)
    sd = 0.1 * float(np.max(area[1] - area[0]))
    free = ~np.asarray(problem.anchors, bool)[:, None]
    x = np.asarray(ml["positions"], float)
    jit = [np.clip(x + free * rng.normal(0, sd, x.shape), area[0], area[1]) for _ in range(n_jitter)]
    return [np.asarray(start["positions"], float), x] + jit


def search_starts(problem, n_jitter: int, seed: int):
    """The truth-free start (:func:`start_point`), the ML peer from it, and the places the mode is searched
    from (:func:`map_starts`): what the pipeline and ``experiments.rss_oracle`` both begin with."""
    start = start_point(problem)
    ml = rss_peers.rss_ml(problem, start["positions"], start["channel"])
    return start, ml, map_starts(problem, start, ml, n_jitter, seed)


def _evidence(problem, start, ml, starts, s: RSSSettings, area):
    """Each candidate's mode (the best of ``starts``; ``fit_map`` clips them into the box) and evidence, largest
    evidence first."""
    names = list(s.candidates) if s.variant == "auto" else [s.variant]
    ch0 = _channel0({"p0": ml["p0"], "n": ml["n"], "sigma": ml["sigma"], "rho": start["channel"].get("rho", 0.3)})
    table, fits = [], {}
    for name in names:
        v = rss.RSSVariant.from_name(name)
        m = build_model(problem, v, s.prior, area)
        r = fit_map(m, starts, ch0)
        fits[name] = (m, r)
        table.append(
            {
                "variant": name,
                "log_evidence": r.log_evidence,
                "map_log_posterior": r.logpost,
                "n_params": int(len(r.theta)),
                "converged": r.converged,
            }
        )
    chosen = max(table, key=lambda row: row["log_evidence"])["variant"]
    return chosen, fits, sorted(table, key=lambda row: -row["log_evidence"])


def localize_rss(problem, settings: RSSSettings | None = None, seed: int = 0) -> RSSPosterior:
    """The posterior over the unknown nodes' positions and the channel of an ``io.rss.RSSProblem``."""
    s = settings or RSSSettings()
    t0 = time.perf_counter()
    start, ml, starts = search_starts(problem, s.map_jitter, seed)
    t_start = time.perf_counter()
    area, outside = prior_box(problem, start["positions"])
    chosen, fits, table = _evidence(problem, start, ml, starts, s, area)
    model, mode = fits[chosen]
    t_ev = time.perf_counter()
    run = run_sampler(model, mode.theta, mode.cov, s.sampler, seed=seed)
    t_run = time.perf_counter()
    variant = rss.RSSVariant.from_name(chosen)
    oracle = oracle_channel(problem, variant, s.prior)
    timing = {"start_and_peers_s": t_start - t0, "evidence_s": t_ev - t_start, "sampler_s": t_run - t_ev}
    return RSSPosterior(
        problem=problem,
        variant=variant,
        layout=model.layout,
        prior=s.prior,
        run=run,
        mode=mode,
        evidence=table,
        prior_box={"area": area.tolist(), "start_outside": outside},
        peers={
            "mds_map": start["positions"],
            "ml": ml,
            "start_channel": start["channel"],
            "anchor_channel": start["anchor_channel"],
        },
        oracle=oracle,
        runtime_s=time.perf_counter() - t0,
        timing=timing,
    )
