"""The runtime as Vulkan and engines take it: every bundle compiles for Vulkan 1.1 (glslangValidator
-V, no --auto-map-* or -R) as well as GLSL 330 / 450 / ES 300; the SGBAKE_SET_* / SGBAKE_BINDING_*
/ SGBAKE_NAME_* macros reach the SPIR-V and the GL program; the Python mirror of the layout
(sgbake.glsl.layout) matches glslang's reflection; a light with more lobes than the shader holds
is refused by the host; the documented cube-face orientation is the one the chain is built with.

The SPIR-V is read with spirv-dis (names, DescriptorSet and Binding decorations), the GL program
with moderngl on Mesa llvmpipe (a sampler's initial unit and a block's binding point).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sgbake.errors import UsageError
from sgbake.glsl.bundle import PROFILES, bundle, runtime_root
from sgbake.glsl.layout import (BINDINGS, EXAMPLE_DRAW_LAYOUT, EXAMPLE_DRAW_SIZE, EXAMPLE_VIEW_LAYOUT, EXAMPLE_VIEW_SIZE,
                                check_lobe_count, pack_brdf_info)

RUNTIME = runtime_root()
FAMILY_FILES = sorted(p.relative_to(RUNTIME).as_posix() for p in (RUNTIME / "sgbake").glob("*.glsl"))
#: A fragment main Vulkan accepts (outputs need a location there).
STUB_MAIN = "\nlayout(location = 0) out vec4 sgbakeStubColor;\nvoid main() { sgbakeStubColor = vec4(0.0); }\n"
#: The example pair's option sets: each SSDF domain, all of them with occluders, the FAST tier,
#: several BRDF tables per draw.
EXAMPLE_OPTIONS = [
    {},
    {"SGBAKE_EXAMPLE_SSDF_VERTEX": 1},
    {"SGBAKE_EXAMPLE_SSDF_TEXEL": 1},
    {"SGBAKE_EXAMPLE_SSDF_VOLUME": 1, "SGBAKE_SHADE_OCCLUDERS": 1},
    {"SGBAKE_EXAMPLE_SSDF_VERTEX": 1, "SGBAKE_EXAMPLE_SSDF_TEXEL": 1, "SGBAKE_EXAMPLE_SSDF_VOLUME": 1,
     "SGBAKE_SHADE_OCCLUDERS": 1, "SGBAKE_QUALITY_FAST": 1},
    {"SGBAKE_BRDF_LUT_ARRAY": 1, "SGBAKE_EXAMPLE_SSDF_VOLUME": 1},
]
#: Every target: the three GL profiles and Vulkan 1.1 (the 450 bundle; glslang -V defines VULKAN).
TARGETS = list(PROFILES) + ["vulkan"]


def _compile(glslang, tmp_path, source: str, stage: str, target: str, name: str, reflect=False):
    """glslangValidator on ``source``; Vulkan with ``-V --target-env vulkan1.1`` and nothing that
    assigns missing bindings or locations. Returns (SPIR-V path or None, stdout)."""
    src = tmp_path / f"{name}.{stage}"
    src.write_text(source)
    cmd = [glslang, "-S", stage, str(src)]
    spv = None
    if target == "vulkan":
        spv = tmp_path / f"{name}.spv"
        cmd[1:1] = ["-V", "--target-env", "vulkan1.1", "-o", str(spv)] + (["-q"] if reflect else [])
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"{name} ({target}) does not compile:\n{proc.stdout[-3000:]}{proc.stderr}"
    return spv, proc.stdout


def _profile(target):
    return "450" if target == "vulkan" else target


@pytest.fixture(scope="module")
def spirv_dis():
    exe = shutil.which("spirv-dis")
    if exe is None:
        from conftest import require_or_skip

        require_or_skip("spirv-dis not found (apt-get install spirv-tools)")
    return exe


def _resources(spirv_dis, spv: Path) -> dict:
    """name -> (set, binding) of every uniform block and sampler of a SPIR-V module (blocks under
    their block name, as a GL host binds them)."""
    text = subprocess.run([spirv_dis, str(spv)], capture_output=True, text=True, check=True).stdout
    names = dict(re.findall(r'OpName (%\w+) "(\w*)"', text))
    pointee = dict(re.findall(r"(%\w+) = OpTypePointer (?:Uniform|UniformConstant) (%\w+)", text))
    deco = {}
    for target, kind, value in re.findall(r"OpDecorate (%\w+) (DescriptorSet|Binding) (\d+)", text):
        deco.setdefault(target, {})[kind] = int(value)
    out = {}
    for var, ptr in re.findall(r"(%\w+) = OpVariable (%\w+) (?:Uniform|UniformConstant)\b", text):
        if var not in deco:
            continue
        name = names.get(var) or names.get(pointee.get(ptr), "")
        out[name] = (deco[var].get("DescriptorSet"), deco[var].get("Binding"))
    return out


# ------------------------------------------------------------------------------------------------
# every bundle, every target
# ------------------------------------------------------------------------------------------------
@pytest.mark.glslang
@pytest.mark.parametrize("name", FAMILY_FILES + ["sgbake.glsl"])
def test_file_compiles_for_vulkan(glslang, tmp_path, name):
    # Each runtime file alone (its own includes only) and the aggregator, as a fragment shader.
    _compile(glslang, tmp_path, bundle(name, "450") + STUB_MAIN, "frag", "vulkan", name.replace("/", "_"))


@pytest.mark.glslang
@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize("options", EXAMPLE_OPTIONS, ids=lambda d: "+".join(sorted(d)) or "plain")
def test_example_pair_compiles(glslang, tmp_path, options, target):
    for stage, entry in (("frag", "examples/sgbake_example.frag"), ("vert", "examples/sgbake_example.vert")):
        _compile(glslang, tmp_path, bundle(entry, _profile(target), defines=options), stage, target,
                 f"example-{stage}")


@pytest.mark.glslang
@pytest.mark.parametrize("target", TARGETS)
def test_cli_bundles_compile(glslang, tmp_path, target):
    # What `sgbake glsl bundle` writes (the command an engine runs), for each example stage and
    # the aggregator, with an option and a binding override on the command line.
    from click.testing import CliRunner

    from sgbake.cli import cli

    for entry, stage in (("examples/sgbake_example.frag", "frag"), ("examples/sgbake_example.vert", "vert"),
                         ("sgbake.glsl", "frag")):
        out = tmp_path / f"{Path(entry).name}.{target}.glsl"
        res = CliRunner().invoke(cli, ["glsl", "bundle", "--profile", _profile(target), "-o", str(out),
                                       "-D", "SGBAKE_EXAMPLE_SSDF_TEXEL", "-D", "SGBAKE_BINDING_BRDF_LUT=12",
                                       entry], catch_exceptions=False)
        assert res.exit_code == 0, res.output
        source = out.read_text() + (STUB_MAIN if entry == "sgbake.glsl" else "")
        _compile(glslang, tmp_path, source, stage, target, f"cli-{Path(entry).stem}-{stage}")


@pytest.mark.glslang
@pytest.mark.parametrize("target", TARGETS)
def test_brdf_array_option_compiles(glslang, tmp_path, target):
    # sgShade with several tables per draw, and the sampler2DArray twins of brdf.glsl called directly.
    main = """
layout(location = 0) out vec4 o;
void main() {
    SgMaterial m = sgMaterialFromPreviewSurface(vec3(0.5), vec3(0.04), 0.0, 0.4, 1.5, false);
    m.brdfLayer = 2;
    SG lobes[SGBAKE_BRDF_MAX_LOBES];
    sgBrdfLobes(sgBrdfLut, 1, 4, vec2(0.05, 1.0), vec3(0, 0, 1), vec3(0, 0.6, 0.8), 0.4, vec3(0.04), lobes);
    SG one = sgBrdfLobe(sgBrdfLut, 1, 4, vec2(0.05, 1.0), 0, vec3(0, 0, 1), vec3(0, 0.6, 0.8), 0.4, vec3(0.04));
    o = vec4(sgShade(vec3(0.0), vec3(0, 0, 1), vec3(0, 0.6, 0.8), m) + lobes[1].amplitude + one.axis, 1.0);
}
"""
    for tier in ("SGBAKE_QUALITY_DEFAULT", "SGBAKE_QUALITY_FAST"):
        src = bundle("sgbake/shade.glsl", _profile(target), defines={"SGBAKE_BRDF_LUT_ARRAY": 1, tier: 1}) + main
        _compile(glslang, tmp_path, src, "frag", target, f"array-{tier}")


# ------------------------------------------------------------------------------------------------
# bindings, sets and names in the SPIR-V
# ------------------------------------------------------------------------------------------------
def _example_resources(glslang, spirv_dis, tmp_path, defines):
    options = {"SGBAKE_EXAMPLE_SSDF_VOLUME": 1, "SGBAKE_SHADE_OCCLUDERS": 1, **defines}
    frag, _ = _compile(glslang, tmp_path, bundle("examples/sgbake_example.frag", "450", defines=options),
                       "frag", "vulkan", "res-frag")
    vert, _ = _compile(glslang, tmp_path, bundle("examples/sgbake_example.vert", "450", defines=options),
                       "vert", "vulkan", "res-vert")
    return {**_resources(spirv_dis, vert), **_resources(spirv_dis, frag)}


@pytest.mark.glslang
def test_default_bindings_are_the_python_table(glslang, spirv_dis, tmp_path):
    got = _example_resources(glslang, spirv_dis, tmp_path, {})
    want = {name: (0, point) for name, point in BINDINGS.values()}
    assert got == want
    # one descriptor set: no two resources share a binding
    assert len({b for _, b in want.values()}) == len(want)


@pytest.mark.glslang
def test_set_binding_and_name_overrides_reach_the_spirv(glslang, spirv_dis, tmp_path):
    defines = {"SGBAKE_SET": 2, "SGBAKE_SET_LIGHTING": 1, "SGBAKE_BINDING_LIGHTING": 5,
               "SGBAKE_BINDING_BRDF_LUT": 11, "SGBAKE_BINDING_EXAMPLE_VIEW": 0,
               "SGBAKE_NAME_BRDF_LUT": "uBrdfTable", "SGBAKE_NAME_LIGHTING": "EngineLighting",
               "SGBAKE_NAME_PREFILTERED_MAP": "uEnvironment"}
    got = _example_resources(glslang, spirv_dis, tmp_path, defines)
    assert got["EngineLighting"] == (1, 5)
    assert got["uBrdfTable"] == (2, 11)
    assert got["uEnvironment"] == (2, 1)
    assert got["SgbakeExampleView"] == (2, 0)
    assert got["SgbakeOccluders"] == (2, 4)
    assert not {"sgBrdfLut", "SgbakeLighting", "sgPrefilteredMap"} & set(got)


@pytest.mark.glslang
def test_gl_330_and_es_300_get_no_binding_qualifier(glslang, tmp_path):
    # No binding qualifier exists there: the macros expand to std140 alone, whatever is defined.
    for profile in ("330", "es300"):
        src = bundle("examples/sgbake_example.frag", profile,
                     defines={"SGBAKE_BINDING_BRDF_LUT": 11, "SGBAKE_SET": 3, "SGBAKE_EXAMPLE_SSDF_VERTEX": 1})
        path = tmp_path / f"pre-{profile}.frag"
        path.write_text(src)
        pre = subprocess.run([glslang, "-E", "-S", "frag", str(path)], capture_output=True, text=True,
                             check=True, timeout=60).stdout
        code = re.sub(r"\s+", "", re.sub(r"//[^\n]*", "", pre))
        assert "binding" not in code and "set=" not in code
        assert code.count("layout(std140)uniform") == 3  # lighting, BRDF info, draw


def test_overrides_reach_the_gl_program(gl):
    # GL 4.5 (the preview's profile): the layout binding is the sampler's initial unit and the
    # block's initial binding point; the renamed resources are what the host finds by name.
    defines = {"SGBAKE_BINDING_BRDF_LUT": 11, "SGBAKE_BINDING_LIGHTING": 7,
               "SGBAKE_NAME_BRDF_LUT": "uBrdfTable", "SGBAKE_NAME_BRDF_INFO": "EngineBrdf"}
    vert = bundle("examples/sgbake_example.vert", "450", defines=defines)
    frag = bundle("examples/sgbake_example.frag", "450", defines=defines)
    with gl.ctx:  # every GL call inside: leaving the block makes the previous context current
        prog = gl.ctx.program(vertex_shader=vert, fragment_shader=frag)
        try:
            assert prog["uBrdfTable"].value == 11
            assert prog["SgbakeLighting"].binding == 7
            assert prog["sgPrefilteredMap"].value == BINDINGS["PREFILTERED_MAP"][1]
            assert prog["EngineBrdf"].size == 16
            assert "sgBrdfLut" not in prog and "SgbakeBrdfInfo" not in prog
        finally:
            prog.release()


def test_harness_binds_a_renamed_sampler(gl):
    # The harness finds the runtime's declaration through the name macro instead of declaring
    # the sampler a second time (which would not compile).
    faces = np.zeros((6, 2, 2, 4), np.float32)
    faces[..., 0] = np.arange(6, dtype=np.float32)[:, None, None]
    dirs = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    got = gl.run("textureLod(uEnvironment, d, 0.0).r", {"d": dirs}, includes=("sgbake/lighting.glsl",),
                 textures={"uEnvironment": {"kind": "cube", "data": faces}},
                 defines={"SGBAKE_NAME_PREFILTERED_MAP": "uEnvironment"})
    np.testing.assert_array_equal(got, [0.0, 3.0, 5.0])


# ------------------------------------------------------------------------------------------------
# the Python mirror of the block layouts
# ------------------------------------------------------------------------------------------------
def _member_offsets(reflection: str) -> dict:
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\w+): offset (\d+),", reflection, re.M)}


@pytest.mark.glslang
def test_block_layouts_match_glslang_reflection(glslang, tmp_path):
    frag = bundle("examples/sgbake_example.frag", "450", defines={"SGBAKE_EXAMPLE_SSDF_VOLUME": 1})
    # A main that reads every member, so the reflection lists them all.
    def use(name, count):
        if count >= 12:  # the matrices
            return f"{name}[0][0]"
        return f"float({name}[0])" if count > 1 else f"float({name})"

    uses = " + ".join(use(name, count) for name, (_, _, count) in EXAMPLE_DRAW_LAYOUT.items())
    frag = frag.replace("void main() {", f"void main() {{\n    float sgbakeAll = {uses};\n    if (sgbakeAll == 7.0) discard;", 1)
    _, out = _compile(glslang, tmp_path, frag, "frag", "vulkan", "layout", reflect=True)
    vert = bundle("examples/sgbake_example.vert", "450")
    _, out_vert = _compile(glslang, tmp_path, vert, "vert", "vulkan", "layout", reflect=True)
    offsets = {**_member_offsets(out), **_member_offsets(out_vert)}
    for name, (offset, _, _) in {**EXAMPLE_DRAW_LAYOUT, **EXAMPLE_VIEW_LAYOUT}.items():
        assert offsets.get(name) == offset, name
    sizes = dict(re.findall(r"^(\w+): offset -1, type ffffffff, size (\d+)", out + out_vert, re.M))
    # glslang gives the size up to the last member; GL (and the buffer) round it to 16 bytes
    assert -(-int(sizes["SgbakeExampleDraw"]) // 16) * 16 == EXAMPLE_DRAW_SIZE
    assert -(-int(sizes["SgbakeExampleView"]) // 16) * 16 == EXAMPLE_VIEW_SIZE
    assert int(sizes["SgbakeBrdfInfo"]) == len(pack_brdf_info([(4, 0.05, 1.0)])) == 16


def test_brdf_info_rows():
    rows = np.frombuffer(pack_brdf_info([(4, 0.05, 1.0), (3, 0.1, 0.9)], layers=3), np.float32).reshape(3, 4)
    np.testing.assert_allclose(rows, [[4, 0.05, 1, 0], [3, 0.1, 0.9, 0], [0, 0, 1, 0]], rtol=1e-7)
    with pytest.raises(UsageError, match="3 BRDF tables exceed SGBAKE_BRDF_LUT_LAYERS = 2"):
        pack_brdf_info([(4, 0.05, 1.0)] * 3, layers=2)


# ------------------------------------------------------------------------------------------------
# the lobe limit is the host's error, not a silent truncation
# ------------------------------------------------------------------------------------------------
def test_too_many_lobes_is_refused_naming_the_numbers():
    assert check_lobe_count(64, 64) == 64
    with pytest.raises(UsageError) as info:
        check_lobe_count(65, 64)
    message = str(info.value)
    assert "65 lobes" in message and "SGBAKE_LIGHTING_MAX_LOBES = 64" in message and "\n" not in message


def test_renderer_refuses_a_light_larger_than_its_block(gl):
    from sgbake.render.camera import Camera
    from sgbake.render.gl import GLRenderer
    from sgbake.render.inputs import Lighting

    k = 70
    rng = np.random.default_rng(3)
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    light = Lighting(axis, np.full(k, 4.0), np.full((k, 3), 0.1), None)
    tri = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0.0, 0, 1]] * 3), np.array([[0, 1, 2]]), 0)
    cam = Camera.look_at((0, 0, 3), (0, 0, 0), fov_y_degrees=40)
    renderer = GLRenderer(ctx=gl.ctx, max_lobes=64)
    try:
        with pytest.raises(UsageError) as info:
            renderer.render([tri], [{}], light, None, cam, 8, 8)
        message = str(info.value)
        assert "70 lobes" in message and "SGBAKE_LIGHTING_MAX_LOBES = 64" in message
        assert "max_lobes=128" in message
        image, _ = renderer.render([tri], [{}], Lighting(axis[:64], np.full(64, 4.0), np.full((64, 3), 0.1), None),
                                   None, cam, 8, 8)
        assert image[..., 3].max() == 1.0  # 64 lobes fit
    finally:
        renderer.release()


# ------------------------------------------------------------------------------------------------
# the documented face orientation
# ------------------------------------------------------------------------------------------------
def test_documented_cube_faces_are_the_chain_convention():
    # lighting.glsl's header and docs/runtime.md: texel (t, s) of face f at u, v in (-1, 1).
    from sgbake.sphere import cube_directions

    size = 4
    c = 2.0 * (np.arange(size) + 0.5) / size - 1.0
    u, v = np.meshgrid(c, c)  # u along s (columns), v along t (rows)
    one = np.ones_like(u)
    documented = np.stack([np.stack(f, axis=-1) for f in (
        (one, -v, -u), (-one, -v, u), (u, one, v), (u, -one, -v), (u, -v, one), (-u, -v, -one))])
    documented /= np.linalg.norm(documented, axis=-1, keepdims=True)
    np.testing.assert_allclose(cube_directions(size), documented, atol=1e-12)
    text = (RUNTIME / "sgbake" / "lighting.glsl").read_text()
    assert "+X (1, -v, -u)   -X (-1, -v, u)   +Y (u, 1, v)   -Y (u, -1, -v)   +Z (u, -v, 1)   -Z (-u, -v, -1)" in text
    doc = (Path(__file__).resolve().parents[2] / "docs" / "runtime.md").read_text()
    assert "+X (1, -v, -u)" in doc and "-Z (-u, -v, -1)" in doc
