"""Every figure type the project draws, rendered (Agg) on tiny simulated data and checked by
``figure_checks.check_figure``: axis labels with units, every mark in a legend, legends off the data, the truth
named as truth, no jargon in titles (issue 29, point 5).

The result objects are the library's own classes.  The samplers are not run here (their JIT compilation alone
would take minutes): the range and robot posteriors hold draws scattered around a simulated truth (the robot's
around a real EKF run), the topology result is one real, short MCEM run, the ordering and mapping results are
real runs; the drivers' figures get summaries in the drivers' own formats (the ordering driver's from a real
run).  The RSS figures, whose posterior needs its sampler, are checked in tests/test_rss_plots.py.
"""

from __future__ import annotations

import json

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
import yaml
from figure_checks import check_figure, legend_texts

from sensorcal_jax.exploration import infer_map, random_world, wilson_interval
from sensorcal_jax.exploration.figures import (
    plot_cover_time,
    plot_doubling,
    plot_dst_vs_beam,
    plot_model_sizes,
    plot_sweep,
)
from sensorcal_jax.localization.range import plots
from sensorcal_jax.localization.range.posterior import RangePosterior
from sensorcal_jax.localization.range.settings import PSLPSettings
from sensorcal_jax.models.measurement import MeasurementModel
from sensorcal_jax.posterior_cloud import PosteriorCloud
from sensorcal_jax.runs import load_run
from sensorcal_jax.sim.planar_graphs import random_planar_graph
from sensorcal_jax.sim.range_network import simulate_range_network
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _range_posterior(seed, spread=(30.0, 12.0, 5.0, 2.0)):
    """A RangePosterior of a simulated 10-node network whose draws scatter around the truth, tighter at each
    stage (the iterative algorithm's stages: 4 particles, 6 draws)."""
    prob = simulate_range_network(seed=seed, n_sensors=7, n_beacons=3)
    truth = np.asarray(prob["positions"], float)
    fixed = np.zeros(len(truth), bool)
    fixed[prob["anchors"]] = True
    rng = np.random.default_rng(seed)

    def cloud(sd, shape):
        x = truth + sd * rng.standard_normal((*shape, *truth.shape))
        x[..., fixed, :] = truth[fixed]
        return x

    hist = [{"proposals": 100 * k, "positions": cloud(sd, (4,)), "n_active": 3 + 2 * k} for k, sd in enumerate(spread)]
    return RangePosterior(
        samples=cloud(spread[-1], (4, 6)),
        problem=prob,
        truth=truth,
        fixed=fixed,
        model=MeasurementModel(),
        settings=PSLPSettings(n_particles=4, sensors_per_iteration=2, n_draws=6),
        n_proposals=400,
        runtime_s=0.0,
        stage_history=hist,
    )


def test_range_posterior_figures():
    post, other = _range_posterior(1), _range_posterior(2)
    ax = plots.plot_range_posterior(post)
    texts = check_figure(ax.figure, truth=True)
    assert {"posterior draws (one colour per sensor)", "beacon (known position)"} <= set(texts)
    fig = plots.plot_fig6_1_stages(post)
    assert len(fig.axes) == 4 and not fig.axes[3].get_legend() and len(fig.legends) == 1
    check_figure(fig, truth=True)
    assert "ranges of 3 of 10 nodes used" in fig.axes[0].get_title()
    check_figure(plots.plot_fig6_3([post, other]))
    curves = {
        "iterative": ([100, 200, 400], [9.0, 4.0, 2.5], [1.0, 0.8, 0.5]),
        "standard": ([100, 400], [12, 6], [2, 1]),
    }
    texts = check_figure(plots.plot_error_curves(curves))
    assert texts == ["iterative (mean +- 1 sd)", "standard (mean +- 1 sd)"]
    cloud = PosteriorCloud(
        post.samples, [str(i) for i in range(10)], post.fixed, post.truth, var="position", dim="node", title="run"
    )
    texts = check_figure(cloud.plot(level=0.9).figure, truth=True)
    assert "90% credible ellipse" in texts
    check_figure(cloud.plot(show_truth=False).figure, truth=False)


def test_robot_figures():
    from experiments import robot, robot_hybrid, robot_mixing
    from sensorcal_jax.localization.robot.ekf import ekf_localize
    from sensorcal_jax.localization.robot.posterior import RobotPosterior
    from sensorcal_jax.localization.robot.sampler import RobotSettings
    from sensorcal_jax.sim import simulate_robot

    log = simulate_robot(n_sensors=3, n_steps=6, noise="moderate", kind="relative_pose", seed=0)
    ekf = ekf_localize(log)
    rng = np.random.default_rng(0)
    C, D = 2, 40
    sensors = np.stack(
        [rng.multivariate_normal(m, c, size=(D, C)) for m, c in zip(ekf.sensor_mean, ekf.sensor_cov)], axis=2
    )
    poses = ekf.pose_mean[None, :, :, None] + 0.05 * rng.standard_normal((D, *ekf.pose_mean.shape, C))
    st = RobotSettings()
    post = RobotPosterior.from_draws(
        log=log,
        noise=log.noise,
        settings=st,
        draws={"sensor": np.moveaxis(sensors, 1, -1), "poses": poses, "logdensity": np.zeros((D, C))},
        **dict(map_result=None, psrf_trace=[1.6, 1.15], converged=True, n_proposals=1000, runtime_s=0.0, seed=0),
        **dict(scales=None, acceptance=None),
    )
    fig = robot.figure_posterior(post, {"ekf": {"result": ekf}})
    texts = check_figure(fig, truth=True)
    assert {"EKF 3-sigma ellipse", "truth (sensor position)", "truth (robot path)"} <= set(texts)
    assert len([p for p in fig.axes[0].patches]) == 3  # one ellipse per sensor, one legend entry
    check_figure(robot.figure_psrf(post))
    rel = {"MCMC": rng.normal(-2, 1, 200), "EKF": rng.normal(-8, 3, 200)}
    check_figure(robot.figure_relative_loglik(rel), truth=True)
    variants = ["blocked_rb", "single"]
    traces = {v: {"proposals": [100, 1000, 10000], "psrf": [3.0, 1.5, 1.05 + 0.05 * i]} for i, v in enumerate(variants)}
    summary = {
        "trials": [{"variants": {}}],
        "full_traces": traces,
        "variants": {v: {"median": 2000.0 * (i + 1)} for i, v in enumerate(variants)},
        "threshold": 1.1,
        "n_trials": 3,
    }
    cfg = {"output": {"trace_trial": 0}, "variants": variants, "algorithm": {"stop": "psrf"}}
    check_figure(robot_mixing.figure_mixing(summary, cfg))
    steps = np.arange(0, 31, 5)
    err = {"ekf": 0.1 + 0.01 * steps, "corrected": 0.1 + 0.004 * steps}
    m = {"step": steps, **err, **{f"{k}_sem": 0.1 * v for k, v in err.items()}}
    check_figure(robot_hybrid.figure_hybrid({"mean_error_by_step": m, "every_k": 10, "n_trials": 4}))


@pytest.fixture(scope="module")
def traffic():
    # the shape of tests/test_load_run.py's TOPOLOGY_TINY run (6 sensors, 2 agents, 400 observations; K = 4
    # below): the MCEM programs compiled once serve both (about 17 s of CPU to compile, 0.1 s to run)
    rng = np.random.default_rng(0)
    pos, und = random_planar_graph(6, edge_ratio=1.5, rng=rng)
    g = graph_from_undirected(pos * 100.0, und)
    return g, simulate_traffic(g, 2, 400, rng=rng), pos * 100.0


def test_topology_figures(traffic):
    from sensorcal_jax.topology.em import infer_topology
    from sensorcal_jax.topology.level2 import level_two

    g, tr, pos = traffic
    res = infer_topology(tr, n_agents=2, ln_ssl=-10.0, K=4, seed=0, max_iter=2, positions=pos)
    fig = res.plot(true_graph=g)
    texts = check_figure(fig, exempt={0: "graph"}, truth=True)
    assert {"sensor", "burn-in sweep (discarded)", "kept sample (K = 4)"} <= set(texts)
    assert not any("truth" in t for t in legend_texts(res.plot()))
    check_figure(res.plot_delays())
    l2 = level_two(tr, [2], [-10.0, -4.0], K=4, seed=0, max_iter=2)
    check_figure(l2.plot(), exempt={1: "colorbar"})


def test_ordering_figures(traffic, tmp_path):
    from experiments import ordering
    from experiments._ordering_plot import plot_sweep as ordering_sweep
    from sensorcal_jax.topology.ordering.infer import order_topology

    g, tr, _ = traffic
    r = order_topology(tr, None, method="exact", full_curve=True, n_max=3)
    texts = check_figure(r.plot(true_graph=g), exempt={0: "graph"}, truth=True)
    assert "inferred edge, in the truth" in texts or "inferred edge, not in the truth" in texts
    check_figure(r.plot(), exempt={0: "graph"}, truth=False)
    out = tmp_path / "ord"
    argv = ["configs/ordering/quick.yaml", "--out", str(out), "--quiet", "--no-plots"]
    assert ordering.main([*argv, "--set", "inference.methods=[greedy, exact]"]) == 0
    cfg = yaml.safe_load((out / "config.resolved.yaml").read_text())
    summary = json.loads((out / "summary.json").read_text())
    check_figure(ordering_sweep(cfg, summary, tmp_path / "sweep.png"))
    assert (tmp_path / "sweep.png").stat().st_size > 1000


def test_topology_scripts_figures(tmp_path):
    from experiments import plot_topology

    runs = []
    for k, name in enumerate(("12 nodes", "20 nodes")):
        rows = [
            {"hamming_per_edge": 0.01 * ((i + k) % 4), "baselines": {"ellis": {"hamming_per_edge": 0.05 + 0.01 * i}}}
            for i in range(8)
        ]
        d = tmp_path / f"run{k}"
        d.mkdir()
        (d / "summary.json").write_text(json.dumps({"config_name": name, "per_trial": rows}))
        runs.append(str(d))
    check_figure(plot_topology.fig3_8(runs, tmp_path / "a.png"))
    texts = check_figure(plot_topology.fig3_14(runs, tmp_path / "b.png"))
    assert texts == ["Ellis et al. baseline", "MCEM (ours)"]


def test_exploration_figures(tmp_path):
    res = infer_map(random_world(8, 1.4, seed=1), strategy="bfet", n=20, seed=0)
    axes = res.plot(tmp_path / "top.png", top=3)
    fig = axes[0].figure
    texts = check_figure(fig, truth=True)
    assert "truth: world edge" in texts and "model vertex" in texts
    assert "dotted red" not in fig._suptitle.get_text()
    rows, doubling, cover = [], [], []
    for pi, n_nodes in enumerate((10, 20)):
        for lab, k0 in (("BFT", 12), ("LBE", 18)):
            for x, k in ((1.2, k0), (1.6, k0 - 6)):
                f = k / 20
                rows.append(
                    dict(
                        panel=pi,
                        n_nodes=n_nodes,
                        strategy=lab,
                        x=x,
                        edge_ratio=x,
                        fraction=f,
                        ci95=wilson_interval(k, 20),
                    )
                )
    check_figure(plot_sweep(rows, tmp_path / "s.png", x="edge_ratio", n=100, trials=20))
    dst = [
        dict(edge_ratio=x, dst_solved=s, beam_solved=s + 1, trials=10, dst_memory_mean=m, dst_memory_median=m - 1)
        for x, s, m in ((1.2, 8, 30.0), (1.6, 5, 90.0))
    ]
    check_figure(plot_dst_vs_beam(dst, tmp_path / "d.png"))
    for x, e in ((1.2, 2e3), (1.6, 9e3)):
        doubling.append({"edge_ratio": x, "BFT": {"mean_effort_common": e}, "LBE": {"mean_effort_common": e / 3}})
    check_figure(plot_doubling(doubling, ["BFT", "LBE"], tmp_path / "e.png"))
    recs = [{"sizes": [3, 4, 4, 5, 6, 6, 6], "node_coverage": 9}, None, {"sizes": [5, 6, 7], "node_coverage": 10}]
    check_figure(plot_model_sizes(recs, ["BFT", "BFET", "LBE"], 10, tmp_path / "m.png"))
    for lab in ("BFT", "LBE"):
        cover += [{"strategy": lab, "n_nodes": n, "mean": 3.0 * n} for n in (10, 20, 40)]
    check_figure(plot_cover_time(cover, tmp_path / "c.png"))


def test_sweep_table_and_bench_figures(tmp_path):
    from experiments import bench_scale

    rows = ["point,data.n_agents,seed,mean_error,status"]
    rows += [
        f"{i},{n},{s},{1.0 / n + 0.1 * s},ok" for i, (n, s) in enumerate((n, s) for n in (2, 3, 4) for s in (0, 1))
    ]
    (tmp_path / "points.csv").write_text("\n".join(rows) + "\n")
    ax = load_run(tmp_path).plot("mean_error")
    assert check_figure(ax.figure) == ["mean_error, +- 1 sd"]
    results = [
        {"n_nodes": n, "particles": 8, "sweep_s": {"sequential": 1e-4 * n, "coloured": 3e-5 * n}} for n in (200, 800)
    ]
    check_figure(bench_scale.figure(results))


@pytest.mark.filterwarnings("ignore:No artists with labels")
def test_the_checks_refuse_a_covering_legend_an_unnamed_mark_and_a_unitless_label():
    def fig_with(legend_loc="upper left", label="points", xlabel="x (m)"):
        fig, ax = plt.subplots()
        ax.scatter([0.05, 0.5], [0.95, 0.5], label=label)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("y (m)")
        ax.legend(loc=legend_loc)
        return fig

    check_figure(fig_with("lower right"))
    with pytest.raises(AssertionError, match="covers 1 data points"):
        check_figure(fig_with("upper left"))
    with pytest.raises(AssertionError, match="has no label"):
        check_figure(fig_with("lower right", label="_nolegend_"))
    with pytest.raises(AssertionError, match="no unit"):
        check_figure(fig_with("lower right", xlabel="x"))
    with pytest.raises(AssertionError, match="truth drawn: True"):
        check_figure(fig_with("lower right"), truth=True)
