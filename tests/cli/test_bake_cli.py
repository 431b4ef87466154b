"""``sgbake bake``: the options reach the plan, the cache is shared and skipped as asked, the JSON
summary has per-stage timings and cache hits, the plan is printed before the work."""

from __future__ import annotations

import pytest

from .conftest import TINY, sgbake


def _plan(doc):
    return {s["name"]: s for s in doc["plan"]}


def test_dry_run_plans_every_stage_option(spheres, tmp_path):
    out = tmp_path / "out"
    r = sgbake("bake", spheres, "-o", out, "--dry-run", "--json", "--lobes", "3", "--base-size", "32",
               "--brdf-lobes", "1", "--brdf-resolution", "8x4", "--visibility", "texel", "--lightmap-size", "16",
               "--ssdf-resolution", "8x8")
    assert r.exit_code == 0, r
    plan = _plan(r.json)
    assert r.json["dry_run"] is True and not out.exists()  # a dry run writes nothing
    assert plan["lighting"]["params"]["lobes"] == 3
    assert plan["prefiltered"]["params"]["base_size"] <= 32
    assert plan["brdf:ggx"]["params"]["lobes"] == 1 and plan["brdf:ggx"]["params"]["resolution"] == [8, 4]
    vis = [s for name, s in plan.items() if name.startswith("visibility:")]
    assert vis and all(s["params"]["domain"] == "texel" and s["params"]["resolution"] == 8 and
                       s["params"]["lightmap_size"] == 16 for s in vis)
    loose = sgbake("bake", spheres, "--output", out, "--dry-run", "--json", "--max-error", "0.3")
    lighting = _plan(loose.json)["lighting"]["params"]
    assert lighting["max_error"] == pytest.approx(0.3) and lighting["lobes"] is None
    text = sgbake("bake", spheres, "-o", out, "--dry-run", "--visibility", "none")
    lines = {line.split()[1]: line.split()[0] for line in text.stdout.splitlines()}
    assert text.exit_code == 0 and lines["lighting"] == "bake"
    assert all(action == "skip" for name, action in lines.items() if name.startswith("visibility:"))


def test_bad_sizes_and_worker_counts_are_usage_errors(spheres, tmp_path):
    out = tmp_path / "out"
    r = sgbake("bake", spheres, "-o", out, "--brdf-resolution", "8by4", "--json")
    assert r.exit_code == 2 and "'--brdf-resolution'" in r.json["error"]["message"]
    r = sgbake("bake", spheres, "-o", out, "--ssdf-resolution", "8x4")
    assert r.exit_code == 2 and "square" in r.stderr
    r = sgbake("bake", spheres, "-o", out, "-j", "0")
    assert r.exit_code == 2 and "'-j' / '--threads'" in r.stderr
    r = sgbake("bake", spheres, "-o", out, "-j", "1", "--scheduler", "tcp://127.0.0.1:1")
    assert r.exit_code == 2 and "give -j or --scheduler, not both" in r.stderr
    assert not out.exists()


def test_unreachable_scheduler_is_one_line(spheres, tmp_path):
    pytest.importorskip("distributed")
    r = sgbake("bake", spheres, "-o", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9", "--json", *TINY)
    assert r.exit_code == 1 and r.json["error"]["code"] == "environment"
    assert "tcp://127.0.0.1:9" in r.json["error"]["message"]
    # the plan comes first (it is printed before the work), then the one error line
    assert r.stderr.splitlines()[-1] == f"sgbake: error: {r.json['error']['message']}"
    assert not (tmp_path / "out" / "scene.sgbake.usda").exists()


def test_shared_cache_hits_no_cache_and_stage_timings(spheres, tmp_path):
    cache = tmp_path / "cache"
    first = sgbake("bake", spheres, "-o", tmp_path / "a", "--cache", cache, "--threads", "1", "--json",
                   "--progress", "json", *TINY)
    assert first.exit_code == 0, first
    doc = first.json
    ran = set(doc["ran"])
    assert doc["cache_hits"] == [] and ran and set(doc["stage_timings"]) == ran
    assert all(seconds > 0 for seconds in doc["stage_timings"].values())
    assert {"bake:read", "bake:plan", "bake:stages", "bake:publish"} <= set(doc["timings"])
    assert not (tmp_path / "a" / ".sgbake-cache").exists() and cache.is_dir()
    # progress as JSON lines on stderr: stages by name, up to the total
    import json

    events = [json.loads(line) for line in first.stderr.splitlines() if line.startswith("{")]
    assert events[-1]["done"] == events[-1]["total"] == len(ran) and events[-1]["progress"] == "bake"
    assert {e["item"] for e in events} <= ran

    # another folder, the same cache: every stage is a cache hit, nothing runs
    second = sgbake("bake", spheres, "-o", tmp_path / "b", "--cache", cache, "--jobs", "1", "--json", *TINY)
    assert second.exit_code == 0, second
    assert set(second.json["cache_hits"]) == ran and second.json["ran"] == [] and second.json["stage_timings"] == {}
    assert "--jobs is deprecated; use --threads" in second.stderr

    # --no-cache plans every stage again (and --force, its old spelling, too, with a warning)
    again = sgbake("bake", spheres, "-o", tmp_path / "b", "--cache", cache, "--no-cache", "--dry-run", "--json",
                   *TINY)
    assert {s["action"] for s in again.json["plan"] if s["name"] in ran} == {"bake"}
    forced = sgbake("bake", spheres, "-o", tmp_path / "b", "--cache", cache, "--force", "--dry-run", "--json",
                    *TINY)
    assert forced.json["plan"] == again.json["plan"]
    assert forced.json["warnings"] == [{"source": "sgbake", "message": "--force is deprecated; use --no-cache"}]
    plain = sgbake("bake", spheres, "-o", tmp_path / "b", "--cache", cache, "--dry-run", "--json", *TINY)
    assert {s["action"] for s in plain.json["plan"] if s["name"] in ran} == {"cached"}


def test_plan_is_printed_before_the_work(spheres, tmp_path):
    r = sgbake("bake", spheres, "-o", tmp_path / "out", "--progress", "lines", "-j", "1", *TINY)
    assert r.exit_code == 0, r
    lines = r.stderr.splitlines()
    plan_rows = [i for i, line in enumerate(lines) if line.split()[:1] in (["bake"], ["cached"], ["skip"])]
    progress_rows = [i for i, line in enumerate(lines) if line.startswith("sgbake: bake: ")]
    wrote = [i for i, line in enumerate(lines) if line.startswith("wrote ")]
    assert plan_rows and progress_rows and wrote
    assert max(plan_rows) < min(progress_rows) and max(progress_rows) < wrote[0]
    assert "(100%)" in lines[max(progress_rows)]
