"""Instancing and many small meshes: bake time, published bytes and image error of a floor with
N eight-vertex boxes, each box baked as its own mesh (today's bake) against the boxes as instances
of one prototype (docs/decisions/006-instancing.md).

    python -m benchmarks.instancing [--full]

The scene (issue #26's) is written with plain ``pxr`` (:func:`write_box_field`): an 8 x 8 floor
(4 vertices), N boxes of side :data:`BOX` on a square grid, each a Mesh of 8 points in its own
frame under an Xform that places and turns it, one diffuse UsdPreviewSurface, a procedural sky
with a sun, a camera looking down at the grid. The instanced variant is the same file, read by
:func:`sgbake.scene.read.read_scene` and given every box the prototype key and own-frame mesh an
instance of one prototype gets from the reader (:func:`as_instances`), then baked by
:func:`sgbake.scene.bake.bake_scene`.

Per row: the bake (fresh output folder, in-process, ``-j 1``), the published assets' bytes and
the output folder's bytes with its cache (each inode once, what ``du`` counts), and the GL
preview's relative RMSE against the Monte Carlo reference (``sgbake render`` / ``--reference``,
two seeds for the noise correction, interior pixels of the boxes and of the floor, as
benchmarks/render.py).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: Box side and floor side (scene units); the grid spans 6 x 6 of the floor.
BOX = 0.3
FLOOR = 8.0
#: Floor quads per side: vertices dense enough for the planner's occlusion pretest (at the
#: vertices, 8 x 8 directions) to see the boxes, so the floor gets its contact shadows.
FLOOR_DIVISIONS = 16
#: Lighting lobes of every bake (the same in every variant: the fit is a fixed cost).
LOBES = 16
VARIANTS = ("per-mesh", "small", "instanced")
#: Boxes of the warm-up bake (a crowded scene: every code path of the timed bakes).
CROWD = 40
MODES = {
    "quick": {"counts": (16, 100), "size": (96, 72), "spp": 16, "ssdf": 16},
    "full": {"counts": (16, 100, 256), "size": (128, 96), "spp": 32, "ssdf": 48},
}

_CUBE_FACES = [(1, 3, 2, 0), (6, 7, 5, 4), (4, 5, 1, 0), (3, 7, 6, 2), (2, 6, 4, 0), (5, 7, 3, 1)]  # outward, CCW


def write_box_field(folder, count: int, *, seed: int = 7) -> Path:
    """Write ``folder/scene.usda`` (and its sky map): the floor and ``count`` boxes (plain pxr)."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade

    from sgbake.io.images import write_exr
    from sgbake.scene.procedural import sky_map

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_exr(folder / "sky.exr", np.asarray(sky_map(128, 64), np.float32), {})
    stage = Usd.Stage.CreateNew(str(folder / "scene.usda"))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/World").GetPrim())
    dome = UsdLux.DomeLight.Define(stage, "/World/Lights/Environment")
    dome.CreateTextureFileAttr(Sdf.AssetPath("./sky.exr"))
    dome.CreateTextureFormatAttr(UsdLux.Tokens.latlong)
    material = UsdShade.Material.Define(stage, "/World/Materials/Grey")
    shader = UsdShade.Shader.Define(stage, "/World/Materials/Grey/PreviewSurface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.6, 0.6, 0.6))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(1.0)
    shader.CreateInput("useSpecularWorkflow", Sdf.ValueTypeNames.Int).Set(1)
    shader.CreateInput("specularColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.0, 0.0, 0.0))  # diffuse only
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    floor = UsdGeom.Mesh.Define(stage, "/World/Floor")
    t = np.linspace(-FLOOR / 2, FLOOR / 2, FLOOR_DIVISIONS + 1)
    floor.CreatePointsAttr([(float(x), 0.0, float(z)) for z in t for x in t])
    n = FLOOR_DIVISIONS + 1
    floor.CreateFaceVertexCountsAttr([4] * FLOOR_DIVISIONS ** 2)
    floor.CreateFaceVertexIndicesAttr([v for i in range(FLOOR_DIVISIONS) for j in range(FLOOR_DIVISIONS)
                                       for v in (i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1)])
    UsdShade.MaterialBindingAPI.Apply(floor.GetPrim()).Bind(material)
    side = int(np.ceil(np.sqrt(count)))
    pitch = 6.0 / side
    rng = np.random.default_rng(seed)
    cube = [(x * BOX - BOX / 2, y * BOX, z * BOX - BOX / 2) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    for k in range(count):
        i, j = divmod(k, side)
        xf = UsdGeom.Xform.Define(stage, f"/World/Boxes/Box_{k:04d}")
        xf.AddTranslateOp().Set(Gf.Vec3d(-3.0 + pitch * (j + 0.5), 0.0, -3.0 + pitch * (i + 0.5)))
        xf.AddRotateYOp().Set(float(rng.uniform(0.0, 90.0)))
        mesh = UsdGeom.Mesh.Define(stage, f"/World/Boxes/Box_{k:04d}/Geom")
        mesh.CreatePointsAttr(cube)
        mesh.CreateFaceVertexCountsAttr([4] * 6)
        mesh.CreateFaceVertexIndicesAttr([v for f in _CUBE_FACES for v in f])
        UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)
    camera = UsdGeom.Camera.Define(stage, "/World/Camera")
    eye, target = Gf.Vec3d(0.0, 5.5, 6.5), Gf.Vec3d(0.0, 0.0, 0.3)
    look = Gf.Matrix4d().SetLookAt(eye, target, Gf.Vec3d(0, 1, 0)).GetInverse()
    camera.AddTransformOp().Set(look)
    camera.CreateFocalLengthAttr(24.0)
    camera.CreateClippingRangeAttr(Gf.Vec2f(0.05, 100.0))
    stage.GetRootLayer().Save()
    return folder / "scene.usda"


def as_instances(scene, prototype: str = "/World/Prototypes/Box"):
    """``scene`` with every box an instance of one prototype, as the reader gives an instance:
    ``prototype`` the shared key, ``rest`` the box in its own frame (the points as authored)."""
    import dataclasses

    from sgbake.io.meshes import mesh_from_usd
    from sgbake.usd.layer import open_stage

    stage = open_stage(scene.path)
    meshes = []
    rest = None
    for item in scene.meshes:
        if "/Boxes/" in item.path:
            if rest is None:  # every box's authored points are the same: one prototype mesh
                rest = mesh_from_usd(stage.GetPrimAtPath(item.path), local=True)
            item = item._replace(prototype=prototype, rest=rest)
        meshes.append(item)
    return dataclasses.replace(scene, meshes=meshes)


#: The stage cache's folder in a bake's output folder (sgbake.scene.bake.CACHE).
CACHE_FOLDER = ".sgbake-cache"


def _du(folder: Path, skip: str | None = None) -> int:
    """Bytes of the files under ``folder``, each inode once (what ``du`` counts), leaving out
    the top-level entry named ``skip``."""
    seen = {}
    for p in folder.rglob("*"):
        if skip is not None and p.relative_to(folder).parts[0] == skip:
            continue
        if p.is_file():
            st = p.stat()
            seen[(st.st_dev, st.st_ino)] = st.st_size
    return sum(seen.values())


def _sgbake(*args):
    exe = str(Path(sys.executable).with_name("sgbake"))
    done = subprocess.run([exe, *map(str, args), "--json", "-q"], check=True, capture_output=True, text=True)
    return json.loads(done.stdout)


def bake_variant(scene_path, out, variant: str, ssdf: int) -> dict:
    """Bake one variant into ``out``: ``per-mesh`` (each box its own 32^2 lightmap, today's
    bake), ``small`` (the default: a crowded scene's small meshes get small lightmaps and share
    tasks) or ``instanced`` (:func:`as_instances`); seconds, bytes, stages."""
    from sgbake.scene.bake import bake_scene
    from sgbake.scene.plan import BakeOptions
    from sgbake.scene.read import read_scene

    scene = read_scene(scene_path)
    if variant == "instanced":
        scene = as_instances(scene)
    # "per-mesh": every box its own 32^2 lightmap, the per-mesh default before crowded scenes had
    # their own (the floor's default is 32 too, so only the boxes differ between the variants).
    options = BakeOptions(lobes=LOBES, ssdf_resolution=ssdf, lightmap_size=32 if variant == "per-mesh" else None)
    t0 = time.perf_counter()
    report = bake_scene(scene_path, out, options, jobs=1, scene=scene)
    seconds = time.perf_counter() - t0
    summary = report.summary()
    layer_bytes = report.layer.stat().st_size
    # published: every file of the folder but the stage cache (the assets, the layer and the
    # engine manifest beside it, 1.7 KB a mesh); the folder: those and the cache, each inode once
    published = _du(out, skip=CACHE_FOLDER)
    return {"seconds": seconds, "assets_bytes": _du(out / "assets"), "folder_bytes": _du(out),
            "published_bytes": published, "layer_bytes": layer_bytes,
            "stages_run": len(report.ran), "layer": str(report.layer),
            "stage_seconds": {k: round(v, 2) for k, v in report.stage_timings.items()},
            "timings": {k: round(v, 2) for k, v in report.timings.items()},
            "shared": sorted({s["reason"] for s in summary["stages"] if "shared by" in s["reason"]})}


def time_small(folder: Path, counts=(16, 256), rounds: int = 3, ssdf: int = 48) -> dict:
    """The ``small`` bake (the default; ``--lobes 16``, so the lobe fit is a small fixed cost)
    of each box count, ``rounds`` times, interleaved (16, 256, 16, 256, ...) so that the shared
    machine's load falls on both alike; ``{count: {"median_s", "seconds", "phases"}}`` with the
    bake's own phase timings (read, plan, stages, publish) of the median round."""
    scenes = {n: write_box_field(folder / f"timing-{n}", n) for n in counts}
    runs = {n: [] for n in counts}
    for r in range(rounds):
        for n in counts:
            out = folder / f"timing-{n}-out-{r}"
            runs[n].append(bake_variant(scenes[n], out, "small", ssdf))
            shutil.rmtree(out, ignore_errors=True)
    result = {}
    for n, rows in runs.items():
        order = sorted(range(len(rows)), key=lambda k: rows[k]["seconds"])
        mid = rows[order[len(rows) // 2]]
        result[n] = {"median_s": mid["seconds"], "seconds": [round(b["seconds"], 2) for b in rows],
                     "phases": mid["timings"], "kb_per_box": mid["assets_bytes"] / 1e3 / n}
    return result


def image_error(layer, cfg, folder: Path) -> dict:
    """Relative RMSE of the GL preview against the reference, noise-corrected, over interior
    pixels of the boxes and the floor (benchmarks/render.py's mask)."""
    from benchmarks.render import interior_mask, primary_hits

    from sgbake.io.images import read_image
    from sgbake.render.scene_input import load_inputs

    w, h = cfg["size"]
    images = {}
    for key, extra in (("gl", []), ("ref3", ["--reference", "--spp", cfg["spp"], "--seed", 3]),
                       ("ref4", ["--reference", "--spp", cfg["spp"], "--seed", 4])):
        _sgbake("render", layer, "-o", folder / f"{key}.exr", "--size", f"{w}x{h}", *extra)
        images[key] = np.asarray(read_image(folder / f"{key}.exr")[0][..., :3], np.float64)
    inputs = load_inputs(layer)
    hits, mat, _ = primary_hits(inputs, w, h)
    height = np.full(w * h, -1.0)
    height[hits.mask] = hits.points[:, 1]
    # one material: boxes and floor told apart by the hit's height (the floor is y = 0)
    part = np.where(height.reshape(h, w) > 1e-3, 1, np.where(mat >= 0, 0, -1))
    interior = interior_mask(part)
    out = {}
    for name, sel in (("all", interior & (part >= 0)), ("boxes", interior & (part == 1)),
                      ("floor", interior & (part == 0))):
        a, r3, r4 = images["gl"][sel], images["ref3"][sel], images["ref4"][sel]
        den = max(float(np.sum(r3 ** 2)), 1e-30)
        rmse = float(np.sqrt(np.sum((a - r3) ** 2) / den))
        noise = float(np.sqrt(np.sum((r4 - r3) ** 2) / den) / np.sqrt(2.0))
        out[name] = {"error": float(np.sqrt(max(0.0, rmse ** 2 - noise ** 2))), "rmse": rmse, "noise": noise,
                     "pixels": int(sel.sum())}
    return dict(out["all"], boxes=out["boxes"], floor=out["floor"])


def run(mode: str = "quick") -> dict:
    from benchmarks.harness import partial

    cfg = MODES["full" if mode == "full" else "quick"]
    load_start = os.getloadavg()
    rows, table = [], ["| boxes | bake | seconds | stages run | assets KB | KB per box | folder / assets | "
                       "folder / published | error | boxes | floor | noise |",
                       "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        # numba compiles each kernel at its first call: one crowded bake first, not timed
        bake_variant(write_box_field(d / "warm", CROWD), d / "warm-out", "small", cfg["ssdf"])
        for count in cfg["counts"]:
            scene = write_box_field(d / f"scene-{count}", count)
            for variant in VARIANTS:
                out = d / f"baked-{count}-{variant}"
                b = bake_variant(scene, out, variant, cfg["ssdf"])
                e = image_error(Path(b["layer"]), cfg, out)
                metrics = dict(b, **e, count=count, load=os.getloadavg()[0])
                rows.append({"setting": {"boxes": count, "bake": variant}, "group": f"{count} boxes",
                             "baseline": "each box its own mesh" if variant == "per-mesh" else None,
                             "time_s": b["seconds"], "error": e["error"],
                             "error_name": "rel. RMSE vs MC reference, noise-corrected", "metrics": metrics})
                table.append(f"| {count} | {variant} | {b['seconds']:.1f} | {b['stages_run']} | "
                             f"{b['assets_bytes'] / 1e3:.0f} | {b['assets_bytes'] / 1e3 / count:.1f} | "
                             f"{b['folder_bytes'] / max(b['assets_bytes'], 1):.3f} | "
                             f"{b['folder_bytes'] / b['published_bytes']:.3f} | {e['error']:.4f} | "
                             f"{e['boxes']['error']:.4f} | {e['floor']['error']:.4f} | {e['noise']:.4f} |")
                partial({"stage": "instancing", "rows": rows})
        timing = time_small(d, (cfg["counts"][0], cfg["counts"][-1]), 3, cfg["ssdf"])
    load_end = os.getloadavg()
    notes = [f"load average {load_start[0]:.1f} at start, {load_end[0]:.1f} at end ({os.cpu_count()} CPUs); "
             f"--lobes 16 --ssdf-resolution {cfg['ssdf']}, renders {cfg['size'][0]}x{cfg['size'][1]}, "
             f"reference {cfg['spp']} spp x 2 seeds",
             "shared work: " + "; ".join(sorted({r for row in rows for r in row["metrics"]["shared"]})),
             "small bake, 3 interleaved rounds: " + "; ".join(
                 f"{n} boxes median {t['median_s']:.1f} s (rounds {t['seconds']}; phases {t['phases']})"
                 for n, t in timing.items())]
    small_n, big_n = min(timing), max(timing)
    ratio = timing[big_n]["median_s"] / timing[small_n]["median_s"]
    checks = _checks(rows) + [{"name": f"small: {big_n} boxes within 1.5x the time of {small_n} (medians of 3 "
                                       f"interleaved rounds)", "value": ratio, "limit": 1.5,
                               "passed": bool(ratio <= 1.5)}]
    return {"stage": "instancing", "title": "Instancing and many small meshes: bake time, bytes, image error",
            "rows": rows, "notes": notes, "tables": {"boxes": "\n".join(table)}, "checks": checks}


def _checks(rows) -> list:
    """Issue #26's bounds: the folder with its cache at most 1.2x what it publishes; 256 small
    meshes in at most 1.5x the time of 16, at most 50 KB of assets each, with the boxes' image
    error at most the per-mesh bake's."""
    out = []
    by = {(r["metrics"]["count"], r["setting"]["bake"]): r["metrics"] for r in rows}
    for (count, variant), m in sorted(by.items()):
        out.append({"name": f"{count} boxes {variant}: folder with cache <= 1.2x what it publishes",
                     "value": m["folder_bytes"] / m["published_bytes"], "limit": 1.2,
                     "passed": bool(m["folder_bytes"] <= 1.2 * m["published_bytes"])})
    big, small = max(c for c, _ in by), min(c for c, _ in by)
    if big > small:
        for variant in ("small", "instanced"):
            ratio = by[(big, variant)]["seconds"] / by[(small, variant)]["seconds"]
            out.append({"name": f"{variant}: {big} boxes within 1.5x the time of {small}", "value": ratio,
                        "limit": 1.5, "passed": bool(ratio <= 1.5)})
        m = by[(big, "small")]
        kb = m["assets_bytes"] / 1e3 / big
        out.append({"name": f"small: at most 50 KB of assets per box ({big} boxes)", "value": kb, "limit": 50.0,
                    "passed": bool(kb <= 50.0)})
    for (count, variant), m in sorted(by.items()):
        if variant != "per-mesh":
            ref = by[(count, "per-mesh")]["boxes"]["error"]
            out.append({"name": f"{count} boxes {variant}: boxes' error <= per-mesh's ({ref:.4f})",
                         "value": m["boxes"]["error"], "limit": ref, "passed": bool(m["boxes"]["error"] <= ref)})
    return out


def main(argv=None) -> int:
    from benchmarks.harness import stage_main

    return stage_main(run, "Instancing and many small meshes: bake time, bytes, image error.", argv,
                      full_help="16, 64, 100 and 256 boxes, renders at 160x120, 64 spp")


if __name__ == "__main__":
    sys.exit(main())
