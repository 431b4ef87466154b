"""The hostile-input corpus (:mod:`fuzz_corpus`) run through the real ``sgbake`` command line in its
own process under strace (:mod:`fuzz_supervise`): no traceback, crash, hang, partial output, wrong
success or read outside the allowed roots, in any family. One test per family, so the families
run in parallel under xdist; the corpus is generated afresh in a temporary folder each run."""

from __future__ import annotations

import json
import shutil
import sys

import pytest

from tests.conftest import require_or_skip
from tests.fuzz import fuzz_corpus, fuzz_supervise

#: Each family's least case count: the corpus as a whole has at least 300.
MIN_CASES = {"images": 60, "meshes": 80, "options": 60, "scenes": 60, "baked": 80, "glsl": 20}


@pytest.fixture(scope="module")
def strace():
    if shutil.which("strace") is None:
        require_or_skip("strace not found (apt-get install strace): reads outside the scene are not counted")
    return True


def _failures(report) -> str:
    lines = [f"{f['id']}: {f['outcome']} (exit {f['exit']}), opened {f['forbidden_opens']}: "
             f"{' | '.join(f['stderr'].strip().splitlines()[-2:])[:240]}" for f in report["failing"]]
    return "\n".join(lines[:40])


@pytest.mark.parametrize("family", fuzz_corpus.FAMILIES)
def test_family(family, tmp_path, strace):
    corpus = fuzz_corpus.build(tmp_path, (family,), python=sys.executable)
    cases = [c for c in corpus.cases if c.family == family]
    assert len(cases) >= MIN_CASES[family]
    verdicts = fuzz_supervise.run_corpus(cases, tmp_path)
    report = fuzz_supervise.report(verdicts)
    (tmp_path / "report.json").write_text(json.dumps(report, indent=1))
    assert not report["failing"], f"{len(report['failing'])} of {len(cases)} cases failed:\n{_failures(report)}"
    assert report["opens_outside"] == 0


def test_supervisor_catches_what_it_must(tmp_path, strace):
    """The judge itself: an open of a forbidden path is counted, a wrong success and a traceback
    are failures, and a hang is cut at its timeout and the next case still runs."""
    c = fuzz_corpus.Corpus(tmp_path)
    env = fuzz_corpus.write_image(str(c.inputs / "env.hdr"), fuzz_corpus.latlong(64, 32))
    cases = [
        fuzz_corpus.Case("opens", "x", ["light", "/etc/passwd", "-o", c.out("opens", "l")], "error",
                         forbidden=["/etc/passwd"]),
        fuzz_corpus.Case("succeeds", "x", ["glsl", "bundle", "-o", c.out("succeeds", "b.glsl")], "error"),
        fuzz_corpus.Case("fails", "x", ["glsl", "bundle", "-o", c.out("fails", "b.glsl"), "--profile", "999"], "ok"),
        # a real fit that takes longer than its (tiny) timeout stands in for a hang
        fuzz_corpus.Case("hangs", "x", ["light", env, "-o", c.out("hangs", "l"), "--lobes", "64"], "ok", timeout=0.3),
        fuzz_corpus.Case("after", "x", ["glsl", "bundle", "-o", c.out("after", "b.glsl")], "ok",
                         present=[c.out("after", "b.glsl")]),
    ]
    by_id = {v.id: v for v in fuzz_supervise.run_corpus(cases, tmp_path)}
    assert by_id["opens"].forbidden_opens == ["/etc/passwd"] and not by_id["opens"].ok
    assert by_id["succeeds"].outcome == "wrong-success"
    assert by_id["fails"].outcome == "wrong-failure"
    assert by_id["hangs"].outcome == "hang"
    assert by_id["after"].outcome == "pass"
