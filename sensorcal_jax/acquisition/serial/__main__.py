"""``python -m sensorcal_jax.acquisition.serial``: the base-station reader's command line."""

import sys

from .cli import main

sys.exit(main())
