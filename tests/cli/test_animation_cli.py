"""``sgbake render --time / --frames`` on the animated example, baked once: frames land where the
pattern says, the moving prims move between them (the preview and the reference agree on where),
a contact sheet and an animated preview are written, and bad times or ranges fail in one line
with nothing written."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import TINY, sgbake

pytestmark = [pytest.mark.gl]


@pytest.fixture(scope="module")
def animated(tmp_path_factory):
    """The ``dynamic`` example at low detail, baked with the smallest settings (4 spheres a prim)."""
    root = tmp_path_factory.mktemp("animated")
    r = sgbake("example", "dynamic", "-o", root / "scene", "--detail", "0.1", "-q")
    assert r.exit_code == 0, r
    r = sgbake("bake", root / "scene" / "scene.usda", "-o", root / "baked", *TINY, "--occluder-spheres", "4", "-q")
    assert r.exit_code == 0, r
    return root / "baked" / "scene.sgbake.usda"


def _read(path):
    from sgbake.io.images import read_image

    return np.asarray(read_image(path)[0], np.float64)


def test_dry_run_says_why_each_prim_moves(animated):
    scene = animated.parent.parent / "scene" / "scene.usda"
    r = sgbake("bake", scene, "-o", animated.parent, *TINY, "--occluder-spheres", "4", "--dry-run", "--json")
    assert r.exit_code == 0, r
    reasons = {s["name"]: s["reason"] for s in r.json["plan"]}
    assert "animated transform (time samples on /World/Geometry/Orbit)" in reasons["occluders:/World/Geometry/Orbit/Orbiter"]
    assert "skinned by /World/Geometry/ArmRig/Skeleton (3 joints)" in reasons["occluders:/World/Geometry/ArmRig/Arm"]
    assert all(s["action"] == "cached" for s in r.json["plan"] if s["action"] != "skip")


def test_frames_sheet_and_animation(animated, tmp_path):
    from PIL import Image

    out = tmp_path / "frames" / "shot.####.exr"
    r = sgbake("render", animated, "-o", out, "--frames", "1:25:12", "--size", "24x16", "--contact-sheet",
               tmp_path / "sheet.png", "--animation", tmp_path / "shot.gif", "--fps", "12", "--json", "-q")
    assert r.exit_code == 0, r
    names = [tmp_path / "frames" / f"shot.{t:04d}.exr" for t in (1, 13, 25)]
    assert [f["time"] for f in r.json["frames"]] == [1.0, 13.0, 25.0]
    assert all(p.exists() for p in names)
    images = [_read(p) for p in names]
    assert all(np.isfinite(i).all() and i.shape[:2] == (16, 24) for i in images)
    assert np.abs(images[0] - images[1]).max() > 1e-3  # the orbiter, its shadow and the arm moved
    with Image.open(tmp_path / "shot.gif") as gif:
        assert gif.n_frames == 3 and gif.size == (24, 16)
        assert gif.info["duration"] in (80, 90)  # 1/12 s in GIF's hundredths
    assert Image.open(tmp_path / "sheet.png").size[0] >= 2 * 24
    # without the occluder spheres the orbiter's shadow is gone: the frame gets brighter
    bare = tmp_path / "bare.exr"
    r = sgbake("render", animated, "-o", bare, "--time", "13", "--size", "24x16", "--no-occluders", "-q")
    assert r.exit_code == 0, r
    assert _read(bare)[..., :3].sum() > images[1][..., :3].sum()
    # one frame at --time is the same picture as that frame of the range
    single = tmp_path / "t13.exr"
    r = sgbake("render", animated, "-o", single, "--time", "13", "--size", "24x16", "-q")
    assert r.exit_code == 0, r
    np.testing.assert_allclose(_read(single), images[1], atol=1e-6)


def test_reference_frames_compare_per_frame(animated, tmp_path):
    refs = tmp_path / "ref.%04d.exr"
    r = sgbake("render", animated, "-o", refs, "--frames", "1:25:24", "--size", "16x12", "--reference",
               "--spp", "2", "--seed", "1", "-q")
    assert r.exit_code == 0, r
    r = sgbake("render", animated, "-o", f"{tmp_path}/gl/", "--frames", "1:25:24", "--size", "16x12",
               "--compare", refs, "--json", "-q")
    assert r.exit_code == 0, r
    frames = r.json["frames"]
    assert len(frames) == 2 and all("metrics" in f for f in frames)
    assert all((tmp_path / "gl" / f"frame.{t:04d}-error.png").exists() for t in (1, 25))


def test_time_outside_the_range_is_held_with_a_warning(animated, tmp_path):
    r = sgbake("render", animated, "-o", tmp_path / "late.png", "--time", "500", "--size", "8", "--json", "-q")
    assert r.exit_code == 0, r
    assert r.json["frames"][0]["time"] == 48.0
    assert any("outside the stage's time codes 1..48" in w["message"] for w in r.json["warnings"])


@pytest.mark.parametrize("args, needle", [
    (["--frames", "1:"], "--frames"),
    (["--frames", "5:1"], "--frames"),
    (["--frames", "nan:3"], "--frames"),
    (["--time", "3", "--frames", "1:5"], "exclusive"),
    (["--contact-sheet", "sheet.png"], "need --frames"),
    (["--frames", "1:5", "--fps", "0"], "--fps"),
    (["--time", "nan"], "finite"),
])
def test_bad_times_and_ranges_are_one_line(animated, tmp_path, args, needle):
    out = tmp_path / "o.####.png"
    r = sgbake("render", animated, "-o", out, "--size", "8", *[str(tmp_path / a) if a.endswith(".png") else a for a in args])
    assert r.exit_code == 2, r
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def _broken_copy(animated, tmp_path, edit):
    """The example's scene copied beside its map and edited with plain pxr."""
    import shutil

    from pxr import Usd

    src = animated.parent.parent / "scene"
    dst = tmp_path / "scene"
    shutil.copytree(src, dst)
    stage = Usd.Stage.Open(str(dst / "scene.usda"))
    edit(stage)
    stage.GetRootLayer().Save()
    return dst / "scene.usda"


def _nan_rotation(stage):
    from pxr import UsdGeom

    op = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Geometry/Orbit")).GetOrderedXformOps()[0]
    op.Set(float("nan"), 10)


def _no_bind_transforms(stage):
    from pxr import UsdSkel

    UsdSkel.Skeleton(stage.GetPrimAtPath("/World/Geometry/ArmRig/Skeleton")).GetBindTransformsAttr().Clear()


@pytest.mark.parametrize("edit, needle", [(_nan_rotation, "/World/Geometry/Orbit"),
                                          (_no_bind_transforms, "bindTransforms")])
def test_broken_animation_fails_the_bake_in_one_line(animated, tmp_path, edit, needle):
    scene = _broken_copy(animated, tmp_path, edit)
    out = tmp_path / "baked"
    r = sgbake("bake", scene, "-o", out, *TINY, "--occluder-spheres", "4", "--json")
    assert r.exit_code == 1, r
    assert needle in r.stderr and r.json["error"]["code"] and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists() or not list(out.glob("*.usda"))


def test_baked_animation_validates_and_bad_joints_do_not(animated, tmp_path):
    import shutil

    from pxr import Sdf, Vt

    r = sgbake("validate", animated)
    assert r.exit_code == 0 and "occluders 2" in r.stdout, r
    shutil.copytree(animated.parent.parent / "scene", tmp_path / "scene")  # the layer sublayers ../scene
    copy = tmp_path / "baked"
    shutil.copytree(animated.parent, copy, symlinks=True)
    layer = Sdf.Layer.FindOrOpen(str(copy / animated.name))
    attr = layer.GetAttributeAtPath("/World/Geometry/ArmRig/Arm.sgbake:occluder:joints")
    attr.default = Vt.IntArray([99] * len(attr.default))
    layer.Save()
    r = sgbake("validate", copy / animated.name)
    assert r.exit_code == 1 and "sgbake:occluder:joints reach 99" in r.stdout, r
