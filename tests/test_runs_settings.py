"""Settings declared once (sensorcal_jax.runs.settings): validation, the library's fields reused, docs/configs.md."""

import dataclasses
import os
import re
from dataclasses import dataclass

import pytest
import yaml

from sensorcal_jax.runs.config import ConfigError
from sensorcal_jax.runs.settings import (
    Check,
    defaults,
    from_library,
    load_declaration,
    render_docs,
    resolve,
    section,
    setting,
    undocumented,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = os.path.join(ROOT, "docs", "configs.md")


@dataclass(frozen=True)
class _Inner:
    n: int = setting(3, "a count", min=1)
    mode: str = setting("a", "a mode", choices=("a", "b"))
    x: float | None = setting(None, "a fraction", kind="number", gt=0, lt=1)


@dataclass(frozen=True)
class _Toy:
    seed: int = setting(0, "the seed")
    inner: _Inner = section(_Inner, "a section")
    spread: list = setting([1, 2], "two numbers", check=Check(fn=lambda v: len(v) == 2, want="[lo, hi]"))


def test_defaults_in_declaration_order_and_unknown_keys_refused():
    assert defaults(_Toy) == {"seed": 0, "inner": {"n": 3, "mode": "a", "x": None}, "spread": [1, 2]}
    assert list(resolve({"inner": {"x": 0.5}}, _Toy)["inner"]) == ["n", "mode", "x"]
    with pytest.raises(ConfigError, match=r"unknown key 'inner\.m'"):
        resolve({"inner": {"m": 1}}, _Toy)


@pytest.mark.parametrize(
    "raw, msg",
    [
        ({"inner": {"n": -3}}, "config: inner.n must be an integer >= 1, got -3"),
        ({"inner": {"n": 2.0}}, "config: inner.n must be an integer, got float"),  # the type: merge_defaults
        ({"inner": {"mode": "c"}}, "config: inner.mode must be one of a, b, got 'c'"),
        ({"inner": {"x": 1}}, "config: inner.x must be null or a number in (0, 1), got 1"),
        ({"inner": {"x": "half"}}, "config: inner.x must be null or a number in (0, 1), got 'half'"),
        ({"inner": {"x": True}}, "config: inner.x must be null or a number in (0, 1), got true"),
        ({"seed": None}, "config: seed must be an integer, got null"),
        ({"spread": [1, 2, 3]}, "config: spread must be [lo, hi], got [1, 2, 3]"),
    ],
)
def test_errors_name_the_key_path_and_what_is_wrong(raw, msg):
    with pytest.raises(ConfigError) as e:
        resolve(raw, _Toy)
    assert str(e.value) == msg


def test_frozen_and_undocumented_fields_are_found():
    with pytest.raises(dataclasses.FrozenInstanceError):
        _Inner().n = 4

    @dataclass(frozen=True)
    class Bad:
        a: int = setting(1, "")
        inner: _Inner = section(_Inner, "")

    assert undocumented(Bad) == ["a", "inner"]
    assert undocumented(_Toy) == []


def test_a_library_section_reuses_the_library_fields():
    import experiments.pslp as driver
    from sensorcal_jax.localization.range.settings import PSLPSettings

    sec = next(f for f in dataclasses.fields(driver.settings()) if f.name == "algorithm").metadata["section"]
    lib = [f.name for f in dataclasses.fields(PSLPSettings)]
    assert [f.name for f in dataclasses.fields(sec)] == [n for n in lib if n != "algorithm"] + ["name"]
    assert defaults(sec)["n_particles"] == PSLPSettings().n_particles
    Lib = from_library("L", PSLPSettings, {}, doc="x")
    assert len(undocumented(Lib)) == len(lib)  # docs are the runs layer's to add


def _blocks(text):
    return re.findall(r"<!-- settings: ([\w.:]+) -->", text)


def test_every_declared_config_key_is_documented():
    text = open(DOCS).read()
    assert _blocks(text), "docs/configs.md has no generated settings table"
    for ref in _blocks(text):
        assert undocumented(load_declaration(ref)) == [], ref


def test_docs_configs_md_is_up_to_date_with_the_declarations():
    text = open(DOCS).read()
    assert render_docs(text) == text, "docs/configs.md is out of date: python -m sensorcal_jax.runs docs --write"


def test_the_command_line_error_names_the_config_file(tmp_path, capsys):
    import experiments.pslp as driver

    p = tmp_path / "x.yaml"
    p.write_text(yaml.safe_dump({"data": {"n_sensors": -3}}))
    assert driver.main([str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert capsys.readouterr().err.strip() == f"error: {p}: data.n_sensors must be an integer >= 1, got -3"
