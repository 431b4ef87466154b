"""Lighting benchmark, chain part: every level of the prefiltered chain against quadrature of the
*source* map (:mod:`sgbake.lighting.chain_error`), on the shared maps, a procedural clear sky
with a 0.5-degree sun of peak 1e5 and a procedural studio; the lobe count ``sgbake bake``
chooses by pixel errors and its fit time; and, in full mode, the peak memory of ``sgbake light``
and of the bake's lighting task on an 8192 x 4096 sun sky (measured with ``/usr/bin/time -v``). Called by :mod:`benchmarks.lighting`.
"""

from __future__ import annotations

from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: The chains compared: ``sgbake light``'s (four texels per lobe width, base 512) and the rule
#: ``sgbake bake``'s ladder keeps (two texels per width, base 256), both with the 8 levels
#: 4096 .. 0.25.
CHAINS = {"light 512 (4 texels/width)": 512, "bake rule 256 (2 texels/width)": 256}


def procedural_maps(width=1024):
    from sgbake.scene.procedural import studio_map, sun_sky_map

    return {"sun sky 0.5deg 1e5": sun_sky_map(width),
            "studio (procedural)": studio_map(width, width // 2).astype(np.float32)}


def chain_rows(name, img, rows, checks, limit, cm_seconds=None):
    """Rows of both chains of ``img`` against source quadrature; checks for the light chain."""
    from sgbake.lighting.chain_error import chain_source_errors, worst_level_error
    from sgbake.lighting.prefilter import default_level_sharpness, prefilter

    eta = default_level_sharpness(256, 8)
    for label, base in CHAINS.items():
        t = time.perf_counter()
        chain = prefilter(img, eta, base)
        seconds = time.perf_counter() - t
        errs = chain_source_errors(img, chain)
        for r in errs:
            rows.append({"setting": {"map": name, "chain": label, "sharpness": r["sharpness"], "size": r["size"]},
                         "time_s": None, "error": max(r["sphere"]["rmse"], r["peak"]["rmse"]),
                         "error_name": "chain level rel. RMSE vs source quadrature", "baseline": None,
                         "group": f"{name} chain vs source",
                         "metrics": {"sphere_rmse": r["sphere"]["rmse"], "peak_rmse": r["peak"]["rmse"],
                                     "sphere_bias": r["sphere"]["bias"], "peak_median_bias": r["peak"]["median_bias"]}})
        worst = worst_level_error(errs)
        rows.append({"setting": {"map": name, "chain": label}, "time_s": seconds, "error": worst,
                     "error_name": "chain worst level rel. RMSE vs source", "baseline": None,
                     "group": f"{name} chain vs source"})
        if base == 512:
            checks.append({"name": f"{name}: every level <= {limit:.1%} rel. RMSE vs source quadrature",
                           "value": worst, "limit": limit, "passed": worst <= limit})
        if cm_seconds is not None:
            # the target is the chain that meets the 0.5 %, sgbake light's base 512 (four times
            # cmgen's texels), against cmgen --size=256 (prefilter alone; file to file, with the
            # map's read and the EXR's write: python -m benchmarks.lighting_chain --speed)
            checks.append({"name": f"{name}: {label} chain >= 5x faster than cmgen 256"
                                   f"{' (reported)' if base != 512 else ''}",
                           "value": cm_seconds / seconds, "limit": 5.0,
                           "passed": cm_seconds / seconds >= 5.0 or base != 512})
        yield label, errs, seconds


def level_table(results):
    """Markdown: worst of the two direction sets per level, in %."""
    lines = ["| map | chain | s | " + " | ".join(f"η {e:g}" for e in results[0][2]) + " |",
             "|" + " --- |" * (3 + len(results[0][2]))]
    for name, label, eta, errs, seconds in results:
        cells = " | ".join(f"{100 * max(r['sphere']['rmse'], r['peak']['rmse']):.2f}" for r in errs)
        lines.append(f"| {name} | {label} | {seconds:.2f} | {cells} |")
    return "\n".join(lines)


def lobe_count_rows(name, img, rows, checks, gamma_sharpness=None):
    """``sgbake bake``'s default lobe count (pixel errors, :func:`sgbake.lighting.select.select_lobes`,
    Γ_L included as for a scene with a specular material): the K chosen, its fit seconds, the
    errors reached and the miss. Returns ``(K kept, fit seconds, record)``."""
    import os

    from sgbake.lighting import select
    from sgbake.lighting.fit import DEAD_LOBE

    gamma = select.GAMMA_SHARPNESS if gamma_sharpness is None else gamma_sharpness
    load = os.getloadavg()[0]
    fit, record = select.select_lobes(img, gamma_sharpness=gamma)
    seconds = record["fit_seconds"]
    peak = np.max(fit.amplitude, axis=1)
    e = record["errors"]
    rows.append({"setting": {"map": name, "rule": "pixel errors", "ladder": list(select.LADDER)}, "time_s": seconds,
                 "error": max(e[n] / t for n, t in record["targets"].items()),
                 "error_name": "lobe count: worst error / target", "baseline": None, "group": f"{name} lobe count",
                 "metrics": {"K": fit.lobes, "K_asked": record["lobes"], "missed": record["missed"],
                             "irradiance": e["irradiance"], "shadowed_irradiance": e["shadowed_irradiance"],
                             "shadowed_irradiance_runtime": e["shadowed_irradiance_runtime"], "gamma": e["gamma"],
                             "reference_s": record["reference_seconds"], "load": load,
                             "smallest_amplitude_ratio": float(peak.min() / peak.max())}})
    checks.append({"name": f"{name}: the pixel-error lobe count fits within 5 s (K = {fit.lobes}"
                           f"{', ' + ', '.join(record['missed']) + ' missed and reported' if record['missed'] else ''};"
                           f" load {load:.1f})",
                   "value": seconds, "limit": 5.0, "passed": seconds <= 5.0})
    checks.append({"name": f"{name}: no lobe below {DEAD_LOBE:g} of the largest amplitude",
                   "value": float(peak.min() / peak.max()), "limit": DEAD_LOBE,
                   "passed": float(peak.min() / peak.max()) >= DEAD_LOBE})
    return fit.lobes, seconds, record


def large_map(rows, checks, width=8192):
    """``sgbake light`` (default settings) on a procedural ``width`` sun sky: peak RSS and timings."""
    import json

    with tempfile.TemporaryDirectory() as tmp:
        env = Path(tmp) / f"sunsky{width}.exr"
        gen = ("import sys; from sgbake.scene.procedural import sun_sky_map; from sgbake.io.images import write_exr; "
               f"write_exr(sys.argv[1], sun_sky_map({int(width)}), {{}})")
        subprocess.run([sys.executable, "-c", gen, str(env)], check=True, cwd=ROOT)
        cmd = ["/usr/bin/time", "-v", str(Path(sys.executable).parent / "sgbake"), "light", str(env),
               "-o", str(Path(tmp) / "out"), "--json", "-q"]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)
        peak_gb = int(rss.group(1)) / 1024 ** 2 if rss else float("nan")
        doc = json.loads(proc.stdout) if proc.returncode == 0 else {"timings": {}}
        # the bake's lighting task on the same map (the pixel-error lobe count, Γ_L included)
        task = ("import sys, json, time; from sgbake.lighting.params import LightingParams; "
                "from sgbake.scene.tasks import run_lighting; t = time.perf_counter(); "
                "r = run_lighting('0' * 64, LightingParams(pixel=True, gamma_sharpness=(1.0, 10.0)), sys.argv[1], "
                "sys.argv[2]); print(json.dumps({'seconds': time.perf_counter() - t, 'lobes': len(r['sharpness']), "
                "'fit_s': r['selection']['fit_seconds'], 'missed': r['selection']['missed']}))")
        bake = subprocess.run(["/usr/bin/time", "-v", sys.executable, "-c", task, str(env), str(Path(tmp) / "cache")],
                              capture_output=True, text=True, cwd=ROOT)
        rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", bake.stderr)
        bake_gb = int(rss.group(1)) / 1024 ** 2 if rss else float("nan")
        bake_doc = json.loads(bake.stdout.strip().splitlines()[-1]) if bake.returncode == 0 else {}
    rows.append({"setting": {"map": f"sun sky {width}x{width // 2}", "command": "sgbake bake lighting task"},
                 "time_s": bake_doc.get("seconds"), "error": None, "error_name": "large map", "baseline": None,
                 "group": "large map", "metrics": {"peak_rss_gb": bake_gb, **bake_doc}})
    checks.append({"name": f"sgbake bake's lighting task on a {width}x{width // 2} map: peak RSS <= 2 GB",
                   "value": bake_gb, "limit": 2.0, "passed": bake.returncode == 0 and bake_gb <= 2.0})
    tm = doc.get("timings", {})
    rows.append({"setting": {"map": f"sun sky {width}x{width // 2}", "command": "sgbake light"},
                 "time_s": tm.get("total"), "error": None, "error_name": "large map", "baseline": None,
                 "group": "large map", "metrics": {"peak_rss_gb": peak_gb, **{f"{k}_s": v for k, v in tm.items()}}})
    checks.append({"name": f"sgbake light on a {width}x{width // 2} map: peak RSS <= 2 GB", "value": peak_gb,
                   "limit": 2.0, "passed": proc.returncode == 0 and peak_gb <= 2.0})
    if "errors" in tm and "fit" in tm:
        checks.append({"name": f"{width}x{width // 2}: error report costs less than the fit", "value": tm["errors"] / tm["fit"],
                       "limit": 1.0, "passed": tm["errors"] < tm["fit"]})
    return peak_gb, tm


def _cmgen_seconds(path, size=256):
    """Wall seconds of ``cmgen -q --size=S -f exr --ibl-ld`` on ``path`` (Filament's prefiltered
    radiance: 5 levels of 6 half-float PIZ EXR faces at 256, on all the machine's cores), or None."""
    import shutil

    exe = shutil.which("cmgen")
    if exe is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        proc = subprocess.run([exe, "-q", f"--size={size}", "-f", "exr", f"--ibl-ld={tmp}", str(path)],
                              capture_output=True, text=True, timeout=900)
        seconds = time.perf_counter() - t
        return seconds if proc.returncode == 0 and any(Path(tmp).rglob("*.exr")) else None


def _sgbake_chain_seconds(path, base=512):
    """``sgbake light``'s default chain of ``path`` in this process: ``(prefilter s, file to file s)``,
    the second with reading the map and writing the chain's EXR (the work cmgen's wall time holds)."""
    from sgbake.lighting.chain import write_prefiltered
    from sgbake.lighting.environment import load_environment
    from sgbake.lighting.params import ChainParams
    from sgbake.lighting.prefilter import prefilter

    eta = ChainParams.from_spacing(base_size=base).sharpness
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        img = load_environment(path)[0]
        t1 = time.perf_counter()
        chain = prefilter(img, eta, base)
        t2 = time.perf_counter()
        write_prefiltered(Path(tmp) / "chain.exr", chain, source=str(path))
        t3 = time.perf_counter()
    return t2 - t1, t3 - t0


def chain_speed(paths, rounds=3):
    """Interleaved rounds (the order of cmgen and sgbake alternates by round) of cmgen 256 and
    ``sgbake light``'s chain (base 512, 8 levels) on every map; per map the medians, their ratios
    and the load averages seen. Returns a list of dicts."""
    import os

    from sgbake.lighting.prefilter import prefilter

    prefilter(np.ones((32, 64, 3), np.float32), [16.0, 4.0], 16)  # compiled kernels loaded before timing
    samples = {Path(p).stem.replace("_1k", ""): {"cmgen": [], "chain": [], "file": [], "load": []} for p in paths}
    for r in range(rounds):
        for path in paths:
            s = samples[Path(path).stem.replace("_1k", "")]
            s["load"].append(os.getloadavg()[0])
            for step in (("cmgen", "sgbake") if r % 2 == 0 else ("sgbake", "cmgen")):
                if step == "cmgen":
                    s["cmgen"].append(_cmgen_seconds(path))
                else:
                    chain, whole = _sgbake_chain_seconds(path)
                    s["chain"].append(chain)
                    s["file"].append(whole)
    out = []
    for name, s in samples.items():
        cm = [v for v in s["cmgen"] if v is not None]
        med = {k: float(np.median(v)) for k, v in (("cmgen", cm), ("chain", s["chain"]), ("file", s["file"])) if v}
        ratios = [c / x for c, x in zip(s["cmgen"], s["chain"]) if c is not None]
        out.append({"map": name, **med, "ratio": med["cmgen"] / med["chain"] if cm else None,
                    "ratio_file": med["cmgen"] / med["file"] if cm else None,
                    "ratio_min": float(min(ratios)) if ratios else None, "load": (min(s["load"]), max(s["load"]))})
    return out


def speed_table(results):
    lines = ["| map | cmgen 256 s | sgbake chain s | ratio | file to file s | ratio (file) | worst round's ratio | load |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        lines.append(f"| {r['map']} | {r['cmgen']:.2f} | {r['chain']:.2f} | {r['ratio']:.2f} | {r['file']:.2f} | "
                     f"{r['ratio_file']:.2f} | {r['ratio_min']:.2f} | {r['load'][0]:.1f}-{r['load'][1]:.1f} |")
    return "\n".join(lines)


def main(argv=None):
    """``python -m benchmarks.lighting_chain --speed [--rounds N] [MAP ...]``: the chain against
    cmgen, interleaved (every shared map and the procedural sun sky unless maps are named)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m benchmarks.lighting_chain")
    parser.add_argument("--speed", action="store_true", help="sgbake light's chain against cmgen 256")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("maps", nargs="*")
    args = parser.parse_args(argv)
    if args.speed:
        from benchmarks.lighting import _maps

        paths = [Path(p) for p in args.maps] or _maps()
        with tempfile.TemporaryDirectory() as tmp:
            if not args.maps:
                from sgbake.io.images import write_exr

                sun = Path(tmp) / "sun_sky_procedural.exr"
                write_exr(sun, procedural_maps()["sun sky 0.5deg 1e5"], {})
                paths = paths + [sun]
            print(speed_table(chain_speed(paths, args.rounds)))


if __name__ == "__main__":
    main(sys.argv[1:])
