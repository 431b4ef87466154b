"""The KTX2 files uploaded as docs/engine-output.md says, on a real OpenGL driver (Mesa llvmpipe):
the chain's levels as the mips of one GL_RGBA16F cube map, face f to
GL_TEXTURE_CUBE_MAP_POSITIVE_X + f, sample at each texel's direction (docs/runtime.md's table)
the value the chain's own reader gives there; the SSDF atlas as GL_R8 / GL_R16 returns
code / 255 or code / 65535 to texelFetch, which the manifest's constants turn into radians."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sgbake.export import ktx2
from sgbake.export.manifest import manifest_path

pytestmark = pytest.mark.gl

_CUBE = """#version 450
layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer In { vec4 dirs[]; };
layout(std430, binding = 1) writeonly buffer Out { vec4 values[]; };
uniform samplerCube cube;
uniform float lod;
uniform uint count;
void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i < count) values[i] = textureLod(cube, dirs[i].xyz, lod);
}
"""
_ATLAS = """#version 450
layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer In { ivec4 texels[]; };
layout(std430, binding = 1) writeonly buffer Out { vec4 values[]; };
uniform sampler2D atlas;
uniform uint count;
void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i < count) values[i] = texelFetch(atlas, texels[i].xy, 0);
}
"""


def _dispatch(ctx, source, inputs, textures, uniforms):
    prog = ctx.compute_shader(source)
    n = len(inputs)
    src = ctx.buffer(np.ascontiguousarray(inputs).tobytes())
    out = ctx.buffer(reserve=n * 16)
    src.bind_to_storage_buffer(0)
    out.bind_to_storage_buffer(1)
    for unit, (name, tex) in enumerate(textures.items()):
        tex.use(location=unit)
        prog[name].value = unit
    for name, value in dict(uniforms, count=n).items():
        prog[name].value = value
    prog.run(group_x=(n + 63) // 64)
    ctx.memory_barrier()
    values = np.frombuffer(out.read(), np.float32).reshape(n, 4).copy()
    for obj in (prog, src, out):
        obj.release()
    return values


def _cube_texture(ctx, texture):
    """Level m, face f of the KTX2 cube -> ``glTexSubImage2D(GL_TEXTURE_CUBE_MAP_POSITIVE_X + f, m,
    ..., GL_RGBA, GL_HALF_FLOAT, bytes)`` of a GL_RGBA16F cube map: the level's bytes as stored."""
    import ctypes

    import moderngl

    from sgbake.glsl.context import gl_function

    size = texture.width
    tex = ctx.texture_cube((size, size), 4, None, dtype="f2")
    tex.build_mipmaps(0, len(texture.levels) - 1)
    tex.use(location=0)
    sub2d = gl_function("glTexSubImage2D", None, *([ctypes.c_uint] + [ctypes.c_int] * 6 + [ctypes.c_uint, ctypes.c_void_p]))
    for m, level in enumerate(texture.levels):
        for f in range(6):
            face = np.ascontiguousarray(level[0, f])
            sub2d(0x8515 + f, m, 0, 0, face.shape[1], face.shape[0], 0x1908, 0x140B, face.ctypes.data)
    tex.filter = (moderngl.NEAREST_MIPMAP_NEAREST, moderngl.NEAREST)
    return tex


def test_chain_cube_and_ssdf_atlas_as_an_engine_uploads_them(studio_texel, gl):
    from sgbake.lighting.chain import load_prefiltered

    ctx = gl.ctx
    gl._make_current()
    root = studio_texel.layer.parent
    manifest = json.loads(manifest_path(studio_texel.layer).read_text())
    entry = manifest["lighting"]["prefiltered"]["texture"]
    texture = ktx2.read(root / entry["file"])
    chain = load_prefiltered(root / entry["file"].replace(".ktx2", ".exr"))
    cube = _cube_texture(ctx, texture)
    try:
        for m in range(len(texture.levels)):
            s = texture.levels[m].shape[2]
            u = 2 * (np.arange(s) + 0.5) / s - 1
            uu, vv = np.meshgrid(u, u)
            one = np.ones_like(uu)
            table = [(one, -vv, -uu), (-one, -vv, uu), (uu, one, vv), (uu, -one, -vv), (uu, -vv, one), (-uu, -vv, -one)]
            dirs = np.concatenate([np.stack(d, -1).reshape(-1, 3) for d in table])
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            got = _dispatch(ctx, _CUBE, np.pad(dirs, ((0, 0), (0, 1))).astype(np.float32), {"cube": cube},
                            {"lod": float(m)})
            want = chain.sample_level(m, dirs)
            assert np.allclose(got[:, :3], want, rtol=2.0 ** -10, atol=1e-6), m   # half's rounding
    finally:
        cube.release()

    for mesh in manifest["meshes"]:
        vis = mesh["visibility"]
        atlas = ktx2.read(root / vis["atlas"]["file"])
        codes = atlas.levels[0][0, 0, :, :, 0]
        dtype = "f1" if codes.dtype == np.uint8 else "nu2"
        tex = ctx.texture((codes.shape[1], codes.shape[0]), 1, codes.tobytes(), dtype=dtype)
        try:
            ys, xs = np.mgrid[0:codes.shape[0]:7, 0:codes.shape[1]:5]
            texels = np.stack([xs.ravel(), ys.ravel(), 0 * xs.ravel(), 0 * xs.ravel()], -1).astype(np.int32)
            v = _dispatch(ctx, _ATLAS, texels, {"atlas": tex}, {})[:, 0]
            k = codes[ys.ravel(), xs.ravel()].astype(np.float64)
            assert np.allclose(v, k / np.iinfo(codes.dtype).max, rtol=0, atol=1e-6)   # UNORM: k / (2^B - 1)
            d = v * vis["encoding"]["dequantize"][0] + vis["encoding"]["dequantize"][1]
            from sgbake.visibility.ssdf import dequantize

            want = dequantize(k, vis["encoding"]["bits"], vis["maxDistance"])
            assert np.allclose(d, want, rtol=0, atol=1e-5)   # float32 sampler and constants
        finally:
            tex.release()
