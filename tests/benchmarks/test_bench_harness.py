"""Smoke subset of the benchmark suite: the harness on synthetic stages, and tiny real stages.

The synthetic stages have known answers (a power law of known exponent, a known Pareto front, a
known allocation), so the harness's analysis is checked against them, not only run.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from benchmarks import harness

ROOT = Path(__file__).resolve().parents[2]

SYNTH = '''
import time
import numpy as np

def run(mode="quick"):
    # 160 MB touched: the harness must see it in the child's peak RSS.
    block = np.ones((20, 1 << 20))
    rows = []
    for k in (1, 2, 4, 8, 16):
        rows.append({"setting": {"K": k}, "time_s": 0.01 * k, "error": 1.0 / k,
                     "error_name": "rel. L2", "baseline": None, "group": "map A"})
    # dominated by K=4 (slower and worse): off the front
    rows.append({"setting": {"K": 3}, "time_s": 0.05, "error": 0.5, "error_name": "rel. L2",
                 "baseline": None, "group": "map A"})
    rows.append({"setting": {"order": 2}, "time_s": 0.08, "error": 0.3, "error_name": "rel. L2",
                 "baseline": "SH order 2", "group": "map A"})
    sizes = [256, 512, 1024, 2048]
    return {"stage": "synth", "title": "Synthetic stage", "rows": rows,
            "tables": {"extra": "| a | b |\\n| --- | --- |\\n| 1 | 2 |"},
            "notes": ["a note", float(block.sum())],
            "scaling": [{"name": "power", "parameter": "width", "sizes": sizes,
                         "time_s": [1e-6 * s ** 1.5 for s in sizes],
                         "peak_mb": [1e-3 * s ** 2 for s in sizes]}],
            "checks": [{"name": "always", "value": 1.0, "limit": 2.0, "passed": True}]}
'''

BROKEN = '''
def run(mode="quick"):
    raise RuntimeError("stage exploded on purpose")
'''

HANGS = '''
import time
from benchmarks.harness import partial

def run(mode="quick"):
    partial({"rows": [{"setting": {"n": 1}, "time_s": 0.5, "error": 0.1}]})
    time.sleep(60)
'''



@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    mods = tmp_path_factory.mktemp("stages")
    pkg = mods / "synthpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name, src in (("synth", SYNTH), ("broken", BROKEN), ("hangs", HANGS)):
        (pkg / f"{name}.py").write_text(textwrap.dedent(src))
    out = tmp_path_factory.mktemp("out")
    stages = ["synthpkg.synth", "synthpkg.broken", "synthpkg.hangs", "synthpkg.absent"]
    records = harness.run_suite(stages, "quick", out, extra_path=[mods],
                                timeouts={"hangs": 2.0, "synth": 60, "broken": 60, "absent": 60},
                                log=lambda *_: None)
    return {r["stage"]: r for r in records}, out


def test_statuses_of_good_broken_hanging_and_missing_stages(suite):
    records, _ = suite
    assert records["synth"]["status"] == "ok"
    assert records["broken"]["status"] == "failed"
    assert "stage exploded on purpose" in records["broken"]["error"]
    assert records["hangs"]["status"] == "timeout"
    assert records["hangs"]["wall_s"] < 20  # killed at 2 s, not left to sleep its 60 s
    # what it saved with partial() before hanging is kept, and marked
    assert records["hangs"]["result"]["rows"][0]["setting"] == {"n": 1}
    assert "partial result" in records["hangs"]["problems"][0]
    assert records["absent"]["status"] == "missing"


def test_validation_keeps_and_flags_nan_and_foreign_rows():
    result = harness.jsonable({"rows": [{"setting": {"x": 1}, "time_s": 0.1, "error": float("nan")},
                                        {"function": "sgEvaluate", "max_error": 1e-7}]})
    clean, problems = harness.validate_result(result, "s")
    # a NaN error is kept and flagged, never silently dropped
    assert clean["rows"][0]["error"] == "nan"
    assert any("error is 'nan'" in p for p in problems)
    # a row in another shape keeps its keys as the setting
    assert clean["rows"][1]["setting"] == {"function": "sgEvaluate", "max_error": 1e-7}
    assert any("no 'setting'" in p for p in problems)
    assert harness.validate_result([1, 2], "s")[1] == ["run() returned list, not a dict"]


def test_peak_memory_and_stamps(suite):
    records, _ = suite
    rec = records["synth"]
    # the child touched 160 MiB = 168 MB on top of the interpreter
    assert rec["peak_rss_mb"] >= 160
    assert rec["wall_s"] > 0 and rec["cpu_s"] > 0
    row = rec["result"]["rows"][0]
    assert row["commit"] == harness.commit_id()
    assert row["machine"] == harness.machine_info()["id"]
    assert rec["machine"]["cores"] >= 1


def test_json_markdown_and_plots_written(suite):
    records, out = suite
    stored = json.loads((out / "results" / "synth.json").read_text())
    assert stored["status"] == "ok" and len(stored["result"]["rows"]) == 7
    md = (out / "RESULTS.md").read_text()
    for name in ("synth", "broken", "hangs", "absent"):
        assert f"## {name}" in md
    assert "stage exploded on purpose" in md and "killed after 2 s" in md
    assert "| 1 | 2 |" in md and "a note" in md
    for kind in ("pareto", "scaling"):
        png = out / "plots" / f"synth_{kind}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"plots/synth_{kind}.png" in md
    # the exponents of the synthetic power laws: 1.5 (time) and 2 (memory), fit R^2 = 1
    assert "| power | width |" in md
    line = next(l for l in md.splitlines() if l.startswith("| power | width |"))
    assert "| 1.5 (1) |" in line and line.rstrip().endswith("| 2 |")


def test_baseline_ratio_against_known_front(suite):
    records, _ = suite
    (ratio,) = harness.baseline_ratios(records["synth"]["result"]["rows"])
    # SH order 2: error 0.3 in 0.08 s. The fastest sgbake setting with error <= 0.3 is K=4
    # (0.25 in 0.04 s): time ratio 2. The best sgbake error within 0.08 s is K=8 (0.125): 2.4.
    assert ratio["baseline"] == "SH order 2"
    assert ratio["time_ratio"] == pytest.approx(2.0)
    assert ratio["error_ratio"] == pytest.approx(2.4)


def test_pareto_front_matches_brute_force():
    rng = np.random.default_rng(3)
    pts = [tuple(p) for p in rng.uniform(0.01, 1.0, (200, 2))]
    front = set(harness.pareto_front(pts))
    for i, (t, e) in enumerate(pts):
        dominated = any(t2 <= t and e2 <= e and (t2, e2) != (t, e) for t2, e2 in pts)
        assert (i in front) == (not dominated)


def test_fit_exponent_recovers_a_power_law():
    sizes = [5e3, 5e4, 5e5]
    k, r2 = harness.fit_exponent(sizes, [3e-7 * s ** 1.2 for s in sizes])
    assert k == pytest.approx(1.2, abs=1e-12) and r2 == pytest.approx(1.0)
    assert harness.fit_exponent([10], [1.0]) == (None, None)
    assert harness.fit_exponent([10, 20], [0.0, None]) == (None, None)


def test_peak_memory_context_sees_a_numpy_allocation():
    with harness.PeakMemory() as mem:
        a = np.ones(1 << 24)  # 128 MiB
        a += 1
    del a
    assert mem.mb is not None and 100 <= mem.mb <= 1000


def test_command_line_lists_stages_and_rejects_unknown():
    env_py = sys.executable
    listed = subprocess.run([env_py, "-m", "benchmarks", "--list"], cwd=ROOT, capture_output=True,
                            text=True, timeout=60)
    assert listed.returncode == 0
    for name in harness.STAGES:
        assert name in listed.stdout
    bad = subprocess.run([env_py, "-m", "benchmarks", "--stage", "nonesuch"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "unknown stage 'nonesuch'" in bad.stderr


def test_sg_micro_tiny_sizes_are_sane():
    from benchmarks import sg_micro

    result = sg_micro.run("smoke")
    rows = result["rows"]
    assert {r["setting"]["impl"] for r in rows} >= {"numpy", "numba 1 thread"}
    for r in rows:
        assert r["time_s"] > 0 and math.isfinite(r["metrics"]["evals_per_s"])
        # exact up to rounding: the kernels compute the numpy value
        assert r["metrics"]["max_rel_diff"] < 1e-13
    assert "Evaluations per second" in result["tables"]


def test_stability_smoke_sweep_has_no_nonfinite_and_known_eq12_error():
    from benchmarks import stability

    data = stability.sweep_all("smoke", functions=["evaluate", "inner_product", "halfspace_fraction"])
    for name, d in data.items():
        assert d["nonfinite"] == 0 and d["cases"] > 0
    assert data["inner_product"]["worst"][0] < 1e-9  # exact identity vs quadrature
    # Published (REFERENCES.md): 1.2 % of the peak at (10, 10); quadrature-verified here.
    err, _ = stability.convolution_error(10.0, 10.0)
    assert err == pytest.approx(0.012, rel=0.05)


def test_scaling_kernel_entry_is_roughly_linear():
    from benchmarks import scaling

    result = scaling.run("smoke", entries=["sg kernel"])
    (entry,) = result["scaling"]
    assert all(t > 0 for t in entry["time_s"])
    k, _ = harness.fit_exponent(entry["sizes"], entry["time_s"])
    # N directions x 32 lobes is linear in N; a shared, loaded machine and tiny sizes (fixed
    # call overhead) leave a wide margin.
    assert 0.3 < k < 1.7
