"""A small fitted LUT shared by the brdf tests (fitting is the slow part; 9 x 7 nodes take ~2 s)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def small_lut():
    from sgbake.brdf import build_lut

    return build_lut("ggx", 3, (9, 7), "cosine-weighted", workers=1)
