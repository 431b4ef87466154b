"""sgbake's Monte Carlo reference against an independent renderer: Mitsuba 3's ``direct`` integrator.

The render benchmark's scenes (``benchmarks/render.py``: the analytic environment's unoccluded
sphere in its three materials and the sphere on a floor; the bundled examples ``spheres``,
``studio`` and ``diffuse``, read as ``sgbake render --reference`` reads them) and, when the shared
meshes are there, the Stanford bunny and dragon (a scanned statue with thin parts and deep
creases) under a shared map, each rendered by ``sgbake.render.reference.render_reference`` and by
Mitsuba 3 (the ``reference`` extra; ``scalar_rgb``: the LLVM variants abort on this CPU) with the
same camera, map, materials and triangles. Both compute Iwasaki 2013, eq. (13), direct lighting
only. What makes the two models the same (tests/render/test_mitsuba.py checks each on its own):

* BRDF: Lambert ``kd/pi`` plus GGX with ``alpha = max(roughness, 0.05)^2``, Fresnel 1 times F0
  (Mitsuba ``roughconductor`` with ``material=none``; sgbake ``fresnel=False``), Smith masking
  separable (Mitsuba's; sgbake ``masking="separable"``). Diffuse plus specular is Mitsuba's
  ``blendbsdf`` at weight 1/2 of both doubled; every BSDF is wrapped in ``twosided`` (sgbake's
  surfaces are two-sided, Mitsuba's BSDFs one-sided).
* Light: Mitsuba's ``envmap`` interpolates its bitmap bilinearly with the texel values at grid
  corners; sgbake's map is piecewise constant per texel. Mitsuba gets the map replicated 4x4 per
  texel (nearest), so its interpolation blurs a quarter texel and its half-texel shift is an
  eighth of one; ``to_world`` is the dome rotation (the conventions match exactly).
* Pixels: Mitsuba box-filters each pixel; sgbake shades the pixel centre. sgbake renders at 3 x 3
  (quick) or 6 x 6 (full) sub-pixel centres, 9 samples each, averaged per pixel: a stratified box
  filter.
  Compared on pixels whose sub-pixels and 8 neighbours all hit one material with no depth edge
  (no silhouette, material or occlusion edge: there the 9 fixed points and Mitsuba's continuous
  box differ by more than either's noise).

Reported per scene: the mean ratio (sgbake / Mitsuba - 1, luminance), the relative RMSE of linear
and of display values (``sgbake.render.tonemap``, ACES, exposure 0), each noise-corrected
``sqrt(max(0, rmse^2 - noise_a^2 - noise_b^2))`` with each renderer's noise from two seeds, and
sgbake's own reference noise and time. ``python -m benchmarks.mitsuba [--full]``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "render"))

#: Sub-pixels a side of sgbake's box filter (quick, full): 9 samples each at the modes' spp. Full
#: mode's 6 x 6 is what brings the dragon under 2 % (3 x 3: 2.04 % display, 1.5 % at 6 x 6).
SUB = {"quick": 3, "full": 6}
#: Mitsuba's envmap gets the map replicated this many times a side per texel.
ENV_UPSAMPLE = 4


def _write_ply(path, v, n, f):
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property float nx\nproperty float ny\nproperty float nz\n"
              f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.zeros(len(f), dtype=[("c", "u1"), ("i", "<i4", (3,))])
    faces["c"], faces["i"] = 3, f
    with open(path, "wb") as fh:
        fh.write(header.encode())
        fh.write(np.concatenate([v, n], axis=1).astype("<f4").tobytes())
        fh.write(faces.tobytes())


def _bsdf(kd, f0, roughness, part=None):
    """Mitsuba's BSDF for sgbake's ``kd/pi + F0 GGX``; ``part`` "diffuse" or "specular" keeps one term."""
    alpha = max(float(roughness), 0.05) ** 2  # sgbake.render.reference.ROUGHNESS_MIN
    kd, f0 = np.asarray(kd, np.float64) * (part != "specular"), np.asarray(f0, np.float64) * (part != "diffuse")
    diffuse = lambda scale: {"type": "diffuse", "reflectance": {"type": "rgb", "value": (scale * kd).tolist()}}
    conductor = lambda scale: {"type": "roughconductor", "distribution": "ggx", "alpha": alpha, "material": "none",
                               "sample_visible": True,
                               "specular_reflectance": {"type": "rgb", "value": (scale * f0).tolist()}}
    if max(f0) <= 0:
        inner = diffuse(1.0)
    elif max(kd) <= 0:
        inner = conductor(1.0)
    else:  # (1 - w) f_a + w f_b with f_a = kd/(1 - w), f_b = F0/w: their sum (reflectances stay <= 1)
        w = max(f0) / (max(f0) + max(kd))
        inner = {"type": "blendbsdf", "weight": w, "a": diffuse(1.0 / (1.0 - w)), "b": conductor(1.0 / w)}
    return {"type": "twosided", "bsdf": inner}


def _needs_two_passes(mats) -> bool:
    """A material whose ``max(kd) + max(F0) > 1`` cannot be one blendbsdf of reflectances <= 1:
    its terms are rendered apart and added (the integral is linear in the BRDF)."""
    return bool(np.any(mats.kd.max(axis=1) + mats.f0.max(axis=1) > 1.0))


def mitsuba_render(scene, env, cam, width, height, spp, seed, tmp: Path, part=None):
    """Mitsuba 3 ``direct`` image ``(height, width, 3)`` float64 of a
    :class:`sgbake.render.reference.TriangleScene` under an
    :class:`sgbake.render.reference.Environment` (no suns) seen through ``cam``."""
    import mitsuba as mi

    if part is None and _needs_two_passes(scene.materials):
        return sum(mitsuba_render(scene, env, cam, width, height, spp, seed, tmp, p) for p in ("diffuse", "specular"))

    mi.set_variant("scalar_rgb")
    forward, up = -cam.to_world[:, 2], cam.to_world[:, 1]
    px = np.repeat(np.repeat(env.radiance, ENV_UPSAMPLE, axis=0), ENV_UPSAMPLE, axis=1).astype(np.float32)
    to_world = np.eye(4)
    to_world[:3, :3] = env.to_world
    desc = {"type": "scene", "integrator": {"type": "direct", "hide_emitters": True},
            "sensor": {"type": "perspective", "fov": float(np.degrees(cam.fov_y)), "fov_axis": "y",
                       "near_clip": 1e-3, "far_clip": 1e4,
                       "to_world": mi.ScalarTransform4f().look_at(origin=cam.eye.tolist(),
                                                                  target=(cam.eye + forward).tolist(), up=up.tolist()),
                       "film": {"type": "hdrfilm", "width": width, "height": height, "rfilter": {"type": "box"},
                                "pixel_format": "rgb"},
                       "sampler": {"type": "stratified", "sample_count": spp, "seed": seed}},
            "env": {"type": "envmap", "bitmap": mi.Bitmap(px), "to_world": mi.ScalarTransform4f(to_world.tolist())}}
    mats = scene.materials
    for m in range(len(mats.roughness)):
        faces = scene.faces[scene.face_material == m]
        if not len(faces):
            continue
        used, inverse = np.unique(faces, return_inverse=True)
        path = tmp / f"mesh{m}.ply"
        if not path.exists():
            _write_ply(path, scene.vertices[used], scene.normals[used], inverse.reshape(-1, 3))
        desc[f"mesh{m}"] = {"type": "ply", "filename": str(path), "face_normals": False,
                            "bsdf": _bsdf(mats.kd[m], mats.f0[m], mats.roughness[m], part)}
    return np.array(mi.render(mi.load_dict(desc)), np.float64)[..., :3]


def sgbake_render(scene, env, cam, width, height, spp, seed, sub=3, **options):
    """sgbake's reference box-filtered over ``sub`` x ``sub`` sub-pixel centres: ``(rgb (h, w, 3),
    material per sub-pixel (h*sub, w*sub), -1 for none, hit distance per sub-pixel)``."""
    from sgbake.render.reference import intersect, render_reference

    s = sub
    img = render_reference(scene, env, cam, width * s, height * s, spp=max(1, spp // (s * s)), seed=seed,
                           fresnel=False, masking="separable", **options)
    rgb = img[..., :3].astype(np.float64).reshape(height, s, width, s, 3).mean(axis=(1, 3))
    o, d = cam.rays(width * s, height * s)
    hits = intersect(scene, o.reshape(-1, 3), d.reshape(-1, 3))
    mat = np.full(len(hits.mask), -1, np.int64)
    mat[hits.mask] = hits.material
    depth = np.full(len(hits.mask), np.inf)
    depth[hits.mask] = np.linalg.norm(hits.points - cam.eye, axis=1)
    return rgb, mat.reshape(height * s, width * s), depth.reshape(height * s, width * s)


#: A sub-pixel whose hit distance's second difference to its neighbours (along x or y) exceeds
#: this fraction of the distance lies on a depth edge (one surface in front of another); a
#: plane's distance, however inclined, has second differences far below it at these sizes.
DEPTH_EDGE = 0.01


def interior(mat_sub, depth_sub, width, height, sub=3):
    """Pixels whose sub-pixels and 8 neighbours' sub-pixels all hit one material, with no depth
    edge (:data:`DEPTH_EDGE`) in any of them: at material and depth edges a pixel's value is the
    sub-pixel pattern's, which differs between the renderers by more than their noise (sgbake's
    fixed points against Mitsuba's continuous box) and is not what is compared."""
    s = sub
    d = np.asarray(depth_sub, np.float64)
    edge = ~np.isfinite(d)
    with np.errstate(invalid="ignore"):
        for axis in (0, 1):
            lo, mid, hi = (np.take(d, range(k, d.shape[axis] - 2 + k), axis=axis) for k in range(3))
            jump = ~(np.abs(hi - 2.0 * mid + lo) <= DEPTH_EDGE * mid)
            pad = [(0, 0), (0, 0)]
            pad[axis] = (1, 1)
            edge |= np.pad(jump, pad, constant_values=False)

    def per_pixel(x):
        return x.reshape(height, s, width, s).transpose(0, 2, 1, 3).reshape(height, width, s * s)

    blocks = per_pixel(mat_sub)
    smooth = ~np.any(per_pixel(edge), axis=2)
    pure = np.all(blocks == blocks[..., :1], axis=2) & (blocks[..., 0] >= 0) & smooth
    mat = np.where(pure, blocks[..., 0], -1)
    from benchmarks.render import interior_mask

    return interior_mask(mat) & pure


def compare(a, a2, b, b2, mask) -> dict:
    """Metrics of sgbake (``a``, second seed ``a2``) against Mitsuba (``b``, ``b2``) on ``mask``."""
    from sgbake.render.reference import LUMA
    from sgbake.render.tonemap import tonemap

    def rr(x, y):
        return float(np.sqrt(np.sum((x[mask] - y[mask]) ** 2) / np.sum(y[mask] ** 2)))

    out = {"pixels": int(mask.sum()),
           "mean_ratio_minus_1": float(np.sum(a[mask] @ LUMA) / np.sum(b[mask] @ LUMA) - 1.0)}
    for name, f in (("linear", lambda x: x), ("display", tonemap)):
        x, x2, y, y2 = f(a), f(a2), f(b), f(b2)
        na, nb = rr(x2, x) / np.sqrt(2.0), rr(y2, y) / np.sqrt(2.0)
        raw = rr(x, y)
        out[f"{name}_rmse"] = raw
        out[f"{name}_noise_sgbake"], out[f"{name}_noise_mitsuba"] = na, nb
        out[f"{name}_corrected"] = float(np.sqrt(max(0.0, raw * raw - na * na - nb * nb)))
    return out


# --------------------------------------------------------------------------------------------
# the scenes
# --------------------------------------------------------------------------------------------

def _scenes(mode):
    """``(name, TriangleScene, Environment, camera, (width, height))``."""
    import test_gl as T
    from render_helpers import grid_quad, scene_of, uv_sphere

    from benchmarks.render import MATERIALS
    from sgbake.render.camera import Camera
    from sgbake.render.reference import Environment, Materials

    size = 48 if mode == "quick" else 96
    env = Environment.from_latlong(T._env_pixels())
    v, n, f = uv_sphere(rings=32, segments=64)
    cam = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
    for name, m in MATERIALS.items():
        yield f"analytic sphere {name}", scene_of((v, n, f, 0), materials=Materials.single(**m)), env, cam, (size, size)
    sv, sn, sf = uv_sphere(centre=(0, 0.6, 0), radius=0.6, rings=24, segments=48)
    fv, fn, ff = grid_quad(size=4.0, cells=24)
    mats = Materials([[0.7, 0.6, 0.5], [0.5, 0.5, 0.5]], [[0, 0, 0], [0, 0, 0]], [0.5, 0.5])
    yield ("analytic sphere+floor diffuse", scene_of((sv, sn, sf, 0), (fv, fn, ff, 1), materials=mats), env,
           Camera.look_at((0.0, 1.8, 3.4), (0, 0.4, 0), fov_y_degrees=40), (size, size))
    yield from _example_scenes(mode)
    yield from _statue_scenes(mode)


def _example_scenes(mode, names=("spheres", "studio", "diffuse")):
    import subprocess

    from sgbake.render.reference import Materials, TriangleScene
    from sgbake.render.scene_input import load_inputs, reference_environment

    exe = str(Path(sys.executable).with_name("sgbake"))
    w, h = (64, 48) if mode == "quick" else (128, 96)
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            d = Path(tmp) / name
            subprocess.run([exe, "example", name, "-o", str(d), "-q"], check=True)
            inputs = load_inputs(d / "scene.usda")
            env = reference_environment(inputs)
            mats = Materials.from_preview_surfaces(inputs.materials)
            if env.suns or mats.surfaces is not None:
                continue  # a cone light or textures: not in this comparison (none of the examples has them)
            yield f"example {name}", TriangleScene.from_meshes(inputs.meshes, mats), env, inputs.camera, (w, h)


def _shared_root():
    root = Path(__file__).resolve().parents[2] / "shared" / "data"
    return root if root.is_dir() else None


def _statue_scenes(mode):
    from sgbake.io.meshes import load_mesh
    from sgbake.lighting.environment import load_environment, resample_latlong
    from sgbake.render.camera import frame_bounds
    from sgbake.render.reference import Environment, Materials, TriangleScene

    root = _shared_root()
    if root is None:
        return
    px, _ = load_environment(root / "envmaps" / "studio_small_03_1k.hdr")
    env = Environment.from_latlong(np.asarray(resample_latlong(np.asarray(px, np.float64), 256), np.float64))
    size = 48 if mode == "quick" else 96
    materials = {"diffuse": Materials.single(kd=(0.8, 0.8, 0.8)),
                 "glossy-0.5": Materials.single(kd=(0.05, 0.05, 0.05), f0=(0.9, 0.8, 0.7), roughness=0.5)}
    for stem, label in (("bun_zipper_res2", "bunny"), ("dragon_vrip_res3", "dragon")):
        path = root / "meshes" / f"{stem}.ply"
        if not path.exists():
            continue
        mesh = load_mesh(path)
        v, n, f = (np.asarray(x) for x in (mesh.positions, mesh.normals, mesh.faces))
        cam = frame_bounds(v.min(0), v.max(0), fov_y_degrees=30.0)
        for mat_name, mats in materials.items():
            if mode == "quick" and mat_name != "diffuse":
                continue
            yield (f"{label} {mat_name}", TriangleScene.from_meshes([(v, n, f, 0)], mats), env, cam, (size, size))


def run(mode: str = "quick") -> dict:
    try:
        import mitsuba  # noqa: F401
    except ImportError:
        return {"stage": "mitsuba", "title": "The reference against Mitsuba 3", "mode": mode, "rows": [],
                "notes": ["Mitsuba 3 is not installed (the `reference` extra): nothing compared."]}
    spp = 81 if mode == "quick" else 324  # squares: Mitsuba's stratified sampler, 9 or 36 per sub-pixel
    rows, checks = [], []
    for name, scene, env, cam, (w, h) in _scenes(mode):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            ours, mat_sub, depth_sub = sgbake_render(scene, env, cam, w, h, spp, 3, SUB[mode])
            ours_s = time.perf_counter() - t0
            ours2, _, _ = sgbake_render(scene, env, cam, w, h, spp, 4, SUB[mode])
            t0 = time.perf_counter()
            theirs = mitsuba_render(scene, env, cam, w, h, spp, 3, Path(tmp))
            theirs_s = time.perf_counter() - t0
            theirs2 = mitsuba_render(scene, env, cam, w, h, spp, 4, Path(tmp))
        mask = interior(mat_sub, depth_sub, w, h, SUB[mode])
        m = compare(ours, ours2, theirs, theirs2, mask)
        m.update(sgbake_seconds=ours_s, mitsuba_seconds=theirs_s, spp=spp, sub_pixels=SUB[mode] ** 2,
                 triangles=int(len(scene.faces)))
        rows.append({"setting": {"scene": name, "size": f"{w}x{h}"}, "baseline": None, "group": name,
                     "time_s": ours_s, "error": m["display_corrected"],
                     "error_name": "rel. RMSE vs Mitsuba 3 (display, noise-corrected)", "metrics": m})
        checks.append({"name": f"{name}: within 2 % of Mitsuba (display, noise-corrected)",
                       "value": m["display_corrected"], "limit": 0.02, "passed": m["display_corrected"] <= 0.02})
    table = ["| scene | mean ratio - 1 | display rel. RMSE (corrected) | linear (corrected) | noise sgbake / Mitsuba "
             "(display) | pixels |", "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        m = r["metrics"]
        table.append(f"| {r['setting']['scene']} | {100 * m['mean_ratio_minus_1']:+.2f} % | "
                     f"{100 * m['display_corrected']:.2f} % | {100 * m['linear_corrected']:.2f} % | "
                     f"{100 * m['display_noise_sgbake']:.2f} / {100 * m['display_noise_mitsuba']:.2f} % | "
                     f"{m['pixels']} |")
    return {"stage": "mitsuba", "title": "The reference against Mitsuba 3", "mode": mode, "rows": rows,
            "checks": checks, "tables": {"sgbake reference vs Mitsuba 3 direct": "\n".join(table)},
            "pareto": False,
            "notes": [f"sgbake render_reference (fresnel=False, separable masking, {SUB[mode]}^2 sub-pixels) against "
                      "Mitsuba 3 scalar_rgb direct (twosided, envmap replicated 4x4 per texel, box filter); "
                      f"{spp} samples per pixel each, two seeds; interior pixels (benchmarks/mitsuba.py)."]}


def main(argv=None):
    from benchmarks.harness import stage_main

    return stage_main(run, "sgbake's reference against Mitsuba 3", argv)


if __name__ == "__main__":
    main()
