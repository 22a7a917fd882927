"""experiments/notebooks/explore_posterior.ipynb executed headless (nbclient, the ipykernel ``python3`` kernel:
this interpreter) on tiny runs the real drivers write here; the run's path goes into the parameters cell."""

import os
import re
import sys

import nbformat
import pytest
import yaml
from nbclient import NotebookClient
from test_load_run import PSLP_TINY, ROBOT_TINY, TOPOLOGY_TINY, run_two_point_sweep

NOTEBOOK = os.path.join(os.path.dirname(__file__), "..", "experiments", "notebooks", "explore_posterior.ipynb")


def _execute(tmp_path, monkeypatch, **params):
    """The notebook with a cell after its ``parameters`` cell setting ``params`` (papermill's way), and a last
    cell printing the kernel's sys.prefix; executed in the notebook's folder, written to tmp_path/out.ipynb."""
    monkeypatch.setenv("IPYTHONDIR", str(tmp_path / "ipython"))  # the kernel's profile, not in HOME
    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path / "jupyter_runtime"))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1, "one cell tagged 'parameters'"
    nb.cells.insert(tagged[0] + 1, nbformat.v4.new_code_cell("\n".join(f"{k} = {v!r}" for k, v in params.items())))
    nb.cells.append(nbformat.v4.new_code_cell("import sys; print('kernel prefix', sys.prefix)"))
    NotebookClient(
        nb, kernel_name="python3", timeout=600, resources={"metadata": {"path": os.path.dirname(NOTEBOOK)}}
    ).execute()  # raises on a cell error
    nbformat.write(nb, str(tmp_path / "out.ipynb"))
    outs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outs if o.output_type == "error"]
    text = "\n".join(o.get("text", "") for o in outs if o.output_type == "stream")
    assert f"kernel prefix {sys.prefix}" in text  # the kernel is this environment's python
    return outs, text


def _images(outs):
    return [o for o in outs if "image/png" in o.get("data", {})]


def _html(outs):
    return [o["data"]["text/html"] for o in outs if "text/html" in o.get("data", {})]


def _plain(outs):
    return [o["data"]["text/plain"] for o in outs if "text/plain" in o.get("data", {})]


def test_notebook_on_a_pslp_run(tmp_path, monkeypatch):
    from experiments import pslp

    run = tmp_path / "pslp"
    assert pslp.main(["configs/pslp/quick.yaml", *PSLP_TINY, "--no-plots", "--out", str(run)]) == 0
    outs, text = _execute(tmp_path, monkeypatch, RUN=str(run), MAKE_DEMO=False)
    import sensorcal_jax as sc

    free = sc.load_run(run).result.free
    assert len(free) == 8
    # the az.summary table: one row per free sensor coordinate, the beacons left out
    tables = [t for t in _html(outs) if "r_hat" in t]
    assert len(tables) == 1
    rows = re.findall(r"<th>position\[(\d+), ([xy])\]</th>", tables[0])
    assert rows == [(str(i), c) for i in free for c in "xy"]
    assert "16 rows (8 free nodes x 2)" in text and "ellipse for" in text
    assert len(_images(outs)) == 1  # the posterior clouds


def test_notebook_on_a_two_point_sweep(tmp_path, monkeypatch):
    out = run_two_point_sweep(tmp_path)
    outs, text = _execute(tmp_path, monkeypatch, RUN=str(out), METRIC="coverage_step", MAKE_DEMO=False)
    html = _html(outs)
    assert len(html) == 1 and html[0].count("n_nodes-5_s3_") == 1 and html[0].count("n_nodes-6_s3_") == 1
    assert len(_images(outs)) == 1  # coverage_step against world.n_nodes
    assert any(t.startswith("Run(exploration") for t in _plain(outs))  # point 0, loaded from its folder


@pytest.mark.slow
@pytest.mark.parametrize("driver", ["topology", "ordering"])
def test_notebook_on_a_topology_run(tmp_path, monkeypatch, driver):
    from experiments import ordering, topology

    out = tmp_path / driver
    args = {
        "topology": ["configs/topology/quick.yaml", *TOPOLOGY_TINY],
        "ordering": ["configs/ordering/quick.yaml"],
    }[driver]
    main = {"topology": topology.main, "ordering": ordering.main}[driver]
    assert main([*args, "--trials", "1", "--out", str(out), "--quiet", "--no-plots"]) == 0
    outs, text = _execute(tmp_path, monkeypatch, RUN=str(out), MAKE_DEMO=False)
    assert len(_images(outs)) == 1  # the inferred graph over the truth
    assert "'n_agents': 2" in text


@pytest.mark.slow
def test_notebook_on_a_robot_run(tmp_path, monkeypatch):
    from experiments import robot

    cfg = tmp_path / "r.yaml"
    cfg.write_text(yaml.safe_dump(ROBOT_TINY))
    out = tmp_path / "robot"
    assert robot.main([str(cfg), "--out", str(out), "--quiet", "--no-plots"]) == 0
    outs, text = _execute(tmp_path, monkeypatch, RUN=str(out), MAKE_DEMO=False)
    tables = [t for t in _html(outs) if "r_hat" in t]
    assert len(tables) == 1 and len(re.findall(r"<th>sensor\[", tables[0])) == 2 * 3
    assert "6 rows (3 free nodes x 2)" in text and len(_images(outs)) == 1


@pytest.mark.slow
def test_notebook_makes_its_demo_run_when_missing(tmp_path, monkeypatch):
    run = tmp_path / "demo"
    outs, text = _execute(tmp_path, monkeypatch, RUN=str(run))
    assert (run / "posterior.nc").is_file() and "16 rows (8 free nodes x 2)" in text
    assert len(_images(outs)) == 1
