"""The runtime judged against the reference: relative RMSE per scene and material, and frame time.

For each scene (an environment and an unoccluded sphere; the examples' rows below bring the SSDF
visibility in) and each material (diffuse; glossy GGX at roughness 0.2 and 0.5),
the GL render of ``shade.glsl`` is compared with the reference integral of eq. (13): ``error`` is
against its noise-free texel quadrature on the reference's own primary hits
(``sgbake.render.budget``; exact for the unoccluded sphere), ``metrics`` against the Monte Carlo
reference (``--spp`` samples, Latin hypercube stratified, MIS) with its two-seed noise and the
noise-corrected ``sqrt(max(0, rmse^2 - noise^2))``; with the seed's cosine SG, with Tokuyoshi 2024's
irradiance (a 16 x 20 J = 3 table), with J = 4 in the bake's 32 x 32 table (``--full``), in ``--full``
also the bundled examples end to end through
the CLI (:func:`_example_rows`) and, as a row with ``"baseline": "split-sum IBL shader"``,
the split-sum shader below. Rows follow the harness's contract (``setting``, ``time_s``, ``error``,
``error_name``, ``baseline``, ``group``, ``metrics``).

Scenes: ``analytic`` (an environment made of known SG lobes, so the lighting fit is exact and only
the shading approximations show) and, in ``full`` mode, maps from ``../shared/data/envmaps``
(every map there, resampled to 128x64; lobes fitted by ``sgbake.lighting.fit.fit_mixture``, 32
lobes, so the fit error is included).

Frame time: ``shade.glsl`` and a split-sum prefiltered-IBL baseline (Karis 2013, "Real shading in
Unreal Engine 4", with the analytic environment-BRDF fit of Karis 2014, "Physically based shading on
mobile"; diffuse from the prefiltered level nearest the cosine lobe's sharpness) drawn by the same
loop in the same run on Mesa llvmpipe, best of several frames. Timings are taken on a shared
2-core machine under load from other work: compare the two shaders within one run.

``python -m benchmarks.render [--full]`` prints a table; :func:`run` returns the dict.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "render"))

BASELINE_FRAG = """
uniform vec3 sgEyePosition;
uniform vec3 sgDiffuseColor;
uniform vec3 sgSpecularColor;
uniform float sgMetallic;
uniform float sgRoughness;
uniform float sgIor;
uniform int sgUseSpecularWorkflow;
in vec3 vWorldPosition;
in vec3 vWorldNormal;
layout(location = 0) out vec4 fragColor;
// Karis 2014, "Physically based shading on mobile": analytic fit of the split-sum BRDF term.
vec2 envBrdfApprox(float roughness, float nv) {
    const vec4 c0 = vec4(-1.0, -0.0275, -0.572, 0.022);
    const vec4 c1 = vec4(1.0, 0.0425, 1.04, -0.04);
    vec4 r = roughness * c0 + c1;
    float a004 = min(r.x * r.x, exp2(-9.28 * nv)) * r.x + r.y;
    return vec2(-1.04, 1.04) * a004 + r.zw;
}
void main() {
    vec3 n = normalize(vWorldNormal);
    vec3 v = normalize(sgEyePosition - vWorldPosition);
    if (dot(n, v) < 0.0) n = -n;
    float nv = max(dot(n, v), 1e-4);
    SgMaterial m = sgMaterialFromPreviewSurface(sgDiffuseColor, sgSpecularColor, sgMetallic,
                                                sgRoughness, sgIor, sgUseSpecularWorkflow != 0);
    // Irradiance: prefiltered radiance at the cosine lobe's sharpness, times its integral.
    vec3 diffuse = m.kd / SGBAKE_PI * sgIntegral(SGBAKE_COSINE_SHARPNESS, vec3(SGBAKE_COSINE_AMPLITUDE))
                 * sgPrefiltered(n, SGBAKE_COSINE_SHARPNESS);
    float a = max(m.roughness, 0.05); a = a * a;
    vec3 r = reflect(-v, n);
    vec2 ab = envBrdfApprox(m.roughness, nv);
    // NDF as an SG of sharpness 2/alpha^2 warped by 1/(4 n.v) (Wang et al. 2009).
    vec3 specular = sgPrefiltered(r, 2.0 / (a * a) / (4.0 * nv)) * (m.f0 * ab.x + ab.y);
    fragColor = vec4((diffuse + specular) * sgLightScale.rgb, 1.0);
}
"""

MATERIALS = {
    "diffuse": dict(kd=(0.8, 0.8, 0.8), f0=(0.0, 0.0, 0.0), roughness=0.5),
    "glossy-0.2": dict(kd=(0.05, 0.05, 0.05), f0=(0.9, 0.8, 0.7), roughness=0.2),
    "glossy-0.5": dict(kd=(0.05, 0.05, 0.05), f0=(0.9, 0.8, 0.7), roughness=0.5),
}


def _scenes(mode):
    import test_gl as T

    from sgbake.render.inputs import Lighting, prefiltered_from_latlong

    px = T._env_pixels()
    yield "analytic", px, Lighting(T.LOBE_AXIS, T.LOBE_SHARPNESS, T.LOBE_AMPLITUDE,
                                   prefiltered_from_latlong(px, base_size=64, levels=7))


def _shared_scenes():
    from sgbake.lighting.environment import load_environment, resample_latlong
    from sgbake.lighting.fit import fit_mixture
    from sgbake.render.inputs import Lighting, prefiltered_from_latlong

    root = Path(__file__).resolve().parents[2] / "shared" / "data" / "envmaps"
    for path in sorted(root.glob("*.hdr")):   # every shared map (issue #7: at least three)
        env, _ = load_environment(path)
        px = np.asarray(resample_latlong(np.asarray(env, np.float64), 128), np.float64)
        fit = fit_mixture(px, lobes=32)
        yield path.stem, px, Lighting(fit.axis, fit.sharpness, fit.amplitude,
                                      prefiltered_from_latlong(px, base_size=128, levels=8))


def _exact_image(px, hits, size, m):
    """The noise-free reference on the reference's own primary hits
    (:func:`sgbake.render.budget.exact_image`)."""
    from sgbake.render import budget

    return budget.exact_image(px, hits, size, m)


def run(mode: str = "quick") -> dict:
    from render_helpers import scene_of, uv_sphere

    from sgbake.brdf.params import BrdfTableParams
    from sgbake.glsl.bundle import bundle
    from sgbake.render.camera import Camera
    from sgbake.render.gl import GLRenderer
    from sgbake.render.inputs import brdf_lut
    from sgbake.render.metrics import relative_rmse
    from sgbake.render.reference import Environment, Materials, intersect, render_reference

    size = 64 if mode == "quick" else 96
    spp = 128 if mode == "quick" else 256
    v, n, f = uv_sphere(rings=32, segments=64)
    cam = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
    renderers = {k: GLRenderer(k) for k in ("cosine", "tokuyoshi")}
    base_src = bundle("sgbake/shade.glsl", "450") + BASELINE_FRAG
    base = GLRenderer(fragment_source=base_src)
    luts = {3: brdf_lut(resolution=(16, 20))}
    if mode == "full":
        # the table `sgbake bake` writes (J = 4, 32 x 32), what a bake ships: with a 16 x 20 J = 4
        # table rooitou_park's GGX 0.5 sphere is 8.1 % against 4.4 % (decision 230)
        luts[4] = brdf_lut(4, resolution=BrdfTableParams.BAKE_RESOLUTION)
    scenes = list(_scenes("quick"))
    if mode == "full":
        scenes += list(_shared_scenes())
    origins, dirs = cam.rays(size, size)
    rows = []
    for scene_name, px, light in scenes:
        env = Environment.from_latlong(px)
        for mat_name, m in MATERIALS.items():
            mats = Materials.single(kd=m["kd"], f0=m["f0"], roughness=m["roughness"])
            scene = scene_of((v, n, f, 0), materials=mats)
            t0 = time.perf_counter()
            ref = render_reference(scene, env, cam, size, size, spp=spp, seed=3)
            ref_s = time.perf_counter() - t0
            ref2 = render_reference(scene, env, cam, size, size, spp=spp, seed=4)
            noise = relative_rmse(ref2, ref) / np.sqrt(2.0)
            t0 = time.perf_counter()
            exact = _exact_image(px, intersect(scene, origins.reshape(-1, 3), dirs.reshape(-1, 3)), size, m)
            exact_s = time.perf_counter() - t0
            common = {"scene": scene_name, "material": mat_name}
            ref_metrics = {"reference_noise": noise, "reference_seconds": ref_s,
                           "quadrature_seconds": exact_s, "reference_vs_quadrature": relative_rmse(ref, exact)}
            gl_mats = [dict(diffuseColor=m["kd"], specularColor=m["f0"], roughness=m["roughness"],
                            useSpecularWorkflow=1)]
            shaders = [(dict(irradiance=irr, lobes=3), r, None) for irr, r in renderers.items()]
            if 4 in luts and max(m["f0"]) > 0:
                shaders.append((dict(irradiance="tokuyoshi", lobes=4), renderers["tokuyoshi"], None))
            shaders.append((dict(irradiance="prefiltered", lobes=0), base, "split-sum IBL shader"))
            for setting, r, baseline in shaders:
                lut = luts[setting["lobes"] or 3] if max(m["f0"]) > 0 else None
                img, s = r.render([(v, n, f, 0)], gl_mats, light, lut, cam, size, size, timing_frames=1)
                err_mc = relative_rmse(img, ref)
                rows.append({
                    "setting": {**common, **setting}, "baseline": baseline,
                    "group": f"{scene_name} {mat_name}", "time_s": s,
                    "error": relative_rmse(img, exact),
                    "error_name": "rel. RMSE vs reference (noise-free quadrature)",
                    "metrics": {**ref_metrics, "rel_rmse_vs_mc_reference": err_mc,
                                "rel_rmse_vs_mc_noise_corrected": float(np.sqrt(max(0.0, err_mc ** 2 - noise ** 2)))},
                })
    rows += _occluded_rows(scenes[0][1], scenes[0][2], size, spp, renderers)
    if mode == "full":
        rows += _example_rows(spp)
    # frame time, same run, same loop
    frame = 128 if mode == "quick" else 512
    big = uv_sphere(rings=64, segments=128)
    light = scenes[0][2]
    lut = luts[3]
    timing = {}
    for name, r in (("sgShade", renderers["tokuyoshi"]), ("split-sum baseline", base)):
        best = float("inf")
        for _ in range(3):
            _, s = r.render([(*big, 0)], [dict(diffuseColor=(0.1,) * 3, specularColor=(0.9,) * 3, roughness=0.3,
                                              useSpecularWorkflow=1)], light, lut, cam,
                            frame, frame, timing_frames=3)
            best = min(best, s)
        timing[name] = best
    k, j = len(light.sharpness), lut.lobe_count
    # Per pixel: K irradiance lobes + J BRDF lobes. Fetches: per BRDF lobe 4 LUT texels
    # (brdf.glsl's bilinear texelFetch) + 3 prefiltered levels (sgPrefilteredQuadratic); with a
    # vertex SSDF every lobe (K + J) adds 3 vertices x 4 tile texels per read, and a narrow BRDF
    # lobe two more reads for the bent lookup (counted for every BRDF lobe: an upper bound; broad
    # lobes read 32 taps instead of 1, not counted). The baseline: 2 levels each for diffuse, specular.
    cost = {"sgShade": {"sg_lobes": k + j, "texture_fetches": j * (4 + 3),
                        "texture_fetches_with_vertex_ssdf": j * (4 + 3) + (k + 3 * j) * 12},
            "split-sum baseline": {"sg_lobes": 0, "texture_fetches": 4}}
    for name, baseline in (("sgShade", None), ("split-sum baseline", "split-sum IBL shader")):
        rows.append({"setting": {"scene": "analytic", "frame": f"{frame}x{frame}", "shader": name, "K": int(k),
                                 "J": int(j) if baseline is None else 0},
                     "baseline": baseline, "group": f"frame time {frame}x{frame}", "time_s": timing[name],
                     "error": None, "error_name": "frame time", "metrics": dict(cost[name])})
    for r in list(renderers.values()) + [base]:
        r.release()
    return {"stage": "render", "title": "End-to-end image error of the runtime", "mode": mode,
            "size": size, "spp": spp, "rows": rows, "frame_size": frame,
            "frame_seconds": timing, "cost_per_pixel": cost,
            "notes": ["error: relative RMSE of the GL image against the reference integral of eq. (13) "
                      "evaluated by texel quadrature on the reference's own primary hits (no Monte Carlo "
                      "noise; exact for the unoccluded sphere; sgbake/render/budget.py); metrics give the "
                      "same against the Monte Carlo reference, its two-seed noise and the noise-corrected "
                      "sqrt(max(0, rmse^2 - noise^2))."]}


#: Materials the issue's thresholds apply to: glossy means GGX roughness 0.2 to 0.5.
_GLOSSY = (0.2, 0.5)


#: Bake settings of the examples: the defaults (vertex-domain visibility, R 16) and the lightmap,
#: the texel domain at 128 texels a side with 64^2 rays per texel (the setting for low-poly meshes
#: under a sun: docs/visibility.md). Measured on the `diffuse` example (interior pixels): texel
#: 128 at R 32 3.3 %, 256 at R 32 3.9 %, 128 at R 64 2.5 %; defaults 8.7 %.
EXAMPLE_BAKES = (("defaults (auto, R 48)", []),
                 ("auto, R 32 (the defaults before R 48)", ["--ssdf-resolution", "32"]),
                 ("texel 128, R 64", ["--visibility", "texel", "--lightmap-size", "128", "--ssdf-resolution", "64"]))


def primary_hits(inputs, w, h):
    """Embree rays through the pixel centres of ``inputs``' camera (a
    :class:`sgbake.render.scene_input.RenderInputs`) against its meshes: ``(hits, material index
    per pixel (h, w), -1 where nothing is hit, (kd, f0, roughness) per material)``."""
    from sgbake.render.reference import Materials, TriangleScene, intersect
    from sgbake.render.shade import preview_surface_terms

    params = [preview_surface_terms(m) for m in inputs.materials]
    scene = TriangleScene.from_meshes(inputs.meshes, Materials([p[0] for p in params], [p[1] for p in params],
                                                                [p[2] for p in params]))
    origins, dirs = inputs.camera.rays(w, h)
    hits = intersect(scene, origins.reshape(-1, 3), dirs.reshape(-1, 3))
    mat = np.full(w * h, -1, np.int64)
    mat[hits.mask] = hits.material
    return hits, mat.reshape(h, w), params


def material_classes(params) -> dict:
    """Material indices per class: ``diffuse`` (no F0), ``glossy`` (roughness in :data:`_GLOSSY`),
    ``other specular``."""
    classes = {}
    for k, (kd, f0, rough) in enumerate(params):
        cls = ("diffuse" if max(f0) <= 0 else f"glossy {_GLOSSY[0]}-{_GLOSSY[1]}"
               if _GLOSSY[0] <= rough <= _GLOSSY[1] else "other specular")
        classes.setdefault(cls, []).append(k)
    return classes


def interior_mask(mat):
    """Pixels whose primary hit's material (``mat`` (H, W), -1 for none) is also that of their 8
    neighbours: material edges, where two renderers' pixel footprints differ, are left out."""
    h, w = mat.shape
    pad = np.pad(mat, 1, constant_values=-1)
    interior = np.ones((h, w), bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            interior &= pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] == mat
    return interior


def _example_rows(spp: int, size=(128, 96), detail: float = 1.0, bakes=EXAMPLE_BAKES,
                  names=("spheres", "studio", "diffuse")):
    """The bundled examples (``sgbake example``, the documented scenes: ``detail`` 1), end to end as a
    user runs them: ``sgbake bake`` (each of ``bakes``),
    then ``sgbake render`` (GL preview) against ``sgbake render --reference`` at two seeds, all
    through the CLI. Errors per material class (pixels whose primary hit at the pixel centre, and
    at its 8 neighbours, is one material of the class: edges, where the two renderers' pixel
    footprints differ, are left out), noise-corrected ``sqrt(max(0, rmse^2 - noise^2))``."""
    import subprocess
    import tempfile

    from sgbake.io.images import read_image
    from sgbake.render.shade import preview_surface_terms as material_from_preview_surface
    from sgbake.render.scene_input import load_inputs
    from sgbake.brdf.params import BrdfTableParams

    exe = str(Path(sys.executable).with_name("sgbake"))
    w, h = size
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            d = Path(tmp) / name
            subprocess.run([exe, "example", name, "-o", str(d), "--detail", str(detail), "-q"], check=True)
            images = {}
            seconds = {}
            for b, (label, options) in enumerate(bakes):
                t0 = time.perf_counter()
                subprocess.run([exe, "bake", str(d / "scene.usda"), "-o", str(d / f"baked{b}"), "-q", *options],
                               check=True)
                bake_s = time.perf_counter() - t0
                lobes = int(options[options.index("--brdf-lobes") + 1]) if "--brdf-lobes" in options \
                    else BrdfTableParams.BAKE_LOBES
                baked = next((d / f"baked{b}").glob("*.sgbake.usda"))
                renders = [("gl", [])]
                if b == 0:  # the reference depends on the scene only: rendered once
                    renders += [("ref3", ["--reference", "--spp", str(spp), "--seed", "3"]),
                                ("ref4", ["--reference", "--spp", str(spp), "--seed", "4"])]
                for key, extra in renders:
                    t1 = time.perf_counter()
                    subprocess.run([exe, "render", str(baked), "-o", str(d / f"{key}{b}.exr"), "--size", f"{w}x{h}",
                                    "-q", *extra], check=True)
                    seconds[key] = time.perf_counter() - t1
                    images[key] = np.asarray(read_image(d / f"{key}{b}.exr")[0][..., :3], np.float64)
                if b == 0:
                    inputs = load_inputs(baked)
                    _, mat, _ = primary_hits(inputs, w, h)
                    interior = interior_mask(mat)
                    classes = material_classes([material_from_preview_surface(m) for m in inputs.materials])
                for cls, ids in classes.items():
                    sel = interior & np.isin(mat, ids)
                    if sel.sum() < 20:
                        continue
                    a, r3, r4 = images["gl"][sel], images["ref3"][sel], images["ref4"][sel]
                    rmse = float(np.sqrt(np.sum((a - r3) ** 2) / np.sum(r3 ** 2)))
                    noise = float(np.sqrt(np.sum((r4 - r3) ** 2) / np.sum(r3 ** 2)) / np.sqrt(2.0))
                    rows.append({"setting": {"scene": f"example {name}", "material": cls, "irradiance": "tokuyoshi",
                                             "lobes": lobes, "visibility": label, "pixels": int(sel.sum())},
                                 "baseline": None, "group": f"example {name} {cls}", "time_s": seconds["gl"],
                                 "error": float(np.sqrt(max(0.0, rmse ** 2 - noise ** 2))),
                                 "error_name": "rel. RMSE vs MC reference, noise-corrected",
                                 "metrics": {"rel_rmse_vs_mc_reference": rmse, "reference_noise": noise,
                                             "bake_seconds": bake_s, "reference_seconds": seconds["ref3"],
                                             "materials": [inputs.materials[k] for k in ids]}})
    return rows


def _occluded_rows(px, light, size, spp, renderers):
    """Sphere on a floor (contact shadow), diffuse: runtime with and without the vertex SSDF."""
    import tempfile

    import test_gl as T
    from render_helpers import grid_quad, scene_of, uv_sphere

    from sgbake.render.camera import Camera
    from sgbake.render.metrics import relative_rmse
    from sgbake.render.reference import Environment, Materials, render_reference

    sv, sn, sf = uv_sphere(centre=(0, 0.6, 0), radius=0.6, rings=24, segments=48)
    fv, fn, ff = grid_quad(size=4.0, cells=24)
    meshes = [(sv, sn, sf, 0), (fv, fn, ff, 1)]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        vis = T._bake_ssdf(Path(tmp), meshes)
        bake_s = time.perf_counter() - t0
    mats_gl = [dict(diffuseColor=(0.7, 0.6, 0.5), useSpecularWorkflow=1), dict(diffuseColor=(0.5, 0.5, 0.5), useSpecularWorkflow=1)]
    mats = Materials([[0.7, 0.6, 0.5], [0.5, 0.5, 0.5]], [[0, 0, 0], [0, 0, 0]], [0.5, 0.5])
    cam = Camera.look_at((0.0, 1.8, 3.4), (0, 0.4, 0), fov_y_degrees=40)
    env = Environment.from_latlong(px)
    ref = render_reference(scene_of(*meshes, materials=mats), env, cam, size, size, spp=spp, seed=2)
    ref2 = render_reference(scene_of(*meshes, materials=mats), env, cam, size, size, spp=spp, seed=5)
    noise = relative_rmse(ref2, ref) / np.sqrt(2)
    rows = []
    for irr, r in renderers.items():
        for ssdf, v in (("vertex 16^2", vis), ("none", None)):
            img, s = r.render(meshes, mats_gl, light, None, cam, size, size, visibility=v, timing_frames=1)
            err = relative_rmse(img, ref)
            rows.append({"setting": {"scene": "analytic sphere+floor", "material": "diffuse", "irradiance": irr,
                                     "lobes": 0, "ssdf": ssdf},
                         "baseline": None, "group": "analytic sphere+floor diffuse", "time_s": s,
                         "error": float(np.sqrt(max(0.0, err ** 2 - noise ** 2))),
                         "error_name": "rel. RMSE vs MC reference, noise-corrected",
                         "metrics": {"rel_rmse_vs_mc_reference": err, "reference_noise": noise,
                                     "ssdf_bake_seconds": bake_s}})
    return rows


def main(argv=None):
    import json

    argv = sys.argv[1:] if argv is None else argv
    res = run("full" if "--full" in argv else "quick")
    if "--json" in argv:
        print(json.dumps(res, default=float))
    print(f"{'scene':22s} {'material':11s} {'shader':24s} {'error':>7s} {'vs MC':>7s} {'MC noise':>8s} {'time s':>8s}")
    for r in res["rows"]:
        st, mt = r["setting"], r.get("metrics", {})
        shader = r["baseline"] or f"{st.get('irradiance', st.get('shader'))} J={st.get('lobes', st.get('J'))}" + (
            f" ssdf {st['ssdf']}" if "ssdf" in st else "")
        err = "" if r["error"] is None else f"{r['error']:.4f}"
        print(f"{st.get('scene', ''):22s} {st.get('material', st.get('frame', '')):11s} {shader:24s} {err:>7s} "
              f"{mt.get('rel_rmse_vs_mc_reference', float('nan')):7.4f} {mt.get('reference_noise', float('nan')):8.4f} "
              f"{r['time_s']:8.4f}")
    return res


if __name__ == "__main__":
    main()
