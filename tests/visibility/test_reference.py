"""The ray-traced reference itself, against exact quadrature where the answer is known."""

from __future__ import annotations

import numpy as np

from sgbake.testing import reference_halfspace_fraction
from sgbake.visibility.rays import RayScene
from sgbake.visibility.reference import reference_visible_fraction, vmf_directions
from sgbake.scene.procedural import box_between, grid_plane


def test_vmf_directions_are_unit_and_centred():
    axis = np.array([[0.0, 0.6, 0.8]])
    for eta in (1e-3, 2.0, 2000.0, 1e5):
        d = vmf_directions(axis, np.array([eta]), 4096)[0]
        assert np.isfinite(d).all()
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
        # mean cosine of the vMF: coth(eta) - 1/eta (independent closed form)
        mean_cos = (d @ axis[0]).mean()
        expected = 1.0 / np.tanh(eta) - 1.0 / eta
        assert abs(mean_cos - expected) < 2e-3


def test_lone_plane_matches_the_exact_hemisphere_integral():
    # A plane far from a tiny box: visibility is the horizon alone, whose exact answer is the
    # hemispherical integral T(eta, asin(n . axis)) by quadrature (sgbake.testing). Measured
    # largest error over these lobes: 0.0015 with 4096 rays, 0.0048 with 1024 (the spot check of
    # every bake), from integrating across the boundary.
    meshes = [grid_plane(100.0, 2, name="ground"), box_between((40, 0, 40), (41, 1, 41), name="far")]
    scene = RayScene(meshes)
    rng = np.random.default_rng(0)
    k = 40
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    eta = np.exp(rng.uniform(np.log(2.0), np.log(2000.0), k))
    p = np.zeros((k, 3))
    n = np.tile([0.0, 1.0, 0.0], (k, 1))
    got = reference_visible_fraction(scene, p, n, axis, eta)
    exact = np.array([reference_halfspace_fraction(e, np.arcsin(a[1])) for e, a in zip(eta, axis)])
    assert np.abs(got - exact).max() < 0.004
