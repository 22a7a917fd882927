"""The config of ``experiments.robot``, declared once (sensorcal_jax.runs.settings): defaults, checks and
docs/configs.md's table; ``resolve_config`` reads a raw config with it, ``settings`` / ``noise_of`` turn it into the
library's ``RobotSettings`` / ``NoiseModel``; ``ROBOT_DOCS`` and ``simulate_section`` serve the other robot drivers."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from sensorcal_jax.runs.config import ConfigError, merge_defaults
from sensorcal_jax.runs.settings import is_number

SOURCES = ("simulate", "mrclam", "plaza", "folder")

ROBOT_DOCS = {
    "blocking": "sample a sensor's position and the poses that see it as one block",
    "rao_blackwell": "integrate the sensor positions out of the pose moves (Rao-Blackwellised)",
    "n_restarts": "independent restarts (chains) around the MAP point",
    "tune_windows": "step-size adaptation windows",
    "window_sweeps": "sweeps per adaptation window",
    "target_accept": "acceptance rate the step sizes are tuned to, in (0, 1)",
    "burn_in": "sweeps after the tuning before draws are kept",
    "stop": "the stop rule: psrf | split_rhat",
    "threshold": "the stop rule's threshold; null: 1.2 (psrf) / 1.01 (split_rhat)",
    "chunk_draws": "draws per restart between stop-rule checks (the first check comes after these)",
    "max_draws": "most draws per restart (>= chunk_draws)",
    "thin": "sweeps per draw",
    "init_spread": "restarts start at MAP + init_spread x (Laplace draw - MAP)",
    "map_optimizer": "the optimizer of the MAP point (optax): lbfgs | adam",
    "map_steps": "most MAP optimizer steps",
    "max_pose_draws": "pose draws kept per restart (evenly thinned)",
    "block_moves": "whole-path Laplace (pCN) moves per sweep (0: the thesis' sampler); above 3000 path coordinates "
    "a draw is these moves alone",
}


def simulate_section(sensors: int, steps: int, check_steps: bool = False):
    """The ``data.simulate`` section of the robot drivers (sim/robot_path.py), with a driver's defaults."""
    from sensorcal_jax.runs.settings import Check, setting

    steps_check = Check(kind="int", min=1, want="a positive integer") if check_steps else Check()

    @dataclass(frozen=True)
    class Simulate:
        """The simulator (sim/robot_path.py)."""

        n_sensors: int = setting(sensors, "sensors (landmarks) of the simulated network")
        n_steps: int = setting(steps, "odometry steps of the robot's path", check=steps_check)
        noise: str = setting("moderate", "the simulator's noise level (sim/robot_path.py)")
        kind: str = setting("relative_pose", "what a sighting measures (models/robot.py)")
        area: float = setting(10.0, "side of the square the sensors lie in")
        min_separation: float | None = setting(None, "least distance between two sensors; null: none", kind="number")

    return Simulate


@functools.cache
def _plaza_section(bound):
    """The ``data.plaza`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Plaza:
        """A Plaza range-only log (io/plaza.py: ``NAME_DR.txt``, ``NAME_TD.txt``, truth from ``NAME_.mat``)."""

        path: str | None = setting(None, "the folder of the log's files", kind="str")
        name: str = setting("Plaza2", "the log's file prefix (NAME of NAME_DR.txt)")
        max_speed: float | None = setting(
            None, "the fastest plausible motion (m/s); null: 10 x the log's 99th-percentile speed", check=bound
        )

    return Plaza


def _targets_section():
    """The ``targets`` section (the Rao-Blackwellized runs' checks)."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Targets:
        """The thesis' numbers checked (summary.json ``checks``); null: not checked; or a list of targets."""

        coverage_90_min: float | None = setting(None, "check the sampler's 90% coverage >= this", kind="number")
        coverage_90_max: float | None = setting(None, "check the sampler's 90% coverage <= this", kind="number")
        coverage_95_min: float | None = setting(None, "check the sampler's 95% coverage >= this", kind="number")
        coverage_95_each_min: float | None = setting(None, "check every trial's 95% coverage >= this", kind="number")
        rmse_over_gtsam_max: float | None = setting(
            None, "check every trial's sensor RMSE / GTSAM's <= this", kind="number"
        )
        psrf_max: float | None = setting(None, "check the sampler's PSRF < this", kind="number")
        hausdorff_z_max: dict | None = setting(None, "{method: z}: check each method's Hausdorff z-score <= z")
        hausdorff_z_min: dict | None = setting(None, "{method: z}: check each method's Hausdorff z-score > z")

    return Targets


def config_settings():
    """The config of ``experiments.robot``, declared once (the sampler's keys from ``RobotSettings``)."""
    from sensorcal_jax.localization.robot import RobotSettings
    from sensorcal_jax.runs.settings import Check, from_library, section, setting

    Simulate = simulate_section(6, 50)

    bound = Check(kind="number", null=True, fn=lambda v: v > 0, want="null or a number > 0 (.inf: no check)")

    Plaza = _plaza_section(bound)

    @dataclass(frozen=True)
    class Data:
        """One source: ``simulate`` (default), ``mrclam`` (the UTIAS MRCLAM dataset), ``plaza`` (a Plaza
        range-only log) or ``folder`` (CSV files)."""

        simulate: Simulate = section(Simulate, "the simulator's keys")
        mrclam: dict = section(
            dict, "{path, robot (an integer or a list: one trial per robot), max_sightings, time_window}", open=True
        )
        plaza: Plaza = section(Plaza, "a Plaza log (give path)")
        folder: str | None = setting(None, "a folder of CSV files (docs/formats.md)", kind="str")
        folder_max_step: float | None = setting(
            None,
            "data.folder's longest plausible odometry step (m); null: 100 x the log's 99th-percentile step",
            check=bound,
        )

    Algorithm = from_library(
        "Algorithm", RobotSettings, ROBOT_DOCS, doc="The sampler (``localization.robot.RobotSettings``)."
    )

    @dataclass(frozen=True)
    class Rbpf:
        """The Rao-Blackwellised particle filter baseline."""

        particles: list = setting([1000], "particle counts, one RBPF run each")
        proposal: str = setting("motion", "the RBPF's proposal")

    @dataclass(frozen=True)
    class Baselines:
        """Estimators run beside the sampler on the same data."""

        ekf: bool = setting(True, "the EKF")
        rbpf: Rbpf = section(Rbpf, "the RBPF")
        map: bool = setting(True, "the optax MAP point")
        laplace: bool = setting(False, "the Laplace approximation at the MAP point")
        gtsam: bool = setting(False, "GTSAM's batch ML with Marginals (pip install -e '.[bench]')")

    @dataclass(frozen=True)
    class Output:
        """What the run writes besides the summary."""

        plots: bool = setting(True, "write the PNG figures (--no-plots: false)")
        levels: list = setting([0.90, 0.95], "credible levels of the coverage figures")

    Targets = _targets_section()

    @dataclass(frozen=True)
    class Config:
        """``python -m experiments.robot CONFIG.yaml``."""

        name: str | None = setting(None, "the run's name; null: the config file's name", kind="str")
        seed: int = setting(0, "the random seed", null=False)
        trials: int = setting(
            1,
            "simulated networks (a list of MRCLAM robots: one each)",
            check=Check(kind="int", min=1, want="a positive integer"),
        )
        data: Data = section(Data, "the data source")
        noise: dict = section(dict, "the noise model (models/robot.py NoiseModel keys); null: the data's", open=True)
        algorithm: Algorithm = section(Algorithm, "the sampler")
        baselines: Baselines = section(Baselines, "the baselines")
        hausdorff: bool = setting(False, "score the posterior against the baselines by Hausdorff z-scores")
        noise_fit: dict | None = setting(
            None,
            "{odometry: [factors], measurement: [factors], odometry_bias: [[sd, corr], ...], odometry_slip: "
            "[[p, k], ...]}: the noise model chosen by the Laplace evidence first (with odometry_slip the white, "
            "each bias and each slip mixture are the alternatives)",
        )
        output: Output = section(Output, "what is written")
        targets: Targets = section(Targets, "the checks")
        range_only: dict = section(
            dict,
            "a range-only log's pipeline (localization/robot/range_only.py RangeOnlySettings keys: keyframe_rows, "
            "candidates, n_starts, prior, sampler)",
            open=True,
        )

    return Config


def _defaults():
    from sensorcal_jax.runs.settings import defaults

    return defaults(config_settings())


def resolve_config(raw: dict) -> dict:
    raw = dict(raw)
    data = dict(raw.get("data") or {})
    sources = [k for k in SOURCES if data.get(k) is not None]
    if len(sources) > 1:
        raise ConfigError(f"config: data names several sources {sources}; give one of {', '.join(SOURCES)}")
    if data.get("folder_max_step") is not None and sources != ["folder"]:
        raise ConfigError("config: data.folder_max_step applies to data.folder only (data.plaza: max_speed)")
    from sensorcal_jax.runs.settings import validate
    from sensorcal_jax.runs.targets import split_listed

    raw, listed = split_listed(raw)  # targets as data (sensorcal_jax.runs.targets) instead of named thresholds
    cfg = merge_defaults(raw, _defaults())
    if listed is not None:
        cfg["targets"] = listed
    validate(cfg, config_settings())
    cfg["data"]["source"] = sources[0] if sources else "simulate"
    for k in SOURCES:
        if k != cfg["data"]["source"]:
            cfg["data"][k] = None
    if cfg["data"]["source"] == "plaza" and not cfg["data"]["plaza"]["path"]:
        raise ConfigError("config: data.plaza needs 'path' (the folder of NAME_DR.txt, NAME_TD.txt[, NAME_.mat])")
    cfg["data"]["mrclam"] = (
        None
        if cfg["data"]["mrclam"] in (None, {})
        else {k: v for k, v in cfg["data"]["mrclam"].items() if k != "__open__"}
    )
    if cfg["data"]["source"] == "mrclam":
        m = cfg["data"]["mrclam"]
        bad = sorted(set(m) - {"path", "robot", "max_sightings", "time_window"})
        if bad or "path" not in m:
            raise ConfigError(
                f"config: data.mrclam needs 'path' (and optionally robot, max_sightings, time_window); "
                f"unknown keys {bad}"
            )
    cfg["noise"] = {k: v for k, v in cfg["noise"].items() if k != "__open__"} or None
    robots = (cfg["data"]["mrclam"] or {}).get("robot", 1)
    if isinstance(robots, list):
        if not robots or not all(isinstance(r, int) and not isinstance(r, bool) for r in robots):
            raise ConfigError(f"config: data.mrclam.robot must be an integer or a list of integers, got {robots!r}")
        if raw.get("trials") not in (None, len(robots)):
            raise ConfigError(
                f"config: trials ({raw['trials']!r}) must be left out with a list of robots (one trial per robot)"
            )
        cfg["trials"] = len(robots)
    elif cfg["data"]["source"] != "simulate" and cfg["trials"] != 1:
        raise ConfigError(
            "config: trials must be 1 when the data come from a file (or give data.mrclam.robot "
            "as a list: one trial per robot)"
        )
    _check_noise_fit(cfg["noise_fit"])
    for key in ("hausdorff_z_max", "hausdorff_z_min") if listed is None else ():
        t = cfg["targets"][key]
        if t is not None and not (isinstance(t, dict) and all(isinstance(v, (int, float)) for v in t.values())):
            raise ConfigError(f"config: targets.{key} must map a method name (ekf, rbpf_K) to a number, got {t!r}")
    cfg["algorithm"].pop("__open__", None)
    try:
        settings(cfg)
        noise_of(cfg)
    except ValueError as e:
        raise ConfigError(f"config: {e}") from None
    return cfg


def _check_noise_fit(nf) -> None:
    """ConfigError unless ``noise_fit`` maps odometry / measurement to factors > 0 and odometry_bias /
    odometry_slip to lists of valid [sd, corr] / [p, k] pairs."""
    if nf is None:
        return
    from sensorcal_jax.localization.robot.compare import check_bias_pairs, check_slip_pairs

    pairs = {
        "odometry_bias": (check_bias_pairs, "[sd >= 0, corr in [0, 1)]"),
        "odometry_slip": (check_slip_pairs, "[p in [0, 1), k >= 1]"),
    }
    ok = (
        isinstance(nf, dict)
        and set(nf) <= {"odometry", "measurement", *pairs}
        and all(
            isinstance(v, list) and v and all(is_number(x) and x > 0 for x in v)
            for k, v in nf.items()
            if k not in pairs
        )
    )
    if not ok:
        raise ConfigError(f"config: noise_fit must map odometry / measurement to lists of factors > 0, got {nf!r}")
    for key, (check, want) in pairs.items():
        v = nf.get(key)
        if v is None:
            continue
        try:
            if not (isinstance(v, list) and v and all(isinstance(p, list) and len(p) == 2 for p in v)):
                raise ValueError("not a list of pairs")
            check(v)
        except ValueError as e:
            raise ConfigError(f"config: noise_fit.{key} must be a list of {want} pairs, got {v!r} ({e})") from None


def file_log(cfg):
    """The log of a ``plaza`` or ``folder`` data section (the config's noise override given to the folder's log),
    None for the other sources (``experiments.robot.load_data`` reads those)."""
    d = cfg["data"]
    if d["source"] == "plaza":
        from sensorcal_jax.io.plaza import load_plaza

        p = d["plaza"]
        return load_plaza(p["path"], p["name"], max_speed=p["max_speed"])
    if d["source"] == "folder":
        from sensorcal_jax.io.robot_files import load_robot_folder

        return load_robot_folder(d["folder"], noise=noise_of(cfg), max_step=d["folder_max_step"])
    return None


def settings(cfg):
    from sensorcal_jax.localization.robot.sampler import RobotSettings

    return RobotSettings(**cfg["algorithm"])


def noise_of(cfg):
    """The config's noise override: a Table 7.1 level name (``{level: moderate}``) and/or NoiseModel fields."""
    from sensorcal_jax.models.robot import NoiseModel

    n = cfg["noise"]
    if not n:
        return None
    n = dict(n)
    level = n.pop("level", None)
    base = NoiseModel.table7_1(level).to_dict() if level else NoiseModel().to_dict()
    bad = sorted(set(n) - set(base))
    if bad:
        raise ValueError(f"unknown noise key(s) {bad}; known: level, {', '.join(base)}")
    base.update(n)
    return NoiseModel(**base)
