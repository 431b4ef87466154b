"""Triangle meshes in, one :class:`Mesh` out: pymeshlab for OBJ/PLY/STL/OFF/..., pxr for USD.

Every loader returns positions in the world frame (USD: the prim's local-to-world transform
applied), triangles (polygons fan-triangulated), per-vertex unit normals (from the file when it has
them, else area-weighted face normals) and per-vertex UVs when the file has a usable set. Bad files
raise :class:`~sgbake.errors.InputError` naming the file and the problem in one line: NaN/Inf
coordinates, no triangles, face indices out of range, unreadable data.

:func:`clean_mesh` merges coincident vertices, drops degenerate faces and unreferenced vertices, and
repairs missing normals, returning a report of what it did; the visibility baker always runs it.

Face-varying UVs (OBJ ``vt`` with seams, USD ``primvars:st`` faceVarying) become per-vertex UVs by
splitting every vertex into one copy per distinct UV it carries, so a UV seam is two vertices at the
same position. ``clean_mesh`` keeps those copies apart (its merge key includes the UV).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from sgbake.errors import InputError, UsageError
from sgbake.io.atomic import atomic_path

#: Suffixes read through pxr; everything else goes to pymeshlab.
USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
#: Suffixes pymeshlab reads that sgbake has tested.
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".3ds", ".dae", ".gltf", ".glb")


@dataclasses.dataclass
class Mesh:
    """A triangle mesh in the world frame.

    Attributes
    ----------
    positions : ndarray of shape (V, 3), float64
    faces : ndarray of shape (F, 3), int64
        Counter-clockwise triangles (outward normal by the right-hand rule).
    normals : ndarray of shape (V, 3), float64
        Unit per-vertex normals.
    uvs : ndarray of shape (V, 2), float64, or None
        Per-vertex texture coordinates (``st``), ``None`` when the source has none.
    name : str
        A short name (file stem, or the USD prim path).
    source : str
        Where it came from (file path, ``file.usda:/World/Mesh``).
    normals_from_source : bool
        True when the normals were read from the file, False when computed here.
    """

    positions: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray | None = None
    name: str = ""
    source: str = ""
    normals_from_source: bool = False

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def face_count(self) -> int:
        return int(self.faces.shape[0])

    def bounds(self):
        """``(lower, upper)`` corners of the axis-aligned bounding box, each ``(3,)`` float64."""
        return self.positions.min(axis=0), self.positions.max(axis=0)


# --------------------------------------------------------------------------------------------
# geometry helpers (pure numpy)
# --------------------------------------------------------------------------------------------

def face_normals(positions, faces):
    """Un-normalized face normals ``(F, 3)``: the cross product, of length twice the face area."""
    p = np.asarray(positions, np.float64)
    f = np.asarray(faces, np.int64)
    return np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])


def vertex_normals(positions, faces):
    """Area-weighted vertex normals ``(V, 3)``: the sum of the adjacent faces' cross products.

    Vertices with no face (or whose faces cancel) get ``(0, 0, 1)`` rather than a zero vector, so
    downstream code never normalizes zero.
    """
    p = np.asarray(positions, np.float64)
    fn = face_normals(p, faces)
    acc = np.zeros_like(p)
    for k in range(3):
        np.add.at(acc, np.asarray(faces)[:, k], fn)
    length = np.linalg.norm(acc, axis=1)
    ok = length > 0.0
    out = np.zeros_like(p)
    out[:, 2] = 1.0
    out[ok] = acc[ok] / length[ok, None]
    return out


def point_normals(point_positions, point_faces, vertex_map=None):
    """:func:`vertex_normals` over the mesh's own points, then carried to the vertices a UV split
    made (``vertex_map``: the point of each vertex, None when nothing was split): the copies of a
    point at a UV seam share one normal."""
    normals = vertex_normals(point_positions, point_faces)
    return normals if vertex_map is None else normals[np.asarray(vertex_map, np.int64)]


#: Coordinates beyond this are refused: squared distances in the float32 ray tracer and SSDF
#: kernels overflow near 1.8e19, and no scene in metres or centimetres comes near it.
MAX_COORDINATE = 1e18


def validate_mesh(positions, faces, path, uvs=None):
    """Raise :class:`InputError` for NaN/Inf coordinates, no faces, or indices out of range."""
    positions = np.asarray(positions)
    faces = np.asarray(faces)
    if positions.ndim != 2 or positions.shape[1] != 3 or positions.shape[0] == 0:
        raise InputError("mesh has no vertices", path)
    bad = ~np.isfinite(positions).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise InputError(f"{int(bad.sum())} vertices have NaN or infinite coordinates (first: vertex {first})",
                         path)
    far = np.abs(positions).max(axis=1) > MAX_COORDINATE
    if far.any():
        raise InputError(f"{int(far.sum())} vertices lie beyond {MAX_COORDINATE:.0e} units "
                         f"(first: vertex {int(np.flatnonzero(far)[0])}); such coordinates overflow the float32 "
                         "distances of the ray tracer", path)
    if faces.ndim != 2 or faces.shape[0] == 0:
        raise InputError("mesh has no faces", path)
    if faces.min() < 0 or faces.max() >= positions.shape[0]:
        f = int(np.flatnonzero((faces < 0).any(axis=1) | (faces >= positions.shape[0]).any(axis=1))[0])
        raise InputError(f"face {f} indexes vertex {int(faces[f].max()) if faces[f].max() >= positions.shape[0] else int(faces[f].min())}, "
                         f"out of range for {positions.shape[0]} vertices", path)
    if uvs is not None and not np.isfinite(np.asarray(uvs)).all():
        raise InputError("texture coordinates contain NaN or infinite values", path)


def _split_by_corner_uv(faces, corner_uvs):
    """Turn per-corner UVs ``(F, 3, 2)`` into per-vertex UVs by splitting vertices at seams.

    Returns ``(new_faces (F, 3), vertex_map (V',) original vertex of each new vertex, uvs (V', 2))``.
    A vertex whose corners all carry the same UV stays one vertex.
    """
    f = np.asarray(faces, np.int64).reshape(-1)
    uv = np.asarray(corner_uvs, np.float64).reshape(-1, 2)
    key = np.concatenate([f[:, None].astype(np.float64), uv], axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    return inverse.reshape(-1, 3), f[first], uv[first]


def _fan_triangulate(counts, indices, path):
    """Fan-triangulate polygons; returns ``(faces (F, 3), corner (F, 3))`` (corners index ``indices``)."""
    counts = np.asarray(counts, np.int64)
    indices = np.asarray(indices, np.int64)
    if counts.size == 0 or counts.sum() != indices.size:
        raise InputError(f"faceVertexCounts sum to {int(counts.sum())} but there are {indices.size} "
                         f"faceVertexIndices", path)
    if (counts < 3).any():
        counts_ok = counts >= 3
        # polygons with fewer than 3 corners are degenerate: skip them, but keep the index walk
    else:
        counts_ok = np.ones(counts.shape, bool)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = np.where(counts_ok, counts - 2, 0)
    poly = np.repeat(np.arange(counts.size), ntri)
    local = np.arange(ntri.sum()) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    base = starts[poly]
    corner = np.stack([base, base + local + 1, base + local + 2], axis=1)
    return indices[corner], corner


# --------------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------------

def load_mesh(path) -> Mesh:
    """Load a mesh file: OBJ/PLY/STL/OFF/... through pymeshlab, USD through pxr.

    USD files: every ``UsdGeom.Mesh`` on the stage (not under an invisible or non-default purpose
    is not filtered: all meshes), merged in world space (:func:`mesh_from_usd` each). The result is
    validated (see :func:`validate_mesh`) but not cleaned: call :func:`clean_mesh`.
    """
    from sgbake.io.mesh_checks import check_mesh_file
    from sgbake.io.files import regular_file

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in USD_SUFFIXES:
        regular_file(path)
        return _load_usd(path)
    check_mesh_file(path, MESH_SUFFIXES)  # before pymeshlab, which crashes on what it cannot read
    return _load_pymeshlab(path)


def _file_declares_normals(path: Path) -> bool:
    """Whether the file itself stores vertex normals (pymeshlab always returns some)."""
    suffix = path.suffix.lower()
    try:
        with open(path, "rb") as fh:
            head = fh.read(1 << 16)
    except OSError:
        return False
    if suffix == ".ply":
        end = head.find(b"end_header")
        return b"property float nx" in head[:end] or b"property double nx" in head[:end]
    if suffix == ".obj":
        return b"\nvn " in head or head.startswith(b"vn ")
    return False


def _ply_declared_counts(path: Path):
    """``(vertices, faces)`` a PLY header declares, or None for other formats."""
    if path.suffix.lower() != ".ply":
        return None
    try:
        with open(path, "rb") as fh:
            head = fh.read(1 << 16)
    except OSError:
        return None
    end = head.find(b"end_header")
    counts = {}
    for line in head[:end].splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element" and parts[1] in (b"vertex", b"face"):
            try:
                counts[parts[1]] = int(parts[2])
            except ValueError:
                return None
    return counts.get(b"vertex", 0), counts.get(b"face", 0)


def _load_pymeshlab(path: Path) -> Mesh:
    import pymeshlab

    ms = pymeshlab.MeshSet()
    try:
        ms.load_new_mesh(str(path))
    except Exception as exc:  # pymeshlab raises its own PyMeshLabException with a long text
        message = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise InputError(f"cannot read mesh: {message}", path) from None
    m = ms.current_mesh()
    declared = _ply_declared_counts(path)
    if declared is not None and (m.vertex_number() < declared[0] or m.face_number() < declared[1]):
        # pymeshlab stops silently at the first token it cannot parse (e.g. "nan" in ASCII PLY)
        raise InputError(f"header declares {declared[0]} vertices and {declared[1]} faces but only "
                         f"{m.vertex_number()} and {m.face_number()} could be read (truncated, or a "
                         f"NaN / non-numeric value)", path)
    positions = np.array(m.vertex_matrix(), dtype=np.float64)
    faces = np.array(m.face_matrix(), dtype=np.int64) if m.face_number() else np.zeros((0, 3), np.int64)
    validate_mesh(positions, faces, path)
    uvs = None
    point_positions, point_faces = positions, faces
    if m.has_wedge_tex_coord():
        wedge = np.array(m.wedge_tex_coord_matrix(), dtype=np.float64).reshape(-1, 3, 2)
        faces, vmap, uvs = _split_by_corner_uv(faces, wedge)
        positions = positions[vmap]
    elif m.has_vertex_tex_coord():
        uvs = np.array(m.vertex_tex_coord_matrix(), dtype=np.float64)
        vmap = None
    else:
        vmap = None
    from_file = _file_declares_normals(path)
    if from_file:
        normals = np.array(m.vertex_normal_matrix(), dtype=np.float64)
        if vmap is not None:
            normals = normals[vmap]
        length = np.linalg.norm(normals, axis=1)
        if not (np.isfinite(length).all() and (length > 0).all()):
            from_file = False
        else:
            normals = normals / length[:, None]
    if not from_file:
        normals = point_normals(point_positions, point_faces, vmap)
    validate_mesh(positions, faces, path, uvs)
    return Mesh(positions, faces, normals, uvs, name=path.stem, source=str(path), normals_from_source=from_file)


def _load_usd(path: Path) -> Mesh:
    from sgbake.errors import EnvironmentError_

    try:
        import sgbake.usd  # noqa: F401  (registers sgbake's schemas before the first stage opens)
    except EnvironmentError_:
        pass  # a stage was opened before registration: geometry needs no sgbake schema
    from pxr import UsdGeom

    from sgbake.usd.layer import open_stage

    stage = open_stage(path)  # the one USD opener: checked asset paths, parse errors as InputError
    meshes = [mesh_from_usd(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    if not meshes:
        raise InputError("USD stage has no UsdGeom.Mesh", path)
    merged = merge_meshes(meshes, name=path.stem, source=str(path))
    return merged


def merge_meshes(meshes, name: str = "", source: str = "") -> Mesh:
    """Concatenate meshes into one (indices offset). UVs are kept only when every mesh has them."""
    offsets = np.cumsum([0] + [m.vertex_count for m in meshes])
    positions = np.concatenate([m.positions for m in meshes])
    faces = np.concatenate([m.faces + o for m, o in zip(meshes, offsets[:-1])])
    normals = np.concatenate([m.normals for m in meshes])
    uvs = np.concatenate([m.uvs for m in meshes]) if all(m.uvs is not None for m in meshes) else None
    return Mesh(positions, faces, normals, uvs, name=name, source=source,
                normals_from_source=all(m.normals_from_source for m in meshes))


def _primvar_per_vertex(values, interpolation, n_points, corners, faces_tri, what, source):
    """Map a primvar to per-corner values ``(F, 3, k)`` (None when it cannot be mapped)."""
    from pxr import UsdGeom

    values = np.asarray(values, np.float64)
    if values.ndim == 1:
        values = values[:, None]
    if interpolation in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying) and len(values) == n_points:
        return values[faces_tri]
    if interpolation == UsdGeom.Tokens.faceVarying and len(values) > corners.max():
        return values[corners]
    if interpolation == UsdGeom.Tokens.constant and len(values) >= 1:
        return np.broadcast_to(values[0], faces_tri.shape + values.shape[1:]).copy()
    return None


def _corner_primvars(prim, mesh, time, n_points, corners, faces, source):
    """Per-corner ``(st or None, normals or None)`` of a USD mesh (the first of ``st``, ``uv``,
    ``st0`` with a value; ``primvars:normals``, else ``normals``), each ``(F, 3, k)``."""
    from pxr import UsdGeom

    pv_api = UsdGeom.PrimvarsAPI(prim)
    corner_uv = None
    for uv_name in ("st", "uv", "st0"):
        pv = pv_api.GetPrimvar(uv_name)
        if pv and pv.HasValue():
            vals = pv.ComputeFlattened(time)
            if vals is not None and len(vals):
                corner_uv = _primvar_per_vertex(vals, pv.GetInterpolation(), n_points, corners,
                                                faces, "st", source)
            break
    normal_values, normal_interp = None, None
    pvn = pv_api.GetPrimvar("normals")
    if pvn and pvn.HasValue():
        normal_values, normal_interp = pvn.ComputeFlattened(time), pvn.GetInterpolation()
    elif mesh.GetNormalsAttr().HasValue():
        normal_values, normal_interp = mesh.GetNormalsAttr().Get(time), mesh.GetNormalsInterpolation()
    corner_n = None
    if normal_values is not None and len(normal_values):
        corner_n = _primvar_per_vertex(normal_values, normal_interp, n_points, corners, faces,
                                       "normals", source)
    return corner_uv, corner_n


def _posed_points(world_points, shape, source):
    """``world_points`` as float64 ``(P, 3)``, checked against the prim's ``shape`` and finite."""
    world = np.asarray(world_points, np.float64)
    if world.shape != shape:
        raise InputError(f"posed points have shape {world.shape}, the mesh has {shape[0]} points", source)
    if not np.isfinite(world).all():
        bad = int((~np.isfinite(world).all(axis=1)).sum())
        raise InputError(f"{bad} posed points have NaN or infinite coordinates", source)
    return world


def _authored_normals(corner_n, lin, faces, computed):
    """Per-vertex normals from authored corner normals through the linear part ``lin``
    (row-vector form): the average of the corners' normals that land on each vertex. A vertex
    that no face uses, or whose corners' normals cancel, keeps its ``computed`` normal (one such
    vertex does not discard the normals of all the others)."""
    inv_t = np.linalg.inv(lin).T
    acc = np.zeros(computed.shape)
    # row vectors: tangents map as v A, so normals as n A^{-T} (n A^{-T} . v A = n . v)
    np.add.at(acc, faces.reshape(-1), corner_n.reshape(-1, 3) @ inv_t)
    length = np.linalg.norm(acc, axis=1)
    ok = length > 1e-12 * max(float(length.max(initial=0.0)), 1e-300)
    out = np.asarray(computed, np.float64).copy()
    out[ok] = acc[ok] / length[ok, None]
    return out


def mesh_from_usd(prim, time=None, *, world_points=None, local: bool = False) -> Mesh:
    """One ``UsdGeom.Mesh`` prim as a :class:`Mesh` in world space.

    The local-to-world transform ``M`` (row-vector convention, ``p' = p M``) is applied to points;
    normals go through the inverse transpose of its 3x3 part and are re-normalized; a transform
    with negative determinant (a mirror) or ``orientation = leftHanded`` reverses the winding so that
    triangles stay counter-clockwise about the outward normal. Polygons are fan-triangulated from
    ``faceVertexCounts``. ``primvars:st`` (or ``primvars:uv``) becomes the UVs when it is vertex,
    varying or faceVarying (faceVarying UVs split vertices at seams). Normals come from
    ``primvars:normals`` or ``normals`` when present, else from the faces (area-weighted).

    ``world_points (P, 3)``, when given, are the prim's points already posed in world space (a
    skinned mesh's, :func:`sgbake.scene.skin.posed_points`): they replace the authored
    points, no transform is applied (so only ``orientation`` decides the winding; the caller
    handles a mirror in the transforms that posed them, as
    :func:`sgbake.scene.skin.posed_mesh` does), and the normals are recomputed from the
    posed faces (authored normals are of the unposed points and are not skinned here). Topology and
    UVs are the prim's, as without it.

    ``local=True`` reads the mesh in the prim's own frame: the authored points and normals with no
    transform (a moving prim's rest mesh, independent of its time samples).
    """
    from pxr import Usd, UsdGeom

    if time is None:
        time = Usd.TimeCode.Default()
    source = f"{prim.GetStage().GetRootLayer().realPath}:{prim.GetPath()}"
    mesh = UsdGeom.Mesh(prim)
    points = mesh.GetPointsAttr().Get(time)
    counts = mesh.GetFaceVertexCountsAttr().Get(time)
    indices = mesh.GetFaceVertexIndicesAttr().Get(time)
    if points is None or len(points) == 0:
        raise InputError("mesh has no points", source)
    if counts is None or indices is None or len(counts) == 0:
        raise InputError("mesh has no faces", source)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    indices = np.asarray(indices, np.int64)
    if indices.min() < 0 or indices.max() >= len(points):
        raise InputError(f"faceVertexIndices reach {int(indices.max())}, out of range for "
                         f"{len(points)} points", source)
    faces, corners = _fan_triangulate(counts, indices, source)
    if not np.isfinite(points).all():
        bad = int((~np.isfinite(points).all(axis=1)).sum())
        raise InputError(f"{bad} points have NaN or infinite coordinates", source)

    if world_points is None:
        xf = (np.eye(4) if local else
              np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time), dtype=np.float64))
        lin, trans = xf[:3, :3], xf[3, :3]
        world = points @ lin + trans
        det = np.linalg.det(lin)
    else:
        world = _posed_points(world_points, points.shape, source)
        det = 1.0
    flip = (det < 0.0) != (mesh.GetOrientationAttr().Get(time) == UsdGeom.Tokens.leftHanded)
    if flip:
        faces = faces[:, ::-1].copy()
        corners = corners[:, ::-1].copy()

    corner_uv, corner_n = _corner_primvars(prim, mesh, time, len(points), corners, faces, source)

    point_faces = faces
    vmap = np.arange(len(points))
    uvs = None
    if corner_uv is not None:
        faces, vmap, uvs = _split_by_corner_uv(faces, corner_uv[..., :2])
    positions = world[vmap]

    # Computed normals are smooth over the prim's points (faceVertexIndices), as Hydra computes
    # them: a UV seam does not crease the surface, two points that merely coincide (the corner
    # of two walls written as separate points) do.
    normals = point_normals(world, point_faces, vmap)
    from_source = world_points is None and corner_n is not None and np.isfinite(corner_n).all()
    if from_source:
        normals = _authored_normals(corner_n, lin, faces, normals)
    validate_mesh(positions, faces, source, uvs)
    return Mesh(positions, faces, normals, uvs, name=str(prim.GetPath()), source=source,
                normals_from_source=from_source)


# --------------------------------------------------------------------------------------------
# cleaning
# --------------------------------------------------------------------------------------------

def _merge_map(p, uvs, pitch: float):
    """``(remap, keep_vertex)``: the merged index of every vertex and the first original vertex of
    each merged one, in the original order (stable ids for users). Positions snap to a grid of
    ``pitch`` (0: only bit-identical positions merge); vertices with different UVs never merge."""
    key_pos = np.round((p - p.min(axis=0)) / pitch) if pitch > 0 else p
    key = key_pos if uvs is None else np.concatenate([key_pos, uvs], axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return rank[inverse.reshape(-1)], first[order]


def clean_mesh(mesh: Mesh, *, merge_tolerance: float = 0.0, area_tolerance: float = 1e-14,
               return_map: bool = False):
    """Merge coincident vertices, drop degenerate faces and unreferenced vertices, fix normals.

    Parameters
    ----------
    mesh : Mesh
    merge_tolerance : float
        Vertices closer than ``merge_tolerance * bbox diagonal`` merge (snapped to a grid of that
        pitch, so two points just either side of a grid line may stay apart); 0 merges only
        bit-identical positions. Vertices with different UVs never merge (seams stay split).
    area_tolerance : float
        Faces with area below ``area_tolerance * diagonal^2`` count as degenerate, as do faces with
        a repeated vertex after merging.

    Returns
    -------
    mesh : Mesh
        A new mesh; normals of merged vertices are the normalized mean of the merged normals (file
        normals) or recomputed area-weighted (computed normals).
    report : dict
        ``merged_vertices``, ``degenerate_faces``, ``unreferenced_vertices``, ``repaired_normals``,
        ``vertices``, ``faces``.
    vertex_map : ndarray of shape (V,), int64
        Only with ``return_map``: the new index of every original vertex (-1 when dropped as
        unreferenced), so per-vertex data can be carried back to the original vertex ids.
    """
    validate_mesh(mesh.positions, mesh.faces, mesh.source, mesh.uvs)
    p = np.asarray(mesh.positions, np.float64)
    diag = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))) or 1.0
    remap, keep_vertex = _merge_map(p, mesh.uvs, merge_tolerance * diag)
    merged = p.shape[0] - keep_vertex.size

    faces = remap[mesh.faces]
    positions = p[keep_vertex]
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    area = 0.5 * np.linalg.norm(face_normals(positions, faces), axis=1)
    degenerate = repeated | (area <= area_tolerance * diag * diag)
    faces = faces[~degenerate]
    if faces.shape[0] == 0:
        raise InputError("mesh has no faces left after dropping degenerate ones", mesh.source)

    used = np.zeros(positions.shape[0], bool)
    used[faces.reshape(-1)] = True
    unreferenced = int((~used).sum())
    new_index = np.cumsum(used) - 1
    faces = new_index[faces]
    old_of_new = keep_vertex[used]  # original vertex of each kept vertex (for normals/uvs)
    positions = positions[used]
    uvs = None if mesh.uvs is None else np.asarray(mesh.uvs, np.float64)[old_of_new]

    repaired = 0
    if mesh.normals_from_source:
        acc = np.zeros((keep_vertex.size, 3))
        np.add.at(acc, remap, np.asarray(mesh.normals, np.float64))
        acc = acc[used]
        length = np.linalg.norm(acc, axis=1)
        computed = vertex_normals(positions, faces)
        bad = ~(np.isfinite(length) & (length > 1e-12))
        repaired = int(bad.sum())
        normals = np.where(bad[:, None], computed, acc / np.where(bad, 1.0, length)[:, None])
    else:
        normals = vertex_normals(positions, faces)
    out = Mesh(positions, faces.astype(np.int64), normals, uvs, name=mesh.name, source=mesh.source,
               normals_from_source=mesh.normals_from_source)
    report = {"vertices": out.vertex_count, "faces": out.face_count, "merged_vertices": int(merged),
              "degenerate_faces": int(degenerate.sum()), "unreferenced_vertices": unreferenced,
              "repaired_normals": repaired}
    if return_map:
        vertex_map = np.where(used[remap], new_index[remap], -1).astype(np.int64)
        return out, report, vertex_map
    return out, report


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------

def write_mesh(mesh: Mesh, path) -> Path:
    """Write a mesh as PLY or OBJ through pymeshlab, atomically (with normals, and UVs if any)."""
    import pymeshlab

    path = Path(path)
    if path.suffix.lower() not in (".ply", ".obj", ".stl", ".off"):
        raise UsageError(f"write_mesh writes .ply, .obj, .stl or .off, got {path.suffix!r}")
    kwargs = {"vertex_matrix": np.asarray(mesh.positions, np.float64),
              "face_matrix": np.asarray(mesh.faces, np.int32),
              "v_normals_matrix": np.asarray(mesh.normals, np.float64)}
    if mesh.uvs is not None:
        kwargs["v_tex_coords_matrix"] = np.asarray(mesh.uvs, np.float64)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(**kwargs), mesh.name or "mesh")
    with atomic_path(path) as tmp:
        save = {}
        if path.suffix.lower() in (".ply", ".obj"):
            save["save_vertex_normal"] = True
        if mesh.uvs is not None and path.suffix.lower() == ".ply":
            save["save_vertex_coord"] = True
        try:
            ms.save_current_mesh(str(tmp), **save)
        except Exception as exc:
            raise InputError(f"cannot write mesh: {' '.join(str(exc).split())[:200]}", path) from None
    return path
