"""``read_baked`` on a scene that is not baked (the render path reads those too) and on a baked
layer's own stage, against USD read directly; ``read_scene``'s explicit camera is a usage error."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.errors import InputError, UsageError
from sgbake.usd import _spec as spec
from sgbake.usd.layer import read_baked, read_layer_data


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from sgbake.scene.examples import build_example

    return build_example("spheres", tmp_path_factory.mktemp("ex") / "spheres", detail=0.25)


def test_unbaked_scene(scene):
    from pxr import Usd, UsdGeom, UsdShade

    baked = read_baked(scene)
    assert baked.data == {} == read_layer_data(scene)
    stage = Usd.Stage.Open(str(scene))
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert sorted(baked.meshes) == sorted(str(p.GetPath()) for p in meshes)
    bound = {str(UsdShade.MaterialBindingAPI(p).ComputeBoundMaterial()[0].GetPath()) for p in meshes}
    assert set(baked.materials) == bound
    (dome,) = baked.environment.values()
    assert dome.values == {} and dome.assets == {}
    # unauthored: the schema's fallback
    assert dome.get(spec.LOBES_AXIS) is None and dome.value(spec.PREFILTERED_LAYOUT) == "cube"
    for path, item in baked.meshes.items():
        assert item.points == len(UsdGeom.Mesh(stage.GetPrimAtPath(path)).GetPointsAttr().Get())
        assert item.value(spec.VISIBILITY_DOMAIN) == "none"


def test_the_scene_reads_from_the_same_stage(scene):
    from sgbake.scene.read import read_scene

    baked = read_baked(scene)
    a, b = read_scene(scene, meshes=False), read_scene(scene, meshes=False, stage=baked.stage)
    assert [m.path for m in a.meshes] == [m.path for m in b.meshes]
    assert {k: v.preview_surface_inputs() for k, v in a.materials.items()} == \
        {k: v.preview_surface_inputs() for k, v in b.materials.items()}
    np.testing.assert_array_equal(a.dome.to_world, b.dome.to_world)


def test_errors(scene, tmp_path):
    from sgbake.scene.read import read_scene

    with pytest.raises(InputError, match="not found"):
        read_baked(tmp_path / "missing.usda")
    (tmp_path / "bad.usda").write_text("#usda 1.0\n(\n")
    with pytest.raises(InputError, match="cannot open USD stage"):
        read_baked(tmp_path / "bad.usda")
    for camera in ("/World/Nope", "World/Camera"):
        with pytest.raises(UsageError, match="not a UsdGeom.Camera"):
            read_scene(scene, meshes=False, camera=camera)
