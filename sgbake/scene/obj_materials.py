"""The materials of a Wavefront OBJ: its ``mtllib`` files and ``usemtl`` groups, for
``sgbake scene`` (written as UsdPreviewSurface networks and GeomSubsets by
:func:`sgbake.scene.compose.write_scene`).

MTL is a line format (Wavefront "MTL material format", as published in the Alias|Wavefront
Advanced Visualizer manual, appendix B; the physically based extension ``Pr``/``Pm``/``map_Pr``
of Exocortex's 2014 proposal, read by Blender and tinyobjloader). Read here:

* ``Kd`` -> ``diffuseColor``; ``map_Kd`` -> a ``diffuseColor`` texture (sRGB by the auto rule);
* ``Pr`` / ``Pm`` (the extension) -> ``roughness`` / ``metallic``, the metallic workflow;
  ``map_Pr`` -> a ``roughness`` texture (raw, its R channel);
* otherwise ``Ks`` not black -> the specular workflow with ``specularColor = Ks`` (Phong's
  specular reflectance read as F0: a convention, not an identity) and ``roughness`` from ``Ns``
  by the Phong-Beckmann correspondence ``alpha = sqrt(2 / (Ns + 2))`` (Walter et al. 2007,
  "Microfacet Models for Refraction through Rough Surfaces", section 5.2), ``roughness =
  sqrt(alpha)`` (UsdPreviewSurface's ``alpha = roughness^2``); ``Ks`` black (or absent): diffuse.

Other statements (``Ka``, ``Ke``, ``illum``, ``d``, ``Ni``, ``bump`` ...) are not read; an
emissive material (``Ke`` not black) is listed in the notes, as sgbake bakes no emitters. Face
groups: the triangles of each ``f`` line after a ``usemtl`` take that material, fan-triangulated
in file order (the order :func:`sgbake.io.meshes.load_mesh` gives; the count is checked).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from sgbake.errors import InputError

#: The name of the material of faces before any ``usemtl`` (or naming one no MTL defines).
DEFAULT = "default"


def _numbers(words, path, line_no, count):
    try:
        values = [float(w) for w in words[:count]]
    except ValueError:
        raise InputError(f"line {line_no}: expected {count} numbers, got {' '.join(words)!r}", path) from None
    if len(values) == 1 and count == 3:
        values *= 3
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise InputError(f"line {line_no}: expected {count} finite numbers, got {' '.join(words)!r}", path)
    return values


def read_mtl(path) -> dict:
    """``{material name: {statement: value}}`` of an MTL file (the statements this module reads;
    texture maps as paths resolved beside the MTL)."""
    from sgbake.io.files import regular_file

    path = Path(path)
    regular_file(path)
    out, current = {}, None
    for no, raw in enumerate(path.read_text(errors="replace").splitlines(), 1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        key, rest = words[0], words[1:]
        if key == "newmtl":
            current = out.setdefault(" ".join(rest) or DEFAULT, {})
        elif current is None:
            continue
        elif key in ("Kd", "Ks", "Ke"):
            current[key] = tuple(_numbers(rest, path, no, 3))
        elif key in ("Ns", "Pr", "Pm"):
            current[key] = _numbers(rest, path, no, 1)[0]
        elif key in ("map_Kd", "map_Pr") and rest:
            current[key] = path.parent / rest[-1].replace("\\", "/")  # options (-s, -o ...) come first
    return out


def roughness_from_phong(ns: float) -> float:
    """UsdPreviewSurface roughness of a Phong exponent: ``(2 / (Ns + 2))^(1/4)`` (Walter et al.
    2007, section 5.2), in [0, 1] for ``Ns >= 0``."""
    return float((2.0 / (max(float(ns), 0.0) + 2.0)) ** 0.25)


def _spec(name: str, values: dict):
    from sgbake.scene.compose import MaterialSpec

    color = tuple(min(max(c, 0.0), 1.0) for c in values.get("Kd", (0.8, 0.8, 0.8)))
    textures = {}
    if "map_Kd" in values:
        textures["diffuseColor"] = (Path(values["map_Kd"]), "rgb", "auto")
    if "map_Pr" in values:
        textures["roughness"] = (Path(values["map_Pr"]), "r", "raw")
    if "Pr" in values or "Pm" in values or "map_Pr" in values:
        return MaterialSpec("ggx", color=color, roughness=min(max(values.get("Pr", 0.5), 0.0), 1.0),
                            metallic=min(max(values.get("Pm", 0.0), 0.0), 1.0), name=name, textures=textures)
    ks = tuple(min(max(c, 0.0), 1.0) for c in values.get("Ks", (0.0, 0.0, 0.0)))
    if max(ks) > 0.0:
        return MaterialSpec("ggx", color=color, roughness=roughness_from_phong(values.get("Ns", 0.0)), f0=ks,
                            name=name, textures=textures)
    return MaterialSpec("diffuse", color=color, name=name, textures=textures)


def obj_materials(path, face_count: int):
    """The materials of OBJ ``path`` whose mesh has ``face_count`` triangles:
    ``(specs, face_material (F,) int64, notes)``, or None when the file names no ``mtllib`` or
    ``usemtl``. ``notes`` are one line each (an undefined material, an emitter)."""
    from sgbake.io.files import regular_file

    path = Path(path)
    regular_file(path)
    libraries, groups, counts, notes = [], [], [], []
    current = DEFAULT
    with open(path, errors="replace") as handle:
        for raw in handle:
            if raw.startswith("mtllib"):
                libraries += [path.parent / w for w in raw.split("#", 1)[0].split()[1:]]
            elif raw.startswith("usemtl"):
                current = " ".join(raw.split("#", 1)[0].split()[1:]) or DEFAULT
            elif raw.startswith("f ") or raw.startswith("f\t"):
                corners = len(raw.split("#", 1)[0].split()) - 1
                groups.append(current)
                counts.append(max(corners - 2, 0))
    if not libraries and set(groups) <= {DEFAULT}:
        return None
    defined = {}
    for library in libraries:
        defined.update(read_mtl(library))
    per_face = np.repeat(np.arange(len(groups)), counts)
    if per_face.size != face_count:
        raise InputError(f"its face lines make {per_face.size} triangles, the mesh read has {face_count}: "
                         f"cannot map usemtl groups to faces", path)
    names = list(dict.fromkeys(groups))
    specs = []
    for name in names:
        if name not in defined:
            notes.append(f"{path}: usemtl {name!r} is in no mtllib file; its faces take the default diffuse")
        elif max(defined[name].get("Ke", (0.0,))) > 0.0:
            notes.append(f"{path}: material {name!r} emits light (Ke); sgbake bakes no emitters, read as a surface")
        specs.append(_spec(re.sub(r"[^A-Za-z0-9_]", "_", name), defined.get(name, {})))
    index = {name: k for k, name in enumerate(names)}
    face_material = np.array([index[g] for g in groups], np.int64)[per_face]
    return specs, face_material, notes


def adopt_obj_materials(parts, files, specs: list, folder, localize: bool = True) -> list:
    """Give every OBJ and glTF part its file's materials (``sgbake scene`` without
    ``--material``): appends their specs to ``specs``, sets each part's ``material`` to its most
    common one and ``face_materials`` to its faces' (a glTF part also takes its geometry from
    :func:`sgbake.scene.gltf_materials.read_gltf`, so faces and materials come from one reader).
    Each texture is read once now (a bad image fails here, not at bake time) and, with
    ``localize``, copied into ``folder`` (the scene's) when it lies outside
    (:func:`sgbake.usd.relocate.localize_file`); a glTF's embedded images are written there.
    Returns the notes."""
    from sgbake.io.images import read_texture

    notes = []
    for part, path in zip(parts, files):
        suffix = Path(path).suffix.lower()
        if suffix in (".gltf", ".glb"):
            from sgbake.scene.gltf_materials import read_gltf

            part.mesh, own, face_material, more = read_gltf(path, folder)
        elif suffix == ".obj" and (found := obj_materials(path, part.mesh.face_count)) is not None:
            own, face_material, more = found
        else:
            continue
        notes += more
        for spec in own:
            for key, texture in list(spec.textures.items()):
                read_texture(texture[0])
                if localize:
                    from sgbake.usd.relocate import localize_file

                    texture = (localize_file(texture[0], folder),) + tuple(texture[1:])
                spec.textures[key] = (Path(texture[0]),) + tuple(texture[1:])
        offset = len(specs)
        specs += own
        part.material = offset + int(np.bincount(face_material).argmax())
        part.face_materials = offset + face_material
    return notes
