"""Visibility (SSDF) benchmarks: throughput against raw Embree, accuracy by R / Rs / bits, scaling.

    python -m benchmarks.visibility [--full]

``run(mode)`` returns a stage result (benchmarks/harness.py). What it measures:

* **throughput**: rays per second of the whole ``bake_visibility`` call (clean, BVH, rays, SSDF,
  quantize, write) on the Stanford bunny (``../shared/data/meshes/bun_zipper.ply`` with
  ``--full``, its 16 k-triangle ``bun_zipper_res2.ply`` in quick mode; a displaced sphere of
  similar size when absent) at R = 32, vertex domain, against bare
  ``EmbreeScene.run(query="OCCLUDED")`` on exactly the same rays, chunked and threaded the same
  way, in the same run (best of 2);
* **accuracy**: mean and 95th-percentile absolute error of the visible fraction against
  ray-traced ``∫ G V`` (4096 vMF-distributed rays per lobe), lobes of sharpness 2..2000
  (log-uniform) at random vertices of a self-occluding scene (a bumpy sphere on a plane), for
  each R, Rs and quantization; and at mid-edge points, the SSDF interpolated against
  interpolating the binary maps of the two vertices (the ghosting the SSDF avoids);
* **scaling** (full): bake time and asset size against triangle count (5 k .. 330 k) and R.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def _bunny(full: bool = True):
    """The Stanford bunny (full: 69 k triangles; quick: its res2 model, 16 k) from
    ``../shared/data/meshes``; a displaced sphere of similar size when absent."""
    from sgbake.io.meshes import load_mesh

    env = os.environ.get("SGBAKE_SHARED_DATA")
    root = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    name = "bun_zipper.ply" if full else "bun_zipper_res2.ply"
    path = root / "meshes" / name
    if path.exists():
        return load_mesh(path), "bunny" if full else "bunny res2"
    from sgbake.scene.procedural import displaced_sphere

    return displaced_sphere(6 if full else 5), "bumpy sphere (bunny absent)"


def _lobes(rng, normals):
    k = len(normals)
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where((np.sum(axis * normals, 1) < 0)[:, None], -axis, axis)
    return axis, np.exp(rng.uniform(np.log(2.0), np.log(2000.0), k))


#: Rounds of (bake, raw Embree) in :func:`throughput`; the figure is the median round's ratio.
ROUNDS = 3


def throughput(mesh, resolution=32, threads=None, rounds=ROUNDS):
    """End-to-end bake against raw Embree on the same rays. Returns a dict of figures.

    ``rounds`` rounds, each a whole bake then one raw pass over the same rays (same chunks and
    threads), back to back: the ratio of each round pairs two measurements taken under the same
    machine state (this machine's clock moved raw Embree's time for the same rays by up to 1.5x
    between runs), and the figures are the median round's. (Before: one bake against the best
    of two raw passes, a protocol that favoured the baseline.)
    """
    from sgbake.visibility import _clean_all, _vertex_normals_for, bake_visibility
    from sgbake.visibility.packets import trace_arrays
    from sgbake.visibility.rays import RayScene
    from sgbake.scene.procedural import plane_with_box
    from sgbake.visibility.trace import BATCH, make_rays

    cleaned, _ = _clean_all([mesh])
    scene = RayScene(cleaned)
    normals = _vertex_normals_for(mesh)

    def raw_pass(packets=False):
        """Seconds of bare occlusion queries over the bake's rays, made beforehand (not timed), in
        the same chunks over the same threads: ``embreex``'s one-ray ``run`` (the yardstick the
        issue names), or with ``packets`` 16-ray packets through the same Embree library
        (:func:`sgbake.visibility.packets.trace_arrays`, the bake's own tracer on bare arrays)."""
        total = 0.0
        ps = scene.packets
        for lo in range(0, mesh.vertex_count, BATCH):
            hi = min(lo + BATCH, mesh.vertex_count)
            o, d, _ = make_rays(mesh.positions[lo:hi], normals[lo:hi], resolution, scene.epsilon)
            out = np.zeros(len(o), np.bool_)
            t1 = time.perf_counter()

            def work(a, b, o=o, d=d, out=out):
                if packets:
                    trace_arrays(ps.fn, ps.scene, o[a:b], d[a:b], out[a:b])
                else:
                    scene.scene.run(o[a:b], d[a:b], query="OCCLUDED")

            RayScene._parallel(len(o), work, threads)
            total += time.perf_counter() - t1
        return total

    per_round = []
    with tempfile.TemporaryDirectory() as tmp:
        # warm-up: numba's cached kernels load, Embree initialises
        bake_visibility(plane_with_box(4), [0], "vertex", 8, out_dir=tmp)
        has_packets = scene.packets is not None
        raw_pass()
        if has_packets:
            raw_pass(packets=True)
        for _ in range(rounds):
            t0 = time.perf_counter()
            res = bake_visibility([mesh], [0], "vertex", resolution, out_dir=tmp, threads=threads)[0]
            wall = time.perf_counter() - t0
            raw = raw_pass()
            raw_packets = raw_pass(packets=True) if has_packets else raw
            per_round.append({"bake_s": wall, "raw_s": raw, "raw_packets_s": raw_packets, "ratio": raw / wall,
                              "ratio_packets": raw_packets / wall, "ray_stage_ratio": raw / res.timings["trace_s"],
                              "ray_stage_ratio_packets": raw_packets / res.timings["trace_s"],
                              "timings": dict(res.timings)})
    mid = sorted(per_round, key=lambda r: r["ratio"])[len(per_round) // 2]
    size = res.counts["bytes"]
    # does threading scale? the same 2 batches on 1 thread and on every CPU
    o, d, _ = make_rays(mesh.positions[:2 * BATCH], normals[:2 * BATCH], resolution, scene.epsilon)
    per_thread = {}
    for n_threads in (1, None):
        best = np.inf
        for _ in range(2):
            t1 = time.perf_counter()

            def work(a, b):
                scene.scene.run(o[a:b], d[a:b], query="OCCLUDED")

            RayScene._parallel(len(o), work, n_threads)
            best = min(best, time.perf_counter() - t1)
        per_thread["1" if n_threads == 1 else "all"] = len(o) / best
    rays = res.counts["rays"]
    return {"rays": rays, "raw_rays_per_s_1_thread": per_thread["1"],
            "raw_rays_per_s_all_threads": per_thread["all"], "bake_s": mid["bake_s"],
            "end_to_end_rays_per_s": rays / mid["bake_s"], "raw_rays_per_s": rays / mid["raw_s"],
            "raw_s": mid["raw_s"], "ratio": mid["ratio"], "bytes": size,
            "raw_packets_s": mid["raw_packets_s"], "ratio_packets": mid["ratio_packets"],
            "raw_packet_rays_per_s": rays / mid["raw_packets_s"], "tracer": scene.tracer,
            "ray_stage_ratio": mid["ray_stage_ratio"], "ray_stage_ratio_packets": mid["ray_stage_ratio_packets"],
            "timings": mid["timings"],
            "rounds": [{k: v for k, v in r.items() if k != "timings"} for r in per_round]}


def _accuracy_scene(name="bumpy"):
    """``bumpy``: a bumpy sphere (dense vertices, 0.1 apart) above a plane, the sphere sampled;
    ``plane-box``: a 4 x 4 plane (vertices 0.33 apart) with a unit box on it, the plane sampled."""
    from sgbake.scene.procedural import displaced_sphere, grid_plane, plane_with_box

    if name == "plane-box":
        return plane_with_box(12)
    ball = displaced_sphere(3, amplitude=0.25, frequency=4, name="ball")
    ball.positions[:, 1] += 1.0
    floor = grid_plane(6.0, 16, y=-0.1, name="floor")
    return [ball, floor]


#: "Clearly lower" between samples: the SSDF's mean error at most this fraction of binary's.
CLEARLY = 0.9

#: Sharpness bands of the accuracy breakdown (lobes are drawn log-uniform in 2..2000).
SHARPNESS_BANDS = ((2.0, 20.0), (20.0, 200.0), (200.0, 2001.0))


def accuracy(configs, n_lobes=400, seed=0, scene_name="bumpy"):
    """Rows of mean / p95 error at vertices and between them for each (R, Rs, bits)."""
    from sgbake.sg import halfspace_fraction
    from sgbake.visibility import bake_visibility, load
    from sgbake.visibility.rays import RayScene
    from sgbake.visibility.reference import reference_visible_fraction, vmf_directions
    from sgbake.visibility.runtime import lobe_visible_fraction
    from sgbake.visibility.ssdf import containing_texel
    from sgbake.visibility.trace import trace_hits

    meshes = _accuracy_scene(scene_name)
    scene = RayScene(meshes)
    rng = np.random.default_rng(seed)
    target = meshes[0]
    idx = rng.integers(0, target.vertex_count, n_lobes)
    axis, eta = _lobes(rng, target.normals[idx])
    ref = reference_visible_fraction(scene, target.positions[idx], target.normals[idx], axis, eta)
    edges = target.faces[rng.integers(0, target.face_count, n_lobes)][:, :2]
    mid = 0.5 * (target.positions[edges[:, 0]] + target.positions[edges[:, 1]])
    mid_n = target.normals[edges[:, 0]] + target.normals[edges[:, 1]]
    mid_n /= np.linalg.norm(mid_n, axis=1, keepdims=True)
    axis_m, eta_m = _lobes(rng, mid_n)
    ref_mid = reference_visible_fraction(scene, mid, mid_n, axis_m, eta_m)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for r, rs, bits in configs:
            t0 = time.perf_counter()
            res = bake_visibility(meshes, [0], "vertex", r, rs, bits, out_dir=tmp)[0]
            t = time.perf_counter() - t0
            asset = load(res.path)
            err = np.abs(asset.visible_fraction(idx, axis, eta) - ref)
            # the single-direction estimate T(eta, SSDF(axis)) of the first version, for comparison
            err_single = np.abs(halfspace_fraction(eta, asset.signed_distance(idx, axis)) - ref)

            def mid_distance(dirs):
                extra = (1,) * (dirs.ndim - 2)
                return 0.5 * (asset.signed_distance(edges[:, 0].reshape((-1,) + extra), dirs)
                              + asset.signed_distance(edges[:, 1].reshape((-1,) + extra), dirs))

            # the runtime's estimator on the interpolated distances (sgSsdfVertexVisibleFraction)
            err_mid = np.abs(lobe_visible_fraction(mid_distance, axis_m, eta_m, mid_n) - ref_mid)
            err_mid_single = np.abs(halfspace_fraction(eta_m, mid_distance(axis_m)) - ref_mid)
            # binary maps of the same R at both vertices, interpolated: V = (V0 + V1) / 2
            hits = []
            for k in range(2):
                v = edges[:, k]
                hit, _ = trace_hits(scene, target.positions[v], target.normals[v], r)
                hits.append((hit, target.normals[v]))
            dirs = vmf_directions(axis_m, eta_m, 2048)
            cell = containing_texel(dirs, r)
            vis = 0.0
            for hit, n in hits:
                above = np.einsum("knj,kj->kn", dirs, n) > 0
                occ = np.take_along_axis(hit, cell, axis=1)
                vis = vis + 0.5 * (above & ~occ)
            err_bin = np.abs(vis.mean(axis=1) - ref_mid)
            by_sharpness = {}
            for lo, hi in SHARPNESS_BANDS:
                at, mid_band = (eta >= lo) & (eta < hi), (eta_m >= lo) & (eta_m < hi)
                by_sharpness[f"{lo:g}-{hi:g}"] = {
                    "mean": float(err[at].mean()), "single_mean": float(err_single[at].mean()),
                    "mid_edge_mean": float(err_mid[mid_band].mean()),
                    "single_mid_edge_mean": float(err_mid_single[mid_band].mean()),
                    "binary_mid_edge_mean": float(err_bin[mid_band].mean())}
            rows.append({"setting": {"R": r, "Rs": rs, "bits": bits}, "time_s": t,
                         "error": float(err.mean()), "error_name": "visible fraction mean abs",
                         "group": scene_name,
                         "metrics": {"p95": float(np.percentile(err, 95)),
                                     "mid_edge_mean": float(err_mid.mean()),
                                     "mid_edge_p95": float(np.percentile(err_mid, 95)),
                                     "binary_mid_edge_mean": float(err_bin.mean()),
                                     "binary_mid_edge_p95": float(np.percentile(err_bin, 95)),
                                     "bytes": res.counts["bytes"], "gpu_bytes": res.counts["gpu_bytes"],
                                     "bytes_per_sample": res.counts["gpu_bytes"] / res.counts["samples"],
                                     "single_mean": float(err_single.mean()),
                                     "single_mid_edge_mean": float(err_mid_single.mean()),
                                     "by_sharpness": by_sharpness}})
    return rows


def scaling(resolutions=(32,), subdivisions=(4, 5, 6, 7)):
    """Bake time and size against triangle count and R (displaced spheres: self-occluding)."""
    from sgbake.visibility import bake_visibility
    from sgbake.scene.procedural import displaced_sphere

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in resolutions:
            sizes, times, mbytes = [], [], []
            for k in subdivisions:
                m = displaced_sphere(k)
                t0 = time.perf_counter()
                res = bake_visibility([m], [0], "vertex", r, out_dir=tmp)[0]
                times.append(time.perf_counter() - t0)
                sizes.append(m.face_count)
                mbytes.append(res.counts["bytes"] / 1e6)
            out.append({"name": f"bake R={r}", "parameter": "triangles", "sizes": sizes, "time_s": times,
                        "peak_mb": [None] * len(sizes), "asset_mb": mbytes})
    return out


def run(mode: str = "quick") -> dict:
    """Quick (about 40 s on an idle 2-core machine): the bunny's res2 model for throughput, three
    accuracy settings, 400 lobes. Full: the bunny itself (the done-when figures), every setting,
    1000 lobes, and the scaling sweep."""
    full = mode == "full"
    mesh, mesh_name = _bunny(full)
    tp = throughput(mesh)
    if full:
        configs = [(16, 8, 8), (16, 16, 8), (32, 8, 8), (32, 16, 8), (32, 16, 16), (32, 32, 16),
                   (64, 16, 8), (64, 32, 8), (64, 32, 16), (64, 64, 16), (128, 32, 8)]
    else:
        configs = [(16, 8, 8), (32, 16, 8), (32, 32, 16)]
    rows = accuracy(configs, n_lobes=1000 if full else 400)
    default = next(r for r in rows if r["setting"] == {"R": 32, "Rs": 16, "bits": 8})
    rows_pb = accuracy([(32, 16, 8), (32, 32, 16)] if full else [(32, 16, 8)],
                       n_lobes=1000 if full else 400, scene_name="plane-box")
    rows += rows_pb
    checks = [
        {"name": f"end-to-end >= 80 % of raw Embree ({mesh_name}, R=32)", "value": tp["ratio"],
         "limit": 0.8, "passed": tp["ratio"] >= 0.8},
        {"name": "ray stage (generate, cast, scatter hits) >= 80 % of raw Embree",
         "value": tp["ray_stage_ratio"], "limit": 0.8, "passed": tp["ray_stage_ratio"] >= 0.8},
        {"name": f"{mesh_name} R=32 vertex bake <= 20 s", "value": tp["bake_s"], "limit": 20.0,
         "passed": tp["bake_s"] <= 20.0},
        {"name": "mean abs error at samples <= 0.03 (defaults)", "value": default["error"], "limit": 0.03,
         "passed": default["error"] <= 0.03},
    ]
    # "clearly lower" read as: at least CLEARLY (10 %) below binary interpolation's mean error
    for label, row in (("bumpy: dense vertices", default), ("plane-box: sparse vertices", rows_pb[0])):
        limit = CLEARLY * row["metrics"]["binary_mid_edge_mean"]
        checks.append({"name": f"mid-edge: SSDF clearly (>= 10 %) below binary interpolation (defaults, {label})",
                       "value": row["metrics"]["mid_edge_mean"], "limit": limit,
                       "passed": row["metrics"]["mid_edge_mean"] <= limit})
    table = ["| scene | R | Rs | bits | mean | p95 | mid-edge mean | mid-edge p95 | binary mid-edge mean | "
             "binary mid-edge p95 | GPU bytes/sample | bake s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        s, m = r["setting"], r["metrics"]
        table.append(f"| {r['group']} | {s['R']} | {s['Rs']} | {s['bits']} | {r['error']:.4f} | {m['p95']:.4f} | "
                     f"{m['mid_edge_mean']:.4f} | {m['mid_edge_p95']:.4f} | {m['binary_mid_edge_mean']:.4f} | "
                     f"{m['binary_mid_edge_p95']:.4f} | "
                     f"{m['bytes_per_sample']:.0f} | {r['time_s']:.2f} |")
    bands = ["| scene | sharpness | mean | single-direction mean | mid-edge mean | single-direction mid-edge "
             "mean | binary mid-edge mean |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in (default, rows_pb[0]):
        for band, b in r["metrics"]["by_sharpness"].items():
            bands.append(f"| {r['group']} | {band} | {b['mean']:.4f} | {b['single_mean']:.4f} | {b['mid_edge_mean']:.4f} | "
                         f"{b['single_mid_edge_mean']:.4f} | {b['binary_mid_edge_mean']:.4f} |")
        m = r["metrics"]
        bands.append(f"| {r['group']} | all | {r['error']:.4f} | {m['single_mean']:.4f} | {m['mid_edge_mean']:.4f} | "
                     f"{m['single_mid_edge_mean']:.4f} | {m['binary_mid_edge_mean']:.4f} |")
    result = {
        "stage": "visibility", "title": "Visibility (SSDF)", "rows": rows, "checks": checks,
        "tables": {"accuracy": "\n".join(table), "accuracy by sharpness (defaults)": "\n".join(bands),
                   "throughput": json.dumps({k: v for k, v in tp.items() if k != "timings"}),
                   "bake stages (s)": json.dumps(tp["timings"])},
        "notes": [f"end-to-end / bare 16-ray packets on the same rays (the bake against its own tracer, not a "
                  f"check of the issue, whose yardstick is embreex's run): {tp['ratio_packets']:.3f}",
                  f"throughput mesh: {mesh_name}, {mesh.face_count} triangles; {len(tp['rounds'])} rounds of "
                  "(whole bake, raw embreex pass, bare packet pass over the same rays) back to back, figures "
                  f"from the median round; the bake traces with {tp['tracer']}; end-to-end / raw embreex "
                  "(end-to-end / bare packets) per round: "
                  + ", ".join(f"{r['ratio']:.3f} ({r['ratio_packets']:.3f}; bake {r['bake_s']:.2f} s, raw "
                              f"{r['raw_s']:.2f} s, packets {r['raw_packets_s']:.2f} s)" for r in tp["rounds"])],
    }
    if full:
        result["scaling"] = scaling((16, 32, 64))
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="the bunny itself, every setting, scaling")
    args = parser.parse_args(argv)
    res = run("full" if args.full else "quick")
    for c in res["checks"]:
        print(f"{'PASS' if c['passed'] else 'FAIL'}  {c['name']}: {c['value']:.4g} (limit {c['limit']:.4g})")
    for name, table in res["tables"].items():
        print(f"\n{name}\n{table}")
    for s in res.get("scaling", []):
        print(s)


if __name__ == "__main__":
    main()
