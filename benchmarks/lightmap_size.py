"""The texel domain's lightmap side by measured interpolation error (decision 210,
``sgbake.visibility.lightmap_error``): per mesh of the Cornell box (shared meshes, through
``sgbake scene``) and of the ``diffuse``, ``studio`` and ``spheres`` examples, the bilinear
lightmap's measured error at 32^2 .. 128^2, the side the bake chooses and what the measure costs.

The images that go with the Cornell box's sides are ``benchmarks/interior.py``'s. ``python -m
benchmarks.lightmap_size [--full]`` (quick: the Cornell box and the ``diffuse`` example).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIDES = (32, 64, 128)


def _data() -> Path:
    env = os.environ.get("SGBAKE_SHARED_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


def _scenes(tmp: Path, mode: str) -> dict:
    exe = str(Path(sys.executable).with_name("sgbake"))
    scenes = {}
    obj, maps = _data() / "meshes" / "CornellBox-Original.obj", sorted((_data() / "envmaps").glob("*.hdr"))
    if obj.exists() and maps:
        subprocess.run([exe, "scene", "--env", str(maps[0]), "--mesh", str(obj), "-o", str(tmp / "cb" / "scene.usda"),
                        "-q"], check=True)
        scenes["Cornell box"] = tmp / "cb" / "scene.usda"
    for name in ("diffuse",) if mode == "quick" else ("diffuse", "studio", "spheres"):
        subprocess.run([exe, "example", name, "-o", str(tmp / name), "-q"], check=True)
        scenes[name] = tmp / name / "scene.usda"
    return scenes


def run(mode: str = "quick") -> dict:
    from sgbake.scene.read import read_scene
    from sgbake.visibility import OccluderScene
    from sgbake.visibility.lightmap_error import choose_lightmap, interpolation_error
    from sgbake.visibility.texel import default_lightmap_size

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, path in _scenes(Path(tmp), mode).items():
            scene = read_scene(path)
            meshes = [m.mesh for m in scene.meshes]
            occ = OccluderScene.build(meshes)
            for item, mesh in zip(scene.meshes, meshes):
                errors = {side: interpolation_error(occ.rays, mesh, side)[0] for side in SIDES}
                t0 = time.perf_counter()
                _, _, extras, report = choose_lightmap(occ.rays, mesh)
                seconds = time.perf_counter() - t0
                chosen = int(extras["lightmap_size"][0])
                rows.append({"setting": {"scene": label, "mesh": item.path.split("/")[-1],
                                         "faces": int(mesh.face_count),
                                         "default": default_lightmap_size(mesh.face_count), "chosen": chosen},
                             "baseline": None, "group": label, "time_s": seconds, "error": errors[chosen],
                             "error_name": "bilinear lightmap vs traced, relative RMS (worst 1 % of probes left out)",
                             "metrics": {f"error_{side}": errors[side] for side in SIDES}})
    table = ["| scene | mesh | faces | default side | " + " | ".join(f"error at {s}^2" for s in SIDES)
             + " | chosen | measure (s) |", "| --- " * (6 + len(SIDES)) + "|"]
    for r in rows:
        s, m = r["setting"], r["metrics"]
        table.append(f"| {s['scene']} | {s['mesh']} | {s['faces']} | {s['default']} | "
                     + " | ".join(f"{100 * m[f'error_{side}']:.1f} %" for side in SIDES)
                     + f" | {s['chosen']} | {r['time_s']:.2f} |")
    return {"stage": "lightmap_size", "title": "Lightmap side by measured interpolation error", "mode": mode,
            "rows": rows, "pareto": False, "tables": {"lightmap side": "\n".join(table)},
            "notes": ["error: the irradiance terms of sgbake.visibility.lightmap_error read bilinearly from the "
                      "lightmap against the same terms traced at 512 random surface points; the bound is 5 %; "
                      "measure (s): choose_lightmap's time on this (shared, loaded) machine"]}


def main(argv=None):
    from benchmarks.harness import stage_main

    return stage_main(run, "Lightmap side by measured interpolation error", argv)


if __name__ == "__main__":
    main()
