"""``sgbake light``'s default chain ladder at every base size the option accepts."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake.lighting.params import BROADEST_DEFAULT_SHARPNESS, ChainParams
from sgbake.lighting.prefilter import default_level_sharpness


def test_base_512_keeps_the_full_ladder():
    chain = ChainParams.from_spacing(base_size=512)
    np.testing.assert_allclose(chain.sharpness, default_level_sharpness(512, ChainParams.STANDALONE_LEVELS, 4.0))
    assert chain.sharpness[-1] == pytest.approx(BROADEST_DEFAULT_SHARPNESS)


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 13), st.integers(1, 14))
def test_small_bases_stop_at_the_broadest_rung(log2_base, levels):
    chain = ChainParams.from_spacing(base_size=2 ** log2_base, levels=levels)  # never below the accepted range
    eta = np.asarray(chain.sharpness)
    assert 1 <= len(eta) <= levels
    assert np.all(eta >= BROADEST_DEFAULT_SHARPNESS) and np.all(np.diff(eta) < 0)
