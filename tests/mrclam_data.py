"""Where the tests find the real MRCLAM data (``../shared/data/mrclam`` beside the repository, as CI has it),
and the one marker for tests that need it, so every such test declares the condition up front."""

from pathlib import Path

import pytest

MRCLAM = Path(__file__).resolve().parents[2] / "shared" / "data" / "mrclam" / "MRCLAM_Dataset1"
needs_mrclam = pytest.mark.skipif(not MRCLAM.is_dir(), reason=f"MRCLAM data not found at {MRCLAM}")
