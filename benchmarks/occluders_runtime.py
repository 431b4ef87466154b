"""What dynamic sphere occluders cost at run time: frame time of ``sgShade`` with
``SGBAKE_SHADE_OCCLUDERS`` (``runtime_glsl/sgbake/occluders.glsl``) on Mesa llvmpipe.

The scene is the render benchmark's frame-time scene (``benchmarks/render.py``: the analytic
environment, K = 2 lobes and a 7-level chain; a 16k-triangle unit sphere, GGX roughness 0.3 with
J = 3 lobes, the same camera), drawn by ``sgbake.render.gl.GLRenderer`` through the example shader:

* ``static``: the program without ``SGBAKE_SHADE_OCCLUDERS`` (occluders compiled out);
* ``occluders, 0 spheres``: the occluder program with an empty block (the loop's fixed cost);
* ``occluders, 16 / 64 spheres``: spheres of radius 0.18 on a shell of radius 1.45 about the
  sphere's centre (Fibonacci directions), so that every shading point has spheres above its
  horizon and inside its lobes' extent (the metric ``kept_per_point`` counts the spheres above
  each visible point's horizon plane, the cull ``lobe_visibility``'s ``normals`` applies);
* ``split-sum baseline``: ``benchmarks.render.BASELINE_FRAG`` (Karis 2013 / 2014), the same draw loop.

Every shader is timed in each of several rounds (interleaved, so that a change of the machine's
load hits all of them alike); a row's ``time_s`` is the median over the rounds of one frame's
GPU-side time (``timing_frames=1``, after one untimed frame of the same size), and its metrics give the ratios to the
static shader and to the split-sum baseline. Timings come from a shared 2-core machine: compare
within one run; the notes give the load average.

``python -m benchmarks.occluders_runtime [--full]`` prints the table (quick: 64 x 64, 3 rounds;
full: 512 x 512, 3 rounds).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "render"))

SHELL_RADIUS = 1.45
SPHERE_RADIUS = 0.18
SPHERE_COUNTS = (16, 64)


def occluder_spheres(count: int) -> np.ndarray:
    """``count`` spheres ``(count, 4)`` on the shell about the unit sphere (Fibonacci directions)."""
    from sgbake.sphere import fibonacci_directions

    d = np.asarray(fibonacci_directions(count), np.float64).reshape(-1, 3)
    return np.concatenate([SHELL_RADIUS * d, np.full((len(d), 1), SPHERE_RADIUS)], axis=1)


def _kept_per_point(spheres, points, normals):
    """Mean number of spheres not wholly below a point's horizon plane (``n.(c - x) > -r``)."""
    s = np.asarray(spheres)
    side = np.einsum("nc,mnc->mn", normals, s[:, None, :3] - points[None]) > -s[:, 3:4]
    return float(side.sum(axis=0).mean())


def run(mode: str = "quick") -> dict:
    import test_gl as T
    from render_helpers import scene_of, uv_sphere

    from benchmarks.render import BASELINE_FRAG
    from sgbake.glsl.bundle import bundle
    from sgbake.render.camera import Camera
    from sgbake.render.gl import GLRenderer
    from sgbake.render.inputs import Lighting, brdf_lut, prefiltered_from_latlong
    from sgbake.render.reference import Materials, intersect

    frame = 64 if mode == "quick" else 512
    rounds = 3
    load_start = os.getloadavg()
    px = T._env_pixels()
    light = Lighting(T.LOBE_AXIS, T.LOBE_SHARPNESS, T.LOBE_AMPLITUDE,
                     prefiltered_from_latlong(px, base_size=64, levels=7))
    lut = brdf_lut(resolution=(16, 20))
    big = uv_sphere(rings=64, segments=128)
    cam = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
    material = [dict(diffuseColor=(0.1,) * 3, specularColor=(0.9,) * 3, roughness=0.3, useSpecularWorkflow=1)]
    sgshade = GLRenderer("tokuyoshi")
    base = GLRenderer(fragment_source=bundle("sgbake/shade.glsl", "450") + BASELINE_FRAG, ctx=sgshade.ctx)
    shaders = [("static", sgshade, None), ("occluders, 0 spheres", sgshade, np.zeros((0, 4)))]
    shaders += [(f"occluders, {m} spheres", sgshade, occluder_spheres(m)) for m in SPHERE_COUNTS]
    shaders.append(("split-sum baseline", base, None))
    o, d = cam.rays(32, 32)
    hits = intersect(scene_of((*big, 0), materials=Materials.single()), o.reshape(-1, 3), d.reshape(-1, 3))
    compile_s = {}
    for name, r, spheres in shaders:  # compile every program once (a 16 x 16 frame)
        t0 = time.perf_counter()
        r.render([(*big, 0)], material, light, lut, cam, 16, 16, spheres=spheres)
        compile_s[name] = time.perf_counter() - t0
    times = {name: [] for name, _, _ in shaders}
    for k in range(rounds):
        for name, r, spheres in shaders:
            _, s = r.render([(*big, 0)], material, light, lut, cam, frame, frame, timing_frames=1, spheres=spheres)
            times[name].append(s)
            print(f"[occluders_runtime] round {k + 1}/{rounds} {name}: {s:.3f} s (load {os.getloadavg()[0]:.1f})",
                  file=sys.stderr, flush=True)
    base.release()
    sgshade.release()
    median = {name: float(np.median(t)) for name, t in times.items()}
    k, j = len(light.sharpness), lut.lobe_count
    rows = []
    for name, _, spheres in shaders:
        count = 0 if spheres is None else len(spheres)
        metrics = {"ratio_to_static": median[name] / median["static"],
                   "ratio_to_split_sum": median[name] / median["split-sum baseline"],
                   "frames_s": [float(t) for t in times[name]], "compile_s": compile_s[name]}
        if count:
            metrics["kept_per_point"] = _kept_per_point(spheres, hits.points, hits.shading_normals)
        rows.append({"setting": {"frame": f"{frame}x{frame}", "shader": name, "spheres": count, "K": int(k),
                                 "J": int(j) if name != "split-sum baseline" else 0},
                     "baseline": "split-sum IBL shader" if name == "split-sum baseline" else None,
                     "group": f"occluder frame time {frame}x{frame}", "time_s": median[name], "error": None,
                     "error_name": "frame time", "metrics": metrics})
    table = ["| shader | spheres (kept per point) | frame time (median of %d) | / static | / split-sum |" % rounds,
             "| --- | --- | --- | --- | --- |"]
    for row in rows:
        m = row["metrics"]
        kept = f" ({m['kept_per_point']:.1f})" if "kept_per_point" in m else ""
        table.append(f"| {row['setting']['shader']} | {row['setting']['spheres']}{kept} | {1e3 * row['time_s']:.0f} ms "
                     f"| {m['ratio_to_static']:.2f} | {m['ratio_to_split_sum']:.2f} |")
    load_end = os.getloadavg()
    return {"stage": "occluders_runtime", "title": "Dynamic occluders in sgShade: frame time", "mode": mode,
            "rows": rows, "tables": {f"frame time {frame}x{frame}, llvmpipe": "\n".join(table)},
            "frame_seconds": median, "pareto": False,
            "notes": [f"K = {k} lighting lobes, J = {j} BRDF lobes: per pixel the occluder loop runs for K + J = "
                      f"{k + j} lobes; its cost grows with (K + J) x the spheres kept.",
                      f"load average (1 min) {load_start[0]:.1f} at the start, {load_end[0]:.1f} at the end, on "
                      f"{os.cpu_count()} cores shared with other work: ratios within this run are what to compare."]}


def main(argv=None):
    from benchmarks.harness import stage_main

    return stage_main(run, __doc__.splitlines()[0], argv, "512 x 512 (default: 64 x 64); 3 rounds either way")


if __name__ == "__main__":
    raise SystemExit(main())
