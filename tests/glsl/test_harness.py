"""The parity harness itself, on Mesa llvmpipe: inputs, outputs, uniforms, textures, errors.

Texture tests compare against values computed here in numpy from the same texel data (nearest
lookups must return texels exactly; a linear lookup halfway between two texels their mean).
"""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.errors import UsageError
from sgbake.glsl.harness import ShaderCompileError
from sgbake.sphere import cube_directions, direction_to_cube

pytestmark = pytest.mark.gl

RNG = np.random.default_rng(1234)


def test_scalar_and_vector_inputs(gl):
    x = RNG.uniform(-3, 3, 100)
    v = RNG.normal(size=(100, 3))
    q = RNG.normal(size=(100, 4))
    uv = RNG.normal(size=(100, 2))
    out = gl.run("vec4(v * x, q.w) + vec4(uv, 0.0, 0.0)", {"x": x, "v": v, "q": q, "uv": uv},
                 output="vec4", includes=())
    assert out.dtype == np.float32 and out.shape == (100, 4)
    expect = np.concatenate([v * x[:, None], q[:, 3:]], axis=1) + np.pad(uv, ((0, 0), (0, 2)))
    # one float32 multiply and add: a few ulp of values up to ~30
    np.testing.assert_allclose(out, expect, rtol=1e-6, atol=1e-5)


def test_integer_inputs_and_body(gl):
    i = np.arange(50)
    k = np.stack([i, 2 * i], axis=1)
    out = gl.run(None, {"i": i, "k": k}, output="vec2", includes=(),
                 body="int s = i * i;\nresult = vec2(float(s), float(k.y - k.x));")
    np.testing.assert_array_equal(out, np.stack([i * i, i], axis=1).astype(np.float32))


def test_vec3_output_and_defines(gl):
    x = np.linspace(0, 1, 7)
    out = gl.run("vec3(x, SCALE * x, 1.0)", {"x": x}, output="vec3", includes=(),
                 defines={"SCALE": "3.0"})
    np.testing.assert_allclose(out, np.stack([x, 3 * x, np.ones_like(x)], 1), rtol=1e-6)


def test_uniforms(gl):
    x = np.arange(4, dtype=np.float64)
    prelude = "uniform float a; uniform vec3 b[2]; uniform int c;"
    out = gl.run("x + a + b[1].y + float(c)", {"x": x}, includes=(), prelude=prelude,
                 uniforms={"a": 0.5, "b": [[0, 0, 0], [0, 10, 0]], "c": 100})
    np.testing.assert_array_equal(out, (x + 110.5).astype(np.float32))
    with pytest.raises(UsageError, match="not declared"):
        gl.run("x", {"x": x}, includes=(), uniforms={"nothere": 1.0})


def test_large_n_is_chunked(gl):
    # 1e6 elements: more than one dispatch (Harness.CHUNK); every element must land in place.
    n = 1_000_000
    i = np.arange(n)
    out = gl.run("float(i) * 0.5", {"i": i}, includes=())
    assert out.shape == (n,)
    np.testing.assert_array_equal(out, (i * 0.5).astype(np.float32))


def test_empty_input(gl):
    assert gl.run("x", {"x": np.zeros(0)}, includes=()).shape == (0,)


def test_texture_2d_nearest_and_linear(gl):
    img = RNG.uniform(size=(4, 8, 3)).astype(np.float32)
    rows, cols = np.meshgrid(np.arange(4), np.arange(8), indexing="ij")
    uv = np.stack([(cols.ravel() + 0.5) / 8, (rows.ravel() + 0.5) / 4], axis=1)
    got = gl.run("texture(tex, uv).rgb", {"uv": uv}, output="vec3", includes=(),
                 textures={"tex": dict(kind="2d", data=img, filter="nearest")})
    np.testing.assert_array_equal(got, img.reshape(-1, 3))  # exact texel fetch
    mid = np.array([[1.0 / 8, 0.5 / 4]])  # halfway between texels (0, 0) and (0, 1)
    got = gl.run("texture(tex, uv).rgb", {"uv": mid}, output="vec3", includes=(),
                 textures={"tex": dict(kind="2d", data=img)})
    # llvmpipe filters with 8-bit sub-texel weights: the midpoint weight 0.5 is exact
    np.testing.assert_allclose(got[0], 0.5 * (img[0, 0] + img[0, 1]), rtol=1e-6)


def test_texture_array_and_levels(gl):
    data = RNG.uniform(size=(3, 4, 4, 2)).astype(np.float32)
    got = gl.run("texture(ta, vec3(uv, layer)).rg", {"uv": np.array([[0.125, 0.375]] * 3),
                 "layer": np.arange(3.0)}, output="vec2", includes=(),
                 textures={"ta": dict(kind="2darray", data=data, filter="nearest")})
    np.testing.assert_array_equal(got, data[:, 1, 0])
    levels = [np.full((2, 8 >> k, 8 >> k, 1), float(k + 1), np.float32) for k in range(4)]
    lod = np.array([0.0, 1.0, 2.0, 3.0, 1.5])
    got = gl.run("textureLod(ta, vec3(0.3, 0.6, 1.0), lod).r", {"lod": lod}, includes=(),
                 textures={"ta": dict(kind="2darray", levels=levels)})
    # each level is constant k + 1; trilinear between levels 1 and 2 at lod 1.5 gives 2.5
    np.testing.assert_allclose(got, [1, 2, 3, 4, 2.5], rtol=1e-6)


def test_cube_map_orientation_matches_sphere(gl):
    # Store each texel's own centre direction; a nearest lookup of a direction must return the
    # centre of the texel that sgbake.sphere.direction_to_cube puts it in.
    size = 8
    cube = cube_directions(size).astype(np.float32)
    d = RNG.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    got = gl.run("texture(cm, d).rgb", {"d": d}, output="vec3", includes=(),
                 textures={"cm": dict(kind="cube", data=cube, filter="nearest")})
    face, s, t = direction_to_cube(d)
    i = np.clip((s * size).astype(int), 0, size - 1)
    j = np.clip((t * size).astype(int), 0, size - 1)
    expect = cube[face, j, i]
    # directions within 1e-4 of a texel edge may round either way in float32
    edge = (np.minimum(np.abs(s * size - np.round(s * size)), np.abs(t * size - np.round(t * size)))
            < 1e-3)
    np.testing.assert_array_equal(got[~edge], expect[~edge])


def test_cube_levels(gl):
    levels = [np.full((6, 8 >> k, 8 >> k, 3), float(k), np.float32) for k in range(4)]
    d = np.array([[1.0, 0.2, 0.1]] * 4)
    got = gl.run("textureLod(cm, d, lod).g", {"d": d, "lod": np.arange(4.0)}, includes=(),
                 textures={"cm": dict(kind="cube", levels=levels)})
    np.testing.assert_array_equal(got, np.arange(4.0, dtype=np.float32))


def test_compile_error_maps_to_source_line(gl):
    with pytest.raises(ShaderCompileError) as info:
        gl.run("x + undefinedThing", {"x": np.zeros(3)}, includes=("sgbake/sg.glsl",))
    msg = str(info.value)
    assert "<expression>:1" in msg and "undefinedThing" in msg
    with pytest.raises(ShaderCompileError) as info:
        gl.run("helper(x)", {"x": np.zeros(3)}, includes=(),
               prelude="float helper(float x) {\n    return x +;\n}")
    assert "<prelude>:2" in str(info.value)


@pytest.mark.parametrize("kwargs,match", [
    (dict(expression="x", inputs={"x": np.zeros(3), "y": np.zeros(4)}), "elements"),
    (dict(expression="x", inputs={"x": np.zeros((3, 5))}), "shape"),
    (dict(expression="x", inputs={}), "at least one"),
    (dict(expression="x", inputs={"x": np.zeros(3)}, output="mat3"), "output"),
    (dict(expression=None, inputs={"x": np.zeros(3)}), "exactly one"),
    (dict(expression="x", inputs={"x": np.zeros(3)}, textures={"t": dict(kind="3d", data=np.zeros((2, 2, 1)))}),
     "kind"),
    (dict(expression="x", inputs={"x": np.zeros(3)},
          textures={"t": dict(kind="cube", data=np.zeros((6, 2, 3, 1)))}), "cube"),
    (dict(expression="x", inputs={"x": np.zeros(3)},
          textures={"t": dict(kind="2d", levels=[np.zeros((4, 4, 1)), np.zeros((3, 2, 1))])}), "halve"),
])
def test_usage_errors(gl, kwargs, match):
    kwargs.setdefault("includes", ())
    with pytest.raises(UsageError, match=match):
        gl.run(**kwargs)


def test_context_stays_usable_between_runs(gl):
    # Teammates use gl.ctx directly (textures, framebuffers) between runs: it must stay current.
    gl.run("x", {"x": np.zeros(2)}, includes=())
    from sgbake.glsl.context import describe

    info = describe(gl.ctx)
    assert "llvmpipe" in (info["renderer"] or "").lower() or info["renderer"]
    assert info["version_code"] >= 450
    tex = gl.ctx.texture((2, 2), 1, np.arange(4, dtype=np.float32).tobytes(), dtype="f4")
    assert np.array_equal(np.frombuffer(tex.read(), np.float32), np.arange(4, dtype=np.float32))
    tex.release()


def test_texture_wrap_modes(gl):
    img = np.arange(4, dtype=np.float32).reshape(1, 4, 1)  # one row: 0 1 2 3
    uv = np.array([[-0.125, 0.5], [1.125, 0.5]])  # half a texel outside each edge
    clamp = gl.run("texture(t, uv).r", {"uv": uv}, includes=(),
                   textures={"t": dict(kind="2d", data=img, filter="nearest")})
    np.testing.assert_array_equal(clamp, [0.0, 3.0])
    wrap = gl.run("texture(t, uv).r", {"uv": uv}, includes=(),
                  textures={"t": dict(kind="2d", data=img, filter="nearest", wrap=("repeat", "clamp"))})
    np.testing.assert_array_equal(wrap, [3.0, 0.0])
    with pytest.raises(UsageError, match="wrap"):
        gl.run("texture(t, uv).r", {"uv": uv}, includes=(),
               textures={"t": dict(kind="2d", data=img, wrap="mirror")})


def test_uniform_block(gl):
    # std140: a vec4 then a float (offset 16); the caller packs the bytes.
    block = np.zeros(8, np.float32)
    block[:4] = [1, 2, 3, 4]
    block[4] = 10
    prelude = "layout(std140) uniform Params { vec4 p; float q; };"
    out = gl.run("x * p.y + q", {"x": np.arange(3.0)}, includes=(), prelude=prelude,
                 uniforms={"Params": block.tobytes()})
    np.testing.assert_array_equal(out, [10.0, 12.0, 14.0])


def test_sampler_declared_by_an_include_is_not_redeclared(gl, tmp_path):
    # shade.glsl-style files declare their own sampler uniforms; the harness must bind, not redeclare.
    img = np.full((2, 2, 1), 7.0, np.float32)
    out = gl.run("texture(sgTex, vec2(0.5)).r", {"x": np.zeros(2)}, includes=(),
                 prelude="uniform sampler2D sgTex;", textures={"sgTex": dict(kind="2d", data=img)})
    np.testing.assert_array_equal(out, [7.0, 7.0])


def test_context_error_is_typed_and_one_line(gl):
    from sgbake.errors import EnvironmentError_
    from sgbake.glsl.context import create_context

    # No Mesa release gives OpenGL 9.9: a real failure of the real driver, which names the
    # driver it found (so the message does not send the user to install packages they have).
    try:
        with pytest.raises(EnvironmentError_) as info:
            create_context(990)
    finally:
        gl.run("x", {"x": np.zeros(1)}, includes=())  # the probe context was current: restore
    message = str(info.value)
    assert "OpenGL 9.9" in message and "is older" in message and "\n" not in message


def test_cube_maps_filter_seamlessly(gl):
    # Faces hold their index (0..5). Just inside +X next to its edge with +Y, linear filtering
    # reaches half a texel over the edge: seamless filtering blends in +Y (value 2), per-face
    # clamping would return +X's 0.
    faces = np.repeat(np.arange(6, dtype=np.float32), 4).reshape(6, 2, 2, 1)
    d = np.array([[1.0, 1.0 - 1e-3, 0.0]])
    got = gl.run("texture(cm, normalize(d)).r", {"d": d}, includes=(),
                 textures={"cm": dict(kind="cube", data=faces)})
    assert 0.9 < got[0] < 1.1, got  # 0.5 * (0 + 2) up to the 1e-3 offset and 8-bit weights
