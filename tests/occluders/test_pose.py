"""Posing local spheres into the world: exact under rotations and uniform scales, enclosing under
non-uniform scales (checked on points of the transformed sphere's surface)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from sgbake.occluders.pose import pose_spheres


def _rotation(angles):
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


@settings(max_examples=60, deadline=None)
@given(st.tuples(*[st.floats(-3.2, 3.2)] * 3), st.tuples(*[st.floats(0.01, 100.0)] * 3),
       st.tuples(*[st.floats(-50, 50)] * 3), st.booleans())
def test_posed_sphere_encloses_the_transformed_sphere(angles, scales, shift, uniform):
    scale = np.full(3, scales[0]) if uniform else np.asarray(scales)
    m = np.eye(4)
    m[:3, :3] = _rotation(angles) @ np.diag(scale)
    m[:3, 3] = shift
    local = np.array([[0.3, -0.2, 0.5, 0.25]])
    (posed,) = pose_spheres(local, m)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    surface = (local[0, :3] + local[0, 3] * d) @ m[:3, :3].T + m[:3, 3]
    dist = np.linalg.norm(surface - posed[:3], axis=1)
    assert np.all(dist <= posed[3] * (1 + 1e-9))
    if uniform:  # exact: the posed sphere is the transformed one
        np.testing.assert_allclose(dist, posed[3], rtol=1e-9)
