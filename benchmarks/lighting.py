"""Lighting benchmarks: SG mixture fit against baselines, the prefiltered chain against quadrature
of the source map (:mod:`benchmarks.lighting_chain`) and Filament's cmgen.

``python -m benchmarks.lighting [--full]`` prints a table; ``run(mode)`` returns the stage result
of :mod:`benchmarks.harness`. Quick: one map at 256x128, K in {4, 32}, a 64-base chain (under
about 40 s). Full: every map of ``../shared/data/envmaps`` at 256x128, 512x256 and 1024x512,
K in {4, 8, 16, 32, 64, 128}, both 8-level chains (sgbake light's 512 base, the bake rule's 256)
on every map at 1024x512 and on two procedural maps (a sky with a 0.5-degree sun of peak 1e5, a
studio), cmgen on the same maps, the lobe count ``sgbake bake`` picks by pixel errors per map and ``sgbake light``'s
peak memory on an 8192 x 4096 sun sky. ``SGBAKE_BENCH_LOBES=4,32`` and ``SGBAKE_BENCH_MAPS=venice`` narrow a full run.

Timings are wall seconds on whatever else the machine is running; the 2 s checks take the median
of three runs. Full mode measures the issue's checks on every map first, then the rest of the
sweep while the stage's time budget lasts (saving partial results after every step).
"""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _maps():
    env = os.environ.get("SGBAKE_SHARED_DATA")
    base = Path(env) if env else ROOT.parent / "shared" / "data"
    return sorted((base / "envmaps").glob("*.hdr"))


def _best(fn, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best


def _cmgen(path, size):
    exe = shutil.which("cmgen")
    if exe is None:
        return None, "cmgen not found (apt-get install libfilament-tools)"
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        proc = subprocess.run([exe, "-q", f"--size={size}", "-f", "exr", f"--ibl-ld={tmp}", str(path)],
                              capture_output=True, text=True, timeout=600)
        wall = time.perf_counter() - t
        files = list(Path(tmp).rglob("*.exr"))
        if proc.returncode != 0 or not files:
            return None, f"cmgen failed: {proc.stderr.strip()[:200]}"
        levels = len({f.name.split("_")[0] for f in files if f.name.startswith("m")})
        return wall, f"{len(files)} files, {levels} levels"


def run(mode: str = "quick") -> dict:
    from benchmarks.harness import Budget, partial
    from sgbake.lighting import metrics
    from sgbake.lighting.environment import load_environment, resample_latlong
    from sgbake.lighting.fit import adaptive_samples, fit_mixture, fixed_layout_fit
    from sgbake.lighting.prefilter import prefilter

    full = mode == "full"
    budget = Budget()
    previous = _previous_checks()
    maps = _maps()
    rows, checks, notes, tables, summary = [], [], [], {}, []
    if previous:
        tables["previous"] = previous
    tables.update(_hand_tables())
    if not maps:
        return {"stage": "lighting", "title": "Lighting", "rows": [],
                "notes": ["../shared/data/envmaps is absent: nothing measured"]}
    if not full:
        maps = [m for m in maps if "venice" in m.name][:1] or maps[:1]
    only = os.environ.get("SGBAKE_BENCH_MAPS")
    if only:
        maps = [m for m in maps if any(k in m.name for k in only.split(","))]
    widths = (256, 512, 1024) if full else (256,)
    lobes = (4, 8, 16, 32, 64, 128) if full else (4, 32)
    if os.environ.get("SGBAKE_BENCH_LOBES"):
        lobes = tuple(int(k) for k in os.environ["SGBAKE_BENCH_LOBES"].split(","))
    check_width = max(widths)
    sources, prepared = {}, {}

    def source(path):
        if path not in sources:
            sources[path] = load_environment(path)[0]
        return sources[path]

    def prepare(path, width):
        """Map at ``width``, its reference figures and the SH baselines (once per map and width)."""
        key = (path, width)
        if key not in prepared:
            name = path.stem.replace("_1k", "")
            img = resample_latlong(source(path), width)
            ref = metrics.reference_figures(img)
            group = f"{name} {width}x{width // 2}"
            for order in (2, 4):
                err, t = _best(lambda: metrics.sh_irradiance_error(img, order, ref), 1)
                rows.append({"setting": {"map": name, "width": width, "order": order}, "time_s": t,
                             "error": err, "error_name": "irradiance rel. RMSE",
                             "baseline": f"SH order {order}", "group": group})
            prepared[key] = (img, ref, rows[-2]["error"], adaptive_samples(img))
        return prepared[key]

    def fit_row(path, width, k):
        name = path.stem.replace("_1k", "")
        img, ref, sh2, samples = prepare(path, width)
        group = f"{name} {width}x{width // 2}"
        timed = full and k == 32 and width == 1024
        fit, t = _median(lambda: fit_mixture(img, lobes=k), 3 if timed else 1)
        e = metrics.fit_errors(img, fit, reference=ref)
        base, tb = _best(lambda: fixed_layout_fit(samples, k), 1)
        eb = metrics.fit_errors(img, base, reference=ref)
        extra = {"irradiance": e["irradiance"], "irradiance_runtime": e["irradiance_runtime"],
                 **{f"gamma_{s}": v for s, v in e["gamma"].items()}}
        rows.append({"setting": {"map": name, "width": width, "K": k}, "time_s": t,
                     "error": e["radiance"], "error_name": "radiance rel. L2", "baseline": None,
                     "group": group, "metrics": extra})
        rows.append({"setting": {"map": name, "width": width, "K": k}, "time_s": t,
                     "error": e["irradiance"], "error_name": "irradiance rel. RMSE",
                     "baseline": None, "group": group})
        rows.append({"setting": {"map": name, "width": width, "K": k}, "time_s": tb,
                     "error": eb["radiance"], "error_name": "radiance rel. L2",
                     "baseline": "fixed-layout NNLS", "group": group,
                     "metrics": {"irradiance": eb["irradiance"],
                                 "shared_sharpness": float(base.sharpness[0])}})
        summary.append((name, width, k, t, e["radiance"], eb["radiance"], e["irradiance"],
                        eb["irradiance"], sh2, e["gamma"]))
        if k == 32 and width == check_width:
            ratio = e["radiance"] / max(eb["radiance"], 1e-30)
            checks.append({"name": f"{name}: K=32 radiance error <= 0.5 x fixed layout",
                           "value": ratio, "limit": 0.5, "passed": ratio <= 0.5})
            checks.append({"name": f"{name}: K=32 irradiance rel. RMSE <= 3 % (SH2 {sh2:.4f})",
                           "value": e["irradiance"], "limit": 0.03, "passed": e["irradiance"] <= 0.03})
            if width == 1024:
                checks.append({"name": f"{name}: K=32 fit at 1024x512 <= 2 s (median of 3)", "value": t,
                               "limit": 2.0, "passed": t <= 2.0})

    chain_results = []

    def chain_rows(path, name=None, img=None, limit=0.005):
        """Both chains against source quadrature (benchmarks.lighting_chain), cmgen on the map."""
        from benchmarks import lighting_chain

        name = name or path.stem.replace("_1k", "")
        if img is None:
            img = resample_latlong(source(path), 1024 if full else 256)
        cm, note = _cmgen(path, 256)
        if cm is None:
            notes.append(f"{name}: {note}")
        else:
            rows.append({"setting": {"map": name, "base": 256}, "time_s": cm, "error": None,
                         "error_name": "chain worst level rel. RMSE vs source", "baseline": "cmgen",
                         "group": f"{name} chain vs source", "note": note})
        eta = [4096.0 / 4 ** m for m in range(8)]
        for label, errs, secs in lighting_chain.chain_rows(name, img, rows, checks, limit, cm):
            chain_results.append((name, label, eta, errs, secs))
        tables["chain"] = lighting_chain.level_table(chain_results)
        if full:
            k, secs, rec = lighting_chain.lobe_count_rows(name, img, rows, checks)
            e = rec["errors"]
            summary_k.append(f"| {name} | {k} | {secs:.2f} | {100 * e['irradiance']:.2f} | "
                             f"{100 * e['shadowed_irradiance']:.2f} | {100 * e['shadowed_irradiance_runtime']:.2f} | "
                             f"{100 * e['gamma']:.2f} | {', '.join(rec['missed']) or 'met'} |")
            tables["lobe_count"] = "\n".join(
                ["| map | K | fit s | irradiance % | shadowed % | shadowed, runtime % | Γ_L % | targets |",
                 "| --- | --- | --- | --- | --- | --- | --- | --- |"] + summary_k)

    def procedural_chains():
        from benchmarks import lighting_chain
        from sgbake.io.images import write_exr

        with tempfile.TemporaryDirectory() as tmp:
            for name, img in lighting_chain.procedural_maps(1024 if full else 256).items():
                path = Path(tmp) / (name.split()[0] + ".exr")
                write_exr(path, img, {})
                chain_rows(path, name, img, 0.01 if "sun" in name else 0.005)
                partial(_result(rows, checks, notes, tables, summary))

    # The checks first (every map: K = 32 at the largest width, the chain, cmgen), then the
    # rest of the K x width sweep while the stage's time budget lasts; partial results are saved
    # after every step, so a timeout keeps what was measured.
    done, skipped = set(), []
    summary_k = []
    procedural_chains()
    for path in maps:
        if 32 in lobes:
            fit_row(path, check_width, 32)
            done.add((path, check_width, 32))
        chain_rows(path)
        partial(_result(rows, checks, notes, tables, summary))
    if full:
        from benchmarks import lighting_chain

        lighting_chain.large_map(rows, checks, 8192)
        partial(_result(rows, checks, notes, tables, summary))
    for path in maps:
        for width in widths:
            for k in lobes:
                if (path, width, k) in done:
                    continue
                if budget.spent(0.8):
                    skipped.append(f"{path.stem} {width} K={k}")
                    continue
                fit_row(path, width, k)
                partial(_result(rows, checks, notes, tables, summary))
        prepared.clear()
    if skipped:
        notes.append(f"stopped at 80 % of the stage's time budget; not measured: {', '.join(skipped)}")
    notes.append("timings are wall seconds on a 2-core machine; the 2 s checks are medians of three runs")
    return _result(rows, checks, notes, tables, summary)


def _previous_checks():
    """The checks of the stored run this one replaces (``results/lighting.json``), as a table, so
    RESULTS.md keeps the previous figures beside the new ones."""
    import json

    path = ROOT / "benchmarks" / "results" / "lighting.json"
    try:
        doc = json.loads(path.read_text())
        old = doc["result"]["checks"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    carried = (doc["result"].get("tables") or {}).get("previous")
    if carried and "chain" in (doc["result"].get("tables") or {}):
        return carried   # a re-run of this benchmark keeps the figures from before the change
    head = f"Previous run: commit `{doc.get('commit')}`, {doc.get('date')}, {doc.get('mode')} mode."
    lines = [head, "", "| previous check | value | limit | passed |", "| --- | --- | --- | --- |"]
    lines += [f"| {c['name']} | {c['value']:.3g} | {c['limit']:g} | {'yes' if c['passed'] else '**no**'} |"
              for c in old if isinstance(c.get("value"), (int, float))]
    return "\n".join(lines)


def _hand_tables():
    """The stored result's tables measured by hand (their names say "by hand"): a re-run keeps
    them beside its own, so RESULTS.md regenerated from the stored results does not drop them."""
    import json

    path = ROOT / "benchmarks" / "results" / "lighting.json"
    try:
        tables = json.loads(path.read_text())["result"].get("tables") or {}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}
    return {k: v for k, v in tables.items() if "by hand" in k}


def _median(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, float(np.median(times))


def _result(rows, checks, notes, tables, summary):
    head = ("| map | size | K | fit s | radiance | NNLS radiance | irradiance | NNLS irr. | SH2 irr. "
            "| Γ 1/10/100/1000 |")
    lines = [head, "|" + " --- |" * 10]
    for name, w, k, t, er, eb, ei, ebi, sh2, g in sorted(summary, key=lambda r: r[:3]):
        gs = "/".join(f"{g[s]:.3f}" for s in g)
        lines.append(f"| {name} | {w} | {k} | {t:.2f} | {er:.4f} | {eb:.4f} | {ei:.4f} | {ebi:.4f} "
                     f"| {sh2:.4f} | {gs} |")
    tables = dict(tables, fit="\n".join(lines))
    return {"stage": "lighting", "title": "Lighting: SG fit and prefiltered chain", "rows": list(rows),
            "tables": tables, "notes": list(notes), "checks": list(checks)}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    res = run("full" if "--full" in argv else "quick")
    for table in res["tables"].values():
        print(table)
    print()
    print("| chain row | time s | error |")
    print("| --- | --- | --- |")
    for r in res["rows"]:
        if "chain" in r.get("group", ""):
            err = "-" if r["error"] is None else f"{r['error']:.2e}"
            print(f"| {r['setting']} {r.get('baseline') or ''} | {r['time_s']:.2f} | {err} |")
    print()
    for c in res["checks"]:
        print(f"{'PASS' if c['passed'] else 'FAIL'}  {c['name']}: {c['value']:.4g} (limit {c['limit']})")
    for n in res["notes"]:
        print("note:", n)


if __name__ == "__main__":
    main()
