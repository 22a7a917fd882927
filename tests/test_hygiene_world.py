"""Issue 15 item 11 (world.json): a non-finite coordinate names the node, a node defined twice is refused, a
binary file or a directory is one error line; a property test of the world.json reader."""

import copy
import json
import os
import subprocess

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensorcal_jax.exploration import load_world

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DUDEK = os.path.join(ROOT, "configs", "exploration", "worlds", "dudek_a.json")


def _valid() -> dict:
    with open(DUDEK) as f:
        return json.load(f)


def test_a_non_finite_coordinate_names_the_node_through_the_cli(tmp_path, capsys):
    from experiments import exploration

    text = open(DUDEK).read().replace('"D": [4, 2]', '"D": [4, NaN]')
    (tmp_path / "w.json").write_text(text)
    (tmp_path / "c.yaml").write_text(
        yaml.safe_dump({"world": {"file": str(tmp_path / "w.json")}, "strategy": {"name": "bft"}})
    )
    # the command line (main(argv)) in this process: python -m experiments.exploration is tests/test_sweep_cli.py's
    rc = exploration.main([str(tmp_path / "c.yaml"), "--out", str(tmp_path / "o"), "--quiet"])
    p = subprocess.CompletedProcess([], rc, *capsys.readouterr())
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "nodes['D'] must be finite [x, y] numbers, got [4, nan]" in p.stderr


@pytest.mark.parametrize(
    "text,match",
    [
        ('{"nodes": {"A": [0, 0], "B": [1, 0], "A": [5, 5]}, "edges": [["A", "B"]]}', r"key\(s\) \['A'\] appear more"),
        ('{"nodes": {"A": [0, 1e400], "B": [1, 0]}, "edges": [["A", "B"]]}', r"nodes\['A'\] must be finite"),
        ('{"nodes": {"A": [0, Infinity], "B": [1, 0]}, "edges": [["A", "B"]]}', r"nodes\['A'\] must be finite"),
    ],
)
def test_silent_json_quirks_are_refused(tmp_path, text, match):
    (tmp_path / "w.json").write_text(text)
    with pytest.raises(ValueError, match=match) as e:
        load_world(tmp_path / "w.json")
    assert "w.json" in str(e.value)


def test_binary_file_and_directory_name_the_file(tmp_path):
    (tmp_path / "w.json").write_bytes(b"\xff\xfe\x00\x01garbage")
    with pytest.raises(ValueError, match="is not UTF-8 text"):
        load_world(tmp_path / "w.json")
    with pytest.raises(ValueError, match="cannot be read"):
        load_world(tmp_path)


def _same(a, b):
    return (
        a.rotation == b.rotation
        and a.labels == b.labels
        and np.array_equal(np.asarray(a.positions), np.asarray(b.positions))
    )


_NAMES = (
    "nodes",
    "edges",
    "node",
    "world",
    "JSON",
    "key",
    "edge",
    "vertex",
    "position",
    "simple",
    "connected",
    "direction",
    "UTF-8",
)


@st.composite
def _world_mutation(draw):
    d = _valid()
    kind = draw(
        st.sampled_from(
            [
                "edge_order",
                "flip_edge",
                "reformat",
                "bom",
                "drop_key",
                "extra_key",
                "coord",
                "drop_node",
                "edge_name",
                "dup_edge",
                "self_loop",
                "edge_shape",
                "text_byte",
            ]
        )
    )
    names = list(d["nodes"])
    k = draw(st.integers(0, len(d["edges"]) - 1))
    if kind == "edge_order":
        d["edges"] = draw(st.permutations(d["edges"]))
        return True, json.dumps(d)
    if kind == "flip_edge":
        d["edges"][k] = d["edges"][k][::-1]
        return True, json.dumps(d)
    if kind == "bom":
        return True, "\ufeff" + json.dumps(d)
    if kind == "reformat":
        return True, json.dumps(d, indent=draw(st.integers(0, 4)), sort_keys=False)
    if kind == "drop_key":
        d.pop(draw(st.sampled_from(["nodes", "edges"])))
    elif kind == "extra_key":
        d[draw(st.sampled_from(["positions", "Nodes", ""]))] = 1
    elif kind == "coord":
        n = draw(st.sampled_from(names))
        d["nodes"][n][draw(st.integers(0, 1))] = draw(
            st.sampled_from([float("nan"), float("inf"), "1", None, True, [1], 1e308, -0.0, 2])
        )
    elif kind == "drop_node":
        d["nodes"].pop(draw(st.sampled_from(names)))
    elif kind == "edge_name":
        d["edges"][k][draw(st.integers(0, 1))] = draw(st.sampled_from(["Z", 0, None, "a", 1.5, ["A"]]))
    elif kind == "dup_edge":
        d["edges"].append(copy.copy(d["edges"][k]))
    elif kind == "self_loop":
        d["edges"][k] = [d["edges"][k][0]] * 2
    elif kind == "edge_shape":
        d["edges"][k] = d["edges"][k] + draw(st.sampled_from([["A"], []]))
    text = json.dumps(d)
    if kind == "text_byte":
        i = draw(st.integers(0, len(text) - 1))
        text = text[:i] + draw(st.sampled_from(list('{}[],:"0-.e ') + ["\x00", "NaN"])) + text[i + 1 :]
    return False, text


@settings(
    max_examples=150, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)
@given(_world_mutation())
def test_world_mutations_give_a_clean_error_or_the_same_world(tmp_path, mutation):
    same, text = mutation
    p = tmp_path / "w.json"
    p.write_text(text, encoding="utf-8")
    base = load_world(DUDEK)
    try:
        w = load_world(p)
    except ValueError as e:
        assert not same, f"a harmless change was refused: {e}"
        # the loader's errors name the file ("world file '.../w.json'"), the graph's own checks say "world ..."
        assert str(e).startswith("world"), str(e)
        assert any(n in str(e) for n in _NAMES), str(e)
        return
    if same:
        assert _same(w, base)
    else:  # accepted: a valid world with finite, distinct positions
        pos = np.asarray(w.positions)
        assert np.all(np.isfinite(pos)) and len(np.unique(pos, axis=0)) == w.n and w.m >= 1
