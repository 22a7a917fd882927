"""Test-session setup: JAX's persistent compile cache (the drivers' one, ``sensorcal_jax.runs.config``).

Many tests build the same computation through fresh closures (a new ``jax.jit`` per call), which JAX's
in-memory cache cannot share but the persistent cache, keyed by the compiled program, does: on a machine
with an empty cache the first test that compiles a program fills it for the rest of the session.
``SENSORCAL_NO_JAX_CACHE=1`` disables it, ``SENSORCAL_JAX_CACHE=DIR`` moves it.
"""

from sensorcal_jax.runs.config import enable_compile_cache

enable_compile_cache()
