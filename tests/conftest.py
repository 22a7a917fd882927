"""Test-session setup: JAX's persistent compile cache (the drivers' one, ``sensorcal_jax.runs.config``).

Many tests build the same computation through fresh closures (a new ``jax.jit`` per call), which JAX's
in-memory cache cannot share but the persistent cache, keyed by the compiled program, does: on a machine
with an empty cache the first test that compiles a program fills it for the rest of the session.
``SENSORCAL_NO_JAX_CACHE=1`` disables it, ``SENSORCAL_JAX_CACHE=DIR`` moves it.

Each pytest-xdist worker gets a cache folder of its own (``.../jax/gw0``, ...): two workers compiling the
same program at once wrote and read one cache entry concurrently, and the CI run on a cold cache crashed a
worker with a segmentation fault inside a cached executable (tests/test_topology_sampler.py, twice at one
place, never alone).  The drivers a test starts inherit the worker's folder through the environment.
"""

import os

from sensorcal_jax.runs.config import enable_compile_cache

_worker = os.environ.get("PYTEST_XDIST_WORKER")
if _worker and not os.environ.get("SENSORCAL_NO_JAX_CACHE"):
    _base = os.environ.get("SENSORCAL_JAX_CACHE", os.path.expanduser("~/.cache/sensorcal_jax/jax"))
    os.environ["SENSORCAL_JAX_CACHE"] = os.path.join(_base, _worker)

enable_compile_cache()
