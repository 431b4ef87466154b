"""Fixtures of the scene tests: tiny examples, tiny bake options, one bake shared per session."""

from __future__ import annotations

import shutil
import time

import pytest

from sgbake.scene.plan import BakeOptions

#: The smallest settings every stage accepts, so a bake of an example at detail 0.25 takes
#: seconds: 2 lighting lobes, a 16-wide chain, a 4x4 two-lobe BRDF table, 4x4 ray maps at the
#: vertices (``--visibility auto``, the default, has its own tests in test_plan.py / test_bake.py).
TINY = dict(lobes=2, base_size=16, brdf_resolution=(4, 4), brdf_lobes=2, ssdf_resolution=4, visibility="vertex")
TINY_CLI = ["--lobes", "2", "--base-size", "16", "--brdf-resolution", "4x4", "--brdf-lobes", "2",
            "--ssdf-resolution", "4", "--visibility", "vertex"]


def tiny_options(**overrides) -> BakeOptions:
    return BakeOptions(**dict(TINY, **overrides))


def _lighting_available() -> bool:
    try:
        from sgbake.lighting import bake_environment  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="session")
def needs_lighting():
    if not _lighting_available():
        pytest.skip("sgbake.lighting.bake_environment is not available yet")


@pytest.fixture(scope="session")
def example_scenes(tmp_path_factory):
    """The three examples at detail 0.25, written once (copy a folder before editing it)."""
    from sgbake.scene.examples import build_example

    root = tmp_path_factory.mktemp("examples")
    return {name: build_example(name, root / name, detail=0.25) for name in ("spheres", "studio", "diffuse")}


@pytest.fixture(scope="session")
def baked(example_scenes, tmp_path_factory, needs_lighting):
    """Every example baked once with TINY options: ``{name: (layer, out_dir, seconds)}``."""
    from sgbake.scene.bake import bake_scene

    root = tmp_path_factory.mktemp("baked")
    out = {}
    for name, scene in example_scenes.items():
        t0 = time.perf_counter()
        report = bake_scene(scene, root / name, tiny_options(), jobs=1)
        out[name] = (report.layer, root / name, time.perf_counter() - t0)
    return out


def copy_baked(baked_entry, tmp_path):
    """A private copy of a baked folder and of its input scene folder, in the same relative layout
    (the layer sublayers its input by a relative path). Returns ``(layer, scene, out_dir)``."""
    layer, folder, _ = baked_entry
    from sgbake.usd.layer import read_layer_data

    scene = (folder / read_layer_data(layer)["scene"]).resolve()
    # folder = <root>/bakedN/<name>, scene = <root>/examplesN/<name>/scene.usda
    out_dir = tmp_path / folder.parent.name / folder.name
    scene_dir = tmp_path / scene.parent.parent.name / scene.parent.name
    shutil.copytree(scene.parent, scene_dir)
    shutil.copytree(folder, out_dir)
    return out_dir / layer.name, scene_dir / scene.name, out_dir


def assert_same_asset(a, b):
    """Two asset files hold the same bytes (EXR headers carry no timestamp, NPZ members carry the
    zip epoch: ``sgbake.io.images.write_exr`` and ``sgbake.visibility.asset``)."""
    assert open(a, "rb").read() == open(b, "rb").read(), a


def asset_files(out_dir):
    """Every published asset file of a bake, relative to ``DIR/assets``, sorted."""
    root = out_dir / "assets"
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


def assert_same_assets(out_a, out_b):
    """Two bakes published the same asset names with the same bytes."""
    a, b = asset_files(out_a), asset_files(out_b)
    assert a == b and a
    for rel in a:
        assert_same_asset(out_a / "assets" / rel, out_b / "assets" / rel)
