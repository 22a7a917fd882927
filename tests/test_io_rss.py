"""The RSS data formats (sensorcal_jax.io.rss, io.rss_utah): the folder of CSV files, the Utah/Patwari layout,
and the one validating constructor, on real files in tmp_path."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from sensorcal_jax.io.rss import RSSProblem, default_area, from_arrays, load_rss_folder, write_rss_folder
from sensorcal_jax.io.rss_utah import corner_anchors, load_utah44

UTAH = Path(__file__).resolve().parents[2] / "shared" / "data" / "utah44"

NODES = """node,x,y,anchor
A,0,0,1
B,10,0,yes
C,0,10,TRUE
d,,,0
e,,,no
"""
LINKS = """from,to,rss_db
A,d,-50.5
d,A,-51
B,d,-60
C,e,-55
e,d,-40
A,d,-49.5
"""
TRUTH = """node,x,y
d,3,4
A,0,0
"""


def _folder(tmp_path, nodes=NODES, links=LINKS, truth=TRUTH, **extra) -> Path:
    d = tmp_path / "net"
    d.mkdir(parents=True, exist_ok=True)
    for name, text in (("nodes.csv", nodes), ("links.csv", links), ("truth.csv", truth), *extra.items()):
        if text is not None:
            (d / name).write_text(text)
    return d


def _line(text: str, k: int, new: str) -> str:
    """``text`` with its line k (1-based) replaced by ``new``."""
    lines = text.splitlines()
    lines[k - 1] = new
    return "\n".join(lines) + "\n"


def _assert_same(a: RSSProblem, b: RSSProblem):
    assert a.names == b.names
    for f in ("tx", "rx", "rss_db", "anchors", "anchor_positions", "area"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f
    assert (a.truth is None) == (b.truth is None)
    if a.truth is not None:
        assert np.array_equal(a.truth, b.truth, equal_nan=True)
    assert a.unconnected == b.unconnected


def test_load_reads_the_folder(tmp_path):
    p = load_rss_folder(_folder(tmp_path))
    assert p.names == ("A", "B", "C", "d", "e")
    assert (p.n_nodes, p.n_readings, p.n_anchors) == (5, 6, 3)
    assert p.tx.tolist() == [0, 3, 1, 2, 4, 0] and p.rx.tolist() == [3, 0, 3, 4, 3, 3]  # repeats kept, in order
    assert p.rss_db.tolist() == [-50.5, -51.0, -60.0, -55.0, -40.0, -49.5]
    assert p.tx.dtype == np.int64 and p.rss_db.dtype == np.float64 and p.anchors.dtype == bool
    assert p.unknown.tolist() == [3, 4] and p.index("d") == 3
    assert np.isnan(p.anchor_positions[3:]).all() and p.anchor_positions[1].tolist() == [10.0, 0.0]
    assert p.truth[3].tolist() == [3.0, 4.0] and np.isnan(p.truth[[1, 2, 4]]).all()  # a subset: NaN rows
    assert np.array_equal(p.area, [[-2.5, -2.5], [12.5, 12.5]])  # the anchors' box grown by 25% of 10
    assert p.source == str(tmp_path / "net") and p.unconnected == ()
    with pytest.raises(ValueError, match="no node named 'zz'"):
        p.index("zz")
    with pytest.raises(ValueError):
        p.rss_db[0] = 0.0  # read-only


@pytest.mark.parametrize("with_truth", [True, False])
def test_write_load_round_trip(tmp_path, with_truth):
    rng = np.random.default_rng(1)
    n = 7
    pos = rng.uniform(0, 20, (n, 2))
    anchors = np.array([1, 1, 1, 0, 0, 0, 0], bool)
    tx = np.array([0, 3, 3, 4, 5, 6, 6, 2, 1], np.int64)
    rx = np.array([3, 0, 0, 5, 6, 3, 1, 5, 4], np.int64)
    rss = -40 - 30 * rng.random(tx.size)  # unrounded floats: repr must carry them exactly
    truth = pos.copy() if with_truth else None
    if with_truth:
        truth[4] = np.nan
    names = ("a 1", "b,2", 'c"3', "4", "5", "6", "7")  # a space, a comma, a quote inside
    p = from_arrays(names, tx, rx, rss, anchors, np.where(anchors[:, None], pos, np.nan), truth, source="sim")
    write_rss_folder(p, tmp_path / "out")
    _assert_same(p, load_rss_folder(tmp_path / "out"))
    # a custom prior box travels in area.csv; the default one writes none (and a stale one is removed)
    q = from_arrays(names, tx, rx, rss, anchors, p.anchor_positions, truth, area=[[-5, -6], [30, 31.5]])
    write_rss_folder(q, tmp_path / "out")
    assert (tmp_path / "out" / "area.csv").exists()
    _assert_same(q, load_rss_folder(tmp_path / "out"))
    write_rss_folder(p, tmp_path / "out")
    assert not (tmp_path / "out" / "area.csv").exists()
    _assert_same(p, load_rss_folder(tmp_path / "out"))


def test_round_trip_of_the_loaded_folder_and_unconnected(tmp_path):
    links = LINKS.replace("C,e,-55\ne,d,-40\n", "C,d,-55\n")
    with pytest.raises(ValueError, match=r"nodes\.csv: line 6: field 'node': node\(s\) \['e'\] have no reading"):
        load_rss_folder(_folder(tmp_path, links=links))
    with pytest.raises(ValueError, match="allow_unconnected: true samples them from the prior box"):
        load_rss_folder(_folder(tmp_path, links=links))
    p = load_rss_folder(_folder(tmp_path, links=links), allow_unconnected=True)
    assert p.unconnected == ("e",)
    write_rss_folder(p, tmp_path / "again")
    _assert_same(p, load_rss_folder(tmp_path / "again", allow_unconnected=True))


BAD_LINKS = [  # (line 3 of links.csv replaced by, the message it must give)
    ("d,A,-5x", r"line 3: field 'rss_db': not a number: '-5x'"),
    ("d,A,", r"line 3: field 'rss_db': empty"),
    ('d,A,"-55,3"', r"line 3: field 'rss_db': not a number: '-55,3' \(comma decimal\? write -55\.3\)"),
    ("d,A,-55,3", r"line 3: 4 fields, the header has 3 .*field 'rss_db': a comma decimal like '-55,3'"),
    ("d,A,-55 dBm", r"line 3: field 'rss_db': not a number: '-55 dBm' \(write the number without its unit"),
    ("d,A,nan", r"line 3: field 'rss_db': not finite: 'nan'"),
    ("d,A,-inf", r"line 3: field 'rss_db': not finite: '-inf'"),
    ("d,A,1e999", r"line 3: field 'rss_db': not finite"),
    ("d,A,45", r"line 3: field 'rss_db': 45 dB is above max_rss_db = 30 dB, above any transmit power: probably "),
    ("d,A,3.2e-05", None),  # accepted (a plain float)
    ("A,A,-50", r"line 3: field 'to': a self-link \('A' to itself\)"),
    ("A,zz,-50", r"line 3: field 'to': node 'zz' is not in nodes\.csv"),
    ("D,A,-50", r"line 3: field 'from': node 'D' is not in nodes\.csv \(did you mean 'd'\?\)"),
    (",A,-50", r"line 3: field 'from': empty node name"),
    ("d,A", r"line 3: 2 fields, the header has 3 \(from,to,rss_db\)"),
]


@pytest.mark.parametrize("row, message", BAD_LINKS)
def test_bad_links_row_names_file_line_and_field(tmp_path, row, message):
    d = _folder(tmp_path, links=_line(LINKS, 3, row))
    if message is None:
        assert load_rss_folder(d).rss_db[1] == 3.2e-05
        return
    with pytest.raises(ValueError, match=re.escape(str(d / "links.csv")) + ": " + message):
        load_rss_folder(d)


def test_links_spaces_and_column_order(tmp_path):
    links = "rss_db , to,from\n  -50.5 , d , A \n-51,A,d\n-60,d,B\n\n-55,e,C\n-40,d,e\n"
    p = load_rss_folder(_folder(tmp_path, links=links))
    assert p.tx.tolist() == [0, 3, 1, 2, 4] and p.rss_db.tolist() == [-50.5, -51.0, -60.0, -55.0, -40.0]
    assert load_rss_folder(_folder(tmp_path, links=LINKS.replace("-40", "35")), max_rss_db=40).rss_db[4] == 35


@pytest.mark.parametrize(
    "header, message",
    [
        ("from,to,rss_db,quality", r"line 1: unknown column\(s\) \['quality'\]; the header must be from,to,rss_db"),
        ("from,to,rss", r"line 1: unknown column\(s\) \['rss'\]; missing column\(s\) \['rss_db'\]"),
        ("from,to,rss_db,to", r"line 1: repeated column\(s\) \['to'\]"),
        ("from;to;rss_db", r".*semicolon-separated\? the files are comma-separated"),
    ],
)
def test_bad_links_header(tmp_path, header, message):
    d = _folder(tmp_path, links=_line(LINKS, 1, header))
    with pytest.raises(ValueError, match=re.escape(str(d / "links.csv")) + ": " + message):
        load_rss_folder(d)


BAD_NODES = [  # (line 5 of nodes.csv, "d,,,0", replaced by, the message)
    ("d,,,maybe", r"line 5: field 'anchor': 'maybe' is not one of 1/0, true/false, yes/no"),
    ("d,1,2,0", r"line 5: field 'x': node 'd' is not an anchor but has a coordinate; .*truth\.csv"),
    ("d,,2,false", r"line 5: field 'y': node 'd' is not an anchor .*truth\.csv"),
    ("d,4,,1", r"line 5: field 'y': anchor 'd' has no coordinate"),
    ("d,,,1", r"line 5: field 'x': anchor 'd' has no coordinate"),
    ('d,"1,5",2,1', r"line 5: field 'x': not a number: '1,5' \(comma decimal\?"),
    ("d,1x,2,1", r"line 5: field 'x': not a number: '1x'"),
    ("d,1,inf,1", r"line 5: field 'y': not finite: 'inf'"),
    ("B,,,0", r"line 5: field 'node': 'B' repeated \(first on line 3\)"),
    ("a,,,0", r"line 5: field 'node': 'a' and 'A' \(line 2\) differ only in case: probably the same node"),
    (",,,0", r"line 5: field 'node': empty node name"),
    ("d,,0", r"line 5: 3 fields, the header has 4"),
]


@pytest.mark.parametrize("row, message", BAD_NODES)
def test_bad_nodes_row_names_file_line_and_field(tmp_path, row, message):
    d = _folder(tmp_path, nodes=_line(NODES, 5, row))
    with pytest.raises(ValueError, match=re.escape(str(d / "nodes.csv")) + ": " + message):
        load_rss_folder(d)


def test_case_only_names_refused(tmp_path):
    nodes = NODES + "CAM-1,,,0\ncam-1,,,0\n"
    d = _folder(tmp_path, nodes=nodes)
    with pytest.raises(ValueError, match=r"line 8: field 'node': 'cam-1' and 'CAM-1' \(line 7\) differ only in case"):
        load_rss_folder(d)


BAD_TRUTH = [  # (line 2 of truth.csv, "d,3,4", replaced by, the message)
    ("zz,3,4", r"line 2: field 'node': 'zz' is not in nodes\.csv"),
    ("A,0,0", r"line 3: field 'node': 'A' repeated \(first on line 2\)"),
    ("d,3,four", r"line 2: field 'y': not a number: 'four'"),
    ("d,,4", r"line 2: field 'x': empty"),
    ("B,10,0.5", r"line 2: field 'y': anchor 'B' at \(10, 0.5\) here but at \(10.0, 0.0\) in nodes\.csv"),
]


@pytest.mark.parametrize("row, message", BAD_TRUTH)
def test_bad_truth_row_names_file_line_and_field(tmp_path, row, message):
    d = _folder(tmp_path, truth=_line(TRUTH, 2, row))
    with pytest.raises(ValueError, match=re.escape(str(d / "truth.csv")) + ": " + message):
        load_rss_folder(d)


def test_missing_paths_and_empty_files(tmp_path):
    with pytest.raises(ValueError, match=re.escape(str(tmp_path / "nope")) + ": RSS data folder not found"):
        load_rss_folder(tmp_path / "nope")
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a folder"):
        load_rss_folder(tmp_path / "file")
    for name in ("links.csv", "nodes.csv"):
        d = _folder(tmp_path / name)
        (d / name).unlink()
        with pytest.raises(ValueError, match=re.escape(str(d / name)) + ": file not found"):
            load_rss_folder(d)
    d = _folder(tmp_path / "empty", links="from,to,rss_db\n")
    with pytest.raises(ValueError, match=r"links\.csv: no readings after the header"):
        load_rss_folder(d)
    d = _folder(tmp_path / "empty2", links="")
    with pytest.raises(ValueError, match=r"links\.csv: empty file \(expected the header from,to,rss_db\)"):
        load_rss_folder(d)
    d = _folder(tmp_path / "empty3", truth="node,x,y\n")
    with pytest.raises(ValueError, match=r"truth\.csv: no rows after the header \(remove the file"):
        load_rss_folder(d)
    d = _folder(tmp_path / "bin", nodes=None)
    (d / "nodes.csv").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(ValueError, match=r"nodes\.csv: not a readable CSV text file"):
        load_rss_folder(d)


def test_frame_and_area_refusals(tmp_path):
    with pytest.raises(ValueError, match=r"2 anchor\(s\) \['A', 'B'\]; with fewer than three non-collinear anchors "):
        load_rss_folder(_folder(tmp_path, nodes=_line(NODES, 4, "C,,,0"), truth=None))
    with pytest.raises(ValueError, match=r"collinear; .*translation, rotation and reflection\) is not fixed"):
        load_rss_folder(_folder(tmp_path, nodes=_line(NODES, 4, "C,20,0,1"), truth=None))
    with pytest.raises(ValueError, match=r"area: anchor 'B' at \[10.0, 0.0\] lies outside"):
        load_rss_folder(_folder(tmp_path), area=[[-1, -1], [5, 11]])
    with pytest.raises(ValueError, match=r"area: expected \[\[xmin, ymin\], \[xmax, ymax\]\]"):
        load_rss_folder(_folder(tmp_path), area=[[0, 0], [-1, 11]])
    d = _folder(tmp_path, **{"area.csv": "xmin,ymin,xmax,ymax\n-1,-1,20,20\n"})
    assert load_rss_folder(d).area.tolist() == [[-1, -1], [20, 20]]
    with pytest.raises(ValueError, match=r"area\.csv: the prior box .* differs from the area argument"):
        load_rss_folder(d, area=[[-2, -2], [20, 20]])
    (d / "area.csv").write_text("xmin,ymin,xmax,ymax\n-1,-1,-5,20\n")
    with pytest.raises(ValueError, match=r"area\.csv: line 2: field 'xmax': -5 is not above xmin = -1"):
        load_rss_folder(d)


def _arrays(**change):
    a = dict(
        names=("A", "B", "C", "d"),
        tx=np.array([0, 1, 2, 3]),
        rx=np.array([3, 3, 3, 0]),
        rss_db=np.array([-50.0, -55, -60, -52]),
        anchors=np.array([1, 1, 1, 0], bool),
        anchor_positions=np.array([[0, 0], [10, 0], [0, 10], [np.nan, np.nan]]),
        truth=np.array([[0, 0], [10, 0], [0, 10], [4, 4.0]]),
    )
    a.update(change)
    return a


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(names=("A", "B", "A", "d")), r"names: 'A' is both node 0 and node 2"),
        (dict(names=("A", "B", "b", "d")), r"names: 'B' \(node 1\) and 'b' \(node 2\) differ only in case"),
        (dict(names=("A", "B", " C", "d")), r"names: node 2 is ' C'"),
        (dict(names=("A", "B", 3, "d")), r"names: node 2 is 3 \(int\)"),
        (dict(tx=np.array([0, 1, 2, 4])), r"tx: reading 3 names node index 4, outside 0..3"),
        (dict(tx=np.array([0.0, 1, 2, 3])), r"tx: must be a numeric array \(M,\) of int node indices"),
        (dict(rx=np.array([3, 3, 3])), r"tx, rx, rss_db: lengths differ \(4, 3, 4\)"),
        (dict(rx=np.array([3, 3, 2, 0])), r"rx: reading 2 \('C' to 'C'\) is a self-link"),
        (dict(rss_db=np.array([-50, np.nan, -60, -52])), r"rss_db: reading 1 \('B' to 'd'\) is nan"),
        (dict(rss_db=np.array([-50, -5, 800, -52])), r"rss_db: reading 2 \('C' to 'd'\) is 800 dB, above max_rss_db"),
        (dict(rss_db=np.array(["-50", "-5", "-6", "-52"])), r"rss_db: must be a numeric array"),
        (dict(anchors=np.array([1, 1, 1], bool)), r"anchors: expected shape \(4,\)"),
        (dict(anchors=np.array([1, 1, 1, 2])), r"anchors: must be booleans"),
        (dict(anchor_positions=np.zeros((4, 3))), r"anchor_positions: expected shape \(4, 2\)"),
        (
            dict(anchor_positions=np.array([[0, 0], [10, np.nan], [0, 10], [np.nan] * 2])),
            r"anchor_positions: anchor 'B' has no finite",
        ),
        (
            dict(anchor_positions=np.array([[0, 0], [10, 0], [0, 10], [1, 1]])),
            r"anchor_positions: node 'd' is not an anchor but has a",
        ),
        (dict(truth=np.zeros((3, 2))), r"truth: expected shape \(4, 2\)"),
        (dict(truth=np.array([[0, 0], [10, 0], [0, 10], [4, np.inf]])), r"truth: node 'd' has \[4.0, inf\]"),
        (dict(truth=np.array([[0, 0], [10, 0], [0, 10.1], [4, 4]])), r"truth: anchor 'C' is at \[0.0, 10.1\] in truth"),
        (dict(anchors=np.array([1, 1, 0, 0], bool)), r"anchor_positions: node 'C' is not an anchor"),
    ],
)
def test_from_arrays_refuses(change, message):
    with pytest.raises(ValueError, match=r"^sim: " + message):
        from_arrays(**_arrays(**change), source="sim")


def test_from_arrays_accepts_and_defaults():
    p = RSSProblem.from_arrays(**_arrays(truth=None))
    assert p.truth is None and p.source == "" and np.array_equal(p.area, default_area([[0, 0], [10, 0], [0, 10]]))
    assert from_arrays(**_arrays(truth=np.full((4, 2), np.nan))).truth is None  # nothing known
    # an anchor with no reading is kept but fixes nothing: three anchors with readings are still needed
    with pytest.raises(ValueError, match=r"only 2 of the 3 anchors have a reading \(none for \['C'\]\)"):
        from_arrays(**_arrays(tx=np.array([0, 1, 3]), rx=np.array([3, 3, 0]), rss_db=np.array([-5.0, -6, -7])))
    with pytest.raises(ValueError, match=r"^RSS data: node\(s\) \['d'\] have no reading at all"):
        from_arrays(**_arrays(tx=np.array([0, 1]), rx=np.array([2, 2]), rss_db=np.array([-5.0, -6])))


# ---------------------------------------------------------------------------------------------- Utah


def _utah_folder(tmp_path, means, locs) -> Path:
    d = tmp_path / "utah"
    d.mkdir(exist_ok=True)
    (d / "means.txt").write_text("\n".join(" ".join(f"{v:.2f}" for v in row) for row in means) + "\n")
    scipy.io.savemat(d / "deviceLocs.mat", {"deviceLocs": np.asarray(locs, float)})
    return d


def test_utah_layout_on_a_small_copy(tmp_path):
    locs = np.array([[0, 0], [5, 0.2], [10, 0], [10, 10], [0.3, 10], [5, 5]])
    means = -40 - np.arange(36, dtype=float).reshape(6, 6)
    np.fill_diagonal(means, 0.0)
    means[5, 2] = 0.0  # exactly 0.00 off the diagonal: no measurement
    p = load_utah44(_utah_folder(tmp_path, means, locs))
    assert p.names == ("1", "2", "3", "4", "5", "6") and p.n_readings == 29
    assert [p.names[k] for k in np.flatnonzero(p.anchors)] == ["1", "3", "4", "5"]
    assert p.tx[:5].tolist() == [0] * 5 and p.rx[:5].tolist() == [1, 2, 3, 4, 5] and p.rss_db[0] == -41.0
    assert np.array_equal(p.truth, locs)
    q = load_utah44(tmp_path / "utah", anchors=["2", 4, "6"])
    assert np.flatnonzero(q.anchors).tolist() == [1, 3, 5]
    for bad, message in (
        (["2", 2, "6"], "device 2 listed twice"),
        ([1, 2, 7], "device 7 is not one of 1..6"),
        ("2", ""),
    ):
        with pytest.raises(ValueError, match="anchors: " + message):
            load_utah44(tmp_path / "utah", anchors=bad)
    means[1, 3] = np.nan
    d = _utah_folder(tmp_path, means, locs)
    with pytest.raises(ValueError, match=r"means\.txt: line 2 \(transmitter 2\): field 'column 4 \(receiver 4\)'"):
        load_utah44(d)
    with pytest.raises(ValueError, match=r"means\.txt: 6 rows, but deviceLocs\.mat has 7 devices"):
        load_utah44(_utah_folder(tmp_path, means, np.vstack([locs, [1, 1]])))
    d = _utah_folder(tmp_path, means, locs)
    (d / "means.txt").write_text("0 -1 -2\n-1 0 -3\n-2 -3 0\n-1 -1 -1\n-1 -1 -1\n-1 -1\n")
    with pytest.raises(ValueError, match=r"means\.txt: line 1 \(transmitter 1\): 3 columns, expected 6"):
        load_utah44(d)
    with pytest.raises(ValueError, match="Utah data folder not found"):
        load_utah44(tmp_path / "nope")


def test_utah44_real_data():
    if not UTAH.is_dir():
        pytest.skip(f"Utah44 data not found at {UTAH}")
    locs = scipy.io.loadmat(UTAH / "deviceLocs.mat")["deviceLocs"]
    p = load_utah44(UTAH)
    assert p.n_nodes == 44 and p.n_readings == 44 * 43 and p.n_anchors == 4
    # the corner anchors, found here independently: per corner of the box, the nearest device
    xs, ys = locs[:, 0], locs[:, 1]
    expected = set()
    for cx, cy in ((xs.min(), ys.min()), (xs.max(), ys.min()), (xs.max(), ys.max()), (xs.min(), ys.max())):
        expected.add(int(np.argmin((xs - cx) ** 2 + (ys - cy) ** 2)) + 1)
    assert len(expected) == 4
    assert {int(p.names[k]) for k in np.flatnonzero(p.anchors)} == expected
    assert sorted(int(k) + 1 for k in corner_anchors(locs)) == sorted(expected)
    assert np.all(p.rss_db < 0)
    assert np.array_equal(p.truth, locs) and np.array_equal(p.anchor_positions[p.anchors], locs[p.anchors])
    assert p.unconnected == () and np.all(p.area[0] < locs.min(0)) and np.all(p.area[1] > locs.max(0))
