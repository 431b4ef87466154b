"""Several BRDF tables in one draw (``SGBAKE_BRDF_LUT_ARRAY``): the GL preview with the tables as
layers of a ``sampler2DArray`` draws what it draws with one ``sampler2D`` table bound per draw,
on Mesa llvmpipe.

Two glossy spheres with two different tables (J = 3 and J = 4 at the same texture size): the
array program's image equals, sphere by sphere, the single-table program's image with that
sphere's table (the per-draw rebinding of the default build), which the render tests tie to
the Python twin; and the second sphere's table does change the picture.
"""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.errors import UsageError
from sgbake.render.camera import Camera
from sgbake.render.inputs import Lighting, brdf_lut, prefiltered_from_latlong


def _sphere(centre, radius=0.6, rings=16, segments=32):
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, segments + 1)[:-1]
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    n = np.stack([np.sin(tt) * np.sin(pp), np.cos(tt), np.sin(tt) * np.cos(pp)], -1).reshape(-1, 3)
    faces = []
    for i in range(rings):
        for j in range(segments):
            a, b = i * segments + j, i * segments + (j + 1) % segments
            c, d = (i + 1) * segments + j, (i + 1) * segments + (j + 1) % segments
            faces += [[a, c, b], [b, c, d]]
    return np.asarray(centre, float) + radius * n, n, np.array(faces)


@pytest.fixture(scope="module")
def scene():
    from sgbake.sphere import latlong_directions

    axis = np.array([[0.3, 0.8, 0.52], [-0.6, 0.2, 0.77]])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    sharp, amp = np.array([40.0, 6.0]), np.array([[3.0, 2.5, 2.0], [0.4, 0.5, 0.7]])
    d = latlong_directions(64, 32)
    px = sum(mu * np.exp(s * (d @ a - 1.0))[..., None] for a, s, mu in zip(axis, sharp, amp))
    light = Lighting(axis, sharp, amp, prefiltered_from_latlong(px, base_size=32, levels=6))
    left, right = _sphere((-0.7, 0, 0)), _sphere((0.7, 0, 0))
    meshes = [(*left, 0), (*right, 1)]
    mats = [dict(diffuseColor=(0.1, 0.1, 0.1), specularColor=(0.9, 0.8, 0.6), roughness=0.35,
                 useSpecularWorkflow=1)] * 2
    cam = Camera.look_at((0, 0.3, 3.4), (0, 0, 0), fov_y_degrees=45)
    # the same texture size, 48 x 8, different lobe counts
    luts = [brdf_lut(lobes=3, resolution=(16, 8)), brdf_lut(lobes=4, resolution=(12, 8))]
    assert luts[0].texture().shape == luts[1].texture().shape
    return meshes, mats, light, cam, luts


def test_array_of_tables_matches_one_table_per_draw(gl, scene):
    from sgbake.render.gl import GLRenderer

    meshes, mats, light, cam, luts = scene
    size = 48
    single = GLRenderer(ctx=gl.ctx)
    array = GLRenderer(ctx=gl.ctx, defines={"SGBAKE_BRDF_LUT_ARRAY": 1})
    two = GLRenderer(ctx=gl.ctx, defines={"SGBAKE_BRDF_LUT_ARRAY": 1, "SGBAKE_BRDF_LUT_LAYERS": 2})
    try:
        per_draw, _ = single.render(meshes, mats, light, luts, cam, size, size)
        layered, _ = array.render(meshes, mats, light, luts, cam, size, size)
        only = [single.render(meshes, mats, light, lut, cam, size, size)[0] for lut in luts]
        with pytest.raises(UsageError, match="3 BRDF tables exceed SGBAKE_BRDF_LUT_LAYERS = 2"):
            two.render(meshes, mats + [dict(mats[0])], light, luts + [brdf_lut(lobes=2, resolution=(24, 8))],
                       cam, 8, 8)
    finally:
        for r in (single, array, two):
            r.release()
    half = size // 2
    covered = per_draw[..., 3] > 0
    assert covered[:, :half].sum() > 200 and covered[:, half:].sum() > 200
    np.testing.assert_allclose(layered, per_draw, rtol=1e-6, atol=1e-7)
    # left sphere: the first table's picture, right sphere: the second's
    np.testing.assert_allclose(per_draw[:, :half], only[0][:, :half], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(per_draw[:, half:], only[1][:, half:], rtol=1e-6, atol=1e-7)
    right = covered[:, half:]
    diff = np.abs(only[0][:, half:][right] - only[1][:, half:][right]).max()
    assert diff > 1e-3 * np.abs(only[1][:, half:][right]).max()


def test_tables_of_different_sizes_cannot_share_an_array(gl, scene):
    from sgbake.render.gl import GLRenderer

    meshes, mats, light, cam, luts = scene
    other = brdf_lut(lobes=3, resolution=(16, 20))
    renderer = GLRenderer(ctx=gl.ctx, defines={"SGBAKE_BRDF_LUT_ARRAY": 1})
    try:
        with pytest.raises(UsageError, match="one size"):
            renderer.render(meshes, mats, light, [luts[0], other], cam, 8, 8)
    finally:
        renderer.release()
