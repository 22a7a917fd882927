"""The figures of an RSS localization (localization.range.rss_plots) on a small simulated network: the map's
marks, labels and legend, the distance plot's log axis and bands, the PNG files, and a problem without truth."""

import dataclasses

import matplotlib

matplotlib.use("Agg")

import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.patches import Ellipse

from sensorcal_jax.io.rss import RSSProblem
from sensorcal_jax.localization.range import rss_plots
from sensorcal_jax.localization.range.rss_localize import RSSSettings, localize_rss
from sensorcal_jax.localization.range.rss_sampler import RSSSamplerSettings
from sensorcal_jax.sim.rss_network import simulate_rss_network

SHORT = RSSSamplerSettings(n_chains=4, tune_windows=3, tune_window_sweeps=10, burn_in=20, chunk_draws=50, max_draws=50)


@pytest.fixture(scope="module")
def post():
    problem = simulate_rss_network(seed=0, n_nodes=12, area=(10.0, 10.0))
    return localize_rss(problem, RSSSettings(variant="shared+gaussian", map_jitter=0, sampler=SHORT), seed=0)


@pytest.fixture(scope="module")
def post_no_truth(post):
    p = post.problem
    blind = RSSProblem.from_arrays(
        p.names, p.tx, p.rx, p.rss_db, p.anchors, p.anchor_positions, truth=None, area=p.area
    )
    return dataclasses.replace(post, problem=blind, oracle=None)


def _legend(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_map_marks_labels_and_legend(post):
    fig, ax = plt.subplots()
    try:
        assert rss_plots.plot_rss_map(post, ax) is ax
        assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
        assert ax.get_aspect() == 1.0
        texts = _legend(ax)
        for want in ("posterior mean", "90% ellipse", "truth", "ML peer", "anchor"):
            assert want in texts, texts
        ellipses = [p for p in ax.patches if isinstance(p, Ellipse)]
        n_unknown = len(post.problem.unknown)
        assert len(ellipses) == n_unknown == 8
        # each ellipse centred on its node's posterior mean, its area the chi-square 90% one of the covariance
        mean, cov = post.mean(), post.cov()
        for e, i in zip(ellipses, post.problem.unknown):
            np.testing.assert_allclose(e.center, mean[i], rtol=1e-12)
            area = np.pi * e.width * e.height / 4
            np.testing.assert_allclose(area, np.pi * 4.605170186 * np.sqrt(np.linalg.det(cov[i])), rtol=1e-6)
        title = ax.get_title()
        assert "shared+gaussian" in title and "RMSE" in title and "coverage_90" in title
        assert f"{post.rmse(post.mean()):.2f}" in title
        # the legend sits right of the axes, over no data
        fig.canvas.draw()
        assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1
    finally:
        plt.close(fig)


def test_distance_plot_log_axis_and_bands(post):
    fig, ax = plt.subplots()
    try:
        assert rss_plots.plot_rss_distance(post, ax) is ax
        assert ax.get_xscale() == "log"
        assert ax.get_xlabel().startswith("distance (m)") and "true" in ax.get_xlabel()
        assert ax.get_ylabel() == "received power (dB)"
        texts = _legend(ax)
        for want in ("posterior median", "90% band of the mean", "90% predictive band"):
            assert want in texts, texts
        assert any(t.startswith("readings") for t in texts)
        offsets = ax.collections[-1].get_offsets()
        assert len(offsets) == post.problem.n_readings
    finally:
        plt.close(fig)


def test_the_bands_nest_and_the_predictive_band_is_about_90_percent(post):
    grid = np.geomspace(1.0, 15.0, 20)
    b = rss_plots.channel_bands(post, grid)
    assert np.all(b["pred_lo"] < b["mean_lo"]) and np.all(b["mean_lo"] <= b["median"])
    assert np.all(b["median"] <= b["mean_hi"]) and np.all(b["mean_hi"] < b["pred_hi"])
    sigma = float(np.median(post.channel_draws()["sigma"]))
    assert np.all(np.abs((b["pred_hi"] - b["pred_lo"]) / (2 * 1.645 * sigma) - 1) < 0.3)
    d, _ = rss_plots._distances(post)
    lo, hi = (np.interp(np.log(d), np.log(grid), b[k]) for k in ("pred_lo", "pred_hi"))
    inside = np.mean((post.problem.rss_db >= lo) & (post.problem.rss_db <= hi))
    assert 0.75 < inside <= 1.0


def test_save_writes_two_pngs_and_leaves_no_figure_open(post, tmp_path):
    before = plt.get_fignums()
    paths = rss_plots.save_rss_figures(post, tmp_path / "figs")
    assert [p.rsplit("/", 1)[-1] for p in paths] == ["rss_map.png", "rss_distance.png"]
    for p in paths:
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
        img = matplotlib.image.imread(p)
        assert img.ndim == 3 and img.shape[2] in (3, 4) and 300 < img.shape[0] < 2000 and 300 < img.shape[1] < 2000
        assert img[..., :3].std() > 0.01  # not blank
    assert plt.get_fignums() == before


def test_a_problem_without_truth_plots_without_truth_marks(post_no_truth, tmp_path):
    fig, (a1, a2) = plt.subplots(1, 2)
    try:
        rss_plots.plot_rss_map(post_no_truth, a1)
        texts = _legend(a1)
        assert not any("truth" in t for t in texts), texts
        assert "anchor" in texts and "90% ellipse" in texts
        assert "RMSE" not in a1.get_title()
        assert len([p for p in a1.patches if isinstance(p, Ellipse)]) == len(post_no_truth.problem.unknown)
        rss_plots.plot_rss_distance(post_no_truth, a2)
        assert "posterior-mean" in a2.get_xlabel() and a2.get_xscale() == "log"
    finally:
        plt.close(fig)
    assert len(rss_plots.save_rss_figures(post_no_truth, tmp_path)) == 2


def test_both_figures_name_every_mark_off_the_data(post, post_no_truth):
    """The checks every figure of the project passes (tests/test_figures.py), on the RSS posterior."""
    from figure_checks import check_figure

    for p, truth in ((post, True), (post_no_truth, False)):
        for plot in (rss_plots.plot_rss_map, rss_plots.plot_rss_distance):
            fig, ax = plt.subplots()
            try:
                plot(p, ax)
                check_figure(fig, truth=truth if plot is rss_plots.plot_rss_map else None)
            finally:
                plt.close(fig)
