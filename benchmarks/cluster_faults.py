"""Faults on a real Dask cluster: one of two workers killed at a random moment of a bake, N times.

    python -m benchmarks.cluster_faults [--full]

``run(mode)`` returns a stage result (benchmarks/harness.py). A ``dask scheduler`` and two
``dask worker`` processes (with nannies, which restart a killed worker) run on 127.0.0.1
(:class:`sgbake.scene.cluster.LoopbackCluster`). Each trial bakes the ``studio`` example through
the real CLI (``sgbake bake --scheduler``) into a fresh folder and cache, kills one worker (chosen
at random) with SIGKILL after a random delay drawn over a warm bake's measured duration (a draw
that lands after the bake ended is drawn again), and then:

* the bake must end either with exit 0 and a layer that ``sgbake validate`` passes, or with exit 1
  and a single ``sgbake: error:`` line (never a traceback, never a layer without its assets);
* a rerun into the same folder and cache must complete and validate.

Quick mode: 1 trial; full: 5 (the count the scale-out work is checked with). Seeded, so the
delays repeat; the moment a SIGKILL lands inside the bake still depends on the machine's load.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: A small studio bake that still runs every stage kind for several seconds.
CLI = ["--lobes", "2", "--base-size", "16", "--brdf-resolution", "4x4", "--brdf-lobes", "2",
       "--ssdf-resolution", "16", "--visibility", "texel", "--lightmap-size", "128"]


def _bake(scene, out, cache, address, timeout=600):
    cmd = [sys.executable, "-m", "sgbake", "bake", str(scene), "-o", str(out), "--cache", str(cache), *CLI]
    if address:
        cmd += ["--scheduler", address]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _validate(layer) -> bool:
    proc = subprocess.run([sys.executable, "-m", "sgbake", "validate", str(layer), "-q"], capture_output=True,
                          text=True, timeout=300)
    return proc.returncode == 0


def _one_line_error(stderr: str) -> bool:
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("sgbake: error:")]
    return len(errors) == 1 and "Traceback" not in stderr


def run(mode: str = "quick") -> dict:
    from sgbake.scene.cluster import LoopbackCluster
    from sgbake.scene.examples import build_example

    trials = 5 if mode == "full" else 1
    rng = random.Random(20261221)
    rows, outcomes = [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scene = build_example("studio", tmp / "studio", detail=0.25)
        with LoopbackCluster(tmp / "cluster", workers=2) as cluster:
            for warm in range(2):  # undisturbed bakes (the second warm), to draw the kill moments over
                t0 = time.perf_counter()
                proc = _bake(scene, tmp / f"plain{warm}", tmp / f"cache-plain{warm}", cluster.address)
                _, err = proc.communicate(timeout=600)
                plain_s = time.perf_counter() - t0
                if proc.returncode != 0:
                    raise RuntimeError(f"the undisturbed cluster bake failed: {err.strip()[-300:]}")
            trial, attempts = 0, 0
            while trial < trials and attempts < 4 * trials:
                attempts += 1
                cluster.wait_for_workers(2)
                pids = sorted(cluster.worker_pids().values())
                victim = rng.choice(pids)
                delay = rng.uniform(0.05, 0.95) * plain_s
                out, cache = tmp / f"t{trial}", tmp / f"cache-{trial}"
                t1 = time.perf_counter()
                proc = _bake(scene, out, cache, cluster.address)
                time.sleep(delay)
                killed = proc.poll() is None
                if killed:
                    try:
                        os.kill(victim, signal.SIGKILL)
                    except ProcessLookupError:
                        killed = False
                _, err = proc.communicate(timeout=600)
                if not killed:  # the bake ended before the drawn moment: draw again
                    continue
                layer = out / "scene.sgbake.usda"
                if proc.returncode == 0:
                    outcome = "completed" if _validate(layer) else "completed, INVALID"
                elif proc.returncode == 1 and _one_line_error(err) and not layer.exists():
                    outcome = "clean error"
                else:
                    outcome = f"BAD exit {proc.returncode}"
                cluster.wait_for_workers(2)
                rerun = _bake(scene, out, cache, cluster.address)
                _, rerun_err = rerun.communicate(timeout=600)
                rerun_ok = rerun.returncode == 0 and _validate(layer)
                outcomes.append((outcome, rerun_ok))
                rows.append({"setting": {"trial": trial, "kill_after_s": round(delay, 2), "killed": killed},
                             "time_s": time.perf_counter() - t1, "error": None, "group": "SIGKILL one of two workers",
                             "metrics": {"outcome": outcome, "rerun_valid": rerun_ok,
                                         "error_line": next((line for line in err.splitlines()
                                                             if line.startswith("sgbake: error:")), "")},
                             "note": f"load {' '.join(f'{x:.2f}' for x in os.getloadavg())}"})
                trial += 1
    good = sum(o in ("completed", "clean error") and r for o, r in outcomes)
    table = ["| trial | kill after s | worker killed mid-bake | outcome | rerun validates |", "| --- | --- | --- | --- | --- |"]
    for row in rows:
        s, m = row["setting"], row["metrics"]
        table.append(f"| {s['trial']} | {s['kill_after_s']} | {s['killed']} | {m['outcome']} | {m['rerun_valid']} |")
    return {
        "stage": "cluster_faults",
        "title": "Faults on a real Dask cluster: a worker killed at a random moment",
        "rows": rows,
        "tables": {"SIGKILL of one of two workers": "\n".join(table)},
        "checks": [{"name": "every trial: a valid bake or one clean error line, and a rerun that validates",
                    "value": good, "limit": len(outcomes), "passed": good == len(outcomes)}],
        "notes": [f"undisturbed (warm) bake on the cluster: {plain_s:.1f} s; kill moments uniform over 5-95 % of it; "
                  f"{attempts - len(outcomes)} draws landed after the bake had ended and were drawn again",
                  "a nanny restarts the killed worker; Dask's default retries may move its task to the other one",
                  "2-core machine: the moment a kill lands inside the bake depends on the load"],
    }


def main(argv=None):
    from benchmarks.harness import stage_main

    return stage_main(run, __doc__.splitlines()[0], argv, "5 trials (default: 1)")


if __name__ == "__main__":
    raise SystemExit(main())
