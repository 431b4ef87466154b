"""Instances of one prototype (``SceneMesh.prototype``): the prototype's self-occlusion is baked once,
in its own frame, and shared; each instance reads it turned into its own frame and takes the rest of
the scene from the scene's probe volume (docs/decisions/006-instancing.md). The scenes are written
with plain pxr; until the reader marks instances, the tests mark them on the reader's result, as
the reader will (the prototype key and ``rest``, the mesh in its own frame)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sgbake.scene.plan import SCENE_VOLUME, BakeOptions, make_plan
from sgbake.scene.read import read_scene

from .conftest import tiny_options

PROTOTYPE = "/World/Prototypes/Ring"
#: (translate, rotate XYZ degrees) of each instance: turned about every axis, so a frame mix-up
#: (the world axis read in the prototype's map) shows.
PLACES = [((-1.2, 0.2, 0.0), (0.0, 0.0, 0.0)), ((0.0, 0.35, 0.3), (70.0, 20.0, 0.0)),
          ((1.2, 0.3, -0.2), (10.0, 110.0, 60.0))]


def _write_rings(folder):
    """A floor and three tori (self-occluding: the inner wall sees the ring) under Xforms."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

    from sgbake.io.images import write_exr
    from sgbake.scene.procedural import sky_map, torus

    folder.mkdir(parents=True, exist_ok=True)
    write_exr(folder / "sky.exr", np.asarray(sky_map(64, 32), np.float32), {})
    stage = Usd.Stage.CreateNew(str(folder / "scene.usda"))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    dome = UsdLux.DomeLight.Define(stage, "/World/Lights/Environment")
    dome.CreateTextureFileAttr(Sdf.AssetPath("./sky.exr"))
    floor = UsdGeom.Mesh.Define(stage, "/World/Floor")
    t = np.linspace(-3.0, 3.0, 9)
    floor.CreatePointsAttr([(float(x), 0.0, float(z)) for z in t for x in t])
    floor.CreateFaceVertexCountsAttr([4] * 64)
    floor.CreateFaceVertexIndicesAttr([v for i in range(8) for j in range(8)
                                       for v in (i * 9 + j, (i + 1) * 9 + j, (i + 1) * 9 + j + 1, i * 9 + j + 1)])
    ring = torus(0.3, 0.12, rings=12, sides=8)
    for k, (move, turn) in enumerate(PLACES):
        xf = UsdGeom.Xform.Define(stage, f"/World/Rings/Ring{k}")
        xf.AddTranslateOp().Set(Gf.Vec3d(*move))
        xf.AddRotateXYZOp().Set(Gf.Vec3f(*turn))
        mesh = UsdGeom.Mesh.Define(stage, f"/World/Rings/Ring{k}/Geom")
        mesh.CreatePointsAttr([tuple(map(float, p)) for p in ring.positions])
        mesh.CreateFaceVertexCountsAttr([3] * len(ring.faces))
        mesh.CreateFaceVertexIndicesAttr([int(v) for v in ring.faces.reshape(-1)])
    stage.GetRootLayer().Save()
    return folder / "scene.usda"


def _as_instances(scene):
    """The reader's result with every ring an instance of :data:`PROTOTYPE`."""
    from sgbake.io.meshes import mesh_from_usd
    from sgbake.usd.layer import open_stage

    stage = open_stage(scene.path)
    rest = None
    meshes = []
    for item in scene.meshes:
        if "/Rings/" in item.path:
            rest = rest or mesh_from_usd(stage.GetPrimAtPath(item.path), local=True)
            item = item._replace(prototype=PROTOTYPE, rest=rest)
        meshes.append(item)
    return dataclasses.replace(scene, meshes=meshes)


@pytest.fixture(scope="module")
def rings(tmp_path_factory):
    return _write_rings(tmp_path_factory.mktemp("rings"))


def test_plan_shares_the_prototypes_stage_and_says_so(rings):
    scene = _as_instances(read_scene(rings))
    plan = make_plan(scene, BakeOptions(lobes=2, ssdf_resolution=8, visibility="vertex"))
    stages = [plan.by_name(f"visibility:/World/Rings/Ring{k}/Geom") for k in range(len(PLACES))]
    assert len({s.key for s in stages}) == 1 and stages[0].action == "bake"
    assert all(s.space == "local" and f"shared by the {len(PLACES)} instances of prototype {PROTOTYPE}" in s.reason
               for s in stages)
    volume = plan.by_name(SCENE_VOLUME)
    assert volume.action == "bake" and f"{len(PLACES)} instances" in volume.reason
    # the volume holds the rest of the scene (the floor), the floor's own SSDF every ring
    floor = plan.by_name("visibility:/World/Floor")
    assert volume.occluders == (0,) and floor.occluders == (0, 1, 2, 3)
    # not instanced: each ring its own world-space stage (today's bake)
    plain = make_plan(read_scene(rings), BakeOptions(lobes=2, ssdf_resolution=8, visibility="vertex"))
    keys = {plain.by_name(f"visibility:/World/Rings/Ring{k}/Geom").key for k in range(len(PLACES))}
    assert len(keys) == len(PLACES) and SCENE_VOLUME not in [s.name for s in plain.stages]


def test_instances_bake_once_and_read_the_shared_ssdf_in_their_own_frame(rings, tmp_path, needs_lighting):
    from sgbake.render.scene_input import load_inputs
    from sgbake.scene.bake import bake_scene
    from sgbake.visibility import load
    from sgbake.visibility.rays import RayScene
    from sgbake.visibility.reference import reference_visible_fraction

    scene = _as_instances(read_scene(rings))
    report = bake_scene(rings, tmp_path / "out", tiny_options(ssdf_resolution=16), jobs=1, scene=scene)
    ring_stages = [n for n in report.ran if "/Rings/" in n]
    assert len(ring_stages) == 1 and SCENE_VOLUME in report.ran  # one bake for the three rings
    assert len(list((tmp_path / "out" / "assets").glob("ssdf-prototype-*"))) == 1
    inputs = load_inputs(report.layer)
    names = [m.path for m in inputs.poser.scene.meshes]
    manifest = {m["prim"]: m["visibility"] for m in inputs.runtime.manifest["meshes"]}   # the engine output
    files = {manifest[f"/World/Rings/Ring{k}/Geom"]["atlas"]["file"] for k in range(len(PLACES))}
    assert len(files) == 1
    asset = load(report.layer.parent / files.pop().replace(".ktx2", ".exr"))   # the KTX2's source
    rng = np.random.default_rng(3)
    errors, wrong = [], []
    for k in range(len(PLACES)):
        i = names.index(f"/World/Rings/Ring{k}/Geom")
        vertices, normals = inputs.meshes[i][0], inputs.meshes[i][1]
        to_local = inputs.to_local[i]
        assert to_local is not None and "sceneVolume" in manifest[names[i]]
        # the instance's world lobes, turned into the prototype's frame (as the shader does)
        u, _, vt = np.linalg.svd(to_local[:3, :3])
        frame = u @ vt
        pick = rng.choice(len(vertices), 40, replace=False)
        axis = normals[pick] + rng.normal(0.0, 0.6, (40, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        sharp = np.full(40, 20.0)
        from scipy.spatial import cKDTree

        local = vertices[pick] @ to_local[:3, :3].T + to_local[:3, 3]
        _, sample = cKDTree(asset.positions).query(local)
        got = asset.visible_fraction(sample, axis @ frame.T, sharp)
        # independent: rays in the world against this ring alone (its self-occlusion)
        alone = RayScene([inputs.poser.scene.meshes[i].mesh])
        want = reference_visible_fraction(alone, vertices[pick], normals[pick], axis, sharp, n=1024)
        errors.append(np.abs(got - want).mean())
        wrong.append(np.abs(asset.visible_fraction(sample, axis, sharp) - want).mean())
    # R 16 SSDF against 1024 rays: measured 0.019 / 0.020 / 0.035 per ring; the world axis read
    # unturned errs by 0.29 / 0.40 on the turned rings
    assert max(errors) < 0.05, errors
    assert min(wrong[1:]) > 1.5 * max(errors), (errors, wrong)


def _write_instanced_rings(folder):
    """The same floor and rings as real USD instances: instanceable Xforms referencing one
    ``class`` prim (not drawn itself), read by :func:`read_scene` as instance proxies."""
    from pxr import Gf, Sdf, Usd, UsdGeom

    scene = _write_rings(folder)
    stage = Usd.Stage.Open(str(scene))
    source = stage.GetPrimAtPath("/World/Rings/Ring0/Geom")
    proto = stage.CreateClassPrim("/Prototypes/Ring")
    mesh = UsdGeom.Mesh.Define(stage, "/Prototypes/Ring/Geom")
    for name in ("points", "faceVertexCounts", "faceVertexIndices"):
        mesh.GetPrim().GetAttribute(name).Set(source.GetAttribute(name).Get())
    stage.RemovePrim("/World/Rings")
    for k, (move, turn) in enumerate(PLACES):
        xf = UsdGeom.Xform.Define(stage, f"/World/Rings/Ring{k}")
        xf.AddTranslateOp().Set(Gf.Vec3d(*move))
        xf.AddRotateXYZOp().Set(Gf.Vec3f(*turn))
        xf.GetPrim().GetReferences().AddInternalReference(proto.GetPath())
        xf.GetPrim().SetInstanceable(True)
    assert Sdf.Path("/Prototypes/Ring") == proto.GetPath()
    stage.GetRootLayer().Save()
    return scene


def test_usd_instances_from_the_reader_share_the_prototype(tmp_path, needs_lighting):
    from sgbake.render.scene_input import load_inputs, preview_visibility
    from sgbake.scene.bake import bake_scene

    scene_path = _write_instanced_rings(tmp_path / "usd")
    scene = read_scene(scene_path)
    rings = [m for m in scene.meshes if "/Rings/" in m.path]
    if not rings or not all(m.prototype for m in rings):
        pytest.skip("this scene reader does not mark instance proxies with their prototype yet")
    report = bake_scene(scene_path, tmp_path / "out", tiny_options(ssdf_resolution=8), jobs=1)
    stages = [s for s in report.plan.stages if s.kind == "visibility" and "/Rings/" in s.name]
    assert len(stages) == len(PLACES) and len({s.key for s in stages}) == 1
    assert sum("/Rings/" in n for n in report.ran) == 1
    # Composition hides what the layer authors below an instanceable prim; the preview reads the
    # layer's own opinions there: every ring gets the prototype's SSDF, its frame and the volume.
    inputs = load_inputs(report.layer)
    names = [m.path for m in inputs.poser.scene.meshes]
    index = [names.index(m.path) for m in rings]
    vis = preview_visibility(inputs)
    assert all(vis[i] is not None and vis[i].frame is not None and vis[i].scene is not None for i in index)
    assert all(vis[i].domain == vis[index[0]].domain != "none" for i in index)
    assert all(np.allclose(vis[i].frame.T @ vis[i].frame, np.eye(3)) for i in index)
    turned = [np.abs(vis[i].frame - np.eye(3)).max() for i in index]
    assert turned[0] < 1e-9 and min(turned[1:]) > 0.1  # Ring0 is not turned, the others are
