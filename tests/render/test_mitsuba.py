"""Cross-check of the Monte Carlo reference against Mitsuba 3 (the ``reference`` extra).

Mitsuba's ``direct`` integrator with an ``envmap`` emitter computes the same quantity as
``sgbake.render.reference`` (Iwasaki 2013, eq. (13), direct lighting only). Settings that make the
two models identical: ``diffuse`` = Lambert ``kd/pi``; ``roughconductor`` with ``distribution=ggx``,
``alpha = roughness^2`` and ``material=none`` (Fresnel 1, times ``specular_reflectance``) and
Mitsuba's separable Smith masking (``masking="separable"``, ``fresnel=False`` on our side); a box
pixel filter; the same mesh (written as PLY). Orientation: Mitsuba 3's envmap maps a local direction
to ``u = atan2(x, -z)/(2 pi)``, ``v = acos(y)/pi``, which is sgbake's lat-long convention
(``u = 0.5 - atan2(x, z)/(2 pi)``) exactly, so ``to_world`` is the DomeLight rotation itself; the
first test checks this (and the camera mapping) on an asymmetric map seen directly.
"""

from __future__ import annotations

import numpy as np
import pytest

from render_helpers import quad, scene_of, sg_environment, uv_sphere
from sgbake.render.camera import Camera
from sgbake.render.reference import Environment, Materials, environment_radiance, render_reference

mi = pytest.importorskip("mitsuba")


@pytest.fixture(scope="module", autouse=True)
def variant():
    mi.set_variant("scalar_rgb")


def _asymmetric_env(h=64, w=128):
    # Red lobe at +X, green at +Z, blue at +Y over a dim grey: any mirror or rotation shows.
    from sgbake.sphere import latlong_directions

    d = latlong_directions(w, h)
    lobe = lambda a, s: np.exp(s * (d @ np.asarray(a, float) - 1.0))
    return (0.05 + 3 * lobe([1, 0, 0], 6)[..., None] * [1, 0.1, 0.1] + 3 * lobe([0, 0, 1], 6)[..., None] * [0.1, 1, 0.1]
            + 2 * lobe([0, 1, 0], 4)[..., None] * [0.1, 0.1, 1]).astype(np.float32)


def _mi_sensor(cam: Camera, width, height, spp, seed=0):
    forward = -cam.to_world[:, 2]
    up = cam.to_world[:, 1]
    return {
        "type": "perspective", "fov": float(np.degrees(cam.fov_y)), "fov_axis": "y",
        "to_world": mi.ScalarTransform4f().look_at(origin=cam.eye.tolist(), target=(cam.eye + forward).tolist(),
                                                    up=up.tolist()),
        "film": {"type": "hdrfilm", "width": width, "height": height, "rfilter": {"type": "box"},
                 "pixel_format": "rgb"},
        "sampler": {"type": "independent", "sample_count": spp, "seed": seed},
    }


def _write_ply(path, v, n, f):
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property float nx\nproperty float ny\nproperty float nz\n"
              f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    verts = np.concatenate([v, n], axis=1).astype("<f4")
    faces = np.zeros(len(f), dtype=[("c", "u1"), ("i", "<i4", (3,))])
    faces["c"] = 3
    faces["i"] = f
    with open(path, "wb") as fh:
        fh.write(header.encode())
        fh.write(verts.tobytes())
        fh.write(faces.tobytes())


def test_environment_and_camera_orientation():
    env_px = _asymmetric_env()
    cam = Camera.look_at((0, 0, 0), (1, 0.3, 0.4), fov_y_degrees=80)
    w, h = 48, 32
    scene = mi.load_dict({"type": "scene", "integrator": {"type": "direct"},
                          "sensor": _mi_sensor(cam, w, h, 16),
                          "env": {"type": "envmap", "bitmap": mi.Bitmap(env_px)}})
    theirs = np.array(mi.render(scene))[..., :3]
    _, d = cam.rays(w, h)
    ours = environment_radiance(Environment.from_latlong(env_px), d.reshape(-1, 3)).reshape(h, w, 3)
    # Mitsuba integrates over each pixel (box filter), we sample the centre: a smooth map differs
    # by the variation inside one pixel (measured about 1 %); a mirrored map differs by 100 %.
    err = np.sqrt(np.mean((theirs - ours) ** 2) / np.mean(ours ** 2))
    assert err < 0.05, err


def _noise_free_ratio(a, b, a2, b2, mask):
    """Relative RMSE between the renderers and the one their own noise predicts."""
    def rr(x, y):
        return np.sqrt(np.sum((x[mask] - y[mask]) ** 2) / np.sum(y[mask] ** 2))

    # Two seeds of one renderer differ by sqrt(2) times its own relative noise.
    sa, sb = rr(a, a2) / np.sqrt(2), rr(b, b2) / np.sqrt(2)
    return rr(a, b), np.sqrt(sa * sa + sb * sb)


@pytest.mark.parametrize("kind, roughness", [("diffuse", None), ("roughconductor", 0.3), ("roughconductor", 0.5)])
def test_reference_agrees_with_mitsuba_direct(tmp_path, kind, roughness):
    env_px = sg_environment(height=64, width=128, sharpness=6.0, peak=4.0)
    sv, sn, sf = uv_sphere(centre=(0, 0.6, 0), radius=0.6, rings=24, segments=48)
    fv, fn, ff = quad(size=4.0, y=0.0)
    _write_ply(tmp_path / "sphere.ply", sv, sn, sf)
    _write_ply(tmp_path / "floor.ply", fv, fn, ff)
    if kind == "diffuse":
        sphere_bsdf = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.7, 0.5, 0.3]}}
        mats = Materials([[0.7, 0.5, 0.3], [0.5, 0.5, 0.5]], [[0, 0, 0], [0, 0, 0]], [0.5, 0.5])
    else:
        sphere_bsdf = {"type": "roughconductor", "distribution": "ggx", "alpha": roughness ** 2,
                       "material": "none", "specular_reflectance": {"type": "rgb", "value": [0.9, 0.7, 0.5]},
                       "sample_visible": True}
        mats = Materials([[0, 0, 0], [0.5, 0.5, 0.5]], [[0.9, 0.7, 0.5], [0, 0, 0]], [roughness, 0.5])
    cam = Camera.look_at((0.0, 1.6, 3.2), (0, 0.5, 0), fov_y_degrees=40)
    w = h = 48

    def mitsuba(seed):
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": "direct", "hide_emitters": True},
            "sensor": _mi_sensor(cam, w, h, 64, seed),
            "env": {"type": "envmap", "bitmap": mi.Bitmap(env_px.astype(np.float32))},
            "sphere": {"type": "ply", "filename": str(tmp_path / "sphere.ply"), "bsdf": sphere_bsdf},
            "floor": {"type": "ply", "filename": str(tmp_path / "floor.ply"),
                      "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}}},
        })
        return np.array(mi.render(scene))[..., :3].astype(np.float64)

    sc = scene_of((sv, sn, sf, 0), (fv, fn, ff, 1), materials=mats)
    env = Environment.from_latlong(env_px)
    ours = [render_reference(sc, env, cam, w, h, spp=32, seed=s, fresnel=False, masking="separable")
            for s in (1, 2)]
    theirs = [mitsuba(s) for s in (1, 2)]
    # Compare away from silhouettes (Mitsuba box-filters each pixel, we shade its centre): pixels
    # whose 3x3 neighbourhood is all covered.
    from scipy.ndimage import binary_erosion

    mask = binary_erosion(ours[0][..., 3] > 0.5, np.ones((3, 3)))
    a, a2 = ours[0][..., :3].astype(np.float64), ours[1][..., :3].astype(np.float64)
    measured, noise = _noise_free_ratio(a, theirs[0], a2, theirs[1], mask)
    # Bias check: mean over the compared pixels, within 1.5 % (nearest-texel maps on both sides;
    # what remains is in-pixel variation of the shading, measured below 0.5 %).
    bias = a[mask].mean() / theirs[0][mask].mean() - 1.0
    assert abs(bias) < 0.015, bias
    # Agreement within noise: the difference is what the two noise levels predict, +20 %.
    assert measured < 1.2 * noise + 0.01, (measured, noise)


def test_benchmark_conventions_on_back_faces_and_occlusion_edges(tmp_path):
    # benchmarks/mitsuba.py's comparison on a scene with what a scanned statue has: thin fins seen
    # edge-on and from their back faces, casting shadows on a floor, occlusion edges in front of
    # it. With its conventions (Mitsuba's BSDFs wrapped twosided, sgbake box-filtered over 3 x 3
    # sub-pixels, material and depth edges left out) the two agree in mean within 1 % and per
    # pixel within their noise; shading pixel centres against Mitsuba's box filter on the same
    # pixels leaves a difference far above the noise (measured on the dragon at 96^2: 8.9 %
    # display against 1.5 % at 6 x 6 sub-pixels), and one-sided BSDFs leave the back faces black.
    import importlib

    M = importlib.import_module("benchmarks.mitsuba")
    env = Environment.from_latlong(sg_environment(height=32, width=64, sharpness=4.0, peak=4.0))
    fins = []
    for k in range(4):  # four single-sided sheets, normals +x, seen from -x: their back faces
        x = -0.9 + 0.5 * k
        v = np.array([[x, 0.0, -0.6], [x, 0.0, 0.6], [x, 1.0, 0.6], [x, 1.0, -0.6]])
        fins.append((v, np.tile([1.0, 0.0, 0.0], (4, 1)), np.array([[0, 2, 1], [0, 3, 2]])))
    fv, fn, ff = quad(size=4.0, y=0.0)
    # one material for sheets and floor: their occlusion edges are depth edges only
    scene = scene_of(*[(*f, 0) for f in fins], (fv, fn, ff, 0), materials=Materials.single(kd=(0.6, 0.6, 0.6)))
    cam = Camera.look_at((-2.2, 1.4, 1.6), (0.0, 0.4, 0.0), fov_y_degrees=45)
    w = h = 32
    spp = 36
    a, ms, depth = M.sgbake_render(scene, env, cam, w, h, spp, 3, sub=3)
    a2, _, _ = M.sgbake_render(scene, env, cam, w, h, spp, 4, sub=3)
    b = M.mitsuba_render(scene, env, cam, w, h, spp, 3, tmp_path)
    b2 = M.mitsuba_render(scene, env, cam, w, h, spp, 4, tmp_path)
    mask = M.interior(ms, depth, w, h, sub=3)
    assert mask.sum() > 150
    m = M.compare(a, a2, b, b2, mask)
    assert abs(m["mean_ratio_minus_1"]) < 0.01, m
    assert m["display_rmse"] < 1.3 * np.hypot(m["display_noise_sgbake"], m["display_noise_mitsuba"]) + 0.005, m
    # pixel centres on every pixel whose centre and 8 neighbours' centres hit one material
    c, cs, _ = M.sgbake_render(scene, env, cam, w, h, spp, 3, sub=1)
    c2, _, _ = M.sgbake_render(scene, env, cam, w, h, spp, 4, sub=1)
    centre_mask = M.interior(cs, np.ones(cs.shape), w, h, sub=1)
    centred = M.compare(c, c2, b, b2, centre_mask)
    assert centred["display_corrected"] > 2.0 * max(m["display_corrected"], 0.01), (centred, m)
