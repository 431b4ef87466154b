"""The runtime's quality tiers (``SGBAKE_QUALITY_FAST`` / ``_DEFAULT`` / ``_REFERENCE``,
``runtime_glsl/sgbake/quality.glsl``) on the error/cost plane, measured in one run on Mesa llvmpipe.

For each tier, against the split-sum baseline of the render benchmark (``benchmarks.render.BASELINE_FRAG``,
Karis 2013 / 2014) drawn by the same loop in the same rounds:

* **frame time** at ``frame`` x ``frame`` (512 in ``--full``) of the render benchmark's frame-time
  scene (analytic environment, K = 2 lobes, 7-level chain, a 16k-triangle unit sphere, GGX 0.3,
  J = 3), unoccluded, and of the sphere on a floor with a vertex SSDF (R 16) for the cost of the
  visibility. Each shader is timed in every round (interleaved, so that load changes hit all
  alike), ``timing_frames`` frames a round; the figure is the median over rounds of the ratio to
  split-sum in the same round, in **CPU time of this process** (llvmpipe draws on its own
  threads, so this is the frame's work net of the other processes sharing the 2 cores) and in
  wall time;
* **cost per term**: fragment mains that call one term of ``shade.glsl`` each (rasterization
  alone; the diffuse term; the BRDF lobes' LUT reads; the specular term; everything), so a
  term's milliseconds are differences of frame times; the SSDF visibility's share is the
  occluded frame with and without its SSDF;
* **fetches per pixel** per term, counted from the shader's code paths at the frame scene's own
  shading points (``Lut.lobes`` at the primary hits gives each BRDF lobe's sharpness, so a lobe's
  narrow/broad SSDF path is known per pixel);
* **SPIR-V statistics** of each tier's example fragment shader (``glslangValidator -G`` (OpenGL SPIR-V: the example has loose uniforms), then
  ``spirv-opt -O``): instructions, image instructions and extended-instruction calls, static
  counts (a loop body counts once); SPIR-V has no register allocation, so registers are not
  reported;
* **image error** on the render benchmark's scenes: the unoccluded sphere per environment and
  material against the noise-free quadrature of eq. (13) (``benchmarks.render._exact_image``), the
  sphere on a floor (vertex SSDF) against the Monte Carlo reference (noise-corrected), and in
  ``--full`` the bundled examples, baked once by the CLI and drawn with each tier through the
  preview's own inputs, against two Monte Carlo references (interior pixels per material class,
  noise-corrected, as ``benchmarks.render._example_rows``).

No GPU was lent to this task: the column "GPU ms at 1920x1080" is recorded as not measured.

``python -m benchmarks.runtime_tiers [--full]``; ``python -m benchmarks --full --stage runtime_tiers``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "render"))

TIERS = ("fast", "default", "reference")
SPLIT = "split-sum"

#: One term of ``sgShade`` per fragment main (the same inputs as the example shader).
TERM_BODIES = {
    "raster": "c = 0.5 + 0.5 * n;",
    "diffuse": "c = sgShadeDiffuse(vWorldPosition, n, m.kd);",
    "brdf lobes": """
    int lobes = int(sgBrdfLutInfo.x);
    SgBrdfFrame frame = sgBrdfViewFrame(n, v);
    SgBrdfLutCoords coords = sgBrdfLutCoords(sgBrdfLut, lobes, sgBrdfLutInfo.yz, frame.cosO, m.roughness);
    for (int j = 0; j < SGBAKE_BRDF_MAX_LOBES; ++j) {
        if (j >= lobes) break;
        vec4 p = sgBrdfLutParamsAt(sgBrdfLut, coords, j);
        c += (m.f0 * p.z + vec3(p.w)) * (0.5 + 0.5 * sgBrdfLobeAxis(frame, p.x)) * exp(p.y);
    }""",
    "specular": "c = sgShadeSpecular(vWorldPosition, n, v, m.f0, m.roughness);",
    "sgShade": "c = sgShade(vWorldPosition, n, v, m) / sgLightScale.rgb;",
}


def _term_fragment(quality: str, body: str) -> str:
    from benchmarks.render import BASELINE_FRAG
    from sgbake.glsl.bundle import bundle
    from sgbake.render.gl import QUALITY_DEFINES

    head = BASELINE_FRAG.split("// Karis 2014")[0]
    main = head + """void main() {
    vec3 n = normalize(vWorldNormal);
    vec3 v = normalize(sgEyePosition - vWorldPosition);
    if (dot(n, v) < 0.0) n = -n;
    SgMaterial m = sgMaterialFromPreviewSurface(sgDiffuseColor, sgSpecularColor, sgMetallic,
                                                sgRoughness, sgIor, sgUseSpecularWorkflow != 0);
    vec3 c = vec3(0.0);
    """ + body + "\n    fragColor = vec4(c * sgLightScale.rgb, 1.0);\n}\n"
    return bundle("sgbake/shade.glsl", "450", defines={QUALITY_DEFINES[quality]: 1}) + main


def _split_sum(ctx, lobes: int = 64):
    """The split-sum baseline through the preview's draw loop, its block sized for ``lobes``."""
    from benchmarks.render import BASELINE_FRAG
    from sgbake.glsl.bundle import bundle
    from sgbake.render.gl import GLRenderer, block_lobes

    size = block_lobes(lobes)
    src = bundle("sgbake/shade.glsl", "450", defines={"SGBAKE_LIGHTING_MAX_LOBES": size}) + BASELINE_FRAG
    return GLRenderer(ctx=ctx, fragment_source=src, max_lobes=size)


def _frame_scene():
    """The render benchmark's frame-time scene: analytic light, 16 x 20 J = 3 LUT, camera, sphere."""
    import test_gl as T
    from render_helpers import uv_sphere

    from sgbake.render.camera import Camera
    from sgbake.render.inputs import Lighting, brdf_lut, prefiltered_from_latlong

    px = T._env_pixels()
    light = Lighting(T.LOBE_AXIS, T.LOBE_SHARPNESS, T.LOBE_AMPLITUDE,
                     prefiltered_from_latlong(px, base_size=64, levels=7))
    cam = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
    material = dict(diffuseColor=(0.1,) * 3, specularColor=(0.9,) * 3, roughness=0.3, useSpecularWorkflow=1)
    return px, light, brdf_lut(resolution=(16, 20)), cam, [(*uv_sphere(rings=64, segments=128), 0)], material


def _floor_scene(tmp):
    """The render benchmark's sphere on a floor, with its vertex SSDF (R 16)."""
    import test_gl as T
    from render_helpers import grid_quad, uv_sphere

    from sgbake.render.camera import Camera

    sv, sn, sf = uv_sphere(centre=(0, 0.6, 0), radius=0.6, rings=24, segments=48)
    fv, fn, ff = grid_quad(size=4.0, cells=24)
    meshes = [(sv, sn, sf, 0), (fv, fn, ff, 1)]
    vis = T._bake_ssdf(Path(tmp), meshes)
    mats = [dict(diffuseColor=(0.7, 0.6, 0.5), useSpecularWorkflow=1),
            dict(diffuseColor=(0.5, 0.5, 0.5), useSpecularWorkflow=1)]
    cam = Camera.look_at((0.0, 1.8, 3.4), (0, 0.4, 0), fov_y_degrees=40)
    return meshes, mats, vis, cam


def _timed(renderers, draw, rounds: int):
    """``{name: [(cpu s, wall s) per round]}``, every renderer drawn once per round, interleaved."""
    out = {name: [] for name in renderers}
    for _ in range(rounds):
        for name, r in renderers.items():
            _, wall = draw(r)
            out[name].append((r.frame_cpu_seconds, wall))
    return out


def _ratios(times, base=SPLIT):
    """Median over rounds of each shader's time over ``base``'s in the same round (cpu, wall),
    and the median seconds."""
    b = np.asarray(times[base])
    out = {}
    for name, t in times.items():
        t = np.asarray(t)
        out[name] = {"cpu_s": float(np.median(t[:, 0])), "wall_s": float(np.median(t[:, 1])),
                     "cpu_ratio": float(np.median(t[:, 0] / b[:, 0])),
                     "wall_ratio": float(np.median(t[:, 1] / b[:, 1]))}
    return out


def _frame_times(ctx, mode, tmp):
    """Frame time of each tier and split-sum: unoccluded frame scene, and the floor scene with its
    vertex SSDF (every tier) and without (the visibility's share). Long: one timing protocol for
    both scenes, kept together so that every number shares the rounds."""
    from sgbake.render.gl import GLRenderer

    size = 512 if mode == "full" else 128
    rounds, frames = (5, 4) if mode == "full" else (3, 2)
    _, light, lut, cam, sphere, material = _frame_scene()
    renderers = {SPLIT: _split_sum(ctx), **{q: GLRenderer(ctx=ctx, quality=q) for q in TIERS}}
    unocc = _timed(renderers, lambda r: r.render(sphere, [material], light, lut, cam, size, size,
                                                 timing_frames=frames), rounds)
    meshes, mats, vis, fcam = _floor_scene(tmp)
    occ_r = {SPLIT: renderers[SPLIT], **{f"{q} +ssdf": renderers[q] for q in TIERS},
             **{f"{q} no ssdf": renderers[q] for q in TIERS}}

    def draw_floor(name_r):
        name, r = name_r
        v = vis if name.endswith("+ssdf") else None
        return r.render(meshes, mats, light, None, fcam, size, size, visibility=v, timing_frames=frames)

    occ = {name: [] for name in occ_r}
    for _ in range(rounds):
        for name, r in occ_r.items():
            _, wall = draw_floor((name, r))
            occ[name].append((r.frame_cpu_seconds, wall))
    for r in renderers.values():
        r.release()
    return size, _ratios(unocc), _ratios(occ)


def _term_times(ctx, mode):
    """Frame time of each term's fragment main per tier (cpu medians over rounds), and split-sum."""
    from sgbake.render.gl import GLRenderer

    size = 512 if mode == "full" else 128
    rounds, frames = (5, 4) if mode == "full" else (2, 2)
    _, light, lut, cam, sphere, material = _frame_scene()
    renderers = {SPLIT: _split_sum(ctx)}
    for q in TIERS:
        for term, body in TERM_BODIES.items():
            renderers[f"{q}|{term}"] = GLRenderer(ctx=ctx, fragment_source=_term_fragment(q, body))
    times = _timed(renderers, lambda r: r.render(sphere, [material], light, lut, cam, size, size,
                                                 timing_frames=frames), rounds)
    for r in renderers.values():
        r.release()
    return _ratios(times)


#: Each tier's code path (quality.glsl): LUT fetches per BRDF lobe, P fetches per BRDF lobe,
#: SSDF taps per broad lobe, extra reads of a narrow lobe's bent direction.
TIER_PATHS = {"fast": dict(lut=1, p=1, taps=8, bent=0), "default": dict(lut=4, p=3, taps=32, bent=2),
              "reference": dict(lut=4, p=3, taps=64, bent=2)}
#: visibility.glsl's SGBAKE_SSDF_TAP_SHARPNESS and the fetches of one vertex-domain SSDF read
#: (3 vertices x 4 bilinear texels).
TAP_SHARPNESS, VERTEX_READ = 50.0, 12


def fetch_counts(light, lut, normals, views, roughness):
    """Mean texture fetches per pixel and term for each tier at the given shading points
    (``normals``, ``views`` ``(N, 3)``): ``{tier: {"lut", "prefiltered", "ssdf diffuse",
    "ssdf specular", "total unoccluded", "total vertex ssdf"}}`` and split-sum's 4. A lobe's
    SSDF path follows visibility.glsl: sharpness >= 50 one read (+2 with the bent lookup),
    below it ``taps`` reads; the diffuse product lobes' sharpness is ``|eta_k xi_k + eta_c n|``."""
    from sgbake.sg import COSINE_SHARPNESS

    _, sharpness, _ = lut.lobes(normals, views, roughness)
    spec_sharp = np.asarray(sharpness, np.float64).reshape(lut.lobe_count, -1).T
    prod = np.linalg.norm(light.sharpness[None, :, None] * light.axis[None] + COSINE_SHARPNESS * normals[:, None],
                          axis=2)
    out = {}
    j = spec_sharp.shape[1]
    for q, p in TIER_PATHS.items():
        narrow_s, narrow_d = spec_sharp >= TAP_SHARPNESS, prod >= TAP_SHARPNESS
        ssdf_spec = np.where(narrow_s, 1 + p["bent"], p["taps"]).sum(1).mean() * VERTEX_READ
        ssdf_diff = np.where(narrow_d, 1, p["taps"]).sum(1).mean() * VERTEX_READ
        out[q] = {"lut": j * p["lut"], "prefiltered": j * p["p"], "ssdf diffuse": float(ssdf_diff),
                  "ssdf specular": float(ssdf_spec), "total unoccluded": j * (p["lut"] + p["p"])}
        out[q]["total vertex ssdf"] = out[q]["total unoccluded"] + out[q]["ssdf diffuse"] + out[q]["ssdf specular"]
    out[SPLIT] = {"lut": 0, "prefiltered": 4, "ssdf diffuse": 0, "ssdf specular": 0, "total unoccluded": 4,
                  "total vertex ssdf": 4}
    return out


def _frame_fetches(size=64):
    from render_helpers import scene_of

    from sgbake.render.reference import Materials, intersect

    _, light, lut, cam, sphere, material = _frame_scene()
    origins, dirs = cam.rays(size, size)
    hits = intersect(scene_of(*sphere, materials=Materials.single()), origins.reshape(-1, 3), dirs.reshape(-1, 3))
    return fetch_counts(light, lut, hits.shading_normals, hits.wo, material["roughness"])


def spirv_statistics(quality: str, domain: str | None = "vertex") -> dict | None:
    """Static SPIR-V counts of the example fragment shader of ``quality`` (with the SSDF ``domain``
    compiled in, or none): ``glslangValidator -G`` (OpenGL SPIR-V) then ``spirv-opt -O`` (inlined, loops with a
    constant trip count unrolled where spirv-opt chooses). None when a tool is missing."""
    from sgbake.glsl.bundle import bundle
    from sgbake.render.gl import QUALITY_DEFINES, SSDF_DEFINES

    glslang, opt, dis = (shutil.which(t) for t in ("glslangValidator", "spirv-opt", "spirv-dis"))
    if not (glslang and opt and dis):
        return None
    defines = {QUALITY_DEFINES[quality]: 1, **({SSDF_DEFINES[domain]: 1} if domain else {})}
    src = bundle("examples/sgbake_example.frag", "450", defines=defines)
    with tempfile.TemporaryDirectory() as tmp:
        frag, spv, spo = (Path(tmp) / n for n in ("s.frag", "s.spv", "o.spv"))
        frag.write_text(src)
        subprocess.run([glslang, "-G", "-S", "frag", "--auto-map-locations", "--auto-map-bindings", str(frag),
                        "-o", str(spv)], check=True, capture_output=True, timeout=120)
        subprocess.run([opt, "-O", str(spv), "-o", str(spo)], check=True, capture_output=True, timeout=300)
        text = subprocess.run([dis, "--raw-id", str(spo)], check=True, capture_output=True, text=True,
                              timeout=120).stdout
    ops = re.findall(r"^\s*(?:%\d+ = )?(Op\w+)", text, re.M)
    image = [o for o in ops if o.startswith("OpImage") and ("Sample" in o or "Fetch" in o)]
    return {"instructions": len(ops), "image_fetch_instructions": len(image),
            "ext_inst": sum(o == "OpExtInst" for o in ops), "branches": sum(o in ("OpBranchConditional", "OpSwitch")
                                                                            for o in ops),
            "registers": "not available (SPIR-V has no register allocation)"}


def _sphere_error_rows(ctx, mode):
    """Each tier and split-sum on the render benchmark's unoccluded sphere rows, error against the
    noise-free quadrature of eq. (13)."""
    from render_helpers import scene_of, uv_sphere

    from benchmarks.render import MATERIALS, _exact_image, _scenes, _shared_scenes
    from sgbake.render.camera import Camera
    from sgbake.render.gl import GLRenderer
    from sgbake.render.inputs import brdf_lut
    from sgbake.render.metrics import relative_rmse
    from sgbake.render.reference import Materials, intersect

    size = 96 if mode == "full" else 48
    v, n, f = uv_sphere(rings=32, segments=64)
    cam = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
    renderers = {SPLIT: _split_sum(ctx), **{q: GLRenderer(ctx=ctx, quality=q) for q in TIERS}}
    lut = brdf_lut(resolution=(16, 20))
    scenes = list(_scenes("quick")) + (list(_shared_scenes()) if mode == "full" else [])
    origins, dirs = cam.rays(size, size)
    rows = []
    for scene_name, px, light in scenes:
        for mat_name, m in MATERIALS.items():
            scene = scene_of((v, n, f, 0), materials=Materials.single(kd=m["kd"], f0=m["f0"], roughness=m["roughness"]))
            exact = _exact_image(px, intersect(scene, origins.reshape(-1, 3), dirs.reshape(-1, 3)), size, m)
            gl_m = [dict(diffuseColor=m["kd"], specularColor=m["f0"], roughness=m["roughness"], useSpecularWorkflow=1)]
            for name, r in renderers.items():
                img, _ = r.render([(v, n, f, 0)], gl_m, light, lut if max(m["f0"]) > 0 else None, cam, size, size)
                rows.append({"scene": scene_name, "material": mat_name, "shader": name,
                             "error": float(relative_rmse(img, exact))})
    for r in renderers.values():
        r.release()
    return rows


def _floor_error_rows(ctx, mode, tmp):
    """Each tier on the sphere on a floor (vertex SSDF, diffuse), against the Monte Carlo
    reference, noise-corrected; split-sum (no visibility) beside it."""
    import test_gl as T
    from render_helpers import scene_of

    from sgbake.render.gl import GLRenderer
    from sgbake.render.metrics import relative_rmse
    from sgbake.render.reference import Environment, Materials, render_reference

    size, spp = (96, 256) if mode == "full" else (48, 64)
    meshes, mats_gl, vis, cam = _floor_scene(tmp)
    mats = Materials([[0.7, 0.6, 0.5], [0.5, 0.5, 0.5]], [[0, 0, 0], [0, 0, 0]], [0.5, 0.5])
    _, light, _, _, _, _ = _frame_scene()
    env = Environment.from_latlong(T._env_pixels())
    ref = render_reference(scene_of(*meshes, materials=mats), env, cam, size, size, spp=spp, seed=2)
    ref2 = render_reference(scene_of(*meshes, materials=mats), env, cam, size, size, spp=spp, seed=5)
    noise = relative_rmse(ref2, ref) / np.sqrt(2)
    rows = []
    renderers = {SPLIT: _split_sum(ctx), **{q: GLRenderer(ctx=ctx, quality=q) for q in TIERS}}
    for name, r in renderers.items():
        img, _ = r.render(meshes, mats_gl, light, None, cam, size, size, visibility=None if name == SPLIT else vis)
        err = relative_rmse(img, ref)
        rows.append({"scene": "analytic sphere+floor (vertex SSDF)", "material": "diffuse", "shader": name,
                     "error": float(np.sqrt(max(0.0, err ** 2 - noise ** 2))), "mc_noise": float(noise)})
    for r in renderers.values():
        r.release()
    return rows


def _example_classes(inputs, w, h):
    """Interior pixels per material class of a baked example (``benchmarks.render``'s rule)."""
    from benchmarks.render import interior_mask, material_classes, primary_hits

    _, mat, params = primary_hits(inputs, w, h)
    interior = interior_mask(mat)
    return {cls: interior & np.isin(mat, ids) for cls, ids in material_classes(params).items()}


def _example_error_rows(ctx, tmp, spp=256, size=(128, 96), names=("spheres", "studio", "diffuse")):
    """The bundled examples, made and baked by the CLI with its defaults, references by
    ``sgbake render --reference`` at two seeds; each tier drawn through the preview's own inputs
    (``sgbake.render.scene_input``, what ``sgbake render`` reads). Noise-corrected errors per class."""
    from sgbake.io.images import read_image
    from sgbake.render.gl import GLRenderer
    from sgbake.render.scene_input import load_inputs, preview_lighting, preview_lut, preview_visibility

    exe = str(Path(sys.executable).with_name("sgbake"))
    w, h = size
    rows = []
    for name in names:
        d = Path(tmp) / name
        subprocess.run([exe, "example", name, "-o", str(d), "-q"], check=True)
        subprocess.run([exe, "bake", str(d / "scene.usda"), "-o", str(d / "baked"), "-q"], check=True)
        baked = next((d / "baked").glob("*.sgbake.usda"))
        refs = []
        for seed in (3, 4):
            subprocess.run([exe, "render", str(baked), "-o", str(d / f"ref{seed}.exr"), "--size", f"{w}x{h}", "-q",
                            "--reference", "--spp", str(spp), "--seed", str(seed)], check=True)
            refs.append(np.asarray(read_image(d / f"ref{seed}.exr")[0][..., :3], np.float64))
        inputs = load_inputs(baked)
        light = preview_lighting(inputs, 32)
        lut = preview_lut(inputs, light)
        vis = preview_visibility(inputs, {})
        classes = _example_classes(inputs, w, h)
        for q in (SPLIT,) + TIERS:
            # split-sum has no visibility input: drawn unoccluded, as an engine without SSDF would
            lobes = len(light.sharpness)
            r = _split_sum(ctx, lobes) if q == SPLIT else GLRenderer(ctx=ctx, quality=q, max_lobes=lobes)
            img, _ = r.render(inputs.meshes, inputs.materials, light, lut, inputs.camera, w, h,
                              visibility=None if q == SPLIT else vis, spheres=None if q == SPLIT else inputs.spheres)
            r.release()
            for cls, sel in classes.items():
                if sel.sum() < 20:
                    continue
                a, r3, r4 = img[..., :3][sel], refs[0][sel], refs[1][sel]
                rmse = float(np.sqrt(np.sum((a - r3) ** 2) / np.sum(r3 ** 2)))
                noise = float(np.sqrt(np.sum((r4 - r3) ** 2) / np.sum(r3 ** 2)) / np.sqrt(2.0))
                rows.append({"scene": f"example {name}", "material": cls, "shader": q, "mc_noise": noise,
                             "error": float(np.sqrt(max(0.0, rmse ** 2 - noise ** 2)))})
    return rows


#: Today's errors the DEFAULT tier must not exceed (issue #24; docs/runtime.md, "Accuracy"): the
#: examples' glossy spheres, the studio's gold torus, the diffuse examples.
EXAMPLE_LIMITS = {("example spheres", "glossy 0.2-0.5"): 0.014, ("example studio", "glossy 0.2-0.5"): 0.046,
                  ("example spheres", "diffuse"): 0.026, ("example studio", "diffuse"): 0.026,
                  ("example diffuse", "diffuse"): 0.026}


def _fmt(x, digits=4):
    return "–" if x is None else f"{x:.{digits}g}"


def _tables(size, unocc, occ, terms, fetches, spirv, errors):
    """The tier summary, the cost per term (tier x term) and the error per scene row."""
    summary = ["| tier | frame / split-sum (CPU) | (wall) | vertex-SSDF frame / split-sum (CPU) | fetches / px "
               "| fetches / px, vertex SSDF | SPIR-V instructions (vertex SSDF) | image instructions | rows with "
               "a lower error than split-sum | GPU ms at 1920x1080 |", "|" + " --- |" * 10]
    split = {(e["scene"], e["material"]): e["error"] for e in errors if e["shader"] == SPLIT}
    for q in (SPLIT,) + TIERS:
        sv = spirv.get(q) or {}
        # rows split-sum can draw (a diffuse-only bake has no chain: split-sum draws black, error 1)
        rows = [e for e in errors if e["shader"] == q and split.get((e["scene"], e["material"]), 1.0) < 0.999]
        lower = sum(e["error"] < split[(e["scene"], e["material"])] for e in rows)
        o = occ.get(f"{q} +ssdf", occ.get(q))
        summary.append(f"| {q} | {unocc[q]['cpu_ratio']:.2f} | {unocc[q]['wall_ratio']:.2f} | {o['cpu_ratio']:.2f} "
                       f"| {fetches[q]['total unoccluded']:.0f} | {fetches[q]['total vertex ssdf']:.0f} "
                       f"| {sv.get('instructions', '–')} | {sv.get('image_fetch_instructions', '–')} "
                       f"| {'–' if q == SPLIT else f'{lower} of {len(rows)}'} | not measured (no GPU lent) |")
    cost = [f"| tier | raster | diffuse | BRDF lobes (LUT) | P (chain) | SSDF visibility (floor scene) | sgShade "
            f"| split-sum | fetches: LUT / P / SSDF diffuse / SSDF specular |", "|" + " --- |" * 9]
    for q in TIERS:
        t = {k: 1e3 * terms[f"{q}|{k}"]["cpu_s"] for k in TERM_BODIES}
        vis = 1e3 * (occ[f"{q} +ssdf"]["cpu_s"] - occ[f"{q} no ssdf"]["cpu_s"])
        f = fetches[q]
        cost.append(f"| {q} | {t['raster']:.1f} | {t['diffuse'] - t['raster']:.1f} | {t['brdf lobes'] - t['raster']:.1f} "
                    f"| {t['specular'] - t['brdf lobes']:.1f} | {vis:.1f} | {t['sgShade']:.1f} "
                    f"| {1e3 * terms[SPLIT]['cpu_s']:.1f} | {f['lut']:.0f} / {f['prefiltered']:.0f} / "
                    f"{f['ssdf diffuse']:.0f} / {f['ssdf specular']:.0f} |")
    keys = sorted({(e["scene"], e["material"]) for e in errors}, key=lambda k: (k[0].startswith("example"), k))
    err = ["| scene | material | split-sum | fast | default | reference |", "|" + " --- |" * 6]
    table = {(e["scene"], e["material"], e["shader"]): e["error"] for e in errors}
    for s, m in keys:
        err.append(f"| {s} | {m} | " + " | ".join(_fmt(table.get((s, m, q))) for q in (SPLIT,) + TIERS) + " |")
    return {"tiers": "\n".join(summary), "cost per term (CPU ms per frame, "
            f"{size}x{size})": "\n".join(cost), "image error per tier": "\n".join(err)}


def _checks(unocc, errors):
    split = {(e["scene"], e["material"]): e["error"] for e in errors if e["shader"] == SPLIT}
    checks = [{"name": "fast frame <= 2x split-sum (CPU, 512^2 llvmpipe)", "value": unocc["fast"]["cpu_ratio"],
               "limit": 2.0, "passed": unocc["fast"]["cpu_ratio"] <= 2.0},
              {"name": "default frame <= 4x split-sum (CPU, 512^2 llvmpipe)", "value": unocc["default"]["cpu_ratio"],
               "limit": 4.0, "passed": unocc["default"]["cpu_ratio"] <= 4.0}]
    for e in errors:
        key = (e["scene"], e["material"])
        if e["shader"] == "fast" and split.get(key, 1.0) < 0.999:
            checks.append({"name": f"fast error < split-sum's: {key[0]} {key[1]}", "value": e["error"],
                           "limit": split[key], "passed": e["error"] < split[key]})
        if e["shader"] == "default" and key in EXAMPLE_LIMITS:
            checks.append({"name": f"default error <= today's: {key[0]} {key[1]}", "value": e["error"],
                           "limit": EXAMPLE_LIMITS[key], "passed": e["error"] <= EXAMPLE_LIMITS[key]})
    return checks


def _rows(unocc, errors, size):
    rows = []
    for q in (SPLIT,) + TIERS:
        base = "split-sum IBL shader" if q == SPLIT else None
        rows.append({"setting": {"shader": q, "frame": f"{size}x{size}"}, "baseline": base,
                     "group": f"frame time {size}x{size}", "time_s": unocc[q]["cpu_s"], "error": None,
                     "error_name": "frame time", "metrics": dict(unocc[q])})
        for e in errors:
            if e["shader"] == q:
                rows.append({"setting": {"shader": q, "scene": e["scene"], "material": e["material"]},
                             "baseline": base, "group": f"{e['scene']} {e['material']}",
                             "time_s": unocc[q]["cpu_s"], "error": e["error"],
                             "error_name": "rel. RMSE vs reference (sphere: quadrature; floor, examples: MC, "
                                           "noise-corrected)", "metrics": {"mc_noise": e.get("mc_noise")}})
    return rows


def run(mode: str = "quick") -> dict:
    from sgbake.glsl.context import create_context

    load = os.getloadavg()
    ctx = create_context(450)
    with tempfile.TemporaryDirectory() as tmp:
        size, unocc, occ = _frame_times(ctx, mode, tmp)
        terms = _term_times(ctx, mode)
        errors = _sphere_error_rows(ctx, mode) + _floor_error_rows(ctx, mode, tmp)
        if mode == "full":
            errors += _example_error_rows(ctx, tmp)
    fetches = _frame_fetches()
    spirv = {q: spirv_statistics(q) for q in TIERS}
    ctx.release()
    load_after = os.getloadavg()
    return {"stage": "runtime_tiers", "title": "Runtime quality tiers: cost and error", "mode": mode,
            "rows": _rows(unocc, errors, size), "row_table": False,
            "tables": _tables(size, unocc, occ, terms, fetches, spirv, errors),
            "checks": _checks(unocc, errors),
            "frame": {"unoccluded": unocc, "floor": occ}, "terms": terms, "fetches": fetches, "spirv": spirv,
            "errors": errors,
            "notes": [f"Mesa llvmpipe, {size}x{size}; load average {load[0]:.2f} at the start, {load_after[0]:.2f} "
                      "at the end (2-core machine shared with other work): ratios are medians over interleaved "
                      "rounds of CPU time per frame (this process's threads), wall time beside it.",
                      "GPU milliseconds at 1920x1080 through EGL: not measured (no GPU was lent to this task).",
                      "fetches: counted per pixel at the frame scene's shading points (benchmarks/runtime_tiers.py "
                      "fetch_counts); SPIR-V: static counts after spirv-opt -O of the example fragment shader "
                      "with the vertex SSDF domain."]}


def main(argv=None):
    from benchmarks.harness import stage_main

    return stage_main(run, "The runtime's quality tiers: frame time, fetches, SPIR-V and image error.", argv)


if __name__ == "__main__":
    sys.exit(main())
