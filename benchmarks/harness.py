"""The benchmark suite's runner: stages in subprocesses, JSON results, RESULTS.md and plots.

A *stage* is a module ``benchmarks/<name>.py`` with a function ``run(mode="quick"|"full") -> dict``
returning a **stage result** of this shape (every key but ``rows`` is optional)::

    {
      "stage": "lighting",                    # the module name
      "title": "Lighting fit",                # heading in RESULTS.md
      "rows": [                               # one per measured setting
        {
          "setting": {"K": 32, "width": 1024},  # what was varied (small JSON values)
          "time_s": 1.23,                     # wall seconds of the measured work (float >= 0 or None)
          "error": 0.021,                     # the error of that setting (float or None)
          "error_name": "radiance rel. L2",   # what `error` measures; one Pareto plot per name
          "baseline": None,                   # None for sgbake itself, else the baseline's name
                                              #   ("brute force", "SH order 2", "cmgen", ...)
          "group": "venice_sunset 1024x512",  # optional: fronts and ratios are per group
          "metrics": {"irradiance_rmse": 0.01}, # optional extra numbers, shown in the row table
          "note": "...",                      # optional
        },
      ],
      "tables": {"name": "| md | table |"},  # Markdown tables printed as they are
      "notes": ["text", ...],                 # printed as a list
      "scaling": [                            # optional: cost against input size
        {"name": "fit_mixture", "parameter": "map width", "sizes": [256, 512],
         "time_s": [0.1, 0.4], "peak_mb": [12.0, 40.0]}          # peak_mb entries may be None
      ],
      "checks": [                             # optional: acceptance ("done when") checks
        {"name": "K=32 fit at 1024x512 <= 2 s", "value": 1.7, "limit": 2.0, "passed": True}
      ],
      "pareto": True,                         # False: no error-vs-time plot (e.g. stability)
      "row_table": True,                      # False: the stage's own tables replace the row table
    }

The harness runs each stage in its own Python process (``python -m benchmarks.harness child``)
with a timeout, so a missing module, an exception, a hang or a crash of one stage is reported in
RESULTS.md and never stops the suite. It measures the child's peak resident memory
(``os.wait4``'s ``ru_maxrss``) and CPU time, stamps every row with the commit, the machine and the
date, and writes:

* ``<out>/results/<stage>.json``: the stage result plus its run record (one file per stage, so
  ``--stage NAME`` refreshes one stage and keeps the others, each row saying which run made it);
* ``<out>/plots/<stage>_pareto.png`` (error against time, Pareto front per group) and
  ``<out>/plots/<stage>_scaling.png`` (log-log cost against size with the fitted exponent);
* ``<out>/RESULTS.md``: every stage's newest result.

Baselines are compared with sgbake as ratios within a group and error name: the *time ratio* is
the baseline's time over the fastest sgbake setting whose error is at most the baseline's; the
*error ratio* is the baseline's error over the lowest sgbake error among settings that are at
most as slow. A ratio above 1 means sgbake wins.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import json
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH_DIR = Path(__file__).resolve().parent
RESULT_SCHEMA = 1

#: The suite, in run order (cheap and self-contained first). Per-stage timeouts in seconds for
#: quick and full mode; quick mode also has a total budget (QUICK_BUDGET_S) that every stage's
#: timeout is cut to, so ``python -m benchmarks`` ends in under 3 minutes whatever a stage does.
#: Full-mode timeouts: about 2-4x each stage's measured or estimated full run on the team's 2-core
#: machine (benchmarks/README.md, "Full mode: time"), so that --full ends within their sum.
STAGES = {
    "sg_micro": {"title": "SG evaluations per second (numpy vs compiled)", "quick": 20, "full": 300},
    "stability": {"title": "Numerical stability of sgbake.sg (float64)", "quick": 25, "full": 1200},
    "glsl_stability": {"title": "Numerical stability of sg.glsl (float32, llvmpipe)", "quick": 20,
                       "full": 300},
    "lighting": {"title": "Lighting: SG mixture fit and prefiltered chain", "quick": 40, "full": 3600},
    "brdf": {"title": "BRDF lobe LUT", "quick": 60, "full": 1800},
    "visibility": {"title": "Visibility: SSDF per vertex, texel and volume", "quick": 40,
                   "full": 1800},
    "render": {"title": "End-to-end image error of the runtime", "quick": 40, "full": 1200},
    "scaling": {"title": "Scaling with input size", "quick": 30, "full": 1800},
    "occluders": {"title": "Sphere-set fitting for dynamic occluders", "quick": 60, "full": 3600},
}
QUICK_BUDGET_S = 160.0  # leaves ~20 s for the plots and the report under load

#: The baselines issue #8 asks for, with the lowercase fragments that identify them. A baseline
#: counts as measured when a fragment appears in (see ``baseline_evidence``): a row's ``baseline``
#: (a competitor with its own time and error: ratios), a row's ``error_name`` (the baseline is the
#: reference that sgbake's error is measured against, e.g. "... vs brute force"), a scaling
#: entry's ``name`` or ``baseline``, a check's name, a table's name or header row, or a key of a
#: result entry outside the contract (e.g. ``frame_seconds["split-sum baseline"]``). Notes only
#: count as "mentioned" (a stage that found a tool missing says so there).
REQUIRED_BASELINES = {
    "brute force": ("brute",),
    "spherical harmonics order 2": ("sh order 2", "sh2", "sh 2", "sh-2", "sh l=2"),
    "spherical harmonics order 4": ("sh order 4", "sh4", "sh 4", "sh-4", "sh l=4"),
    "fixed-layout NNLS SG fit": ("nnls",),
    "Filament cmgen": ("cmgen",),
    "raw Embree throughput": ("embree",),
    "split-sum IBL shader": ("split-sum", "split sum", "splitsum"),
}

#: Keys of a stage result that the contract defines; any other key is shown in the report under
#: "Other results" and searched for baselines.
_RESULT_KEYS = ("stage", "title", "rows", "tables", "notes", "scaling", "checks", "pareto",
                "row_table")

#: Exit code of a child whose stage module does not exist (reported as "missing", not "failed").
_EXIT_MISSING = 3


# --------------------------------------------------------------------------------------------
# the run record: commit, machine, date
# --------------------------------------------------------------------------------------------

def commit_id(root: Path = ROOT) -> str:
    """``git rev-parse --short HEAD`` plus ``+dirty`` when tracked files differ; "unknown" outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine_info() -> dict:
    """CPU model, logical cores, RAM (GiB), OS and Python: what a reader needs to compare rows."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    ram_gib = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                ram_gib = round(int(line.split()[1]) / 2**20, 1)
                break
    except OSError:
        pass
    cores = os.cpu_count() or 1
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        pass
    info = {"cpu": cpu, "cores": cores, "ram_gib": ram_gib, "os": platform.platform(terse=True),
            "python": platform.python_version(), "host": platform.node()}
    info["id"] = machine_id(info)
    return info


def machine_id(info: dict) -> str:
    """A short label for tables: ``Intel Xeon Processor, 2 cores, 23.4 GiB``."""
    cpu = " ".join(w for w in info["cpu"].replace("(R)", "").replace("(TM)", "").split()
                   if w.lower() not in ("cpu", "@"))
    return f"{cpu}, {info['cores']} cores, {info['ram_gib']} GiB"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


# --------------------------------------------------------------------------------------------
# JSON and validation of stage results
# --------------------------------------------------------------------------------------------

def stage_main(run, description: str, argv=None, full_help: str = "every size"):
    """The command line of a stage module (``python -m benchmarks.<stage> [--full]``): run it and
    print its tables, notes and checks. Returns 0 when every check passed, else 1."""
    import argparse

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--full", action="store_true", help=full_help)
    args = parser.parse_args(argv)
    result = run("full" if args.full else "quick")
    for table in (result.get("tables") or {}).values():
        print(table)
    for note in result.get("notes") or []:
        print("-", note)
    checks = result.get("checks") or []
    print(json.dumps(jsonable(checks), indent=1))
    return 0 if all(c.get("passed", True) for c in checks) else 1


def jsonable(value):
    """numpy scalars/arrays, tuples and paths to JSON types; non-finite floats become strings
    ("nan", "inf") so that a NaN in a result is visible in the report, not silently dropped."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    try:
        import numpy as np

        if isinstance(value, np.ndarray):
            return jsonable(value.tolist())
        if isinstance(value, np.generic):
            return jsonable(value.item())
    except ImportError:  # pragma: no cover
        pass
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def as_float(value):
    """A row number as float (None stays None; "nan"/"inf" strings back to floats)."""
    if value is None:
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


_ROW_KEYS = ("time_s", "error", "error_name", "baseline", "group", "metrics", "note", "commit",
             "machine", "date")


def _is_label(value) -> bool:
    """A row value that names a setting (text, integer, flag) rather than a measured float; the
    strings "nan"/"inf" are floats made JSON-safe by ``jsonable``."""
    if isinstance(value, str):
        return value.lower() not in ("nan", "inf", "-inf")
    return value is None or isinstance(value, (bool, int))


def validate_result(result, name: str) -> tuple[dict, list[str]]:
    """Check a stage result against the shape above; return it normalised and a list of problems.

    Problems do not reject the result (the report shows them), except a result that is not a
    dict or has no list of rows, which becomes an empty result with that problem.
    """
    problems = []
    if not isinstance(result, dict):
        return {"stage": name, "rows": []}, [f"run() returned {type(result).__name__}, not a dict"]
    result = dict(result)
    result.setdefault("stage", name)
    rows = result.get("rows")
    if not isinstance(rows, list):
        problems.append("result has no list 'rows'")
        rows = []
    clean, foreign = [], False
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            problems.append(f"row {i} is not a dict")
            continue
        row = dict(row)
        if "setting" not in row:
            # A row in another shape: rather than lose its keys, show the labels (text, integers)
            # as the setting and the measured numbers (floats) as metrics.
            own = {k: v for k, v in row.items() if k not in _ROW_KEYS}
            labels = [k for k, v in own.items() if _is_label(v)]
            numbers = [k for k in own if k not in labels]
            metrics = {k: own[k] for k in numbers}
            if isinstance(row.get("metrics"), dict):
                metrics.update(row["metrics"])
            row = {"setting": {k: own[k] for k in labels},
                   **{k: v for k, v in row.items() if k in _ROW_KEYS}}
            if metrics:
                row["metrics"] = metrics
            if not foreign:
                problems.append(
                    "rows have no 'setting': their text and integer keys ("
                    + (", ".join(labels) or "none") + ") are shown as the setting, their float keys ("
                    + (", ".join(numbers) or "none") + ") as metrics; a row in the contract's shape "
                    "gives 'setting', 'time_s', 'error' and 'error_name' (benchmarks/README.md)")
                foreign = True
        if not isinstance(row.get("setting", {}), dict):
            row["setting"] = {"value": row.get("setting")}
        row.setdefault("setting", {})
        row.setdefault("baseline", None)
        row.setdefault("error_name", "error")
        for key in ("time_s", "error"):
            v = as_float(row.get(key))
            if row.get(key) is not None and (v is None or not math.isfinite(v)):
                problems.append(f"row {i} ({_fmt_setting(row['setting'])}): {key} is {row.get(key)!r}")
            if key == "time_s" and v is not None and v < 0:
                problems.append(f"row {i}: negative time_s {v}")
        clean.append(row)
    result["rows"] = clean
    for key, kind in (("tables", dict), ("notes", list), ("scaling", list), ("checks", list)):
        if key in result and not isinstance(result[key], kind):
            problems.append(f"'{key}' is not a {kind.__name__}")
            result.pop(key)
    return result, problems


# --------------------------------------------------------------------------------------------
# the child: import the stage, run it, write its result
# --------------------------------------------------------------------------------------------

def _stage_module_name(stage: str) -> str:
    """``lighting`` -> ``benchmarks.lighting``; a dotted name is a module path used as it is."""
    return stage if "." in stage else f"benchmarks.{stage}"


def _child(stage: str, mode: str, result_path: str) -> int:
    module_name = _stage_module_name(stage)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name in (module_name, module_name.rsplit(".", 1)[0]):
            Path(result_path).write_text(json.dumps({"missing": f"no module {module_name}"}))
            return _EXIT_MISSING
        raise
    if not hasattr(module, "run"):
        Path(result_path).write_text(json.dumps({"missing": f"{module_name} has no run(mode)"}))
        return _EXIT_MISSING
    t0 = time.perf_counter()
    result = module.run(mode=mode)
    wall = time.perf_counter() - t0
    payload = {"result": jsonable(result), "run_wall_s": wall}
    Path(result_path).write_text(json.dumps(payload))
    return 0


# --------------------------------------------------------------------------------------------
# the parent: one subprocess per stage
# --------------------------------------------------------------------------------------------

def _tail(path: Path, lines: int = 12) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.strip().splitlines()[-lines:])


def run_stage(stage: str, mode: str, timeout_s: float, *, extra_path=(), env=None) -> dict:
    """Run one stage in a child process; return its record (never raises for a stage's fault).

    Returns
    -------
    dict
        ``{"stage", "status": ok|missing|failed|timeout|invalid, "mode", "commit", "machine",
        "date", "wall_s", "cpu_s", "peak_rss_mb", "timeout_s", "problems", "error", "result"}``.
    """
    name = stage.rsplit(".", 1)[-1]
    record = {"stage": name, "module": _stage_module_name(stage), "mode": mode,
              "schema": RESULT_SCHEMA, "commit": commit_id(), "machine": machine_info(),
              "date": _now(), "timeout_s": timeout_s, "problems": [], "error": None, "result": None}
    child_env = dict(os.environ if env is None else env)
    paths = [str(ROOT)] + [str(p) for p in extra_path]
    if child_env.get("PYTHONPATH"):
        paths.append(child_env["PYTHONPATH"])
    child_env["PYTHONPATH"] = os.pathsep.join(paths)
    # A stage may read its budget to size itself (optional).
    child_env["SGBAKE_BENCH_BUDGET_S"] = f"{timeout_s:.0f}"
    child_env.setdefault("MPLBACKEND", "Agg")
    with tempfile.TemporaryDirectory(prefix=f"sgbench-{name}-") as tmp:
        tmp = Path(tmp)
        result_path, out_path, err_path = tmp / "result.json", tmp / "stdout.txt", tmp / "stderr.txt"
        partial_path = tmp / "partial.json"
        child_env["SGBAKE_BENCH_PARTIAL"] = str(partial_path)
        cmd = [sys.executable, "-m", "benchmarks.harness", "child", stage, mode, str(result_path)]
        t0 = time.perf_counter()
        with open(out_path, "wb") as out, open(err_path, "wb") as err:
            # Own session: on timeout the whole process group of the stage (its pools too) is
            # killed, and nothing else.
            proc = subprocess.Popen(cmd, cwd=ROOT, env=child_env, stdout=out, stderr=err,
                                    start_new_session=True)
            status, rusage, timed_out = None, None, False
            while True:
                pid, status, rusage = os.wait4(proc.pid, os.WNOHANG)
                if pid == proc.pid:
                    break
                if time.perf_counter() - t0 > timeout_s:
                    timed_out = True
                    try:
                        os.killpg(proc.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    _, status, rusage = os.wait4(proc.pid, 0)
                    break
                time.sleep(0.05)
            proc.returncode = os.waitstatus_to_exitcode(status)
        record["wall_s"] = time.perf_counter() - t0
        # ru_maxrss is in KiB on Linux: the peak resident memory of the stage's largest process.
        record["peak_rss_mb"] = rusage.ru_maxrss / 1024.0 if rusage else None
        record["cpu_s"] = (rusage.ru_utime + rusage.ru_stime) if rusage else None
        code = proc.returncode
        if timed_out:
            record["status"] = "timeout"
            record["error"] = f"killed after {timeout_s:.0f} s"
            tail = _tail(err_path, 4)
            if tail:
                record["error"] += f"; last output: {tail}"
            try:
                payload = json.loads(partial_path.read_text())
            except (OSError, ValueError):
                payload = None
            if payload is not None:
                result, problems = validate_result(payload.get("result"), name)
                record["problems"] = ["partial result: what the stage had measured when it was "
                                      "killed"] + problems
                _stamp_rows(result, record)
                record["result"] = result
        elif code == _EXIT_MISSING:
            record["status"] = "missing"
            try:
                record["error"] = json.loads(result_path.read_text()).get("missing")
            except (OSError, ValueError):
                record["error"] = "stage module not found"
        elif code != 0 or not result_path.exists():
            record["status"] = "failed"
            record["error"] = f"exit code {code}: {_tail(err_path) or '(no output)'}"
        else:
            payload = json.loads(result_path.read_text())
            result, problems = validate_result(payload.get("result"), name)
            record["run_wall_s"] = payload.get("run_wall_s")
            record["problems"] = problems
            record["status"] = ("ok" if result["rows"] or result.get("tables") or result.get("scaling")
                                else "invalid")
            if record["status"] == "invalid":
                record["error"] = "; ".join(problems) or "no rows and no tables"
            _stamp_rows(result, record)
            record["result"] = result
    return record


def _stamp_rows(result: dict, record: dict):
    """Every row says which commit and machine produced it, and when."""
    for row in result["rows"]:
        row.setdefault("commit", record["commit"])
        row.setdefault("machine", record["machine"]["id"])
        row.setdefault("date", record["date"])


def run_suite(stages, mode: str = "quick", out=BENCH_DIR, *, extra_path=(), timeouts=None,
              budget_s: float | None = None, log=print) -> list[dict]:
    """Run ``stages`` one after another, write results, plots and RESULTS.md under ``out``.

    Parameters
    ----------
    stages : list of str
        Stage names (``benchmarks/<name>.py``) or dotted module paths.
    mode : "quick" or "full" (any string is passed to ``run(mode=...)``)
    out : path
        Folder of ``results/``, ``plots/`` and ``RESULTS.md``.
    timeouts : dict, optional
        Per-stage timeout overrides in seconds.
    budget_s : float, optional
        Total budget; each stage's timeout is cut to what remains (quick mode default:
        ``QUICK_BUDGET_S``). A stage with less than 5 s left is reported as skipped.
    """
    out = Path(out)
    if budget_s is None and mode == "quick":
        budget_s = QUICK_BUDGET_S
    start = time.perf_counter()
    records = []
    for stage in stages:
        name = stage.rsplit(".", 1)[-1]
        spec = STAGES.get(name, {})
        timeout = (timeouts or {}).get(name) or spec.get(mode) or spec.get("quick") or 120.0
        if budget_s is not None:
            left = budget_s - (time.perf_counter() - start)
            if left < 5.0:
                record = {"stage": name, "mode": mode, "status": "skipped", "commit": commit_id(),
                          "machine": machine_info(), "date": _now(), "result": None, "problems": [],
                          "error": f"the {budget_s:.0f} s budget of {mode} mode was spent"}
                records.append(record)
                write_outputs([record], out)
                log(f"[bench] {name}: skipped ({record['error']})")
                continue
            # a fair share of what is left, with room to overrun it by half, so that one slow
            # stage cannot starve every stage after it
            n_left = len(stages) - len(records)
            timeout = min(timeout, left, max(1.5 * left / n_left, 10.0))
        log(f"[bench] {name} ({mode}, timeout {timeout:.0f} s) ...")
        record = run_stage(stage, mode, timeout, extra_path=extra_path)
        records.append(record)
        # written as each stage ends: an interrupted suite keeps what it measured
        write_outputs([record], out)
        peak = record.get("peak_rss_mb")
        log(f"[bench] {name}: {record['status']} in {record.get('wall_s', 0):.1f} s"
            + (f", peak {peak:.0f} MB" if peak else "")
            + (f" ({record['error'].splitlines()[-1][:200]})" if record.get("error") else ""))
    log(f"[bench] wrote {out / 'RESULTS.md'} ({time.perf_counter() - start:.0f} s in all)")
    return records


# --------------------------------------------------------------------------------------------
# analysis: Pareto fronts, ratios, scaling exponents
# --------------------------------------------------------------------------------------------

def pareto_front(points):
    """Indices of the non-dominated ``(time, error)`` points (lower is better in both), by time.

    A point is on the front when no other point is at most as slow and at most as wrong, and
    strictly better in one of the two.
    """
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best_error = [], math.inf
    for i in order:
        if points[i][1] < best_error:
            front.append(i)
            best_error = points[i][1]
    return front


def _groups(rows):
    """Rows with a time and an error, grouped by (error_name, group)."""
    groups = {}
    for row in rows:
        t, e = as_float(row.get("time_s")), as_float(row.get("error"))
        if t is None or e is None or not (math.isfinite(t) and math.isfinite(e)):
            continue
        key = (str(row.get("error_name", "error")), str(row.get("group") or ""))
        groups.setdefault(key, []).append(row)
    return groups


def baseline_ratios(rows) -> list[dict]:
    """For each baseline row: time ratio and error ratio against sgbake's rows (see module doc).

    A baseline row with a time but no error (a tool whose output is not compared, e.g. cmgen, or a
    frame time) gets a time ratio against the *slowest* sgbake setting of its group and error name
    (conservative: every sgbake setting is at least that much faster); one with an error but no
    time gets an error ratio against sgbake's *largest* error there. Their ``basis`` says so.
    """
    out = []
    for (error_name, group), members in _groups(rows).items():
        ours = [r for r in members if r.get("baseline") in (None, "")]
        for base in (r for r in members if r.get("baseline") not in (None, "")):
            bt, be = as_float(base["time_s"]), as_float(base["error"])
            as_good = [as_float(r["time_s"]) for r in ours if as_float(r["error"]) <= be]
            as_fast = [as_float(r["error"]) for r in ours if as_float(r["time_s"]) <= bt]
            t_ratio = bt / min(as_good) if as_good and min(as_good) > 0 else None
            e_ratio = be / min(as_fast) if as_fast and min(as_fast) > 0 else None
            out.append({"baseline": base["baseline"], "setting": base.get("setting", {}),
                        "group": group, "error_name": error_name, "time_s": bt, "error": be,
                        "time_ratio": t_ratio, "error_ratio": e_ratio, "basis": "front"})
    # one-sided baselines: a time without an error, or an error without a time
    for row in rows:
        if row.get("baseline") in (None, ""):
            continue
        bt, be = as_float(row.get("time_s")), as_float(row.get("error"))
        finite = [v for v in (bt, be) if v is not None and math.isfinite(v)]
        if len(finite) != 1:
            continue
        key = (str(row.get("error_name", "error")), str(row.get("group") or ""))
        ours = [r for r in rows if r.get("baseline") in (None, "")
                and (str(r.get("error_name", "error")), str(r.get("group") or "")) == key]
        if bt is not None and math.isfinite(bt):
            times = [as_float(r.get("time_s")) for r in ours]
            times = [t for t in times if t is not None and math.isfinite(t) and t > 0]
            ratio, e_ratio, basis = (bt / max(times) if times else None), None, "time only: vs slowest sgbake"
        else:
            errs = [as_float(r.get("error")) for r in ours]
            errs = [e for e in errs if e is not None and math.isfinite(e) and e > 0]
            ratio, e_ratio, basis = None, (be / max(errs) if errs else None), "error only: vs largest sgbake error"
        out.append({"baseline": row["baseline"], "setting": row.get("setting", {}), "group": key[1],
                    "error_name": key[0], "time_s": bt, "error": be, "time_ratio": ratio,
                    "error_ratio": e_ratio, "basis": basis})
    return out


def fit_exponent(sizes, values):
    """Least-squares slope of ``log(value)`` against ``log(size)``: cost ~ size^slope.

    Returns ``(exponent, r2)``, or ``(None, None)`` with fewer than two usable points.
    """
    pts = [(math.log(s), math.log(v)) for s, v in zip(sizes, values)
           if s is not None and v is not None and s > 0 and v > 0]
    if len(pts) < 2:
        return None, None
    n = len(pts)
    mx = sum(p[0] for p in pts) / n
    my = sum(p[1] for p in pts) / n
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    if sxx == 0:
        return None, None
    sxy = sum((p[0] - mx) * (p[1] - my) for p in pts)
    slope = sxy / sxx
    ss_tot = sum((p[1] - my) ** 2 for p in pts)
    ss_res = sum((p[1] - (my + slope * (p[0] - mx))) ** 2 for p in pts)
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0
    return slope, r2


# --------------------------------------------------------------------------------------------
# plots
# --------------------------------------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_pareto(result: dict, path: Path, subtitle: str = "") -> Path | None:
    """Error against time per error name (one panel each), Pareto front per group; None if empty."""
    groups = _groups(result.get("rows", []))
    if not groups or result.get("pareto") is False:
        return None
    plt = _plt()
    names = sorted({k[0] for k in groups})[:6]
    fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 4.2), squeeze=False)
    markers = "sD^vP*Xph<>"
    for ax, error_name in zip(axes[0], names):
        keys = [k for k in groups if k[0] == error_name]
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for gi, key in enumerate(keys):
            colour = colours[gi % len(colours)]
            members = groups[key]
            ours = [r for r in members if r.get("baseline") in (None, "")]
            pts = [(as_float(r["time_s"]), as_float(r["error"])) for r in ours]
            label = key[1] or "sgbake"
            if pts:
                ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=18, color=colour, alpha=0.6,
                           label=label)
                front = [pts[i] for i in pareto_front(pts)]
                ax.step([p[0] for p in front], [p[1] for p in front], where="post", color=colour,
                        linewidth=1.4)
            bases = sorted({r["baseline"] for r in members if r.get("baseline") not in (None, "")})
            for bi, base in enumerate(bases):
                bp = [(as_float(r["time_s"]), as_float(r["error"])) for r in members
                      if r.get("baseline") == base]
                ax.scatter([p[0] for p in bp], [p[1] for p in bp], marker=markers[bi % len(markers)],
                           s=46, facecolors="none", edgecolors=colour,
                           label=f"{base}" + (f" ({key[1]})" if key[1] else ""))
        _log_axes(ax)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(error_name)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=6, loc="best")
    fig.suptitle(f"{result.get('title') or result.get('stage')}: error against time{subtitle}",
                 fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    _save(fig, path)
    plt.close(fig)
    return path


def _log_axes(ax):
    """Log scale on an axis only when its data are positive (zero errors stay visible)."""
    for axis, getter in (("x", ax.get_xlim), ("y", ax.get_ylim)):
        data = []
        for coll in ax.collections:
            offs = coll.get_offsets()
            if len(offs):
                data.extend(offs[:, 0 if axis == "x" else 1].tolist())
        if data and min(data) > 0:
            (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
            # matplotlib labels every minor tick of a narrow log range and they collide: label
            # only 2x, 3x and 5x (within a decade, where there may be no major tick) or none
            from matplotlib.ticker import FuncFormatter, NullFormatter

            target = ax.xaxis if axis == "x" else ax.yaxis
            if math.log10(max(data) / min(data)) < 1.0:
                def label(v, _pos):
                    lead = v / 10 ** math.floor(math.log10(v) + 1e-9)
                    return f"{v:.2g}" if round(lead) in (2, 3, 5) and abs(lead - round(lead)) < 1e-6 else ""
                target.set_minor_formatter(FuncFormatter(label))
            else:
                target.set_minor_formatter(NullFormatter())


def plot_scaling(result: dict, path: Path) -> Path | None:
    """Log-log time against size for each scaling entry, with the fitted exponent in the legend."""
    entries = [e for e in result.get("scaling", []) if isinstance(e, dict)]
    entries = [e for e in entries if sum(1 for t in e.get("time_s", []) if as_float(t)) >= 2]
    if not entries:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.0, 4.6))
    for e in entries:
        sizes = [as_float(s) for s in e["sizes"]]
        times = [as_float(t) for t in e["time_s"]]
        k, _ = fit_exponent(sizes, times)
        pts = [(s, t) for s, t in zip(sizes, times) if s and t]
        # sizes relative to the smallest: entries of different units share one axis, and equal
        # slopes mean equal exponents
        s0 = pts[0][0]
        label = (f"{e['name']} vs {e.get('parameter', 'size')} from {_fmt(s0)}"
                 + (f" (~n^{k:.2f})" if k is not None else ""))
        ax.plot([p[0] / s0 for p in pts], [p[1] for p in pts], marker="o", label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("input size / smallest size")
    ax.set_ylabel("time (s)")
    ax.grid(True, which="both", alpha=0.25)
    # below the axes: with many entries a legend inside hides the lines
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.2), ncol=1, frameon=False)
    ax.set_title(f"{result.get('title') or result.get('stage')}: cost against size", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    _save(fig, path)
    plt.close(fig)
    return path


def _save(fig, path: Path):
    from sgbake.io.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight")


# --------------------------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------------------------

def _fmt(value, digits: int = 3) -> str:
    v = as_float(value)
    if value is None:
        return "–"
    if v is None:
        return str(value)
    if not math.isfinite(v):
        return str(v)
    if v == 0:
        return "0"
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if abs(v) >= 1e5 or abs(v) < 1e-3:
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}g}"


def _fmt_setting(setting) -> str:
    if not isinstance(setting, dict):
        return str(setting)
    return ", ".join(f"{k}={_fmt(v) if isinstance(v, float) else v}" for k, v in setting.items())


def _md_escape(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def load_records(out: Path) -> list[dict]:
    """Every stage record under ``out/results``, in suite order, then any others by name."""
    records = {}
    for path in sorted((Path(out) / "results").glob("*.json")):
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(record, dict) and "stage" in record:
            records[record["stage"]] = record
    order = [s for s in STAGES if s in records] + sorted(s for s in records if s not in STAGES)
    return [records[s] for s in order]


def write_outputs(records, out: Path):
    """Write each record's JSON and plots, then regenerate RESULTS.md from every stored record
    (so a report always covers every stage that was ever run into ``out``, newest run each)."""
    from sgbake.io.atomic import write_text

    out = Path(out)
    for record in records:
        name = record["stage"]
        stored_path = out / "results" / f"{name}.json"
        if record["status"] == "skipped" and stored_path.exists():
            continue  # not run for lack of time: keep the stage's last real result
        if record["status"] != "ok" and not record.get("result"):
            record = _keep_previous(record, stored_path)
        plots = {}
        result = record.get("result")
        if result:
            for kind, fn in (("pareto", plot_pareto), ("scaling", plot_scaling)):
                try:
                    path = fn(result, out / "plots" / f"{name}_{kind}.png")
                except Exception as exc:  # a plot must not lose the numbers
                    record.setdefault("problems", []).append(f"{kind} plot failed: {exc}")
                    path = None
                if path is not None:
                    plots[kind] = f"plots/{path.name}"
        record["plots"] = plots
        write_text(out / "results" / f"{name}.json", json.dumps(jsonable(record), indent=1) + "\n")
    write_text(out / "RESULTS.md", render_report(load_records(out)))


def _keep_previous(record: dict, stored_path: Path) -> dict:
    """A run that produced nothing (timeout without a partial result, failure, invalid) keeps the
    stage's last result that has one, marked: the report shows this run's status and error and,
    under them, the previous result with its own date and commit (its rows keep their stamps)."""
    try:
        old = json.loads(stored_path.read_text())
    except (OSError, ValueError):
        return record
    if not isinstance(old, dict) or not old.get("result"):
        return record
    prev = old.get("previous_result_of") or {k: old.get(k) for k in
                                              ("status", "mode", "date", "commit", "wall_s")}
    record = dict(record)
    record["result"] = old["result"]
    record["previous_result_of"] = prev
    return record


def render_report(records) -> str:
    """RESULTS.md from stage records (see ``write_outputs``)."""
    lines = ["# sgbake benchmark results", "",
             "Generated by `python -m benchmarks` (see `benchmarks/README.md`); do not edit by hand. "
             "Each stage shows its newest run; every row names the commit and machine that produced "
             "it. Timings are wall-clock on a shared machine (other work was running): compare rows "
             "of the same run, and ratios rather than absolute times.", ""]
    machines = {}
    for r in records:
        m = r.get("machine") or {}
        if m.get("id"):
            machines[m["id"]] = m
    if machines:
        lines += ["## Machines", "", "| id | CPU | cores | RAM (GiB) | OS | Python |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for m in machines.values():
            lines.append(f"| {_md_escape(m['id'])} | {_md_escape(m.get('cpu'))} | {m.get('cores')} | "
                         f"{m.get('ram_gib')} | {_md_escape(m.get('os'))} | {m.get('python')} |")
        lines.append("")
    lines += ["## Summary", "",
              "| stage | status | mode | wall (s) | peak RSS (MB) | rows | checks passed | commit | date |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in records:
        res = r.get("result") or {}
        checks = res.get("checks") or []
        passed = sum(1 for c in checks if isinstance(c, dict) and c.get("passed"))
        status = r["status"] + (" (previous result shown)" if r.get("previous_result_of") else "")
        lines.append(f"| [{r['stage']}](#{_anchor(r['stage'])}) | {status} | {r.get('mode')} | "
                     f"{_fmt(r.get('wall_s'))} | {_fmt(r.get('peak_rss_mb'))} | "
                     f"{len(res.get('rows', []))} | {f'{passed}/{len(checks)}' if checks else '–'} | "
                     f"{r.get('commit')} | {r.get('date')} |")
    lines.append("")
    lines += _coverage(records)
    for r in records:
        lines += _render_stage(r)
    return "\n".join(lines).rstrip() + "\n"


def baseline_evidence(result: dict) -> tuple[dict, dict]:
    """Where a stage result measures each baseline of ``REQUIRED_BASELINES``.

    Returns ``(measured, mentioned)``: for each baseline a list of places, e.g.
    ``'2 rows, baseline "SH order 2" (ratios)'`` or ``'check "end-to-end >= 80 % of raw
    Embree"'``; ``mentioned`` lists notes that name a baseline nowhere measured in this result.
    The sources, most direct first: rows' ``baseline`` (a competitor with time and error, so the
    report gives ratios), rows' ``error_name`` (the baseline is the reference sgbake is measured
    against), scaling entries' ``name``/``baseline``, check names, table names and header rows,
    and keys of result entries outside the contract.
    """
    found = {name: [] for name in REQUIRED_BASELINES}
    mentioned = {name: [] for name in REQUIRED_BASELINES}
    places = []  # (lowercase text to search, description)
    rows = [r for r in result.get("rows", []) if isinstance(r, dict)]
    for key in ("baseline", "error_name"):
        counts, kinds = {}, {}
        for row in rows:
            value = row.get(key)
            if value in (None, "") or (key == "error_name" and row.get("baseline") not in (None, "")):
                continue
            counts[str(value)] = counts.get(str(value), 0) + 1
            t, e = as_float(row.get("time_s")), as_float(row.get("error"))
            kinds.setdefault(str(value), set()).add(
                "ratios" if t is not None and e is not None else "time only" if t is not None
                else "error only" if e is not None else "neither time nor error")
        for value, n in counts.items():
            what = ("sgbake's error measured against it" if key == "error_name" else
                    "ratios" if "ratios" in kinds[value] else ", ".join(sorted(kinds[value])))
            places.append((value.lower(), f'{n} row{"s" if n > 1 else ""}, {key.replace("_", " ")} '
                                          f'"{value}" ({what})'))
    for e in result.get("scaling", []) or []:
        if isinstance(e, dict):
            text = f"{e.get('name', '')} {e.get('baseline') or ''}"
            places.append((text.lower(), f'scaling entry "{e.get("name")}"'))
    for c in result.get("checks", []) or []:
        if isinstance(c, dict):
            places.append((str(c.get("name", "")).lower(), f'check "{c.get("name")}"'))
    for tname, table in (result.get("tables") or {}).items():
        header = str(table).strip().splitlines()[0] if isinstance(table, str) and table.strip() else ""
        header = header if header.startswith("|") else ""
        text = f"{tname} {header}" if isinstance(table, str) else f"{tname} {' '.join(_keys(table))}"
        places.append((text.lower(), f'table "{tname}"'))
    for key, value in result.items():
        if key in _RESULT_KEYS:
            continue
        for sub in [key] + _keys(value):
            places.append((str(sub).lower(), f'result["{key}"]' + (f'["{sub}"]' if sub != key else "")))
    for base, frags in REQUIRED_BASELINES.items():
        for text, where in places:
            if any(f in text for f in frags) and where not in found[base]:
                found[base].append(where)
    notes = " ".join(str(n) for n in result.get("notes", []) or []).lower()
    for base, frags in REQUIRED_BASELINES.items():
        if not found[base] and any(f in notes for f in frags):
            mentioned[base].append("notes")
    return found, mentioned


def _keys(value, depth: int = 2) -> list:
    """The keys of nested dicts (to ``depth`` levels): where a stage outside the contract names
    what it measured."""
    if not isinstance(value, dict) or depth == 0:
        return []
    out = []
    for k, v in value.items():
        out.append(k)
        out += _keys(v, depth - 1)
    return out


def _coverage(records) -> list[str]:
    """Which stage measured each baseline of issue #8, and exactly where (see
    ``baseline_evidence``); when none did, which stages' notes mention it."""
    found = {name: [] for name in REQUIRED_BASELINES}
    mentioned = {name: [] for name in REQUIRED_BASELINES}
    for r in records:
        measured, notes = baseline_evidence(r.get("result") or {})
        for base in REQUIRED_BASELINES:
            if measured[base]:
                found[base].append(f"{r['stage']}: " + "; ".join(measured[base][:4])
                                   + (f" (+{len(measured[base]) - 4} more)" if len(measured[base]) > 4 else ""))
            if notes[base]:
                mentioned[base].append(r["stage"])
    lines = ["## Baselines (issue #8)", "",
             "Where each baseline is measured: rows with a `baseline` are compared with sgbake as "
             "ratios in the stage's section; an `error name` row measures sgbake against the "
             "baseline as its reference; checks, tables, scaling entries and other result entries "
             "report it in the stage's own terms.", "",
             "| baseline | measured in | otherwise mentioned in |", "| --- | --- | --- |"]
    for base in REQUIRED_BASELINES:
        lines.append(f"| {base} | {_md_escape(' / '.join(found[base])) or '**not measured**'} | "
                     f"{', '.join(mentioned[base]) if not found[base] and mentioned[base] else '–'} |")
    return lines + [""]


def _anchor(name: str) -> str:
    return f"stage-{name.replace('_', '-')}"


def _render_stage(r: dict) -> list[str]:
    name = r["stage"]
    res = r.get("result") or {}
    title = res.get("title") or STAGES.get(name, {}).get("title") or name
    lines = [f'<a id="{_anchor(name)}"></a>', "", f"## {name}: {title}", ""]
    run_line = (f"Run: commit `{r.get('commit')}`, {r.get('machine', {}).get('id')}, {r.get('date')}, "
                f"{r.get('mode')} mode; status **{r['status']}**")
    if r.get("wall_s") is not None:
        run_line += f", {_fmt(r['wall_s'])} s wall"
    if r.get("cpu_s") is not None:
        run_line += f", {_fmt(r['cpu_s'])} s CPU"
    if r.get("peak_rss_mb") is not None:
        run_line += f", peak RSS {_fmt(r['peak_rss_mb'])} MB"
    lines += [run_line + ".", ""]
    if r.get("error"):
        lines += ["```", str(r["error"])[-2000:], "```", ""]
    prev = r.get("previous_result_of")
    if prev:
        lines += [f"**This run produced no result; shown below is the previous one** ({prev.get('mode')} "
                  f"mode, status {prev.get('status')}, commit `{prev.get('commit')}`, {prev.get('date')}, "
                  f"{_fmt(prev.get('wall_s'))} s wall).", ""]
    for p in r.get("problems") or []:
        lines.append(f"- problem in the result: {_md_escape(p)}")
    if r.get("problems"):
        lines.append("")
    if not res:
        return lines
    plots = r.get("plots") or {}
    if plots.get("pareto"):
        lines += [f"![{name} error against time]({plots['pareto']})", ""]
    checks = [c for c in res.get("checks", []) if isinstance(c, dict)]
    if checks:
        lines += ["| check | value | limit | passed |", "| --- | --- | --- | --- |"]
        for c in checks:
            lines.append(f"| {_md_escape(c.get('name'))} | {_fmt(c.get('value'))} | "
                         f"{_fmt(c.get('limit'))} | {'yes' if c.get('passed') else '**no**'} |")
        lines.append("")
    ratios = baseline_ratios(res.get("rows", []))
    if ratios:
        lines += ["Baselines against sgbake (ratio > 1: sgbake is better; time ratio: baseline time / "
                  "fastest sgbake setting at least as accurate; error ratio: baseline error / best "
                  "sgbake error at most as slow; a baseline with only a time or only an error is compared with the "
                  "slowest sgbake setting or the largest sgbake error of its group, see basis):", "",
                  "| baseline | setting | group | error name | time (s) | error | time ratio | error ratio | basis |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for b in ratios:
            lines.append(f"| {_md_escape(b['baseline'])} | {_md_escape(_fmt_setting(b['setting']))} | "
                         f"{_md_escape(b['group'])} | {_md_escape(b['error_name'])} | {_fmt(b['time_s'])} | "
                         f"{_fmt(b['error'])} | {_fmt(b['time_ratio'])} | {_fmt(b['error_ratio'])} | "
                         f"{_md_escape(b.get('basis', 'front'))} |")
        lines.append("")
    rows = res.get("rows", [])
    if rows and res.get("row_table", True):
        metric_keys = []
        for row in rows:
            for k in (row.get("metrics") or {}):
                if k not in metric_keys:
                    metric_keys.append(k)
        metric_keys = metric_keys[:8]
        header = ["method", "setting", "group", "time (s)", "error", "error name"] + metric_keys + ["commit · machine"]
        lines += ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
        limit = 80
        for row in rows[:limit]:
            metrics = row.get("metrics") or {}
            cells = [row.get("baseline") or "sgbake", _fmt_setting(row.get("setting", {})),
                     row.get("group") or "", _fmt(row.get("time_s")), _fmt(row.get("error")),
                     row.get("error_name", "")] + [_fmt(metrics.get(k)) for k in metric_keys]
            cells.append(f"{row.get('commit')} · {row.get('machine')}")
            lines.append("| " + " | ".join(_md_escape(c) for c in cells) + " |")
        if len(rows) > limit:
            lines.append(f"\n({len(rows) - limit} more rows in `results/{name}.json`.)")
        lines.append("")
    scaling = [e for e in res.get("scaling", []) if isinstance(e, dict)]
    if scaling:
        lines += ["| scaling | parameter | sizes | time (s) | time exponent (R²) | peak MB | memory exponent |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for e in scaling:
            sizes = e.get("sizes", [])
            times = e.get("time_s", [])
            peaks = e.get("peak_mb") or [None] * len(sizes)
            k, r2 = fit_exponent([as_float(s) for s in sizes], [as_float(t) for t in times])
            km, _ = fit_exponent([as_float(s) for s in sizes], [as_float(p) for p in peaks])
            lines.append(f"| {_md_escape(e.get('name'))} | {_md_escape(e.get('parameter', ''))} | "
                         f"{', '.join(_fmt(s) for s in sizes)} | {', '.join(_fmt(t) for t in times)} | "
                         f"{_fmt(k)} ({_fmt(r2)}) | {', '.join(_fmt(p) for p in peaks)} | {_fmt(km)} |"
                         if k is not None else
                         f"| {_md_escape(e.get('name'))} | {_md_escape(e.get('parameter', ''))} | "
                         f"{', '.join(_fmt(s) for s in sizes)} | {', '.join(_fmt(t) for t in times)} | – | "
                         f"{', '.join(_fmt(p) for p in peaks)} | – |")
        lines.append("")
        if plots.get("scaling"):
            lines += [f"![{name} scaling]({plots['scaling']})", ""]
    for tname, table in (res.get("tables") or {}).items():
        lines += [f"### {tname}", ""] + _render_value(table) + [""]
    other = {k: v for k, v in res.items() if k not in _RESULT_KEYS}
    if other:
        # entries outside the contract: shown, not lost (the stage should move them to
        # rows, tables or notes)
        lines += ["### Other results", "",
                  f"Entries of the result outside the stage contract ({', '.join(other)}):", ""]
        scalars = {k: v for k, v in other.items() if not isinstance(v, (dict, list))}
        if scalars:
            lines += _render_value(scalars) + [""]
        for k, v in other.items():
            if k not in scalars:
                lines += [f"`{k}`:", ""] + _render_value(v) + [""]
    notes = res.get("notes") or []
    if notes:
        lines += [f"- {_md_escape(n)}" for n in notes] + [""]
    return lines


def _render_value(value) -> list[str]:
    """Markdown for a table value: a string as it is; a dict of scalars as a key/value table; a
    dict of dicts as a table with one row per outer key; a list of dicts as a table with one row
    per entry; anything else as JSON."""
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("{"):  # a dict passed through json.dumps: render it as a dict
            try:
                parsed = json.loads(text)
            except ValueError:
                parsed = None
            if isinstance(parsed, dict):
                return _render_value(parsed)
        return [text]
    if isinstance(value, dict) and value and all(isinstance(v, dict) for v in value.values()):
        cols = []
        for v in value.values():
            cols += [k for k in v if k not in cols]
        out = ["| | " + " | ".join(_md_escape(c) for c in cols) + " |", "|" + " --- |" * (len(cols) + 1)]
        for k, v in value.items():
            out.append(f"| {_md_escape(k)} | " + " | ".join(_md_escape(_fmt_cell(v.get(c))) for c in cols) + " |")
        return out
    if isinstance(value, dict) and value and not any(isinstance(v, (dict, list)) for v in value.values()):
        out = ["| key | value |", "| --- | --- |"]
        out += [f"| {_md_escape(k)} | {_md_escape(_fmt_cell(v))} |" for k, v in value.items()]
        return out
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        cols = []
        for v in value:
            cols += [k for k in v if k not in cols and not isinstance(v[k], (dict, list))]
        out = ["| " + " | ".join(_md_escape(c) for c in cols) + " |", "|" + " --- |" * len(cols)]
        out += ["| " + " | ".join(_md_escape(_fmt_cell(v.get(c))) for c in cols) + " |" for v in value[:200]]
        if len(value) > 200:
            out.append(f"\n({len(value) - 200} more entries in the JSON result.)")
        return out
    return ["```", json.dumps(jsonable(value), indent=1)[:4000], "```"]


def _fmt_cell(value) -> str:
    return _fmt(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else (
        "–" if value is None else str(value))


# --------------------------------------------------------------------------------------------
# entry points
# --------------------------------------------------------------------------------------------

def partial(result: dict):
    """Save a stage's result so far; if the stage is then killed at its timeout, the report shows
    this (status ``timeout``, marked partial) instead of nothing. Cheap; call it after each
    measured setting. Does nothing outside the harness."""
    path = os.environ.get("SGBAKE_BENCH_PARTIAL")
    if not path:
        return
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump({"result": jsonable(result)}, f)
    os.replace(tmp, path)


class Budget:
    """The time a stage may take, from ``SGBAKE_BENCH_BUDGET_S`` (set by the harness; ``default``
    when run by hand). ``Budget().left()`` is the seconds left; ``spent(fraction)`` says when to
    stop starting new work, so that a stage returns partial results instead of being killed."""

    def __init__(self, default: float = float("inf")):
        try:
            self.total = float(os.environ.get("SGBAKE_BENCH_BUDGET_S", default))
        except ValueError:
            self.total = default
        self.start = time.perf_counter()

    def left(self) -> float:
        return self.total - (time.perf_counter() - self.start)

    def spent(self, fraction: float = 0.8) -> bool:
        return time.perf_counter() - self.start > fraction * self.total


def measure(fn, *args, repeats: int = 3, **kwargs):
    """Median wall time of ``fn(*args, **kwargs)`` over ``repeats`` calls and the last result.

    For stage modules: ``t, value = measure(f, x, repeats=5)``.
    """
    times, value = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        value = fn(*args, **kwargs)
        times.append(time.perf_counter() - t0)
    times.sort()
    return times[len(times) // 2], value


class PeakMemory:
    """Peak resident memory of a block, in MB above the resident size at its start.

    Linux: resets the kernel's high-water mark (``/proc/self/clear_refs``, value 5) and reads
    ``VmHWM``; elsewhere, or when that is refused, falls back to ``tracemalloc``'s peak (which sees
    numpy's buffers but not memory allocated inside numba kernels).
    """

    def __enter__(self):
        self.mb = None
        self._proc = False
        try:
            Path("/proc/self/clear_refs").write_text("5")
            self._start = _proc_status_mb("VmRSS")
            self._proc = self._start is not None
        except OSError:
            pass
        if not self._proc:
            import tracemalloc

            tracemalloc.start()
            tracemalloc.reset_peak()
        return self

    def __exit__(self, *exc):
        if self._proc:
            hwm = _proc_status_mb("VmHWM")
            self.mb = max(hwm - self._start, 0.0) if hwm is not None else None
        else:
            import tracemalloc

            self.mb = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
        return False


def _proc_status_mb(key: str):
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def main(argv=None) -> int:
    """``python -m benchmarks``: see ``benchmarks/README.md``."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks",
                                     description="Run the sgbake benchmark suite.")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", dest="mode", action="store_const", const="quick",
                      help="small sizes, under 3 minutes in all (default)")
    mode.add_argument("--full", dest="mode", action="store_const", const="full",
                      help="every stage at every size")
    parser.add_argument("--stage", action="append", metavar="NAME",
                        help="run only this stage (repeatable); the others keep their stored results")
    parser.add_argument("--out", default=str(BENCH_DIR),
                        help="folder for results/, plots/ and RESULTS.md (default: benchmarks/)")
    parser.add_argument("--timeout", type=float, default=None,
                        help="timeout per stage in seconds (default: per stage and mode)")
    parser.add_argument("--report-only", action="store_true",
                        help="regenerate the plots and RESULTS.md from the stored results/*.json")
    parser.add_argument("--list", action="store_true", help="list the stages and exit")
    args = parser.parse_args(argv)
    mode_name = args.mode or "quick"
    if args.list:
        for name, spec in STAGES.items():
            print(f"{name:16s} {spec['title']}")
        return 0
    out = Path(args.out)
    if args.report_only:
        # plots and RESULTS.md again from the stored results (after a change of the report code)
        write_outputs(load_records(out), out)
        print(f"[bench] wrote {out / 'RESULTS.md'}")
        return 0
    stages = args.stage or list(STAGES)
    unknown = [s for s in stages if s not in STAGES and "." not in s]
    if unknown:
        parser.error(f"unknown stage {unknown[0]!r}; stages: {', '.join(STAGES)}")
    timeouts = {s.rsplit('.', 1)[-1]: args.timeout for s in stages} if args.timeout else None
    records = run_suite(stages, mode_name, out, timeouts=timeouts)
    failed = [r["stage"] for r in records if r["status"] in ("failed", "invalid")]
    return 1 if failed and args.stage else 0


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "child":
        try:
            sys.exit(_child(sys.argv[2], sys.argv[3], sys.argv[4]))
        except SystemExit:
            raise
        except BaseException:
            traceback.print_exc()
            sys.exit(1)
    sys.exit(main())
