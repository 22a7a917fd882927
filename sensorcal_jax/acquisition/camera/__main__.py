"""``python -m sensorcal_jax.acquisition.camera``: the motion detector's command line."""

import sys

from .cli import main

sys.exit(main())
