"""The render tests share procedural scenes from ``render_helpers.py`` beside this file (pytest
runs with ``--import-mode=importlib``, which does not put test folders on ``sys.path``)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
