"""`sgbake validate` catches each kind of corruption of a baked folder (one test per kind)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from sgbake.cli import cli
from sgbake.scene.validate import CHECKS, validate

from .conftest import copy_baked

DOME = "/World/Lights/Environment"
MATERIAL = "/World/Materials/Rough45"
MESH = "/World/Geometry/Sphere2"


def _edit_attr(layer_path, prim, name, fn):
    """Replace the authored default of ``prim.name`` in the baked layer by ``fn(old)``."""
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(layer_path))
    attr = layer.GetAttributeAtPath(f"{prim}.{name}")
    attr.default = fn(attr.default)
    layer.Save()


def _asset_of(layer_path, prim, name):
    from pxr import Usd

    stage = Usd.Stage.Open(str(layer_path))
    return stage.GetPrimAtPath(prim).GetAttribute(name).Get().resolvedPath


def _rewrite_exr(path, *, header=None, pixels=None):
    """Rewrite an EXR in place with OpenImageIO, changing header attributes and/or pixels."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    spec = inp.spec()
    data = inp.read_image(0, 0, 0, spec.nchannels, "float")
    inp.close()
    if pixels is not None:
        data = pixels(np.array(data))
    out_spec = oiio.ImageSpec(spec)
    for key, value in (header or {}).items():
        out_spec.attribute(key, value)
    out = oiio.ImageOutput.create(path)
    out.open(path, out_spec)
    out.write_image(np.ascontiguousarray(data, np.float32))
    out.close()


def _vec_array(values):
    from pxr import Vt

    return Vt.Vec3fArray.FromNumpy(np.asarray(values, np.float32))


def corrupt_schema(layer, scene):
    from pxr import Sdf

    lyr = Sdf.Layer.FindOrOpen(str(layer))
    lyr.GetPrimAtPath(DOME).SetInfo("apiSchemas", Sdf.TokenListOp())
    lyr.Save()


def corrupt_format_version(layer, scene):
    _edit_attr(layer, MESH, "sgbake:formatVersion", lambda v: 99)


def corrupt_token(layer, scene):
    _edit_attr(layer, MESH, "sgbake:visibility:domain", lambda v: "everywhere")


def corrupt_array_length(layer, scene):
    from pxr import Vt

    _edit_attr(layer, DOME, "sgbake:lobes:sharpness", lambda v: Vt.FloatArray(list(v)[:-1]))


def corrupt_non_finite(layer, scene):
    def f(v):
        a = np.array(v)
        a[0, 1] = np.nan
        return _vec_array(a)
    _edit_attr(layer, DOME, "sgbake:lobes:amplitude", f)


def corrupt_unit_axis(layer, scene):
    _edit_attr(layer, DOME, "sgbake:lobes:axis", lambda v: _vec_array(np.array(v) * 1.5))


def corrupt_sharpness(layer, scene):
    from pxr import Vt

    _edit_attr(layer, DOME, "sgbake:lobes:sharpness", lambda v: Vt.FloatArray([-abs(x) for x in v]))


def corrupt_amplitude(layer, scene):
    _edit_attr(layer, DOME, "sgbake:lobes:amplitude", lambda v: _vec_array(-np.abs(np.array(v)) - 1.0))


def corrupt_asset_missing(layer, scene):
    import os

    os.unlink(_asset_of(layer, MATERIAL, "sgbake:brdf:file"))


def corrupt_asset_unreadable(layer, scene):
    path = _asset_of(layer, DOME, "sgbake:prefiltered:file")
    data = open(path, "rb").read()
    open(path, "wb").write(data[: len(data) // 2])


def corrupt_asset_header_levels(layer, scene):
    from pxr import Vt

    _edit_attr(layer, DOME, "sgbake:prefiltered:sharpness", lambda v: Vt.FloatArray([x * 2 for x in v]))


def corrupt_asset_header_version(layer, scene):
    _rewrite_exr(_asset_of(layer, MATERIAL, "sgbake:brdf:file"), header={"sgbake:formatVersion": 0})


def corrupt_asset_header_lobes(layer, scene):
    _rewrite_exr(_asset_of(layer, MATERIAL, "sgbake:brdf:file"), header={"sgbake:lobes": 7})


def corrupt_asset_values(layer, scene):
    def f(p):
        p = p.copy()
        p.reshape(-1)[3] = np.inf
        return p
    _rewrite_exr(_asset_of(layer, MESH, "sgbake:visibility:file"), pixels=f)


def corrupt_domain(layer, scene):
    _edit_attr(layer, MESH, "sgbake:visibility:samples", lambda v: v + 5)


def corrupt_stale(layer, scene):
    # The input's geometry changes after the bake: the SSDFs no longer describe it.
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(scene))
    UsdGeom.Xformable(stage.GetPrimAtPath(MESH)).AddTranslateOp(opSuffix="moved").Set((0.0, 0.3, 0.0))
    stage.Save()


def corrupt_layer(layer, scene):
    from pxr import Sdf

    lyr = Sdf.Layer.FindOrOpen(str(layer))
    lyr.customLayerData = {}
    lyr.Save()


def corrupt_usd(layer, scene):
    # A material binding that targets a prim that is not a Material is a UsdShade validation error.
    from pxr import Sdf

    lyr = Sdf.Layer.FindOrOpen(str(layer))
    spec = Sdf.CreatePrimInLayer(lyr, Sdf.Path(MESH))
    rel = Sdf.RelationshipSpec(spec, "material:binding", False)
    rel.targetPathList.explicitItems = [Sdf.Path(DOME)]
    lyr.Save()


CORRUPTIONS = [
    (corrupt_schema, "schema"), (corrupt_format_version, "format-version"), (corrupt_token, "token"),
    (corrupt_array_length, "array-length"), (corrupt_non_finite, "non-finite"), (corrupt_unit_axis, "unit-axis"),
    (corrupt_sharpness, "sharpness"), (corrupt_amplitude, "amplitude"), (corrupt_asset_missing, "asset-missing"),
    (corrupt_asset_unreadable, "asset-unreadable"), (corrupt_asset_header_levels, "asset-header"),
    (corrupt_asset_header_version, "asset-header"), (corrupt_asset_header_lobes, "asset-header"),
    (corrupt_asset_values, "asset-values"), (corrupt_domain, "domain"), (corrupt_stale, "stale"),
    (corrupt_layer, "layer"), (corrupt_usd, "usd"),
]


def test_every_check_kind_has_a_corruption_test():
    assert {code for _, code in CORRUPTIONS} == set(CHECKS)


@pytest.mark.parametrize("corrupt, code", CORRUPTIONS, ids=[f.__name__[8:] for f, _ in CORRUPTIONS])
def test_validate_catches(baked, tmp_path, corrupt, code):
    layer, scene, out = copy_baked(baked["spheres"], tmp_path)
    assert validate(layer).valid, validate(layer).to_text()
    corrupt(layer, scene)
    report = validate(layer)
    assert not report.valid
    assert code in {p.code for p in report.problems}, report.to_text()


def test_cli_formats_and_exit_codes(baked, tmp_path):
    layer, scene, out = copy_baked(baked["spheres"], tmp_path)
    ok = CliRunner().invoke(cli, ["validate", str(layer)])
    assert ok.exit_code == 0 and "valid" in ok.output
    corrupt_unit_axis(layer, scene)
    text = CliRunner().invoke(cli, ["validate", str(layer)])
    assert text.exit_code == 1 and "unit-axis" in text.output
    doc = json.loads(CliRunner().invoke(cli, ["validate", str(layer), "--format", "json"]).output)
    assert doc["valid"] is False and doc["problems"][0]["code"] == "unit-axis"
    junit = CliRunner().invoke(cli, ["validate", str(layer), "--format", "junit"])
    assert junit.exit_code == 1
    import xml.etree.ElementTree as ET

    suite = ET.fromstring(junit.output)
    failed = [c.get("name") for c in suite.iter("testcase") if c.find("failure") is not None]
    assert failed == ["unit-axis"] and len(list(suite.iter("testcase"))) == len(CHECKS)
    usage = CliRunner().invoke(cli, ["validate", str(layer), "--format", "yaml"])
    assert usage.exit_code == 2
    missing = CliRunner().invoke(cli, ["validate", str(tmp_path / "none.usda")])
    assert missing.exit_code == 1 and "file not found" in missing.output
