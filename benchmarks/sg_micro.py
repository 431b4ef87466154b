"""SG evaluations per second: numpy (``sgbake.sg.evaluate``) against the numba kernel.

An *evaluation* is one lobe in one direction: N directions x K lobes of an RGB mixture are N*K
evaluations. Three implementations of the same sum ``sum_k mu_k exp(-0.5 eta_k |w - xi_k|^2)``:

* ``numpy``: ``sgbake.sg.evaluate`` broadcast over ``(n, K)`` and summed over lobes, in chunks of
  directions so that the ``(n, K, 3)`` temporary stays under ``CHUNK_BYTES``;
* ``numba 1 thread`` and ``numba 2 threads``: ``benchmarks.sg_kernels.evaluate_mixture``.

Each is timed as the median of several repeats after one warm-up call (which also compiles, or
loads numba's cache). The error column is the largest difference from the numpy result relative to
its largest value: it shows the kernels compute the same thing.

Run ``python -m benchmarks.sg_micro`` for a table, or through ``python -m benchmarks``.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from benchmarks import sg_kernels as kernels
from sgbake import sg
from sgbake.sphere import fibonacci_directions, normalize

#: Bound on the numpy temporary (n x K x 3 float64 plus the exponent array), in bytes.
CHUNK_BYTES = 32 * 2**20

SIZES = {
    # (N directions, K lobes)
    "smoke": [(2048, 8)],
    "quick": [(1 << 15, 8), (1 << 15, 32), (1 << 14, 128)],
    "full": [(1 << 18, 4), (1 << 18, 8), (1 << 18, 32), (1 << 18, 128), (1 << 16, 512)],
}
REPEATS = {"smoke": 3, "quick": 3, "full": 5}


def numpy_mixture(directions, axis, sharpness, amplitude, chunk_bytes: int = CHUNK_BYTES):
    """``sum_k`` of ``sgbake.sg.evaluate`` over the lobes, chunked over directions. ``(N, C)``."""
    n, k = directions.shape[0], axis.shape[0]
    c = amplitude.shape[1]
    rows = max(1, int(chunk_bytes // (8 * k * (c + 1))))
    out = np.empty((n, c))
    for start in range(0, n, rows):
        d = directions[start:start + rows, None, :]
        out[start:start + rows] = sg.evaluate(d, axis[None], sharpness[None], amplitude[None]).sum(axis=1)
    return out


def _mixture(k: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    axis = normalize(rng.normal(size=(k, 3)))
    # sharpness over the range a fitted mixture spans (broad sky lobes to a sun).
    sharpness = 10.0 ** rng.uniform(-1.0, 4.0, k)
    amplitude = rng.uniform(0.0, 4.0, (k, 3))
    return axis, sharpness, amplitude


def _time(fn, repeats: int):
    fn()  # warm-up: numba compile or cache load, page faults of the output
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times), value


def measure(n: int, k: int, repeats: int = 5, threads=(1, 2)) -> list[dict]:
    """Rows for one (N, K): numpy, then the numba kernel on each thread count."""
    directions = fibonacci_directions(n)
    axis, sharpness, amplitude = _mixture(k)
    evals = float(n) * k
    t_np, best_np, ref = _time(lambda: numpy_mixture(directions, axis, sharpness, amplitude), repeats)
    scale = float(np.max(np.abs(ref))) or 1.0
    group = f"N={n}, K={k}"
    rows = [{"setting": {"impl": "numpy", "N": n, "K": k, "threads": 1}, "time_s": t_np,
             "error": None, "error_name": "max |diff| / max |numpy|", "baseline": "numpy",
             "group": group,
             "metrics": {"evals_per_s": evals / t_np, "best_evals_per_s": evals / best_np,
                         "speedup_vs_numpy": 1.0, "max_rel_diff": 0.0}}]
    for th in threads:
        if th > kernels.max_threads():
            continue
        t, best, got = _time(lambda: kernels.evaluate_mixture(directions, axis, sharpness, amplitude,
                                                              threads=th), repeats)
        err = float(np.max(np.abs(got - ref))) / scale
        rows.append({"setting": {"impl": f"numba {th} thread" + ("s" if th > 1 else ""), "N": n,
                                 "K": k, "threads": th},
                     # error None: the kernels are exact up to rounding (max_rel_diff), so the
                     # comparison is the speed-up at equal result, not a Pareto front.
                     "time_s": t, "error": None, "error_name": "max |diff| / max |numpy|",
                     "baseline": None, "group": group,
                     "metrics": {"evals_per_s": evals / t, "best_evals_per_s": evals / best,
                                 "speedup_vs_numpy": t_np / t, "max_rel_diff": err}})
    return rows


def _table(rows) -> str:
    lines = ["| N | K | implementation | median time (s) | evaluations/s (median) | best | "
             "speed-up vs numpy | max rel. diff |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        s, m = r["setting"], r["metrics"]
        lines.append(f"| {s['N']} | {s['K']} | {s['impl']} | {r['time_s']:.4g} | "
                     f"{m['evals_per_s']:.3g} | {m['best_evals_per_s']:.3g} | "
                     f"{m['speedup_vs_numpy']:.2f} | {m['max_rel_diff']:.1e} |")
    return "\n".join(lines)


def run(mode: str = "quick") -> dict:
    """The micro-benchmark as a stage result (see ``benchmarks.harness``)."""
    sizes = SIZES.get(mode, SIZES["quick"])
    repeats = REPEATS.get(mode, 5)
    from benchmarks.harness import Budget, partial

    rows, clock, skipped = [], Budget(), []
    for n, k in sizes:
        if rows and clock.spent(0.5):
            skipped.append(f"N={n}, K={k}")
            continue
        rows.extend(measure(n, k, repeats))
        partial({"stage": "sg_micro", "rows": rows, "pareto": False})
    ours = [r for r in rows if r["baseline"] is None]
    best = max(ours, key=lambda r: r["metrics"]["speedup_vs_numpy"])
    one = [r for r in ours if r["setting"]["threads"] == 1]
    two = [r for r in ours if r["setting"]["threads"] == 2]
    notes = [f"numba threads available: {kernels.max_threads()}; the machine is shared, so the "
             "2-thread rows compete with other work.",
             f"best speed-up over numpy: {best['metrics']['speedup_vs_numpy']:.1f}x "
             f"({best['setting']['impl']}, N={best['setting']['N']}, K={best['setting']['K']})."]
    if skipped:
        notes.append(f"not measured (the stage's {clock.total:.0f} s budget was half spent): "
                     + "; ".join(skipped))
    if one and two:
        scaling = statistics.median(a["time_s"] / b["time_s"] for a, b in zip(one, two))
        notes.append(f"2 threads against 1 thread: median speed-up {scaling:.2f}x "
                     "(parallel=True pays off when it is above 1).")
    return {"stage": "sg_micro", "title": "SG evaluations per second (numpy vs compiled)",
            "rows": rows, "tables": {"Evaluations per second": _table(rows)}, "notes": notes,
            "row_table": False, "pareto": False}


if __name__ == "__main__":
    result = run(sys.argv[1] if len(sys.argv) > 1 else "quick")
    print(result["tables"]["Evaluations per second"])
    print("\n".join(result["notes"]))
