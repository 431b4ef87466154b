"""MERL binary files: sgbake writes its own GGX as one, reads it back, fits it; malformed files."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.brdf import merl, models
from sgbake.errors import InputError


@pytest.fixture(scope="module")
def ggx_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("merl") / "ggx.binary"
    values = merl.tabulate("ggx", 0.4, f0=np.array([0.9, 0.6, 0.3]))
    merl.write_merl(path, values)
    return path, values


def test_round_trip_at_bin_centres(ggx_file):
    # At each bin's representative directions the lookup must return exactly what was written
    # (the file stores float64 divided by the channel scale): 1e-12 relative is rounding.
    path, values = ggx_file
    brdf = merl.load_merl(path)
    wi, wo = merl.bin_directions()
    rng = np.random.default_rng(0)
    pick = rng.choice(wi.shape[0], 5000, replace=False)
    got = brdf.evaluate(wi[pick], wo[pick])
    ok = (wi[pick, 2] > 0) & (wo[pick, 2] > 0)
    assert np.allclose(got[ok], values.T[pick][ok], rtol=1e-12, atol=0)


def test_lookup_matches_the_analytic_model_between_bins(ggx_file):
    # Away from bin centres the nearest-bin lookup differs from GGX by the variation over one
    # bin; over random directions with theta_h < 60 degrees the median relative difference of a
    # roughness-0.4 GGX is a few percent (bins are ~1 degree wide near the peak).
    path, _ = ggx_file
    brdf = merl.load_merl(path)
    rng = np.random.default_rng(1)
    wi = rng.normal(size=(4000, 3)); wi[:, 2] = np.abs(wi[:, 2]); wi /= np.linalg.norm(wi, axis=-1, keepdims=True)
    wo = rng.normal(size=(4000, 3)); wo[:, 2] = np.abs(wo[:, 2]); wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
    n = np.array([0.0, 0.0, 1.0])
    ref = models.ggx(wi, wo, n, 0.4, f0=np.array([0.9, 0.6, 0.3]))
    got = brdf.evaluate(wi, wo)
    th, _, _ = merl.half_diff_angles(wi, wo)
    keep = (th < np.radians(60)) & (wi[:, 2] > 0.1) & (wo[:, 2] > 0.1)
    rel = np.abs(got[keep] - ref[keep]) / ref[keep]
    assert np.median(rel) < 0.05


def test_fit_of_measured_ggx_matches_fit_of_analytic(ggx_file):
    # The MERL path through the fitter: a 1-lobe fit of the tabulated GGX (luminance) at normal
    # incidence has nearly the same sharpness as the fit of the analytic luminance BRDF.
    from sgbake.brdf import fit

    path, _ = ggx_file
    brdf = merl.load_merl(path)
    m = fit.fit_slice("merl", 0.9, 0.4, 1, brdf=brdf.local_brdf(), alpha=brdf.width_alpha())
    luma = np.array([0.2126, 0.7152, 0.0722])
    f0 = np.array([0.9, 0.6, 0.3])

    def analytic(wi, wo):
        return models.ggx(wi, wo[None], np.array([0, 0, 1.0]), 0.4, f0=f0) @ luma

    a = fit.fit_slice("merl", 0.9, 0.4, 1, brdf=analytic, alpha=0.16)
    # 10 %: nearest-bin quantisation of the data changes the fitted width a little
    assert m.sharpness[0] == pytest.approx(a.sharpness[0], rel=0.1)
    assert brdf.width_alpha() == pytest.approx(0.16, rel=0.5)


@pytest.mark.parametrize("content, message", [
    (b"", "shorter than the 12-byte header"),
    (np.array([90, 90, 90], "<i4").tobytes(), "dimensions"),
    (np.array([90, 90, 180], "<i4").tobytes() + b"\0" * 80, "truncated"),
])
def test_malformed_files(tmp_path, content, message):
    path = tmp_path / "bad.binary"
    path.write_bytes(content)
    with pytest.raises(InputError, match=message) as info:
        merl.load_merl(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_cli_fits_a_merl_file(ggx_file, tmp_path):
    # `sgbake brdf --model merl`: one roughness row; at normal incidence the lobe energy is the
    # measured (luminance) albedo of the tabulated GGX, within 5 % (nearest-bin data, energy term).
    import json

    from click.testing import CliRunner

    from sgbake import sg
    from sgbake.brdf import fit, load_lut
    from sgbake.cli import cli

    path, _ = ggx_file
    out = tmp_path / "merl.exr"
    res = CliRunner().invoke(cli, ["brdf", "--model", "merl", "--merl", str(path), "--lobes", "2",
                                   "--resolution", "4x1", "-o", str(out), "--json", "-q"], prog_name="sgbake")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout.strip().splitlines()[-1])["resolution"] == [4, 1]
    lut = load_lut(out)
    assert lut.data.shape == (1, 4, 2, 4)
    axis, eta, amp = lut.lobes(np.array([0, 0, 1.0]), np.array([0, 0, 1.0]), 0.4)
    brdf = merl.load_merl(path)
    wi, w = fit.slice_nodes(1.0, brdf.width_alpha())
    albedo = float(np.sum(w * brdf.local_brdf()(wi, np.array([0, 0, 1.0])) * np.maximum(wi[:, 2], 0)))
    assert float(np.sum(sg.integral(eta, amp))) == pytest.approx(albedo, rel=0.05)
