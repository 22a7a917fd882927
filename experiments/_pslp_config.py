"""The config of ``experiments.pslp``, declared once (sensorcal_jax.runs.settings): defaults, checks and
docs/configs.md's table, one builder per section; ``resolve_config`` reads a raw config with it."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from sensorcal_jax.runs.config import ConfigError
from sensorcal_jax.runs.settings import is_number

_ALGORITHM_DOCS = {
    "algorithm": "iterative (the thesis' PSLP: sensors join in stages) | standard (all at once) | random_order",
    "n_particles": "particles (independent chains) per network",
    "sensors_per_iteration": "k: sensors added per stage of the iterative algorithm",
    "sweeps_per_stage": "sweeps per stage (one sweep = one proposal per free sensor)",
    "final_sweeps": "burn-in sweeps of the all-data stage before the draws",
    "n_draws": "draws kept per particle from the final stage",
    "final_rhat": "null: n_draws draws; a number (> 1, e.g. 1.05): chunks of n_draws more draws (each after the "
    "stage's tuning windows) until the largest split R-hat across the particles is at most this",
    "final_max_chunks": "final_rhat: the most chunks of n_draws draws (the first included); the run warns when "
    "the R-hat is still above the target",
    "thin": "sweeps between kept draws",
    "tune_windows": "step-size adaptation windows at the start of every stage",
    "tune_window_sweeps": "sweeps per adaptation window",
    "target_accept": "acceptance rate the random-walk step sizes are tuned to",
    "adapt_rate": "how fast a window moves the step size towards target_accept",
    "order": "random (the thesis) | systematic: the site order of a sweep",
    "p_rotate": "share of ring-rotation moves (0 with p_reflect and p_trilat: a plain random walk, as the thesis)",
    "p_reflect": "share of flip (reflection) moves",
    "p_trilat": "share of trilateration (two-circle intersection) moves: jumps between ring modes",
    "final_moves": "the final all-data stage: ring (the same mixture) | random_walk | nuts (final_sweeps of the ring "
    "sampler as burn-in, then blackjax NUTS, chain by chain)",
    "nuts_warmup": "final_moves nuts: blackjax window-adaptation steps (on particle 0 of each trial)",
    "nuts_thin": "final_moves nuts: NUTS steps between kept draws",
    "nuts_chain_method": "final_moves nuts: sequential (particle chains one after another: none waits for "
    "another's longest trajectory) | vmap (side by side), as numpyro's MCMC(chain_method=...)",
    "init_scale": "initial random-walk step; null: 1/10 of the prior box width",
    "negative_information": "use the absence of a reading (out of sensing range) as information",
    "neg_width": "width of the soft sensing-range edge of negative information",
    "frame": "beacon-free mode: [a, b, c], the sensors that fix the frame; null: beacons fix it",
    "allow_unconnected": "true: nodes that reach no anchor are sampled from their prior box (warned, summary "
    "unconnected_nodes); false: they are an error naming them",
    "start": "uniform (particles start uniform in the prior box) | map (at localization.range.initial_map's "
    "MDS-MAP + MAP point; only the final stage runs) | truth (at the simulated truth: an oracle)",
    "sweep": "sequential (one site after another) | coloured (the reading graph's colour classes, one vectorised "
    "step each: the same exact chain)",
    "patch_moves": "patch rotate/reflect moves per sweep, as a fraction of the free sensors (0 = off)",
    "patch_radius": "a patch: the free sensors within this many reading hops of its centre",
    "laplace_moves": "whole-network HMC moves per sweep with the Laplace covariance at the MAP point as mass matrix "
    "(start map or truth; localization.range.laplace)",
    "laplace_steps": "leapfrog steps per trajectory of a Laplace move",
}


def _algorithm_checks(Check) -> dict:
    """The ranges and choices ``PSLPSettings`` checks, declared for the table (the library checks them too)."""
    from sensorcal_jax.localization.range.settings import (
        ALGORITHMS,
        CHAIN_METHODS,
        COUNTS,
        FINAL_MOVES,
        POSITIVE_INTS,
        SWEEPS,
    )

    positive = Check(min=1, kind="int", want="a positive integer")
    counts = Check(min=0, kind="int", want="a non-negative integer")
    out = {k: positive for k in POSITIVE_INTS}
    out.update({k: counts for k in COUNTS})
    out.update(
        algorithm=Check(choices=ALGORITHMS),
        final_moves=Check(choices=FINAL_MOVES),
        nuts_chain_method=Check(choices=CHAIN_METHODS),
        start=Check(choices=("uniform", "map", "truth")),
        sweep=Check(choices=SWEEPS),
        order=Check(choices=("random", "systematic")),
        patch_moves=Check(min=0, want="a number >= 0"),
        init_scale=Check(kind="number", gt=0, want="null (1/10 of the prior box) or a number > 0"),
        final_rhat=Check(kind="number", gt=1, want="null (a fixed n_draws) or a number > 1"),
        frame=Check(kind="list", want="null or a list of three sensor indices [a, b, c]"),
    )
    return out


def _spread_ok(b) -> bool:
    return isinstance(b, list) and len(b) == 2 and all(is_number(x) and x >= 0 for x in b) and b[0] <= b[1]


def _names_ok(v) -> bool:
    return isinstance(v, list) and len(v) > 0


def _data():
    """The ``data`` section."""
    from experiments._pslp_rss_config import RSSFolder, RSSSim, Utah44
    from sensorcal_jax.io.ranges_plausible import DEFAULT_PLAUSIBLE_RATIO
    from sensorcal_jax.runs.settings import Check, section, setting
    from sensorcal_jax.sim.range_network import ANCHOR_LAYOUTS

    @dataclass(frozen=True)
    class Data:
        """The network: the simulator's keys, or ``file`` (a ranges file, docs/formats.md) alone."""

        file: str | None = setting(
            None, "a ranges file (docs/formats.md) instead of the simulator; trials must be 1", kind="str"
        )
        n_sensors: int = setting(40, "nodes of the simulated network (beacons included)", min=1)
        n_beacons: int = setting(4, "beacons (anchors) among them", min=0)
        area: float = setting(
            100.0,
            "side of the square the nodes lie in",
            check=Check(gt=0, want="a number > 0 (the side of the square)"),
        )
        sensing_range: float | None = setting(
            None,
            "readings only between nodes closer than this; null: unlimited",
            check=Check(gt=0, want="null (unlimited) or a number > 0"),
        )
        directional: bool = setting(True, "one reading per ordered pair (true) or one per pair (false)")
        beacon_spread: list = setting(
            [5.0, 25.0],
            "beacons placed at a distance in [lo, hi] from their layout point",
            check=Check(fn=_spread_ok, want="[lo, hi] with 0 <= lo <= hi"),
        )
        anchor_layout: str = setting(
            "centre", "where the beacons go (sim/range_network.py)", choices=tuple(ANCHOR_LAYOUTS)
        )
        anchor_fraction: float | None = setting(
            None,
            "round(fraction x n_sensors) beacons (at least 3) instead of n_beacons",
            check=Check(
                gt=0,
                lt=1,
                want="null or a number in (0, 1) (beacons = round(fraction x n_sensors), at least 3; "
                "replaces n_beacons)",
            ),
        )
        format: str = setting(
            "auto",
            "dense | sparse | auto (sparse above sim.range_network.SPARSE_ABOVE nodes)",
            choices=("dense", "sparse", "auto"),
        )
        plausible_ratio: float | None = setting(
            DEFAULT_PLAUSIBLE_RATIO,
            "range data: a reading more than this many times the path the other readings give between its nodes "
            "(plus the median reading), or the area's diagonal, is refused (io/ranges_plausible.py); null: no check",
            check=Check(min=1, null=True, kind="number", want="null (no check) or a number >= 1"),
        )
        rss: RSSFolder = section(RSSFolder, "received signal strength from an RSS folder (docs/formats_rss.md)")
        utah44: Utah44 = section(Utah44, "received signal strength in the Utah layout (shared/data/utah44)")
        rss_sim: RSSSim = section(RSSSim, "simulated RSS networks with the model's own noise")

    return Data


def _measurement():
    """The ``measurement`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Measurement:
        """The measurement model (models/range.py ``MeasurementModel.from_config``): ``kind`` and its parameter."""

        kind: str = setting("gaussian_sqrt", "the range / RSS measurement model (docs/formats.md)")
        c: float | None = setting(None, "gaussian_sqrt: noise variance per unit distance", kind="number")
        sigma: float | None = setting(None, "gaussian: noise sd", kind="number")
        k: float | None = setting(None, "multiplicative model: noise factor", kind="number")
        sigma_log: float | None = setting(None, "lognormal: sd of the log range", kind="number")
        sigma_db: float | None = setting(None, "RSS: shadowing sd in dB", kind="number")
        path_loss_exponent: float | None = setting(None, "RSS: path-loss exponent", kind="number")

    return Measurement


def _output():
    """The ``output`` section."""
    from sensorcal_jax.runs.settings import Check, setting

    @dataclass(frozen=True)
    class Output:
        """What the run writes besides the summary."""

        plots: bool = setting(True, "write the PNG figures (--no-plots: false)", null=False)
        ideal: bool = setting(True, "score an exact sampler on the same networks (results_ch6.md)", null=False)
        posterior_draws: int | None = setting(
            None,
            "the most draws per particle posterior.nc keeps, thinned evenly; null: every draw",
            check=Check(
                min=1,
                kind="int",
                want="null (keep every draw) or a positive integer (the most draws per "
                "particle posterior.nc keeps, thinned evenly)",
            ),
        )

    return Output


def _targets():
    """The ``targets`` section."""
    from sensorcal_jax.runs.settings import Check, setting

    @dataclass(frozen=True)
    class Targets:
        """The thesis' numbers a run is checked against (summary.json ``checks``); null: not checked."""

        mean_error_max: float | None = setting(None, "check mean_error <= this", kind="number")
        final_initial_ratio_max: float | None = setting(None, "check final_initial_ratio <= this", kind="number")
        worst_lt5_min: float | None = setting(None, "check worst_lt5_fraction >= this", kind="number")
        worst_lt5_ideal_sd: float | None = setting(
            None,
            "check worst_lt5_fraction >= the exact sampler's expectation minus this many of its sd (output.ideal)",
            check=Check(min=0, want="a number >= 0"),
        )
        rmse_over_crlb_max: float | None = setting(None, "check rmse_over_crlb <= this", kind="number")
        coverage_90_min: float | None = setting(None, "check coverage_90 >= this", kind="number")
        coverage_90_max: float | None = setting(None, "check coverage_90 <= this", kind="number")
        iterative_beats_others: bool | None = setting(
            None, "check the iterative algorithm's mean error is below every other of compare", kind="bool"
        )

    return Targets


@functools.cache
def settings():
    """The config of ``experiments.pslp``: sections declared once (the algorithm's from ``PSLPSettings``)."""
    from experiments._pslp_rss_config import rss_section
    from sensorcal_jax.localization.range.settings import PSLPSettings
    from sensorcal_jax.runs.settings import Check, from_library, section, setting

    Data, Measurement, Output, Targets, RSS = _data(), _measurement(), _output(), _targets(), rss_section()
    Algorithm = from_library(
        "Algorithm",
        PSLPSettings,
        _ALGORITHM_DOCS,
        rename={"algorithm": "name"},
        checks=_algorithm_checks(Check),
        doc="The sampler (``localization.range.pslp.PSLPSettings``; ``name`` is its ``algorithm``).",
    )

    @dataclass(frozen=True)
    class Config:
        """``python -m experiments.pslp CONFIG.yaml``."""

        name: str | None = setting(None, "the run's name; null: the config file's name", kind="str")
        seed: int = setting(0, "the random seed (a sweep's seed)", null=False)
        trials: int = setting(
            1, "simulated networks, stacked and vmapped", check=Check(min=1, kind="int", want="a positive integer")
        )
        batch_size: int | None = setting(
            None,
            "trials per compiled batch; null: all at once",
            check=Check(min=1, kind="int", want="null or a positive integer"),
        )
        data: Data = section(Data, "the network")
        measurement: Measurement = section(Measurement, "the measurement model")
        algorithm: Algorithm = section(Algorithm, "the sampler")
        compare: list | None = setting(
            None,
            "algorithm names run beside algorithm.name at equal proposals (fig6_2)",
            check=Check(fn=_names_ok, want="a non-empty list of algorithm names"),
        )
        output: Output = section(Output, "what is written")
        targets: Targets = section(Targets, "the checks")
        rss: RSS = section(RSS, "RSS localization (an RSS data source: data.rss, data.utah44, data.rss_sim)")

    return Config


def resolve_config(raw: dict) -> dict:
    from sensorcal_jax.runs.settings import resolve
    from sensorcal_jax.runs.targets import split_listed

    raw, listed = split_listed(raw)  # targets as data (sensorcal_jax.runs.targets) instead of named thresholds
    cfg = resolve(raw, settings())
    if listed is not None:
        cfg["targets"] = listed
    d = raw.get("data") or {}
    from experiments._pslp_rss_config import source

    if source(cfg) is not None:
        return cfg
    if cfg["data"]["file"] is not None:
        sim_keys = [k for k in d if k not in ("file", "plausible_ratio")]
        if sim_keys:
            raise ConfigError(f"config: data.file given together with simulator keys {sim_keys}; use one or the other")
        if cfg["trials"] != 1:
            raise ConfigError("config: trials must be 1 when data.file names one network")
    if listed is None and cfg["targets"]["worst_lt5_ideal_sd"] is not None and not cfg["output"]["ideal"]:
        raise ConfigError(
            "config: targets.worst_lt5_ideal_sd needs output.ideal: true (the exact-sampler "
            "reference it is measured against)"
        )
    return cfg
