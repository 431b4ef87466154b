"""Run corpus cases in one interpreter, as the ``sgbake`` command line, and report each as JSON.

``python tests/fuzz/fuzz_runner.py CASES.json RESULTS.jsonl [FIRST]`` runs the cases from index FIRST.
Before each case it writes ``{"start": id}`` and probes ``<marker dir>/<id>`` (a path that does not
exist: strace shows the probe, which splits its log by case); after, ``{"id", "exit", "stderr",
"stdout", "exception", "seconds"}``. A crash or a hang kills this process: the supervisor
(:mod:`fuzz_supervise`) sees a start without a result, records the case and starts again after it.
"""

from __future__ import annotations

import io
import json
import os
import sys
import time
import traceback


def run_case(main, argv):
    """``sgbake ARGV`` as the console script runs it; returns (exit code, stdout, stderr, exception)."""
    out, err = io.StringIO(), io.StringIO()
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = out, err
    code, exception = 0, None
    try:
        main.main(args=list(argv), prog_name="sgbake", standalone_mode=True)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException as exc:  # anything that escapes the CLI's own handling is a defect
        code = -1
        exception = "".join(traceback.format_exception(exc))[-4000:]
    finally:
        sys.stdout, sys.stderr = saved
    return code, out.getvalue()[-4000:], err.getvalue()[-4000:], exception


def main_loop(cases_path: str, results_path: str, first: int = 0):
    from sgbake.cli import cli as main

    cases = json.loads(open(cases_path).read())
    marker = os.environ.get("SGBAKE_FUZZ_MARKERS", "/nonexistent-sgbake-fuzz-marker")
    with open(results_path, "a", buffering=1) as results:
        for case in cases[first:]:
            results.write(json.dumps({"start": case["id"]}) + "\n")
            os.path.exists(f"{marker}/{case['id']}")          # strace sees this probe: the case starts
            try:
                os.open(f"{marker}/{case['id']}", os.O_RDONLY)
            except OSError:
                pass
            t0 = time.perf_counter()
            code, stdout, stderr, exception = run_case(main, case["argv"])
            results.write(json.dumps({"id": case["id"], "exit": code, "stdout": stdout, "stderr": stderr,
                                      "exception": exception, "seconds": time.perf_counter() - t0}) + "\n")
        try:
            os.open(f"{marker}/__end__", os.O_RDONLY)
        except OSError:
            pass


if __name__ == "__main__":
    main_loop(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 0)
