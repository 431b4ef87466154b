"""``sgbake.usd.assets``: containment of the asset paths a layer names, URL and cycle refusal, and
reading package members through Ar, against independent readers (Python's ``zipfile`` for the
usdz member's bytes, ``os.path`` for containment, OpenImageIO on the original file for pixels)."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake.errors import InputError
from sgbake.io.images import read_image as read_file_image, write_exr
from sgbake.usd import assets
from sgbake.usd.layer import open_stage

DOME = """#usda 1.0
(
    subLayers = [{sublayers}]
)
def DomeLight "Dome"
{{
    asset inputs:texture:file = @{texture}@
}}
"""


def _scene(folder: Path, texture: str, sublayers: str = "", name: str = "scene.usda") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(DOME.format(texture=texture, sublayers=sublayers))
    return path


def _map(path: Path, seed: int = 0) -> np.ndarray:
    pixels = np.random.default_rng(seed).uniform(0.1, 4.0, (8, 16, 3)).astype(np.float32)
    write_exr(path, pixels)
    return pixels


def test_an_asset_inside_the_folder_opens(tmp_path):
    _map(tmp_path / "scene" / "maps" / "sky.exr")
    stage = open_stage(_scene(tmp_path / "scene", "./maps/sky.exr"))
    assert stage.GetPrimAtPath("/Dome")


@pytest.mark.parametrize("texture", ["../outside/sky.exr", "/etc/passwd", "../../../../etc/passwd", "/dev/zero"])
def test_an_asset_outside_the_folder_is_an_error_naming_it(tmp_path, texture):
    _map(tmp_path / "outside" / "sky.exr")
    scene = _scene(tmp_path / "scene", texture)
    with pytest.raises(InputError, match="outside the allowed folders") as err:
        open_stage(scene)
    assert texture in str(err.value) and str(scene) in str(err.value)


def test_allow_path_lets_a_folder_in(tmp_path):
    _map(tmp_path / "outside" / "sky.exr")
    scene = _scene(tmp_path / "scene", "../outside/sky.exr")
    with assets.allowed([tmp_path / "outside"]):
        assert open_stage(scene).GetPrimAtPath("/Dome")
    assert assets.allowed_roots() == ()  # the block's folders end with it
    with pytest.raises(InputError):
        open_stage(scene)


def test_a_link_out_of_the_folder_is_outside(tmp_path):
    _map(tmp_path / "outside" / "sky.exr")
    (tmp_path / "scene").mkdir()
    os.symlink(tmp_path / "outside" / "sky.exr", tmp_path / "scene" / "sky.exr")
    with pytest.raises(InputError, match="outside"):
        open_stage(_scene(tmp_path / "scene", "./sky.exr"))


def test_a_fifo_inside_the_folder_is_refused_unread(tmp_path):
    (tmp_path / "scene").mkdir()
    os.mkfifo(tmp_path / "scene" / "sky.exr")
    with pytest.raises(InputError, match="FIFO"):
        open_stage(_scene(tmp_path / "scene", "./sky.exr"))


def test_url_sublayers_are_refused(tmp_path):
    _map(tmp_path / "sky.exr")
    scene = _scene(tmp_path, "./sky.exr", "@http://example.com/evil.usda@")
    with pytest.raises(InputError, match="is a URL"):
        open_stage(scene)


def test_sublayer_cycles_are_errors(tmp_path):
    _map(tmp_path / "sky.exr")
    _scene(tmp_path, "./sky.exr", "@./a.usda@", name="b.usda")
    a = _scene(tmp_path, "./sky.exr", "@./b.usda@", name="a.usda")
    with pytest.raises(InputError, match="sublayer cycle: .*a.usda -> .*b.usda -> .*a.usda"):
        open_stage(a)
    own = _scene(tmp_path, "./sky.exr", "@./self.usda@", name="self.usda")
    with pytest.raises(InputError, match="sublayer cycle"):
        open_stage(own)


def test_reference_cycles_are_errors(tmp_path):
    path = tmp_path / "ref.usda"
    path.write_text('#usda 1.0\ndef Xform "R" (references = @./ref.usda@</R>) {}\n')
    with pytest.raises(InputError, match="composition error: Cycle detected"):
        open_stage(path)
    # USD on its own only warns and drops the arc: the stage opens
    from pxr import Usd

    assert Usd.Stage.Open(str(path)) is not None


def test_a_missing_sublayer_is_an_error(tmp_path):
    _map(tmp_path / "sky.exr")
    with pytest.raises(InputError, match="composition error: Could not load sublayer"):
        open_stage(_scene(tmp_path, "./sky.exr", "@./gone.usda@"))


@pytest.fixture
def package(tmp_path):
    """A usdz holding a layer, an EXR and an NPZ, made by USD's packager."""
    from pxr import Sdf, UsdUtils

    pixels = _map(tmp_path / "src" / "maps" / "sky.exr", seed=3)
    arrays = {"positions": np.arange(12, dtype=np.float32).reshape(4, 3), "ids": np.arange(4)}
    np.savez(tmp_path / "src" / "maps" / "data.npz", **arrays)
    layer = tmp_path / "src" / "scene.usda"
    layer.write_text('#usda 1.0\ndef DomeLight "Dome"\n{\n    asset inputs:texture:file = @./maps/sky.exr@\n'
                     '    asset sgbake:data = @./maps/data.npz@\n}\n')
    usdz = tmp_path / "scene.usdz"
    assert UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(layer)), str(usdz))
    return usdz, pixels, arrays


def test_a_package_member_reads_as_the_file_did(package):
    usdz, pixels, arrays = package
    stage = open_stage(usdz)
    dome = stage.GetPrimAtPath("/Dome")
    resolved = dome.GetAttribute("inputs:texture:file").Get().resolvedPath
    assert assets.is_package_path(resolved) and resolved.startswith(str(usdz))
    with zipfile.ZipFile(usdz) as zf:
        member = zf.read("maps/sky.exr")
    with assets.local_file(resolved) as local:
        assert local.read_bytes() == member  # the copy holds the member's bytes, independently read
        copy = local
    assert not copy.exists()  # removed after the block
    got, _ = assets.read_image(resolved)
    np.testing.assert_array_equal(got, pixels)
    npz = assets.load_npz(dome.GetAttribute("sgbake:data").Get().resolvedPath)
    assert sorted(npz) == sorted(arrays)
    for name, value in arrays.items():
        np.testing.assert_array_equal(npz[name], value)
    assert assets.sibling(resolved, "data.npz") == dome.GetAttribute("sgbake:data").Get().resolvedPath


def test_a_damaged_package_member_is_an_error_naming_the_member(tmp_path, package):
    usdz, _, _ = package
    resolved = f"{usdz}[maps/sky.exr]"
    # The same bytes, cut short, in a second package: the reader's header checks see the copy
    with zipfile.ZipFile(usdz) as zf:
        data = zf.read("maps/sky.exr")
    bad = tmp_path / "bad" / "sky.exr"
    bad.parent.mkdir()
    bad.write_bytes(data[: len(data) // 3])
    from pxr import Sdf, UsdUtils

    layer = bad.parent / "scene.usda"
    layer.write_text('#usda 1.0\ndef DomeLight "Dome"\n{\n    asset inputs:texture:file = @./sky.exr@\n}\n')
    bad_usdz = tmp_path / "bad.usdz"
    assert UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(layer)), str(bad_usdz))
    with pytest.raises(InputError) as err:
        assets.read_image(f"{bad_usdz}[sky.exr]")
    assert err.value.path == f"{bad_usdz}[sky.exr]"
    np.testing.assert_array_equal(assets.read_image(resolved)[0], read_file_image(tmp_path / "src" / "maps" / "sky.exr")[0])
    with pytest.raises(InputError, match="file not found"):
        assets.read_image(f"{usdz}[maps/none.exr]")


def test_a_pickled_npz_is_refused(tmp_path):
    np.savez(tmp_path / "obj.npz", positions=np.array([{"a": 1}], dtype=object))
    with pytest.raises(InputError, match="cannot read NPZ"):
        assets.load_npz(tmp_path / "obj.npz")


def test_package_members_count_as_inside_their_package(tmp_path):
    policy = assets.Containment((os.path.realpath(tmp_path),))
    assert policy.contains(f"{tmp_path}/a/scene.usdz[../../../etc/passwd]")
    assert not policy.contains(f"{tmp_path.parent}/other.usdz[x.exr]")


SEGMENTS = st.lists(st.sampled_from(["a", "b", "..", ".", "c"]), min_size=1, max_size=8)


@settings(max_examples=200, deadline=None)
@given(SEGMENTS)
def test_containment_matches_path_arithmetic(segments):
    root = "/srv/scene"
    candidate = os.path.join(root, *segments)
    normal = Path(os.path.normpath(candidate))
    expected = normal == Path(root) or Path(root) in normal.parents
    assert assets.Containment((root,)).contains(candidate) == expected


@pytest.mark.parametrize("sublayer", ["/etc/passwd", "/dev/zero", "../../../../etc/passwd"])
def test_a_sublayer_outside_is_refused_before_usd_opens_it(tmp_path, sublayer):
    _map(tmp_path / "scene" / "sky.exr")
    with pytest.raises(InputError, match="outside the allowed folders"):
        open_stage(_scene(tmp_path / "scene", "./sky.exr", f"@{sublayer}@"))


def test_a_baked_layer_may_read_its_scene_folder_but_not_beyond(tmp_path):
    """A baked layer's sublayer folder (the scene it was baked from) is allowed; an sgbake asset
    property pointing elsewhere is not."""
    _map(tmp_path / "scene" / "sky.exr")
    _scene(tmp_path / "scene", "./sky.exr")
    _map(tmp_path / "secret" / "data.exr")
    baked = tmp_path / "scene" / "baked" / "scene.sgbake.usda"
    baked.parent.mkdir()
    text = ('#usda 1.0\n(\n    customLayerData = {{ dictionary sgbake = {{ int formatVersion = 1 }} }}\n'
            '    subLayers = [@../scene.usda@]\n)\nover "Dome"\n{{\n    asset sgbake:prefiltered:file = @{0}@\n}}\n')
    baked.write_text(text.format("./assets/p.exr"))
    assert open_stage(baked).GetPrimAtPath("/Dome")
    for hostile in ("../../secret/data.exr", str(tmp_path / "secret" / "data.exr"), "/etc/passwd"):
        baked.write_text(text.format(hostile))
        from pxr import Sdf

        cached = Sdf.Layer.Find(str(baked))  # the text changed under a layer USD may still hold
        if cached:
            cached.Reload()
        with pytest.raises(InputError, match="outside the allowed folders"):
            open_stage(baked)
