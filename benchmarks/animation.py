"""The animated example end to end: bake once, render frames, judge each against its own Monte Carlo
reference of the true posed meshes.

    python -m benchmarks.animation [--full]

``sgbake example dynamic`` (an orbiting GGX sphere whose shadow sweeps the floor and a static
block, a UsdSkel-skinned arm bending) is baked once through the CLI (:data:`BAKE`), then rendered
at :data:`MODES`' times with ``sgbake render --frames`` three ways, all through the CLI as a user
runs them: the GL preview, the GL preview with ``--no-occluders`` (the moving prims' spheres left
out: the baseline, so the spheres' gain is a number) and the reference (``--reference``, two
seeds, for the noise correction).

Errors follow the render benchmark (benchmarks/render.py): relative RMSE over interior pixels
(the primary hit at the pixel and its 8 neighbours on one material, from Embree rays against the
meshes posed at that time), noise-corrected ``sqrt(max(0, rmse^2 - noise^2))`` with ``noise`` the
two reference seeds' difference over sqrt(2); per class: glossy (the orbiter), diffuse (floor,
block, arm), and the moving shadow on its own: floor and block pixels from which any of
:data:`SUN_RAYS` rays inside the sun's disk hits the posed orbiter (its umbra and penumbra).

Writes ``plots/animation_frames.png`` (quick: ``animation_frames_quick.png``), the contact sheet
of the timing frames.

Times: the bake; the GL preview per frame at :data:`MODES`' ``timing_size`` (median of the frames
after the first, whose time holds the shader compile; llvmpipe, and a GPU whenever one is lent:
recorded, never depended on); the reference per frame at the error size.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: The bake: 32 lighting lobes (the default lobe search ends at 256 on this map, and each lobe
#: asks every sphere, docs/decisions/031) and 16 spheres a moving prim.
BAKE = ["--lobes", "32", "--occluder-spheres", "16"]
MODES = {
    "quick": {"detail": 0.25, "size": (64, 48), "spp": 16, "frames": "1:25:24", "timing_size": 128,
              "timing_frames": "1:25:24",
              "bake": ["--lobes", "8", "--occluder-spheres", "8", "--ssdf-resolution", "16"]},
    "full": {"detail": 1.0, "size": (192, 128), "spp": 256, "frames": "1:37:12", "timing_size": 512,
             "timing_frames": "1:13:12", "bake": BAKE},
}
#: Shadow rays per pixel inside the sun's disk for the moving-shadow mask.
SUN_RAYS = 16


def _sgbake(*args, json_out=True):
    exe = str(Path(sys.executable).with_name("sgbake"))
    done = subprocess.run([exe, *map(str, args), *(["--json"] if json_out else []), "-q"],
                          check=True, capture_output=True, text=True)
    return json.loads(done.stdout) if json_out else None


def _frames(pattern: Path, times):
    from sgbake.io.images import read_image

    return [np.asarray(read_image(str(pattern).replace("####", f"{int(t):04d}"))[0][..., :3], np.float64)
            for t in times]


def _sun_cone(rng, n):
    """``n`` directions uniformly inside the example's sun disk."""
    from sgbake.scene.examples import DYNAMIC_SUN
    from sgbake.scene.procedural import sky_map

    radius = np.radians(sky_map.__kwdefaults__["sun_radius_degrees"])
    axis = np.asarray(DYNAMIC_SUN, np.float64) / np.linalg.norm(DYNAMIC_SUN)
    a = np.cross(axis, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(axis, a)
    cos_t = 1.0 - rng.random(n) * (1.0 - np.cos(radius))
    phi = rng.random(n) * 2.0 * np.pi
    sin_t = np.sqrt(1.0 - cos_t ** 2)
    return cos_t[:, None] * axis + sin_t[:, None] * (np.cos(phi)[:, None] * a + np.sin(phi)[:, None] * b)


def _masks(baked, t, size, rng):
    """``(interior, material index per pixel, shadow mask, material records)`` at time ``t``."""
    from benchmarks.render import interior_mask, primary_hits

    from sgbake.render.reference import Materials, TriangleScene, intersect
    from sgbake.render.scene_input import load_inputs, pose_inputs

    w, h = size
    inputs = pose_inputs(load_inputs(baked), t)
    hits, mat, params = primary_hits(inputs, w, h)
    mat = mat.reshape(-1)
    mats = Materials([p[0] for p in params], [p[1] for p in params], [p[2] for p in params])
    # the orbiter alone, posed: the caster of the moving shadow
    names = [m.path for m in inputs.poser.scene.meshes]
    orbiter = [k for k, n in enumerate(names) if n.endswith("/Orbiter")][0]
    caster = TriangleScene.from_meshes([inputs.meshes[orbiter]], mats)
    receivers = np.flatnonzero(hits.mask)
    shadow = np.zeros(w * h, bool)
    receiving = np.isin(hits.material, [inputs.meshes[k][3] for k, n in enumerate(names)
                                        if n.endswith(("/Floor", "/Block"))])
    points = hits.points[receiving] + 1e-4 * hits.geometric_normals[receiving]
    cone = _sun_cone(rng, SUN_RAYS)
    blocked = np.zeros(len(points), bool)
    for d in cone:
        blocked |= intersect(caster, points, np.broadcast_to(d, points.shape)).mask
    shadow[receivers[receiving][blocked]] = True
    orbiter_material = inputs.meshes[orbiter][3]
    return interior_mask(mat.reshape(h, w)), mat.reshape(h, w), shadow.reshape(h, w), orbiter_material


def _error(image, ref3, ref4, sel):
    if sel.sum() < 10:
        return None
    a, r3, r4 = image[sel], ref3[sel], ref4[sel]
    denominator = max(float(np.sum(r3 ** 2)), 1e-30)
    rmse = float(np.sqrt(np.sum((a - r3) ** 2) / denominator))
    noise = float(np.sqrt(np.sum((r4 - r3) ** 2) / denominator) / np.sqrt(2.0))
    return {"error": float(np.sqrt(max(0.0, rmse ** 2 - noise ** 2))), "rmse": rmse, "noise": noise,
            "pixels": int(sel.sum())}


def _render_all(d, baked, cfg):
    """The GL frames (with and without spheres), the two reference seeds and the timing frames."""
    w, h = cfg["size"]
    out = {}
    for key, extra in (("gl", []), ("bare", ["--no-occluders"]),
                       ("ref3", ["--reference", "--spp", cfg["spp"], "--seed", 3]),
                       ("ref4", ["--reference", "--spp", cfg["spp"], "--seed", 4])):
        summary = _sgbake("render", baked, "-o", d / f"{key}.####.exr", "--frames", cfg["frames"],
                          "--size", f"{w}x{h}", *extra)
        out[key] = summary["frames"]
    side = cfg["timing_size"]
    summary = _sgbake("render", baked, "-o", d / "timing.####.exr", "--frames", cfg["timing_frames"],
                      "--size", f"{side}x{side}", "--contact-sheet", d / "sheet.png")
    out["timing"] = summary["frames"]
    summary = _sgbake("render", baked, "-o", d / "timing-bare.####.exr", "--frames", cfg["timing_frames"],
                      "--size", f"{side}x{side}", "--no-occluders")
    out["timing_bare"] = summary["frames"]
    return out


def run(mode: str = "quick") -> dict:
    from benchmarks.harness import partial

    cfg = MODES["full" if mode == "full" else "quick"]
    load_start = os.getloadavg()
    rng = np.random.default_rng(5)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        _sgbake("example", "dynamic", "-o", d / "scene", "--detail", cfg["detail"], json_out=False)
        t0 = time.perf_counter()
        bake = _sgbake("bake", d / "scene" / "scene.usda", "-o", d / "baked", *cfg["bake"])
        bake_s = time.perf_counter() - t0
        baked = d / "baked" / "scene.sgbake.usda"
        frames = _render_all(d, baked, cfg)
        times = [f["time"] for f in frames["gl"]]
        images = {key: _frames(d / f"{key}.####.exr", times) for key in ("gl", "bare", "ref3", "ref4")}
        per_frame = _frame_errors(baked, times, images, cfg, rng)
        sheet = d / "sheet.png"
        plots = Path(__file__).resolve().parent / "plots"
        plots.mkdir(exist_ok=True)
        if sheet.exists():
            # quick runs keep their own file, so they never overwrite the full run's sheet
            name = "animation_frames.png" if mode == "full" else "animation_frames_quick.png"
            (plots / name).write_bytes(sheet.read_bytes())
    gl_frame = [f["seconds"] for f in frames["timing"][1:]] or [frames["timing"][0]["seconds"]]
    bare_frame = [f["seconds"] for f in frames["timing_bare"][1:]] or [frames["timing_bare"][0]["seconds"]]
    ref_frame = [f["seconds"] for f in frames["ref3"]]
    rows = _rows(per_frame, cfg, float(np.median(gl_frame)), float(np.median(ref_frame)))
    load_end = os.getloadavg()
    notes = [
        f"bake once {bake_s:.1f} s ({' '.join(cfg['bake'])}; stages {sum(1 for s in bake.get('plan', []) if s.get('action') == 'bake')} baked); "
        f"GL preview {np.median(gl_frame):.2f} s a frame at {cfg['timing_size']}^2 on llvmpipe (median of "
        f"{len(gl_frame)} frames after the first; the first, with the shader compile, {frames['timing'][0]['seconds']:.1f} s), "
        f"{np.median(bare_frame):.2f} s with --no-occluders ({np.median(gl_frame) / np.median(bare_frame):.1f}x: the "
        f"occluder loop, every lobe against every sphere above the horizon, docs/decisions/031); "
        f"reference {np.median(ref_frame):.1f} s a frame at {cfg['size'][0]}x{cfg['size'][1]}, {cfg['spp']} spp; "
        "no GPU measured (none lent)",
        f"times {', '.join(f'{t:g}' for t in times)}; detail {cfg['detail']}; moving-shadow mask: floor and block "
        f"pixels with any of {SUN_RAYS} sun-disk rays blocked by the posed orbiter",
        f"load average {load_start[0]:.1f} at start, {load_end[0]:.1f} at end ({os.cpu_count()} CPUs)",
    ]
    result = {"stage": "animation", "title": "Animated example: bake once, frames against per-frame references",
              "rows": rows, "notes": notes, "tables": {"frames": _table(per_frame)},
              "checks": _checks(per_frame, mode), "per_frame": per_frame,
              "seconds": {"bake": bake_s, "gl_frame": float(np.median(gl_frame)),
                          "gl_frame_without_occluders": float(np.median(bare_frame)),
                          "gl_first_frame": frames["timing"][0]["seconds"], "reference_frame": float(np.median(ref_frame))}}
    partial(result)
    return result


def _frame_errors(baked, times, images, cfg, rng):
    out = []
    for i, t in enumerate(times):
        interior, mat, shadow, orbiter = _masks(baked, t, cfg["size"], rng)
        classes = {"glossy (orbiter)": interior & (mat == orbiter),
                   "diffuse (floor, block, arm)": interior & (mat >= 0) & (mat != orbiter),
                   "moving shadow (floor, block)": interior & shadow}
        entry = {"time": t}
        for name, sel in classes.items():
            entry[name] = {key: _error(images[key][i], images["ref3"][i], images["ref4"][i], sel)
                           for key in ("gl", "bare")}
        out.append(entry)
    return out


def _rows(per_frame, cfg, gl_s, ref_s):
    rows = []
    for entry in per_frame:
        for cls, by in entry.items():
            if cls == "time":
                continue
            for key, label in (("gl", None), ("bare", "moving occluders ignored")):
                e = by[key]
                if e is None:
                    continue
                rows.append({"setting": {"time": entry["time"], "class": cls, "spheres": key == "gl"},
                             "group": f"t={entry['time']:g} {cls}", "baseline": label, "time_s": gl_s,
                             "error": e["error"], "error_name": "rel. RMSE vs MC reference, noise-corrected",
                             "metrics": dict(e, reference_seconds=ref_s, size=list(cfg["size"]))})
    return rows


def _table(per_frame):
    lines = ["| time | class | with spheres | spheres ignored | pixels |", "| --- | --- | --- | --- | --- |"]
    for entry in per_frame:
        for cls, by in entry.items():
            if cls == "time" or by["gl"] is None:
                continue
            lines.append(f"| {entry['time']:g} | {cls} | {by['gl']['error']:.4f} | {by['bare']['error']:.4f} | "
                         f"{by['gl']['pixels']} |")
    return "\n".join(lines)


def _checks(per_frame, mode):
    limits = {"glossy (orbiter)": 0.05, "diffuse (floor, block, arm)": 0.03}
    checks = []
    for entry in per_frame:
        for cls, limit in limits.items():
            e = entry[cls]["gl"]
            if e is not None:
                checks.append({"name": f"t={entry['time']:g} {cls} within {limit:.0%} of the reference ({mode})",
                               "value": e["error"], "limit": limit, "passed": bool(e["error"] <= limit)})
    return checks


def main(argv=None) -> int:
    from benchmarks.harness import stage_main

    return stage_main(run, "The animated example: bake once, frames against per-frame references.", argv,
                      full_help="detail 1, 4 frames at 192x128 and 256 spp, timing at 512^2")


if __name__ == "__main__":
    sys.exit(main())
