"""Sphere-set fitting for dynamic occluders: error against sphere count, methods side by side,
and the fit's cost against triangles and spheres.

    python -m benchmarks.occluders [--full]

``run(mode)`` returns a stage result (benchmarks/harness.py). Every row is one fit, measured with
:func:`sgbake.occluders.metrics.evaluate_spheres` (visibility error mean and p95 over 1024 lobes,
volume outside / uncovered, both one-sided Hausdorff distances) and timed (wall seconds of the
fit alone, without the report). Methods:

* ``optimized`` (sgbake's default): greedy medial coverage, then the soft-union optimisation
  against volume samples and silhouette rays (:mod:`sgbake.occluders.fit`);
* ``coverage``: the greedy medial coverage alone (Coverage Axis style, Dou et al. 2022);
* ``k-means`` (baseline): Lloyd's k-means (scipy ``kmeans2``, ``++`` seeding, fixed seed) of the
  solid's volume samples; each centre's radius the median distance of its cluster's points;
* ``morphit-rs`` (baseline, when the package is importable): the MorphIt optimiser (Nechyporenko
  et al. 2025), preset ``MorphIt-B``.

Meshes: the Stanford bunny, the dragon (vrip res3) and the Utah teapot from
``../shared/data/meshes`` (the stage returns no rows and says so when absent). Quick mode: the
16 k-triangle bunny at 64 spheres, optimized / k-means / coverage, about a minute under load. Full mode: bunny, dragon and teapot at 16, 32, 64,
128 and 256 spheres, every method; the fit time against triangles (the bunny decimated to 10 k
and 30 k and subdivided then decimated to 100 k triangles, 64 spheres) and against spheres.
Writes ``plots/occluders_error.png`` (full; quick: ``occluders_error_quick.png``): error against
sphere count per mesh and method.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

MESHES = {"bunny": "bun_zipper.ply", "dragon": "dragon_vrip_res3.ply", "teapot": "teapot.obj"}
#: Quick mode's mesh: the bunny's 16 k-triangle model (Stanford's own decimation).
QUICK_MESH = ("bunny res2", "bun_zipper_res2.ply")
COUNTS_FULL = (16, 32, 64, 128, 256)
TARGET_MEAN, TARGET_P95 = 0.03, 0.10
#: The report's volume and surface samples here (half the defaults of ``evaluate_spheres``, to
#: fit 60 rows in the budget; the visibility error uses the defaults, 256 probes x 4 lobes x 1024
#: directions).
VOLUME_SAMPLES = SURFACE_SAMPLES = 100000


def _data_dir():
    env = os.environ.get("SGBAKE_SHARED_DATA")
    root = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    return root / "meshes" if (root / "meshes").is_dir() else None


def _load(name):
    from sgbake.io.meshes import clean_mesh, load_mesh

    mesh, _ = clean_mesh(load_mesh(_data_dir() / dict(MESHES, **dict([QUICK_MESH]))[name]))
    return mesh


def kmeans_spheres(mesh, count: int, seed: int = 0, samples: int = 30000):
    """Baseline: k-means centres of the solid's volume samples, median cluster distance as radius."""
    from scipy.cluster.vq import kmeans2

    from sgbake.occluders._fit_geometry import InsideTest, box_samples

    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds()
    pts, _ = box_samples(lo, hi, samples, rng)
    inner = pts[InsideTest(mesh).solid(pts)]
    centres, label = kmeans2(inner, count, minit="++", seed=seed)
    radii = np.zeros(count)
    for k in range(count):
        mine = inner[label == k]
        if len(mine):
            radii[k] = np.median(np.linalg.norm(mine - centres[k], axis=1))
    keep = radii > 0
    return np.concatenate([centres[keep], radii[keep, None]], axis=1)


def morphit_spheres(mesh, count: int, seed: int = 0):
    """Baseline: MorphIt (``morphit-rs``), preset MorphIt-B."""
    import morphit_rs as mi

    cfg = mi.Config.preset("MorphIt-B", num_spheres=count, seed=seed)
    res = mi.pack(mi.Mesh.from_arrays(np.asarray(mesh.positions, np.float64),
                                      np.asarray(mesh.faces, np.int64)), cfg)
    return np.concatenate([np.asarray(res.centers), np.asarray(res.radii)[:, None]], axis=1)


def _have_morphit() -> bool:
    try:
        import morphit_rs  # noqa: F401
    except ImportError:
        return False
    return True


def fit_row(mesh_name, mesh, method, count, *, points=256):
    from sgbake.occluders.fit import fit_spheres
    from sgbake.occluders.metrics import evaluate_spheres
    from sgbake.occluders.params import SphereFitParams

    t0 = time.perf_counter()
    c0 = time.process_time()
    if method in ("optimized", "coverage"):
        spheres = fit_spheres(mesh, SphereFitParams(count=count, method=method), evaluate=False).spheres
    elif method == "k-means":
        spheres = kmeans_spheres(mesh, count)
    else:
        spheres = morphit_spheres(mesh, count)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rep = evaluate_spheres(mesh, spheres, points=points, volume_samples=VOLUME_SAMPLES,
                           surface_samples_count=SURFACE_SAMPLES)
    return {
        "setting": {"mesh": mesh_name, "method": method, "spheres": count},
        "time_s": wall,
        "error": rep["visibility_error_mean"],
        "error_name": "visibility error (mean |∫GV_spheres - ∫GV_mesh| / ∫G)",
        "baseline": None if method in ("optimized", "coverage") else method,
        "group": mesh_name,
        "metrics": {"p95": rep["visibility_error_p95"], "vol_outside": rep["volume_outside"],
                    "vol_uncovered": rep["volume_uncovered"],
                    "H_mesh_to_spheres": rep["hausdorff_mesh_to_spheres"],
                    "H_spheres_to_mesh": rep["hausdorff_spheres_to_mesh"],
                    "cpu_s": cpu, "triangles": mesh.face_count,
                    "by_sharpness": rep["visibility_error_by_sharpness"]},
    }


def _table(rows):
    head = ("| mesh | method | spheres | mean | p95 | vol outside | vol uncovered | H mesh→sph | "
            "H sph→mesh | fit s (cpu s) |\n|---|---|---|---|---|---|---|---|---|---|\n")
    body = []
    for r in sorted(rows, key=lambda r: (r["setting"]["mesh"], r["setting"]["method"],
                                         r["setting"]["spheres"])):
        s, m = r["setting"], r["metrics"]
        body.append(f"| {s['mesh']} | {s['method']} | {s['spheres']} | {r['error']:.4f} | "
                    f"{m['p95']:.4f} | {m['vol_outside']:.3f} | {m['vol_uncovered']:.3f} | "
                    f"{m['H_mesh_to_spheres']:.3f} | {m['H_spheres_to_mesh']:.3f} | "
                    f"{r['time_s']:.1f} ({m['cpu_s']:.1f}) |")
    return head + "\n".join(body)


def _plot(rows, out_dir: Path, name: str = "occluders_error.png"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    meshes = sorted({r["setting"]["mesh"] for r in rows})
    fig, axes = plt.subplots(2, len(meshes), figsize=(4.2 * len(meshes), 6.4), squeeze=False)
    for j, mesh in enumerate(meshes):
        for method in sorted({r["setting"]["method"] for r in rows}):
            sel = sorted((r for r in rows if r["setting"]["mesh"] == mesh
                          and r["setting"]["method"] == method), key=lambda r: r["setting"]["spheres"])
            if not sel:
                continue
            n = [r["setting"]["spheres"] for r in sel]
            axes[0, j].plot(n, [r["error"] for r in sel], "o-", label=method)
            axes[1, j].plot(n, [r["metrics"]["p95"] for r in sel], "o-", label=method)
        for i, (what, target) in enumerate((("mean", TARGET_MEAN), ("p95", TARGET_P95))):
            ax = axes[i, j]
            ax.axhline(target, color="k", lw=0.8, ls="--")
            ax.set_xscale("log", base=2)
            ax.set_yscale("log")
            ax.set_xlabel("spheres")
            ax.set_ylabel(f"visibility error {what}")
            ax.set_title(f"{mesh}: {what}")
            ax.grid(True, which="both", alpha=0.3)
        axes[0, j].legend(fontsize=7)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / name
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _triangle_scaling(mesh, sizes=(10000, 30000, 100000)):
    """Fit time (64 spheres, no report) on the bunny resampled to ``sizes`` triangles."""
    import pymeshlab

    from sgbake.io.meshes import Mesh, clean_mesh
    from sgbake.occluders.fit import fit_spheres
    from sgbake.occluders.params import SphereFitParams

    times, cpus, tris = [], [], []
    for target in sizes:
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(np.asarray(mesh.positions), np.asarray(mesh.faces, np.int32)))
        for _ in range(3):  # 69 k -> 278 k in one step
            if ms.current_mesh().face_number() >= target:
                break
            # threshold 0: split every edge (the default splits only edges over 1 % of the box)
            ms.meshing_surface_subdivision_midpoint(iterations=1, threshold=pymeshlab.PercentageValue(0.0))
        ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(target))
        m = ms.current_mesh()
        resampled, _ = clean_mesh(Mesh(np.array(m.vertex_matrix(), np.float64),
                                       np.array(m.face_matrix(), np.int64),
                                       np.zeros((m.vertex_number(), 3)), name=f"bunny {target}"))
        t0, c0 = time.perf_counter(), time.process_time()
        fit_spheres(resampled, SphereFitParams(count=64), evaluate=False)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        tris.append(resampled.face_count)
    return tris, times, cpus


def run(mode: str = "quick") -> dict:
    from benchmarks.harness import Budget

    budget = Budget(60.0 if mode == "quick" else 3600.0)
    title = "Sphere-set fitting for dynamic occluders"
    if _data_dir() is None:
        return {"stage": "occluders", "title": title, "rows": [],
                "notes": ["../shared/data/meshes is absent: nothing measured"]}
    methods = ["optimized", "coverage", "k-means"] + (["morphit-rs"] if _have_morphit() else [])
    notes = [f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (a shared "
             "machine: times are wall seconds of single fits, cpu_s the process's CPU seconds)"]
    if not _have_morphit():
        notes.append("morphit-rs is not installed: its rows are missing (pip install morphit-rs)")
    if mode == "quick":
        plan = [(QUICK_MESH[0], m, 64) for m in ("optimized", "k-means", "coverage")]
    else:
        # the acceptance count first, then sgbake's curve, then the baselines' curves, so that a
        # budget cut leaves the targets and sgbake's curve measured
        others = tuple(n for n in COUNTS_FULL if n != 64)
        plan = ([(mesh, m, 64) for mesh in MESHES for m in methods]
                + [(mesh, "optimized", n) for n in others for mesh in MESHES]
                + [(mesh, m, n) for m in methods[1:] for n in others for mesh in MESHES])
    scaling, checks = [], []
    if mode == "full":  # first: the time target must be measured whatever the budget leaves
        tris, times, cpus = _triangle_scaling(_load("bunny"))
        scaling.append({"name": "fit_spheres optimized, 64 spheres (bunny resampled)",
                        "parameter": "triangles", "sizes": tris, "time_s": times,
                        "peak_mb": [None] * len(tris)})
        notes.append("fit time against triangles (64 spheres): " + ", ".join(
            f"{t} tris {w:.1f} s wall / {c:.1f} s cpu" for t, w, c in zip(tris, times, cpus)))
        big = [w for t, w in zip(tris, times) if t >= 90000]
        if big:
            checks.append({"name": "64 spheres on ~100k triangles <= 30 s (wall, shared machine)",
                           "value": big[0], "limit": 30.0, "passed": big[0] <= 30.0})
    rows, cache = [], {}
    for mesh_name, method, count in plan:
        if budget.spent(0.75):
            notes.append(f"budget spent: stopped before {mesh_name} / {method} / {count}")
            break
        if mesh_name not in cache:
            cache[mesh_name] = _load(mesh_name)
        try:
            rows.append(fit_row(mesh_name, cache[mesh_name], method, count,
                                points=128 if mode == "quick" else 256))
            if os.environ.get("SGBAKE_OCCLUDERS_ROWS"):  # rows as they finish, for a long run
                with open(os.environ["SGBAKE_OCCLUDERS_ROWS"], "a") as fh:
                    fh.write(json.dumps(rows[-1]) + "\n")
        except Exception as exc:  # a baseline that fails is a row of the report, not a crash
            notes.append(f"{method} on {mesh_name} at {count}: {type(exc).__name__}: {exc}")
    for r in rows:
        s = r["setting"]
        if s["method"] == "optimized" and s["spheres"] == 64:
            checks.append({"name": f"{s['mesh']} 64 spheres: mean <= {TARGET_MEAN}",
                           "value": r["error"], "limit": TARGET_MEAN, "passed": r["error"] <= TARGET_MEAN})
            checks.append({"name": f"{s['mesh']} 64 spheres: p95 <= {TARGET_P95}",
                           "value": r["metrics"]["p95"], "limit": TARGET_P95,
                           "passed": r["metrics"]["p95"] <= TARGET_P95})
    spheres_rows = sorted((r for r in rows if r["setting"]["method"] == "optimized"
                           and r["setting"]["mesh"] == "bunny"), key=lambda r: r["setting"]["spheres"])
    if len(spheres_rows) > 1:
        scaling.append({"name": "fit_spheres optimized (bunny)", "parameter": "spheres",
                        "sizes": [r["setting"]["spheres"] for r in spheres_rows],
                        "time_s": [r["time_s"] for r in spheres_rows],
                        "peak_mb": [None] * len(spheres_rows)})
    plot = _plot(rows, Path(__file__).resolve().parent / "plots",
                 "occluders_error.png" if mode == "full" else "occluders_error_quick.png") if rows else None
    if plot:
        notes.append(f"plot: benchmarks/plots/{plot.name} (error against sphere count)")
    return {"stage": "occluders", "title": title, "rows": rows, "tables": {"fits": _table(rows)},
            "notes": notes, "checks": checks, "scaling": scaling, "row_table": False}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true")
    args = parser.parse_args()
    result = run("full" if args.full else "quick")
    print(result["tables"]["fits"] if result.get("tables") else json.dumps(result["notes"]))
    for c in result.get("checks", []):
        print(("PASS " if c["passed"] else "FAIL ") + c["name"], f"{c['value']:.4g}")
    for n in result["notes"]:
        print("-", n)
