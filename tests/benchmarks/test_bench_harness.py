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
    # a row in another shape keeps its keys: labels as the setting, measured floats as metrics
    assert clean["rows"][1]["setting"] == {"function": "sgEvaluate"}
    assert clean["rows"][1]["metrics"] == {"max_error": 1e-7}
    assert any("no 'setting'" in p and "(function)" in p and "(max_error)" in p for p in problems)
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


# A result in the render stage's current shape (rows without 'setting', the split-sum timing
# in an entry outside the contract) next to contract-shaped baselines of every other kind.
FOREIGN = {
    "rows": [
        {"scene": "analytic", "material": "diffuse", "reference_noise": 0.027, "rel_rmse": 0.068},
        {"setting": {"level": 0}, "time_s": 0.05, "error": 2e-4,
         "error_name": "prefiltered level rel. RMSE vs brute force"},
        {"setting": {"order": 2}, "time_s": 0.01, "error": 0.014, "error_name": "irr",
         "baseline": "SH order 2"},
        {"setting": {"base": 64}, "time_s": 0.45, "error": None, "error_name": "chain",
         "baseline": "cmgen"},
    ],
    "frame_seconds": {"sgShade": 0.034, "split-sum baseline": 0.0079},
    "cost_per_pixel": {"sgShade": {"sg_lobes": 5}, "split-sum baseline": {"sg_lobes": 0}},
    "spp": 128,
    "checks": [{"name": "end-to-end >= 80 % of raw Embree", "value": 0.9, "limit": 0.8,
                "passed": True}],
    "tables": {"throughput": '{"rays": 4182048, "raw_rays_per_s": 8.4e6}'},
    "notes": ["fixed-layout NNLS was not run (no time)"],
}


def test_baseline_coverage_finds_every_kind_of_evidence_and_says_where():
    result, _ = harness.validate_result(harness.jsonable(FOREIGN), "render")
    found, mentioned = harness.baseline_evidence(result)
    assert found["brute force"] == ['1 row, error name "prefiltered level rel. RMSE vs brute force" '
                                    "(sgbake's error measured against it)"]
    assert found["spherical harmonics order 2"] == ['1 row, baseline "SH order 2" (ratios)']
    assert found["Filament cmgen"] == ['1 row, baseline "cmgen" (time only)']
    assert found["raw Embree throughput"] == ['check "end-to-end >= 80 % of raw Embree"']
    assert 'result["frame_seconds"]["split-sum baseline"]' in found["split-sum IBL shader"]
    # only a note names the NNLS fit: mentioned, not measured; SH order 4 nowhere
    assert not found["fixed-layout NNLS SG fit"] and mentioned["fixed-layout NNLS SG fit"] == ["notes"]
    assert not found["spherical harmonics order 4"] and not mentioned["spherical harmonics order 4"]
    md = harness.render_report([{"stage": "render", "status": "ok", "result": result,
                                 "machine": {}, "problems": []}])
    cover = md[md.index("## Baselines"):md.index('<a id="stage-render">')]
    assert cover.count("**not measured**") == 2  # SH order 4 and the NNLS fit
    assert "| split-sum IBL shader | render: " in cover


def test_foreign_rows_and_entries_are_rendered_as_tables():
    result, problems = harness.validate_result(harness.jsonable(FOREIGN), "render")
    row = result["rows"][0]
    assert row["setting"] == {"scene": "analytic", "material": "diffuse"}
    assert row["metrics"] == {"reference_noise": 0.027, "rel_rmse": 0.068}
    md = "\n".join(harness._render_stage({"stage": "render", "status": "ok", "result": result,
                                           "machine": {}, "problems": problems}))
    assert "| sgbake | scene=analytic, material=diffuse |" in md
    assert "| error name | reference_noise | rel_rmse |" in md  # the floats as metric columns
    # entries outside the contract: scalars as key/value, a dict of dicts as a matrix
    assert "### Other results" in md and "| spp | 128 |" in md
    assert "| split-sum baseline | 0.0079 |" in md
    assert "| | sg_lobes |" in md and "| sgShade | 5 |" in md
    # a table given as a JSON string of a dict is shown as a table, not as raw JSON
    assert "| rays | 4182048 |" in md and '{"rays"' not in md


def test_scaling_peak_memory_is_the_call_s_own_in_process_and_isolated():
    from benchmarks import scaling

    # evaluate_mixture's output is N x 3 float64: N * 24 bytes is what a size must add (the
    # kernel keeps no other array of size N). Tolerance 1 MiB: Linux counts a process's resident
    # pages in per-thread/per-CPU batches (up to 64 pages each, and numba runs 2 threads here),
    # so VmRSS/VmHWM are exact only to a few hundred KiB (seen: 0.14 and 0.29 MiB for a 0.375 MiB
    # output); sizes of 1.5 and 6 MiB keep that small against the expected value.
    # The in-process mode runs in a fresh interpreter here: in a process where other threads have
    # allocated (this test's xdist worker after a visibility bake; or after a ThreadPoolExecutor
    # summing numpy arrays in 2 threads) the same 1.5 MiB output read 0.03 MiB, so in-process
    # peaks are only the call's own in a process that has run no thread pools (full mode isolates).
    code = textwrap.dedent('''
        import json
        from benchmarks import scaling
        entry, _ = scaling.run_entry("sg kernel", [1 << 16, 1 << 18], 10.0, isolate=False)
        print(json.dumps(entry))
    ''')
    root = Path(scaling.__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, check=True)
    in_process = json.loads(out.stdout.strip().splitlines()[-1])
    isolated, _ = scaling.run_entry("sg kernel", [1 << 16, 1 << 18], 10.0, isolate=True)
    for isolate, entry in ((False, in_process), (True, isolated)):
        for n, mb in zip(entry["sizes"], entry["peak_mb"]):
            expected = n * 24 / 2**20
            assert abs(mb - expected) <= 1.0, (isolate, n, mb)
        if isolate:
            assert all(p > 20 for p in entry["process_peak_mb"])  # the interpreter and numpy


def test_freed_memory_does_not_hide_a_later_peak():
    # Without return_freed_memory, glibc keeps a freed 10 MiB block on its heap after a larger
    # one raised the mmap threshold, and the next 10 MiB call reads as ~0 MiB.
    code = textwrap.dedent('''
        import numpy as np
        from benchmarks.harness import PeakMemory
        from benchmarks.scaling import return_freed_memory
        assert return_freed_memory()
        a = np.ones(20 << 17); del a
        b = np.ones(10 << 17); del b
        with PeakMemory() as m:
            c = np.ones(10 << 17); del c
        print(m.mb)
    ''')
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert 9.0 <= float(out.stdout.strip()) <= 11.0  # 10 MiB, in MiB


def test_one_sided_baselines_get_conservative_ratios():
    rows = [{"setting": {"base": b}, "time_s": t, "error": e, "error_name": "chain", "group": "g",
             "baseline": None} for b, t, e in ((64, 0.1, 0.01), (128, 0.3, 0.005))]
    rows += [{"setting": {}, "time_s": 0.9, "error": None, "error_name": "chain", "group": "g",
              "baseline": "cmgen"},
             {"setting": {}, "time_s": None, "error": 0.02, "error_name": "chain", "group": "g",
              "baseline": "SH order 2"}]
    by = {r["baseline"]: r for r in harness.baseline_ratios(rows)}
    # time only: 0.9 s against the slowest sgbake setting (0.3 s); error only: 0.02 / 0.01
    assert by["cmgen"]["time_ratio"] == pytest.approx(3.0) and by["cmgen"]["error_ratio"] is None
    assert by["SH order 2"]["error_ratio"] == pytest.approx(2.0)
    assert by["SH order 2"]["time_ratio"] is None


def test_a_run_without_result_keeps_the_previous_one_marked(tmp_path):
    ok = {"stage": "s", "status": "ok", "mode": "quick", "date": "d1", "commit": "c1", "wall_s": 3.0,
          "machine": {}, "problems": [], "error": None,
          "result": {"stage": "s", "rows": [{"setting": {"K": 1}, "time_s": 0.1, "error": 0.2}]}}
    harness.write_outputs([ok], tmp_path)
    dead = {**ok, "status": "timeout", "date": "d2", "commit": "c2", "error": "killed after 5 s",
            "result": None}
    harness.write_outputs([dead], tmp_path)
    stored = json.loads((tmp_path / "results" / "s.json").read_text())
    assert stored["status"] == "timeout" and stored["error"] == "killed after 5 s"
    assert stored["result"]["rows"][0]["setting"] == {"K": 1}
    assert stored["previous_result_of"]["date"] == "d1"
    md = (tmp_path / "RESULTS.md").read_text()
    assert "timeout (previous result shown)" in md and "previous one** (quick mode, status ok" in md
    # a second empty run still points at the run that measured the rows
    harness.write_outputs([{**dead, "date": "d3"}], tmp_path)
    assert json.loads((tmp_path / "results" / "s.json").read_text())["previous_result_of"]["date"] == "d1"


def test_a_list_of_dicts_is_a_table():
    md = harness._render_value([{"eta1": 1, "error": 0.17669}, {"eta1": 10, "error": 0.012, "x": None}])
    assert md[0] == "| eta1 | error | x |"
    assert md[2] == "| 1 | 0.177 | – |" and md[3] == "| 10 | 0.012 | – |"
