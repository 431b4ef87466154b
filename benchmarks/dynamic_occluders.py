"""Dynamic rigid occluders in a static scene: the runtime's visibility product against ray tracing.

    python -m benchmarks.dynamic_occluders [--full]

The scene (built here, procedurally): a 3 x 3 floor (``grid_plane``, 24 x 24 cells) and a static
block (``box_between``, 0.8 x 0.8 x 0.8) on it, plus two rigid moving occluders, a torus ("ring",
major 0.3, minor 0.1) and a capsule (:func:`capsule`, radius 0.12, half-length 0.22), at the
:data:`POSES` (translations and rotations beside and above the block; every pose is checked to be
free of interpenetration, :func:`check_pose`). Baked once: the static scene's vertex SSDF (floor
and block, R = 32), a probe-volume SSDF of the static scene (R = 32, 13 x 8 x 13 probes), and
each moving object's self-occlusion SSDF baked from the object alone in its local frame (R = 32),
read at run time with the lobe axis rotated into that frame. Each moving object is fitted with
``SPHERES_PER_OBJECT`` spheres (:func:`sgbake.occluders.fit.fit_spheres`; scene totals 16 and 64).

Receivers, per pose (lobes of sharpness 1, 10, 100, 1000, axes uniform over the receiver's upper
hemisphere):

* **static**: floor vertices and block vertices (bottom face and the floor under the block left
  out) within 1.2 of a moving object's centre. Runtime: ``V = V_ssdf(static) x
  lobe_visibility(both objects' spheres, normals)``.
* **dynamic**: the moving objects' own vertices. Runtime: ``V = V_self(local SSDF) x
  lobe_visibility(the other object's spheres) x V_static``, with ``V_static`` one of
  :data:`STATIC_TERMS`: 1 (the horizon only, which ``V_self`` holds), the probe volume read
  without the point's horizon, with it (``visible_fraction_at(positions, normals, ...)``), or with
  it and divided by the horizon's own fraction ``halfspace_fraction(eta, asin(n . axis))``. The
  self term is also scored against a reference of the object alone (the "self term" line).

The reference is :func:`sgbake.visibility.reference.reference_visible_fraction`: stratified
lobe-distributed directions (``vmf_directions``, the helper :mod:`sgbake.occluders.metrics` pairs
its sphere and mesh rays with), Embree rays against the true posed meshes (static and moving)
and the horizon. Errors are ``|V - V_ref|`` per lobe; ``shadowed`` lobes are those where the
moving objects change the reference by more than 0.02 from the SSDF alone (where the dynamic
term matters).

Baselines in the same rows:

* ``moving occluders ignored``: ``V_ssdf`` alone (dynamic receivers: ``V_self x V_static``);
* ``binary visibility``: the sphere factor replaced by shadow rays against the same spheres,
  ``1 - #(directions above the horizon that hit a sphere) / N`` over ``N`` stratified
  lobe-distributed directions (``vmf_directions``), times the same SSDF factors. ``N`` =
  :data:`BINARY_RAYS` = 39 is the documented cost of ``lobe_visibility`` per lobe and kept sphere
  (16 + 16 + 6 + 1 ``atan2``, docs/occluders.md, "Cost") counted as one ray-sphere test per
  ``atan2``: 39 rays test each sphere 39 times. A second N is measured: the number of rays whose
  wall time against the spheres equals ``lobe_visibility``'s on the same lobes (same threads).

Timings: ``lobe_visibility`` per lobe at 16 and 64 spheres (the static receivers' lobes of all
poses, with normals, median of ``TIMING_REPEATS``), and the binary rays per lobe.

Quick mode fits the spheres with the ``coverage`` method (about 1-4 s per fit) and uses fewer
receivers (80 static, 48 dynamic per pose, 2 axes per sharpness) and 512 reference directions;
full mode the default ``optimized`` fit, 240 static and 160 dynamic receivers, 3 axes and 2048
directions.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time

import numpy as np

#: Lobe sharpness values (diffuse-like product lobes at 1 and 10, glossy at 100 and 1000).
SHARPNESS = (1.0, 10.0, 100.0, 1000.0)
#: Spheres fitted per moving object (scene totals 16 and 64).
SPHERES_PER_OBJECT = (8, 32)
#: Shadow rays per lobe of the binary baseline: lobe_visibility's documented cost per lobe and
#: kept sphere, 16 + 16 + 6 + 1 atan2 (docs/occluders.md, "Cost"), one ray-sphere test each.
BINARY_RAYS = 39
#: SSDF ray-map resolution of every bake here.
RESOLUTION = 32
#: Probe grid of the static scene's volume SSDF.
VOLUME_BOX = ((-1.6, 0.02, -1.6), (1.6, 1.7, 1.6))
VOLUME_DIMS = (13, 8, 13)
#: Static receivers: vertices within this distance of a moving object's centre.
NEAR = 1.2
#: A lobe is "shadowed" where the moving objects change the reference by more than this.
SHADOWED = 0.02
TIMING_REPEATS = 5

#: Poses: (axis, degrees, translation) of the ring and of the capsule.
POSES = (
    {"ring": ((0, 0, 1), 25, (0.95, 0.30, 0.0)), "capsule": ((0, 0, 1), 90, (0.95, 0.30, 0.62))},
    {"ring": ((1, 0, 0), 50, (0.10, 1.20, 0.05)), "capsule": ((1, 0, 0), 90, (-0.35, 1.05, -0.62))},
    {"ring": ((1, 0, 0), 90, (-0.85, 0.45, 0.30)), "capsule": ((0, 1, 0), 0, (-0.85, 0.40, -0.30))},
    {"ring": ((0, 1, 0), 0, (0.20, 0.15, -0.95)), "capsule": ((0, 0, 1), 60, (0.20, 0.58, -0.95))},
    {"ring": ((1, 0, 1), 70, (0.0, 0.50, 0.95)), "capsule": ((1, 0, 0), 90, (0.72, 0.25, 0.90))},
)

MODES = {
    "quick": {"static": 80, "dynamic": 48, "axes": 2, "directions": 512, "fit": "coverage"},
    "full": {"static": 240, "dynamic": 160, "axes": 3, "directions": 2048, "fit": "optimized"},
}


# --------------------------------------------------------------------------------------------
# scene
# --------------------------------------------------------------------------------------------

def capsule(radius: float = 0.12, half_length: float = 0.22, rings: int = 17, segments: int = 24,
            name: str = "capsule"):
    """A capsule about +Y: a UV sphere with an odd ring count (no vertex on the equator) whose
    upper half moves up and lower half down by ``half_length``; the band between them is the
    cylinder. Normals stay the sphere's (exact on the caps, within pi / (2 rings) on the band)."""
    from sgbake.io.meshes import Mesh
    from sgbake.scene.procedural import uv_sphere

    m = uv_sphere(radius, rings, segments, name=name)
    p = m.positions.copy()
    p[:, 1] += np.where(m.normals[:, 1] > 0.0, half_length, -half_length)
    return Mesh(p, m.faces, m.normals, m.uvs, name=name, source="procedural:capsule", normals_from_source=True)


def rotation(axis, degrees: float) -> np.ndarray:
    """Rotation matrix (3, 3) about ``axis`` by ``degrees`` (Rodrigues)."""
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    t = np.radians(degrees)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * k + (1.0 - np.cos(t)) * (k @ k)


def build_scene() -> dict:
    """The static meshes (floor, block) and the moving objects in their local frames."""
    from sgbake.scene.procedural import box_between, grid_plane, torus

    # the block's flat face normals are the ones to bake with (the bake would otherwise average
    # them over the merged edge vertices)
    block = dataclasses.replace(box_between((-0.4, 0.0, -0.4), (0.4, 0.8, 0.4), divisions=4, name="block"),
                                normals_from_source=True)
    return {"static": [grid_plane(3.0, 24, name="floor"), block],
            "moving": {"ring": torus(0.3, 0.1, rings=32, sides=16, name="ring"), "capsule": capsule()}}


def posed(mesh, rot, shift):
    """``mesh`` moved rigidly: positions ``R p + t``, normals ``R n``."""
    from sgbake.io.meshes import Mesh

    return Mesh(mesh.positions @ rot.T + shift, mesh.faces, mesh.normals @ rot.T, mesh.uvs,
                name=mesh.name, source=mesh.source, normals_from_source=True)


def pose_transforms(pose: dict) -> dict:
    """``{object: (R (3, 3), t (3,))}`` of one entry of :data:`POSES`."""
    return {k: (rotation(axis, deg), np.asarray(t, np.float64)) for k, (axis, deg, t) in pose.items()}


def posed_spheres(spheres, rot, shift):
    s = np.asarray(spheres, np.float64)
    return np.concatenate([s[:, :3] @ rot.T + shift, s[:, 3:]], axis=1)


def _segment_distance(p, a, b):
    ab = b - a
    u = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + u[:, None] * ab), axis=1)


def check_pose(transforms, margin: float = 0.02):
    """Raise ValueError where the posed objects would interpenetrate each other, the floor or the
    block (vertex tests against the analytic torus, capsule and box, ``margin`` apart)."""
    scene = build_scene()
    rr, rt = transforms["ring"]
    cr, ct = transforms["capsule"]
    ring = posed(scene["moving"]["ring"], rr, rt).positions
    cap = posed(scene["moving"]["capsule"], cr, ct).positions
    axis = cr @ np.array([0.0, 1.0, 0.0])
    if _segment_distance(ring, ct - 0.22 * axis, ct + 0.22 * axis).min() < 0.12 + margin:
        raise ValueError("ring meets capsule")
    local = (cap - rt) @ rr  # capsule vertices in the ring's frame
    core = np.hypot(np.hypot(local[:, 0], local[:, 2]) - 0.3, local[:, 1])
    if core.min() < 0.1 + margin:
        raise ValueError("capsule meets ring")
    for name, pts in (("ring", ring), ("capsule", cap)):
        if pts[:, 1].min() < margin:
            raise ValueError(f"{name} below the floor")
        inside = np.all((pts > np.array([-0.4, 0.0, -0.4]) - margin) & (pts < np.array([0.4, 0.8, 0.4]) + margin), 1)
        if inside.any():
            raise ValueError(f"{name} meets the block")


# --------------------------------------------------------------------------------------------
# bakes and fits
# --------------------------------------------------------------------------------------------

def bake_assets(scene: dict, out_dir) -> dict:
    """The static vertex SSDFs, the static probe volume and each object's local-frame SSDF."""
    from sgbake.visibility import bake_visibility
    from sgbake.visibility.asset import read_asset

    def folder(name):  # one folder per bake: assets are named after the target mesh
        path = os.path.join(out_dir, name)
        os.makedirs(path, exist_ok=True)
        return path

    static = bake_visibility(scene["static"], [0, 1], domain="vertex", resolution=RESOLUTION,
                             out_dir=folder("static"), skip_unoccluded=False)
    volume = bake_visibility(scene["static"], [0], domain="volume", resolution=RESOLUTION, out_dir=folder("volume"),
                             volume_box=np.asarray(VOLUME_BOX), volume_dims=np.asarray(VOLUME_DIMS))
    own = {}
    for name, mesh in scene["moving"].items():
        sub = folder(f"own-{name}")
        # skip_unoccluded off: a convex object still gets an SSDF (its horizon), so every
        # dynamic receiver reads its self term the same way
        res = bake_visibility([mesh], [0], domain="vertex", resolution=RESOLUTION, out_dir=sub,
                              skip_unoccluded=False)
        own[name] = read_asset(res[0].path)
    return {"static": [read_asset(r.path) for r in static], "volume": read_asset(volume[0].path), "own": own}


def fit_all(scene: dict, counts, method: str) -> dict:
    """``{count: {object: spheres (count, 4) in the object's local frame}}`` and fit seconds."""
    from sgbake.occluders.fit import fit_spheres
    from sgbake.occluders.params import SphereFitParams

    out, seconds = {}, {}
    for c in counts:
        out[c] = {}
        for name, mesh in scene["moving"].items():
            params = SphereFitParams(count=c, method=method, samples=10000 if method == "coverage" else 30000)
            t0 = time.perf_counter()
            out[c][name] = fit_spheres(mesh, params, evaluate=False).spheres
            seconds[f"{name} {c}"] = time.perf_counter() - t0
    return out, seconds


# --------------------------------------------------------------------------------------------
# receivers and lobes
# --------------------------------------------------------------------------------------------

def hemisphere_axes(normals, rng) -> np.ndarray:
    """One axis per normal, uniform over its upper hemisphere (``cos theta`` uniform in [0, 1])."""
    from sgbake.sphere import orthonormal_basis

    cos_t = rng.random(len(normals))
    sin_t = np.sqrt(1.0 - cos_t * cos_t)
    phi = 2.0 * np.pi * rng.random(len(normals))
    t, b = orthonormal_basis(normals)
    return (sin_t * np.cos(phi))[:, None] * t + (sin_t * np.sin(phi))[:, None] * b + cos_t[:, None] * normals


def static_receivers(scene, transforms, rng, limit: int):
    """``(mesh index (K,), vertex index (K,))`` of the static receivers near the moving objects."""
    centres = np.stack([t for _, t in transforms.values()])
    picks = []
    for m, mesh in enumerate(scene["static"]):
        p, n = mesh.positions, mesh.normals
        near = np.min(np.linalg.norm(p[:, None, :] - centres[None], axis=2), axis=1) < NEAR
        if m == 0:  # the floor under the block sees nothing
            near &= ~((np.abs(p[:, 0]) < 0.4) & (np.abs(p[:, 2]) < 0.4))
        else:  # the block's bottom face lies on the floor
            near &= n[:, 1] > -0.5
        picks += [(m, int(i)) for i in np.flatnonzero(near)]
    picks = np.asarray(picks, np.int64).reshape(-1, 2)
    if len(picks) > limit:
        picks = picks[np.sort(rng.choice(len(picks), limit, replace=False))]
    return picks[:, 0], picks[:, 1]


def lobes_for(normals, axes_per: int, rng):
    """Every receiver ``axes_per`` times per sharpness: ``(receiver (L,), axes (L, 3), sharpness (L,))``."""
    k = len(normals)
    rec = np.tile(np.repeat(np.arange(k), axes_per), len(SHARPNESS))
    sharp = np.repeat(np.asarray(SHARPNESS, np.float64), k * axes_per)
    return rec, hemisphere_axes(normals[rec], rng), sharp


# --------------------------------------------------------------------------------------------
# the estimators
# --------------------------------------------------------------------------------------------

def binary_sphere_visibility(points, normals, axes, sharpness, spheres, n: int) -> np.ndarray:
    """``1 - #(directions above the horizon that hit a sphere) / n`` over ``n`` stratified
    lobe-distributed directions: the binary baseline of the sphere factor."""
    from sgbake.occluders._fit_geometry import rays_hit_spheres
    from sgbake.visibility.reference import vmf_directions

    d = vmf_directions(axes, sharpness, n)  # (L, n, 3)
    above = np.einsum("lnj,lj->ln", d, normals) > 0.0
    o = np.ascontiguousarray(np.repeat(points, n, axis=0))
    hit = rays_hit_spheres(o, np.ascontiguousarray(d.reshape(-1, 3)), np.ascontiguousarray(spheres))
    return 1.0 - (hit.reshape(-1, n) & above).mean(axis=1)


def evaluate_pose(scene, assets, spheres_by_count, transforms, cfg, rng, binary_n) -> dict:
    """Every estimator and the reference at one pose: ``{kind: {name: (L,) values, "sharpness": ...}}``."""
    from sgbake.occluders.visibility import lobe_visibility
    from sgbake.sg import halfspace_fraction
    from sgbake.visibility.rays import RayScene
    from sgbake.visibility.reference import reference_visible_fraction

    moving = {k: posed(m, *transforms[k]) for k, m in scene["moving"].items()}
    world = RayScene(list(scene["static"]) + list(moving.values()))
    spheres = {c: {k: posed_spheres(s, *transforms[k]) for k, s in per.items()} for c, per in spheres_by_count.items()}
    out = {}

    # static receivers
    mesh_i, vert_i = static_receivers(scene, transforms, rng, cfg["static"])
    pos = np.stack([scene["static"][m].positions[v] for m, v in zip(mesh_i, vert_i)])
    nrm = np.stack([scene["static"][m].normals[v] for m, v in zip(mesh_i, vert_i)])
    rec, axes, sharp = lobes_for(nrm, cfg["axes"], rng)
    p, n = pos[rec], nrm[rec]
    v_ssdf = np.empty(len(rec))
    for m, asset in enumerate(assets["static"]):
        sel = mesh_i[rec] == m
        v_ssdf[sel] = asset.visible_fraction(vert_i[rec][sel], axes[sel], sharp[sel])
    res = {"reference": reference_visible_fraction(world, p, n, axes, sharp, n=cfg["directions"]),
           "ssdf only": v_ssdf, "sharpness": sharp, "lobes": (p, n, axes, sharp)}
    for c, per in spheres.items():
        both = np.concatenate(list(per.values()))
        res[f"spheres {c}"] = v_ssdf * lobe_visibility(p, axes, sharp, both, normals=n)
        for label, count in binary_n[c].items():
            res[f"binary {label} {c}"] = v_ssdf * binary_sphere_visibility(p, n, axes, sharp, both, count)
    out["static"] = res

    # dynamic receivers: each object's own vertices, half of the budget each
    parts = {}
    for name, mesh in scene["moving"].items():
        rot, _ = transforms[name]
        idx = np.sort(rng.choice(mesh.vertex_count, min(cfg["dynamic"] // 2, mesh.vertex_count), replace=False))
        r, ax, sh = lobes_for(moving[name].normals[idx], cfg["axes"], rng)
        pw, nw = moving[name].positions[idx][r], moving[name].normals[idx][r]
        v_self = assets["own"][name].visible_fraction(idx[r], ax @ rot, sh)  # axis into the local frame
        other = [k for k in scene["moving"] if k != name][0]
        part = {"reference": reference_visible_fraction(world, pw, nw, ax, sh, n=cfg["directions"]),
                "sharpness": sh, "self": v_self,
                "volume": assets["volume"].visible_fraction_at(pw, None, ax, sh),
                "volume+horizon": assets["volume"].visible_fraction_at(pw, nw, ax, sh),
                "horizon": halfspace_fraction(sh, np.arcsin(np.clip(np.sum(nw * ax, axis=1), -1.0, 1.0))),
                # the object alone: how much of the error is the self term's own
                "reference self": reference_visible_fraction(RayScene([moving[name]]), pw, nw, ax, sh,
                                                             n=cfg["directions"])}
        for c, per in spheres.items():
            part[f"other {c}"] = lobe_visibility(pw, ax, sh, per[other], normals=nw)
            for label, count in binary_n[c].items():
                part[f"binary {label} {c}"] = binary_sphere_visibility(pw, nw, ax, sh, per[other], count)
        parts[name] = part
    out["dynamic"] = {k: np.concatenate([parts[o][k] for o in parts]) for k in parts["ring"]}
    return out


#: The static scene's factor on dynamic receivers: none (1: the horizon only, which the self SSDF
#: holds); the probe volume read without the point's horizon; read with it; read with it and
#: divided by the horizon's own fraction ``T(eta, asin(n . axis))`` (the share of the lobe's part
#: above the horizon that the static scene leaves visible, so that the horizon, already in the
#: self SSDF, is not counted twice).
STATIC_TERMS = ("none", "volume", "volume+horizon", "volume+horizon/horizon")


def static_factor(d: dict, term: str):
    """``V_static`` of one of :data:`STATIC_TERMS` from a pose's dynamic factors; the division is
    left out (1) where the horizon alone leaves under 1e-6 of the lobe, where ``V_self`` is ~0."""
    if term == "none":
        return 1.0
    if term == "volume+horizon/horizon":
        h = d["horizon"]
        return np.where(h > 1e-6, np.clip(d["volume+horizon"] / np.maximum(h, 1e-6), 0.0, 1.0), 1.0)
    return d[term]


def dynamic_estimates(d: dict, counts) -> dict:
    """The dynamic receivers' combinations from their factors."""
    est = {}
    for term in STATIC_TERMS:
        v_static = static_factor(d, term)
        est[f"self x static[{term}]"] = d["self"] * v_static
        for c in counts:
            est[f"self x other spheres {c} x static[{term}]"] = d["self"] * d[f"other {c}"] * v_static
    return est


# --------------------------------------------------------------------------------------------
# timings
# --------------------------------------------------------------------------------------------

def time_sphere_terms(lobes, spheres_by_count, repeats: int) -> dict:
    """Median wall time per lobe of ``lobe_visibility`` and of ``BINARY_RAYS`` shadow rays
    against the same posed spheres (``{count: (M, 4)}``), on the given lobes ``(p, n, axes,
    sharpness)``; and the mean number of spheres a lobe keeps after the horizon cull."""
    from benchmarks.harness import measure
    from sgbake.occluders._fit_geometry import rays_hit_spheres
    from sgbake.occluders.visibility import lobe_visibility
    from sgbake.visibility.reference import vmf_directions

    p, n, axes, sharp = lobes
    out = {}
    for c, both in spheres_by_count.items():
        lobe_visibility(p[:8], axes[:8], sharp[:8], both, normals=n[:8])  # compiled before timing
        binary_sphere_visibility(p[:8], n[:8], axes[:8], sharp[:8], both, 4)
        t_lv, _ = measure(lobe_visibility, p, axes, sharp, both, normals=n, repeats=repeats)
        # the rays alone (directions made beforehand): the sphere tests the count is about
        d = np.ascontiguousarray(vmf_directions(axes, sharp, BINARY_RAYS).reshape(-1, 3))
        o = np.ascontiguousarray(np.repeat(p, BINARY_RAYS, axis=0))
        t_bin, _ = measure(rays_hit_spheres, o, d, np.ascontiguousarray(both), repeats=repeats)
        side = np.einsum("lj,mlj->ml", n, both[:, None, :3] - p[None]) > -both[:, 3:4]
        out[c] = {"spheres": int(len(both)), "lobes": int(len(p)),
                  "lobe_visibility_s_per_lobe": t_lv / len(p), "binary_s_per_lobe": t_bin / len(p),
                  "kept_per_lobe": float(side.sum(axis=0).mean())}
    return out


# --------------------------------------------------------------------------------------------
# the stage
# --------------------------------------------------------------------------------------------

def _stats(err, shadowed) -> dict:
    return {"mean": float(err.mean()), "p95": float(np.percentile(err, 95.0)),
            "shadowed_mean": float(err[shadowed].mean()) if shadowed.any() else None,
            "lobes": int(err.size), "shadowed": int(shadowed.sum())}


def summarize(acc: dict, counts, best_term: str) -> dict:
    """``{kind: {method: {sharpness: stats}}}`` over the accumulated poses."""
    out = {}
    for kind, d in acc.items():
        ref, sharp = d["reference"], d["sharpness"]
        if kind == "static":
            methods = {k: v for k, v in d.items() if k == "ssdf only" or k.startswith(("spheres", "binary"))}
            without = d["ssdf only"]
        else:
            methods = dynamic_estimates(d, counts)
            without = methods[f"self x static[{best_term}]"]
            for key in [k for k in d if k.startswith("binary")]:
                methods[f"self x {key} x static[{best_term}]"] = methods[f"self x static[{best_term}]"] * d[key]
        shadowed = np.abs(without - ref) > SHADOWED
        out[kind] = {}
        for name, v in methods.items():
            err = np.abs(v - ref)
            out[kind][name] = {"all": _stats(err, shadowed)}
            for s in SHARPNESS:
                sel = sharp == s
                out[kind][name][f"{s:g}"] = _stats(err[sel], shadowed[sel])
    d = acc["dynamic"]
    err = np.abs(d["self"] - d["reference self"])
    none = np.zeros(err.shape, bool)
    out["self term"] = {"V_self against the object-alone reference": {
        "all": _stats(err, none), **{f"{s:g}": _stats(err[d["sharpness"] == s], none) for s in SHARPNESS}}}
    return out


def _best_static_term(d: dict, counts) -> str:
    est = dynamic_estimates(d, counts)
    c = max(counts)
    return min(STATIC_TERMS, key=lambda t: float(np.abs(est[f"self x other spheres {c} x static[{t}]"]
                                                         - d["reference"]).mean()))


def _method_label(kind: str, name: str, binary_n, counts) -> tuple:
    """``(label, baseline or None, spheres)`` of one method name."""
    parts = name.split()
    if kind == "static":
        if name == "ssdf only":
            return "V_ssdf only", "moving occluders ignored", 0
        c = int(parts[-1])
        if parts[0] == "binary":
            return (f"V_ssdf x binary rays N={binary_n[c][parts[1]]} ({parts[1]})",
                    "binary visibility", 2 * c)
        return "V_ssdf x lobe_visibility", None, 2 * c
    if "binary" in parts:
        c = int(parts[4])
        term = name.split("static[")[1].rstrip("]")
        return (f"V_self x binary rays N={binary_n[c][parts[3]]} ({parts[3]}) x V_static[{term}]",
                "binary visibility", c)
    term = name.split("static[")[1].rstrip("]")
    if "other spheres" in name:
        return f"V_self x lobe_visibility(other) x V_static[{term}]", None, int(parts[4])
    return f"V_self x V_static[{term}] (other object ignored)", "moving occluders ignored", 0


def _rows(summary, timing, binary_n, counts) -> list:
    rows = []
    for kind, methods in summary.items():
        if kind == "self term":
            continue
        for name, by in methods.items():
            label, baseline, spheres = _method_label(kind, name, binary_n, counts)
            for s in SHARPNESS:
                st = by[f"{s:g}"]
                t = None
                if kind == "static" and spheres:
                    c = spheres // 2
                    if baseline is None:
                        t = timing[c]["lobe_visibility_s_per_lobe"]
                    else:
                        rays = int(label.split("N=")[1].split()[0])
                        t = timing[c]["binary_s_per_lobe"] * rays / BINARY_RAYS
                rows.append({"setting": {"receivers": kind, "sharpness": s, "method": label, "spheres": spheres},
                             "baseline": baseline, "group": f"{kind} receivers, sharpness {s:g}",
                             "time_s": t, "error": st["mean"], "error_name": "mean |V - V_ref|",
                             "metrics": {"p95": st["p95"], "shadowed_mean": st["shadowed_mean"],
                                         "lobes": st["lobes"], "shadowed": st["shadowed"]}})
    return rows


def _cell(st) -> str:
    sh = "–" if st["shadowed_mean"] is None else f"{st['shadowed_mean']:.4f}"
    return f"{st['mean']:.4f} / {st['p95']:.4f} ({sh})"


def _tables(summary, timing, binary_n, counts) -> dict:
    head = "| receivers | method | spheres | " + " | ".join(f"sharpness {s:g}" for s in SHARPNESS) + " | all |"
    lines = [head, "|" + " --- |" * (len(SHARPNESS) + 4)]
    for kind, methods in summary.items():
        for name, by in methods.items():
            label, _, spheres = (name, None, 0) if kind == "self term" else _method_label(kind, name, binary_n, counts)
            cells = [_cell(by[f"{s:g}"]) for s in SHARPNESS] + [_cell(by["all"])]
            lines.append(f"| {kind} | {label} | {spheres} | " + " | ".join(cells) + " |")
    cost = ["| spheres | lobes timed | kept per lobe (horizon cull) | lobe_visibility per lobe | "
            f"{BINARY_RAYS} shadow rays per lobe | N rays at equal time |", "| --- | --- | --- | --- | --- | --- |"]
    for c, t in timing.items():
        cost.append(f"| {t['spheres']} | {t['lobes']} | {t['kept_per_lobe']:.1f} | "
                    f"{1e6 * t['lobe_visibility_s_per_lobe']:.2f} us | {1e6 * t['binary_s_per_lobe']:.2f} us | "
                    f"{binary_n[c]['time']} |")
    return {"|V - V_ref| per receiver kind and sharpness: mean / p95 (mean over shadowed lobes)": "\n".join(lines),
            "Sphere term cost per lobe (median of repeats)": "\n".join(cost)}


def run(mode: str = "quick") -> dict:
    from benchmarks.harness import Budget, partial

    cfg = MODES["full" if mode == "full" else "quick"]
    clock = Budget(default=600.0)
    load_start = os.getloadavg()
    notes = []
    scene = build_scene()
    transforms = [pose_transforms(p) for p in POSES]
    for t in transforms:
        check_pose(t)
    counts = SPHERES_PER_OBJECT
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        assets = bake_assets(scene, tmp)
        bake_s = time.perf_counter() - t0
    spheres, fit_s = fit_all(scene, counts, cfg["fit"])

    rng = np.random.default_rng(7)
    mesh_i, vert_i = static_receivers(scene, transforms[0], rng, cfg["static"])
    pos = np.stack([scene["static"][m].positions[v] for m, v in zip(mesh_i, vert_i)])
    nrm = np.stack([scene["static"][m].normals[v] for m, v in zip(mesh_i, vert_i)])
    rec, axes, sharp = lobes_for(nrm, cfg["axes"], rng)
    both = {c: np.concatenate([posed_spheres(s, *transforms[0][k]) for k, s in per.items()])
            for c, per in spheres.items()}
    timing = time_sphere_terms((pos[rec], nrm[rec], axes, sharp), both, TIMING_REPEATS)
    binary_n = {c: {"cost": BINARY_RAYS,
                    "time": int(np.clip(round(BINARY_RAYS * t["lobe_visibility_s_per_lobe"] / t["binary_s_per_lobe"]),
                                        1, 4096))} for c, t in timing.items()}

    acc, done = {}, 0
    t_eval = time.perf_counter()
    for k, tr in enumerate(transforms):
        per_pose = (time.perf_counter() - t_eval) / max(done, 1)
        if done >= 1 and clock.left() < 1.5 * per_pose + 5.0:  # keep the report's few seconds
            notes.append(f"budget: stopped after {done} of {len(transforms)} poses")
            break
        res = evaluate_pose(scene, assets, spheres, tr, cfg, np.random.default_rng(100 + k), binary_n)
        for kind, d in res.items():
            d = {key: v for key, v in d.items() if key != "lobes"}
            for key, v in d.items():
                acc.setdefault(kind, {}).setdefault(key, []).append(v)
        done += 1
    acc = {kind: {key: np.concatenate(v) for key, v in d.items()} for kind, d in acc.items()}
    best = _best_static_term(acc["dynamic"], counts)
    summary = summarize(acc, counts, best)
    rows = _rows(summary, timing, binary_n, counts)
    c = max(counts)
    st_rt = summary["static"][f"spheres {c}"]["all"]
    st_ss = summary["static"]["ssdf only"]["all"]
    load_end = os.getloadavg()
    notes += [
        f"{done} poses; reference: {cfg['directions']} stratified lobe directions per lobe, Embree against the "
        f"posed meshes and the horizon; axes per receiver and sharpness: {cfg['axes']}; sphere fit method "
        f"{cfg['fit']!r}; SSDF R = {RESOLUTION} (vertex, local-frame and volume {VOLUME_DIMS})",
        f"shadowed lobes: where the estimate without the moving spheres misses the reference by more than "
        f"{SHADOWED}; dynamic receivers' static term chosen by the lowest mean error: static[{best}]",
        f"binary baseline: N = {BINARY_RAYS} (lobe_visibility's documented 16 + 16 + 6 + 1 atan2 per lobe and "
        f"kept sphere, docs/occluders.md, one ray-sphere test per atan2) and N at the measured equal time "
        f"({', '.join(str(binary_n[c]['time']) for c in counts)} at {', '.join(str(2 * c) for c in counts)} spheres)",
        f"dynamic receivers' sphere count is the other object's ({', '.join(map(str, counts))}); "
        f"static receivers see both objects ({', '.join(str(2 * c) for c in counts)})",
        f"bakes {bake_s:.1f} s, sphere fits " + ", ".join(f"{k} {v:.1f} s" for k, v in fit_s.items())
        + f", poses {time.perf_counter() - t_eval:.1f} s",
        f"load average {load_start[0]:.1f} at start, {load_end[0]:.1f} at end ({os.cpu_count()} CPUs); "
        f"timings are medians of {TIMING_REPEATS} on a shared machine",
    ]
    result = {
        "stage": "dynamic_occluders", "title": "Dynamic rigid occluders: V_ssdf x V_spheres against ray tracing",
        "rows": rows, "tables": _tables(summary, timing, binary_n, counts), "notes": notes,
        "checks": [{"name": f"static receivers, shadowed lobes: V_ssdf x spheres ({2 * c}) closer than V_ssdf only",
                    "value": st_rt["shadowed_mean"], "limit": st_ss["shadowed_mean"],
                    "passed": bool(st_rt["shadowed_mean"] < st_ss["shadowed_mean"])}],
        "pareto": True,
    }
    partial(result)
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.dynamic_occluders")
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--json", action="store_true", help="print the whole result as JSON")
    args = parser.parse_args(argv)
    res = run("full" if args.full else "quick")
    if args.json:
        from benchmarks.harness import jsonable

        print(json.dumps(jsonable(res), indent=1))
        return 0
    for name, table in res["tables"].items():
        print(f"### {name}\n\n{table}\n")
    for n in res["notes"]:
        print(f"- {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
