"""A glTF 2.0 / GLB file's triangles and metallic-roughness materials, for ``sgbake scene``
(read with pygltflib; the Khronos glTF 2.0 specification, sections 3.6 "Geometry", 3.9
"Materials", 5.x "Properties Reference").

Geometry: every ``TRIANGLES`` primitive (mode 4) of every mesh of the default scene's nodes, in
the node hierarchy's world frame (``matrix``, or ``translation`` x ``rotation`` x ``scale``),
merged into one :class:`sgbake.io.meshes.Mesh` with its primitives' material per triangle. glTF's
texture coordinates start at the image's top-left (spec 3.6.2.1), USD's ``st`` at its bottom-left,
so ``st = (u, 1 - v)``.

Materials (``pbrMetallicRoughness``) become UsdPreviewSurface inputs of the metallic workflow:
``diffuseColor = baseColorFactor.rgb`` (times ``baseColorTexture``, sRGB, the factor as the
texture's ``scale``), ``metallic = metallicFactor`` and ``roughness = roughnessFactor`` (times the
``metallicRoughnessTexture``'s B and G channels, raw). Samplers' wrap modes map to ``repeat``,
``clamp`` and ``mirror``. Not read: normal, occlusion and emissive textures, ``alphaMode`` and
extensions (listed in the notes); an embedded image is written beside the scene.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sgbake.errors import InputError

_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_TYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WRAP = {10497: "repeat", 33071: "clamp", 33648: "mirror"}


def _buffers(gltf, path: Path) -> list:
    """The bytes of every buffer: the GLB's binary chunk, a data URI, or a file beside the glTF."""
    from sgbake.io.files import regular_file

    out = []
    for k, buffer in enumerate(gltf.buffers):
        if buffer.uri is None:
            blob = gltf.binary_blob()
            if blob is None:
                raise InputError(f"buffer {k} has no uri and the file no binary chunk", path)
            out.append(bytes(blob))
        elif buffer.uri.startswith("data:"):
            out.append(bytes(gltf.decode_data_uri(buffer.uri)))
        else:
            file = path.parent / buffer.uri
            regular_file(file)
            out.append(file.read_bytes())
        if len(out[-1]) < buffer.byteLength:
            raise InputError(f"buffer {k} holds {len(out[-1])} bytes, its byteLength says {buffer.byteLength}", path)
    return out


def _accessor(gltf, buffers, index: int, path: Path) -> np.ndarray:
    """Accessor ``index`` as an ``(count, components)`` array (normalized integers to [0, 1])."""
    acc = gltf.accessors[index]
    if acc.bufferView is None or acc.componentType not in _TYPES or acc.type not in _COMPONENTS:
        raise InputError(f"accessor {index} is sparse, empty or of an unknown type", path)
    view = gltf.bufferViews[acc.bufferView]
    dtype, comps = np.dtype(_TYPES[acc.componentType]).newbyteorder("<"), _COMPONENTS[acc.type]
    stride = view.byteStride or dtype.itemsize * comps
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    data = buffers[view.buffer]
    end = start + stride * (acc.count - 1) + dtype.itemsize * comps if acc.count else start
    if end > len(data) or end > (view.byteOffset or 0) + view.byteLength:
        raise InputError(f"accessor {index} reads past its buffer view", path)
    raw = np.frombuffer(data, np.uint8, end - start, start)
    rows = np.lib.stride_tricks.as_strided(raw, (acc.count, dtype.itemsize * comps), (stride, 1)) if acc.count else \
        np.zeros((0, dtype.itemsize * comps), np.uint8)
    out = np.ascontiguousarray(rows).view(dtype).reshape(acc.count, comps)
    if acc.normalized and dtype.kind in "iu":
        out = np.maximum(out / float(np.iinfo(dtype).max), -1.0)
    return out.astype(np.float64) if dtype.kind == "f" or acc.normalized else out.astype(np.int64)


def _node_matrix(node) -> np.ndarray:
    """A node's local matrix, column-vector form (glTF stores ``matrix`` column-major)."""
    if node.matrix is not None:
        return np.asarray(node.matrix, np.float64).reshape(4, 4).T
    t = np.asarray(node.translation or (0, 0, 0), np.float64)
    x, y, z, w = np.asarray(node.rotation or (0, 0, 0, 1), np.float64)
    s = np.asarray(node.scale or (1, 1, 1), np.float64)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r * s, t
    return m


def _instances(gltf):
    """``(mesh index, world matrix)`` of every mesh node of the default scene."""
    scene = gltf.scenes[gltf.scene or 0] if gltf.scenes else None
    stack = [(n, np.eye(4)) for n in (scene.nodes if scene else range(len(gltf.nodes)))]
    out = []
    while stack:
        index, parent = stack.pop(0)
        node = gltf.nodes[index]
        world = parent @ _node_matrix(node)
        if node.mesh is not None:
            out.append((node.mesh, world))
        stack += [(c, world) for c in node.children or ()]
    return out


def _primitive(gltf, buffers, prim, world, path: Path):
    """One triangle primitive's ``(positions, normals, st or None, faces)`` in world space."""
    attrs = prim.attributes
    if attrs.POSITION is None:
        raise InputError("a primitive has no POSITION", path)
    p = _accessor(gltf, buffers, attrs.POSITION, path)[:, :3]
    faces = (_accessor(gltf, buffers, prim.indices, path).reshape(-1, 3) if prim.indices is not None
             else np.arange(len(p)).reshape(-1, 3))
    if faces.size and (faces.min() < 0 or faces.max() >= len(p)):
        raise InputError("a primitive's indices reach past its vertices", path)
    st = None
    if attrs.TEXCOORD_0 is not None:
        uv = _accessor(gltf, buffers, attrs.TEXCOORD_0, path)[:, :2]
        st = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)  # glTF's v runs down the image
    lin = world[:3, :3]
    positions = p @ lin.T + world[:3, 3]
    normals = None
    if attrs.NORMAL is not None:
        n = _accessor(gltf, buffers, attrs.NORMAL, path)[:, :3] @ np.linalg.inv(lin)
        normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    if np.linalg.det(lin) < 0:
        faces = faces[:, ::-1]
    return positions, normals, st, faces


def _image_file(gltf, buffers, texture_index: int, path: Path, folder: Path) -> tuple:
    """``(image file, (wrapS, wrapT))`` of texture ``texture_index``: a file beside the glTF, or an
    embedded image written into ``folder`` (named after the source file and the image's index)."""
    from sgbake.io.atomic import write_bytes
    from sgbake.io.files import regular_file

    texture = gltf.textures[texture_index]
    if texture.source is None:
        raise InputError(f"texture {texture_index} has no image", path)
    image = gltf.images[texture.source]
    sampler = gltf.samplers[texture.sampler] if texture.sampler is not None else None
    wrap = tuple(_WRAP.get(getattr(sampler, axis, None) or 10497, "repeat") for axis in ("wrapS", "wrapT"))
    if image.uri and not image.uri.startswith("data:"):
        file = path.parent / image.uri
        regular_file(file)
        return file, wrap
    if image.uri:
        data = bytes(gltf.decode_data_uri(image.uri))
    else:
        view = gltf.bufferViews[image.bufferView]
        data = buffers[view.buffer][(view.byteOffset or 0):(view.byteOffset or 0) + view.byteLength]
    suffix = ".png" if (image.mimeType or "").endswith("png") or data[:4] == b"\x89PNG" else ".jpg"
    file = Path(folder) / f"{path.stem}-image{texture.source}{suffix}"
    write_bytes(file, data)
    return file, wrap


def _material(gltf, buffers, index, path: Path, folder: Path, notes: list):
    """The :class:`sgbake.scene.compose.MaterialSpec` of glTF material ``index`` (None: glTF's
    default material, white, metallic 1, roughness 1)."""
    from sgbake.scene.compose import MaterialSpec

    material = gltf.materials[index] if index is not None else None
    pbr = material.pbrMetallicRoughness if material is not None else None
    base = np.asarray((pbr.baseColorFactor if pbr and pbr.baseColorFactor else None) or (1, 1, 1, 1), np.float64)
    metallic = float(pbr.metallicFactor if pbr and pbr.metallicFactor is not None else 1.0)
    roughness = float(pbr.roughnessFactor if pbr and pbr.roughnessFactor is not None else 1.0)
    name = (material.name if material is not None and material.name else f"material{index}") if index is not None \
        else "gltf_default"
    textures = {}
    if pbr and pbr.baseColorTexture is not None:
        file, wrap = _image_file(gltf, buffers, pbr.baseColorTexture.index, path, folder)
        textures["diffuseColor"] = (file, "rgb", "sRGB", tuple(base), wrap)
    if pbr and pbr.metallicRoughnessTexture is not None:
        file, wrap = _image_file(gltf, buffers, pbr.metallicRoughnessTexture.index, path, folder)
        textures["roughness"] = (file, "g", "raw", (roughness,) * 4, wrap)
        textures["metallic"] = (file, "b", "raw", (metallic,) * 4, wrap)
    if material is not None:
        unread = [k for k in ("normalTexture", "occlusionTexture", "emissiveTexture") if getattr(material, k)]
        if (material.alphaMode or "OPAQUE") != "OPAQUE":
            unread.append(f"alphaMode {material.alphaMode}")
        unread += sorted(material.extensions or {})
        if unread:
            notes.append(f"{path}: material {name!r}: {', '.join(unread)} not read")
    return MaterialSpec("ggx", color=tuple(float(c) for c in np.clip(base[:3], 0, 1)), roughness=min(max(roughness, 0), 1),
                        metallic=min(max(metallic, 0), 1), name=name, textures=textures)


def read_gltf(path, folder):
    """``(mesh, specs, face_material (F,), notes)`` of a ``.gltf`` / ``.glb`` file; embedded images
    are written into ``folder`` (the scene's)."""
    import pygltflib

    from sgbake.io.files import regular_file
    from sgbake.io.meshes import Mesh, validate_mesh, vertex_normals

    path = Path(path)
    regular_file(path)
    try:
        gltf = pygltflib.GLTF2().load(str(path))
    except Exception as exc:  # pygltflib raises what its JSON and struct readers raise
        raise InputError(f"cannot read glTF: {str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__}",
                         path) from None
    if gltf is None:
        raise InputError("cannot read glTF", path)
    buffers = _buffers(gltf, path)
    parts, used, notes = [], {}, []
    for mesh_index, world in _instances(gltf):
        for prim in gltf.meshes[mesh_index].primitives:
            if (prim.mode if prim.mode is not None else 4) != 4:
                notes.append(f"{path}: mesh {mesh_index}: a primitive of mode {prim.mode} (not triangles) skipped")
                continue
            parts.append(_primitive(gltf, buffers, prim, world, path) + (used.setdefault(prim.material, len(used)),))
    if not parts:
        raise InputError("no triangle primitives in the default scene", path)
    offsets = np.cumsum([0] + [len(p[0]) for p in parts])
    positions = np.concatenate([p[0] for p in parts])
    faces = np.concatenate([p[3] + o for p, o in zip(parts, offsets)]).astype(np.int64)
    has_st = all(p[2] is not None for p in parts)
    uvs = np.concatenate([p[2] for p in parts]) if has_st else None
    normals = (np.concatenate([p[1] for p in parts]) if all(p[1] is not None for p in parts)
               else vertex_normals(positions, faces))
    validate_mesh(positions, faces, str(path), uvs)
    mesh = Mesh(positions, faces, normals, uvs, name=path.stem, source=str(path),
                normals_from_source=all(p[1] is not None for p in parts))
    specs = [_material(gltf, buffers, index, path, folder, notes) for index in used]
    face_material = np.concatenate([np.full(len(p[3]), p[4], np.int64) for p in parts])
    return mesh, specs, face_material, notes
