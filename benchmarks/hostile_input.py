"""Hostile input and faults: the fuzz corpus through the real CLI under strace, and faults at
random moments of real bakes.

    python -m benchmarks.hostile_input [--full]

``run(mode)`` returns a stage result (benchmarks/harness.py). Quick mode runs the corpus only
(tests/fuzz/fuzz_corpus.py: every family, the same cases CI runs); full mode adds the fault part
(tests/fuzz/fuzz_faults.py): 20 SIGKILLs and 5 SIGINTs at uniformly random moments of full bakes,
two bakes into one folder at once, and every writing command into a full and a read-only tmpfs.
Counts are by outcome; any case that is not "pass", and any open of a path a hostile input names,
is a failed check.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path


def _corpus_rows(tmp: Path):
    from tests.fuzz import fuzz_corpus, fuzz_supervise

    rows, failing, opens, counts_all = [], [], 0, {}
    for family in fuzz_corpus.FAMILIES:
        root = tmp / f"corpus-{family}"
        corpus = fuzz_corpus.build(root, (family,), python=sys.executable)
        cases = [c for c in corpus.cases if c.family == family]
        t0 = time.perf_counter()
        report = fuzz_supervise.report(fuzz_supervise.run_corpus(cases, root))
        seconds = time.perf_counter() - t0
        for key, n in report["counts"].items():
            counts_all[key] = counts_all.get(key, 0) + n
        failing += report["failing"]
        opens += report["opens_outside"]
        rows.append({"setting": {"family": family, "cases": len(cases)}, "time_s": seconds, "error": None,
                     "group": "corpus", "metrics": {**report["counts"], "opens_outside": report["opens_outside"]},
                     "note": f"load {' '.join(f'{x:.2f}' for x in os.getloadavg())}"})
    return rows, failing, opens, counts_all


def _fault_rows(tmp: Path):
    from tests.fuzz import fuzz_faults

    rows, checks = [], []
    t0 = time.perf_counter()
    kills = fuzz_faults.kills(tmp / "kills", n_kill=20, n_int=5, seed=1)
    rows.append({"setting": {"fault": "20 SIGKILL + 5 SIGINT"}, "time_s": time.perf_counter() - t0, "error": None,
                 "group": "faults", "metrics": {**kills["states"], "bad": len(kills["bad"]), "rerun": kills["rerun"],
                                                "bake_s": kills["bake_seconds"]}})
    checks.append({"name": "kills/interrupts: previous result or none, rerun validates",
                   "value": len(kills["bad"]), "limit": 0, "passed": not kills["bad"] and kills["rerun"] == "valid"})
    t0 = time.perf_counter()
    both = fuzz_faults.concurrent(tmp / "concurrent")
    rows.append({"setting": {"fault": "two bakes into one folder"}, "time_s": time.perf_counter() - t0, "error": None,
                 "group": "faults", "metrics": {"exit_codes": str(both["exit_codes"]), "state": both["state"]}})
    checks.append({"name": "concurrent bakes: clean, one completes, the layer validates", "value": int(both["clean"]),
                   "limit": 1, "passed": both["clean"] and both["one_completed"] and both["state"] == "valid"})
    try:
        disks = fuzz_faults.full_and_readonly(tmp / "disks")
    except PermissionError as exc:
        return rows, checks, [f"after a fault: {b}" for b in kills["bad"]] + [f"full/read-only disks not run: {exc}"]
    bad = [k for k, v in disks.items() if v["exit"] != 1 or not v["one_line"] or v["left"]]
    rows.append({"setting": {"fault": "full and read-only tmpfs, 7 commands each"}, "time_s": None, "error": None,
                 "group": "faults", "metrics": {"cases": len(disks), "bad": len(bad)}})
    checks.append({"name": "full / read-only disks: exit 1, one line, nothing left", "value": len(bad), "limit": 0,
                   "passed": not bad})
    notes = [f"after a fault: {b}" for b in kills["bad"]] + (
        [f"disk cases not clean: {', '.join(bad)}"] if bad else [])
    return rows, checks, notes


def run(mode: str = "quick") -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rows, failing, opens, counts = _corpus_rows(tmp)
        checks = [{"name": "corpus: every case passes", "value": len(failing), "limit": 0, "passed": not failing},
                  {"name": "corpus: opens of forbidden paths", "value": opens, "limit": 0, "passed": opens == 0}]
        notes = [f"corpus outcomes: {counts}"] + [f"failing: {f['id']} {f['outcome']}" for f in failing[:20]]
        if mode == "full":
            fault_rows, fault_checks, fault_notes = _fault_rows(tmp)
            rows += fault_rows
            checks += fault_checks
            notes += fault_notes
    table = ["| family | cases | seconds | outcomes | opens outside |", "| --- | --- | --- | --- | --- |"]
    for row in rows:
        if row["group"] == "corpus":
            m = dict(row["metrics"])
            outside = m.pop("opens_outside")
            table.append(f"| {row['setting']['family']} | {row['setting']['cases']} | {row['time_s']:.1f} | "
                         f"{', '.join(f'{k} {v}' for k, v in m.items())} | {outside} |")
    return {"stage": "hostile_input", "title": "Hostile input and faults", "rows": rows,
            "tables": {"corpus by family": "\n".join(table)}, "checks": checks, "notes": notes}


def main(argv=None):
    from benchmarks.harness import stage_main

    return stage_main(run, __doc__.splitlines()[0], argv, "the fault part too (default: the corpus only)")


if __name__ == "__main__":
    raise SystemExit(main())
