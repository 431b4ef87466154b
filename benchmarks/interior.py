"""An interior lit through one opening: the Cornell box (``CornellBox-Original.obj`` of the shared
meshes) composed by ``sgbake scene`` with a shared map (quick: the first; full: empty_warehouse_01
and pedestrian_overpass, whose skies the opening frames differently), a camera at (0, 1, 3.9)
looking into the open front, baked by ``sgbake bake`` at its defaults and at fixed lightmaps, the GL
preview against the mean of two Monte Carlo references, interior pixels (primary hit and its 8
neighbours on one material), noise-corrected. Everything runs through the CLI as a user runs it.

Inside a room the SSDF sees the sky through one window, so its visible fraction changes fast
across every wall: this is where the texel domain's lightmap resolution shows (docs/visibility.md,
"Domains"). The stage returns no rows and says so when the shared meshes are absent.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SIZE = 64
#: (label, extra ``sgbake bake`` options): the default (the side by measured interpolation error,
#: decision 210), the former default (about one texel a triangle: 32^2 here) and a finer one.
BAKES = (("default", ()), ("--lightmap-size 32", ("--lightmap-size", "32")),
         ("--lightmap-size 128", ("--lightmap-size", "128")))
#: The maps of the full mode (the quick mode takes the first shared map).
FULL_MAPS = ("empty_warehouse_01_1k.hdr", "pedestrian_overpass_1k.hdr")


def _data() -> Path:
    env = os.environ.get("SGBAKE_SHARED_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


def _place_camera(scene: Path):
    import sgbake.usd  # noqa: F401  (registers sgbake's schemas before the first stage opens)
    from pxr import Gf, Usd, UsdGeom

    stage = Usd.Stage.Open(str(scene))
    cam = UsdGeom.Camera(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Camera)))
    cam.GetPrim().GetAttribute("xformOp:transform").Set(Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, 1, 3.9)))
    cam.GetClippingRangeAttr().Set(Gf.Vec2f(0.1, 100))
    stage.Save()


def _lightmap_side(layer: Path) -> int:
    """The lightmap side the bake wrote (its SSDF samples file's ``lightmap_size``)."""
    sides = [int(np.load(f)["lightmap_size"][0]) for f in layer.parent.rglob("*.ssdf.samples.npz")]
    return max(sides) if sides else 0


def _map_rows(obj: Path, envmap: Path, bakes, spp: int) -> list:
    """The rows of one map: ``sgbake scene``, each bake, two references and the GL preview."""
    from benchmarks.render import interior_mask, primary_hits
    from sgbake.io.images import read_image
    from sgbake.render.scene_input import load_inputs

    exe = str(Path(sys.executable).with_name("sgbake"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        subprocess.run([exe, "scene", "--env", str(envmap), "--mesh", str(obj), "-o", str(d / "scene.usda"), "-q"],
                       check=True)
        _place_camera(d / "scene.usda")
        refs, mask = [], None
        for b, (label, options) in enumerate(bakes):
            t0 = time.perf_counter()
            subprocess.run([exe, "bake", str(d / "scene.usda"), "-o", str(d / f"baked{b}"), "--cache",
                            str(d / "cache"), "-q", *options], check=True)
            bake_s = time.perf_counter() - t0
            layer = d / f"baked{b}" / "scene.sgbake.usda"
            if b == 0:
                for seed in (3, 4):
                    subprocess.run([exe, "render", str(layer), "-o", str(d / f"ref{seed}.exr"), "--size", str(SIZE),
                                    "--reference", "--spp", str(spp), "--seed", str(seed), "-q"], check=True)
                    refs.append(np.asarray(read_image(d / f"ref{seed}.exr")[0][..., :3], np.float64))
                _, mat, _ = primary_hits(load_inputs(layer), SIZE, SIZE)
                mask = interior_mask(mat) & (mat >= 0)
            t1 = time.perf_counter()
            subprocess.run([exe, "render", str(layer), "-o", str(d / f"gl{b}.exr"), "--size", str(SIZE), "-q"],
                           check=True)
            render_s = time.perf_counter() - t1
            gl = np.asarray(read_image(d / f"gl{b}.exr")[0][..., :3], np.float64)[mask]
            r3, r4 = refs[0][mask], refs[1][mask]
            ref = 0.5 * (r3 + r4)
            raw2 = float(np.sum((gl - ref) ** 2) / np.sum(ref ** 2))
            noise2 = float(np.sum((r3 - r4) ** 2) / np.sum(ref ** 2)) / 4.0  # of the two seeds' mean
            rows.append({"setting": {"scene": "Cornell box", "bake": label, "map": envmap.name,
                                     "pixels": int(mask.sum()), "lightmap": _lightmap_side(layer)},
                         "baseline": None, "group": f"Cornell box, {envmap.stem}", "time_s": bake_s,
                         "error": float(np.sqrt(max(0.0, raw2 - noise2))),
                         "error_name": "rel. RMSE vs MC reference, noise-corrected",
                         "metrics": {"raw": float(np.sqrt(raw2)), "reference_noise": float(np.sqrt(noise2)),
                                     "mean_ratio": float(gl.sum() / ref.sum()), "bake_seconds": bake_s,
                                     "render_seconds": render_s}})
    return rows


def run(mode: str = "quick") -> dict:
    title = "An interior through one opening: the Cornell box"
    obj = _data() / "meshes" / "CornellBox-Original.obj"
    maps = sorted((_data() / "envmaps").glob("*.hdr"))
    if not obj.exists() or not maps:
        return {"stage": "interior", "title": title, "mode": mode, "rows": [],
                "notes": ["the shared Cornell box or maps are absent: nothing measured"]}
    spp = 128 if mode == "quick" else 512
    bakes = BAKES[:2] if mode == "quick" else BAKES
    chosen = maps[:1] if mode == "quick" else [m for m in maps if m.name in FULL_MAPS] or maps[:1]
    rows = []
    for envmap in chosen:
        rows.extend(_map_rows(obj, envmap, bakes, spp))
    return {"stage": "interior", "title": title, "mode": mode, "rows": rows, "pareto": False,
            "notes": [f"{SIZE}x{SIZE}, two references of {spp} spp (seeds 3, 4), interior pixels; time_s is the "
                      "bake's (the lighting stage is cached after the first row)"]}


def main(argv=None):
    out = run("full" if argv and "--full" in argv else "quick")
    for row in out["rows"]:
        m = row["metrics"]
        print(f"{row['setting']['map']:28s} {row['setting']['bake']:20s} {row['setting']['lightmap']:4d}^2 "
              f"error {row['error']:.4f} (raw {m['raw']:.4f}, noise {m['reference_noise']:.4f}) "
              f"mean ratio {m['mean_ratio']:.3f} bake {m['bake_seconds']:.1f} s")
    for note in out.get("notes", []):
        print(note)


if __name__ == "__main__":
    main(sys.argv[1:])
