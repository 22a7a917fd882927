"""The RSS sections of ``experiments.pslp``'s config (declared once, sensorcal_jax.runs.settings): the three
RSS data sources inside ``data`` and the ``rss`` section read into ``localization.range.rss_localize``'s
settings.  A run is an RSS run when one of ``data.rss.folder``, ``data.utah44.path`` or ``data.rss_sim.n_nodes``
is set; the range sections (``measurement``, ``algorithm``) are then not used."""

from __future__ import annotations

from dataclasses import dataclass

from sensorcal_jax.runs.settings import Check, from_library, setting

_AREA = Check(
    kind="list",
    fn=lambda v: isinstance(v, list) and len(v) == 2 and all(isinstance(r, list) and len(r) == 2 for r in v),
    want="null (the anchors' box grown by 25% of its larger side) or [[xmin, ymin], [xmax, ymax]]",
)


@dataclass(frozen=True)
class RSSFolder:
    """An RSS folder (docs/formats_rss.md): links.csv, nodes.csv, optional truth.csv."""

    folder: str | None = setting(None, "the RSS folder; null: not an RSS-folder run", kind="str")
    area: list | None = setting(None, "the unknown nodes' prior box", check=_AREA)
    allow_unconnected: bool = setting(False, "true: nodes with no reading are sampled from the prior box")
    max_rss_db: float = setting(30.0, "a reading above this is refused as a unit mix-up (dB above any transmit power)")


@dataclass(frozen=True)
class Utah44:
    """The Utah / Patwari et al. 2003 layout (means.txt + deviceLocs.mat)."""

    path: str | None = setting(None, "the folder with means.txt and deviceLocs.mat; null: not a Utah run", kind="str")
    anchors: object = setting(
        "corners",
        "corners (the device nearest each corner of the layout) or a list of device numbers",
        check=Check(kind="any", fn=lambda v: v == "corners" or isinstance(v, list), want="corners or a list"),
    )


@dataclass(frozen=True)
class RSSSim:
    """Simulated RSS networks with the model's own noise (sim/rss_network.py); ``trials`` networks."""

    n_nodes: int | None = setting(
        None,
        "nodes per network (4 corner anchors); null: not a simulated RSS run",
        check=Check(kind="int", min=5, want="null or an integer >= 5"),
    )
    area: list = setting([14.0, 13.0], "the area's sides [w, h] in metres", kind="list")
    p0: float = setting(-37.0, "received power at 1 m (dB)")
    n: float = setting(2.4, "path-loss exponent")
    sigma_db: float = setting(5.4, "shadowing sd (dB)", check=Check(gt=0))
    rho: float = setting(0.6, "correlation of a link's two directions", check=Check(min=0, lt=1))
    gain_sd: float = setting(0.0, "sd of the per-radio gain offsets (dB)", check=Check(min=0))
    nu: float | None = setting(
        None, "Student-t degrees of freedom of the pair shadowing; null: Gaussian", check=Check(kind="number", gt=0)
    )
    repeats: int = setting(1, "readings per directed link", check=Check(kind="int", min=1))


_RSS_DOCS = {
    "variant": "auto (the largest Laplace evidence among candidates) or a variant name: directed|shared "
    "[+gains] +gaussian|student (models/rss.py)",
    "candidates": "the variants auto compares",
    "map_jitter": "jittered copies of the ML peer the mode is also searched from (the likelihood has local optima)",
}
_SAMPLER_DOCS = {
    "n_chains": "chains (vmapped), started from the Laplace approximation of the mode",
    "tune_windows": "scale-adaptation windows",
    "tune_window_sweeps": "sweeps per window",
    "burn_in": "sweeps discarded after tuning",
    "thin": "sweeps between kept draws",
    "chunk_draws": "draws per chunk of the split-R-hat stop rule",
    "max_draws": "the most draws per chain (the run says when it stopped there unconverged)",
    "rhat_target": "draw until every coordinate's split R-hat is below this",
    "start_spread": "chains start at the mode plus this times a Laplace draw",
    "channel_moves": "random-walk moves of the channel alone per sweep",
    "joint_moves": "HMC moves of every free coordinate per sweep (Laplace covariance as inverse mass)",
    "hmc_steps": "leapfrog steps per HMC move",
    "sweeps": "single-site sweeps over the unknown nodes per step",
}


def rss_section():
    """The ``rss`` section: ``RSSSettings`` and its sampler's schedule, flat."""
    from sensorcal_jax.localization.range.rss_localize import RSSSettings
    from sensorcal_jax.localization.range.rss_sampler import RSSSamplerSettings

    sampler = {
        f.name: setting(getattr(RSSSamplerSettings(), f.name), _SAMPLER_DOCS.get(f.name, ""))
        for f in RSSSamplerSettings.__dataclass_fields__.values()
    }
    return from_library(
        "RSS",
        RSSSettings,
        _RSS_DOCS,
        skip=("prior", "sampler"),
        extra=sampler,
        checks={"variant": Check(kind="str"), "candidates": Check(kind="list")},
        doc="RSS localization (``localization.range.rss_localize.RSSSettings``; the sampler's schedule flat).",
    )


def rss_settings(cfg: dict):
    """The library settings of a resolved config's ``rss`` section."""
    from sensorcal_jax.localization.range.rss_localize import RSSSettings
    from sensorcal_jax.localization.range.rss_sampler import RSSSamplerSettings

    r = dict(cfg["rss"])
    keys = RSSSamplerSettings.__dataclass_fields__
    sampler = RSSSamplerSettings(**{k: r.pop(k) for k in list(r) if k in keys})
    r["candidates"] = tuple(r["candidates"])
    return RSSSettings(sampler=sampler, **r)


def source(cfg: dict) -> str | None:
    """Which RSS source a resolved config names (rss, utah44, rss_sim), or None for a range run; two: an error."""
    from sensorcal_jax.runs.config import ConfigError

    d = cfg["data"]
    named = [k for k, key in (("rss", "folder"), ("utah44", "path"), ("rss_sim", "n_nodes")) if d[k][key] is not None]
    if len(named) > 1:
        raise ConfigError(f"config: data names several RSS sources {named}; give one")
    if named and d["file"] is not None:
        raise ConfigError(f"config: data.file (ranges) given together with data.{named[0]}; give one")
    if named and named[0] != "rss_sim" and cfg["trials"] != 1:
        raise ConfigError(f"config: trials must be 1 when data.{named[0]} names one network")
    return named[0] if named else None
