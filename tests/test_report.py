"""The reproduction report: REPRODUCTION.md regenerated from experiments/results/ byte for byte, --collect on real
run folders a driver wrote (a single run and a sweep), and bad results files named with their key."""

import csv
import glob
import importlib
import json
import os
import random
import re
import subprocess
import sys

import pytest
import yaml

from experiments import _report as R

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "experiments", "results")


def _cli(module, *args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture
def cli(capsys, monkeypatch):
    """``python -m MODULE ARGS`` in this process (the module's ``main(argv)``: its exit status and what it printed,
    as a CompletedProcess), from the repository's folder as :func:`_cli`: the command line without a second
    interpreter's imports; ``python -m experiments.report`` itself runs in
    test_committed_report_is_regenerated_byte_for_byte, ``python -m experiments.exploration`` in
    tests/test_sweep_cli.py."""
    monkeypatch.chdir(ROOT)

    def run(module, *args):
        capsys.readouterr()
        try:
            rc = importlib.import_module(module).main(list(map(str, args)))
        except SystemExit as e:  # argparse
            rc = e.code
        out = capsys.readouterr()
        return subprocess.CompletedProcess([module, *args], rc, out.out, out.err)

    return run


def test_committed_report_is_regenerated_byte_for_byte(tmp_path):
    out = tmp_path / "R.md"
    r = _cli("experiments.report", "experiments/results", "--out", out)
    assert r.returncode == 0, r.stderr
    with open(os.path.join(ROOT, "REPRODUCTION.md"), "rb") as f:
        committed = f.read()
    assert out.read_bytes() == committed, (
        "REPRODUCTION.md is not what `python -m experiments.report` writes from "
        "experiments/results/: regenerate it and commit both"
    )


def test_render_does_not_depend_on_the_order_files_are_read():
    paths = R.result_paths([RESULTS])
    shuffled = paths[:]
    random.Random(1).shuffle(shuffled)
    assert R.render(R.load_results(shuffled)) == R.render(R.load_results(paths))


def test_every_link_in_the_report_resolves():
    with open(os.path.join(ROOT, "REPRODUCTION.md")) as f:
        text = f.read()
    anchors = {R.slug(h) for h in re.findall(r"^#+ (.+)$", text, flags=re.M)}
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert links
    for link in links:
        path, _, anchor = link.partition("#")
        if path:
            assert os.path.exists(os.path.join(ROOT, path)), f"REPRODUCTION.md links a missing file {path}"
        else:
            assert anchor in anchors, f"REPRODUCTION.md links a missing section #{anchor}"


def test_results_files_are_small_json_or_csv_and_every_miss_has_evidence():
    files = sorted(os.listdir(RESULTS))
    assert files
    for name in files:
        assert name.endswith((".json", ".csv")), name
        assert os.path.getsize(os.path.join(RESULTS, name)) < 100_000, f"{name} is not small"
    entries = R.load_results([RESULTS])
    for e in entries:
        if any(r.get("pass") is False for r in e["rows"]):
            assert e.get("evidence"), f"{e['name']}: a target not met without evidence"
        if e["source"] == "transcribed":
            assert e["transcribed_from"] and e["provenance"]["git_commit"], e["name"]
    text = R.render(entries)
    n_rows = sum(len(e["rows"]) for e in entries if e["source"] == "transcribed")
    assert text.count(" (transcribed) ") >= n_rows, "every transcribed number is marked as such"


def test_regenerated_rows_match_the_checks_and_summary_they_were_condensed_from():
    for path in R.result_paths([RESULTS]):
        e = R.load_file(path)
        if e["source"] != "regenerated":
            continue
        for row in e["rows"]:
            if "check" in row:
                c = e["checks"][row["check"]]
                assert (row["ours"], row["target"], row["pass"]) == (c["value"], c["target"], c["pass"]), path


def _run_driver(cli, tmp_path, *extra):
    """The exploration driver's run (``cli``: in this process or ``_cli``, a subprocess) into tmp_path/run."""
    out = tmp_path / "run"
    r = cli(
        "experiments.exploration",
        "configs/exploration/fig5_8a_doubling.yaml",
        "--out",
        out,
        "--no-plots",
        "--quiet",
        *extra,
    )
    assert r.returncode == 0, r.stderr
    return out


def test_collect_condenses_a_real_run_folder(cli, tmp_path):
    run = _run_driver(cli, tmp_path)
    res = tmp_path / "results"
    r = cli("experiments.report", "--collect", run, "--name", "fig5_8a_doubling", "--results-dir", res)
    assert r.returncode == 0, r.stderr
    got = json.loads((res / "fig5_8a_doubling.json").read_text())
    summary = json.loads((run / "summary.json").read_text())
    assert got["source"] == "regenerated" and got["checks"] == summary["checks"]
    row = next(x for x in got["rows"] if x.get("check") == "solved_fraction")
    assert row["ours"] == summary["checks"]["solved_fraction"]["value"] and row["pass"] is True
    assert got["summary"]["aggregate"]["mean_max_models"] == summary["aggregate"]["mean_max_models"]
    assert "per_trial" not in got["summary"]  # condensed: no per-trial records
    with open(run / "config.resolved.yaml") as f:
        assert got["config_facts"]["seed"] == yaml.safe_load(f)["seed"]
    assert got["config_facts"]["targets"]["solved_min"] == 1.0
    # the driver wrote provenance.json beside its summary (sensorcal_jax.runs.folder.write_run_folder): collected as is
    prov = json.loads((run / "provenance.json").read_text())
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    assert prov["git_commit"] == (head if head else None)  # outside a git checkout: no commit, not ""
    assert prov["exit_status"] == 0 and prov["wall_s"] > 0
    assert prov["started"] <= prov["ended"] and prov["versions"]["numpy"]
    assert prov["command"].startswith("python -m experiments.exploration configs/exploration/fig5_8a_doubling.yaml")
    assert got["provenance"]["git_commit"] == prov["git_commit"]
    assert got["command"] == prov["command"].replace(str(run), "OUT")  # the run's folder written as OUT
    assert "commit_note" not in got["provenance"]
    # without it (a folder from before), the last commit before the summary, and said so, not invented
    os.remove(run / "provenance.json")
    r = cli("experiments.report", "--collect", run, "--name", "fig5_8a_doubling", "--results-dir", res)
    assert r.returncode == 0, r.stderr
    got = json.loads((res / "fig5_8a_doubling.json").read_text())
    commit = got["provenance"]["git_commit"]
    if head:  # a checkout: its last commit before the summary was written
        assert re.fullmatch(r"[0-9a-f]{40}", commit), commit
    else:
        assert commit is None
    assert "no provenance" in got["provenance"]["commit_note"]
    r = cli("experiments.report", res, "--out", "-")
    assert r.returncode == 0, r.stderr
    assert "fig5_8a_doubling" in r.stdout and "| PASS |" in r.stdout and "**Regenerated**" in r.stdout


def test_collect_reads_a_sweep_point_and_a_sweep_table(cli, tmp_path):
    # a subprocess: a sweep point's provenance is the sweep's sys.argv (python -m ...), not this process's
    run = _run_driver(_cli, tmp_path, "--set", "sweep.seeds=2", "--set", "trials=2")
    point = sorted(p for p in glob.glob(str(run / "*")) if os.path.isfile(os.path.join(p, "point.json")))[0]
    res = tmp_path / "results"
    r = cli("experiments.report", "--collect", point, "--name", "fig5_8a_doubling", "--results-dir", res)
    assert r.returncode == 0, r.stderr
    got = json.loads((res / "fig5_8a_doubling.json").read_text())
    rec = json.loads(open(os.path.join(point, "point.json")).read())
    assert got["provenance"]["git_commit"] == rec["provenance"]["git_commit"]
    assert got["command"].startswith("python -m experiments.exploration configs/exploration/fig5_8a_doubling.yaml")
    catalog = tmp_path / "catalog.json"
    catalog.write_text(
        json.dumps(
            {
                "tiny_sweep": {
                    "chapter": "5",
                    "order": 1,
                    "reproduces": ["Fig. 5.8a (sweep)"],
                    "title": "two seeds",
                    "config": None,
                    "rows": [
                        {"quantity": "solved fraction, point 1", "path": ["points", 1, "aggregate.solved_fraction"]}
                    ],
                }
            }
        )
    )
    r = cli("experiments.report", "--collect", run, "--name", "tiny_sweep", "--results-dir", res, "--catalog", catalog)
    assert r.returncode == 0, r.stderr
    got = json.loads((res / "tiny_sweep.json").read_text())
    with open(run / "points.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(got["points"]) == len(table) == 2
    assert got["rows"][0]["ours"] == float(table[1]["aggregate.solved_fraction"])
    os.remove(run / "sweep.json")  # a sweep still running (or killed) has no sweep.json yet: refused, not half-read
    r = cli("experiments.report", "--collect", run, "--name", "tiny_sweep", "--results-dir", res, "--catalog", catalog)
    assert r.returncode == 2 and "has not finished" in r.stderr, r.stderr


def _write(tmp_path, name, obj):
    p = tmp_path / name
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def _good():
    with open(os.path.join(RESULTS, "fig5_8a.json")) as f:
        return json.load(f)


@pytest.mark.parametrize(
    "mutate, key",
    [
        (lambda o: o.pop("command"), "'command'"),
        (lambda o: o["provenance"].pop("git_commit"), "'provenance.git_commit'"),
        (lambda o: o["rows"][0].pop("ours"), "'rows[0].ours'"),
        (lambda o: o.update(chapter="8"), "'chapter'"),
        (lambda o: o.update(source="guessed"), "'source'"),
        (lambda o: o.update(source="transcribed"), "'transcribed_from'"),
        (lambda o: o["rows"][0].update(passed=True), "'rows[0].passed'"),
        (lambda o: o.update(evidence={"text": "see there", "link": "entry:no_such_run"}), "'evidence.link'"),
    ],
)
def test_a_bad_results_file_is_named_with_its_key(cli, tmp_path, mutate, key):
    obj = _good()
    mutate(obj)
    p = _write(tmp_path, "bad.json", obj)
    r = cli("experiments.report", p, "--out", tmp_path / "R.md")
    assert r.returncode == 2
    assert str(p) in r.stderr and key in r.stderr, r.stderr
    assert not (tmp_path / "R.md").exists()


def test_malformed_json_is_named_with_its_line(cli, tmp_path):
    p = _write(tmp_path, "broken.json", '{\n "name": "x",\n "rows": [1, 2,,]\n}\n')
    r = cli("experiments.report", p, "--out", "-")
    assert r.returncode == 2 and str(p) in r.stderr and "not valid JSON (line 3" in r.stderr, r.stderr


def test_collect_refuses_a_folder_without_a_summary_and_an_unknown_name(cli, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    r = cli("experiments.report", "--collect", empty, "--name", "fig5_8a", "--results-dir", tmp_path)
    assert r.returncode == 2 and str(empty) in r.stderr and "summary.json" in r.stderr
    run = _run_driver(cli, tmp_path)
    r = cli("experiments.report", "--collect", run, "--name", "no_such_experiment", "--results-dir", tmp_path)
    assert r.returncode == 2 and "no_such_experiment" in r.stderr
    (run / "summary.json").write_text('{"checks": {"solved_fraction": ')
    r = cli("experiments.report", "--collect", run, "--name", "fig5_8a_doubling", "--results-dir", tmp_path)
    assert r.returncode == 2 and "summary.json" in r.stderr and "not valid JSON" in r.stderr


def test_numbers_are_printed_one_way():
    got = [R.fmt(x) for x in (80000.0, 0.0625, 2.97e5 + 0.2, 1.234e-5, [1, 2.5], {"a": True}, None, "a|b")]
    assert got == ["80,000", "0.0625", "2.97e5", "1.23e-5", "1 / 2.5", "a: yes", "–", "a\\|b"]
