"""``--no-cache`` runs every stage again: the cache entries are written anew, and the published
assets are the same bytes (the stages are deterministic)."""

from __future__ import annotations

import hashlib

from .conftest import tiny_options


def _digests(folder):
    return {p.relative_to(folder): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in (folder / "assets").rglob("*") if p.is_file()}


def test_no_cache_recomputes_every_stage(example_scenes, tmp_path, needs_lighting):
    from sgbake.scene.bake import CACHE, bake_scene

    out = tmp_path / "out"
    first = bake_scene(example_scenes["diffuse"], out, tiny_options(), jobs=1)
    keys = [s.key for s in first.plan.stages if s.action == "bake"]
    assert keys
    for k in keys:  # a marker in every entry: an entry written anew has none
        (out / CACHE / k / "marker").write_text("old")
    assets = _digests(out)
    cached = bake_scene(example_scenes["diffuse"], out, tiny_options(), jobs=1)
    assert all(s.action != "bake" for s in cached.plan.stages)  # a plain rerun reuses everything
    again = bake_scene(example_scenes["diffuse"], out, tiny_options(no_cache=True), jobs=1)
    assert sorted(s.key for s in again.plan.stages if s.action == "bake") == sorted(keys)
    for k in keys:  # each entry was removed and written again by its stage
        assert (out / CACHE / k / "result.json").is_file() and not (out / CACHE / k / "marker").exists()
    assert _digests(out) == assets
