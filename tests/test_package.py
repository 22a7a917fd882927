"""``import sensorcal_jax as sc``: subpackages load lazily; the package docstring's example runs."""

import subprocess
import sys

import pytest

import sensorcal_jax as sc


def _run(code: str, *flags: str) -> str:
    return subprocess.run([sys.executable, *flags, "-c", code], check=True, capture_output=True, text=True).stdout


def test_import_alone_loads_no_jax():
    out = _run("import sys, sensorcal_jax as sc; print('jax' in sys.modules)")
    assert out.strip() == "False"


def test_acquisition_through_the_package_stays_jax_free():
    out = _run(
        "import sys, sensorcal_jax as sc; _ = sc.acquisition; import sensorcal_jax.acquisition.server; "
        "print('jax' in sys.modules)"
    )
    assert out.strip() == "False"


@pytest.mark.parametrize(
    "name",
    ["sim", "localization", "topology", "exploration", "io", "mcmc", "models", "acquisition"],
)
def test_every_subpackage_is_an_attribute(name):
    mod = getattr(sc, name)
    assert mod.__name__ == f"sensorcal_jax.{name}"
    assert name in dir(sc)


@pytest.mark.parametrize("name", ["metrics", "plots"])
def test_ch6_short_names_are_its_modules(name):
    """``sc.metrics`` / ``sc.plots``: Ch.6's scores and figures in their room, reached by the old short name
    without a warning (in a fresh process: importing the deprecated ``sensorcal_jax.metrics`` module, as the
    shim tests do, binds that name on the package instead, and it forwards to the same objects)."""
    out = _run(f"import sensorcal_jax as sc; print(sc.{name}.__name__, {name!r} in dir(sc))", "-W", "error")
    assert out.split() == [f"sensorcal_jax.localization.range.{name}", "True"]


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = sc.nope


def test_docstring_example_runs(tmp_path):
    from sensorcal_jax.localization import PSLPSettings

    data = sc.sim.simulate_range_network(seed=0, n_sensors=8, n_beacons=4)
    # the settings of tests/test_load_run.py's PSLP_TINY driver run: the programs compiled once serve both
    # (about 14 s of CPU to compile, 0.3 s to run)
    quick = PSLPSettings(
        algorithm="standard",
        n_particles=4,
        sweeps_per_stage=20,
        tune_windows=2,
        tune_window_sweeps=5,
        final_sweeps=20,
        n_draws=8,
        thin=1,
        p_rotate=0,
        p_reflect=0,
        p_trilat=0,
        final_moves="random_walk",
    )
    post = sc.localization.localize(data, settings=quick, seed=0, progress=False)
    assert post.summary()["n_nodes"] == 12
    post.to_netcdf(tmp_path / "posterior.nc")
    import xarray as xr

    with xr.open_dataset(tmp_path / "posterior.nc", group="posterior") as ds:
        assert ds["position"].shape == (4, 8, 12, 2)  # chain (particle), draw, node, coord
