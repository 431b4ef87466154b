"""Ground-truth Monte Carlo render of the rendering equation's direct term (Iwasaki 2013, eq. (13)).

``L(x, wo) = ∫ L_env(wi) V(x, wi) rho(x, wi, wo) max(0, n·wi) dwi``

with ``rho = kd/pi + ks·rho_s`` (Iwasaki 2013, eq. (14)-(15): the diffuse and specular terms simply
add, as in the SG method; no energy-conserving coupling). **Direct illumination only**: the
environment is the only light, surfaces do not light each other (no interreflection), exactly the
quantity the SG runtime approximates.

Estimator, per shading point and sample (two shadow rays):

* one direction from the environment map's piecewise-constant distribution over lat-long texels
  (luminance × exact texel solid angle, sampled uniformly in solid angle inside the texel, so the
  pdf is ``p_texel / Ω_texel``; Pharr, Jakob & Humphreys, *PBR* 4th ed., sec. 12.5);
* one direction from the BRDF: with probability ``P_s`` (specular luminance share) a GGX visible
  normal (Heitz 2018, "Sampling the GGX Distribution of Visible Normals", JCGT 7(4)), else a cosine
  direction (Malley's method);
* the spp samples of a point Latin-hypercube stratified in each of their 8 dimensions;
* combined with the power heuristic (Veach 1997, eq. 9.13, beta = 2), the BRDF's pdf being the
  one-sample mixture ``(1 - P_s) cos/pi + P_s pdf_vndf``;
* per distant light (``Environment.suns``, a UsdLux DistantLight), one more direction uniform in
  its cone (a third shadow ray): the map holds the dome only and no other strategy sees the sun,
  so the sum is unbiased for both (:func:`sun_samples`). The sun is an independent light here,
  not the disk the bake splats into the map.

Visibility rays go through Embree (embreex), split over two threads (one Embree call is
single-threaded and releases the GIL). Random numbers come from ``numpy.random.PCG64(seed)`` in a
fixed order: a render is bit-for-bit repeatable for the same seed and sample count.

The specular BRDF (``ggx_brdf`` below): GGX / Trowbridge-Reitz NDF (Walter et al. 2007, eq. 33) with
``alpha = roughness^2``, Smith masking-shadowing either height-correlated (Heitz 2014,
"Understanding the masking-shadowing function", eq. 99) or separable (Heitz 2014, eq. 98; what
Mitsuba's ``roughconductor`` uses), and Schlick's Fresnel (Schlick 1994, eq. 15) or none.

Direction conventions: world frame +Y up; the environment is a lat-long map in the
``sgbake.sphere`` convention, oriented by ``env_to_world`` (``w_world = R @ w_map``).
"""

from __future__ import annotations

import concurrent.futures
import math
from dataclasses import dataclass, field

import numba
import numpy as np

from sgbake._jit import duff_basis
from sgbake.errors import InputError, UsageError, check_range

LUMA = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 luminance weights (ITU-R BT.709-6, item 3.3)

MASKING = ("correlated", "separable")

#: Roughness clamp, the same as ``sgbake.brdf.models.ROUGHNESS_MIN`` (its docstring gives the reason).
ROUGHNESS_MIN = 0.05


# --------------------------------------------------------------------------------------------
# scene description (pure arrays)
# --------------------------------------------------------------------------------------------

@dataclass
class Materials:
    """Per-material BRDF parameters (``M`` materials).

    Attributes
    ----------
    kd : ndarray of shape (M, 3)
        Diffuse albedo (the Lambert term is ``kd / pi``).
    f0 : ndarray of shape (M, 3)
        Specular colour: Fresnel reflectance at normal incidence (Schlick) or, with
        ``fresnel=False``, a constant factor.
    roughness : ndarray of shape (M,)
        Perceptual roughness in [0, 1]; the GGX ``alpha = roughness^2``.
    surfaces : list of dict or None
        The UsdPreviewSurface inputs each material came from, kept when one of them has textures
        (:meth:`at_points` looks the textures up at the hit points); None otherwise.
    """

    kd: np.ndarray
    f0: np.ndarray
    roughness: np.ndarray
    surfaces: list | None = None

    def __post_init__(self):
        self.kd = np.atleast_2d(np.asarray(self.kd, np.float64))
        self.f0 = np.atleast_2d(np.asarray(self.f0, np.float64))
        self.roughness = np.atleast_1d(np.asarray(self.roughness, np.float64))
        m = len(self.roughness)
        if self.kd.shape != (m, 3) or self.f0.shape != (m, 3):
            raise UsageError(f"materials: kd and f0 must be ({m}, 3), got {self.kd.shape}, {self.f0.shape}")
        if np.any(~np.isfinite(self.kd)) or np.any(~np.isfinite(self.f0)):
            raise UsageError("materials: kd and f0 must be finite")
        if np.any((self.roughness < 0) | (self.roughness > 1)):
            raise UsageError(f"materials: roughness must be in [0, 1], got {self.roughness.tolist()}")

    @staticmethod
    def single(kd=(0.0, 0.0, 0.0), f0=(0.0, 0.0, 0.0), roughness=0.5) -> "Materials":
        return Materials(np.asarray(kd, np.float64)[None] * np.ones((1, 3)),
                         np.asarray(f0, np.float64)[None] * np.ones((1, 3)), [roughness])

    @staticmethod
    def from_preview_surfaces(surfaces) -> "Materials":
        """One material per dict of UsdPreviewSurface inputs, by the one rule
        :func:`sgbake.render.shade.preview_surface_terms` (the GL preview's, shade.glsl's
        ``sgMaterialFromPreviewSurface``)."""
        from sgbake.render.shade import preview_surface_terms

        surfaces = list(surfaces)
        terms = [preview_surface_terms(s) for s in surfaces]
        textured = any(s.get("textures") or s.get("opacityThreshold", 0.0) > 0.0 for s in surfaces)
        return Materials([t[0] for t in terms], [t[1] for t in terms], [t[2] for t in terms],
                         surfaces if textured else None)

    def cut_out(self, material, st) -> np.ndarray:
        """``(N,)`` bool: the points a cut-out removes (UsdPreviewSurface ``opacityThreshold > 0``
        and ``opacity`` below it, the opacity texture looked up as :meth:`at_points` does)."""
        from sgbake.render.textures import point_inputs

        material = np.asarray(material, np.int64)
        out = np.zeros(len(material), bool)
        for m, surface in enumerate(self.surfaces or ()):
            threshold = float(surface.get("opacityThreshold", 0.0))
            sel = np.flatnonzero(material == m)
            if threshold > 0.0 and sel.size:
                opacity = point_inputs(surface, np.zeros((sel.size, 2)) if st is None else st[sel]).get("opacity", 1.0)
                out[sel] = np.broadcast_to(np.asarray(opacity, np.float64), (sel.size,)) < threshold
        return out

    def mapped_normals(self, hits) -> np.ndarray:
        """The hits' shading normals, through the normal map of each material that has one
        (:func:`sgbake.render.textures.perturbed_normals`, the tangent frame interpolated as the
        preview's varyings are); kept in the geometric normal's hemisphere."""
        from sgbake.render.textures import perturbed_normals, point_inputs

        out = np.array(hits.shading_normals, np.float64)
        for m, surface in enumerate(self.surfaces or ()):
            sel = np.flatnonzero(hits.material == m)
            if sel.size and "normal" in (surface.get("textures") or {}):
                tn = point_inputs(surface, hits.st[sel])["normal"]
                out[sel] = perturbed_normals(out[sel], hits.tangents[sel], tn)
        below = np.sum(out * hits.geometric_normals, axis=1) < 0.0
        out[below] = hits.shading_normals[below]
        return out

    def at_points(self, material, st) -> "Materials":
        """One material per point: point ``i`` has material ``material[i]`` with its textures
        looked up at ``st[i]`` (:func:`sgbake.render.textures.point_inputs`: bilinear, level 0,
        the preview's wrap) through the one rule
        (:func:`sgbake.render.shade.preview_surface_point_terms`)."""
        from sgbake.render.shade import preview_surface_point_terms
        from sgbake.render.textures import point_inputs

        material = np.asarray(material, np.int64)
        n = len(material)
        kd, f0, rough = self.kd[material].copy(), self.f0[material].copy(), self.roughness[material].copy()
        st = np.zeros((n, 2)) if st is None else np.asarray(st, np.float64)
        for m, surface in enumerate(self.surfaces or ()):
            sel = np.flatnonzero(material == m)
            if sel.size and surface.get("textures"):
                kd[sel], f0[sel], rough[sel] = preview_surface_point_terms(point_inputs(surface, st[sel]), sel.size)
        return Materials(kd, f0, rough)


@dataclass
class TriangleScene:
    """Triangle meshes merged into one array set, world space.

    Attributes
    ----------
    vertices : ndarray of shape (V, 3)
    normals : ndarray of shape (V, 3)
        Per-vertex shading normals (interpolated barycentrically, then normalized).
    faces : ndarray of shape (F, 3), int
    face_material : ndarray of shape (F,), int
        Index into ``materials``.
    materials : Materials
    uvs : ndarray of shape (V, 2) or None
        Per-vertex texture coordinates (``st``; zeros for a mesh without them), for textured
        materials.
    tangents : ndarray of shape (V, 4) or None
        Per-vertex tangent frames (:func:`sgbake.render.textures.vertex_tangents`) when a material
        has a normal map.
    """

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    face_material: np.ndarray
    materials: Materials
    uvs: np.ndarray | None = None
    tangents: np.ndarray | None = None
    _embree: object = field(default=None, repr=False)

    def __post_init__(self):
        self.vertices = np.asarray(self.vertices, np.float64)
        self.normals = np.asarray(self.normals, np.float64)
        self.faces = np.asarray(self.faces, np.int64)
        self.face_material = np.asarray(self.face_material, np.int64)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or self.normals.shape != self.vertices.shape:
            raise UsageError("scene: vertices and normals must both be (V, 3)")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise UsageError("scene: faces must be (F, 3) with F > 0")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise UsageError("scene: a face index is out of range")
        if self.face_material.shape != (len(self.faces),):
            raise UsageError("scene: face_material must have one entry per face")
        if self.face_material.min() < 0 or self.face_material.max() >= len(self.materials.roughness):
            raise UsageError("scene: a face material index is out of range")

    @staticmethod
    def from_meshes(meshes, materials: Materials) -> "TriangleScene":
        """Merge ``[(vertices, normals, faces, material, [uvs]), ...]``: ``material`` an index, or
        one per face (GeomSubsets); ``uvs (V, 2)`` optional (kept when a material has textures)."""
        vs, ns, fs, ms, us, base = [], [], [], [], [], 0
        for vertices, normals, faces, mat, *rest in meshes:
            vs.append(np.asarray(vertices, np.float64))
            ns.append(np.asarray(normals, np.float64))
            fs.append(np.asarray(faces, np.int64) + base)
            ms.append(np.broadcast_to(np.asarray(mat, np.int64), (len(faces),)))
            uv = rest[0] if rest else None
            us.append(np.zeros((len(vs[-1]), 2)) if uv is None else np.asarray(uv, np.float64).reshape(-1, 2))
            base += len(vertices)
        uvs = np.concatenate(us) if materials.surfaces is not None else None
        tangents = None
        if uvs is not None and any("normal" in (s.get("textures") or {}) for s in materials.surfaces):
            from sgbake.render.textures import vertex_tangents

            tangents = np.concatenate([vertex_tangents(v, n, u, f - b) for v, n, u, f, b in
                                       zip(vs, ns, us, fs, np.cumsum([0] + [len(v) for v in vs])[:-1])])
        return TriangleScene(np.concatenate(vs), np.concatenate(ns), np.concatenate(fs),
                             np.concatenate(ms), materials, uvs, tangents)

    @property
    def extent(self) -> float:
        return float(np.linalg.norm(self.vertices.max(0) - self.vertices.min(0)))

    def embree(self):
        """The Embree scene (built once)."""
        if self._embree is None:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            scene = rtcore_scene.EmbreeScene()
            TriangleMesh(scene, self.vertices.astype(np.float32), self.faces.astype(np.int32))
            self._embree = scene
        return self._embree


# --------------------------------------------------------------------------------------------
# Embree, threaded
# --------------------------------------------------------------------------------------------

_THREADS = 2


def _split_run(scene, origins, directions, query, dists=None, output=False):
    """Run an Embree query over ``_THREADS`` contiguous chunks in parallel."""
    n = len(origins)
    o = np.ascontiguousarray(origins, np.float32)
    d = np.ascontiguousarray(directions, np.float32)
    dist = None if dists is None else np.ascontiguousarray(dists, np.float32)
    bounds = np.linspace(0, n, _THREADS + 1).astype(int)

    def job(k):
        a, b = bounds[k], bounds[k + 1]
        if b <= a:
            return None
        kwargs = {"query": query}
        if dist is not None:
            kwargs["dists"] = dist[a:b]
        if output:
            kwargs["output"] = 1
        return scene.run(o[a:b], d[a:b], **kwargs)

    if n < 4096:
        parts = [job(k) for k in range(_THREADS)]
    else:
        with concurrent.futures.ThreadPoolExecutor(_THREADS) as pool:
            parts = list(pool.map(job, range(_THREADS)))
    parts = [p for p in parts if p is not None]
    if output:
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return np.concatenate(parts)


def occluded(scene: TriangleScene, origins, directions) -> np.ndarray:
    """Boolean ``(N,)``: does the ray ``origin + t·direction``, ``t > 0``, hit any triangle?"""
    if len(origins) == 0:
        return np.zeros(0, bool)
    # embreex's OCCLUDED query returns -1 for a free ray and a non-negative id when blocked.
    return _split_run(scene.embree(), origins, directions, "OCCLUDED") != -1


@dataclass
class Hits:
    """Primary hits of ``N`` rays: ``mask`` (N,) bool and, for hits, float64 geometry."""

    mask: np.ndarray
    points: np.ndarray
    geometric_normals: np.ndarray
    shading_normals: np.ndarray
    material: np.ndarray
    wo: np.ndarray
    st: np.ndarray | None = None
    tangents: np.ndarray | None = None
    prim: np.ndarray | None = None


def intersect(scene: TriangleScene, origins, directions) -> Hits:
    """First hits of rays ``(N, 3)``; normals face the viewer (surfaces are two-sided)."""
    origins = np.asarray(origins, np.float64)
    directions = np.asarray(directions, np.float64)
    res = _split_run(scene.embree(), origins, directions, "INTERSECT", output=True)
    prim = res["primID"].astype(np.int64)
    mask = prim >= 0
    prim = prim[mask]
    u = res["u"][mask].astype(np.float64)[:, None]
    v = res["v"][mask].astype(np.float64)[:, None]
    tri = scene.faces[prim]
    p0, p1, p2 = (scene.vertices[tri[:, k]] for k in range(3))
    # Recompute the point from the barycentrics in float64 (Embree's t is float32).
    points = (1.0 - u - v) * p0 + u * p1 + v * p2
    ng = np.cross(p1 - p0, p2 - p0)
    ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
    n0, n1, n2 = (scene.normals[tri[:, k]] for k in range(3))
    ns = (1.0 - u - v) * n0 + u * n1 + v * n2
    ns /= np.maximum(np.linalg.norm(ns, axis=1, keepdims=True), 1e-300)
    wo = -directions[mask]
    flip = np.sum(ng * wo, axis=1) < 0.0
    ng[flip] *= -1.0
    # Keep the shading normal in the geometric normal's hemisphere (two-sided shading).
    ns[np.sum(ns * ng, axis=1) < 0.0] *= -1.0
    st = tangents = None
    if scene.uvs is not None:
        st = sum(w * scene.uvs[tri[:, k]] for k, w in enumerate((1.0 - u - v, u, v)))
    if scene.tangents is not None:
        tangents = sum(w * scene.tangents[tri[:, k]] for k, w in enumerate((1.0 - u - v, u, v)))
    return Hits(mask, points, ng, ns, scene.face_material[prim], wo, st, tangents, prim)


def st_footprint(scene: TriangleScene, hits: Hits, camera, width: int, height: int) -> np.ndarray:
    """``(N, 2, 2)``: the texture-coordinate footprint of each hit's pixel, column ``a`` the st
    step across the pixel along image axis ``a`` (x right, y down), so the pixel covers
    ``st + (a - 1/2) F[:, :, 0] + (b - 1/2) F[:, :, 1]`` for ``a, b`` in [0, 1).

    Ray differentials (Igehy 1999, "Tracing ray differentials", sec. 3) to first order over the
    hit triangle's plane: the rays through the pixel's edge midpoints meet that plane, st is
    affine on it, the difference of the two st is the step. On the hit triangle this is the same
    quantity as GL's ``dFdx(st)`` / ``dFdy(st)`` (perspective-correct interpolation); a ray nearly
    parallel to the plane (``|d.n| < 1e-6``) or meeting it behind the eye gets a zero footprint
    (the pixel centre's st, as before), and steps are capped at 1e3 st units (a pixel over a
    thousand repeats of a texture)."""
    n = int(np.count_nonzero(hits.mask))
    out = np.zeros((n, 2, 2))
    if n == 0 or scene.uvs is None or hits.prim is None:
        return out
    tri = scene.faces[hits.prim]
    p0, p1, p2 = (scene.vertices[tri[:, k]] for k in range(3))
    t0, t1, t2 = (scene.uvs[tri[:, k]] for k in range(3))
    e1, e2 = p1 - p0, p2 - p0
    ng = np.cross(e1, e2)
    # barycentric solve on the plane: [e1 e2] (u, v) = q - p0 through the 2x2 Gram system
    g11, g12, g22 = np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e1, e2), np.einsum("ij,ij->i", e2, e2)
    det = g11 * g22 - g12 * g12
    ok = det > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tan_half = np.tan(0.5 * camera.fov_y)
    steps = (camera.to_world[:, 0] * (2.0 * tan_half * (width / height) / width),
             camera.to_world[:, 1] * (-2.0 * tan_half / height))
    pix = np.flatnonzero(hits.mask)
    px, py = (pix % width + 0.5) / width * 2.0 - 1.0, 1.0 - (pix // width + 0.5) / height * 2.0
    centre = (np.outer(px * tan_half * (width / height), camera.to_world[:, 0])
              + np.outer(py * tan_half, camera.to_world[:, 1]) - camera.to_world[:, 2])

    def st_at(direction):
        denom = np.einsum("ij,ij->i", direction, ng)
        t = np.einsum("ij,ij->i", p0 - camera.eye, ng) / np.where(np.abs(denom) > 1e-300, denom, 1.0)
        q = camera.eye + t[:, None] * direction - p0
        a, b = np.einsum("ij,ij->i", q, e1), np.einsum("ij,ij->i", q, e2)
        u, v = (g22 * a - g12 * b) * inv, (g11 * b - g12 * a) * inv
        st = (1.0 - u - v)[:, None] * t0 + u[:, None] * t1 + v[:, None] * t2
        cos = np.abs(denom) / np.maximum(np.linalg.norm(direction, axis=1) * np.linalg.norm(ng, axis=1), 1e-300)
        return st, (t > 0.0) & (cos > 1e-6) & ok

    for axis, step in enumerate(steps):
        hi, ok_hi = st_at(centre + 0.5 * step)
        lo, ok_lo = st_at(centre - 0.5 * step)
        d = np.clip(hi - lo, -1e3, 1e3)
        out[:, :, axis] = np.where((ok_hi & ok_lo)[:, None] & np.all(np.isfinite(d), axis=1)[:, None], d, 0.0)
    return out


# --------------------------------------------------------------------------------------------
# environment distribution
# --------------------------------------------------------------------------------------------

@dataclass
class Environment:
    """A lat-long environment (``sgbake.sphere`` convention) with its sampling distribution.

    Attributes
    ----------
    radiance : ndarray of shape (H, W, 3), float64
    to_world : ndarray of shape (3, 3)
        ``w_world = to_world @ w_map`` (the DomeLight's rotation).
    row_cdf : ndarray of shape (H + 1,)
    col_cdf : ndarray of shape (H, W + 1)
    texel_pdf : ndarray of shape (H, W)
        Probability per unit solid angle of a direction inside each texel.
    suns : tuple
        Distant lights sampled on their own (:func:`sun_samples`), besides the map: per sun
        ``(direction (3,), half angle (radians), energy (3,))`` with the energy ``∫ L dw`` of a
        uniform cone of that half angle (0: a delta light of that irradiance).
    """

    radiance: np.ndarray
    to_world: np.ndarray
    row_cdf: np.ndarray
    col_cdf: np.ndarray
    texel_pdf: np.ndarray
    cos_edges: np.ndarray
    suns: tuple = ()

    @staticmethod
    def from_latlong(pixels, to_world=None, suns=()) -> "Environment":
        """Build the sampling tables of a lat-long map ``(H, W, 3)``.

        Texel weights are luminance × exact solid angle; a texel with zero luminance still gets a
        tiny weight (1e-6 of the mean) where the map is not all black, so that every direction
        keeps a positive pdf and MIS stays unbiased for coloured texels of zero luminance.
        """
        from sgbake.sphere import latlong_solid_angles

        rad = np.asarray(pixels, np.float64)
        if rad.ndim != 3 or rad.shape[2] < 3:
            raise InputError(f"environment must be (H, W, 3), got {rad.shape}")
        rad = rad[..., :3]
        if not np.all(np.isfinite(rad)) or np.any(rad < 0):
            raise InputError("environment has negative or non-finite radiance")
        h, w, _ = rad.shape
        omega = latlong_solid_angles(w, h) * np.ones((1, w))
        lum = np.maximum(rad @ LUMA, np.max(rad, axis=2) * 1e-3)
        weight = lum * omega
        total = weight.sum()
        if total <= 0:
            weight = omega.copy()
        else:
            weight = weight + 1e-6 * total / weight.size
        weight /= weight.sum()
        row = weight.sum(axis=1)
        row_cdf = np.concatenate([[0.0], np.cumsum(row)])
        row_cdf /= row_cdf[-1]
        safe = np.where(row > 0, row, 1.0)
        col_cdf = np.concatenate([np.zeros((h, 1)), np.cumsum(weight / safe[:, None], axis=1)], axis=1)
        col_cdf /= col_cdf[:, -1:]
        texel_pdf = weight / omega
        theta = np.pi * np.arange(h + 1) / h
        r = np.eye(3) if to_world is None else np.asarray(to_world, np.float64)
        return Environment(rad, r, row_cdf, col_cdf, texel_pdf, np.cos(theta), _check_suns(suns))

    @staticmethod
    def uniform(value, height: int = 16, width: int = 32) -> "Environment":
        return Environment.from_latlong(np.ones((height, width, 3)) * np.asarray(value, np.float64))


# --------------------------------------------------------------------------------------------
# numba kernels
# --------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _dir_to_texel(d0, d1, d2, h, w):
    # sgbake.sphere.direction_to_latlong: u = 0.5 - atan2(x, z)/(2 pi), v = atan2(|xz|, y)/pi.
    u = 0.5 - math.atan2(d0, d2) / (2.0 * math.pi)
    u = u - math.floor(u)
    v = math.atan2(math.sqrt(d0 * d0 + d2 * d2), d1) / math.pi
    i = min(int(v * h), h - 1)
    j = min(int(u * w), w - 1)
    return i, j


@numba.njit(cache=True)
def _smith_lambda(cos_t, a2):
    # Heitz 2014, eq. 72 for GGX: Lambda = (-1 + sqrt(1 + alpha^2 tan^2)) / 2.
    c2 = cos_t * cos_t
    t2 = max(1.0 - c2, 0.0) / max(c2, 1e-300)
    return 0.5 * (-1.0 + math.sqrt(1.0 + a2 * t2))


@numba.njit(cache=True)
def _ggx_terms(nl, nv, nh, vh, alpha, separable):
    """D * G / (4 nl nv) (without Fresnel) and the VNDF pdf of the reflected direction."""
    a2 = max(alpha * alpha, 1e-12)
    # Walter et al. 2007, eq. 33.
    dd = nh * nh * (a2 - 1.0) + 1.0
    D = a2 / (math.pi * dd * dd)
    lv = _smith_lambda(nv, a2)
    ll = _smith_lambda(nl, a2)
    if separable:
        G = 1.0 / ((1.0 + lv) * (1.0 + ll))  # Heitz 2014, eq. 98
    else:
        G = 1.0 / (1.0 + lv + ll)  # Heitz 2014, eq. 99
    g1v = 1.0 / (1.0 + lv)
    # Heitz 2018, eq. 3 with the reflection Jacobian 1/(4 v.h): pdf(l) = G1(v) D / (4 n.v).
    pdf = g1v * D / (4.0 * nv)
    return D * G / (4.0 * nl * nv), pdf


@numba.njit(cache=True)
def _sample_kernel(ns, ng, wo, mat, kd, f0, rough, fresnel, separable,
                   rad, to_world, row_cdf, col_cdf, texel_pdf, cos_edges, uni, power,
                   out_dirs, out_contrib):
    """Two MIS-weighted samples per point (environment, BRDF): directions and contributions.

    ``out_dirs`` (N, 2, 3) gets the directions (zero where the sample is dead), ``out_contrib``
    (N, 2, 3) the estimator values without visibility.
    """
    n = ns.shape[0]
    h, w = rad.shape[0], rad.shape[1]
    for p in range(n):
        m = mat[p]
        n0, n1, n2 = ns[p, 0], ns[p, 1], ns[p, 2]
        v0, v1, v2 = wo[p, 0], wo[p, 1], wo[p, 2]
        nv = max(n0 * v0 + n1 * v1 + n2 * v2, 1e-6)
        alpha = max(rough[m], ROUGHNESS_MIN) ** 2
        lum_d = 0.2126 * kd[m, 0] + 0.7152 * kd[m, 1] + 0.0722 * kd[m, 2]
        lum_s = 0.2126 * f0[m, 0] + 0.7152 * f0[m, 1] + 0.0722 * f0[m, 2]
        if fresnel:
            lum_s = max(lum_s, 0.05 * (lum_s > 0.0))  # grazing Fresnel brightens any specular
        total = lum_d + lum_s
        ps = lum_s / total if total > 0.0 else 0.0
        t, b = duff_basis(n0, n1, n2)
        for k in range(2):
            for c in range(3):
                out_dirs[p, k, c] = 0.0
                out_contrib[p, k, c] = 0.0
        if total <= 0.0:
            continue
        for k in range(2):
            u1, u2, u3 = uni[p, k, 0], uni[p, k, 1], uni[p, k, 2]
            if k == 0:
                # --- environment sample: row, column, then uniform solid angle inside the texel
                i = np.searchsorted(row_cdf, u1, side="right") - 1
                i = min(max(i, 0), h - 1)
                j = np.searchsorted(col_cdf[i], u2, side="right") - 1
                j = min(max(j, 0), w - 1)
                ct = cos_edges[i] + u3 * (cos_edges[i + 1] - cos_edges[i])
                st = math.sqrt(max(1.0 - ct * ct, 0.0))
                uu = (j + uni[p, k, 3]) / w
                a = 2.0 * math.pi * (0.5 - uu)
                l0m, l1m, l2m = st * math.sin(a), ct, st * math.cos(a)
                l0 = to_world[0, 0] * l0m + to_world[0, 1] * l1m + to_world[0, 2] * l2m
                l1 = to_world[1, 0] * l0m + to_world[1, 1] * l1m + to_world[1, 2] * l2m
                l2 = to_world[2, 0] * l0m + to_world[2, 1] * l1m + to_world[2, 2] * l2m
            else:
                # --- BRDF sample
                if u3 < ps:
                    # Heitz 2018, listing 1, in the shading frame (t, b, n).
                    lv0 = t[0] * v0 + t[1] * v1 + t[2] * v2
                    lv1 = b[0] * v0 + b[1] * v1 + b[2] * v2
                    lv2 = nv
                    hx, hy, hz = alpha * lv0, alpha * lv1, lv2
                    hl = math.sqrt(hx * hx + hy * hy + hz * hz)
                    hx, hy, hz = hx / hl, hy / hl, hz / hl
                    lensq = hx * hx + hy * hy
                    if lensq > 0.0:
                        il = 1.0 / math.sqrt(lensq)
                        T1x, T1y, T1z = -hy * il, hx * il, 0.0
                    else:
                        T1x, T1y, T1z = 1.0, 0.0, 0.0
                    T2x = hy * T1z - hz * T1y
                    T2y = hz * T1x - hx * T1z
                    T2z = hx * T1y - hy * T1x
                    r = math.sqrt(u1)
                    phi = 2.0 * math.pi * u2
                    s1 = r * math.cos(phi)
                    s2 = r * math.sin(phi)
                    sw = 0.5 * (1.0 + hz)
                    s2 = (1.0 - sw) * math.sqrt(max(1.0 - s1 * s1, 0.0)) + sw * s2
                    s3 = math.sqrt(max(0.0, 1.0 - s1 * s1 - s2 * s2))
                    nx = s1 * T1x + s2 * T2x + s3 * hx
                    ny = s1 * T1y + s2 * T2y + s3 * hy
                    nz = s1 * T1z + s2 * T2z + s3 * hz
                    mx, my, mz = alpha * nx, alpha * ny, max(nz, 0.0)
                    ml = math.sqrt(mx * mx + my * my + mz * mz)
                    if ml <= 0.0:
                        continue
                    mx, my, mz = mx / ml, my / ml, mz / ml
                    m0 = t[0] * mx + b[0] * my + n0 * mz
                    m1 = t[1] * mx + b[1] * my + n1 * mz
                    m2 = t[2] * mx + b[2] * my + n2 * mz
                    vm = v0 * m0 + v1 * m1 + v2 * m2
                    l0, l1, l2 = 2.0 * vm * m0 - v0, 2.0 * vm * m1 - v1, 2.0 * vm * m2 - v2
                else:
                    # Malley's method: a uniform disk point lifted to the hemisphere.
                    r = math.sqrt(u1)
                    phi = 2.0 * math.pi * u2
                    x, y = r * math.cos(phi), r * math.sin(phi)
                    z = math.sqrt(max(1.0 - u1, 0.0))
                    l0 = t[0] * x + b[0] * y + n0 * z
                    l1 = t[1] * x + b[1] * y + n1 * z
                    l2 = t[2] * x + b[2] * y + n2 * z
            nl = n0 * l0 + n1 * l1 + n2 * l2
            gl = ng[p, 0] * l0 + ng[p, 1] * l1 + ng[p, 2] * l2
            # Below the shading or the geometric horizon: no contribution (the visibility
            # convention of docs/conventions.md counts dot(n, w) <= 0 as occluded).
            if nl <= 0.0 or gl <= 0.0:
                continue
            # pdfs of both strategies for this direction
            lm0 = to_world[0, 0] * l0 + to_world[1, 0] * l1 + to_world[2, 0] * l2
            lm1 = to_world[0, 1] * l0 + to_world[1, 1] * l1 + to_world[2, 1] * l2
            lm2 = to_world[0, 2] * l0 + to_world[1, 2] * l1 + to_world[2, 2] * l2
            ti, tj = _dir_to_texel(lm0, lm1, lm2, h, w)
            pdf_env = texel_pdf[ti, tj]
            hx, hy, hz = l0 + v0, l1 + v1, l2 + v2
            hl = math.sqrt(hx * hx + hy * hy + hz * hz)
            spec = 0.0
            pdf_spec = 0.0
            vh = 1.0
            if hl > 0.0 and ps > 0.0:
                hx, hy, hz = hx / hl, hy / hl, hz / hl
                nh = max(n0 * hx + n1 * hy + n2 * hz, 0.0)
                vh = max(v0 * hx + v1 * hy + v2 * hz, 0.0)
                spec, pdf_spec = _ggx_terms(nl, nv, nh, vh, alpha, separable)
            pdf_brdf = (1.0 - ps) * nl / math.pi + ps * pdf_spec
            pdf_k = pdf_env if k == 0 else pdf_brdf
            pdf_o = pdf_brdf if k == 0 else pdf_env
            if pdf_k <= 0.0:
                continue
            if power:
                weight = pdf_k * pdf_k / (pdf_k * pdf_k + pdf_o * pdf_o)
            else:
                weight = pdf_k / (pdf_k + pdf_o)
            fw = 1.0 - vh
            fw5 = fw * fw * fw * fw * fw
            out_dirs[p, k, 0] = l0
            out_dirs[p, k, 1] = l1
            out_dirs[p, k, 2] = l2
            for c in range(3):
                if fresnel:
                    F = f0[m, c] + (1.0 - f0[m, c]) * fw5  # Schlick 1994, eq. 15
                else:
                    F = f0[m, c]
                f = kd[m, c] / math.pi + F * spec
                out_contrib[p, k, c] = rad[ti, tj, c] * f * nl * weight / pdf_k


@numba.njit(cache=True)
def _ggx_eval(wi, wo, n, alpha, f0, fresnel, separable, out):
    for p in range(wi.shape[0]):
        nl = wi[p, 0] * n[p, 0] + wi[p, 1] * n[p, 1] + wi[p, 2] * n[p, 2]
        nv = wo[p, 0] * n[p, 0] + wo[p, 1] * n[p, 1] + wo[p, 2] * n[p, 2]
        if nl <= 0.0 or nv <= 0.0:
            for c in range(3):
                out[p, c] = 0.0
            continue
        hx, hy, hz = wi[p, 0] + wo[p, 0], wi[p, 1] + wo[p, 1], wi[p, 2] + wo[p, 2]
        hl = math.sqrt(hx * hx + hy * hy + hz * hz)
        hx, hy, hz = hx / hl, hy / hl, hz / hl
        nh = hx * n[p, 0] + hy * n[p, 1] + hz * n[p, 2]
        vh = hx * wo[p, 0] + hy * wo[p, 1] + hz * wo[p, 2]
        spec, _ = _ggx_terms(nl, nv, nh, vh, alpha[p], separable)
        fw = 1.0 - max(vh, 0.0)
        for c in range(3):
            F = f0[p, c] + (1.0 - f0[p, c]) * fw ** 5 if fresnel else f0[p, c]
            out[p, c] = F * spec


def ggx_brdf(wi, wo, normal, roughness, f0, *, fresnel: bool = True, masking: str = "correlated"):
    """The GGX specular BRDF ``F D G / (4 n·l n·v)`` (no cosine), float64 ``(N, 3)``.

    Zero where either direction is below the surface. ``alpha = max(roughness, 0.05)^2``, the
    clamp of ``sgbake.brdf.models.ROUGHNESS_MIN`` (a delta lobe cannot be sampled finitely). This is the BRDF the reference integrates.
    """
    wi, wo, normal = (np.ascontiguousarray(np.broadcast_to(np.asarray(x, np.float64), np.broadcast_shapes(
        np.shape(wi), np.shape(wo), np.shape(normal)))).reshape(-1, 3) for x in (wi, wo, normal))
    n = len(wi)
    alpha = np.maximum(np.broadcast_to(np.asarray(roughness, np.float64), (n,)), ROUGHNESS_MIN) ** 2
    f0 = np.ascontiguousarray(np.broadcast_to(np.asarray(f0, np.float64) * np.ones(3), (n, 3)))
    out = np.empty((n, 3))
    _ggx_eval(wi, wo, normal, np.ascontiguousarray(alpha), f0, bool(fresnel), masking == "separable", out)
    return out


# --------------------------------------------------------------------------------------------
# the estimator
# --------------------------------------------------------------------------------------------

#: The most cut-out surfaces a camera ray passes through before the pixel is left empty.
CUTOUT_LAYERS = 16


def intersect_opaque(scene: TriangleScene, origins, directions) -> Hits:
    """:func:`intersect`, passing through cut-outs (:meth:`Materials.cut_out`): a ray whose hit is
    cut out goes on from just past it, up to :data:`CUTOUT_LAYERS` times, as the preview's
    ``discard`` lets the surface behind show. Shadow rays do not pass through cut-outs (the
    SSDF bake treats every surface as opaque, and the reference checks the preview)."""
    directions = np.asarray(directions, np.float64)
    hits = intersect(scene, origins, directions)
    if scene.materials.surfaces is None:
        return hits
    eps = 1e-4 * max(scene.extent, 1e-6)
    for _ in range(CUTOUT_LAYERS):
        cut = scene.materials.cut_out(hits.material, hits.st)
        if not cut.any():
            break
        rows = np.flatnonzero(hits.mask)
        again = rows[cut]
        more = intersect(scene, hits.points[cut] + eps * directions[again], directions[again])
        mask = hits.mask.copy()
        mask[again] = False
        mask[again[more.mask]] = True
        order = np.argsort(np.concatenate([rows[~cut], again[more.mask]]), kind="stable")

        def merged(a, b):
            return None if a is None else np.concatenate([a[~cut], b])[order]
        hits = Hits(mask, *(merged(getattr(hits, f), getattr(more, f))
                            for f in ("points", "geometric_normals", "shading_normals", "material", "wo", "st",
                                      "tangents", "prim")))
    return hits


def _check_options(spp, masking, heuristic="power"):
    check_range("spp", spp, 1, 1 << 20, integer=True)
    if masking not in MASKING:
        raise UsageError(f"masking must be one of {', '.join(MASKING)}, got {masking!r}")
    if heuristic not in ("power", "balance"):
        raise UsageError(f"heuristic must be power or balance, got {heuristic!r}")


def _footprint_materials(materials, surface_ids, st, foot, offset):
    """Each point's material at its own place ``st + foot @ offset`` of its pixel's st
    parallelogram (``offset`` in [-0.5, 0.5)^2): ``(materials per point, their indices)``."""
    at = materials.at_points(surface_ids, st + np.einsum("ijk,ik->ij", foot, offset))
    return at, np.arange(len(surface_ids), dtype=np.int64)


def _add_suns(scene, env, strata, frame, material, mats, out, fresnel, masking):
    """One cone sample of each sun (``strata``: the Latin-hypercube strata, the generator and
    ``spp``) at points ``frame = (ns, ng, wo, origins)``, added to ``out`` where unshadowed."""
    perm, rng, spp = strata
    ns, ng, wo, origins = frame
    for sun in env.suns:
        cone = (perm + rng.random((len(ns), 2))) / spp
        sd, sc = sun_samples(sun, ns, ng, wo, material, mats, cone, fresnel=fresnel, masking=masking)
        _add_unoccluded(scene, origins, sd[:, None], sc[:, None], out)


def _add_unoccluded(scene, origins, dirs, contrib, out):
    """Add to ``out (N, 3)`` each sample's contribution ``contrib (N, S, 3)`` whose shadow ray
    from ``origins (N, 3)`` along ``dirs (N, S, 3)`` reaches the environment (zero contributions
    cast no ray)."""
    idx_p, idx_k = np.nonzero(np.any(contrib != 0.0, axis=2))
    if len(idx_p):
        keep = ~occluded(scene, origins[idx_p], dirs[idx_p, idx_k])
        np.add.at(out, idx_p[keep], contrib[idx_p[keep], idx_k[keep]])


def shade_points(scene: TriangleScene, env: Environment, points, geometric_normals, shading_normals,
                 wo, material, *, spp: int = 64, seed: int = 0, fresnel: bool = True,
                 masking: str = "correlated", heuristic: str = "power", progress=None, st=None,
                 st_footprint=None):
    """Outgoing radiance (Iwasaki 2013, eq. (13), direct only) at ``N`` shading points.

    Parameters
    ----------
    scene : TriangleScene
        Occluders and materials (``material`` indexes ``scene.materials``).
    env : Environment
    points, geometric_normals, shading_normals, wo : ndarray of shape (N, 3)
        Positions, unit normals (same hemisphere as ``wo``) and unit directions to the viewer.
    material : ndarray of shape (N,), int
    spp : int
        Samples per point; each costs two shadow rays (environment and BRDF sample, MIS).
    seed : int
        Seed of the PCG64 stream (deterministic for a given seed and ``spp``).
    progress : callable ``progress(n)``, optional
        Called after each pass of one sample over a block of ``n`` points: the calls add up to
        ``N * spp`` (point-samples).
    st : ndarray of shape (N, 2), optional
        Texture coordinates of the points, for textured materials (:meth:`Materials.at_points`).
    st_footprint : ndarray of shape (N, 2, 2), optional
        The st parallelogram each point's pixel covers (:func:`st_footprint`). Given, every
        sample looks its textures up at its own point of it (stratified like the directions), so
        the ``spp`` samples average the texels over the pixel, the box-filtered value a minifying
        sampler approximates; the geometry stays at ``points``. Without it the textures are read
        at ``st`` for every sample.

    Returns
    -------
    radiance : ndarray of shape (N, 3), float64
    """
    _check_options(spp, masking, heuristic)
    points, ng, ns, wo = (np.ascontiguousarray(a, np.float64)
                          for a in (points, geometric_normals, shading_normals, wo))
    material = np.ascontiguousarray(material, np.int64)
    n = len(points)
    out = np.zeros((n, 3))
    if n == 0:
        return out
    rng = np.random.Generator(np.random.PCG64(seed))
    mats = scene.materials
    textured = mats.surfaces is not None
    per_sample = textured and st_footprint is not None and np.any(np.asarray(st_footprint) != 0.0)
    surface_ids = material
    if textured:  # each point its own material, its texels looked up
        st = np.zeros((n, 2)) if st is None else np.asarray(st, np.float64)
        mats, material = mats.at_points(surface_ids, st), np.arange(n, dtype=np.int64)
    origins = points + ng * (1e-4 * max(scene.extent, 1e-6))
    # Points in blocks, so the stratification table (block x 8 x spp int32) stays under 64 MiB.
    block = max(256, min(n, (64 << 20) // (8 * 4 * spp)))
    for a in range(0, n, block):
        sl = slice(a, min(n, a + block))
        m = sl.stop - a
        # Latin hypercube over each point's spp samples (McKay et al. 1979): in each of 8 dimensions
        # sample s falls in stratum perm[s] of [0, 1); unbiased, far less variance than independent.
        perm = rng.permuted(np.broadcast_to(np.arange(spp, dtype=np.int32), (m, 8, spp)), axis=2)
        dirs, contrib = np.empty((m, 2, 3)), np.empty((m, 2, 3))
        if per_sample:  # two more Latin-hypercube dimensions: the sample's place in the pixel
            foot = np.asarray(st_footprint, np.float64)[sl]
            perm_st = rng.permuted(np.broadcast_to(np.arange(spp, dtype=np.int32), (m, 2, spp)), axis=2)
        mat_block = material[sl]
        for k in range(spp):
            uni = ((perm[:, :, k] + rng.random((m, 8))) / spp).reshape(m, 2, 4)
            if per_sample:
                mats, mat_block = _footprint_materials(scene.materials, surface_ids[sl], st[sl], foot,
                                                       (perm_st[:, :, k] + rng.random((m, 2))) / spp - 0.5)
            _sample_kernel(ns[sl], ng[sl], wo[sl], mat_block, mats.kd, mats.f0, mats.roughness,
                           bool(fresnel), masking == "separable", env.radiance, env.to_world,
                           env.row_cdf, env.col_cdf, env.texel_pdf, env.cos_edges, uni,
                           heuristic == "power", dirs, contrib)
            _add_unoccluded(scene, origins[sl], dirs, contrib, out[sl])
            # the suns are drawn after the map's samples: a scene without suns keeps its stream
            _add_suns(scene, env, (perm[:, :2, k], rng, spp), (ns[sl], ng[sl], wo[sl], origins[sl]),
                      mat_block, mats, out[sl], fresnel, masking)
            if progress is not None:
                progress(m)
    return out / spp


def _check_suns(suns) -> tuple:
    out = []
    for direction, half_angle, energy in suns:
        d = np.asarray(direction, np.float64).reshape(3)
        e = np.broadcast_to(np.asarray(energy, np.float64), (3,)).copy()
        if not (np.all(np.isfinite(d)) and np.linalg.norm(d) > 0 and np.all(np.isfinite(e)) and np.all(e >= 0)
                and 0.0 <= float(half_angle) <= np.pi):
            raise InputError("a sun needs a finite direction, a half angle in [0, pi] and energy >= 0")
        out.append((d / np.linalg.norm(d), float(half_angle), e))
    return tuple(out)


def sun_samples(sun, ns, ng, wo, material, mats: Materials, uni, *, fresnel: bool = True,
                masking: str = "correlated"):
    """One sample of a distant light per point: a direction uniform in its cone and the estimate
    ``(L / pdf) f n.w = energy f n.w`` (``L = energy / Omega``, ``pdf = 1 / Omega``), without
    visibility; zero below the shading or the geometric horizon.

    ``uni`` (N, 2) in [0, 1). The cone is sampled on its own, not through the map: with the map
    holding the dome only, the estimator of the map plus this one is unbiased for dome and sun.
    Returns ``(directions (N, 3), contributions (N, 3))``.
    """
    from sgbake.sphere import orthonormal_basis

    d, half, energy = sun
    n = len(ns)
    if half > 0.0:
        ct = 1.0 - uni[:, 0] * (1.0 - np.cos(half))
        st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
        phi = 2.0 * np.pi * uni[:, 1]
        t, b = orthonormal_basis(d)
        wi = (st * np.cos(phi))[:, None] * t + (st * np.sin(phi))[:, None] * b + ct[:, None] * d
    else:
        wi = np.tile(d, (n, 1))
    nl = np.einsum("ij,ij->i", ns, wi)
    gl = np.einsum("ij,ij->i", ng, wi)
    kd, f0, rough = mats.kd[material], mats.f0[material], mats.roughness[material]
    f = kd / np.pi + ggx_brdf(wi, wo, ns, rough, f0, fresnel=fresnel, masking=masking)
    ok = (nl > 0.0) & (gl > 0.0)
    contrib = np.where(ok[:, None], energy[None, :] * f * np.maximum(nl, 0.0)[:, None], 0.0)
    return np.ascontiguousarray(wi), contrib


def render_reference(scene: TriangleScene, env: Environment, camera, width: int, height: int, *,
                     spp: int = 64, seed: int = 0, fresnel: bool = True, masking: str = "correlated",
                     heuristic: str = "power", background: bool = False, progress=None):
    """Monte Carlo image of eq. (13) (direct illumination only) seen through ``camera``.

    ``progress`` (optional) is ``progress(total) -> reporter with update(n)``, called once the
    camera rays are traced with ``total`` = covered pixels x ``spp``, the point-samples the
    estimator takes; the reporter's updates then add up to ``total`` (pixels that see no surface
    cost one ray and are not counted).

    Returns
    -------
    image : ndarray of shape (height, width, 4), float32
        Linear RGB radiance and coverage in alpha (1 where a surface is seen). Missed pixels are
        0, or the environment's radiance with ``background=True`` (alpha stays 0).
    """
    _check_options(spp, masking)
    origins, dirs = camera.rays(width, height)
    hits = intersect_opaque(scene, origins.reshape(-1, 3), dirs.reshape(-1, 3))
    if hits.tangents is not None:
        hits.shading_normals = scene.materials.mapped_normals(hits)
    rgb = np.zeros((width * height, 3))
    reporter = progress(int(np.count_nonzero(hits.mask)) * spp) if progress is not None else None
    footprint = st_footprint(scene, hits, camera, width, height) if scene.materials.surfaces is not None else None
    rgb[hits.mask] = shade_points(scene, env, hits.points, hits.geometric_normals,
                                  hits.shading_normals, hits.wo, hits.material, spp=spp, seed=seed,
                                  fresnel=fresnel, masking=masking, heuristic=heuristic,
                                  progress=None if reporter is None else reporter.update, st=hits.st,
                                  st_footprint=footprint)
    if background:
        miss = ~hits.mask
        rgb[miss] = environment_radiance(env, dirs.reshape(-1, 3)[miss])
    image = np.concatenate([rgb, hits.mask[:, None].astype(np.float64)], axis=1)
    return image.reshape(height, width, 4).astype(np.float32)


def environment_radiance(env: Environment, directions) -> np.ndarray:
    """Nearest-texel radiance of the environment in world ``directions`` (N, 3)."""
    from sgbake.sphere import direction_to_latlong

    local = np.asarray(directions, np.float64) @ env.to_world
    u, v = direction_to_latlong(local)
    h, w, _ = env.radiance.shape
    i = np.minimum((v * h).astype(int), h - 1)
    j = np.minimum((u * w).astype(int), w - 1)
    return env.radiance[i, j]
