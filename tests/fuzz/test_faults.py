"""Faults at random moments of a real bake (:mod:`fuzz_faults`): SIGKILL and SIGINT, two bakes
into one folder, a full and a read-only disk. Minutes long, so they run only when asked for
(``pytest -m faults``) and in ``python -m benchmarks --stage hostile_input``, whose counts are in
benchmarks/RESULTS.md; the corpus's fast cases run in every CI run (test_corpus.py)."""

from __future__ import annotations

import pytest

from tests.fuzz import fuzz_faults

pytestmark = [pytest.mark.faults, pytest.mark.slow]


def test_kills_and_interrupts_leave_a_result_or_none(tmp_path):
    counts = fuzz_faults.kills(tmp_path, n_kill=20, n_int=5, seed=1)
    assert counts["kills"] == 20 and counts["interrupts"] == 5
    assert not counts["bad"], counts["bad"]
    assert counts["rerun"] == "valid"


def test_two_bakes_into_one_folder(tmp_path):
    result = fuzz_faults.concurrent(tmp_path)
    assert result["clean"] and result["one_completed"], result
    assert result["state"] == "valid"


def test_full_and_read_only_disks_fail_cleanly(tmp_path):
    try:
        results = fuzz_faults.full_and_readonly(tmp_path)
    except PermissionError as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    bad = {k: v for k, v in results.items() if v["exit"] != 1 or not v["one_line"] or v["left"]}
    assert not bad, bad
