"""The schema plug-in: registered prim definitions match the documented spec, and both usda files agree."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import sgbake.usd  # noqa: F401  (registers the plug-in before any stage opens)
from sgbake.usd import SCHEMA_NAMES, register_schemas
from sgbake.usd._spec import SCHEMAS

ROOT = Path(__file__).resolve().parents[2]

# The property names the asset contract fixes (renaming needs a format-version bump): checked literally so
# that a rename in _spec.py cannot pass unnoticed.
REQUIRED = {
    "SgbakeEnvironmentAPI": {"sgbake:lobes:axis": "vector3f[]", "sgbake:lobes:sharpness": "float[]",
                             "sgbake:lobes:amplitude": "color3f[]", "sgbake:prefiltered:file": "asset",
                             "sgbake:prefiltered:sharpness": "float[]"},
    "SgbakeBrdfAPI": {"sgbake:brdf:model": "token", "sgbake:brdf:file": "asset"},
    "SgbakeVisibilityAPI": {"sgbake:visibility:domain": "token", "sgbake:visibility:file": "asset"},
    "SgbakeOccluderAPI": {"sgbake:occluder:spheres": "float4[]"},
}


def test_register_is_idempotent_and_names_all_schemas():
    assert register_schemas() == list(SCHEMA_NAMES)
    assert register_schemas() == list(SCHEMA_NAMES)
    assert set(SCHEMA_NAMES) == set(REQUIRED)


@pytest.mark.parametrize("schema", SCHEMA_NAMES)
def test_prim_definition_matches_spec(schema):
    from pxr import Sdf, Usd

    applies_to, props, _ = SCHEMAS[schema]
    registry = Usd.SchemaRegistry()
    definition = registry.FindAppliedAPIPrimDefinition(schema)
    assert definition is not None
    assert sorted(definition.GetPropertyNames()) == sorted(props)
    assert list(registry.GetAPISchemaCanOnlyApplyToTypeNames(schema)) == [applies_to]
    for name, type_name in REQUIRED[schema].items():
        assert props[name][0] == type_name
    for name, (type_name, uniform, fallback, allowed, doc) in props.items():
        attr = definition.GetAttributeDefinition(name)
        assert str(attr.GetTypeName()) == type_name, name
        want = Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying
        assert attr.GetVariability() == want, name
        value = attr.GetFallbackValue()
        if type_name == "asset":
            assert value.path == fallback
        elif type_name.endswith("[]"):
            assert len(value) == 0
        else:
            assert value == fallback, name
        if allowed:
            assert list(attr.GetMetadata("allowedTokens")) == allowed
            assert fallback in allowed
        # usdLux style: every property says what it is and its units or allowed values.
        assert len(attr.GetDocumentation()) > 40, name


def test_schema_source_and_generated_agree():
    from pxr import Sdf

    source = Sdf.Layer.FindOrOpen(str(ROOT / "schemas" / "schema.usda"))
    generated = Sdf.Layer.FindOrOpen(str(ROOT / "schemas" / "generatedSchema.usda"))
    for schema, (_, props, _) in SCHEMAS.items():
        s, g = source.GetPrimAtPath(f"/{schema}"), generated.GetPrimAtPath(f"/{schema}")
        assert s is not None and g is not None
        assert sorted(s.properties.keys()) == sorted(g.properties.keys()) == sorted(props)
        for name in props:
            a, b = s.properties[name], g.properties[name]
            assert a.typeName == b.typeName and a.variability == b.variability
            assert a.default == b.default
            assert a.documentation == b.customData["userDocBrief"]


def test_plug_info_declares_codeless_single_apply_schemas():
    info = json.loads((ROOT / "schemas" / "plugInfo.json").read_text())
    types = info["Plugins"][0]["Info"]["Types"]
    assert set(types) == set(SCHEMA_NAMES)
    for name, entry in types.items():
        assert entry["schemaKind"] == "singleApplyAPI" and entry["schemaIdentifier"] == name


def test_apply_only_where_documented():
    from pxr import Usd

    stage = Usd.Stage.CreateInMemory()
    dome = stage.DefinePrim("/Dome", "DomeLight")
    mesh = stage.DefinePrim("/Mesh", "Mesh")
    assert dome.CanApplyAPI("SgbakeEnvironmentAPI")
    assert not mesh.CanApplyAPI("SgbakeEnvironmentAPI")
    assert mesh.CanApplyAPI("SgbakeVisibilityAPI")
    # Occluder spheres go on any transformable prim (a moving mesh, or the Xform of a sphere set)
    # and on nothing else.
    xform = stage.DefinePrim("/Xform", "Xform")
    scope = stage.DefinePrim("/Scope", "Scope")
    assert mesh.CanApplyAPI("SgbakeOccluderAPI") and xform.CanApplyAPI("SgbakeOccluderAPI")
    assert not scope.CanApplyAPI("SgbakeOccluderAPI") and not dome.GetTypeName() == "Scope"
    dome.ApplyAPI("SgbakeEnvironmentAPI")
    # The fallback comes from the registered definition, not from authored data.
    assert dome.GetAttribute("sgbake:prefiltered:layout").Get() == "cube"
    assert dome.GetAttribute("sgbake:lobes:fitError").Get() == -1.0


def test_fresh_process_registers_before_first_stage(tmp_path):
    # A new interpreter that imports sgbake.usd first must see the schemas on a stage it opens.
    code = ("import sgbake.usd; from pxr import Usd; s = Usd.Stage.CreateInMemory(); "
            "p = s.DefinePrim('/D', 'DomeLight'); p.ApplyAPI('SgbakeEnvironmentAPI'); "
            "print(p.GetAttribute('sgbake:prefiltered:layout').Get())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "cube"
