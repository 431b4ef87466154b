"""Run a corpus through :mod:`fuzz_runner` under ``strace`` and judge every case.

The runner runs in its own process (as a user runs ``sgbake``); a crash (a signal, an abort) or a
hang (no result within the case's timeout) ends that process, is recorded against the case that
started, and the runner starts again at the next case. ``strace -f -e trace=open,openat,openat2``
logs every file the process and its children open; the runner's probes of
``<markers>/<case id>`` split the log by case, so each case's successful opens of its forbidden
paths are counted.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

RUNNER = Path(__file__).with_name("fuzz_runner.py")
_OPEN = re.compile(r'^(\d+)\s+(?:\d+:\d+:\d+\.\d+\s+)?open(?:at2?)?\((?:[A-Z_]+|-?\d+), "((?:[^"\\]|\\.)*)"[^=]*=\s*(-?\d+)')


@dataclasses.dataclass
class Verdict:
    id: str
    family: str
    expect: str
    outcome: str            # pass | traceback | crash | hang | partial | wrong-success | wrong-failure | not-one-line
    exit: int | None
    stderr: str
    seconds: float
    forbidden_opens: list

    @property
    def ok(self) -> bool:
        return self.outcome == "pass" and not self.forbidden_opens


def run_corpus(cases, root: Path, *, use_strace: bool = True, python=sys.executable) -> list[Verdict]:
    """Run ``cases`` (list of :class:`fuzz_corpus.Case`) from folder ``root``; one verdict per case."""
    root = Path(root)
    cases_path = root / "cases.json"
    cases_path.write_text(json.dumps([c.to_json() for c in cases]))
    results_path = root / "results.jsonl"
    results_path.unlink(missing_ok=True)
    markers = root / "markers-do-not-create"
    strace = shutil.which("strace") if use_strace else None
    logs, first, attempt = [], 0, 0
    while first < len(cases):
        log = root / f"strace-{attempt}.log"
        status = _run_from(cases, first, python, cases_path, results_path, markers, strace, log, root)
        logs.append(log)
        done = _results(results_path)
        started = [r["start"] for r in done if "start" in r]
        finished = {r["id"] for r in done if "id" in r}
        if status == "complete" and all(s in finished for s in started):
            break
        stuck = next((s for s in started if s not in finished), None)
        if stuck is None:  # died between cases: start after the last one that finished
            stuck_index = max((i for i, c in enumerate(cases) if c.id in finished), default=first - 1)
            first = stuck_index + 1
        else:
            with open(results_path, "a") as f:
                f.write(json.dumps({"id": stuck, "died": status}) + "\n")
            first = next(i for i, c in enumerate(cases) if c.id == stuck) + 1
        attempt += 1
    opens = _opens_by_case(logs, str(markers)) if strace else {}
    return judge(cases, _results(results_path), opens, root)


def _run_from(cases, first, python, cases_path, results_path, markers, strace, log, root) -> str:
    """Run the runner from case ``first``; 'complete', 'crash' or 'hang'."""
    cmd = [python, str(RUNNER), str(cases_path), str(results_path), str(first)]
    if strace:
        cmd = [strace, "-f", "-qq", "-e", "trace=open,openat,openat2", "-o", str(log)] + cmd
    env = dict(os.environ, SGBAKE_FUZZ_MARKERS=str(markers), PYTHONFAULTHANDLER="1")
    with open(root / "runner-stderr.log", "ab") as err:
        proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=subprocess.DEVNULL, stderr=err,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        by_id = {c.id: c for c in cases}
        while True:
            try:
                code = proc.wait(timeout=1.0)
                return "complete" if code == 0 else "crash"
            except subprocess.TimeoutExpired:
                pass
            current = _current(results_path)
            if current and time.time() - current[1] > by_id[current[0]].timeout:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                return "hang"


def _results(path: Path) -> list:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass  # a line cut by a kill
    return out


def _current(path: Path):
    """(id, start time) of the case running now, or None."""
    rows = _results(path)
    if rows and "start" in rows[-1]:
        return rows[-1]["start"], path.stat().st_mtime
    return None


def _opens_by_case(logs, markers: str) -> dict:
    """case id -> paths opened successfully while it ran."""
    opens, current = {}, None
    for log in logs:
        if not log.exists():
            continue
        for line in log.read_text(errors="replace").splitlines():
            m = _OPEN.match(line)
            if not m:
                continue
            path, result = m.group(2), int(m.group(3))
            if path.startswith(markers + "/"):
                current = path[len(markers) + 1:]
                continue
            if current is not None and result >= 0:
                opens.setdefault(current, set()).add(path)
    return opens


#: Left by design after a failed command: the bake's lock file (flock; removing it would race
#: with a waiting bake) and stage cache entries completed before the failure (reused next time).
_NOT_OUTPUTS = (".sgbake.lock",)


def _files_under(folder: Path) -> list:
    if not folder.exists():
        return []
    return [p for p in folder.rglob("*") if p.is_file() and p.name not in _NOT_OUTPUTS
            and ".sgbake-cache" not in p.parts]


def judge(cases, results, opens, root: Path) -> list[Verdict]:
    by_id = {}
    for row in results:
        if "id" in row:
            by_id[row["id"]] = row
    verdicts = []
    for case in cases:
        row = by_id.get(case.id, {"died": "not run"})
        forbidden = sorted(p for p in opens.get(case.id, ()) if _is_forbidden(p, case.forbidden, root))
        verdicts.append(Verdict(case.id, case.family, case.expect, _outcome(case, row, root), row.get("exit"),
                                row.get("stderr", "") or row.get("exception") or "", row.get("seconds", 0.0),
                                forbidden))
    return verdicts


def _is_forbidden(path: str, forbidden, root: Path) -> bool:
    outside = str(Path(root) / "outside")
    real = os.path.realpath(path) if not path.startswith("/dev/") else path
    return path in forbidden or real in forbidden or real.startswith(outside + "/")


def _outcome(case, row, root: Path) -> str:
    if "died" in row:
        return "hang" if row["died"] == "hang" else "crash"
    stderr = row.get("stderr", "")
    if row.get("exception") or "Traceback" in stderr or "internal error" in stderr:
        return "traceback"
    code = row["exit"]
    outputs = root / "out" / case.id
    if case.expect == "invalid":  # sgbake validate: a report of the problems on stdout, exit 1
        if code == 0:
            return "wrong-success"
        if code != 1 or "problem(s)" not in row.get("stdout", ""):
            return "wrong-failure"
        return "pass"
    if case.expect == "error":
        if code == 0:
            return "wrong-success"
        if code not in case.exit:
            return "wrong-failure"
        errors = [line for line in stderr.splitlines() if line.startswith("sgbake: error:")]
        if len(errors) != 1:
            return "not-one-line"
        if _files_under(outputs):
            return "partial"
        return "pass"
    if code != 0:
        return "wrong-failure"
    if any(not Path(p).exists() for p in case.present):
        return "partial"
    if case.expect == "warn" and "warning" not in stderr.lower():
        return "no-warning"
    return "pass"


def report(verdicts) -> dict:
    """Counts by outcome and family, and the failing cases (for the test's message and RESULTS)."""
    counts, families = {}, {}
    for v in verdicts:
        key = v.outcome if not v.forbidden_opens or v.outcome != "pass" else "read-outside"
        counts[key] = counts.get(key, 0) + 1
        fam = families.setdefault(v.family, {"cases": 0, "failed": 0})
        fam["cases"] += 1
        fam["failed"] += 0 if v.ok else 1
    failing = [dataclasses.asdict(v) for v in verdicts if not v.ok]
    return {"cases": len(verdicts), "counts": counts, "families": families,
            "opens_outside": sum(len(v.forbidden_opens) for v in verdicts), "failing": failing}
