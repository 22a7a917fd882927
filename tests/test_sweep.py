"""Sweep grammar, seed derivation and --set parsing (sensorcal_jax.runs.sweep), in-process; CLI: test_sweep_cli.py."""

import numpy as np
import pytest

from experiments import pslp
from sensorcal_jax.runs.config import ConfigError
from sensorcal_jax.runs.sweep import apply_overrides, check_keys, expand, parse_set, point_id, set_dotted, split_sweep


def _ref_seed(sweep_seed, overrides, index):
    # the documented derivation written out again: SeedSequence([seed, index, sha256(sorted JSON)[:16] as 4 words])
    import hashlib
    import json

    words = [sweep_seed, index]
    if overrides is not None:
        h = hashlib.sha256(json.dumps(overrides, sort_keys=True, separators=(",", ":")).encode()).digest()
        words += [int.from_bytes(h[i : i + 4], "little") for i in range(0, 16, 4)]
    return int(np.random.SeedSequence(words).generate_state(1, np.uint32)[0]) // 2


def test_grid_variants_seeds_product_in_order():
    spec = {"grid": {"a.x": [1, 2, 3], "b": [None, 30]}, "variants": [{"c": "s"}, {"c": "i", "d.e": 1}], "seeds": 2}
    pts = expand(spec, 7)
    assert len(pts) == 3 * 2 * 2 * 2
    assert [p.overrides for p in pts[:4]] == [{"a.x": 1, "b": None, "c": "s"}] * 2 + [
        {"a.x": 1, "b": None, "c": "i", "d.e": 1}
    ] * 2
    assert [p.seed_index for p in pts[:4]] == [0, 1, 0, 1]
    assert pts[4].overrides == {"a.x": 1, "b": 30, "c": "s"}
    assert len({p.id for p in pts}) == len(pts)
    for p in pts:
        assert p.seed == _ref_seed(7, p.overrides, p.seed_index)
        assert 0 <= p.seed < 2**31


def test_a_points_seed_does_not_depend_on_the_other_points():
    small = expand({"grid": {"n": [2, 4]}, "seeds": 3}, 11)
    big = expand({"grid": {"n": [1, 2, 3, 4, 5]}, "variants": [{}], "seeds": 6}, 11)
    by_id = {p.id: p for p in big}
    for p in small:
        assert by_id[p.id] == p
    # another sweep seed, other seeds; common_seeds: the same seeds at every grid point
    assert {p.seed for p in expand({"grid": {"n": [2, 4]}, "seeds": 3}, 12)}.isdisjoint({p.seed for p in small})
    common = expand({"grid": {"n": [2, 4]}, "seeds": 3, "common_seeds": True}, 11)
    assert [p.seed for p in common[:3]] == [p.seed for p in common[3:]]
    assert [p.seed for p in common[:3]] == [_ref_seed(11, None, i) for i in range(3)]
    assert len({p.seed for p in small}) == 6


def test_explicit_seeds_are_used_as_given_and_no_grid_is_seeds_only():
    pts = expand({"seeds": [63, 0, 5]}, 1)
    assert [(p.overrides, p.seed, p.seed_index) for p in pts] == [({}, 63, 0), ({}, 0, 1), ({}, 5, 2)]
    assert pts[0].id == point_id({}, 63)


@pytest.mark.parametrize(
    "spec, field",
    [
        ({"grid": {"algorithm.n_particles": []}}, "sweep.grid.algorithm.n_particles"),
        ({"grid": {"a": 3}}, "sweep.grid.a"),
        ({"grid": [1, 2]}, "sweep.grid"),
        ({"seeds": 0}, "sweep.seeds"),
        ({"seeds": True}, "sweep.seeds"),
        ({"seeds": [1, 1]}, "sweep.seeds"),
        ({"seeds": []}, "sweep.seeds"),
        ({"seeds": [-1]}, "sweep.seeds"),
        ({"variants": []}, "sweep.variants"),
        ({"variants": [3]}, "sweep.variants[0]"),
        ({"grid": {"a": [1]}, "variants": [{"a": 2}]}, "sweep.variants[0]"),
        ({"grid": {"a": [1, 1]}}, "occurs twice"),
        ({"grid": {"seed": [1, 2]}}, "sweep.seeds"),
        ({"common_seeds": 1}, "sweep.common_seeds"),
    ],
)
def test_bad_sweep_specs_name_the_field(spec, field):
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        expand(spec, 0)


def test_unknown_swept_key_is_named_with_what_is_allowed():
    base = pslp.resolve_config({})
    pts = expand({"grid": {"algorithm.n_particlez": [1, 2]}}, 0)
    with pytest.raises(
        ConfigError, match=r"unknown key 'algorithm.n_particlez' \(allowed under algorithm: .*n_particles"
    ):
        check_keys(pts, base)
    with pytest.raises(ConfigError, match="unknown key 'dta.area'"):
        check_keys(expand({"variants": [{"dta.area": 5}]}, 0), base)
    check_keys(expand({"grid": {"algorithm.n_particles": [4], "data.sensing_range": [None, 30]}}, 0), base)


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("algorithm.n_particles=32", "algorithm.n_particles", 32),
        ("data.area=1.5e+2", "data.area", 150.0),
        ("data.sensing_range=null", "data.sensing_range", None),
        ("data.sensing_range=", "data.sensing_range", None),
        ("output.plots=false", "output.plots", False),
        ("algorithm.name=standard", "algorithm.name", "standard"),
        ("data.beacon_spread=[5, 25.0]", "data.beacon_spread", [5, 25.0]),
        ("name='007'", "name", "007"),
        ("x=a=b", "x", "a=b"),
    ],
)
def test_set_values_are_yaml_typed(text, key, value):
    k, v = parse_set(text)
    assert (k, v) == (key, value) and type(v) is type(value)


@pytest.mark.parametrize(
    "text, msg",
    [
        ("algorithm.n_particles", "expected key=value"),
        ("=3", "key '' is empty"),
        ("a..b=3", "key 'a..b' is empty or has an empty part"),
        ("algorithm.n_particles=[1, 2", "--set algorithm.n_particles: the value '\\[1, 2' is not valid YAML"),
    ],
)
def test_set_errors_name_the_key(text, msg):
    with pytest.raises(ConfigError, match=msg):
        parse_set(text)


def test_set_dotted_and_the_drivers_type_check_name_the_key():
    raw = {"data": {"n_sensors": 10}, "trials": 2}
    set_dotted(raw, *parse_set("data.area=50"))
    set_dotted(raw, *parse_set("algorithm.n_particles=8"))
    assert raw == {"data": {"n_sensors": 10, "area": 50}, "trials": 2, "algorithm": {"n_particles": 8}}
    with pytest.raises(ConfigError, match=r"--set trials.x: trials is 2, not a mapping"):
        set_dotted(raw, *parse_set("trials.x=1"))
    set_dotted(raw, *parse_set("algorithm.n_particles=many"))
    with pytest.raises(ConfigError, match=r"algorithm.n_particles must be an integer, got text 'many'"):
        pslp.resolve_config(raw)
    # a grid key with dots under sweep.grid stays one key
    set_dotted(raw, *parse_set("sweep.grid.algorithm.n_particles=[4, 8]"))
    assert raw["sweep"] == {"grid": {"algorithm.n_particles": [4, 8]}}


def test_split_sweep_leaves_a_drivers_own_sweep_keys_and_configs_without_one_alone():
    raw = {"seed": 1, "sweep": {"x": "edge_ratio", "values": [1.2], "seeds": 3}}
    base, spec = split_sweep(raw)
    assert base == {"seed": 1, "sweep": {"x": "edge_ratio", "values": [1.2]}} and spec == {"seeds": 3}
    assert raw["sweep"]["seeds"] == 3  # not modified
    own = {"sweep": {"data.n_edges": [10, 20]}}
    assert split_sweep(own) == (own, None)
    assert split_sweep({"seed": 2}) == ({"seed": 2}, None)
    base, spec = split_sweep({"sweep": {"grid": {"a": [1]}}})
    assert base == {} and spec == {"grid": {"a": [1]}}
    assert apply_overrides({"a": {"b": 1}}, {"a.c": 2, "seed": 9}) == {"a": {"b": 1, "c": 2}, "seed": 9}


def test_shipped_sweep_configs_expand_and_every_point_resolves():
    import glob
    import os

    import yaml

    from experiments import exploration

    drivers = {"fig6_3_particles": pslp, "overhead_200": exploration}
    paths = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "configs", "sweeps", "*.yaml")))
    assert sorted(os.path.basename(p)[:-5] for p in paths) == sorted(drivers)
    sizes = {}
    for path in paths:
        name = os.path.basename(path)[:-5]
        base, spec = split_sweep(yaml.safe_load(open(path)))
        pts = expand(spec, base["seed"])
        check_keys(pts, drivers[name].resolve_config(base))
        for p in pts:
            drivers[name].resolve_config(apply_overrides(base, dict(p.overrides, seed=p.seed)))
        sizes[name] = len(pts)
    assert sizes == {"fig6_3_particles": 60, "overhead_200": 200}
