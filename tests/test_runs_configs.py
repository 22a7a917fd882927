"""Issue 29 point 3: each shipped config writes its own run folder, a run name cannot leave runs/, a YAML key given
twice and an empty config file are errors naming the file and line, a negative seed names the seed."""

import glob
import os

import pytest
import yaml

from sensorcal_jax.runs.config import ConfigError, load_config, run_folder

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = {"experiment": "single", "seed": 3, "trials": 1, "world": {"n_nodes": 6}, "output": {"plots": False}}
DRIVERS = ("pslp", "topology", "robot", "ordering", "exploration")


def _write(path, text):
    path.write_text(text)
    return str(path)


def _main(argv):
    from experiments import exploration

    return exploration.main(argv)


def test_every_shipped_config_has_its_own_run_folder_and_the_defaults_are_named_by_driver():
    folders = {}
    for path in sorted(glob.glob(os.path.join(ROOT, "configs", "*", "*.yaml"))):
        raw = load_config(path)
        name = raw.get("name") or os.path.splitext(os.path.basename(path))[0]
        folder = run_folder(name)
        assert folder not in folders, f"{path} and {folders[folder]} both write {folder}"
        folders[folder] = path
    for d in DRIVERS:
        assert folders[os.path.join("runs", f"{d}-default")] == os.path.join(ROOT, "configs", d, "default.yaml")


def test_the_default_name_reaches_the_resolved_config():
    from experiments import pslp, robot, topology

    for drv, d in ((pslp, "pslp"), (robot, "robot"), (topology, "topology")):
        cfg = drv.DRIVER.resolve(load_config(os.path.join(ROOT, "configs", d, "default.yaml")))
        assert cfg["name"] == f"{d}-default"


@pytest.mark.parametrize("name", ["../../x", "..", "a/../../b", "/tmp/elsewhere", "", "  ", "./"])
def test_a_run_name_that_leaves_runs_is_refused(name):
    with pytest.raises(ConfigError, match="name"):
        run_folder(name)
    with pytest.raises(ConfigError, match="name"):  # with an --out too: the name is checked either way
        run_folder(name, "some/out")


def test_a_run_name_inside_runs_is_kept():
    assert run_folder("ch6/fig6_3") == os.path.join("runs", "ch6", "fig6_3")
    assert run_folder("a/./b") == os.path.join("runs", "a", "b")
    assert run_folder("pslp-default", "elsewhere") == "elsewhere"


def test_the_command_line_refuses_an_escaping_name_and_writes_nothing(tmp_path, capsys, monkeypatch):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    cfg = _write(work / "c.yaml", yaml.safe_dump(dict(TINY, name="../../x")))
    for extra in ([], ["--out", str(work / "o")]):
        assert _main([cfg, "--quiet", *extra]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {cfg}: name '../../x' would leave runs/") and err.count("\n") == 1
    assert not (tmp_path / "x").exists() and not (work / "runs").exists() and not (work / "o").exists()
    # the same for a sweep: its run store is runs/<name>
    cfg = _write(work / "s.yaml", yaml.safe_dump(dict(TINY, name="../../x", sweep={"seeds": 2})))
    assert _main([cfg, "--quiet"]) == 2
    assert "would leave runs/" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_a_key_given_twice_names_the_key_and_both_lines(tmp_path):
    p = _write(tmp_path / "c.yaml", "seed: 1\nworld:\n  n_nodes: 6\n  edge_ratio: 1.4\n  n_nodes: 8\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value).startswith(
        f"config file {p!r} line 5: the key 'world.n_nodes' is given twice (first on line 3)"
    )
    p = _write(tmp_path / "top.yaml", "seed: 1\ntrials: 2\nseed: 2\n")
    with pytest.raises(ConfigError, match=r"line 3: the key 'seed' is given twice \(first on line 1\)"):
        load_config(p)
    p = _write(tmp_path / "list.yaml", "targets:\n  - {name: a, metric: x}\n  - {name: b, metric: y, name: c}\n")
    with pytest.raises(ConfigError, match=r"line 3: the key 'targets\[1\]\.name' is given twice"):
        load_config(p)
    # the same key in two different mappings is fine
    p = _write(tmp_path / "ok.yaml", "a: {n: 1}\nb: {n: 2}\n")
    assert load_config(p) == {"a": {"n": 1}, "b": {"n": 2}}


def test_the_command_line_names_the_duplicate_key(tmp_path, capsys):
    p = _write(tmp_path / "c.yaml", "experiment: single\nseed: 1\nseed: 2\n")
    assert _main([p, "--quiet", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert (
        err == f"error: config file {p!r} line 3: the key 'seed' is given twice (first on line 2); YAML would "
        "silently keep the last: remove one\n"
    )


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n", "---\n"])
def test_an_empty_config_file_is_an_error_naming_it(tmp_path, capsys, text):
    p = _write(tmp_path / "empty.yaml", text)
    with pytest.raises(ConfigError, match=r"empty\.yaml' is empty \(no keys\)"):
        load_config(p)
    assert _main([p, "--quiet", "--out", str(tmp_path / "o")]) == 2
    assert "is empty (no keys)" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_negative_seed_names_the_seed(tmp_path, capsys):
    cfg = _write(tmp_path / "c.yaml", yaml.safe_dump(TINY))
    assert _main([cfg, "--seed", "-5", "--quiet", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == "error: --seed -5: the seed must be an integer >= 0\n"
    cfg = _write(tmp_path / "n.yaml", yaml.safe_dump(dict(TINY, seed=-5)))
    assert _main([cfg, "--quiet", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == f"error: {cfg}: seed must be an integer >= 0, got -5\n"
    from experiments.exploration import DRIVER

    with pytest.raises(ConfigError, match="seed must be an integer >= 0, got -1"):
        DRIVER(TINY, out=str(tmp_path / "py"), overrides={"seed": -1})
