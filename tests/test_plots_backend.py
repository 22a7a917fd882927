"""plots._plt() falls back to Agg only for a GUI backend without an X display: a notebook's inline backend (on a
server with no DISPLAY) keeps drawing inline."""

import os
import subprocess
import sys

import pytest

CODE = """
import matplotlib, sys
matplotlib.use(sys.argv[1])
from sensorcal_jax import plots
plots._plt()
print(matplotlib.get_backend().lower())
"""


@pytest.mark.parametrize(
    "backend, expected",
    [
        ("module://matplotlib_inline.backend_inline", "module://matplotlib_inline.backend_inline"),
        ("TkAgg", "agg"),
        ("svg", "svg"),
    ],
)
def test_backend_kept_unless_it_needs_a_display(backend, expected):
    if backend.startswith("module://"):
        pytest.importorskip("matplotlib_inline")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MPLBACKEND", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-c", CODE, backend], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == expected
