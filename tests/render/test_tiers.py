"""The runtime's quality tiers (``SGBAKE_QUALITY_FAST`` / ``_DEFAULT`` / ``_REFERENCE``,
``runtime_glsl/sgbake/quality.glsl``): each compiles for every profile, renders on llvmpipe within
its stated error bound against independent references, and its define changes the fetches as
documented (docs/runtime.md, "Quality tiers"; decision 100).

References: the unoccluded sphere against the noise-free texel quadrature of eq. (13)
(``sgbake.render.budget``, the render benchmark's reference); the sphere on a floor with its
vertex SSDF against the Monte Carlo reference (Embree visibility), noise-corrected.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from render_helpers import grid_quad, scene_of, uv_sphere
from sgbake.errors import UsageError
from sgbake.glsl.bundle import PROFILES, bundle
from sgbake.render.camera import Camera
from sgbake.render.gl import QUALITY_DEFINES, SSDF_DEFINES
from sgbake.render.metrics import relative_rmse

TIERS = tuple(QUALITY_DEFINES)
CAMERA = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
SIZE = 40

#: Each tier's bound on the unoccluded sphere (40 x 40, the analytic environment of test_gl, a
#: 16 x 20 J = 3 LUT), relative RMSE against the quadrature. Measured at these settings: fast
#: diffuse 0.0626 (the cosine SG's error; split-sum's 0.113 in the benchmark), glossy 0.2 0.0124;
#: default and reference diffuse 0.00021, glossy 0.2 0.0175. Bounds about 1.2 x measured.
SPHERE_BOUNDS = {("fast", "diffuse"): 0.075, ("fast", "glossy"): 0.015,
                 ("default", "diffuse"): 0.001, ("default", "glossy"): 0.021,
                 ("reference", "diffuse"): 0.001, ("reference", "glossy"): 0.021}
#: The sphere on a floor, vertex SSDF (diffuse), against the Monte Carlo reference (128 spp, two
#: seeds), noise-corrected. Measured at these settings: fast 0.047 (8 taps), default 0.034,
#: reference 0.033, with Monte Carlo noise 0.030 (which the correction removes only on average:
#: bounds 1.3 x measured); without visibility 0.17-0.18.
FLOOR_BOUNDS = {"fast": 0.062, "default": 0.045, "reference": 0.045}
MATERIALS = {"diffuse": dict(kd=(0.8, 0.8, 0.8), f0=(0.0, 0.0, 0.0), roughness=0.5),
             "glossy": dict(kd=(0.05, 0.05, 0.05), f0=(0.9, 0.8, 0.7), roughness=0.2)}


def _glslang_compile(glslang, tmp_path, source, name, stage="frag"):
    path = tmp_path / f"{name}.{stage}"
    path.write_text(source)
    return subprocess.run([glslang, "-S", stage, str(path)], capture_output=True, text=True, timeout=120)


@pytest.mark.glslang
@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("tier", TIERS)
def test_tier_compiles_every_profile(glslang, tmp_path, tier, profile):
    """The example shaders with each tier and every SSDF domain (and none) compile."""
    for domains in ((), ("vertex",), ("vertex", "texel", "volume")):
        defines = {QUALITY_DEFINES[tier]: 1, **{SSDF_DEFINES[d]: 1 for d in domains}}
        frag = bundle("examples/sgbake_example.frag", profile, defines=defines)
        res = _glslang_compile(glslang, tmp_path, frag, f"{tier}-{profile}-{len(domains)}")
        assert res.returncode == 0, res.stdout
    vert = bundle("examples/sgbake_example.vert", profile, defines={QUALITY_DEFINES[tier]: 1})
    assert _glslang_compile(glslang, tmp_path, vert, f"{tier}-{profile}", "vert").returncode == 0


@pytest.mark.glslang
def test_two_tiers_refuse_to_compile(glslang, tmp_path):
    src = bundle("examples/sgbake_example.frag", "450", defines={"SGBAKE_QUALITY_FAST": 1,
                                                                  "SGBAKE_QUALITY_REFERENCE": 1})
    res = _glslang_compile(glslang, tmp_path, src, "two")
    assert res.returncode != 0 and "at most one SGBAKE_QUALITY" in res.stdout


def _image_instructions(tier, body):
    """Image sample/fetch instructions in the SPIR-V of a main calling ``body`` (spirv-opt -O
    inlines every call, so each fetch in a code path appears once per call site)."""
    tools = [shutil.which(t) for t in ("glslangValidator", "spirv-opt", "spirv-dis")]
    if not all(tools):
        pytest.skip("glslangValidator / spirv-tools not installed")
    src = bundle("sgbake/shade.glsl", "450", defines={QUALITY_DEFINES[tier]: 1}) + f"""
uniform vec3 uN; uniform vec3 uV;
layout(location = 0) out vec4 o;
void main() {{ o = vec4({body}, 1.0); }}
"""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        f, spv, opt = (Path(tmp) / n for n in ("a.frag", "a.spv", "b.spv"))
        f.write_text(src)
        subprocess.run([tools[0], "-G", "-S", "frag", "--auto-map-locations", "--auto-map-bindings", str(f),
                        "-o", str(spv)], check=True, capture_output=True, timeout=120)
        subprocess.run([tools[1], "-O", str(spv), "-o", str(opt)], check=True, capture_output=True, timeout=300)
        text = subprocess.run([tools[2], str(opt)], check=True, capture_output=True, text=True).stdout
    return len(re.findall(r"OpImage(?:Sample|Fetch)\w*", text))


@pytest.mark.glslang
def test_tier_changes_fetches_as_documented():
    """Per BRDF lobe (the loop body appears once): FAST reads the LUT with one bilinear sample
    and P with one trilinear fetch (2); DEFAULT and REFERENCE 4 texelFetch and the three levels of
    sgPrefilteredQuadratic, plus the one of its fewer-than-3-levels fallback (4 + 3 + 1 = 8)."""
    body = "sgShadeSpecular(vec3(0.0), uN, uV, vec3(0.9), 0.3)"
    assert _image_instructions("fast", body) == 2
    assert _image_instructions("default", body) == 8
    assert _image_instructions("reference", body) == 8
    # the diffuse term reads no texture in any tier (unoccluded)
    assert all(_image_instructions(t, "sgShadeDiffuse(vec3(0.0), uN, vec3(0.8))") == 0 for t in TIERS)


def test_unknown_tier_is_a_usage_error(gl):
    from sgbake.render.gl import GLRenderer

    with pytest.raises(UsageError, match="quality must be one of fast, default, reference"):
        GLRenderer(ctx=gl.ctx, quality="ultra")


@pytest.fixture(scope="module")
def analytic():
    import test_gl as T

    from sgbake.render.inputs import Lighting, brdf_lut, prefiltered_from_latlong

    px = T._env_pixels()
    light = Lighting(T.LOBE_AXIS, T.LOBE_SHARPNESS, T.LOBE_AMPLITUDE, prefiltered_from_latlong(px, base_size=64, levels=7))
    return px, light, brdf_lut(resolution=(16, 20))


@pytest.fixture(scope="module")
def tier_renderers(gl):
    from sgbake.render.gl import GLRenderer

    out = {t: GLRenderer(ctx=gl.ctx, quality=t) for t in TIERS}
    yield out
    for r in out.values():
        r.release()


def _quadrature(px, hits, m):
    from sgbake.render import budget

    return budget.exact_image(px, hits, SIZE, m)


@pytest.mark.gl
@pytest.mark.parametrize("material", sorted(MATERIALS))
@pytest.mark.parametrize("tier", TIERS)
def test_tier_sphere_error_within_bound(tier_renderers, analytic, tier, material):
    from sgbake.render.reference import Materials, intersect

    px, light, lut = analytic
    m = MATERIALS[material]
    v, n, f = uv_sphere(rings=32, segments=64)
    scene = scene_of((v, n, f, 0), materials=Materials.single(kd=m["kd"], f0=m["f0"], roughness=m["roughness"]))
    origins, dirs = CAMERA.rays(SIZE, SIZE)
    exact = _quadrature(px, intersect(scene, origins.reshape(-1, 3), dirs.reshape(-1, 3)), m)
    img, _ = tier_renderers[tier].render([(v, n, f, 0)], [dict(diffuseColor=m["kd"], specularColor=m["f0"],
                                                               roughness=m["roughness"], useSpecularWorkflow=1)],
                                         light, lut if max(m["f0"]) > 0 else None, CAMERA, SIZE, SIZE)
    assert np.all(np.isfinite(img))
    err = relative_rmse(img, exact)
    assert err <= SPHERE_BOUNDS[(tier, material)], f"{tier} {material}: {err:.4f}"


@pytest.fixture(scope="module")
def floor_scene(tmp_path_factory, analytic):
    import test_gl as T

    from sgbake.render.reference import Environment, Materials, render_reference

    sv, sn, sf = uv_sphere(centre=(0, 0.6, 0), radius=0.6, rings=24, segments=48)
    fv, fn, ff = grid_quad(size=4.0, cells=24)
    meshes = [(sv, sn, sf, 0), (fv, fn, ff, 1)]
    vis = T._bake_ssdf(tmp_path_factory.mktemp("ssdf"), meshes)
    mats = Materials([[0.7, 0.6, 0.5], [0.5, 0.5, 0.5]], [[0, 0, 0], [0, 0, 0]], [0.5, 0.5])
    cam = Camera.look_at((0.0, 1.8, 3.4), (0, 0.4, 0), fov_y_degrees=40)
    env = Environment.from_latlong(analytic[0])
    refs = [render_reference(scene_of(*meshes, materials=mats), env, cam, SIZE, SIZE, spp=128, seed=s) for s in (2, 5)]
    return meshes, vis, cam, refs


@pytest.mark.gl
@pytest.mark.slow
@pytest.mark.parametrize("tier", TIERS)
def test_tier_occluded_error_within_bound(tier_renderers, analytic, floor_scene, tier):
    meshes, vis, cam, (ref, ref2) = floor_scene
    mats_gl = [dict(diffuseColor=(0.7, 0.6, 0.5), useSpecularWorkflow=1),
               dict(diffuseColor=(0.5, 0.5, 0.5), useSpecularWorkflow=1)]
    img, _ = tier_renderers[tier].render(meshes, mats_gl, analytic[1], None, cam, SIZE, SIZE, visibility=vis)
    noise = relative_rmse(ref2, ref) / np.sqrt(2)
    err = float(np.sqrt(max(0.0, relative_rmse(img, ref) ** 2 - noise ** 2)))
    assert err <= FLOOR_BOUNDS[tier], f"{tier}: {err:.4f} (MC noise {noise:.4f})"
    # without the SSDF the same tier is far off: the bound is about visibility, not a loose one
    bare, _ = tier_renderers[tier].render(meshes, mats_gl, analytic[1], None, cam, SIZE, SIZE)
    assert relative_rmse(bare, ref) > 2 * FLOOR_BOUNDS[tier]
