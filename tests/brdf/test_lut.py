"""The LUT: file round trip, world-space reconstruction, degenerate views, parameter errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sg
from sgbake.brdf import build_lut, load_lut, lut_key, write_lut
from sgbake.brdf import accuracy as acc
from sgbake.brdf import fit as fitmod
from sgbake.errors import AssetError, UsageError
from sgbake.io.images import read_attributes, write_exr


def test_exr_round_trip_and_header(small_lut, tmp_path):
    path = write_lut(small_lut, tmp_path / "lut.exr")
    attrs = read_attributes(path)
    assert attrs["sgbake:content"] == "brdf-lut"
    assert attrs["sgbake:model"] == "ggx" and attrs["sgbake:lobes"] == 3
    assert attrs["sgbake:layout"] == "lobes-side-by-side"
    assert attrs["sgbake:variant"] == "cosine-weighted"
    assert list(attrs["sgbake:cosThetaRange"]) == [0.0, 1.0]
    assert attrs["sgbake:roughnessRange"][0] == pytest.approx(0.05)
    assert (attrs["width"], attrs["height"], attrs["channels"]) == (27, 7, 4)
    back = load_lut(path)
    assert np.array_equal(back.data, small_lut.data)  # float32 stored exactly
    n = np.array([0.0, 1.0, 0.0])
    v = np.array([0.6, 0.8, 0.0])
    for a, b in zip(back.lobes(n, v, 0.4, 0.04), small_lut.lobes(n, v, 0.4, 0.04)):
        assert np.array_equal(a, b)


def test_not_a_lut_is_an_asset_error(tmp_path):
    path = write_exr(tmp_path / "other.exr", np.zeros((2, 2, 4), np.float32), {"sgbake:content": "env"})
    with pytest.raises(AssetError, match="not a BRDF LUT"):
        load_lut(path)


def test_nodes_reproduce_the_fit(small_lut):
    # At a node, the LUT's (warm-started, stored in float32) lobes are as good as a fresh fit there.
    k, i = 3, 6
    n_cos, n_rough = small_lut.resolution
    cos_o = i / (n_cos - 1)
    rough = 0.05 * 20.0 ** (k / (n_rough - 1))  # the log roughness axis
    direct = fitmod.fit_slice("ggx", cos_o, rough, 3, "cosine-weighted")
    wo = np.array([np.sqrt(1 - cos_o ** 2), 0.0, cos_o])
    axis, eta, amp = small_lut.lobes(np.array([0.0, 0.0, 1.0]), wo, rough)
    # the warm-started LUT may sit in another (equally good) local minimum than a fresh fit, so
    # compare what matters: the lobe sums on the fit's quadrature grid, within 2 % of the target
    wi, w = fitmod.slice_nodes(cos_o, rough ** 2)
    target = sum(fitmod.slice_targets("ggx", cos_o, rough, wi, "cosine-weighted"))
    ga = sum(sg.evaluate(wi, axis[j], eta[j], amp[j]) for j in range(3))
    phi = np.arccos(cos_o) + direct.delta
    axes = np.stack([-np.sin(phi), 0 * phi, np.cos(phi)], -1)
    gb = sum(sg.evaluate(wi, axes[j], direct.sharpness[j], direct.a[j] + direct.b[j]) for j in range(3))
    norm = np.sqrt(np.sum(w * target ** 2))
    ea = np.sqrt(np.sum(w * (ga - target) ** 2)) / norm
    eb = np.sqrt(np.sum(w * (gb - target) ** 2)) / norm
    assert ea <= eb + 0.02


def test_world_space_is_rotation_invariant(small_lut):
    # Rotating normal and view rotates the lobes: the LUT has no preferred world axis.
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    n = np.array([0.0, 0.0, 1.0])
    v = np.array([0.5, 0.0, np.sqrt(0.75)])
    a1, e1, m1 = small_lut.lobes(n, v, 0.3, 0.5)
    a2, e2, m2 = small_lut.lobes(q @ n, q @ v, 0.3, 0.5)
    assert np.allclose(a1 @ q.T, a2, atol=1e-12)
    assert np.allclose(e1, e2) and np.allclose(m1, m2)
    # axes lie in the plane of incidence
    assert np.allclose(a1[:, 1], 0.0, atol=1e-12)


def test_broadcasting_and_rgb_f0(small_lut):
    rng = np.random.default_rng(4)
    n = rng.normal(size=(5, 1, 3)); n /= np.linalg.norm(n, axis=-1, keepdims=True)
    v = rng.normal(size=(1, 4, 3)); v /= np.linalg.norm(v, axis=-1, keepdims=True)
    rough = rng.uniform(0, 1, size=(5, 4))
    f0 = np.array([0.9, 0.6, 0.3])
    axis, eta, amp = small_lut.lobes(n, v, rough, f0)
    assert axis.shape == (3, 5, 4, 3) and eta.shape == (3, 5, 4) and amp.shape == (3, 5, 4, 3)
    # Fresnel linearity: an RGB f0 equals the per-channel scalar calls (no refit)
    _, _, green = small_lut.lobes(n, v, rough, 0.6)
    assert np.allclose(amp[..., 1], green, rtol=1e-12)
    _, _, a0 = small_lut.lobes(n, v, rough, 0.0)
    _, _, a1 = small_lut.lobes(n, v, rough, 1.0)
    assert np.allclose(amp, a0[..., None] * (1 - f0) + a1[..., None] * f0, rtol=1e-10, atol=1e-300)




def test_degenerate_cases(small_lut):
    n = np.array([0.0, 0.0, 1.0])
    cases = [np.array([0.0, 0.0, 1.0]),            # normal incidence: tangent undefined
             np.array([1e-9, 0.0, 1.0]),           # almost normal
             np.array([1.0, 0.0, 0.0]),            # grazing
             np.array([0.8, 0.0, -0.6])]           # below the horizon: treated as grazing
    for v in cases:
        v = v / np.linalg.norm(v)
        for rough in (0.0, 0.05, 1.0):
            axis, eta, amp = small_lut.lobes(n, v, rough, 0.04)
            assert np.all(np.isfinite(axis)) and np.all(np.isfinite(eta)) and np.all(np.isfinite(amp))
            assert np.allclose(np.linalg.norm(axis, axis=-1), 1.0)
            assert np.all(eta > 0) and np.all(amp >= 0)
    # continuity at normal incidence: a tiny tilt changes the lobes by a tiny amount
    a0, _, _ = small_lut.lobes(n, cases[0], 0.4)
    a1, _, _ = small_lut.lobes(n, np.array([1e-5, 0.0, 1.0]) / np.linalg.norm([1e-5, 0, 1]), 0.4)
    assert np.allclose(a0, a1, atol=1e-4)
    # below the horizon equals grazing
    g1 = small_lut.lobes(n, np.array([0.8, 0.0, -0.6]), 0.3)[1]
    g2 = small_lut.lobes(n, np.array([1.0, 0.0, 0.0]), 0.3)[1]
    assert np.allclose(g1, g2)


@pytest.mark.parametrize("rough", [-0.1, 1.5, float("nan")])
def test_bad_roughness(small_lut, rough):
    with pytest.raises(UsageError, match="roughness must be in"):
        small_lut.lobes(np.array([0, 0, 1.0]), np.array([0, 0, 1.0]), rough)


@pytest.mark.parametrize("kwargs, message", [
    (dict(lobes=0), "lobes must be in"), (dict(lobes=7), "lobes must be in"),
    (dict(model="phong"), "unknown BRDF model"), (dict(variant="fast"), "variant must be"),
    (dict(resolution=(1, 4)), "resolution"),
])
def test_bad_build_parameters(kwargs, message):
    args = dict(model="ggx", lobes=2, resolution=(4, 4))
    args.update(kwargs)
    with pytest.raises(UsageError, match=message):
        build_lut(**args)


def test_lut_key_is_stable_and_distinct():
    k = lut_key("ggx", 3, (64, 64), "cosine-weighted")
    assert k == lut_key("ggx", 3, [64, 64], "cosine-weighted") and len(k) == 16
    assert k != lut_key("ggx", 3, (64, 64), "seed") != lut_key("ggx", 2, (64, 64), "seed")


def test_fit_accuracy_at_normal_incidence(small_lut):
    # J = 3 GGX at a roughness node (0.05 * 20^(3/6), log axis) and the view at the normal: against
    # quadrature of the exact BRDF, SG lights of sharpness 10 and 1000; the bound 3 % is the
    # issue's target (this coarse 9 x 7 table is exact at its nodes; between them see docs/brdf.md).
    rough = 0.05 * 20.0 ** 0.5
    for eta_l in (10.0, 1000.0):
        assert acc.sg_light_error(small_lut, "ggx", 1.0, rough, eta_l) < 0.03


def test_seed_variant_stores_cosine_product():
    # The seed's lobes are the fitted rho_s lobes times the cosine SG (2.133, 1.170) about n: at
    # normal incidence (axes on n) the product's sharpness is eta + 2.133 and its amplitude is
    # 1.17 times the rho_s lobe's (sgbake.sg.product, exact).
    res = fitmod.fit_slice("ggx", 1.0, 1.0, 1, "seed")
    eta = np.exp(res.shape_params[1])
    assert res.sharpness[0] == pytest.approx(eta + fitmod.COSINE_SHARPNESS, rel=1e-9)
    # the rho_s lobe's amplitude is the shape fit's (the Fresnel pair only splits it)
    mu = np.exp(res.shape_params[2])
    assert res.a[0] + res.b[0] == pytest.approx(fitmod.COSINE_AMPLITUDE * mu, rel=1e-9)
    lut = build_lut("ggx", 1, (3, 2), "seed", workers=1)
    assert np.isfinite(lut.data).all() and lut.variant == "seed"


@settings(max_examples=100, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(0.0, 1.0), st.floats(0.0, 2 * np.pi), st.floats(0.0, 1.0))
def test_lobes_finite_everywhere(small_lut, cos_o, rough, phi, f0):
    # Every view (below the horizon, grazing, normal), every roughness including 0, any f0:
    # unit axes, positive sharpness, non-negative finite amplitudes.
    n = np.array([0.3, 0.4, np.sqrt(0.75)])
    t = np.cross(n, [0.0, 0.0, 1.0]); t /= np.linalg.norm(t)
    b = np.cross(n, t)
    s = np.sqrt(max(1 - cos_o ** 2, 0.0))
    v = cos_o * n + s * (np.cos(phi) * t + np.sin(phi) * b)
    axis, eta, amp = small_lut.lobes(n, v, rough, f0)
    assert np.all(np.isfinite(axis)) and np.allclose(np.linalg.norm(axis, axis=-1), 1.0)
    assert np.all(np.isfinite(eta)) and np.all(eta > 0)
    assert np.all(np.isfinite(amp)) and np.all(amp >= 0)


def test_align_slots_undoes_a_row_permutation():
    # Two rows holding the same lobes in different slots (a row's chain can settle that way):
    # the alignment puts every node's lobes back in the slots of the row below, and only ever
    # permutes a node's lobes (so its lobe sum is unchanged). Exact: it is a permutation.
    from sgbake.brdf.lut import _align_slots

    rng = np.random.default_rng(3)
    base = np.stack([np.linspace(-0.1, 0.1, 3), np.log([50.0, 200.0, 800.0]), rng.random(3), rng.random(3)], -1)
    data = np.stack([np.stack([base + 0.01 * i + 0.19 * k * np.array([0, 1, 0, 0]) for i in range(6)])
                     for k in range(4)])
    want = data.copy()
    data[2] = data[2][:, [2, 0, 1]]
    data[3, 4] = data[3, 4][[1, 0, 2]]
    _align_slots(data)
    assert np.array_equal(data, want)


def test_the_bake_s_table_has_no_needle_lobes():
    # The table `sgbake bake` builds by default (J = 4, 32 x 32): every lobe within 64 x the
    # sharpness of the warped NDF lobe, 2 / alpha^2 / (4 cos theta_o). A needle lobe (sharpness
    # ~1e6 on a slice's peak, 18 000 x: what the plain L2 fit, beta = 0, did at roughness 0.45)
    # reads the chain's sharpest level with its full energy and blows a small bright light up
    # into a spot: a sphere of roughness 0.5 under studio_small_03 went to 44 % image error.
    # Measured with beta = 1: at most 6.9 x up to roughness 0.7, 20.3 x at 0.75 (a broad NDF,
    # sharpness 6, fitted by lobes of about 100 near grazing views: shape, not needles).
    from sgbake.brdf.params import BrdfTableParams
    from sgbake.brdf.sharpness import ndf_sharpness

    lut = build_lut("ggx", BrdfTableParams.BAKE_LOBES, BrdfTableParams.BAKE_RESOLUTION)
    cos_o = np.linspace(0.02, 1.0, 40)
    theta = np.arccos(cos_o)
    n = np.tile([0.0, 0.0, 1.0], (40, 1))
    v = np.stack([np.sin(theta), np.zeros(40), cos_o], axis=1)
    worst = 0.0
    for rough in np.linspace(0.05, 1.0, 39):
        _, sharp, amp = lut.lobes(n, v, rough, np.ones((1, 3)))
        warped = ndf_sharpness(rough) / (4.0 * np.maximum(cos_o, 0.02))
        worst = max(worst, float((sharp / warped).max()))
        assert np.all(np.isfinite(sharp)) and np.all(np.isfinite(amp))
    assert worst < 64.0, worst


# --------------------------------------------------------------------------------------------
# the exact-cosine variant (contract version 2) and Lut.response
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cosine_lut():
    """A tiny exact-cosine table: 2 lobes, 4 x 3 nodes."""
    return build_lut("ggx", 2, (4, 3), "exact-cosine", workers=1)


def _quadrature_response(lut, n, v, rough, f0, light, eta_l):
    """``Σ_l ∫ G_l L [max(0, n.w)]`` by quadrature of each lobe's product with the light (about
    the sharper of the two), independent of the SG product and of Tokuyoshi's fit."""
    from sgbake.testing import integrate_sphere

    axis, eta, amp = lut.lobes(n, v, rough, f0)
    total = 0.0
    for j in range(axis.shape[0]):
        def f(w, j=j):
            g = sg.evaluate(w, axis[j], eta[j], amp[j]) * sg.evaluate(w, light, eta_l, 1.0)
            return g * np.maximum(w @ n, 0.0) if lut.exact_cosine else g

        frame, sharp = (light, eta_l) if eta_l >= eta[j] else (axis[j], float(eta[j]))
        total += float(integrate_sphere(f, frame, sharp, n_azimuth=128))
    return total


@settings(max_examples=12, deadline=None)
@given(st.floats(0.0, 1.45), st.floats(0.1, 1.0), st.floats(-3.0, 3.0), st.floats(0.0, 1.0),
       st.floats(0.0, 4.0), st.floats(0.0, 6.3))
def test_response_matches_quadrature(cosine_lut, theta_o, rough, log_eta_l, f0, light_theta, light_phi):
    # Lut.response against quadrature of the lobes themselves (times the cosine for the
    # exact-cosine table): within 2e-3 of the product lobes' energy (Tokuyoshi's fit is within
    # 0.0013 of it, sg.py) plus 1e-6 relative; finite and non-negative everywhere.
    n = np.array([0.0, 0.0, 1.0])
    v = np.array([np.sin(theta_o), 0.0, np.cos(theta_o)])
    light = np.array([np.sin(light_theta) * np.cos(light_phi), np.sin(light_theta) * np.sin(light_phi),
                      np.cos(light_theta)])
    eta_l = 10.0 ** log_eta_l
    got = float(cosine_lut.response(n, v, rough, f0, light, eta_l))
    ref = _quadrature_response(cosine_lut, n, v, rough, f0, light, eta_l)
    axis, eta, amp = cosine_lut.lobes(n, v, rough, f0)
    energy = float(np.sum(sg.inner_product(axis, eta, amp, np.broadcast_to(light, axis.shape),
                                           np.full(eta.shape, eta_l), np.ones(eta.shape))))
    assert np.isfinite(got) and got >= 0.0
    assert abs(got - ref) <= 2e-3 * energy + 1e-6 * ref


def test_response_of_a_cosine_weighted_table_is_the_sg_inner_product(small_lut):
    # No cosine: the response is the exact SG inner product; quadrature agrees to 1e-6, and an
    # RGB f0 gives three channels, each the scalar response at that f0.
    n = np.array([0.0, 0.0, 1.0])
    v = np.array([0.6, 0.0, 0.8])
    light = np.array([-0.5, 0.1, 0.86]) / np.linalg.norm([-0.5, 0.1, 0.86])
    got = float(small_lut.response(n, v, 0.4, 0.5, light, 30.0))
    assert got == pytest.approx(_quadrature_response(small_lut, n, v, 0.4, 0.5, light, 30.0), rel=1e-6)
    rgb = small_lut.response(n, v, 0.4, np.array([0.1, 0.5, 0.9]), light, 30.0)
    assert rgb.shape == (3,) and rgb[1] == pytest.approx(got, rel=1e-12)
    many = small_lut.response(np.broadcast_to(n, (5, 3)), v, np.linspace(0.1, 1.0, 5), None, light, 30.0)
    assert many.shape == (5,) and np.all(np.isfinite(many))


def test_cosine_table_header_and_round_trip(cosine_lut, tmp_path):
    attrs = read_attributes(write_lut(cosine_lut, tmp_path / "c.exr"))
    assert attrs["sgbake:variant"] == "exact-cosine" and attrs["sgbake:brdfContract"] == 2
    back = load_lut(tmp_path / "c.exr")
    assert back.exact_cosine and np.array_equal(back.data, cosine_lut.data)


def test_contract_versions(small_lut, cosine_lut, tmp_path):
    # A table written before the contract had a version (no sgbake:brdfContract) still loads as
    # what it is; a newer contract, or an exact-cosine table claiming version 1, is one line.
    old = dict(small_lut.header())
    old.pop("sgbake:brdfContract")
    path = write_exr(tmp_path / "old.exr", small_lut.texture(), old, channel_names=("R", "G", "B", "A"))
    back = load_lut(path)
    assert back.variant == "cosine-weighted" and not back.exact_cosine
    assert np.array_equal(back.data, small_lut.data)
    for header, message in [(dict(cosine_lut.header(), **{"sgbake:brdfContract": 3}), "contract version 3 is newer"),
                            (dict(cosine_lut.header(), **{"sgbake:brdfContract": 1}), "unknown BRDF LUT variant")]:
        path = write_exr(tmp_path / "bad.exr", cosine_lut.texture(), header, channel_names=("R", "G", "B", "A"))
        with pytest.raises(AssetError, match=message) as info:
            load_lut(path)
        assert "\n" not in str(info.value)
