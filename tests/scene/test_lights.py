"""UsdLux in (sgbake.scene.lights): the dome under any rotation and poleAxis, DistantLights read
by the UsdLux LightAPI rules, local lights listed as skipped; the environment frame the lighting
stages read (sgbake.lighting.environment): the sun's splat conserves energy, the lobes of a turned
dome are the dome-frame fit turned exactly, the chain is the dome-frame chain read turned; and the
planner's keys follow the sun and the tilt while the old scenes keep theirs."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sphere
from sgbake.errors import InputError
from sgbake.lighting.environment import (EnvironmentFrame, framed_map, rotate_map, splat_sun)
from sgbake.scene.lights import POLE_Z, Sun, environment_frame, read_lights


def _sky(height=32):
    """A smooth, asymmetric sky: ``0.2 + 5 exp(8 (w.a - 1))`` per channel, tinted."""
    d = sphere.latlong_directions(2 * height, height)
    a = np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5])
    v = 0.2 + 5.0 * np.exp(8.0 * (d @ a - 1.0))
    return np.stack([v, 0.8 * v, 0.6 * v + 0.1], -1).astype(np.float32)


def _rot_x(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _stage(tmp_path, *, up="Y", dome_type="DomeLight", pole=None, dome_rotate_x=0.0, lights=()):
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

    from sgbake.io.images import write_exr

    write_exr(tmp_path / "sky.exr", _sky())
    stage = Usd.Stage.CreateNew(str(tmp_path / "scene.usda"))
    UsdGeom.SetStageUpAxis(stage, up)
    UsdGeom.Xform.Define(stage, "/World")
    dome = getattr(UsdLux, dome_type).Define(stage, "/World/Dome")
    dome.CreateTextureFileAttr(Sdf.AssetPath("./sky.exr"))
    if pole is not None:
        dome.CreatePoleAxisAttr(pole)
    if dome_rotate_x:
        UsdGeom.Xformable(dome.GetPrim()).AddRotateXOp().Set(float(dome_rotate_x))
    for name, kind, setup in lights:
        light = getattr(UsdLux, kind).Define(stage, f"/World/{name}")
        if setup:
            setup(light)
    stage.GetRootLayer().Save()
    return stage, tmp_path / "scene.usda"


def test_tilted_dome_reads_its_full_rotation(tmp_path):
    """Issue #26: a dome turned about X was refused; now its rotation is read (polar factor)."""
    stage, path = _stage(tmp_path, dome_rotate_x=90.0)
    dome, lights, skipped = read_lights(stage, path)
    assert np.allclose(dome.rotation, _rot_x(90.0), atol=1e-6)
    assert dome.tilted and dome.rotation_y == 0.0
    frame = environment_frame(dome, lights)
    assert isinstance(frame, EnvironmentFrame) and not frame.about_y and np.allclose(frame.rotation, dome.rotation)
    assert lights == [] and skipped == []


@pytest.mark.parametrize("up, pole, expect_z", [("Y", "scene", False), ("Z", "scene", True),
                                                 ("Y", "Z", True), ("Z", "Y", False)])
def test_pole_axis_of_domelight_1(tmp_path, up, pole, expect_z):
    stage, path = _stage(tmp_path, up=up, dome_type="DomeLight_1", pole=pole)
    dome, _, _ = read_lights(stage, path)
    assert np.allclose(dome.rotation, POLE_Z if expect_z else np.eye(3))
    # POLE_Z puts the map's top (+Y) on +Z, as the spec's poleAxis Z says
    assert np.allclose(dome.rotation @ [0, 1, 0], [0, 0, 1] if expect_z else [0, 1, 0])


def test_legacy_dome_on_z_up_stage_has_no_pole_turn(tmp_path):
    """The legacy DomeLight has no poleAxis: only its transform orients it."""
    stage, path = _stage(tmp_path, up="Z")
    dome, _, _ = read_lights(stage, path)
    assert np.allclose(dome.rotation, np.eye(3)) and dome.rotation_y == 0.0 and not dome.tilted
    assert environment_frame(dome) is None


def test_mirrored_dome_is_refused(tmp_path):
    from pxr import Gf, UsdGeom

    stage, path = _stage(tmp_path)
    UsdGeom.Xformable(stage.GetPrimAtPath("/World/Dome")).AddScaleOp().Set(Gf.Vec3f(-1, 1, 1))
    with pytest.raises(InputError, match="mirrors"):
        read_lights(stage, path)


def _sun_setup(intensity=50000.0, angle=0.53, normalize=False, exposure=0.0, color=(1.0, 0.9, 0.8), rx=-60.0):
    def setup(light):
        from pxr import Gf, UsdGeom, UsdLux

        light.CreateIntensityAttr(intensity)
        light.CreateAngleAttr(angle)
        api = UsdLux.LightAPI(light.GetPrim())
        api.CreateNormalizeAttr(normalize)
        api.CreateExposureAttr(exposure)
        api.CreateColorAttr(Gf.Vec3f(*color))
        UsdGeom.Xformable(light.GetPrim()).AddRotateXOp().Set(rx)
    return setup


def test_distant_light_is_read_and_local_lights_are_skipped(tmp_path):
    stage, path = _stage(tmp_path, lights=[("Sun", "DistantLight", _sun_setup(exposure=1.0)),
                                           ("Bulb", "SphereLight", None), ("Panel", "RectLight", None),
                                           ("Disk", "DiskLight", None), ("Tube", "CylinderLight", None),
                                           ("Portal", "PortalLight", None)])
    dome, lights, skipped = read_lights(stage, path)
    assert len(lights) == 1
    sun = lights[0]
    # emits along its -Z: rotated -60 deg about X, the light comes from (0, sin 60, cos 60)
    assert np.allclose(sun.direction, [0.0, math.sin(math.radians(60)), math.cos(math.radians(60))], atol=1e-6)
    assert sun.intensity == 50000.0 and sun.exposure == 1.0 and not sun.normalize
    assert np.allclose(sun.radiance, np.array([1.0, 0.9, 0.8]) * 100000.0, rtol=1e-6)
    paths = dict(skipped)
    assert set(paths) == {"/World/Bulb", "/World/Panel", "/World/Disk", "/World/Tube", "/World/Portal"}
    assert "local light (SphereLight)" in paths["/World/Bulb"] and "PortalLight" in paths["/World/Portal"]


@given(angle=st.floats(0.01, 179.0), intensity=st.floats(1e-3, 1e6), exposure=st.floats(-4, 4))
@settings(max_examples=60, deadline=None)
def test_normalized_sun_irradiance_is_its_intensity(angle, intensity, exposure):
    """UsdLux LightAPI, inputs:normalize: the illuminance on a surface facing a normalized
    distant light is its intensity (2^exposure, colour): L pi sin^2(theta_max) (the cap's
    projected solid angle, exact) equals it; unnormalized, L is the intensity itself."""
    on = Sun("/s", np.array([0.0, 1.0, 0.0]), angle, intensity, exposure, np.ones(3), True)
    off = Sun("/s", np.array([0.0, 1.0, 0.0]), angle, intensity, exposure, np.ones(3), False)
    t = math.radians(angle) / 2
    facing = on.radiance * math.pi * math.sin(t) ** 2
    assert np.allclose(facing, intensity * 2.0 ** exposure, rtol=1e-9)
    assert np.allclose(off.radiance, intensity * 2.0 ** exposure, rtol=1e-12)
    assert np.allclose(off.energy, off.radiance * 2 * math.pi * (1 - math.cos(t)), rtol=1e-12)
    assert np.all(np.isfinite(on.energy)) and np.all(on.energy > 0)


@given(z=st.floats(-1.0, 1.0), phi=st.floats(0.0, 2 * math.pi), half=st.floats(0.0, 0.6),
       height=st.sampled_from([8, 16, 33, 64]))
@settings(max_examples=80, deadline=None)
def test_splat_conserves_energy(z, phi, half, height):
    """sum(added * Omega) equals the cone's energy for any direction (poles and the seam
    included), cone size (smaller than a texel to 35 degrees) and map size."""
    s = math.sqrt(max(0.0, 1 - z * z))
    d = np.array([s * math.cos(phi), z, s * math.sin(phi)])
    base = np.zeros((height, 2 * height, 3))
    energy = np.array([3.0, 2.0, 1.0])
    out = splat_sun(base, d, half, energy)
    omega = sphere.latlong_solid_angles(2 * height, height) * np.ones((1, 2 * height))
    got = np.einsum("ijc,ij->c", out, omega)
    assert np.all(np.isfinite(out)) and np.all(out >= 0)
    assert np.allclose(got, energy, rtol=1e-9)
    # the energy lies around the sun: its centroid direction is within the cone plus a texel
    w = (out[..., 0] * omega).ravel()
    centroid = (sphere.latlong_directions(2 * height, height).reshape(-1, 3) * w[:, None]).sum(0)
    assert np.dot(centroid / np.linalg.norm(centroid), d) >= math.cos(half + 2.2 * math.pi / height)


def test_rotated_map_error_against_the_analytic_sky():
    """rotate_map's error (bilinear, 2x2 cells) on the smooth sky at 64 x 32, turned 37 deg
    about X: measured 0.85 % relative RMSE against the sky at the texel centres (decision 004),
    bound 1 %."""
    r = _rot_x(37.0)
    got = rotate_map(_sky(), r)
    d = sphere.latlong_directions(64, 32) @ r  # world texel centres in the map's frame
    a = np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5])
    v = 0.2 + 5.0 * np.exp(8.0 * (d @ a - 1.0))
    exact = np.stack([v, 0.8 * v, 0.6 * v + 0.1], -1)
    err = np.sqrt(np.mean((got - exact) ** 2) / np.mean(exact ** 2))
    assert err < 0.01, err


def test_turned_lobes_are_the_dome_frame_fit_turned_exactly():
    from sgbake.lighting.fit import fit_mixture

    r = _rot_x(63.0) @ np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    framed = framed_map(_sky(), EnvironmentFrame(r))
    assert framed.local is not None and np.allclose(framed.to_world, r)
    source, to_world = framed.source()
    turned = fit_mixture(source, lobes=3, to_world=to_world)
    own = fit_mixture(_sky(), lobes=3)
    assert np.allclose(turned.axis, own.axis @ r.T, atol=1e-12)
    assert np.array_equal(turned.sharpness, own.sharpness) and np.array_equal(turned.amplitude, own.amplitude)


def test_turned_chain_matches_brute_force_at_the_turned_directions():
    """The chain of a tilted dome against the brute-force texel sum of the dome-frame map at
    R^T of each texel's direction (the definition, nothing resampled): below 0.5 %."""
    from sgbake.lighting.prefilter import prefilter
    from tests.lighting.test_prefilter import _brute_compensated  # the texel sum, as texels store it

    r = _rot_x(-71.0)
    framed = framed_map(_sky(), EnvironmentFrame(r))
    source, to_world = framed.source()
    chain = prefilter(source, [16.0, 4.0], 8, to_world=to_world)
    for level, eta in zip(chain.levels, chain.sharpness):
        size = level.shape[1]
        dirs = sphere.cube_directions(size).reshape(-1, 3)
        exact = _brute_compensated(_sky(), dirs @ r, eta, size)
        got = level.reshape(-1, 3)
        err = np.sqrt(np.mean((got - exact) ** 2) / np.mean(exact ** 2))
        assert err < 0.005, (eta, err)


def test_frame_pickles_compares_and_knows_a_turn_about_y():
    f = EnvironmentFrame(_rot_x(20.0), [(0.0, 1.0, 0.0, 0.01, 1.0, 2.0, 3.0)])
    g = pickle.loads(pickle.dumps(f))  # records travel to Dask workers pickled
    assert g == f and hash(g) == hash(f) and g.yaw == 0.0 and g.suns == f.suns and g.key() == f.key()
    assert EnvironmentFrame(_rot_x(20.0)) != f
    turn_y = EnvironmentFrame(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
    assert turn_y.about_y and abs(turn_y.yaw - 90.0) < 1e-9


def test_no_frame_without_suns_or_tilt(tmp_path):
    stage, path = _stage(tmp_path, lights=[("Sun", "DistantLight", _sun_setup())])
    dome, lights, _ = read_lights(stage, path)
    assert environment_frame(dome, []) is None
    frame = environment_frame(dome, lights)
    assert isinstance(frame, EnvironmentFrame) and frame.about_y and len(frame.suns) == 1
    # energy in texture units: the dome's scale is 1 here
    assert np.allclose(frame.suns[0][4:], lights[0].energy)


def _rotation(q):
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@given(q=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
       seed=st.integers(0, 2**16), height=st.sampled_from([4, 9, 16]))
@settings(max_examples=40, deadline=None)
def test_rotate_map_is_a_convex_resampling(q, seed, height):
    """Any rotation: every output texel is a convex mix of input texels (within the input's range,
    finite), and a constant map stays that constant."""
    r = _rotation(q)
    img = np.random.default_rng(seed).gamma(0.5, 2.0, (height, 2 * height, 3))
    out = rotate_map(img, r)
    assert np.all(np.isfinite(out))
    assert out.min() >= img.min() - 1e-12 and out.max() <= img.max() + 1e-12
    flat = rotate_map(np.full((height, 2 * height, 3), 2.5), r)
    assert np.allclose(flat, 2.5, rtol=1e-12)


def test_bad_frames_are_usage_errors():
    from sgbake.errors import UsageError

    with pytest.raises(UsageError):
        EnvironmentFrame(np.diag([1.0, 1.0, -1.0]))  # a mirror
    with pytest.raises(UsageError):
        EnvironmentFrame(2.0 * np.eye(3))
    with pytest.raises(UsageError):
        EnvironmentFrame(np.eye(3), [(0.0, 1.0, 0.0, 4.0, 1.0, 1.0, 1.0)])  # half angle past pi
    with pytest.raises(UsageError):
        EnvironmentFrame(np.eye(3), [(0.0, 1.0, 0.0, 0.1, -1.0, 1.0, 1.0)])  # negative energy


@pytest.mark.parametrize("setup", [_sun_setup(intensity=float("inf")), _sun_setup(intensity=-5.0),
                                   _sun_setup(exposure=float("nan")), _sun_setup(color=(1.0, -0.5, 1.0))])
def test_bad_sun_is_an_input_error_naming_the_prim(tmp_path, setup):
    stage, path = _stage(tmp_path, lights=[("Sun", "DistantLight", setup)])
    with pytest.raises(InputError, match="DistantLight") as info:
        read_lights(stage, path)
    assert "/World/Sun" in str(info.value)
