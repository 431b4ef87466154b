"""The one UsdPreviewSurface rule: ``preview_surface_terms`` (Python) against shade.glsl's
``sgMaterialFromPreviewSurface`` on a real OpenGL driver, the specification's fallbacks, and the
scene reader's ``Material`` asking the same rule."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.render.shade import PREVIEW_SURFACE_FALLBACKS, preview_surface_terms
from sgbake.scene.read import Material


def _inputs(n: int, seed: int = 0):
    """Inputs over (and past) the ranges users author: colours in [0, 1], metallic in [-0.5, 1.5]
    (the rule clamps it), roughness in [-0.2, 1.2] (clamped), ior in [1, 3], both workflows."""
    rng = np.random.default_rng(seed)
    return {"diffuseColor": rng.uniform(0, 1, (n, 3)), "specularColor": rng.uniform(0, 1, (n, 3)),
            "metallic": rng.uniform(-0.5, 1.5, n), "roughness": rng.uniform(-0.2, 1.2, n),
            "ior": rng.uniform(1.0, 3.0, n), "useSpecularWorkflow": (np.arange(n) % 2).astype(np.int32)}


def test_glsl_twin_matches(gl):
    # float32 on the GPU against float64 here: a few ulp of values in [0, 1]; 1e-6 absolute.
    n = 256
    inputs = _inputs(n)
    call = ("sgMaterialFromPreviewSurface(diffuseColor, specularColor, metallic, roughness, ior, "
            "useSpecularWorkflow != 0)")
    got = {field: gl.run(None, inputs, output="vec4", includes=("sgbake/shade.glsl",),
                         body=f"SgMaterial m = {call}; result = {expr};")
           for field, expr in (("kd", "vec4(m.kd, 0.0)"), ("f0", "vec4(m.f0, m.roughness)"))}
    for i in range(n):
        kd, f0, roughness = preview_surface_terms({k: v[i] for k, v in inputs.items()})
        np.testing.assert_allclose(got["kd"][i, :3], kd, atol=1e-6)
        np.testing.assert_allclose(got["f0"][i, :3], f0, atol=1e-6)
        np.testing.assert_allclose(got["f0"][i, 3], roughness, atol=1e-6)


def test_fallbacks_are_the_specification():
    # UsdPreviewSurface specification: diffuseColor 0.18, metallic 0, ior 1.5 (f0 = 0.04),
    # roughness 0.5, metallic workflow.
    kd, f0, roughness = preview_surface_terms({})
    np.testing.assert_array_equal(kd, [0.18] * 3)
    np.testing.assert_allclose(f0, [0.04] * 3, rtol=1e-15)
    assert roughness == 0.5
    m = Material(path="/M")
    assert m.preview_surface_inputs() == {
        name: (tuple(float(x) for x in value) if isinstance(value, tuple) else value)
        for name, value in PREVIEW_SURFACE_FALLBACKS.items()}
    assert m.is_specular


def test_workflows():
    kd, f0, _ = preview_surface_terms({"diffuseColor": (0.9, 0.6, 0.2), "metallic": 1.0})
    np.testing.assert_array_equal(kd, 0.0)
    np.testing.assert_allclose(f0, (0.9, 0.6, 0.2))
    kd, f0, _ = preview_surface_terms({"diffuseColor": (0.5, 0.5, 0.5), "useSpecularWorkflow": 1})
    np.testing.assert_array_equal(kd, 0.5)
    np.testing.assert_array_equal(f0, 0.0)  # specularColor's fallback is black: diffuse only
    assert not Material("/D", diffuse_color=np.full(3, 0.5), use_specular_workflow=True).is_specular


@settings(max_examples=200, deadline=None)
@given(d=st.tuples(*[st.floats(0, 1)] * 3), s=st.tuples(*[st.floats(0, 1)] * 3),
       metallic=st.floats(-10, 10), roughness=st.floats(-10, 10), ior=st.floats(1.0, 10.0),
       workflow=st.booleans())
def test_material_asks_the_rule(d, s, metallic, roughness, ior, workflow):
    m = Material("/M", diffuse_color=np.array(d), specular_color=np.array(s), metallic=metallic,
                 roughness=roughness, ior=ior, use_specular_workflow=workflow)
    kd, f0, r = m.terms()
    want = preview_surface_terms({"diffuseColor": d, "specularColor": s, "metallic": metallic,
                                  "roughness": roughness, "ior": ior, "useSpecularWorkflow": int(workflow)})
    np.testing.assert_array_equal(kd, want[0])
    np.testing.assert_array_equal(f0, want[1])
    assert r == want[2] and 0.0 <= r <= 1.0
    # energy: kd + f0 stays in [0, 1] per channel in the metallic workflow (a mix of two albedos)
    assert np.all(np.isfinite(kd)) and np.all(np.isfinite(f0))
    assert np.all((kd >= 0) & (kd <= 1)) and np.all((f0 >= 0) & (f0 <= 1))
    assert m.is_specular == bool(np.max(f0) > 0)


@pytest.mark.parametrize("name", ["spheres", "studio", "diffuse"])
def test_examples_read_with_the_rule(tmp_path, name):
    # The reader's Material and the renderer's inputs agree with the composer's intent.
    from sgbake.scene.examples import build_example
    from sgbake.scene.read import read_scene

    scene = read_scene(build_example(name, tmp_path / name, detail=0.25), meshes=False)
    for m in scene.materials.values():
        kd, f0, r = preview_surface_terms(m.preview_surface_inputs())
        np.testing.assert_array_equal(f0, m.f0)
        assert m.is_specular == bool(np.max(f0) > 0 or m.clearcoat > 0)
