"""The bake's lobe count by pixel errors: the scores against texel quadrature, the selection
rule, a miss carried from the bake to the layer and to ``sgbake validate [--strict]``, and the
bake's lighting task reading large maps box-reduced."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sg, sphere
from sgbake.lighting import select
from sgbake.lighting.fit import DEAD_LOBE, FitResult

from tests.lighting.conftest import sg_map


def star_map(width=64, stars=120, seed=7):
    """A dim sky with many one-texel stars: no 32 isotropic lobes follow them under a shadow edge."""
    rng = np.random.default_rng(seed)
    img = np.full((width // 2, width, 3), 0.02, np.float32)
    rows = rng.integers(2, width // 2 - 2, stars)
    cols = rng.integers(0, width, stars)
    img[rows, cols] = rng.uniform(20.0, 60.0, (stars, 1)).astype(np.float32)
    return img


def test_shadowed_reference_of_a_constant_sky_is_the_closed_form():
    # L = 1: ∫ [w.p >= 0] max(0, n.w) = pi for p = n, pi / 2 for p perpendicular to n, 0 for p = -n
    img = np.ones((128, 256, 3), np.float32)
    n = np.array([[0.0, 1.0, 0.0]] * 3)
    p = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    got = select.shadowed_reference(img, n, p)[:, 0]
    np.testing.assert_allclose(got, [np.pi, np.pi / 2, 0.0], atol=2e-3 * np.pi)


def test_shadowed_runtime_is_irradiance_when_unshadowed_and_zero_when_hidden():
    axis = np.array([[0.0, 1.0, 0.0]])
    eta, mu = np.array([500.0]), np.array([[2.0, 1.0, 0.5]])
    n = np.array([[0.0, 1.0, 0.0]] * 2)
    far = sphere.normalize(np.array([[0.0, 1.0, 0.3], [0.0, -1.0, 0.0]]))   # lobe visible / behind
    got = select.shadowed_runtime(axis, eta, mu, n, far)
    e = sg.irradiance_tokuyoshi(axis, eta, mu, n[:1])[0]
    np.testing.assert_allclose(got[0], e, rtol=1e-6)
    assert np.all(got[1] <= 1e-6 * e)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), log_eta=st.floats(-1.0, 4.0), k=st.integers(1, 6))
def test_shadowed_runtime_is_finite_and_at_most_the_unshadowed_irradiance(seed, log_eta, k):
    rng = np.random.default_rng(seed)
    axis = sphere.normalize(rng.normal(size=(k, 3)))
    eta = 10.0 ** (log_eta + rng.uniform(-0.5, 0.5, k))
    mu = rng.uniform(0.0, 1e4, (k, 3))
    n = sphere.normalize(rng.normal(size=(16, 3)))
    p = sphere.normalize(rng.normal(size=(16, 3)))
    got = select.shadowed_runtime(axis, eta, mu, n, p)
    e = sg.irradiance_tokuyoshi(axis[None], eta[None], mu[None], n[:, None]).sum(axis=1)
    assert np.all(np.isfinite(got)) and np.all(got >= 0.0)
    assert np.all(got <= e * (1 + 1e-9) + 1e-12)


def test_the_scores_of_the_exact_lobes_are_the_runtime_error_alone():
    # a map made of SG lobes, scored with those very lobes: what is left is the runtime's own
    # approximation (Tokuyoshi irradiance; the product-lobe visibility V_k E_k, small for a sharp
    # lobe, 8.8 % for a lone sharpness-2 sky on this score: a floor no K removes)
    sun = sphere.normalize([0.3, 0.8, 0.5])
    img = sg_map(256, [sun], [200.0], [[50.0, 40.0, 30.0]])
    exact = FitResult(np.array([sun]), np.array([200.0]), np.array([[50.0, 40.0, 30.0]]))
    errors = select.pixel_errors(exact, select.pixel_reference(img, (1.0, 10.0)))
    assert errors["irradiance"] < 1e-3 and errors["gamma"] < 1e-3
    assert errors["shadowed_irradiance"] < select.TARGETS["shadowed_irradiance"]
    # the lobe moved by 10 degrees is seen by every score
    moved = FitResult(sphere.normalize(np.array([sun + [0.18, 0.0, 0.0]])), exact.sharpness, exact.amplitude)
    worse = select.pixel_errors(moved, select.pixel_reference(img, (1.0, 10.0)))
    for name in ("irradiance", "shadowed_irradiance", "gamma"):
        assert worse[name] > 3 * errors[name] and worse[name] > 0.05


@pytest.fixture(scope="module")
def star_selection():
    return select.select_lobes(star_map())


def test_a_smooth_sky_keeps_the_first_rung():
    smooth = sg_map(64, [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]], [1.5, 2.0], [[0.4, 0.6, 1.0], [0.2, 0.15, 0.1]], 0.05)
    fit, record = select.select_lobes(smooth)
    assert list(record["tried"]) == [str(select.LADDER[0])] and record["missed"] == []
    assert all(record["errors"][name] <= t for name, t in record["targets"].items())
    assert fit.lobes <= select.LADDER[0] and select.miss_message(record) is None


def test_a_missed_target_keeps_the_best_rung_and_says_so(star_selection):
    fit, record = star_selection
    assert list(record["tried"]) == [str(k) for k in select.LADDER]
    assert record["missed"]
    worst = {k: max(e[n] / record["targets"][n] for n in record["targets"]) for k, e in record["tried"].items()}
    assert worst[str(record["lobes"])] == min(worst.values())
    peak = fit.amplitude.max(axis=1)
    assert np.all(peak >= DEAD_LOBE * peak.max())
    text = select.miss_message(record)
    assert text.startswith("lobe count:") and f"K = {record['lobes']}" in text


def test_rungs_fitted_on_a_worker_are_the_lone_fits(star_selection):
    # the rungs fit on a worker thread; each is the fit a lone call makes, bit for bit
    from sgbake.lighting.fit import fit_mixture

    fit, record = star_selection
    alone = fit_mixture(star_map(), lobes=record["lobes"])
    for a, b in ((fit.axis, alone.axis), (fit.sharpness, alone.sharpness), (fit.amplitude, alone.amplitude)):
        np.testing.assert_array_equal(a, b)
    assert record["fit_cpu_seconds"] > 0 and record["fit_seconds"] > 0


def test_a_cancelled_fit_stops_with_cancelled():
    import threading

    from sgbake.lighting.fit import Cancelled, fit_mixture

    cancel = threading.Event()
    cancel.set()
    with pytest.raises(Cancelled):
        fit_mixture(star_map(), lobes=4, cancel=cancel)


def _star_scene(root):
    from sgbake.io.images import write_exr
    from sgbake.scene import procedural as proc
    from sgbake.scene.compose import MaterialSpec, MeshPart, write_scene

    root.mkdir(parents=True, exist_ok=True)
    write_exr(root / "stars.exr", star_map())
    return write_scene(root / "scene.usda", env=root / "stars.exr",
                       parts=[MeshPart("Floor", proc.plane(2.0, 2, name="Floor"))],
                       materials=[MaterialSpec("diffuse", color=(0.5, 0.5, 0.5), name="Grey")])


def test_a_miss_goes_from_the_bake_to_the_layer_and_to_validate(tmp_path, star_selection):
    from tests.scene.material_scenes import sgbake

    scene = _star_scene(tmp_path / "scene")
    res = sgbake("bake", scene, "-o", tmp_path / "out", "--visibility", "vertex", "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    # "MAP: message", as every command shows a library warning; the same rule as in the library
    found = [w["message"].split(": ", 1)[1] for w in summary["warnings"] if "lobe count:" in w["message"]]
    expected = select.miss_message(star_selection[1])   # the map as the EXR stores it: figures may differ
    assert len(found) == 1 and found[0].split(" at ")[0] == expected.split(" at ")[0]
    assert "sgbake: warning:" in res.stderr and "lobe count:" in res.stderr
    layer = tmp_path / "out" / "scene.sgbake.usda"
    from sgbake.usd.layer import read_layer_data

    record = json.loads(read_layer_data(layer)["lighting"])
    assert record["warnings"] == found and record["errors"]["shadowed_irradiance"] > 0.02

    text = sgbake("validate", layer)
    assert text.exit_code == 0 and "valid" in text.stdout and "warning: lighting-target" in text.stdout
    doc = sgbake("validate", layer, "--json")
    obj = json.loads(doc.stdout)
    assert doc.exit_code == 0 and obj["valid"] and obj["layer_warnings"][0]["code"] == "lighting-target"
    assert any("lighting-target" in w["message"] for w in obj["warnings"])
    junit = sgbake("validate", layer, "--format", "junit")
    suite = ET.fromstring(junit.stdout)
    assert suite.get("failures") == "0" and "lighting-target" in suite.find("system-out").text
    strict = sgbake("validate", layer, "--strict", "--format", "junit")
    suite = ET.fromstring(strict.stdout)
    assert strict.exit_code == 1 and suite.get("failures") == "1"
    assert [c.get("name") for c in suite.iter("testcase") if c.find("failure") is not None] == ["lighting-target"]
    # a cached rebake passes the miss on again
    again = sgbake("bake", scene, "-o", tmp_path / "out", "--visibility", "vertex", "--json")
    assert [w["message"].split(": ", 1)[1] for w in json.loads(again.stdout)["warnings"]
            if "lobe count:" in w["message"]] == found


def test_the_bake_fits_a_large_map_on_its_box_reduction(tmp_path, monkeypatch):
    # the lighting task reads a map wider than FIT_WIDTH as sgbake light does: its box reduction,
    # so a map and its 2x2-replicated copy (whose reduction is the map, exactly) give the same lobes
    from sgbake.io.images import write_exr
    from sgbake.lighting import bake
    from sgbake.lighting.params import LightingParams
    from sgbake.scene.tasks import run_lighting

    img = star_map(64, 20)
    write_exr(tmp_path / "small.exr", img)
    write_exr(tmp_path / "large.exr", np.repeat(np.repeat(img, 2, axis=0), 2, axis=1))
    monkeypatch.setattr(bake, "FIT_WIDTH", 64)
    params = LightingParams(lobes=4)
    small = run_lighting("a" * 64, params, str(tmp_path / "small.exr"), str(tmp_path / "c1"))
    large = run_lighting("b" * 64, params, str(tmp_path / "large.exr"), str(tmp_path / "c2"))
    for name in ("axis", "sharpness", "amplitude"):
        np.testing.assert_allclose(large[name], small[name], rtol=1e-9, atol=1e-12)
    assert large["fit_error"] == pytest.approx(small["fit_error"], rel=1e-9)
