"""BRDF lobe LUT: build time against resolution and J, and accuracy against quadrature.

    python -m benchmarks.brdf [--full | --j3 | --forms]

Accuracy (issue #4, item 5; definitions in :mod:`sgbake.brdf.accuracy`): for GGX with F = 1, the
error of ``Σ_j ∫ G_j L`` against ``∫ rho_s cos L`` for single-SG lights (sharpness 1 to 1e4;
divided by the exact response to the same light at the mirror direction, maximised over light
directions) and for the shared environment maps (plain relative error of the reflected luminance,
maximised over surface orientations), tabulated by roughness, theta_o and J, for both variants.
The evaluation points are off the LUT's nodes, so the tables include interpolation.

Quick mode (about 40 s on the loaded 2-core machine): 16 x 16 LUTs, J = 1 and 3, a few settings.
Full mode: 64 x 64 LUTs, J = 1..4, both variants, every table. Timings are wall seconds under
whatever else the machine runs, with the CPU seconds of this process beside them.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _envmaps(limit=None, height=64):
    from sgbake.brdf.accuracy import downsample
    from sgbake.io.images import read_image

    data = ROOT.parent / "shared" / "data" / "envmaps"
    paths = sorted(data.glob("*.hdr")) if data.is_dir() else []
    if limit is not None:
        paths = paths[:limit]
    out = {}
    for p in paths:
        pixels, _ = read_image(p, channels=3)
        out[p.stem] = downsample(pixels, height)
    return out


def _build(model, lobes, res, variant):
    from sgbake.brdf import build_lut

    t, c = time.perf_counter(), time.process_time()
    lut = build_lut(model, lobes, res, variant)
    return lut, time.perf_counter() - t, time.process_time() - c


def _table(title, rows, cols, cell):
    head = "| " + title + " | " + " | ".join(cols) + " |"
    sep = "| --- |" + " --- |" * len(cols)
    lines = [head, sep]
    for r in rows:
        lines.append("| " + r + " | " + " | ".join(cell(r, c) for c in cols) + " |")
    return "\n".join(lines)


def split_sum_response(cos_o, roughness, light_axis, light_sharpness, n_azimuth=96):
    """The split-sum baseline (Karis 2013) under a unit SG light: the light prefiltered with the
    GGX lobe as at normal incidence (``n = v = r``, weight ``D(h) (r.w)``, normalised) at the
    mirror direction, times the exact directional albedo ``∫ rho_s cos`` (the DFG term, F = 1).
    Both integrals by quadrature (:func:`sgbake.testing.integrate_sphere`): the best split sum
    can do with exact tables. Runtime cost: one prefiltered read and one DFG read, no lobes."""
    from sgbake import sg
    from sgbake.brdf import models
    from sgbake.brdf.accuracy import N, _frame, brdf_sharpness
    from sgbake.testing import integrate_sphere

    wo, r = _frame(cos_o)
    alpha = float(models.alpha_from_roughness(roughness))
    eta_b = brdf_sharpness(roughness, 1.0)

    def kernel(w):
        h = w + r[None]
        h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-300)
        return models.d_ggx(h @ r, alpha) * np.maximum(w @ r, 0.0)

    light_axis = np.asarray(light_axis, float)
    frame, sharp = (light_axis, light_sharpness) if light_sharpness >= eta_b else (r, eta_b)
    num = integrate_sphere(lambda w: kernel(w) * sg.evaluate(w, light_axis, light_sharpness, 1.0), frame, sharp,
                           n_azimuth=n_azimuth)
    den = integrate_sphere(kernel, r, eta_b, n_azimuth=n_azimuth)
    albedo = integrate_sphere(lambda w: models.ggx(w, wo, N, roughness) * np.maximum(w[:, 2], 0.0), r,
                              brdf_sharpness(roughness, cos_o), n_azimuth=n_azimuth)
    return float(num / den * albedo)


#: Runtime cost per shaded point of each form (shade.glsl's sgShadeSpecular): per lobe one
#: bilinear table read (4 texelFetch), one prefiltered-chain lookup (sgPrefilteredBlend) and one
#: visibility read; the exact-cosine lobes add ALU only (Tokuyoshi's fit: 2 erfc, 2 exp).
#: The split-sum baseline: one prefiltered read and one DFG read, no lobes.
def _cost(variant, lobes):
    if variant == "split-sum":
        return "2 reads (prefiltered + DFG), 0 lobes"
    return f"{lobes} lobes: {4 * lobes} texelFetch + {lobes} chain lookups + {lobes} visibility reads"


def run_forms() -> dict:
    """The lobe forms of docs/decisions/150-brdf-exact-cosine-lobes.md: GGX (F = 1) SG-light
    error (largest over sharpness 1..1e4 and the light directions of sgbake.brdf.accuracy) of
    in-plane cosine-weighted J = 3, 4 and exact-cosine J = 3, 4, 6 tables at the bake's 32 x 32,
    the split-sum baseline, and half the in-plane floor, each with its runtime cost."""
    from benchmarks.harness import partial
    from sgbake.brdf import accuracy as acc

    res = (32, 32)
    rough_list = (0.1, 0.25, 0.5, 0.7, 1.0)
    theta_list = (0.0, 30.0, 60.0, 80.0)
    sharp_list = (1.0, 10.0, 100.0, 1e3, 1e4)
    forms = [("cosine-weighted", 3), ("cosine-weighted", 4), ("exact-cosine", 3), ("exact-cosine", 4),
             ("exact-cosine", 6)]
    rows, tables, notes, checks = [], {}, [], []

    def result():
        return {"stage": "brdf", "title": "BRDF lobe forms (GGX, F = 1)", "rows": list(rows),
                "tables": dict(tables), "notes": list(notes), "scaling": [], "checks": list(checks),
                "pareto": False, "row_table": False}

    luts = {}
    for variant, j in forms:
        lut, wall, cpu = _build("ggx", j, res, variant)
        luts[(variant, j)] = lut
        rows.append({"setting": {"J": j, "resolution": f"{res[0]}x{res[1]}", "variant": variant},
                     "time_s": wall, "error": float(np.median(lut.fit_error)), "error_name": "median fit rel. L2",
                     "baseline": None, "group": "LUT build", "metrics": {"cpu_s": cpu}})
        partial(result())
    keys = list(luts)
    worst = {k: {} for k in keys + [("split-sum", 0)]}
    for rough in rough_list:
        for theta in theta_list:
            c = max(math.cos(math.radians(theta)), 0.0)
            for eta in sharp_list:
                dirs = acc.light_directions(c, rough, eta)
                exact = np.array([acc.exact_sg_response("ggx", c, rough, d, eta) for d in dirs])
                ref = exact[0] if exact[0] > 0 else max(exact.max(), 1e-300)
                for k in keys:
                    approx = np.array([acc.lut_sg_response(luts[k], c, rough, d, eta) for d in dirs])
                    e = float(np.max(np.abs(approx - exact)) / ref)
                    worst[k][(rough, theta)] = max(worst[k].get((rough, theta), 0.0), e)
                approx = np.array([split_sum_response(c, rough, d, eta) for d in dirs])
                e = float(np.max(np.abs(approx - exact)) / ref)
                worst[("split-sum", 0)][(rough, theta)] = max(worst[("split-sum", 0)].get((rough, theta), 0.0), e)
        partial(result())
    floor = {(r, t): acc.in_plane_floor("ggx", math.cos(math.radians(t)), r) for r in rough_list for t in theta_list}
    for k in keys + [("split-sum", 0)]:
        name = "split-sum (DFG) baseline" if k[0] == "split-sum" else f"{k[0]} J={k[1]}"
        tables[f"SG lights, {name} [{_cost(*k)}]: max error (%) over sharpness 1..1e4"] = _table(
            "roughness \\ theta_o", [f"{r:g}" for r in rough_list], [f"{t:g}" for t in theta_list],
            lambda r, t, k=k: f"{100 * worst[k][(float(r), float(t))]:.1f}")
        for (rough, theta), e in worst[k].items():
            rows.append({"setting": {"J": k[1], "variant": k[0], "roughness": rough, "theta_o": theta},
                         "time_s": None, "error": e, "error_name": "SG light rel. error", "baseline": None,
                         "group": "accuracy"})
    tables["Half the in-plane floor (%), the target at theta_o = 80 and roughness 1"] = _table(
        "roughness \\ theta_o", [f"{r:g}" for r in rough_list], [f"{t:g}" for t in theta_list],
        lambda r, t: f"{50 * floor[(float(r), float(t))]:.1f}")
    for k in keys:
        core = max(v for (r, t), v in worst[k].items() if 0.1 <= r <= 0.7 and t <= 60)
        edge = all(v <= 0.5 * floor[(1.0, t)] for (r, t), v in worst[k].items() if t == 80 or r == 1.0)
        checks.append({"name": f"{k[0]} J={k[1]}: <= 3 % for roughness 0.1-0.7, theta_o <= 60", "value": core,
                       "limit": 0.03, "passed": core <= 0.03})
        checks.append({"name": f"{k[0]} J={k[1]}: theta_o 80 and roughness 1 within half the roughness-1 floor",
                       "value": float(edge), "limit": 1.0, "passed": edge})
    notes.append("32 x 32 tables (the bake's size); evaluation points off the nodes (bilinear "
                 "interpolation included). Build times: wall seconds on the shared 2-core machine.")
    return result()


def run_slices(cases=((1.0, 0.0), (1.0, 30.0), (1.0, 60.0), (1.0, 80.0), (0.7, 60.0), (0.5, 60.0),
                       (0.25, 60.0), (0.1, 60.0), (0.4, 80.0)),
               forms=(("cosine-weighted", 3), ("cosine-weighted", 4), ("exact-cosine", 3), ("exact-cosine", 4),
                      ("exact-cosine", 6))) -> dict:
    """Per-node fits (no table, no interpolation) of each form at ``(roughness, theta_o)``
    ``cases``: the largest SG-light error over sharpness 1..1e4 (decision 150's table)."""
    from sgbake import sg
    from sgbake.brdf import accuracy as acc
    from sgbake.brdf import fit

    n = np.array([0.0, 0.0, 1.0])
    lines = ["| roughness / theta_o | " + " | ".join(f"{v} J={j}" for v, j in forms) + " |",
             "| --- |" + " --- |" * len(forms)]
    rows = []
    for rough, theta in cases:
        c = max(math.cos(math.radians(theta)), 0.01)
        cells = []
        for variant, j in forms:
            t = time.perf_counter()
            res = fit.fit_slice("ggx", c, rough, j, variant)
            wall = time.perf_counter() - t
            phi = math.acos(c) + res.delta
            axes = np.stack([-np.sin(phi), np.zeros_like(phi), np.cos(phi)], axis=-1)
            worst = 0.0
            for eta in (1.0, 10.0, 100.0, 1e3, 1e4):
                dirs = acc.light_directions(c, rough, eta)
                exact = np.array([acc.exact_sg_response("ggx", c, rough, d, eta) for d in dirs])
                args = (axes[:, None], res.sharpness[:, None], (res.a + res.b)[:, None], dirs[None],
                        np.full((1, len(dirs)), eta), np.ones((1, len(dirs))))
                if variant == "exact-cosine":
                    pa, ps, pm = sg.product(*args)
                    approx = sg.irradiance_tokuyoshi(pa, ps, pm, n).sum(0)
                else:
                    approx = sg.inner_product(*args).sum(0)
                worst = max(worst, float(np.max(np.abs(approx - exact)) / exact[0]))
            cells.append(f"{100 * worst:.1f}")
            rows.append({"setting": {"J": j, "variant": variant, "roughness": rough, "theta_o": theta},
                         "time_s": wall, "error": worst, "error_name": "SG light rel. error (at the node)",
                         "baseline": None, "group": "slices"})
        lines.append(f"| {rough:g} / {theta:g} | " + " | ".join(cells) + " |")
    return {"stage": "brdf", "title": "BRDF lobe forms at the nodes (GGX, F = 1)", "rows": rows,
            "tables": {"SG lights at the nodes: max error (%) over sharpness 1..1e4": "\n".join(lines)},
            "notes": [], "scaling": [], "checks": [], "pareto": False, "row_table": False}


def run(mode: str = "quick") -> dict:
    from benchmarks.harness import Budget, partial
    from sgbake.brdf import accuracy as acc

    budget = Budget()

    j3 = mode == "j3"
    full = mode in ("full", "j3")
    res = (64, 64) if full else (16, 16)
    js = (3,) if j3 else ((3, 1, 2, 4) if full else (1, 3))  # J = 3 (the check) first
    variants = ("cosine-weighted",) if j3 else ("cosine-weighted", "exact-cosine", "seed")
    rough_list = (0.1, 0.25, 0.5, 0.75, 1.0) if full else (0.1, 0.5)
    theta_list = (0.0, 30.0, 60.0, 80.0, 85.0) if full else (30.0, 80.0)
    sharp_list = (1.0, 10.0, 100.0, 1e3, 1e4) if full else (10.0, 1e3)
    rows, checks, notes, tables = [], [], [], {}
    scaling = []

    def result():
        return {"stage": "brdf", "title": "BRDF lobe LUT (GGX, F = 1)", "rows": list(rows),
                "tables": dict(tables), "notes": list(notes), "scaling": scaling,
                "checks": list(checks), "pareto": False, "row_table": False}

    # Partial results are saved after each step; past 40 % of the stage's budget no more LUTs are
    # built and past 85 % no more maps are measured (both said in the notes), so a full run ends
    # with a report instead of a timeout.
    luts = {}
    for variant in variants:
        for j in js:
            if not full and variant != "cosine-weighted" and j != 3:
                continue
            if luts and budget.spent(0.4):
                notes.append(f"time budget: the {variant} J={j} LUT was not built")
                continue
            lut, wall, cpu = _build("ggx", j, res, variant)
            luts[(variant, j)] = lut
            rows.append({"setting": {"J": j, "resolution": f"{res[0]}x{res[1]}", "variant": variant},
                         "time_s": wall, "error": float(np.median(lut.fit_error)),
                         "error_name": "median fit rel. L2", "baseline": None,
                         "group": "LUT build", "metrics": {"cpu_s": cpu, "max_fit_error": float(lut.fit_error.max())}})
            if full and variant == "cosine-weighted" and j == 3:
                checks.append({"name": "64x64 J=3 LUT builds in <= 30 s", "value": wall, "limit": 30.0,
                               "passed": wall <= 30.0})
            partial(result())
    # build time against resolution (J = 3)
    scaling_sizes = (64,) if j3 else ((8, 16, 32, 64) if full else (8, 16))
    times = []
    for n in scaling_sizes:
        if (n, n) == res and ("cosine-weighted", 3) in luts:
            times.append(next(r["time_s"] for r in rows if r["setting"] == {"J": 3, "resolution": f"{n}x{n}",
                                                                             "variant": "cosine-weighted"}))
            continue
        _, wall, _ = _build("ggx", 3, (n, n), "cosine-weighted")
        times.append(wall)
    scaling[:] = [{"name": "build_lut J=3", "parameter": "nodes per axis", "sizes": list(scaling_sizes),
                   "time_s": times, "peak_mb": [None] * len(times)}]

    keys = list(luts)
    labels = [f"{v[:4]} J={j}" for v, j in keys]
    # SG lights
    sg_err = {}
    for rough in rough_list:
        for theta in theta_list:
            c = math.cos(math.radians(theta))
            for eta in sharp_list:
                errs = acc.sg_light_errors([luts[k] for k in keys], "ggx", c, rough, eta)
                for k, e in zip(keys, errs):
                    sg_err[(k, rough, theta, eta)] = e
    for k, lab in zip(keys, labels):
        worst = {}
        for rough in rough_list:
            for theta in theta_list:
                worst[(rough, theta)] = max(sg_err[(k, rough, theta, eta)] for eta in sharp_list)
        tables[f"SG lights, {lab}: max error (%) over sharpness {', '.join(f'{e:g}' for e in sharp_list)}"] = _table(
            "roughness \\ theta_o", [f"{r:g}" for r in rough_list], [f"{t:g}" for t in theta_list],
            lambda r, t: f"{100 * worst[(float(r), float(t))]:.1f}")
        for (rough, theta), e in worst.items():
            rows.append({"setting": {"J": k[1], "variant": k[0], "roughness": rough, "theta_o": theta},
                         "time_s": None, "error": e, "error_name": "SG light rel. error", "baseline": None,
                         "group": "accuracy"})
    # the floor under that measure for any in-plane lobe set (sgbake.brdf.accuracy.in_plane_floor)
    floor = {(r, t): acc.in_plane_floor("ggx", math.cos(math.radians(t)), r) for r in rough_list for t in theta_list}
    tables["Floor of the SG-light error (%) for ANY lobe set with in-plane axes (any J; sharp-light limit)"] = _table(
        "roughness \\ theta_o", [f"{r:g}" for r in rough_list], [f"{t:g}" for t in theta_list],
        lambda r, t: f"{100 * floor[(float(r), float(t))]:.1f}")
    notes.append("floor: half the largest gap between rho cos and its convex minorant on great circles through "
                 "+-y, over f(mirror); every in-plane SG sum is convex in cos t there (proof in "
                 "sgbake.brdf.accuracy.in_plane_floor). Where it exceeds 3 % no J meets the 3 % target.")
    # per-sharpness detail for J = 3 (cosine-weighted)
    if ("cosine-weighted", 3) in luts:
        k = ("cosine-weighted", 3)
        for rough in rough_list:
            tables[f"SG lights, cosine-weighted J=3, roughness {rough:g}: error (%) by light sharpness"] = _table(
                "sharpness \\ theta_o", [f"{e:g}" for e in sharp_list], [f"{t:g}" for t in theta_list],
                lambda e, t: f"{100 * sg_err[(k, rough, float(t), float(e))]:.1f}")
    partial(result())
    # environment maps
    maps = _envmaps(None if full else 2, height=64)
    if maps:
        env_err = {}
        for name, pixels in list(maps.items()):
            if env_err and budget.spent(0.85):
                notes.append(f"time budget: map {name} not measured")
                del maps[name]
                continue
            for rough in rough_list:
                for theta in theta_list:
                    c = math.cos(math.radians(theta))
                    for horizon in ((False, True) if full and not j3 else (True,)):
                        errs = acc.envmap_errors([luts[k] for k in keys], "ggx", pixels, c, rough,
                                                 orientations=2, horizon=horizon)
                        for k, e in zip(keys, errs):
                            env_err[(k, name, rough, theta, horizon)] = e
        for k, lab in zip(keys, labels):
            for horizon, hname in (((False, "raw lobes"),) if full and not j3 else ()) + ((True, "lobes x horizon"),):
                for stat, fn in (("max", max), ("median", lambda v: float(np.median(list(v))))):
                    if not horizon and stat == "median":
                        continue
                    tables[f"Environment maps ({len(maps)}), {lab}, {hname}: {stat} rel. error (%) over maps"] = _table(
                        "roughness \\ theta_o", [f"{r:g}" for r in rough_list], [f"{t:g}" for t in theta_list],
                        lambda r, t, fn=fn, horizon=horizon: f"{100 * fn([env_err[(k, n, float(r), float(t), horizon)] for n in maps]):.1f}")
        if ("cosine-weighted", 3) in luts:
            k = ("cosine-weighted", 3)
            tables["Environment maps, cosine-weighted J=3, lobes x horizon, per map: max over roughness >= 0.1, theta_o <= 60 (%)"] = (
                "| map | error |\n| --- | --- |\n" + "\n".join(
                    f"| {n} | {100 * max(env_err[(k, n, r, t, True)] for r in rough_list for t in theta_list if t <= 60):.1f} |"
                    for n in maps))
    else:
        notes.append("../shared/data/envmaps is absent: no environment-map table")
    # interpolation: lobes interpolated at cell midpoints against a direct fit there
    if ("cosine-weighted", 3) in luts:
        interp = acc.interpolation_error(luts[("cosine-weighted", 3)], "ggx")
        lines = ["| cos theta_o | roughness | interpolated rel. L2 | direct fit rel. L2 |", "| --- | --- | --- | --- |"]
        for (c, r), (a, b) in sorted(interp.items()):
            lines.append(f"| {c:.3f} | {r:.3f} | {a:.3f} | {b:.3f} |")
        tables["Interpolation (cosine-weighted J=3): lobe-sum error at cell midpoints"] = "\n".join(lines)
    # the done-when accuracy check: J = 3 GGX, roughness >= 0.1, theta_o <= 80
    if ("cosine-weighted", 3) in luts:
        k = ("cosine-weighted", 3)
        worst = max(v for (kk, r, t, e), v in sg_err.items() if kk == k and r >= 0.1 and t <= 80)
        checks.append({"name": "J=3 GGX SG-light error <= 3 % (roughness >= 0.1, theta_o <= 80)",
                       "value": worst, "limit": 0.03, "passed": worst <= 0.03})
        feasible = [(v, r, t) for (kk, r, t, e), v in sg_err.items()
                    if kk == k and r >= 0.1 and t <= 80 and floor[(r, t)] < 0.01]
        if feasible:
            v, r, t = max(feasible)
            over = [f"{r:g}/{t:g}" for (r, t), f in sorted(floor.items()) if f > 0.03 and t <= 80]
            notes.append(f"J=3 worst SG-light error where the in-plane floor is under 1 %: {100 * v:.1f} % "
                         f"(roughness {r:g}, theta_o {t:g}); the floor exceeds 3 % (roughness/theta_o) at "
                         + (", ".join(over) if over else "no cell of this grid"))
    notes.append("Errors are fractions of the exact response (see sgbake.brdf.accuracy); timings are wall "
                 "seconds on a shared 2-core machine (cpu_s: the parent process only; the rows run in 2 workers).")
    return result()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--forms", action="store_true",
                        help="the lobe forms against each other and the split-sum baseline (decision 150)")
    parser.add_argument("--slices", action="store_true",
                        help="the forms fitted at single nodes (decision 150's table, a few minutes)")
    parser.add_argument("--j3", action="store_true",
                        help="the full tables for the cosine-weighted J = 3 LUT only (about 10 minutes)")
    args = parser.parse_args(argv)
    t = time.perf_counter()
    if args.slices:
        result = run_slices()
    elif args.forms:
        result = run_forms()
    else:
        result = run("j3" if args.j3 else ("full" if args.full else "quick"))
    for row in result["rows"]:
        if row["group"] == "LUT build":
            print(f"build {row['setting']}: {row['time_s']:.2f} s wall, {row['metrics']['cpu_s']:.2f} s cpu, "
                  f"median fit error {row['error']:.3f}")
    for s in result["scaling"]:
        print(f"{s['name']}: " + ", ".join(f"{n}^2 {t:.2f} s" for n, t in zip(s["sizes"], s["time_s"])))
    for name, table in result["tables"].items():
        print(f"\n### {name}\n\n{table}")
    for c in result["checks"]:
        print(f"check {c['name']}: {c['value']:.4g} (limit {c['limit']}) {'PASS' if c['passed'] else 'FAIL'}")
    for n in result["notes"]:
        print(f"note: {n}")
    print(f"total {time.perf_counter() - t:.1f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
