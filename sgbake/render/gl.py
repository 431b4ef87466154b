"""The GL preview: meshes shaded by ``runtime_glsl/sgbake/shade.glsl`` in a headless OpenGL context.

It uses the runtime exactly as an engine would: the example shaders of ``runtime_glsl/examples``
bundled for GLSL 4.5 core, the ``SgbakeLighting`` uniform block of ``sgbake/lighting.glsl`` (packed
by :func:`sgbake.lighting.runtime.pack_lighting_block`, the layout of lighting.glsl's header), the
baked prefiltered chain as the ``sgPrefilteredMap`` cube texture (level m of the ``cube-mip-strip``
EXR as mip m, trilinear, seamless cube filtering on), one ``sgBrdfLut`` per material (or all of
them as the layers of one texture array with ``SGBAKE_BRDF_LUT_ARRAY``) and its ``SgbakeBrdfInfo``
block, the example's ``SgbakeExampleView`` / ``SgbakeExampleDraw`` blocks
(:mod:`sgbake.glsl.layout`; every block and texture at ``runtime_glsl/sgbake/bindings.glsl``'s
default binding and bound by name as well), an offscreen
RGBA32F framebuffer with a depth buffer (no multisampling: one sample per pixel centre, like the
reference's primary rays). Output rows are flipped so that row 0 is the top of the picture
(OpenGL's origin is bottom-left). A scene without a chain (a diffuse-only bake) is shaded with
J = 0: no specular term, as the Python twin does.

Visibility: the SSDF asset of each mesh, any domain, through the example's
``SGBAKE_EXAMPLE_SSDF_VERTEX`` / ``_TEXEL`` / ``_VOLUME`` options (``sgbake/visibility.glsl``;
``sgSsdfEnabled`` picks the domain per draw). Meshes are drawn de-indexed, each corner carrying the
SSDF sample indices of its triangle and its barycentric coordinates (vertex domain: the fragment
interpolates the three vertices' signed distances, Wang et al. 2009, before turning them into
visible fractions), or its lightmap coordinates (texel domain: the mesh is drawn with the asset's
lightmap triangles, whose vertices xatlas may have split along chart seams); the volume domain
reads the probe grid at the fragment's position. A mesh without an asset (nothing occludes it) is
shaded unoccluded, which is then exact.

Dynamic occluders: ``render(..., spheres=(M, 4))`` draws with the program compiled with
``SGBAKE_SHADE_OCCLUDERS`` (``sgbake/occluders.glsl``; the spheres in the ``SgbakeOccluders``
block, :func:`occluder_block`), whose unblocked fraction multiplies every lobe's SSDF visibility;
without ``spheres`` the static program (occluders compiled out) draws the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgbake.errors import UsageError
from sgbake.glsl.layout import (BINDINGS, EXAMPLE_DRAW_LAYOUT, EXAMPLE_DRAW_SIZE, EXAMPLE_VIEW_LAYOUT, EXAMPLE_VIEW_SIZE,
                                binding, check_lobe_count, mat3_std140, pack_block, pack_brdf_info)


def _set(program, name, value):
    """Set a uniform if the program uses it (a shader that ignores one lets the linker drop it)."""
    if name in program:
        program[name].value = value


_GL_TEXTURE_CUBE_MAP_SEAMLESS = 0x884F
_GL_TEXTURE_CUBE_MAP_POSITIVE_X = 0x8515
_GL_RGBA, _GL_FLOAT = 0x1908, 0x1406

#: lighting.glsl's defaults for the block's array sizes (SGBAKE_LIGHTING_MAX_LOBES / _LEVELS).
MAX_LOBES, MAX_LEVELS = 64, 16
#: The most lobes a block can hold in the 16 KiB every GL 3.3 / ES 3.0 driver guarantees for a
#: uniform block (GL_MAX_UNIFORM_BLOCK_SIZE): 32 bytes a lobe plus 4 MAX_LEVELS + 32 bytes.
LOBE_LIMIT = (16384 - 4 * MAX_LEVELS - 32) // 32


def block_lobes(count: int) -> int:
    """``SGBAKE_LIGHTING_MAX_LOBES`` for ``count`` lobes: lighting.glsl's 64, else ``count``
    rounded up to a multiple of 64 (one program per size; :class:`UsageError` past LOBE_LIMIT)."""
    count = int(count)
    if count > LOBE_LIMIT:
        raise UsageError(f"{count} lighting lobes exceed the {LOBE_LIMIT} a 16 KiB uniform block holds")
    return min(max(MAX_LOBES, -(-count // 64) * 64), LOBE_LIMIT)


def _lighting_block(lighting, max_lobes: int = MAX_LOBES) -> bytes:
    """The ``SgbakeLighting`` block (std140, lighting.glsl's layout; levels sharpest first)."""
    from sgbake.lighting.runtime import pack_lighting_block

    k = len(lighting.sharpness)
    env = lighting.prefiltered
    level_sharpness = [] if env is None else np.asarray(env.sharpness, np.float64)
    # More lobes than the program's arrays hold: the shader would read the first max_lobes only.
    if k > max_lobes:
        check_lobe_count(k, max_lobes, hint=f"make the renderer with max_lobes={block_lobes(k)}")
    if len(level_sharpness) > MAX_LEVELS:
        raise UsageError(f"{len(level_sharpness)} prefiltered levels exceed SGBAKE_LIGHTING_MAX_LEVELS = {MAX_LEVELS}")
    return pack_lighting_block(lighting.axis, lighting.sharpness, lighting.amplitude, level_sharpness,
                               max_lobes=max_lobes, max_levels=MAX_LEVELS,
                               scale=tuple(float(x) for x in np.broadcast_to(lighting.scale, 3)))


def _cube_levels(env):
    """The chain's levels as RGBA float32 ``(6, S_m, S_m, 4)``, checked to form a mip chain."""
    from sgbake.errors import AssetError

    levels = env.levels
    s0 = int(levels[0].shape[1])
    out = []
    for m, lv in enumerate(levels):
        size = s0 >> m
        if size == 0:
            raise AssetError(f"prefiltered chain has {len(levels)} levels, a {s0}-texel cube has "
                             f"{s0.bit_length()} mips", getattr(env, "path", None))
        if lv.shape[:3] != (6, size, size):
            raise AssetError(f"prefiltered level {m} is {tuple(lv.shape[:3])}, a mip chain needs "
                             f"(6, {size}, {size})", getattr(env, "path", None))
        rgba = np.ones((6, size, size, 4), np.float32)
        rgba[..., :3] = lv[..., :3]
        out.append(rgba)
    return out


def _prefiltered_texture(ctx, env):
    """Upload the chain as one cube map, level m as mip m (lighting.glsl's ``sgPrefilteredMap``)."""
    import ctypes

    import moderngl

    from sgbake.glsl.context import gl_function

    levels = _cube_levels(env)
    s0 = levels[0].shape[1]
    tex = ctx.texture_cube((s0, s0), 4, np.ascontiguousarray(levels[0]).tobytes(), dtype="f4")
    if len(levels) > 1:
        tex.build_mipmaps(0, len(levels) - 1)  # allocates mips 1..M-1; their contents are replaced
        tex.use(location=0)
        # moderngl 5.13's TextureCube.write has no mip level: the raw call, as the GL harness does.
        sub2d = gl_function("glTexSubImage2D", None, *([ctypes.c_uint] + [ctypes.c_int] * 6
                                                       + [ctypes.c_uint, ctypes.c_void_p]))
        for m, lv in enumerate(levels[1:], start=1):
            for face in range(6):
                f = np.ascontiguousarray(lv[face])
                sub2d(_GL_TEXTURE_CUBE_MAP_POSITIVE_X + face, m, 0, 0, f.shape[1], f.shape[0],
                      _GL_RGBA, _GL_FLOAT, f.ctypes.data)
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
    else:
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
    return tex


#: occluders.glsl's default for ``SGBAKE_OCCLUDERS_MAX``, and the most spheres a 16 KiB uniform
#: block (the GL 3.3 / ES 3.0 minimum) holds: 16 bytes a sphere after the 16-byte count.
MAX_OCCLUDERS = 64
OCCLUDER_LIMIT = (16384 - 16) // 16


def occluder_block(spheres, max_occluders: int = MAX_OCCLUDERS) -> bytes:
    """The ``SgbakeOccluders`` block (std140: ``ivec4 sgOccluderCount``, x = M, then
    ``vec4 sgOccluderSpheres[max_occluders]``, centre xyz and radius w, world space) for ``spheres``
    ``(M, 4)``; :class:`UsageError` for M > ``max_occluders``, a bad shape, a non-finite value or a
    negative radius."""
    s = np.asarray(spheres, np.float64)
    if s.size == 0:
        s = np.zeros((0, 4))
    elif s.ndim != 2 or s.shape[1] != 4:
        raise UsageError(f"spheres must have shape (M, 4), got {s.shape}")
    if len(s) > max_occluders:
        raise UsageError(f"{len(s)} occluder spheres exceed SGBAKE_OCCLUDERS_MAX = {max_occluders}")
    if not np.all(np.isfinite(s)) or np.any(s[:, 3] < 0.0):
        raise UsageError("occluder spheres must be finite with radii >= 0")
    block = np.zeros((1 + max_occluders, 4), np.float32)
    block[1:1 + len(s)] = s
    count = np.zeros(4, np.int32)
    count[0] = len(s)
    return count.tobytes() + block[1:].tobytes()


#: ``sgSsdfEnabled`` of the example fragment shader for each asset domain (0: unoccluded).
#: ``sgSsdfEnabled`` of each domain; ``none``: a moving prim nothing of its own occludes, drawn
#: for its static-scene share (``MeshSsdf.scene``) alone.
DOMAIN_CODES = {"none": 0, "vertex": 1, "texel": 2, "volume": 3}


@dataclass
class MeshSsdf:
    """One mesh's SSDF asset prepared for upload (any domain).

    Attributes
    ----------
    domain : {"vertex", "texel", "volume", "none"}
    atlas : ndarray of shape (rows T, per_row T), float32
        Signed distances in radians (already dequantized), tiles with gutters.
    tile_size, gutter, stored_resolution, per_row : int
    vertex_samples : ndarray of shape (V,), int or None
        Vertex domain: the SSDF sample of every vertex of the mesh as drawn.
    uv_vertex, uv_faces, uvs : ndarray or None
        Texel domain: the lightmap's own triangles (``uv_faces`` into ``uvs``; ``uv_vertex``, the
        mesh vertex of each lightmap vertex), which the mesh is drawn with.
    lightmap_size : tuple of int or None
        Texel domain: lightmap width and height.
    dims, box : ndarray or None
        Volume domain: probes per axis ``(3,)`` and the grid's corners ``(2, 3)``.
    frame : ndarray of shape (3, 3) or None
        A moving prim's own SSDF (``sgbake:visibility:space`` local): the rotation taking world
        directions into the prim's frame (``sgSsdfFrame``); None: world.
    scene : MeshSsdf or None
        A moving prim: the static scene's probe volume (``sgbake:visibility:sceneFile``), whose
        share (``sgSsdfSceneShare``) multiplies every lobe's visible fraction.
    """

    domain: str
    atlas: np.ndarray
    tile_size: int
    gutter: int
    stored_resolution: int
    per_row: int
    vertex_samples: np.ndarray | None = None
    uv_vertex: np.ndarray | None = None
    uv_faces: np.ndarray | None = None
    uvs: np.ndarray | None = None
    lightmap_size: tuple | None = None
    dims: np.ndarray | None = None
    box: np.ndarray | None = None
    frame: np.ndarray | None = None
    scene: "MeshSsdf | None" = None

    @property
    def code(self) -> int:
        return DOMAIN_CODES[self.domain]

    @staticmethod
    def from_asset(asset, vertices, tolerance: float = 1e-5, region=None) -> "MeshSsdf":
        """Prepare ``asset`` for the mesh with ``vertices`` (world space, as drawn); ``region``:
        the mesh's region of a lightmap atlas shared by several meshes
        (:func:`sgbake.visibility.texel.region_extras`; None for an asset of one mesh).

        Vertex domain: the mesh's vertices are matched to the asset's samples by position (the
        baker may weld or reorder vertices). Texel domain: the asset's lightmap triangles index
        the mesh's vertices, which must all exist, and its covered texels must lie in the mesh's
        bounds. Either check failing (beyond ``tolerance`` x the mesh size) is an
        :class:`~sgbake.errors.AssetError` naming the asset: it is stale.
        """
        from sgbake.errors import AssetError
        from sgbake.visibility.asset import pack_atlas

        vertices = np.asarray(vertices, np.float64)
        size = float(np.linalg.norm(vertices.max(0) - vertices.min(0))) or 1.0
        atlas, per_row = pack_atlas(np.asarray(asset.tiles, np.float32))
        common = dict(domain=asset.domain, atlas=atlas, tile_size=int(asset.tiles.shape[1]), gutter=asset.gutter,
                      stored_resolution=asset.stored_resolution, per_row=per_row)
        if asset.domain == "vertex":
            from scipy.spatial import cKDTree

            dist, index = cKDTree(asset.positions).query(vertices)
            if np.any(dist > tolerance * size):
                raise AssetError(f"{int(np.sum(dist > tolerance * size))} mesh vertices have no SSDF sample "
                                 "(the asset is stale: rebake)", asset.path)
            return MeshSsdf(vertex_samples=index, **common)
        if asset.domain == "texel":
            from sgbake.visibility.texel import region_extras

            ex = dict(asset.extras, **region_extras(asset.extras, region))
            uv_vertex = np.asarray(ex["uv_vertex"], np.int64)
            covered = np.asarray(ex["covered"], bool)
            if "rect" in ex:  # the covered texels of the mesh's own region
                x0, y0, w, h = (int(v) for v in ex["rect"])
                grid = covered.reshape(int(ex["lightmap_size"][1]), int(ex["lightmap_size"][0]))
                covered = np.zeros_like(grid)
                covered[y0:y0 + h, x0:x0 + w] = grid[y0:y0 + h, x0:x0 + w]
                covered = covered.reshape(-1)
            lo, hi = vertices.min(0) - tolerance * size, vertices.max(0) + tolerance * size
            inside = np.all((asset.positions[covered] >= lo) & (asset.positions[covered] <= hi), axis=1)
            if uv_vertex.size and (uv_vertex.min() < 0 or uv_vertex.max() >= len(vertices)) or not inside.all():
                raise AssetError("the lightmap does not fit the mesh's vertices (the asset is stale: rebake)",
                                 asset.path)
            w, h = (int(v) for v in ex["lightmap_size"])
            return MeshSsdf(uv_vertex=uv_vertex, uv_faces=np.asarray(ex["uv_faces"], np.int64),
                            uvs=np.asarray(ex["uvs"], np.float32), lightmap_size=(w, h), **common)
        if asset.domain == "volume":
            box, dims = asset._grid()
            return MeshSsdf(dims=np.asarray(dims, np.int64), box=np.asarray(box, np.float64), **common)
        raise AssetError(f"unknown SSDF domain {asset.domain!r}", asset.path)

    def geometry(self, vertices, normals, faces):
        """The de-indexed corners this mesh is drawn with (see :func:`draw_corners`)."""
        return draw_corners(self, vertices, normals, faces)


def _texture_r32f(ctx, array):
    """A one-channel float texture of a 2D array, nearest filtering (SSDF atlases are fetched by texel)."""
    import moderngl

    a = np.ascontiguousarray(array, np.float32)
    tex = ctx.texture((a.shape[1], a.shape[0]), 1, a.tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return tex


def _lut_texture(ctx, lut):
    """The BRDF lobe table as an RGBA32F texture, bilinear (texelFetch ignores the filter; the FAST
    tier's ``SGBAKE_BRDF_LUT_SAMPLER`` samples it, brdf.glsl)."""
    import moderngl

    tex = lut.texture()
    out = ctx.texture((tex.shape[1], tex.shape[0]), 4, tex.tobytes(), dtype="f4")
    out.filter = (moderngl.LINEAR, moderngl.LINEAR)
    return out


def _lut_array_texture(ctx, luts):
    """Several BRDF tables as the layers of one RGBA32F texture array (``SGBAKE_BRDF_LUT_ARRAY``),
    bilinear as :func:`_lut_texture`; tables of different sizes are a :class:`UsageError`."""
    import moderngl

    textures = [np.asarray(lut.texture(), np.float32) for lut in luts]
    shapes = {tex.shape for tex in textures}
    if len(shapes) > 1:
        raise UsageError(f"the BRDF tables of one texture array must have one size, got {sorted(shapes)}")
    h, w = textures[0].shape[:2]
    out = ctx.texture_array((w, h, len(textures)), 4, np.ascontiguousarray(np.stack(textures)).tobytes(),
                            dtype="f4")
    out.filter = (moderngl.LINEAR, moderngl.LINEAR)
    return out


def _upload_mesh(ctx, prog, mesh, vis, resources):
    """One mesh's buffers, vertex arrays and SSDF atlases (its own and its static-scene volume's);
    returns ``[(vao, material index, atlas, vis, scene atlas), ...]``, one vertex array per
    material of the mesh (GeomSubsets: the triangles of each, over the same buffers), and
    appends what it made to ``resources`` (released by the caller)."""
    vertices, normals, faces, mat, *rest = mesh
    pos, nrm, uv, ids = draw_corners(vis, np.asarray(vertices, np.float64), np.asarray(normals, np.float64),
                                     np.asarray(faces, np.int64))
    st = _corner_st(vis, rest[0] if rest else None, faces, len(ids))
    tangents = _corner_tangents(prog, vis, mesh, len(ids))
    atlas = None if vis is None else _texture_r32f(ctx, vis.atlas)
    scene_atlas = None if vis is None or vis.scene is None else _texture_r32f(ctx, vis.scene.atlas)
    resources += [t for t in (atlas, scene_atlas) if t is not None]
    triangles = len(ids)
    if uv is None:
        uv = np.zeros((3 * triangles, 2), np.float32)
    # De-indexed: every corner its own vertex, carrying its triangle's sample ids.
    bary = np.tile(np.eye(3, dtype=np.float32), (triangles, 1))
    vbo = ctx.buffer(np.concatenate([pos, nrm], axis=1).astype("f4").tobytes())
    ibo = ctx.buffer(np.repeat(ids, 3, axis=0).astype("i4").tobytes())
    bbo = ctx.buffer(bary.tobytes())
    ubo_uv = ctx.buffer(np.ascontiguousarray(uv, np.float32).tobytes())
    sbo = ctx.buffer(np.ascontiguousarray(st, np.float32).tobytes())
    tbo = ctx.buffer(np.ascontiguousarray(tangents, np.float32).tobytes())
    content = [(vbo, "3f 3f", "sgPosition", "sgNormal"), (ibo, "3i", "sgSsdfIds"),
               (bbo, "3f", "sgBarycentric"), (ubo_uv, "2f", "sgLightmapUv"), (sbo, "2f", "sgTexcoord"),
               (tbo, "4f", "sgTangent")]
    content = [c for c in content if all(n in prog for n in c[2:])]
    resources += [vbo, ibo, bbo, ubo_uv, sbo, tbo]
    per_face = np.asarray(mat, np.int64)
    if per_face.ndim == 0 or per_face.size != triangles:  # one material (or a lightmap of other triangles)
        vao = ctx.vertex_array(prog, content)
        resources.append(vao)
        return [(vao, int(per_face.reshape(-1)[0]), atlas, vis, scene_atlas)]
    out = []
    for m in np.unique(per_face):
        corners = (3 * np.flatnonzero(per_face == m)[:, None] + np.arange(3)).astype("i4")
        index = ctx.buffer(corners.tobytes())
        vao = ctx.vertex_array(prog, content, index_buffer=index, index_element_size=4)
        resources += [index, vao]
        out.append((vao, int(m), atlas, vis, scene_atlas))
    return out


def _corner_st(vis, uvs, faces, triangles: int) -> np.ndarray:
    """The st primvar at each drawn corner ``(3 T, 2)`` float32 (zeros for a mesh without one):
    the corners of :func:`draw_corners`, the lightmap's triangles in the texel domain."""
    if uvs is None:
        return np.zeros((3 * triangles, 2), np.float32)
    uvs = np.asarray(uvs, np.float64).reshape(-1, 2)
    corners = vis.uv_vertex[vis.uv_faces] if vis is not None and vis.domain == "texel" else np.asarray(faces, np.int64)
    return uvs[corners.reshape(-1)].astype(np.float32)


def _corner_tangents(prog, vis, mesh, triangles: int) -> np.ndarray:
    """The vertex tangent frames at each drawn corner ``(3 T, 4)`` float32
    (:func:`sgbake.render.textures.vertex_tangents`) for a program with ``sgTangent``; zeros
    otherwise, or for a mesh without st."""
    vertices, normals, faces, _, *rest = mesh
    if "sgTangent" not in prog or not rest or rest[0] is None:
        return np.zeros((3 * triangles, 4), np.float32)
    from sgbake.render.textures import vertex_tangents

    frames = vertex_tangents(vertices, normals, rest[0], faces)
    corners = vis.uv_vertex[vis.uv_faces] if vis is not None and vis.domain == "texel" else np.asarray(faces, np.int64)
    return frames[corners.reshape(-1)].astype(np.float32)


#: UsdPreviewSurface input -> (sampler uniform, index k of the example's sgTextured / sgTexture*[k])
#: of the example fragment shader's SGBAKE_EXAMPLE_TEXTURES.
TEXTURE_SLOTS = {"diffuseColor": ("sgDiffuseTexture", 0), "specularColor": ("sgSpecularTexture", 1),
                 "roughness": ("sgRoughnessTexture", 2), "metallic": ("sgMetallicTexture", 3),
                 "opacity": ("sgOpacityTexture", 4), "normal": ("sgNormalTexture", 5)}
#: Texture units of those samplers: after the bindings.glsl defaults (0..8).
TEXTURE_UNIT = 9


def _material_textures(ctx, materials, resources) -> dict:
    """``{id(texture): GL texture}`` of every texture the materials read: the input's values
    (rows flipped: GL's t runs up), float32, mip-mapped and sampled trilinear; the axes that
    repeat bound GL_REPEAT, the others GL_CLAMP_TO_EDGE (mirror and black are folded in the
    shader, :func:`sgbake.render.textures.sample_bilinear` states the rule)."""
    import moderngl

    out = {}
    for material in materials:
        for texture in (material.get("textures") or {}).values():
            if id(texture) in out:
                continue
            values = np.ascontiguousarray(np.asarray(texture.values, np.float32)[::-1])
            h, w, c = values.shape
            tex = ctx.texture((w, h), c, values.tobytes(), dtype="f4")
            tex.build_mipmaps()
            tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
            tex.repeat_x, tex.repeat_y = (mode == "repeat" for mode in texture.wrap)
            resources.append(tex)
            out[id(texture)] = tex
    return out


def _texture_uniforms(prog, material: dict, gl_textures: dict, dummy):
    """Bind one draw's material textures (SGBAKE_EXAMPLE_TEXTURES) and set their uniforms."""
    from sgbake.render.textures import WRAP_CODES

    if "sgTextured" not in prog:
        return
    textures = material.get("textures") or {}
    slots = len(TEXTURE_SLOTS)
    flags, wraps, rows_s, rows_t = [0] * slots, [(0, 0)] * slots, [(1.0, 0.0, 0.0)] * slots, [(0.0, 1.0, 0.0)] * slots
    for name, (sampler, k) in TEXTURE_SLOTS.items():
        texture = textures.get(name)
        (gl_textures[id(texture)] if texture is not None else dummy).use(TEXTURE_UNIT + k)
        _set(prog, sampler, TEXTURE_UNIT + k)
        if texture is not None:
            flags[k], wraps[k] = 1, tuple(WRAP_CODES[m] for m in texture.wrap)
            rows_s[k], rows_t[k] = (tuple(float(x) for x in row) for row in np.asarray(texture.transform))
    prog["sgTextured"].value = tuple(flags[:4])
    _set(prog, "sgOpacityTextured", flags[4])
    _set(prog, "sgNormalTextured", flags[5])
    _set(prog, "sgOpacity", float(material.get("opacity", 1.0)))
    _set(prog, "sgOpacityThreshold", float(material.get("opacityThreshold", 0.0)))
    for name, value in (("sgTextureWrap", wraps), ("sgTextureS", rows_s), ("sgTextureT", rows_t)):
        if name in prog:
            prog[name].value = value


def _material_uniforms(prog, p):
    """UsdPreviewSurface inputs of one draw (fallbacks where not given) for a caller's fragment
    shader that declares them loose (the benchmarks' split-sum baseline); the example's are in
    its draw block (:func:`_draw_block`)."""
    _set(prog, "sgDiffuseColor", tuple(np.broadcast_to(np.asarray(p.get("diffuseColor", (0.18,) * 3), float), 3)))
    _set(prog, "sgSpecularColor", tuple(np.broadcast_to(np.asarray(p.get("specularColor", (0.0,) * 3), float), 3)))
    _set(prog, "sgMetallic", float(p.get("metallic", 0.0)))
    _set(prog, "sgRoughness", float(p.get("roughness", 0.5)))
    _set(prog, "sgIor", float(p.get("ior", 1.5)))
    _set(prog, "sgUseSpecularWorkflow", int(p.get("useSpecularWorkflow", 0)))


def _draw_block(p, vis, eye, layer: int = 0) -> bytes:
    """The example fragment shader's ``SgbakeExampleDraw`` block of one draw: the eye, the material's
    UsdPreviewSurface inputs (fallbacks as :func:`_material_uniforms`), its BRDF layer and the
    mesh's SSDF inputs (as :func:`_visibility_uniforms`; zeros where the domain has none)."""
    values = {
        "sgDiffuseColor": np.broadcast_to(np.asarray(p.get("diffuseColor", (0.18,) * 3), float), 3),
        "sgSpecularColor": np.broadcast_to(np.asarray(p.get("specularColor", (0.0,) * 3), float), 3),
        "sgMetallic": float(p.get("metallic", 0.0)), "sgRoughness": float(p.get("roughness", 0.5)),
        "sgIor": float(p.get("ior", 1.5)), "sgUseSpecularWorkflow": int(p.get("useSpecularWorkflow", 0)),
        "sgEyePosition": np.asarray(eye, float).reshape(3),
        "sgBrdfLayer": int(layer), "sgSsdfEnabled": 0 if vis is None else vis.code,
        "sgSsdfFrame": mat3_std140(np.eye(3) if vis is None or vis.frame is None else vis.frame),
    }
    scene = None if vis is None else vis.scene
    values["sgSceneEnabled"] = 0 if scene is None else 1
    if scene is not None:
        values.update(sgSceneTiles=(scene.tile_size, scene.gutter, scene.stored_resolution, scene.per_row),
                      sgSceneVolumeDims=scene.dims, sgSceneVolumeLower=scene.box[0],
                      sgSceneVolumeUpper=scene.box[1])
    if vis is not None:
        values.update(sgSsdfTiles=(vis.tile_size, vis.gutter, vis.stored_resolution, vis.per_row),
                      sgSsdfDequantize=(1.0, 0.0))
        if vis.domain == "texel":
            values["sgSsdfLightmapSize"] = vis.lightmap_size
        if vis.domain == "volume":
            values.update(sgSsdfVolumeDims=vis.dims, sgSsdfVolumeLower=vis.box[0], sgSsdfVolumeUpper=vis.box[1])
    return pack_block(EXAMPLE_DRAW_LAYOUT, EXAMPLE_DRAW_SIZE, values)


def _visibility_uniforms(prog, vis):
    """SSDF uniforms of one draw for a caller's fragment shader that declares them loose (the
    example's are in its draw block, :func:`_draw_block`): the atlas units (the example's
    default bindings), the domain, tiles and domain geometry, the frame of a moving prim's own
    SSDF, its scene volume."""
    _set(prog, "sgSsdfAtlas", binding("SSDF_ATLAS"))
    _set(prog, "sgSsdfEnabled", 0 if vis is None else vis.code)
    frame = np.eye(3) if vis is None or vis.frame is None else np.asarray(vis.frame, np.float64)
    if "sgSsdfFrame" in prog:
        prog["sgSsdfFrame"].write(frame.T.astype("f4").tobytes())  # column-major
    scene = None if vis is None else vis.scene
    _set(prog, "sgSceneAtlas", binding("SCENE_ATLAS"))
    _set(prog, "sgSceneEnabled", 0 if scene is None else 1)
    if scene is not None:
        _set(prog, "sgSceneTiles", (scene.tile_size, scene.gutter, scene.stored_resolution, scene.per_row))
        _set(prog, "sgSceneVolumeDims", tuple(int(v) for v in scene.dims))
        _set(prog, "sgSceneVolumeLower", tuple(float(v) for v in scene.box[0]))
        _set(prog, "sgSceneVolumeUpper", tuple(float(v) for v in scene.box[1]))
    if vis is None:
        return
    _set(prog, "sgSsdfTiles", (vis.tile_size, vis.gutter, vis.stored_resolution, vis.per_row))
    _set(prog, "sgSsdfDequantize", (1.0, 0.0))
    if vis.domain == "texel":
        _set(prog, "sgSsdfLightmapSize", tuple(int(v) for v in vis.lightmap_size))
    if vis.domain == "volume":
        _set(prog, "sgSsdfVolumeDims", tuple(int(v) for v in vis.dims))
        _set(prog, "sgSsdfVolumeLower", tuple(float(v) for v in vis.box[0]))
        _set(prog, "sgSsdfVolumeUpper", tuple(float(v) for v in vis.box[1]))


def draw_corners(vis, vertices, normals, faces):
    """De-indexed corners of a mesh with SSDF ``vis`` (a :class:`MeshSsdf` or None):
    ``(positions, normals, uv or None, sample ids (T, 3) int32)``. The texel domain draws the
    lightmap's triangles; the others, and a mesh without an asset, the mesh's own."""
    if vis is not None and vis.domain == "texel":
        corners = vis.uv_vertex[vis.uv_faces].reshape(-1)
        uv = vis.uvs[vis.uv_faces].reshape(-1, 2)
        return vertices[corners], normals[corners], uv, np.zeros((len(vis.uv_faces), 3), np.int32)
    corners = np.asarray(faces, np.int64).reshape(-1)
    ids = (np.asarray(vis.vertex_samples, np.int32)[faces] if vis is not None and vis.domain == "vertex"
           else np.zeros((len(faces), 3), np.int32))
    return vertices[corners], normals[corners], None, ids


#: The example shaders' visibility option of each domain. The preview compiles one program per set
#: of domains a frame uses, none for a frame of unoccluded meshes: every domain compiled in
#: doubles llvmpipe's frame time even for unoccluded meshes (docs/decisions/074-preview-program-per-domain-set.md;
#: the vertex domain alone 3.7x on the render benchmark's unoccluded frame, record 100).
SSDF_DEFINES = {"vertex": "SGBAKE_EXAMPLE_SSDF_VERTEX", "texel": "SGBAKE_EXAMPLE_SSDF_TEXEL",
                "volume": "SGBAKE_EXAMPLE_SSDF_VOLUME"}


#: shade.glsl's named variants: the Python twin's names (``sg_shade(irradiance=, blend=)``) and
#: the define that selects each (docs/decisions/030-runtime-variants.md).
IRRADIANCE_DEFINES = {"tokuyoshi": "SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI", "cosine": "SGBAKE_SHADE_IRRADIANCE_COSINE_SG"}
BLEND_DEFINES = {"quadratic": "SGBAKE_SHADE_BLEND_QUADRATIC", "sqrt": "SGBAKE_SHADE_BLEND_SQRT",
                 "trilinear": "SGBAKE_SHADE_BLEND_TRILINEAR"}
#: The runtime's quality tiers (``sgbake/quality.glsl``; docs/runtime.md, "Quality tiers"):
#: ``GLRenderer(quality=...)`` compiles the example shaders with the tier's define.
QUALITY_DEFINES = {"fast": "SGBAKE_QUALITY_FAST", "default": "SGBAKE_QUALITY_DEFAULT",
                   "reference": "SGBAKE_QUALITY_REFERENCE"}


def _time_frames(ctx, draw, frames: int):
    """Wall and CPU seconds per frame of ``frames`` calls of ``draw`` between two ``finish``.
    llvmpipe draws on this process's threads, so its CPU time per frame is the frame's work
    without the time other processes held the cores (the benchmarks' machine is shared)."""
    import time

    ctx.finish()
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(frames):
        draw()
    ctx.finish()
    return (time.perf_counter() - t0) / frames, (time.process_time() - c0) / frames


def _uniform_block(ctx, prog, resource, data: bytes, resources):
    """A uniform buffer holding ``data`` bound at ``resource``'s default binding (bindings.glsl)
    and the program's block of that name bound there too (binding by name, which GL 3.3 needs
    and which overrides a layout qualifier); None when the program has no such block."""
    name, point = BINDINGS[resource]
    if name not in prog:
        return None
    buf = ctx.buffer(data)
    resources.append(buf)
    prog[name].binding = point
    buf.bind_to_uniform_block(point)
    return buf


class _BrdfTables:
    """The frame's BRDF tables: ``brdf_lut`` (one :class:`~sgbake.brdf.lut.Lut` or None for every
    material, or a sequence of them, one per material) uploaded once each. Without
    ``SGBAKE_BRDF_LUT_ARRAY`` each draw binds its material's table and ``SgbakeBrdfInfo`` row;
    with it the distinct tables are the layers of one texture array (the same size each, else a
    :class:`UsageError`), the block holds every layer's row and a material's layer goes in its
    draw block. No chain: J = 0 everywhere (no specular term), as the Python twin does."""

    def __init__(self, ctx, brdf_lut, materials: int, specular: bool, defines, resources):
        luts = list(brdf_lut) if isinstance(brdf_lut, (list, tuple)) else [brdf_lut] * materials
        if len(luts) != materials:
            raise UsageError(f"{len(luts)} BRDF tables for {materials} materials")
        luts = [lut if specular else None for lut in luts]
        self.distinct = []
        for lut in luts:
            if lut is not None and all(lut is not d for d in self.distinct):
                self.distinct.append(lut)
        # layer of each material; a material without a table points at a row with J = 0
        self.layers = [len(self.distinct) if lut is None else
                       next(k for k, d in enumerate(self.distinct) if d is lut) for lut in luts]
        self.array = "SGBAKE_BRDF_LUT_ARRAY" in (defines or {})
        self.rows = [(d.lobe_count, *d.roughness_range, float(d.exact_cosine)) for d in self.distinct] + [(0, 0.0, 1.0, 0.0)]
        if self.array:
            # shade.glsl's default SGBAKE_BRDF_LUT_LAYERS; the J = 0 row only when a material uses it
            count = int((defines or {}).get("SGBAKE_BRDF_LUT_LAYERS", 8))
            used = self.rows if any(lut is None for lut in luts) else self.rows[:-1]
            self._block = pack_brdf_info(used, count)  # UsageError past count
            self.textures = [_lut_array_texture(ctx, self.distinct)] if self.distinct else []
        else:
            self.textures = [_lut_texture(ctx, d) for d in self.distinct]
        resources += self.textures

    def layer(self, material: int) -> int:
        return self.layers[material] if self.array else 0

    def info(self, material: int) -> bytes:
        if self.array:
            return self._block
        return pack_brdf_info([self.rows[self.layers[material]]])

    def bind(self, prog, material: int, info_buffer, dummy):
        """Bind the material's table (the array, with SGBAKE_BRDF_LUT_ARRAY) and its row."""
        unit = binding("BRDF_LUT")
        k = self.layers[material]
        if self.array:
            tex = self.textures[0] if self.textures else None
        else:
            tex = self.textures[k] if k < len(self.textures) else None
        (tex or dummy).use(unit)
        _set(prog, "sgBrdfLut", unit)
        if not self.array:
            if info_buffer is not None:
                info_buffer.write(self.info(material))
            lobes, r0, r1, exact = self.rows[k]
            _set(prog, "sgBrdfLutInfo", (float(lobes), float(r0), float(r1), float(exact)))


class GLRenderer:
    """A reusable context + program (compiling costs more than a small frame).

    Parameters
    ----------
    irradiance : {"tokuyoshi", "cosine"} or None
        ``SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI`` (Tokuyoshi et al. 2024's fit) or
        ``SGBAKE_SHADE_IRRADIANCE_COSINE_SG`` (the seed's cosine SG); None (default): the
        quality tier's (cosine for ``"fast"``, Tokuyoshi otherwise).
    blend : {"quadratic", "sqrt", "trilinear"} or None
        ``SGBAKE_SHADE_BLEND_QUADRATIC``, ``_SQRT`` or ``_TRILINEAR``; None (default): the
        quality tier's (trilinear for ``"fast"``, quadratic otherwise).
    quality : {"fast", "default", "reference"}
        The runtime's quality tier, ``SGBAKE_QUALITY_FAST`` / ``_DEFAULT`` / ``_REFERENCE``
        (``sgbake/quality.glsl``: the blend, the bent lookup and the SSDF taps of each; costs and
        errors in docs/runtime.md). A name in ``defines`` overrides the tier's value.
    max_lobes : int
        ``SGBAKE_LIGHTING_MAX_LOBES``, the most lighting lobes a frame can carry (see
        :func:`block_lobes`).
    """

    def __init__(self, irradiance: str | None = None, ctx=None, defines=None, fragment_source=None,
                 max_lobes: int = MAX_LOBES, blend: str | None = None, max_occluders: int = MAX_OCCLUDERS,
                 quality: str = "default"):
        from sgbake.glsl.bundle import bundle
        from sgbake.glsl.context import create_context

        if irradiance is not None and irradiance not in IRRADIANCE_DEFINES:
            raise UsageError(f"irradiance must be one of {', '.join(IRRADIANCE_DEFINES)}, got {irradiance!r}")
        if blend is not None and blend not in BLEND_DEFINES:
            raise UsageError(f"blend must be one of {', '.join(BLEND_DEFINES)}, got {blend!r}")
        if quality not in QUALITY_DEFINES:
            raise UsageError(f"quality must be one of {', '.join(QUALITY_DEFINES)}, got {quality!r}")
        self.quality = quality
        defs = {QUALITY_DEFINES[quality]: 1, "SGBAKE_LIGHTING_MAX_LOBES": block_lobes(max_lobes)}
        if irradiance is not None:
            defs[IRRADIANCE_DEFINES[irradiance]] = 1
        if blend is not None:
            defs[BLEND_DEFINES[blend]] = 1
        defs.update(defines or {})
        # The block is packed for the size the program was compiled with.
        self.max_lobes = int(defs["SGBAKE_LIGHTING_MAX_LOBES"])
        max_occluders = int(max_occluders)
        if not 1 <= max_occluders <= OCCLUDER_LIMIT:
            raise UsageError(f"max_occluders must be in [1, {OCCLUDER_LIMIT}], got {max_occluders}")
        self.max_occluders = max_occluders
        self.ctx = ctx or create_context(450)
        self._own_ctx = ctx is None
        self._defines = defs
        # A caller may pass its own fragment shader with the same bindings (the benchmarks' split-sum
        # baseline), so both are timed through the same draw loop.
        self._fragment_source = fragment_source
        self._programs = {}
        #: CPU seconds of this process per timed frame of the last ``render(timing_frames > 0)``
        #: (llvmpipe: the frame's cost net of other processes' load; a GPU: the driver's share only).
        self.frame_cpu_seconds = 0.0
        self.program = self._program(())

    def _program(self, domains, occluders: bool = False, textures: bool = False):
        """The program for frames whose meshes use SSDF ``domains`` (compiled once per set), with
        the dynamic occluders compiled in or out (``SGBAKE_SHADE_OCCLUDERS``) and, for frames
        with textured materials, ``SGBAKE_EXAMPLE_TEXTURES``."""
        from sgbake.glsl.bundle import bundle

        key = (tuple(sorted(set(domains))) + (("occluders",) if occluders else ())
               + (("textures",) if textures else ()))
        if key not in self._programs:
            options = {SSDF_DEFINES[d]: 1 for d in key if d in SSDF_DEFINES}
            if textures:
                options["SGBAKE_EXAMPLE_TEXTURES"] = 1
            shade = dict(options)
            if occluders:
                shade.update(SGBAKE_SHADE_OCCLUDERS=1, SGBAKE_OCCLUDERS_MAX=self.max_occluders)
            vertex = bundle("examples/sgbake_example.vert", "450", defines=options)
            fragment = self._fragment_source or bundle("examples/sgbake_example.frag", "450",
                                                       defines={**self._defines, **shade})
            # A shared context (the test harness's) must be made current before any GL call.
            with self.ctx:
                self._programs[key] = self.ctx.program(vertex_shader=vertex, fragment_shader=fragment)
        return self._programs[key]

    def release(self):
        with self.ctx:
            for program in self._programs.values():
                program.release()
            self._programs.clear()
        if self._own_ctx:
            self.ctx.release()

    # ----------------------------------------------------------------------------------------
    def render(self, meshes, materials, lighting, brdf_lut, camera, width: int, height: int,
               timing_frames: int = 0, visibility=None, spheres=None):
        """Render ``meshes`` with ``sgShade``.

        Parameters
        ----------
        meshes : list of (vertices (V, 3), normals (V, 3), faces (F, 3), material[, uvs (V, 2)])
            World space; ``material`` an index into ``materials``, or one per face (GeomSubsets:
            each material's triangles are a draw of their own over the mesh's buffers).
        materials : list of dict
            UsdPreviewSurface inputs (``diffuseColor``, ``specularColor``, ``metallic``,
            ``roughness``, ``ior``, ``useSpecularWorkflow``) and, for a textured material,
            ``textures`` (:meth:`sgbake.scene.read.Material.preview_surface_inputs`): sampled per
            pixel at the mesh's ``uvs`` with ``SGBAKE_EXAMPLE_TEXTURES``, mip-mapped.
        lighting : sgbake.render.inputs.Lighting
            At most ``max_lobes`` lobes: more is a :class:`UsageError` naming both numbers and
            ``SGBAKE_LIGHTING_MAX_LOBES`` (the shader would read only the first ``max_lobes``).
        brdf_lut : sgbake.brdf.lut.Lut or None, or a sequence of them (one per material)
            The baked lobe table(s) (None: no specular there). Without ``SGBAKE_BRDF_LUT_ARRAY``
            each draw binds its material's table; with it the distinct tables are the layers of
            one texture array (one size).
        camera : sgbake.render.camera.Camera
        visibility : list of (MeshSsdf or None), optional
            One per mesh (default: all unoccluded).
        spheres : ndarray of shape (M, 4), or a list of them (one per mesh), optional
            Dynamic occluders, world-space centre xyz and radius w (e.g. a fitted sphere set,
            :mod:`sgbake.occluders`), uploaded to the ``SgbakeOccluders`` block of
            ``sgbake/occluders.glsl``; M <= ``max_occluders``. A list gives each mesh its own
            spheres (a moving prim is not occluded by its own spheres: its own SSDF holds its
            self-occlusion). Given (even empty), the frame is drawn by the program with
            ``SGBAKE_SHADE_OCCLUDERS``; None: the static program.

        Returns
        -------
        image : ndarray of shape (height, width, 4), float32
            Linear radiance, coverage in alpha.
        seconds : float
            Mean GPU-side frame time over ``timing_frames`` extra frames (0 when not timed).
        """
        visibility = visibility or [None] * len(meshes)
        # compiled (when new) outside the context block below: _program enters it itself, and a
        # nested exit would release the context mid-frame
        if spheres is None:
            block = None
        elif isinstance(spheres, (list, tuple)):
            if len(spheres) != len(meshes):
                raise UsageError(f"{len(spheres)} sphere lists for {len(meshes)} meshes")
            block = [occluder_block(np.zeros((0, 4)) if s is None else s, self.max_occluders) for s in spheres]
        else:
            block = [occluder_block(spheres, self.max_occluders)] * len(meshes)
        domains = {v.domain for v in visibility if v is not None}
        if any(v is not None and v.scene is not None for v in visibility):
            domains.add("volume")
        textured = any(m.get("textures") or m.get("opacityThreshold", 0.0) > 0.0 for m in materials)
        prog = self._program(domains, occluders=block is not None, textures=textured)
        with self.ctx:
            return self._render(prog, meshes, materials, lighting, brdf_lut, camera, width, height,
                                timing_frames, visibility, block)

    def _render(self, prog, meshes, materials, lighting, brdf_lut, camera, width, height, timing_frames,
                visibility, occluders=None):
        import moderngl

        ctx = self.ctx
        resources = []
        try:
            color = ctx.texture((width, height), 4, dtype="f4")
            depth = ctx.depth_renderbuffer((width, height))
            fbo = ctx.framebuffer([color], depth)
            resources += [color, depth, fbo]
            # Blocks at the bindings.glsl defaults, set by name as well (GL 3.3-style binding).
            _uniform_block(ctx, prog, "LIGHTING", _lighting_block(lighting, self.max_lobes), resources)
            occ = None
            if occluders is not None:
                occ = _uniform_block(ctx, prog, "OCCLUDERS", bytes(len(occluders[0])), resources)
            view_proj = camera.projection_matrix(width, height) @ camera.view_matrix()
            _uniform_block(ctx, prog, "EXAMPLE_VIEW", pack_block(EXAMPLE_VIEW_LAYOUT, EXAMPLE_VIEW_SIZE, {
                "sgViewProjection": view_proj.T.reshape(-1)}), resources)
            # Bilinear taps across face edges come from the neighbouring face (lighting.glsl's
            # interpolation, and its Python twin PrefilteredEnvironment.sample, assume it).
            ctx.enable_direct(_GL_TEXTURE_CUBE_MAP_SEAMLESS)
            if lighting.prefiltered is not None:
                pre = _prefiltered_texture(ctx, lighting.prefiltered)
            else:
                # No chain: J = 0 below; the sampler still needs a complete cube texture.
                pre = ctx.texture_cube((1, 1), 4, np.zeros(24, np.float32).tobytes(), dtype="f4")
            resources.append(pre)
            pre.use(binding("PREFILTERED_MAP"))
            _set(prog, "sgPrefilteredMap", binding("PREFILTERED_MAP"))
            dummy = ctx.texture((1, 1), 4, np.zeros(4, np.float32).tobytes(), dtype="f4")
            resources.append(dummy)
            tables = _BrdfTables(ctx, brdf_lut, len(materials), lighting.prefiltered is not None,
                                 self._defines, resources)
            info = _uniform_block(ctx, prog, "BRDF_INFO", tables.info(0), resources)
            vaos = [(k,) + draw for k, (mesh, vis) in enumerate(zip(meshes, visibility))
                    for draw in _upload_mesh(ctx, prog, mesh, vis, resources)]
            blocks = [_draw_block(materials[mat], vis, camera.eye, tables.layer(mat)) for _, _, mat, _, vis, _ in vaos]
            gl_textures = _material_textures(ctx, materials, resources)
            draw_ubo = _uniform_block(ctx, prog, "EXAMPLE_DRAW", bytes(EXAMPLE_DRAW_SIZE), resources)
            # A caller's fragment shader may declare these loose (the benchmarks' baseline).
            if "sgViewProjection" in prog:
                prog["sgViewProjection"].write(view_proj.T.astype("f4").tobytes())  # column-major
            _set(prog, "sgEyePosition", tuple(float(x) for x in camera.eye))

            def draw():
                fbo.use()
                ctx.viewport = (0, 0, width, height)
                ctx.enable(moderngl.DEPTH_TEST)
                ctx.disable(moderngl.CULL_FACE)
                fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                for index, (mesh_index, vao, mat, atlas, vis, scene_atlas) in enumerate(vaos):
                    if occ is not None:
                        occ.write(occluders[mesh_index])
                    if draw_ubo is not None:
                        draw_ubo.write(blocks[index])
                    _material_uniforms(prog, materials[mat])
                    _texture_uniforms(prog, materials[mat], gl_textures, dummy)
                    tables.bind(prog, mat, info, dummy)
                    (atlas or dummy).use(binding("SSDF_ATLAS"))
                    (scene_atlas or dummy).use(binding("SCENE_ATLAS"))
                    _visibility_uniforms(prog, vis)
                    vao.render(moderngl.TRIANGLES)

            draw()
            pixels = np.frombuffer(color.read(), np.float32).reshape(height, width, 4)[::-1].copy()
            seconds = 0.0
            if timing_frames > 0:
                seconds, self.frame_cpu_seconds = _time_frames(ctx, draw, timing_frames)
            return pixels, seconds
        finally:
            for r in reversed(resources):
                r.release()
