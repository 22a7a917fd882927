"""Test-session setup: JAX's persistent compile cache (the drivers' one, ``sensorcal_jax.runs.config``).

Many tests build the same computation through fresh closures (a new ``jax.jit`` per call), which JAX's
in-memory cache cannot share but the persistent cache, keyed by the compiled program, does: on a machine
with an empty cache the first test that compiles a program fills it for the rest of the session.
``SENSORCAL_NO_JAX_CACHE=1`` disables it, ``SENSORCAL_JAX_CACHE=DIR`` moves it.

Each pytest-xdist worker gets a cache folder of its own (``.../jax/gw0``, ...): two workers compiling the
same program at once wrote and read one cache entry concurrently, and the CI run on a cold cache crashed a
worker with a segmentation fault inside a cached executable (tests/test_topology_sampler.py, twice at one
place, never alone).  The drivers a test starts inherit the worker's folder through the environment.

XLA compiles the test session's programs with its cheap CPU pipeline (``--xla_backend_optimization_level=0``,
``--xla_llvm_disable_expensive_passes``): most tests run a program once or a few times, so LLVM's optimisation
costs more than it saves (a sampler test file 506 s -> 323 s on a cold cache, measured back to back).  No
fast-math either way, but the last bits may differ from a user's run (LLVM contracts multiply-adds differently:
float32 draws 1.7e-6 apart in tests/test_sharding.py), so two computations a test compares bit for bit must
both be compiled here (test_sharding's child process inherits the flags; the drivers a test starts do too).
``SENSORCAL_TEST_XLA_OPT=1`` compiles as a user's run does.
"""

import os

import pytest

from sensorcal_jax.runs.config import enable_compile_cache

_CHEAP_XLA = ("--xla_backend_optimization_level=0", "--xla_llvm_disable_expensive_passes=true")
if not os.environ.get("SENSORCAL_TEST_XLA_OPT"):
    _flags = os.environ.get("XLA_FLAGS", "").split()
    os.environ["XLA_FLAGS"] = " ".join(_flags + [f for f in _CHEAP_XLA if f.split("=")[0] not in " ".join(_flags)])

_worker = os.environ.get("PYTEST_XDIST_WORKER")
if _worker and not os.environ.get("SENSORCAL_NO_JAX_CACHE"):
    _base = os.environ.get("SENSORCAL_JAX_CACHE", os.path.expanduser("~/.cache/sensorcal_jax/jax"))
    os.environ["SENSORCAL_JAX_CACHE"] = os.path.join(_base, _worker)

enable_compile_cache()


# Under ``-n``, pytest-xdist sends whole groups to a worker (``--dist loadgroup`` in pyproject.toml): each test
# file is its group, so a module-scoped fixture runs once and a file's tests reuse the programs JAX compiled for
# their shared shapes; the files below share one problem shape across files (the tiny topology / PSLP / robot
# problems of test_load_run.py and test_figures.py) and go to one worker together.
_SHARED_GROUPS = {
    "tiny_shapes": (
        "test_load_run.py",
        "test_figures.py",
        "test_sweep_cli.py",
        "test_experiments.py",
        "test_package.py",
        "test_notebook.py",
        "test_reprs.py",
    ),
}
_GROUP_OF = {f: g for g, files in _SHARED_GROUPS.items() for f in files}


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.path.name
        item.add_marker(pytest.mark.xdist_group(_GROUP_OF.get(name, name)))
