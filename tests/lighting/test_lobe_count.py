"""The lobe-count search: a missed target is reported (never silent), no dead lobe is written."""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import given, settings, strategies as st

from sgbake import sphere
from sgbake.errors import SgbakeWarning
from sgbake.lighting import fit as fit_module
from sgbake.lighting.bake import bake_environment
from sgbake.lighting.fit import DEAD_LOBE, drop_dead_lobes, fit_mixture, search_miss
from sgbake.lighting.metrics import radiance_error
from sgbake.lighting.params import LightingParams

from tests.lighting.conftest import sg_map


@settings(max_examples=30, deadline=None)
@given(k=st.integers(1, 40), seed=st.integers(0, 999), dead=st.integers(0, 5))
def test_dead_lobes_are_dropped_and_live_ones_kept(k, seed, dead):
    rng = np.random.default_rng(seed)
    axis = sphere.normalize(rng.normal(size=(k + dead, 3)))
    eta = rng.uniform(0.5, 500.0, k + dead)
    amp = rng.uniform(1e-3, 10.0, (k + dead, 3))
    amp[k:] *= 1e-9                                    # far below DEAD_LOBE of the largest
    a, e, m = drop_dead_lobes(axis, eta, amp)
    assert a.shape[0] == k
    assert np.all(m.max(axis=1) >= DEAD_LOBE * amp.max())
    np.testing.assert_array_equal(e, eta[:k])


def test_an_unreachable_target_is_reported_with_the_best_fit(tmp_path, monkeypatch):
    sun = sphere.normalize(np.array([0.4, 0.7, 0.3]))
    img = sg_map(64, [sun, [0, 1, 0]], [4000.0, 2.0], [[1e4] * 3, [0.5, 0.6, 1.0]], floor=0.05)
    img[10, 20] = 50.0                                 # a hot texel no smooth lobe fits exactly
    monkeypatch.setattr(fit_module, "SEARCH_MAX_LOBES", 4)
    fit = fit_module._fit_to_error(img, 1e-4, max_lobes=4)
    miss = search_miss(fit)
    assert miss is not None and miss["tried"] == [1, 2, 4]
    # the kept fit is the best tried, and its recorded error is its real one
    assert abs(miss["reached"] - radiance_error(img, fit)) < 1e-12
    assert miss["reached"] > 1e-4
    from sgbake.io.images import write_exr
    env = tmp_path / "sun.exr"
    write_exr(env, img, {})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = bake_environment(env, tmp_path / "out", LightingParams(max_error=1e-4))
    msgs = [str(w.message) for w in caught if issubclass(w.category, SgbakeWarning)]
    assert any("lobe count" in m for m in msgs) and res.counts["warnings"]
    from pxr import Usd
    stage = Usd.Stage.Open(str(res.usd_path))
    prim = stage.GetPrimAtPath("/Environment/DomeLight")
    assert "lobe count" in list(prim.GetCustomDataByKey("sgbake:warnings"))[0]


def test_a_reachable_target_is_not_a_miss():
    img = sg_map(64, [[0, 1, 0]], [3.0], [[1.0, 1.0, 1.0]])
    fit = fit_mixture(img, max_error=0.05)
    assert search_miss(fit) is None and radiance_error(img, fit) <= 0.05
