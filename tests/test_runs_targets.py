"""Targets as data (sensorcal_jax.runs.targets): one function checks every driver's targets."""

import math

import pytest

from sensorcal_jax.runs.config import ConfigError
from sensorcal_jax.runs.targets import check_targets, validate_targets


def test_each_comparison_and_the_target_text():
    values = {"a": 1.0, "b": {"c": 2}, "nan": math.nan, "ref": 3.0, "sd": 0.5}
    checks = check_targets(
        [
            {"metric": "a", "max": 1.0},
            {"name": "b_small", "metric": "b.c", "lt": 2},
            {"metric": "nan", "min": 0},  # NaN fails
            {"name": "vs_ref", "metric": "a", "min": {"metric": "ref", "sd": "sd", "k": 2}, "target": ">= {bound:.2f}"},
            {"name": "window", "metric": "a", "between": [0.5, 1.5]},
            {"metric": "absent", "max": 1},  # not produced by this run: left out
            {"name": "no_ref", "metric": "a", "min": {"metric": "absent"}, "unavailable": "no reference"},
        ],
        values,
    )
    assert checks == {
        "a": {"value": 1.0, "target": "<= 1.0", "pass": True},
        "b_small": {"value": 2, "target": "< 2", "pass": False},
        "nan": {"value": values["nan"], "target": ">= 0", "pass": False},
        "vs_ref": {"value": 1.0, "target": ">= 2.00", "pass": False},
        "window": {"value": 1.0, "target": "in [0.5, 1.5]", "pass": True},
        "no_ref": {"value": 1.0, "target": "no reference", "pass": False},
    }


@pytest.mark.parametrize(
    "targets, msg",
    [
        ({"a": 1}, "targets must be a list"),
        ([{"max": 1}], r"targets\[0\]\.metric"),
        ([{"metric": "a"}], r"exactly one of"),
        ([{"metric": "a", "max": 1, "min": 0}], r"exactly one of"),
        ([{"metric": "a", "max": "big"}], r"targets\[0\]\.max must be a number"),
        ([{"metric": "a", "between": [2, 1]}], r"between must be \[lo, hi\]"),
        ([{"metric": "a", "max": 1, "typo": 2}], r"unknown key\(s\) \['typo'\]"),
    ],
)
def test_bad_targets_name_the_entry(targets, msg):
    with pytest.raises(ConfigError, match=msg):
        validate_targets(targets)


def test_a_driver_takes_targets_as_data_with_the_same_checks_as_its_named_thresholds():
    import experiments.pslp as pslp
    import experiments.topology as topology

    named = pslp.resolve_config({"targets": {"mean_error_max": 2.6, "coverage_90_min": 0.85}})
    listed = pslp.resolve_config({"targets": pslp.legacy_targets(named["targets"])})
    assert listed["targets"] == [
        {"name": "mean_error", "metric": "mean_error", "max": 2.6},
        {"name": "coverage_90", "metric": "coverage_90", "between": [0.85, 1.0]},
    ]
    agg = {"mean_error": 2.0, "coverage_90": 0.8}
    assert (
        pslp._checks(named, agg)
        == pslp._checks(listed, agg)
        == {
            "mean_error": {"value": 2.0, "target": "<= 2.6", "pass": True},
            "coverage_90": {"value": 0.8, "target": "in [0.85, 1.0]", "pass": False},
        }
    )
    cfg = topology.resolve_config({"targets": [{"metric": "perfect_fraction", "min": 0.95}]})
    assert topology._checks(cfg, {"perfect_fraction": 1.0})["perfect_fraction"]["pass"] is True
    with pytest.raises(ConfigError, match=r"targets\[0\]"):
        topology.resolve_config({"targets": [{"metric": "perfect_fraction"}]})
