"""The reference's textures over the pixel footprint (``sgbake.render.reference.st_footprint``): the
st step across a pixel against finite differences of Embree hits at sub-pixel centres, and a
minified texture where the preview's mip-mapped sampler and the reference's footprint samples
agree per pixel (point samples at the pixel centre differed by 54 % there)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as hs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scene"))

from render_helpers import scene_of  # noqa: E402
from sgbake.render.camera import Camera  # noqa: E402
from sgbake.render.reference import Materials, TriangleScene, intersect, st_footprint  # noqa: E402


def _textured_quad(tilt, st_scale, st_angle):
    """A 2 x 2 quad through the origin facing +z, tilted by ``tilt`` radians about x, st an affine map of
    its plane coordinates (rotated, anisotropically scaled); a textured material so that st is kept."""
    from sgbake.scene.materials import Texture

    c, s = np.cos(tilt), np.sin(tilt)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    v = np.stack([local[:, 0], c * local[:, 1], s * local[:, 1]], axis=1)
    n = np.tile([0.0, -s, c], (4, 1))
    ca, sa = np.cos(st_angle), np.sin(st_angle)
    st = (local @ np.array([[ca, -sa], [sa, ca]]).T) * np.asarray(st_scale) + 0.5
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    tex = Texture(file="none.png", values=np.ones((2, 2, 3), np.float32), wrap=("repeat", "repeat"))
    mats = Materials([[0.5] * 3], [[0.0] * 3], [0.5], [{"diffuseColor": (0.5,) * 3, "textures": {"diffuseColor": tex}}])
    return TriangleScene.from_meshes([(v, n, faces, 0, st)], mats)


@settings(max_examples=30, deadline=None)
@given(tilt=hs.floats(-1.2, 1.2), sx=hs.floats(0.2, 5.0), sy=hs.floats(0.2, 5.0), angle=hs.floats(0, np.pi),
       eye=hs.tuples(hs.floats(-1.0, 1.0), hs.floats(-1.0, 1.0), hs.floats(2.0, 4.0)),
       fov=hs.floats(20.0, 70.0))
def test_footprint_is_the_st_step_across_the_pixel(tilt, sx, sy, angle, eye, fov):
    # the footprint (the st difference between the pixel's edge midpoints) against Embree's hits
    # at sub-pixel centres: central differences over +-1/3 and +-2/5 of a pixel (3 x 3 and 5 x 5
    # sub-pixels), Richardson-extrapolated to +-1/2 (secants differ at second order in the span:
    # up to 2 % between 2/3 and 1 pixel at near-grazing views; extrapolated, fourth order: at
    # most 0.5 % at the steepest views seen, checked to 1 %)
    scene = _textured_quad(tilt, (sx, sy), angle)
    # not grazing (there the extrapolation's remainder grows: 0.5 % at a view cosine of 0.05)
    assume(abs(np.dot(scene.normals[0], np.asarray(eye) / np.linalg.norm(eye))) > 0.2)
    cam = Camera.look_at(eye, (0.1, 0.0, 0.0), fov_y_degrees=fov)
    w, h = 12, 9
    o, d = cam.rays(w, h)
    hits = intersect(scene, o.reshape(-1, 3), d.reshape(-1, 3))
    foot = st_footprint(scene, hits, cam, w, h)
    assert np.all(np.isfinite(foot))
    pix = np.flatnonzero(hits.mask)
    y, x = pix // w, pix % w

    def secant(k):  # (st(+h) - st(-h)) / (2 h) per pixel along x and y, h = (k // 2) / k
        ok, kk = cam.rays(k * w, k * h)
        fine = intersect(scene, ok.reshape(-1, 3), kk.reshape(-1, 3))
        st = np.full((k * h * k * w, 2), np.nan)
        st[fine.mask] = fine.st
        st = st.reshape(k * h, k * w, 2)
        c, half = k // 2, (k // 2) / k
        dx = (st[k * y + c, k * x + 2 * c] - st[k * y + c, k * x]) / (2 * half)
        dy = (st[k * y + 2 * c, k * x + c] - st[k * y, k * x + c]) / (2 * half)
        return dx, dy, half

    (dx3, dy3, h3), (dx5, dy5, h5) = secant(3), secant(5)
    lift = (0.25 - h3 * h3) / (h5 * h5 - h3 * h3)
    dx, dy = dx3 + lift * (dx5 - dx3), dy3 + lift * (dy5 - dy3)
    ok = np.all(np.isfinite(dx), axis=1) & np.all(np.isfinite(dy), axis=1)  # sub-pixels all on the quad
    assume(ok.sum() > 0)
    scale = np.linalg.norm(foot, axis=(1, 2))[ok] + 1e-12
    worst = np.maximum(np.abs(foot[ok, :, 0] - dx[ok]), np.abs(foot[ok, :, 1] - dy[ok])).max(axis=1)
    assert np.all(worst < 1e-2 * scale + 1e-6), (worst / scale).max()


def test_footprint_is_finite_at_grazing_views():
    # a plane seen edge-on: the rays beside the centre meet its plane far away or behind the eye;
    # the step stays finite and within the 1e3 st units cap
    scene = _textured_quad(np.pi / 2 - 1e-9, (1.0, 1.0), 0.0)
    cam = Camera.look_at((0.0, 1e-4, 3.0), (0.0, 0.0, 0.0), fov_y_degrees=40)
    o, d = cam.rays(16, 16)
    hits = intersect(scene, o.reshape(-1, 3), d.reshape(-1, 3))
    foot = st_footprint(scene, hits, cam, 16, 16)
    assert np.all(np.isfinite(foot)) and np.all(np.abs(foot) <= 1e3)


def test_untextured_scene_has_no_footprint():
    from render_helpers import uv_sphere

    scene = scene_of(uv_sphere(rings=6, segments=8), materials=Materials.single(kd=(0.5, 0.5, 0.5)))
    cam = Camera.look_at((0, 0, 3), (0, 0, 0))
    o, d = cam.rays(8, 8)
    hits = intersect(scene, o.reshape(-1, 3), d.reshape(-1, 3))
    assert not np.any(st_footprint(scene, hits, cam, 8, 8))


def test_minified_checker_agrees_per_pixel(tmp_path, gl):
    # A 256^2 checker of 64 cells on the floor seen at 32^2 (about 8 texels a pixel): the preview
    # averages them through its mip chain, the reference averages its samples' texels over each
    # pixel. Measured 5.4 % per pixel after the reference's own noise (12.6 %), 54 % when the
    # reference read the texture at the pixel centre (decision 170); what remains is the mip
    # filter's kernel against the pixel's box.
    from material_scenes import checker, write_png, write_textured_scene
    from test_textures import _compare

    scene = write_textured_scene(tmp_path)
    write_png(tmp_path / "checker.png", checker(256, 64))
    err, noise, _ = _compare(scene, tmp_path, size=32, spp=32)
    assert np.sqrt(max(err * err - noise * noise, 0.0)) < 0.12, (err, noise)
