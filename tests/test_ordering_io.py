"""Ch.4 input files: the Ch.3 time,sensor CSV (times only order) and the sensor-only CSV; errors name file/line;
a property test of the sensor-only reader (with issue 29's empty row, extra field, labels differing in case)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensorcal_jax.io.ordering import load_order, save_order
from sensorcal_jax.topology.ordering.infer import order_topology


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_time_sensor_file_is_ordered_by_time(tmp_path):
    p = _write(tmp_path, "ev.csv", "time,sensor\n3.0,b\n1.0,a\n2.0,c\n2.0,a\n")
    o = load_order(p)
    assert o.has_times and o.labels == ("a", "b", "c")
    assert [o.labels[i] for i in o.sensor] == ["a", "c", "a", "b"]  # tie at 2.0 keeps file order


def test_sensor_only_file_keeps_row_order(tmp_path):
    p = _write(tmp_path, "seq.csv", "sensor,extra\n\ns10,x\ns2,y\ns10,z\n\n\n")  # (empty rows outside: ignored)
    o = load_order(p)
    assert not o.has_times and o.labels == ("s2", "s10")  # natural label order, as io.events
    assert [o.labels[i] for i in o.sensor] == ["s10", "s2", "s10"]


def test_save_order_round_trip(tmp_path):
    p = str(tmp_path / "s.csv")
    save_order(p, [2, 0, 1, 0], labels=["a", "b", "c"])
    o = load_order(p)
    assert [o.labels[i] for i in o.sensor] == ["c", "a", "b", "a"]


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "is empty"),
        ("when,where\n1,a\n", r"line 1: no 'sensor' column; unknown column\(s\) \['when', 'where'\]"),
        ("sensor\n", "no detections"),
        ("sensor,x\na,1\n\n,2\n", "line 4: field 'sensor' is empty"),
        ("time,sensor\n1.0,a\nnoon,b\n", "line 3: time 'noon' is not a number"),
        ("sensor\na\na\na\n", "only 1 distinct sensor"),
        ("time,sensor\n1.0,a\n2.0,a\n", "only 1 distinct sensor"),
    ],
)
def test_bad_files_name_file_line_field(tmp_path, text, match):
    p = _write(tmp_path, "bad.csv", text)
    with pytest.raises(ValueError, match=match) as e:
        load_order(p)
    assert "bad.csv" in str(e.value)


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_order(str(tmp_path / "nope.csv"))


def test_order_topology_reads_a_path(tmp_path):
    seq = np.tile([0, 1, 2, 3], 50)
    p = str(tmp_path / "s.csv")
    save_order(p, seq, labels=["n0", "n1", "n2", "n3"])
    r = order_topology(p, 1)
    assert r.labels == ("n0", "n1", "n2", "n3")
    assert sorted(r.edges) == [("n0", "n1"), ("n1", "n2"), ("n2", "n3"), ("n3", "n0")]
    with pytest.raises(ValueError, match="longer than the sequence"):
        save_order(p, [0, 1, 0], labels=["a", "b"])
        order_topology(p, 5)


# -- the property test of the sensor-only reader ----------------------------------------------------------------
@st.composite
def _order_mutations(draw):
    seq = draw(st.lists(st.sampled_from(["s1", "s2", "s10", "gate-b"]), min_size=4, max_size=12))
    seq = ["s1", "s2"] + seq  # (two distinct sensors at least)
    rows = [lab + "\n" for lab in seq]
    kind = draw(
        st.sampled_from(
            ["plain", "outside_blank", "crlf", "bom", "spaces", "declared", "inside_blank"] + ["extra_field", "case"]
        )
    )
    k = draw(st.integers(1, len(rows) - 1))
    same, head = True, "sensor\n"
    if kind == "outside_blank":
        rows = ["\n"] * draw(st.integers(0, 2)) + rows + ["\n", " \n"][: draw(st.integers(0, 2))]
    elif kind == "crlf":
        rows = [r.replace("\n", "\r\n") for r in rows]
    elif kind == "bom":
        head = "\ufeff" + head
    elif kind == "spaces":
        rows = [f"  {r.strip()} \n" for r in rows]
    elif kind == "declared":
        head, rows = "sensor,note\n", [r.strip() + ",x\n" for r in rows]
    elif kind == "inside_blank":  # arrival order: an empty row between detections is a lost detection
        rows.insert(k, "\n" * draw(st.integers(1, 3)))
        same = ("empty row between the detections", f"line {k + 2}:")
    elif kind == "extra_field":
        rows[k] = rows[k].strip() + ",x\n"
        same = ("extra field", f"line {k + 2}:")
    elif kind == "case":
        rows = ["S1\n"] + rows
        same = ("differ only in case", "'S1'")
    return same, seq, head + "".join(rows)


@settings(
    max_examples=80, deadline=2000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(_order_mutations())
def test_sensor_only_mutations_give_the_same_order_or_an_error_saying_what(tmp_path, mutation):
    same, seq, text = mutation
    p = tmp_path / "o.csv"
    p.write_text(text, encoding="utf-8", newline="")
    try:
        o = load_order(str(p))
    except ValueError as e:
        assert same is not True, f"a harmless change was refused: {e}"
        assert "o.csv" in str(e) and all(w in str(e) for w in same), str(e)
        return
    assert same is True, f"a physically impossible order was accepted ({same[0]!r} expected)"
    assert [o.labels[i] for i in o.sensor] == seq and not o.has_times
