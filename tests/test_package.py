"""``import sensorcal_jax as sc``: subpackages load lazily; the package docstring's example runs."""

import subprocess
import sys

import pytest

import sensorcal_jax as sc


def _run(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout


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
    ["sim", "localization", "topology", "exploration", "io", "mcmc", "models", "metrics", "plots", "acquisition"],
)
def test_every_subpackage_is_an_attribute(name):
    mod = getattr(sc, name)
    assert mod.__name__ == f"sensorcal_jax.{name}"
    assert name in dir(sc)


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = sc.nope


def test_docstring_example_runs(tmp_path):
    from sensorcal_jax.localization import PSLPSettings

    data = sc.sim.simulate_range_network(seed=0, n_sensors=8, n_beacons=4)
    quick = PSLPSettings(
        n_particles=4, sweeps_per_stage=20, final_sweeps=20, n_draws=2, thin=1, tune_windows=1, tune_window_sweeps=5
    )
    post = sc.localization.localize(data, settings=quick, seed=0, progress=False)
    assert post.summary()["n_nodes"] == 12
    post.to_netcdf(tmp_path / "posterior.nc")
    import xarray as xr

    with xr.open_dataset(tmp_path / "posterior.nc", group="posterior") as ds:
        assert ds["position"].shape == (4, 2, 12, 2)  # chain (particle), draw, node, coord
