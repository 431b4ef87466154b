"""Texel domain: one sample per covered lightmap texel, from the mesh's UVs or from xatlas.

UV set: the mesh's own (``Mesh.uvs``) when it is *suitable*: inside [0, 1]^2 and with less than
1 % of the covered lightmap texels covered twice (overlapping charts would share samples). Else
xatlas unwraps the mesh; it is superlinear and single-threaded (16 k triangles of the bunny's
res2 model: 5.2 s here), so meshes above :data:`XATLAS_CHUNK` triangles are cut into spatial chunks of at
most that many triangles (median splits of the triangle centroids), which xatlas charts one by
one and packs into one atlas; the result's ``uv_source`` says ``xatlas`` or ``xatlas-chunked-K``.

Rasterization: a texel is covered when its centre ``((x + 0.5)/W, (y + 0.5)/H)`` lies in a
triangle (edge functions with a tiny tolerance); its sample is the barycentric interpolation of the
triangle's positions and (normalized) vertex normals. Uncovered texels inherit the SSDF of the
nearest covered texel by iterative 8-neighbour dilation, so bilinear lookups at chart borders
never read empty texels.
"""

from __future__ import annotations

import numba
import numpy as np

XATLAS_CHUNK = 20000

#: xatlas atlases kept alive after their unwrap, each destroyed only this many unwraps later.
#: Destroying an atlas stops its task scheduler's worker threads (xatlas.cpp, ``~TaskScheduler``:
#: ``worker.wakeup = true; worker.cv.notify_one(); join``), and the wake-up is stored and
#: notified without the worker's mutex held: a worker between the check of its wait's predicate
#: and the wait itself (it has just run the last task of ``generate``, and on a loaded machine
#: may be descheduled there) misses it and the join waits forever. A bake of 256 small meshes
#: (one unwrap each) hung so, the main thread in ``xatlas::Destroy`` and every other thread
#: idle, and a loop of box unwraps after about 9,400 of them; with each atlas held it ran 30,000
#: (decision 191). An atlas destroyed a few unwraps later has its workers parked in the wait,
#: where the notification reaches them. The cost is its idle threads (hardware threads - 1
#: each) meanwhile.
HOLD_ATLASES = 8
_held = []


@numba.njit(cache=True)
def _rasterize(uv, faces, width, height, owner, bary, count):
    """For every texel centre, the covering triangle (``owner``) and barycentrics; ``count``
    counts coverings (overlap detection)."""
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay = uv[a, 0] * width, uv[a, 1] * height
        bx, by = uv[b, 0] * width, uv[b, 1] * height
        cx, cy = uv[c, 0] * width, uv[c, 1] * height
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if abs(area) < 1e-20:
            continue
        x0 = max(int(np.floor(min(ax, bx, cx) - 0.5)), 0)
        x1 = min(int(np.ceil(max(ax, bx, cx) - 0.5)), width - 1)
        y0 = max(int(np.floor(min(ay, by, cy) - 0.5)), 0)
        y1 = min(int(np.ceil(max(ay, by, cy) - 0.5)), height - 1)
        for y in range(y0, y1 + 1):
            py = y + 0.5
            for x in range(x0, x1 + 1):
                px = x + 0.5
                w0 = ((bx - px) * (cy - py) - (by - py) * (cx - px)) / area
                w1 = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) / area
                w2 = 1.0 - w0 - w1
                if w0 >= -1e-9 and w1 >= -1e-9 and w2 >= -1e-9:
                    # overlap counts only strict interiors: a centre on a shared edge is no overlap
                    if w0 > 1e-6 and w1 > 1e-6 and w2 > 1e-6:
                        count[y, x] += 1
                    if owner[y, x] < 0:
                        owner[y, x] = f
                        bary[y, x, 0] = w0
                        bary[y, x, 1] = w1
                        bary[y, x, 2] = w2


def rasterize(uv, faces, size):
    """``(owner (H, W) int64, -1 uncovered; bary (H, W, 3); count (H, W))`` for a square map."""
    owner = np.full((size, size), -1, np.int64)
    bary = np.zeros((size, size, 3))
    count = np.zeros((size, size), np.int64)
    _rasterize(np.ascontiguousarray(uv, np.float64), np.ascontiguousarray(faces, np.int64), size, size,
               owner, bary, count)
    return owner, bary, count


def uvs_suitable(uvs, faces, size) -> bool:
    """Inside [0, 1]^2 (1e-6 slack) and under 1 % of covered texels covered twice."""
    if uvs is None or not np.isfinite(uvs).all():
        return False
    if uvs.min() < -1e-6 or uvs.max() > 1 + 1e-6:
        return False
    owner, _, count = rasterize(uvs, faces, size)
    covered = (owner >= 0).sum()
    return covered > 0 and (count > 1).sum() < 0.01 * covered


def _chunks(positions, faces, limit):
    """Face index groups of at most ``limit`` faces, by median splits of centroids."""
    centroids = positions[faces].mean(axis=1)
    groups, stack = [], [np.arange(len(faces))]
    while stack:
        g = stack.pop()
        if len(g) <= limit:
            groups.append(g)
            continue
        c = centroids[g]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        order = g[np.argsort(c[:, axis], kind="stable")]
        half = len(order) // 2
        stack.extend([order[:half], order[half:]])
    return groups


def xatlas_unwrap(positions, faces, size):
    """Lightmap UVs by xatlas: ``(vertex_map (V',) into positions, faces (F, 3), uvs (V', 2), source)``."""
    import xatlas

    pack = xatlas.PackOptions()
    pack.resolution = int(size)
    pack.padding = 1
    pack.bilinear = True
    groups = [np.arange(len(faces))] if len(faces) <= XATLAS_CHUNK else _chunks(positions, faces, XATLAS_CHUNK)
    atlas = xatlas.Atlas()
    locals_ = []
    for g in groups:
        used, local = np.unique(faces[g].reshape(-1), return_inverse=True)
        atlas.add_mesh(np.ascontiguousarray(positions[used], np.float32),
                       np.ascontiguousarray(local.reshape(-1, 3), np.uint32))
        locals_.append(used)
    atlas.generate(pack_options=pack)
    vmaps, all_faces, all_uvs = [], [], []
    offset = 0
    for k, used in enumerate(locals_):
        vmap, idx, uv = atlas[k] if hasattr(atlas, "__getitem__") else atlas.get_mesh(k)
        vmaps.append(used[np.asarray(vmap, np.int64)])
        all_faces.append(np.asarray(idx, np.int64) + offset)
        all_uvs.append(np.asarray(uv, np.float64))
        offset += len(vmap)
    source = "xatlas" if len(groups) == 1 else f"xatlas-chunked-{len(groups)}"
    _held.append(atlas)  # destroyed HOLD_ATLASES unwraps from now, its workers long idle
    while len(_held) > HOLD_ATLASES:
        _held.pop(0)
    return np.concatenate(vmaps), np.concatenate(all_faces), np.concatenate(all_uvs), source


#: Texels between a shared atlas region's border and its charts (:func:`texel_samples` with
#: ``inset``): xatlas packs into the inner ``size - 2`` texels and the ring is filled by the
#: region's own dilation, so a bilinear read anywhere on the charts takes the region's own texels
#: (a clamp at the border, as a lightmap of its own has) and the charts keep xatlas's whole-texel
#: alignment. xatlas's packing alone came within 0.26 texel of the border (50 random turns of a
#: box at 10^2), where the read takes 24 % of the neighbour's texel; charts moved by half a texel
#: instead (an 11^2 region) raised the 100-box field's image error from 0.0946 to 0.1047, the
#: whole texel kept it (0.0946; docs/decisions/200-shared-lightmap-atlas.md).
INSET_TEXELS = 1.0


def default_lightmap_size(face_count: int) -> int:
    """A power of two near ``sqrt(faces)``, in [32, 1024]: about one texel per triangle."""
    return int(np.clip(2 ** np.round(np.log2(max(np.sqrt(face_count), 1.0))), 32, 1024))


def texel_samples(mesh, size=None, inset: bool = False):
    """Samples of the covered lightmap texels.

    Parameters
    ----------
    mesh : Mesh
        The mesh as loaded (its UVs, if any, are tried first; its normals are the samples').
    size : int, optional
        Lightmap side (default :func:`default_lightmap_size`).
    inset : bool
        Keep every UV :data:`INSET_TEXELS` inside the map: the lightmap of one region of a
        shared atlas (:func:`pack_lightmaps`), whose bilinear reads must not reach the
        neighbouring region. xatlas packs into ``size - 2`` texels (its chart padding stays one
        texel) and the result is moved by one texel; a mesh's own UVs are scaled into the same
        range.

    Returns
    -------
    positions, normals : ndarray (S, 3) of the covered texels
    extras : dict ``lightmap_size (2,)``, ``texel (S, 2)``, ``uvs (V', 2)``, ``uv_vertex (V',)``
        (the original vertex of each UV vertex), ``uv_faces (F', 3)``, ``uv_source``.
    """
    size = default_lightmap_size(mesh.face_count) if size is None else int(size)
    if not 4 <= size <= 4096:
        from sgbake.errors import UsageError

        raise UsageError(f"lightmap size must be in [4, 4096], got {size}")
    if mesh.uvs is not None and uvs_suitable(mesh.uvs, mesh.faces, size):
        uv_vertex = np.arange(mesh.vertex_count)
        faces, uvs, source = np.asarray(mesh.faces, np.int64), np.asarray(mesh.uvs, np.float64), "mesh"
    else:
        uv_vertex, faces, uvs, source = xatlas_unwrap(mesh.positions, mesh.faces, size - int(2 * INSET_TEXELS) if inset else size)
    if inset:
        uvs = (INSET_TEXELS + uvs * (size - 2 * INSET_TEXELS)) / size
    owner, bary, _ = rasterize(uvs, faces, size)
    ys, xs = np.nonzero(owner >= 0)
    f = faces[owner[ys, xs]]
    w = bary[ys, xs]
    orig = uv_vertex[f]  # (S, 3) original vertex ids
    positions = np.einsum("sk,skj->sj", w, mesh.positions[orig])
    # The mesh's own normals (the renderers' shading normals; see visibility._vertex_normals_for).
    normals = np.einsum("sk,skj->sj", w, np.asarray(mesh.normals, np.float64)[orig])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    extras = {"lightmap_size": np.array([size, size]), "texel": np.stack([xs, ys], 1).astype(np.int32),
              "uvs": uvs.astype(np.float32), "uv_vertex": uv_vertex.astype(np.int64),
              "uv_faces": faces.astype(np.int64), "uv_source": np.array(source)}
    return positions, normals, extras


def expand_lightmap(ssdf, positions, normals, extras, passes: int = 64):
    """Scatter covered-texel results onto the full ``W x H`` grid and dilate into the rest.

    Returns ``(ssdf (W*H, Q), positions (W*H, 3), normals (W*H, 3), covered (W*H,))``; sample
    ``y * W + x``. Texels further than ``passes`` texels from any chart keep the value of ... the
    nearest one found within ``passes`` (else 0: nothing looks them up).
    """
    ((grid, pos, nrm, covered),) = expand_lightmaps([(ssdf, positions, normals, extras)], passes)
    return grid, pos, nrm, covered


def expand_lightmaps(parts, passes: int = 64):
    """:func:`expand_lightmap` of several lightmaps of one size at once (``parts``: a list of its
    ``(ssdf, positions, normals, extras)``), each dilated within its own grid (the rolls run
    along each lightmap's own axes, so none takes a texel of another); the same values as one
    call each, in a fraction of the interpreter's time for many small lightmaps (a 10^2 box
    lightmap was 14 ms a call, profiled at load 12). Returns a list of its results."""
    w, h = (int(v) for v in parts[0][3]["lightmap_size"])
    if any(tuple(int(v) for v in p[3]["lightmap_size"]) != (w, h) for p in parts):
        raise ValueError("expand_lightmaps takes lightmaps of one size")
    m, q = len(parts), parts[0][0].shape[1]
    grid = np.zeros((m, h, w, q), np.float32)
    pos = np.zeros((m, h, w, 3))
    nrm = np.zeros((m, h, w, 3))
    covered = np.zeros((m, h, w), bool)
    for k, (ssdf, positions, normals, extras) in enumerate(parts):
        xs, ys = extras["texel"][:, 0], extras["texel"][:, 1]
        grid[k, ys, xs] = ssdf
        pos[k, ys, xs] = positions
        nrm[k, ys, xs] = normals
        covered[k, ys, xs] = True
    filled = covered.copy()
    for _ in range(passes):
        if filled.all():
            break
        acc = np.zeros_like(grid)
        cnt = np.zeros((m, h, w))
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if not (dx or dy):
                    continue
                src = np.roll(np.roll(filled, dy, 1), dx, 2)
                # no wrap-around: blank the rolled-in border
                if dy == 1:
                    src[:, 0] = False
                if dy == -1:
                    src[:, -1] = False
                if dx == 1:
                    src[:, :, 0] = False
                if dx == -1:
                    src[:, :, -1] = False
                vals = np.roll(np.roll(grid, dy, 1), dx, 2)
                take = src & ~filled
                acc[take] += vals[take]
                cnt[take] += 1
        new = cnt > 0
        grid[new] = acc[new] / cnt[new][:, None]
        filled |= new
    return [(grid[k].reshape(h * w, q), pos[k].reshape(-1, 3), nrm[k].reshape(-1, 3), covered[k].reshape(-1))
            for k in range(m)]


def pack_lightmaps(parts, side: int):
    """One lightmap atlas from the lightmaps of several meshes, each a ``side`` x ``side`` region.

    ``parts`` is a list of :func:`expand_lightmap` results ``(ssdf, positions, normals, covered)``
    on a ``side``-square grid each, with the :func:`texel_samples` extras (``inset`` UVs) as a
    fifth item. Region ``m`` sits at column ``m % per_row``, row ``m // per_row`` (``per_row =
    ceil(sqrt(M))``), so the atlas is ``W = per_row side`` by ``H = rows side`` texels, sample
    ``y W + x`` as for one mesh. Each region is dilated on its own (by :func:`expand_lightmap`),
    so no region's texels come from another mesh; unused cells hold zeros (nothing reads them).

    Returns ``(ssdf (W H, Q), positions, normals, covered, extras)``: the extras of the whole
    atlas (``lightmap_size (2,)``, ``covered``, ``texel`` of the covered texels) and, per region,
    ``region_rects (M, 4)`` int32 ``(x0, y0, width, height)`` texels, ``region_uvs (M + 1,)`` and
    ``region_faces (M + 1,)`` offsets into ``uvs``, ``uv_vertex`` (each region's vertex ids, its
    own mesh's), ``uv_faces`` (into the region's own slice of ``uvs``) and ``uv_source (M,)``.
    The ``uvs`` are in atlas coordinates: ``((x0 + u side) / W, (y0 + v side) / H)``.
    """
    count = len(parts)
    per_row = int(np.ceil(np.sqrt(count)))
    rows = -(-count // per_row)
    width, height = per_row * side, rows * side
    q = parts[0][0].shape[1]
    grid = np.zeros((height, width, q), parts[0][0].dtype)
    pos = np.zeros((height, width, 3))
    nrm = np.zeros((height, width, 3))
    cov = np.zeros((height, width), bool)
    rects, uvs, uv_vertex, uv_faces, sources = [], [], [], [], []
    for m, (ssdf, positions, normals, covered, extras) in enumerate(parts):
        x0, y0 = (m % per_row) * side, (m // per_row) * side
        window = (slice(y0, y0 + side), slice(x0, x0 + side))
        grid[window] = ssdf.reshape(side, side, q)
        pos[window] = positions.reshape(side, side, 3)
        nrm[window] = normals.reshape(side, side, 3)
        cov[window] = covered.reshape(side, side)
        rects.append((x0, y0, side, side))
        uv = np.asarray(extras["uvs"], np.float64)
        uvs.append(np.stack([(x0 + uv[:, 0] * side) / width, (y0 + uv[:, 1] * side) / height], 1))
        uv_vertex.append(np.asarray(extras["uv_vertex"], np.int64))
        uv_faces.append(np.asarray(extras["uv_faces"], np.int64))
        sources.append(str(extras["uv_source"]))
    ys, xs = np.nonzero(cov)
    out = {"lightmap_size": np.array([width, height]), "texel": np.stack([xs, ys], 1).astype(np.int32),
           "covered": cov.reshape(-1), "uvs": np.concatenate(uvs).astype(np.float32),
           "uv_vertex": np.concatenate(uv_vertex), "uv_faces": np.concatenate(uv_faces),
           "uv_source": np.array(sources), "region_rects": np.asarray(rects, np.int32),
           "region_uvs": np.concatenate([[0], np.cumsum([len(u) for u in uvs])]).astype(np.int64),
           "region_faces": np.concatenate([[0], np.cumsum([len(f) for f in uv_faces])]).astype(np.int64)}
    return grid.reshape(-1, q), pos.reshape(-1, 3), nrm.reshape(-1, 3), cov.reshape(-1), out


def region_extras(extras, region=None) -> dict:
    """The lightmap of one mesh from a texel asset's sidecar ``extras``: ``uvs`` (in the asset's
    lightmap coordinates), ``uv_faces`` (into those ``uvs``), ``uv_vertex`` and ``uv_source``.
    An atlas shared by several meshes (:func:`pack_lightmaps`: ``region_rects`` in the sidecar)
    gives region ``region``'s slice; an asset of one mesh (written before atlases were shared,
    or alone) is returned whole, and ``region`` must then be None or negative. An
    :class:`~sgbake.errors.AssetError` names a region the file does not hold."""
    from sgbake.errors import AssetError

    shared = "region_rects" in extras
    if region is None or int(region) < 0:
        if shared:
            raise AssetError(f"the lightmap atlas is shared by {len(extras['region_rects'])} meshes; "
                             "the mesh names no region of it (sgbake:visibility:region)")
        return {k: extras[k] for k in ("uvs", "uv_faces", "uv_vertex", "uv_source") if k in extras}
    region = int(region)
    if not shared or region >= len(extras["region_rects"]):
        held = len(extras["region_rects"]) if shared else "no"
        raise AssetError(f"region {region} of a lightmap atlas that holds {held} regions")
    u0, u1 = (int(v) for v in extras["region_uvs"][region:region + 2])
    f0, f1 = (int(v) for v in extras["region_faces"][region:region + 2])
    return {"uvs": np.asarray(extras["uvs"])[u0:u1], "uv_faces": np.asarray(extras["uv_faces"])[f0:f1],
            "uv_vertex": np.asarray(extras["uv_vertex"])[u0:u1],
            "uv_source": str(np.asarray(extras["uv_source"]).reshape(-1)[region]),
            "rect": np.asarray(extras["region_rects"][region], np.int64)}
