"""The output folder holds one copy of each asset: published files are hard links to the cache,
and an asset damaged in place (which damages the cache entry it shares an inode with) is baked
again, not published from the damaged entry."""

from __future__ import annotations

import os

from sgbake.scene.bake import bake_scene
from sgbake.scene.cache import Cache
from sgbake.scene.validate import validate

from .conftest import copy_baked, tiny_options


def _files(folder):
    return [p for p in folder.rglob("*") if p.is_file()]


def _disk_bytes(folder):
    """Bytes on disk under ``folder``, each inode once (what ``du`` counts)."""
    seen = {}
    for p in _files(folder):
        st = p.stat()
        seen[(st.st_dev, st.st_ino)] = st.st_size
    return sum(seen.values())


def test_output_with_cache_is_one_copy_of_the_assets(baked, tmp_path):
    _, scene, _ = copy_baked(baked["spheres"], tmp_path)
    out = tmp_path / "fresh"
    bake_scene(scene, out, tiny_options(), jobs=1)
    assets = _disk_bytes(out / "assets")
    assert assets > 20_000  # the chain, the table and the SSDFs (tiny settings)
    cached = {(p.stat().st_dev, p.stat().st_ino) for p in _files(out / ".sgbake-cache")}
    for p in _files(out / "assets"):  # the KTX2 engine textures are derived beside them (sgbake.export)
        assert p.suffix == ".ktx2" or (p.stat().st_dev, p.stat().st_ino) in cached, p  # a link, not a copy
    # Beyond the assets, the folder holds only the layer, the entries' result.json files and the
    # engine output (the 1.2x bound on the scene, where assets dominate: benchmarks/instancing.py).
    extra = sum(p.stat().st_size for p in _files(out)
                if p.name == "result.json" or p.suffix == ".usda" or p.parent == out and p.suffix in (".json", ".ktx2"))
    assert _disk_bytes(out) == assets + extra
    assert validate(out / "scene.sgbake.usda").valid


def _visibility_asset(out):
    return sorted(p for p in (out / "assets").rglob("*.exr") if p.parent.name.startswith("ssdf-"))[0]


def test_asset_damaged_in_place_is_baked_again(baked, tmp_path):
    _, scene, _ = copy_baked(baked["diffuse"], tmp_path)
    out = tmp_path / "fresh"  # baked here from this scene path (an SSDF's header names its scene)
    layer = bake_scene(scene, out, tiny_options(), jobs=1).layer
    asset = _visibility_asset(out)
    good = asset.read_bytes()
    key = asset.parent.name.rsplit("-", 1)[1]
    (entry,) = [p for p in (out / ".sgbake-cache").iterdir() if p.name.startswith(key)]
    assert os.path.samefile(asset, entry / asset.name)
    with open(asset, "r+b") as fh:  # in place: the cache entry (same inode) is damaged too
        fh.seek(len(good) // 2)  # every byte flipped (zeros written over zeros would change nothing)
        fh.write(bytes(v ^ 0xFF for v in good[len(good) // 2:len(good) // 2 + 64]))
    assert not Cache(out / ".sgbake-cache").verify(entry.name)
    report = bake_scene(scene, out, tiny_options(), jobs=1)
    stage = [s for s in report.plan.stages if s.key == entry.name][0]
    assert stage.name in report.ran and "damaged" in stage.reason
    assert asset.read_bytes() == good  # the same bytes, baked again
    assert Cache(out / ".sgbake-cache").verify(entry.name)
    assert os.path.samefile(asset, entry / asset.name)
    assert validate(layer).valid


def test_asset_replaced_by_hand_is_relinked_and_the_cache_kept(baked, tmp_path):
    layer, scene, out = copy_baked(baked["diffuse"], tmp_path)
    bake_scene(scene, out, tiny_options(), jobs=1)  # copytree broke the links: publish links them
    asset = _visibility_asset(out)
    good = asset.read_bytes()
    asset.unlink()
    asset.write_bytes(b"not an exr")  # a new file (new inode): the cache entry is untouched
    report = bake_scene(scene, out, tiny_options(), jobs=1)
    assert not report.ran  # nothing to bake: the entry is intact
    assert asset.read_bytes() == good
    assert validate(layer).valid
