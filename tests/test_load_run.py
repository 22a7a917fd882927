"""sensorcal_jax.load_run on folders the real drivers wrote (tiny configs), a 2-point sweep, and bad folders."""

import json
import math
import os
import shutil

import numpy as np
import pytest
import xarray as xr
import yaml

import sensorcal_jax as sc
from sensorcal_jax.runs import PosteriorCloud, Run, RunError, Sweep, ellipse_axes

# configs/pslp/quick.yaml shrunk to one 8-sensor network, 4 particles, the one-stage algorithm with random-walk
# moves only, no exact-sampler reference: fewer programs to compile (about 13 s of CPU with an empty JAX cache
# instead of 20); tests/test_notebook.py runs the same
PSLP_TINY = [
    "--trials",
    "1",
    "--set",
    "data.n_sensors=8",
    "--set",
    "algorithm.name=standard",
    "--set",
    "algorithm.n_particles=4",
    "--set",
    "algorithm.sweeps_per_stage=20",
    "--set",
    "algorithm.tune_windows=2",
    "--set",
    "algorithm.tune_window_sweeps=5",
    "--set",
    "algorithm.final_sweeps=20",
    "--set",
    "algorithm.n_draws=8",
    "--set",
    "algorithm.thin=1",
    "--set",
    "algorithm.p_rotate=0",
    "--set",
    "algorithm.p_reflect=0",
    "--set",
    "algorithm.p_trilat=0",
    "--set",
    "algorithm.final_moves=random_walk",
    "--set",
    "output.ideal=false",
    "--quiet",
]
EXPLORATION_SINGLE = {
    "name": "tiny",
    "seed": 1,
    "trials": 1,
    "experiment": "single",
    "world": {"n_nodes": 6, "edge_ratio": 1.4},
    "search": {"method": "beam", "n": 20},
}
# configs/topology/quick.yaml shrunk to 400 observations, 4 samples an E-step, 2 EM iterations; tests/test_notebook.py
# runs the same
TOPOLOGY_TINY = ["--set", "data.n_observations=400", "--set", "inference.K=4", "--set", "inference.max_iter=2"]
# a tiny robot log, no baselines but a 50-particle RBPF (the driver runs one by default); tests/test_robot_driver.py
# adds the EKF and MAP baselines
ROBOT_TINY = {
    "data": {"simulate": {"n_sensors": 3, "n_steps": 6, "noise": "moderate", "kind": "relative_pose"}},
    "algorithm": {
        "tune_windows": 2,
        "window_sweeps": 2,
        "burn_in": 2,
        "chunk_draws": 20,
        "max_draws": 40,
        "map_steps": 200,
    },
    "baselines": {"ekf": False, "rbpf": {"particles": [50]}, "map": False, "gtsam": False},
}


def _yaml(path, cfg):
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


@pytest.fixture(scope="module")
def pslp_dir(tmp_path_factory):
    from experiments import pslp

    out = tmp_path_factory.mktemp("pslp") / "run"
    assert pslp.main(["configs/pslp/quick.yaml", *PSLP_TINY, "--no-plots", "--out", str(out)]) == 0
    return out


def run_two_point_sweep(d):
    """EXPLORATION_SINGLE swept over two world sizes (one seed) into ``d``/sweep (tests/test_notebook.py too)."""
    from experiments import exploration

    out = d / "sweep"
    cfg = _yaml(d / "c.yaml", EXPLORATION_SINGLE)
    assert (
        exploration.main(
            [
                cfg,
                "--out",
                str(out),
                "--quiet",
                "--no-plots",
                "--set",
                "sweep.grid.world.n_nodes=[5, 6]",
                "--set",
                "sweep.seeds=[3]",
            ]
        )
        == 0
    )
    return out


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    return run_two_point_sweep(tmp_path_factory.mktemp("sweep"))


def test_pslp_run_loads_config_summary_posterior_and_a_view(pslp_dir):
    run = sc.load_run(pslp_dir)
    assert isinstance(run, Run) and run.kind == "pslp" and run.point is None
    assert run.config == yaml.safe_load((pslp_dir / "config.resolved.yaml").read_text())
    assert run.summary == json.loads((pslp_dir / "summary.json").read_text())
    assert run.figures == []  # --no-plots
    post = run.result
    assert isinstance(post, PosteriorCloud) and post.summary() is run.summary
    with (
        xr.open_dataset(pslp_dir / "posterior.nc", group="posterior") as p,
        xr.open_dataset(pslp_dir / "posterior.nc", group="constant_data") as c,
    ):
        x = p["position"].values.astype(float)
        fixed, truth = c["fixed"].values, c["truth"].values
    assert x.shape == (4, 8, 12, 2) and post.samples.shape == x.shape
    np.testing.assert_array_equal(post.fixed, fixed)
    assert post.free == [i for i in range(12) if not fixed[i]] and len(post.free) == 8
    flat = x.reshape(-1, 12, 2)
    np.testing.assert_allclose(post.mean, flat.mean(0), rtol=1e-12)
    for i in post.free[:3]:
        np.testing.assert_allclose(post.cov[i], np.cov(flat[:, i].T), rtol=1e-10)
    np.testing.assert_array_equal(post.truth, truth)
    # the summary's own numbers come back: its posterior mean is the one the view computes from the draws
    np.testing.assert_allclose(post.mean, np.array(run.summary["posterior_mean"]), rtol=1e-6)
    inside = post.inside(0.9)
    d = truth[~fixed] - flat.mean(0)[~fixed]
    m2 = [d[k] @ np.linalg.solve(np.cov(flat[:, i].T), d[k]) for k, i in enumerate(post.free)]
    np.testing.assert_array_equal(inside, np.array(m2) <= -2 * math.log(0.1))


def test_pslp_az_summary_has_one_row_per_free_coordinate(pslp_dir):
    post = sc.load_run(pslp_dir).result
    table = post.az_summary()
    assert list(table.index) == [f"position[{i}, {c}]" for i in post.free for c in "xy"]
    assert {"r_hat", "ess_bulk", "ess_tail"} <= set(table.columns)
    assert np.all(np.isfinite(table["r_hat"]))  # beacons (constant, undefined R-hat) are left out


def test_pslp_plot_draws_an_ellipse_per_free_node(pslp_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    run = sc.load_run(pslp_dir)
    ax = run.plot(level=0.5)
    ells = [p for p in ax.patches if isinstance(p, Ellipse)]
    assert len(ells) == 8
    np.testing.assert_allclose(sorted(e.center[0] for e in ells), sorted(run.result.mean[run.result.free, 0]))
    assert len(run.plot(level=None).patches) == 0
    plt.close("all")


def test_ellipse_axes_against_the_gaussian_it_describes():
    rng = np.random.default_rng(4)
    A = rng.standard_normal((2, 2))
    cov = A @ A.T + 0.1 * np.eye(2)
    level = 0.8
    w, h, ang = ellipse_axes(cov, level)
    # points on the ellipse (matplotlib's parametrisation) lie at squared Mahalanobis distance -2 ln(1 - level)
    t = np.linspace(0, 2 * np.pi, 50)
    a = np.radians(ang)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    pts = (R @ np.stack([w / 2 * np.cos(t), h / 2 * np.sin(t)])).T
    m2 = np.einsum("nc,cd,nd->n", pts, np.linalg.inv(cov), pts)
    np.testing.assert_allclose(m2, -2 * np.log(1 - level), rtol=1e-10)
    # and hold `level` of the Gaussian's draws: 20000 draws, binomial sd 0.0028, 4 sd allowed
    z = rng.multivariate_normal([0, 0], cov, size=20000)
    inside = np.einsum("nc,cd,nd->n", z, np.linalg.inv(cov), z) <= -2 * np.log(1 - level)
    assert abs(inside.mean() - level) < 4 * math.sqrt(level * (1 - level) / 20000)


def test_topology_run_loads_the_result_and_the_true_graph(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from experiments import topology
    from sensorcal_jax.topology import TopologyResult

    out = tmp_path / "topo"
    assert (
        topology.main(
            [
                "configs/topology/quick.yaml",
                *TOPOLOGY_TINY,
                "--trials",
                "1",
                "--out",
                str(out),
                "--quiet",
                "--no-plots",
            ]
        )
        == 0
    )
    run = sc.load_run(out)
    assert run.kind == "topology"
    ref = TopologyResult.load(out)
    np.testing.assert_array_equal(run.result.theta.A, ref.theta.A)
    assert run.result.labels == ref.labels
    rec = json.loads((out / "topology.json").read_text())
    assert run.record == rec
    adj = run.true_adjacency
    assert adj.shape == (6, 6) and int(adj.sum()) == len(rec["true_edges"])
    # the Hamming distance per edge topology.json reports, recomputed from the loaded graphs
    hpe = np.sum(adj != run.result.adjacency()) / adj.sum()
    assert hpe == pytest.approx(rec["hamming_per_edge"])
    fig = run.plot()
    assert len(fig.axes) == 2


def test_ordering_run_rebuilds_the_ordering_result(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from experiments import ordering

    out = tmp_path / "ord"
    assert (
        ordering.main(["configs/ordering/quick.yaml", "--trials", "1", "--out", str(out), "--quiet", "--no-plots"]) == 0
    )
    run = sc.load_run(out)
    assert run.kind == "ordering"
    res, rec = run.result, run.record
    assert [list(e) for e in res.edges] == rec["edges"] and res.n_agents == rec["n_agents"]
    assert res.hamming(run.true_adjacency) == rec["hamming"]
    assert res.record()["greedy_order"] == rec["greedy_order"]  # edge ids back to the same label pairs
    assert len(run.plot().axes) == 2


def test_exploration_run_and_a_two_point_sweep(tmp_path, sweep_dir):
    from experiments import exploration

    out = tmp_path / "expl"
    assert (
        exploration.main([_yaml(tmp_path / "c.yaml", EXPLORATION_SINGLE), "--out", str(out), "--quiet", "--no-plots"])
        == 0
    )
    run = sc.load_run(out)
    assert run.kind == "exploration" and run.result is None and run.idata is None
    assert run.record["summary"]["solved"] == run.summary["solved"]
    with pytest.raises(RunError, match="has no plot here"):
        run.plot()

    sw = sc.load_run(sweep_dir)
    assert isinstance(sw, Sweep) and len(sw) == 2 and sw.swept == ["world.n_nodes"]
    assert list(sw.table["world.n_nodes"]) == [5, 6] and list(sw.table["status"]) == ["ok", "ok"]
    assert "coverage_step" in sw.metrics and not any("time" in m for m in sw.metrics)
    p0 = sw.run(0)
    assert p0 is sw.run(sw.table["point"][0])  # loaded once
    assert p0.kind == "exploration" and p0.point["overrides"] == {"world.n_nodes": 5}
    assert p0.summary["world"]["n_nodes"] == 5 and p0.summary["coverage_step"] == sw.table["coverage_step"][0]
    assert [r.point["seed"] for r in sw.runs()] == [3, 3]
    with pytest.raises(IndexError):
        sw.run(2)
    with pytest.raises(RunError, match="no point 'nope'"):
        sw.run("nope")


def test_sweep_plot_is_the_table_mean_against_the_swept_key(sweep_dir):
    import matplotlib

    matplotlib.use("Agg")
    sw = sc.load_run(sweep_dir)
    ax = sw.plot("coverage_step")
    x, y = ax.lines[0].get_data()
    np.testing.assert_array_equal(x, [5, 6])
    np.testing.assert_array_equal(y, sw.table["coverage_step"].to_numpy(float))
    with pytest.raises(RunError, match="no column 'nope'"):
        sw.plot("nope")


@pytest.mark.slow
def test_pslp_sweep_points_load_their_posteriors_and_a_null_value_is_a_tick(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from experiments import pslp

    out = tmp_path / "sweep"
    assert (
        pslp.main(
            [
                "configs/pslp/quick.yaml",
                *PSLP_TINY,
                "--no-plots",
                "--out",
                str(out),
                "--set",
                "sweep.grid.data.sensing_range=[null, 60]",
                "--set",
                "sweep.seeds=[5]",
            ]
        )
        == 0
    )
    sw = sc.load_run(out)
    assert sw.swept == ["data.sensing_range"] and len(sw) == 2 and sw.table["data.sensing_range"].isna()[0]
    for i, run in enumerate(sw.runs()):
        assert run.kind == "pslp" and run.config["data"]["sensing_range"] == [None, 60][i]
        assert run.summary["mean_error"] == sw.table["mean_error"][i]
        np.testing.assert_allclose(run.result.mean, np.array(run.summary["posterior_mean"]), rtol=1e-6)
    ax = sw.plot("mean_error")
    x, y = ax.lines[0].get_data()
    np.testing.assert_array_equal(x, [0, 1])
    np.testing.assert_array_equal(np.asarray(y, float), sw.table["mean_error"].to_numpy(float))
    assert [t.get_text() for t in ax.get_xticklabels()] == ["null", "60.0"]


@pytest.mark.slow
def test_robot_run_loads_the_sensor_map(tmp_path):
    from experiments import robot

    out = tmp_path / "robot"
    assert robot.main([_yaml(tmp_path / "r.yaml", ROBOT_TINY), "--out", str(out), "--quiet", "--no-plots"]) == 0
    run = sc.load_run(out)
    post = run.result
    assert run.kind == "robot" and post.var == "sensor" and not post.fixed.any()
    np.testing.assert_allclose(post.mean, [run.summary["sensor_mean"][k] for k in post.labels], rtol=1e-5)
    assert len(post.az_summary()) == 2 * 3 and post.path.shape == (7, 2) and post.truth.shape == (3, 2)


# -- bad folders -------------------------------------------------------------------------------------------


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_not_a_run_folder_names_the_path(tmp_path):
    with pytest.raises(RunError, match="no such folder"):
        sc.load_run(tmp_path / "nope")
    (tmp_path / "f.txt").write_text("x")
    with pytest.raises(RunError, match="is a file"):
        sc.load_run(tmp_path / "f.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunError, match=r"empty: not a run folder \(none of config.resolved.yaml, summary.json"):
        sc.load_run(tmp_path / "empty")


def test_missing_and_corrupt_files_are_named(tmp_path, pslp_dir):
    d = _copy(pslp_dir, tmp_path / "a")
    os.remove(d / "posterior.nc")
    with pytest.raises(RunError, match=r"a: posterior.nc missing: a pslp run folder \(experiments.pslp\) holds"):
        sc.load_run(d)
    d = _copy(pslp_dir, tmp_path / "b")
    os.remove(d / "summary.json")
    with pytest.raises(RunError, match="summary.json missing.*writes its summary last"):
        sc.load_run(d)
    d = _copy(pslp_dir, tmp_path / "c")
    (d / "summary.json").write_text('{"mean_error": 1.0,\n "rmse": }')
    with pytest.raises(RunError, match=r"c/summary.json: not valid JSON \(line 2, column"):
        sc.load_run(d)
    d = _copy(pslp_dir, tmp_path / "d")
    data = (d / "posterior.nc").read_bytes()
    (d / "posterior.nc").write_bytes(data[: len(data) // 3])
    with pytest.raises(RunError, match="d/posterior.nc: cannot be read as ArviZ netCDF"):
        sc.load_run(d)
    d = _copy(pslp_dir, tmp_path / "e")
    (d / "config.resolved.yaml").write_text("name: [quick\nseed: 1\n")
    with pytest.raises(RunError, match="e/config.resolved.yaml: not valid YAML"):
        sc.load_run(d)
    d = _copy(pslp_dir, tmp_path / "f")  # another driver's posterior under a pslp config
    xr.Dataset({"sensor": (("chain", "draw"), np.zeros((2, 3)))}).to_netcdf(
        d / "posterior.nc", group="posterior", engine="h5netcdf"
    )
    with pytest.raises(RunError, match="f/posterior.nc: no posterior.position"):
        sc.load_run(d)


def test_failed_sweep_point_and_a_bad_table(tmp_path, sweep_dir):
    d = _copy(sweep_dir, tmp_path / "s")
    pid = sc.load_run(d).table["point"][1]
    rec = json.loads((d / pid / "point.json").read_text())
    rec.update(status="failed", error="ValueError: the world has no edges")
    (d / pid / "point.json").write_text(json.dumps(rec))
    with pytest.raises(RunError, match="this sweep point failed, nothing to load: ValueError: the world has no"):
        sc.load_run(d).run(1)
    (d / "points.csv").write_text("a,b\n1,2\n")
    with pytest.raises(RunError, match="points.csv: not a sweep's points table"):
        sc.load_run(d)
