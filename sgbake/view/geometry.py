"""The geometry and camera the viewer page draws, read from a baked layer.

The engine manifest (docs/engine-output.md) holds no geometry: a consumer reads it from the USD
scene. The page cannot run USD, so this module reads the baked layer once through
:func:`sgbake.scene.read.read_scene` (world-space triangles, normals, bound material, the scene
camera) and writes each mesh as one small binary file of de-indexed corners (docs/viewer.md):
three corners per triangle, each with its world position, normal, lightmap UV
(``primvars:sgbake:st``, zero where the mesh has none) and the USD point it came from (the SSDF
sample of the vertex domain).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sgbake.errors import AssetError
from sgbake.export.primvar import mesh_corners

#: Per-corner attributes of a mesh file, in the order they follow each other: name -> (type, components).
ATTRIBUTES = {"position": ("float32", 3), "normal": ("float32", 3), "lightmap": ("float32", 2), "point": ("int32", 1)}


@dataclasses.dataclass
class ViewMesh:
    """One mesh as the page draws it.

    Attributes
    ----------
    prim : str
        The key of its manifest entry (:func:`sgbake.render.scene_input.manifest_key`: the prim's
        path, or a PointInstancer instance's prototype prim).
    material : str or None
        The bound material's prim path.
    corners : dict of str to ndarray
        :data:`ATTRIBUTES` arrays, ``(3 T, components)``.
    has_lightmap : bool
        ``primvars:sgbake:st`` was found (the texel-domain SSDF needs it).
    frame : ndarray of shape (3, 3)
        ``sgSsdfFrame``: world directions into the prim's own frame (an SSDF in ``space`` local: a
        moving prim's, an instance's of its prototype), identity for world-space SSDFs.
    path : str
        The drawn prim's path (a PointInstancer instance's ``<instancer>/instance_<i>/...``).
    """

    prim: str
    material: str | None
    corners: dict
    has_lightmap: bool
    frame: np.ndarray
    path: str = ""

    def to_bytes(self) -> bytes:
        """The mesh file: the attributes' arrays one after another, little-endian."""
        parts = []
        for name, (kind, _) in ATTRIBUTES.items():
            dtype = "<f4" if kind == "float32" else "<i4"
            parts.append(np.ascontiguousarray(self.corners[name], dtype).tobytes())
        return b"".join(parts)

    def layout(self) -> dict:
        """Byte offset, type and components of each attribute in :meth:`to_bytes`."""
        out, offset = {}, 0
        count = len(self.corners["position"])
        for name, (kind, components) in ATTRIBUTES.items():
            out[name] = {"offset": offset, "type": kind, "components": components}
            offset += 4 * components * count
        return out


def _ssdf_frame(item, space) -> np.ndarray:
    """The world -> prim rotation of a prim whose SSDF is in its own frame (``space`` local: a
    moving prim, an instance); identity for a world-space one."""
    if space != "local" or item.to_world is None:
        return np.eye(3)
    m = np.asarray(item.to_world, np.float64)[:3, :3]
    rotation = m / np.linalg.norm(m, axis=0, keepdims=True)
    return rotation.T


def view_meshes(scene, stage, manifest=None) -> list:
    """:class:`ViewMesh` of every mesh of ``scene`` (:func:`sgbake.scene.read.read_scene` of the
    baked layer opened as ``stage``), each keyed to its entry of ``manifest``."""
    from sgbake.render.scene_input import manifest_key

    entries = {m["prim"]: m for m in (manifest or {}).get("meshes", [])}
    out = []
    for item in scene.meshes:
        key = manifest_key(item, entries)
        space = entries.get(key, {}).get("visibility", {}).get("space")
        mesh = item.mesh
        faces = np.asarray(mesh.faces, np.int64).reshape(-1)
        if faces.size == 0:
            continue
        triangles = faces.size // 3
        points, lightmap = mesh_corners(stage.GetPrimAtPath(key), scene.time, triangles)
        corners = {"position": np.asarray(mesh.positions, np.float32)[faces],
                   "normal": np.asarray(mesh.normals, np.float32)[faces],
                   "lightmap": np.zeros((3 * triangles, 2), np.float32) if lightmap is None else lightmap,
                   "point": np.zeros(3 * triangles, np.int32) if points is None else points}
        if not np.isfinite(corners["position"]).all():
            raise AssetError("mesh has non-finite positions", item.path)
        out.append(ViewMesh(key, item.material, corners, lightmap is not None, _ssdf_frame(item, space), item.path))
    return out


def view_camera(scene, meshes) -> dict:
    """The start camera of the page: the scene's camera (as ``sgbake render`` takes it), else the
    framing camera of :func:`sgbake.render.camera.frame_bounds`; with the scene's bounds, whose
    centre the orbit turns about."""
    from sgbake.render.camera import Camera, frame_bounds

    points = np.concatenate([m.corners["position"] for m in meshes]).astype(np.float64)
    lo, hi = points.min(0), points.max(0)
    if scene.camera is not None:
        info = scene.camera
        camera = Camera.from_matrix(info.to_world, info.fov_y, info.near, info.far)
        path = info.path
    else:
        camera, path = frame_bounds(lo, hi), None
    return {"prim": path, "eye": [float(x) for x in camera.eye],
            "toWorld": [[float(x) for x in row] for row in camera.to_world],
            "fovY": float(camera.fov_y), "near": float(camera.near), "far": float(camera.far),
            "bounds": [[float(x) for x in lo], [float(x) for x in hi]]}


__all__ = ["ATTRIBUTES", "ViewMesh", "view_meshes", "view_camera"]
