"""The host side of ``runtime_glsl/sgbake/bindings.glsl``: resource names and bindings, the std140
layouts of the small blocks, and the limit checks a host makes before it packs a block.

The GLSL macros and this module say the same thing (``tests/glsl/test_vulkan.py`` checks
:data:`BINDINGS` against the SPIR-V reflection of the bundles, and :data:`EXAMPLE_DRAW_LAYOUT`
against glslang's member offsets); the GL preview (:mod:`sgbake.render.gl`) binds with them.

* :data:`BINDINGS`: resource -> (default name, default binding), the ``SGBAKE_NAME_*`` and
  ``SGBAKE_BINDING_*`` defaults; every resource's set is ``SGBAKE_SET`` (0) by default.
* :func:`pack_brdf_info`: the ``SgbakeBrdfInfo`` block (one vec4 per table).
* :data:`EXAMPLE_VIEW_LAYOUT`, :data:`EXAMPLE_DRAW_LAYOUT` and :func:`pack_block`: the example
  shaders' ``SgbakeExampleView`` and ``SgbakeExampleDraw`` blocks.
* :func:`check_lobe_count`: the typed error for a light with more lobes than the shader holds.
"""

from __future__ import annotations

import numpy as np

from sgbake.errors import UsageError

#: resource -> (default name, default binding). The binding is the Vulkan descriptor binding, in
#: GL 4.2+ / ES 3.1+ the block's binding point or the sampler's texture unit; GL 3.3 / ES 3.0 get
#: no qualifier and bind by name. The numbers are distinct, as one descriptor set needs.
BINDINGS = {
    "LIGHTING": ("SgbakeLighting", 0),
    "PREFILTERED_MAP": ("sgPrefilteredMap", 1),
    "BRDF_INFO": ("SgbakeBrdfInfo", 2),
    "BRDF_LUT": ("sgBrdfLut", 3),
    "OCCLUDERS": ("SgbakeOccluders", 4),
    "EXAMPLE_VIEW": ("SgbakeExampleView", 5),
    "EXAMPLE_DRAW": ("SgbakeExampleDraw", 6),
    "SSDF_ATLAS": ("sgSsdfAtlas", 7),
    "SCENE_ATLAS": ("sgSceneAtlas", 8),
}


def binding(resource: str) -> int:
    """Default binding of ``resource`` (a key of :data:`BINDINGS`)."""
    return BINDINGS[resource][1]


#: std140 member -> (byte offset, numpy dtype, components) of the example vertex shader's
#: ``SgbakeExampleView`` block (64 bytes).
EXAMPLE_VIEW_LAYOUT = {
    "sgViewProjection": (0, np.float32, 16),   # column-major
}
EXAMPLE_VIEW_SIZE = 64

#: The same for the example fragment shader's ``SgbakeExampleDraw`` block (256 bytes): one fixed
#: layout whatever SSDF domains are compiled in. ``sgSsdfFrame`` is a mat3: three columns of 16
#: bytes (std140), given here as 12 floats, column-major with the fourth of each column unused.
EXAMPLE_DRAW_LAYOUT = {
    "sgDiffuseColor": (0, np.float32, 3),
    "sgMetallic": (12, np.float32, 1),
    "sgSpecularColor": (16, np.float32, 3),
    "sgRoughness": (28, np.float32, 1),
    "sgIor": (32, np.float32, 1),
    "sgUseSpecularWorkflow": (36, np.int32, 1),
    "sgSsdfEnabled": (40, np.int32, 1),
    "sgSceneEnabled": (44, np.int32, 1),
    "sgSsdfDequantize": (48, np.float32, 2),
    "sgSsdfLightmapSize": (56, np.int32, 2),
    "sgSsdfTiles": (64, np.int32, 4),
    "sgSceneTiles": (80, np.int32, 4),
    "sgSsdfFrame": (96, np.float32, 12),
    "sgSsdfVolumeDims": (144, np.int32, 3),
    "sgBrdfLayer": (156, np.int32, 1),
    "sgSsdfVolumeLower": (160, np.float32, 3),
    "sgSsdfVolumeUpper": (176, np.float32, 3),
    "sgSceneVolumeDims": (192, np.int32, 3),
    "sgSceneVolumeLower": (208, np.float32, 3),
    "sgSceneVolumeUpper": (224, np.float32, 3),
    "sgEyePosition": (240, np.float32, 3),
}
EXAMPLE_DRAW_SIZE = 256


def mat3_std140(matrix) -> np.ndarray:
    """A 3 x 3 matrix as std140 stores a mat3: 12 floats, its columns padded to 16 bytes."""
    m = np.asarray(matrix, np.float64).reshape(3, 3)
    out = np.zeros((3, 4), np.float32)
    out[:, :3] = m.T  # row c of out is column c of the matrix
    return out.reshape(-1)


def pack_block(layout: dict, size: int, values: dict) -> bytes:
    """std140 bytes of a block: ``values`` (member -> scalar or sequence) at ``layout``'s offsets,
    the rest zero. An unknown member or a value of the wrong length is a :class:`UsageError`."""
    raw = bytearray(size)
    for name, value in values.items():
        if name not in layout:
            raise UsageError(f"block has no member {name!r}")
        offset, dtype, count = layout[name]
        data = np.asarray(value, dtype).reshape(-1)
        if data.size != count:
            raise UsageError(f"block member {name!r} takes {count} values, got {data.size}")
        raw[offset:offset + 4 * count] = data.tobytes()
    return bytes(raw)


def pack_brdf_info(tables, layers: int = 1) -> bytes:
    """The ``SgbakeBrdfInfo`` block for ``tables``: a sequence of ``(J, roughness_min,
    roughness_max[, exact_cosine])`` (J = 0: no specular term; the fourth, 1 for an
    exact-cosine table, else 0, default 0), one vec4 per table (std140 stride 16), padded
    with J = 0 rows to ``layers``. One table is the block of the default build; with
    ``SGBAKE_BRDF_LUT_ARRAY`` row l describes layer l and ``layers`` is
    ``SGBAKE_BRDF_LUT_LAYERS``; more tables than that is a :class:`UsageError`."""
    if len(tables) > layers:
        raise UsageError(f"{len(tables)} BRDF tables exceed SGBAKE_BRDF_LUT_LAYERS = {layers}")
    rows = np.zeros((layers, 4), np.float32)
    rows[:, 2] = 1.0
    for k, row in enumerate(tables):
        rows[k, :len(row)] = [float(v) for v in row]
    return rows.tobytes()


def check_lobe_count(count: int, max_lobes: int, macro: str = "SGBAKE_LIGHTING_MAX_LOBES", hint: str = ""):
    """:class:`UsageError` when a light of ``count`` lobes does not fit the ``max_lobes`` the
    shader was compiled with: the shader would read only ``max_lobes`` of them (a GLSL loop
    cannot refuse), so the host refuses first, naming both numbers and the macro (and ``hint``,
    what the caller can change, in parentheses)."""
    count, max_lobes = int(count), int(max_lobes)
    if count > max_lobes:
        fix = hint or f"compile with {macro} >= {count}"
        raise UsageError(f"the light has {count} lobes, more than the {macro} = {max_lobes} the "
                         f"shader was compiled with ({fix})")
    return count
