"""The planner: skip rules, the sharpness rule of the chain, and keys that follow their inputs."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.scene import read_scene
from sgbake.scene.examples import build_example
from sgbake.brdf.sharpness import LOBE_SPREAD, NDOTV_MIN, ndf_sharpness
from sgbake.lighting.params import chain_for_roughness as chain_sharpness
from sgbake.lighting.prefilter import sharpness_for_face_size as level_sharpness_for_size
from sgbake.scene.plan import BakeOptions, make_plan
from sgbake.sg import COSINE_SHARPNESS


@pytest.fixture(scope="module")
def examples(tmp_path_factory):
    root = tmp_path_factory.mktemp("examples")
    return {name: read_scene(build_example(name, root / name, detail=0.25)) for name in ("spheres", "diffuse", "studio")}


def test_diffuse_scene_skips_specular_stages_with_reason(examples):
    plan = make_plan(examples["diffuse"], BakeOptions(base_size=32))
    assert plan.by_name("prefiltered").action == "skip"
    assert plan.by_name("prefiltered").reason == "no specular material in the scene"
    assert plan.by_name("brdf").action == "skip" and "no specular material" in plan.by_name("brdf").reason
    assert not [s for s in plan.stages if s.name.startswith("brdf:")]
    assert plan.by_name("lighting").action == "bake"


def test_unoccluded_mesh_gets_no_ssdf_and_occluded_ones_do(examples):
    # The studio's torus sees itself (its inner wall); the floor is occluded by the torus.
    plan = make_plan(examples["studio"], BakeOptions(base_size=32))
    assert plan.by_name("visibility:/World/Geometry/Torus").action == "bake"
    assert plan.by_name("visibility:/World/Geometry/Floor").action == "bake"
    # A convex mesh alone: nothing occludes it (real rays through Embree).
    from sgbake.scene.read import Scene

    scene = examples["diffuse"]
    alone = Scene(scene.path, scene.dome, [scene.meshes[0]], {scene.meshes[0].material: scene.materials[scene.meshes[0].material]},
                  scene.camera)
    lone = make_plan(alone, BakeOptions(base_size=32))
    stage = lone.by_name(f"visibility:{scene.meshes[0].path}")
    assert stage.action == "skip" and stage.reason.startswith("unoccluded")


def test_chain_covers_every_lookup_the_rule_states():
    for roughness in ([0.05, 0.5, 0.95], [0.3], [0.8], [0.2, 0.25]):
        levels, base = chain_sharpness(roughness, 256)
        eta = ndf_sharpness(roughness)
        lo = eta.min() / 4 / LOBE_SPREAD - COSINE_SHARPNESS
        hi = eta.max() / (4 * NDOTV_MIN) * LOBE_SPREAD + COSINE_SHARPNESS
        assert levels == sorted(levels, reverse=True)
        assert levels[-1] <= max(lo, 0.25) and (levels[0] >= hi or levels[0] == level_sharpness_for_size(256))
        assert level_sharpness_for_size(base) == levels[0]  # the base resolves the sharpest level
        assert len(levels) <= np.log2(base) + 1  # fits the mip chain
    assert chain_sharpness([], 256) == ([], 0)
    # Rough-only scenes get a small chain: roughness 0.9 needs no level above 64.
    levels, base = chain_sharpness([0.9], 256)
    assert levels[0] == 64.0 and base == 32


def test_keys_follow_exactly_their_inputs(examples, tmp_path):
    scene = examples["spheres"]
    opts = BakeOptions(base_size=32)
    plan = make_plan(scene, opts)
    keys = {s.name: s.key for s in plan.stages}
    assert make_plan(scene, opts).to_json() == plan.to_json()  # deterministic
    # A roughness change inside the same ladder rungs changes no stage key.
    mid = "/World/Materials/Rough45"
    scene.materials[mid].roughness = 0.5
    same = {s.name: s.key for s in make_plan(scene, opts).stages}
    assert same == keys
    # Every sphere getting smooth narrows the chain to its sharp end: only the chain changes.
    for path, material in scene.materials.items():
        if material.is_specular:
            material.roughness = 0.1
    changed = {s.name: s.key for s in make_plan(scene, opts).stages}
    differ = sorted(name for name in keys if keys[name] != changed[name])
    assert differ == ["prefiltered"]  # the lobe fit does not depend on roughness
    # More lobes for the BRDF: only the table changes.
    more = {s.name: s.key for s in make_plan(scene, BakeOptions(base_size=32, brdf_lobes=2)).stages}
    assert sorted(n for n in changed if changed[n] != more[n]) == ["brdf:ggx"]


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8),
       st.sampled_from([8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192]))
def test_chain_is_always_a_valid_mip_chain(roughness, max_base):
    levels, base = chain_sharpness(roughness, max_base)
    eta = np.asarray(levels)
    assert np.all(np.isfinite(eta)) and np.all(eta > 0)
    assert np.all(np.diff(eta) < 0)
    assert base & (base - 1) == 0 and 2 <= base <= max_base
    assert len(levels) <= np.log2(base) + 1
    # every level is resolvable on its own mip size: eta_m <= ((base >> m) / 4)^2
    sizes = base >> np.arange(len(levels))
    assert np.all(eta <= level_sharpness_for_size(sizes) * (1 + 1e-12))


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.0))
def test_ndf_sharpness_finite_and_monotone(r):
    # 2/alpha^2 with alpha = r^2, clamped at r = 0.01: finite (<= 2e8) and falling with roughness.
    e = float(ndf_sharpness(r))
    assert np.isfinite(e) and 2.0 <= e <= 2e8
    assert float(ndf_sharpness(min(r + 0.01, 1.0))) <= e


def test_volume_domain_is_one_stage_shared_by_every_mesh(examples):
    plan = make_plan(examples["studio"], BakeOptions(base_size=32, visibility="volume"))
    keys = {s.key for s in plan.stages if s.kind == "visibility"}
    assert len(keys) == 1 and None not in keys
    none = make_plan(examples["studio"], BakeOptions(base_size=32, visibility="none"))
    assert all(s.action == "skip" for s in none.stages if s.kind == "visibility")


def test_auto_domain_samples_low_poly_meshes_in_lightmaps_and_dense_ones_at_vertices(examples):
    # The default: every example mesh is low-poly (<= AUTO_TEXEL_VERTICES) -> texel; a mesh above
    # the threshold (a 10k-vertex bumpy sphere added to the studio) -> vertex. The stage reason
    # says which rule decided, and the choice is part of the stage key.
    from sgbake.scene.plan import AUTO_TEXEL_VERTICES, auto_domain
    from sgbake.scene.read import Scene
    from sgbake.scene.procedural import displaced_sphere

    scene = examples["studio"]
    plan = make_plan(scene, BakeOptions(base_size=32))
    for item in scene.meshes:
        stage = plan.by_name(f"visibility:{item.path}")
        assert item.mesh.vertex_count <= AUTO_TEXEL_VERTICES
        assert stage.params.domain == "texel" and "auto:" in stage.reason
    dense = displaced_sphere(5, amplitude=0.1, frequency=3, name="dense")
    assert dense.vertex_count > AUTO_TEXEL_VERTICES and auto_domain(dense) == "vertex"
    first = scene.meshes[0]
    big = first._replace(path="/World/Geometry/Dense", mesh=dense)
    crowded = Scene(scene.path, scene.dome, list(scene.meshes) + [big], scene.materials, scene.camera)
    stage = make_plan(crowded, BakeOptions(base_size=32)).by_name("visibility:/World/Geometry/Dense")
    assert stage.params.domain == "vertex"
    vertex = make_plan(scene, BakeOptions(base_size=32, visibility="vertex"))
    torus = f"visibility:{scene.meshes[0].path}"
    assert vertex.by_name(torus).params.domain == "vertex"
    assert vertex.by_name(torus).key != plan.by_name(torus).key
