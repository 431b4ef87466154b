"""Minified textures: the GL preview (mip-mapped, trilinear; 2 x 2 supersampled, as ``sgbake
render`` does for a textured scene, and at one sample a pixel) against the Monte Carlo reference
(level 0 over each pixel's st footprint), per pixel and on 4 x 4 block means, beside the bound
the mip filter itself sets (GL's trilinear emulated on the CPU against the pixel's box average of
the same texels, no lighting). Decision 170.

Scenes: the material test scene (``tests/scene/material_scenes.py``: a floor seen from above, its
left half textured) with a 256^2 checker of 64 cells, at 32^2, 48^2 and 96^2; and, with the shared
meshes, the cow (spot) with its 1024^2 albedo after a TINY bake, at 48^2 and 96^2, and after a
default bake at 96^2 (decision 211). Errors: relative
RMSE on interior pixels, corrected ``sqrt(max(0, err^2 - noise^2))`` with the reference's two-seed
noise. ``python -m benchmarks.minified_textures [--full]`` (quick: the checker at 32^2 and 48^2).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "render"))
sys.path.insert(0, str(ROOT / "tests" / "scene"))

#: The figures before the reference averaged over the footprint (decision 130's table, the
#: checker at 48^2 48 spp and the cow at 48^2 / 96^2), and the 32^2 run of decision 170.
PREVIOUS = {("checker", 48): 0.41, ("checker", 32): 0.54, ("cow", 48): 0.185, ("cow", 96): 0.138}


def _blocks(x, mask, k=4):
    h, w = mask.shape
    return np.array([x[i:i + k, j:j + k, :3].mean(axis=(0, 1)) for i in range(0, h - k + 1, k)
                     for j in range(0, w - k + 1, k) if mask[i:i + k, j:j + k].all()]).reshape(-1, 3)


def filter_bound(layer: Path, size: int, material: int = 0) -> tuple:
    """``(trilinear vs box, texels per pixel)`` of the diffuse texture of ``material`` at the
    pixels that hit it: GL's trilinear (2 x 2 box mips, the level from the longer st step,
    OpenGL 4.5 sec. 8.14) emulated, against 16 x 16 points over each pixel's footprint."""
    from sgbake.render.reference import Materials, TriangleScene, intersect, st_footprint
    from sgbake.render.scene_input import load_inputs
    from sgbake.render.textures import sample_bilinear

    inputs = load_inputs(layer)
    mats = Materials.from_preview_surfaces(inputs.materials)
    scene = TriangleScene.from_meshes(inputs.meshes, mats)
    o, d = inputs.camera.rays(size, size)
    hits = intersect(scene, o.reshape(-1, 3), d.reshape(-1, 3))
    sel = hits.material == material
    foot = st_footprint(scene, hits, inputs.camera, size, size)[sel]
    st = hits.st[sel]
    tex = mats.surfaces[material]["textures"]["diffuseColor"]
    vals = np.asarray(tex.values, np.float64)
    g = (np.arange(16) + 0.5) / 16 - 0.5
    box = sum(sample_bilinear(vals, st + foot[:, :, 0] * a + foot[:, :, 1] * b, tex.wrap) for a in g for b in g) / 256
    mips = [vals]
    while min(mips[-1].shape[:2]) > 1:
        v = mips[-1]
        mips.append(0.25 * (v[0::2, 0::2] + v[1::2, 0::2] + v[0::2, 1::2] + v[1::2, 1::2]))
    n = vals.shape[0]
    rho = np.maximum(np.linalg.norm(foot[:, :, 0] * n, axis=1), np.linalg.norm(foot[:, :, 1] * n, axis=1))
    lam = np.clip(np.log2(np.maximum(rho, 1e-12)), 0, len(mips) - 1)
    lo = np.floor(lam).astype(int)
    fr = lam - lo
    tri = np.zeros_like(box)
    for level in range(len(mips)):
        for which, w in ((lo == level, 1 - fr), (lo + 1 == level, fr)):
            if which.any():
                tri[which] += w[which, None] * sample_bilinear(mips[level], st[which], tex.wrap)
    return float(np.sqrt(np.sum((tri - box) ** 2) / np.sum(box ** 2))), float(np.median(rho))


def _checker_scene(root: Path) -> Path:
    from material_scenes import checker, write_png, write_textured_scene

    scene = write_textured_scene(root)
    write_png(root / "checker.png", checker(256, 64))
    return scene


def _cow_layer(root: Path, tiny: bool = True):
    from material_scenes import TINY_CLI, connect, sgbake, texture_node
    from pxr import Usd, UsdShade

    from sgbake.io.images import write_exr
    from sgbake.scene.procedural import sky_map

    src = ROOT.parent / "shared" / "data" / "meshes"
    if not (src / "spot_triangulated.obj").exists():
        return None
    shutil.copy(src / "spot_texture.png", root / "spot_texture.png")
    write_exr(root / "sky.exr", sky_map(32, 16))
    assert sgbake("scene", "--env", root / "sky.exr", "--mesh", src / "spot_triangulated.obj", "-o",
                  root / "scene.usda", "-q").exit_code == 0
    stage = Usd.Stage.Open(str(root / "scene.usda"))
    material = UsdShade.Material.Get(stage, "/World/Materials/Material")
    surface = UsdShade.Shader.Get(stage, "/World/Materials/Material/PreviewSurface")
    connect(surface, "diffuseColor", texture_node(stage, material, "Albedo", "./spot_texture.png"))
    stage.GetRootLayer().Save()
    res = sgbake("bake", root / "scene.usda", "-o", root / "out", "-q", *(TINY_CLI if tiny else ()))
    assert res.exit_code == 0, res.output
    return root / "out" / "scene.sgbake.usda"


def _one_sample(scene: Path, out: Path, size: int, reference, mask) -> float:
    """The preview at one sample a pixel (``--supersample 1``) against ``reference`` on ``mask``:
    relative RMSE per pixel, before the noise correction."""
    from material_scenes import sgbake

    from sgbake.io.images import read_image

    res = sgbake("render", scene, "-o", out / "gl1.exr", "--size", size, "--supersample", "1", "-q")
    assert res.exit_code == 0, res.output
    a = read_image(out / "gl1.exr")[0]
    return float(np.sqrt(np.sum((a[mask, :3] - reference[mask, :3]) ** 2) / np.sum(reference[mask, :3] ** 2)))


def run(mode: str = "quick") -> dict:
    from test_textures import _compare

    cases = [("checker", 32, 32), ("checker", 48, 256)]
    if mode == "full":
        cases += [("checker", 96, 128), ("cow", 48, 256), ("cow", 96, 256), ("cow, default bake", 96, 256)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scenes = {"checker": _checker_scene(tmp / "checker")}
        if mode == "full":
            (tmp / "cow").mkdir()
            scenes["cow"] = _cow_layer(tmp / "cow")
            (tmp / "cow-default").mkdir()
            scenes["cow, default bake"] = _cow_layer(tmp / "cow-default", tiny=False)
        for name, size, spp in cases:
            scene = scenes.get(name)
            if scene is None:
                continue
            out = tmp / f"{name}{size}"
            out.mkdir()
            t0 = time.perf_counter()
            err, noise, (a, b, mask) = _compare(scene, out, size=size, spp=spp, cover=0.05)
            seconds = time.perf_counter() - t0
            one = _one_sample(scene, out, size, b, mask)
            textured = mask.copy()
            if name == "checker":
                textured[:, size // 2:] = False  # the checkered half
            ba, bb = _blocks(a, textured), _blocks(b, textured)
            bound, texels = filter_bound(scene, size)
            corrected = float(np.sqrt(max(0.0, err * err - noise * noise)))
            rows.append({"setting": {"scene": name, "size": size, "spp": spp}, "baseline": None,
                         "group": f"{name} {size}", "time_s": seconds, "error": corrected,
                         "error_name": "preview vs reference per pixel, noise-corrected",
                         "metrics": {"per_pixel": err, "reference_noise": noise, "pixels": int(mask.sum()),
                                     "blocks_4x4": float(np.sqrt(np.sum((ba - bb) ** 2) / np.sum(bb ** 2))),
                                     "one_sample_per_pixel": float(np.sqrt(max(0.0, one * one - noise * noise))),
                                     "trilinear_vs_box_bound": bound, "texels_per_pixel": texels,
                                     "previous_per_pixel": PREVIOUS.get((name, size))}})
    table = ["| scene | size | spp | per pixel, corrected (2 x 2 supersampled) | one sample a pixel | noise | "
             "4x4 blocks | mip filter bound (emulated) | texels a pixel | previous (reference at pixel centres) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        s, m = r["setting"], r["metrics"]
        prev = "—" if m["previous_per_pixel"] is None else f"{100 * m['previous_per_pixel']:.1f} %"
        table.append(f"| {s['scene']} | {s['size']}² | {s['spp']} | {100 * r['error']:.1f} % | "
                     f"{100 * m['one_sample_per_pixel']:.1f} % | "
                     f"{100 * m['reference_noise']:.1f} % | {100 * m['blocks_4x4']:.1f} % | "
                     f"{100 * m['trilinear_vs_box_bound']:.1f} % | {m['texels_per_pixel']:.1f} | {prev} |")
    return {"stage": "minified_textures", "title": "Minified textures: preview against reference", "mode": mode,
            "rows": rows, "pareto": False, "tables": {"minified textures": "\n".join(table)},
            "notes": ["The bound is the texture alone (no lighting): GL's trilinear emulated against the pixel's "
                      "box; the images include the untextured half (checker) or the TINY bake's visibility "
                      "(cow: 5.7 % untextured at 96^2). Decision 170."]}


def main(argv=None):
    from benchmarks.harness import stage_main

    return stage_main(run, "Minified textures: preview against reference", argv)


if __name__ == "__main__":
    main()
