"""Parity of runtime_glsl/sgbake/sg.glsl (float32, Mesa llvmpipe) with sgbake.sg (float64).

Both sides get the same float32 inputs (Python evaluates them in float64), so every difference is
the GLSL side's float32 rounding plus its replacements for expm1/erf/erfc. The bounds are the ones
stated in the header of sg.glsl, derived there:

* an exponent of magnitude x rounds with a relative error of a few eps, which ``exp`` turns into a
  relative error of ``eps * x`` of the value: bounds ``eps (a + b x)``;
* the fitted irradiance is 1-Lipschitz in the cosine ``n.xi`` once divided by the SG's energy, so
  its errors are absolute fractions of that energy (2e-6); the half-space fraction is steep in
  ``d`` only where ``|d| < 3/sqrt(eta)``, so ``d``'s rounding costs a few eps there (1e-6);
* float32 underflow (llvmpipe flushes denormals) is allowed below ``2 FLT_MIN`` times the
  amplitudes.

Inputs cover sharpness 1e-4..1e4 (and 1e5 for finiteness), identical, nearly identical, antipodal
and nearly antipodal axes, zero and huge (1e12) amplitudes, drawn by hypothesis.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.special import erf, erfc

from sgbake import sg

pytestmark = pytest.mark.gl

EPS = 2.0 ** -23
FLT_MIN = 2.0 ** -126
#: Underflow allowance: llvmpipe flushes denormals, so a value below FLT_MIN times the 4 pi (or
#: 2 pi) factors in front of an exp may come back as 0.
UNDER = 32 * FLT_MIN
SETTINGS = settings(max_examples=25, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def f32(x):
    """Round to float32 and hand back float64 (the exact values the GPU sees)."""
    return np.asarray(x, np.float32).astype(np.float64)


def unit(v):
    return f32(v / np.linalg.norm(v, axis=-1, keepdims=True))


RELATIONS = ("random", "identical", "near", "antipodal", "near_antipodal")


@st.composite
def lobe_pairs(draw, max_n=32, log_lo=-4.0, log_hi=4.0):
    """Pairs of lobes: axes (N, 3) twice, sharpness (N,) twice, amplitudes (N,) twice."""
    n = draw(st.integers(1, max_n))
    log_s = st.floats(log_lo, log_hi, allow_nan=False)
    s1 = f32(10.0 ** np.array(draw(st.lists(log_s, min_size=n, max_size=n))))
    equal = draw(st.booleans())  # equal sharpness makes r = 0 for antipodal axes
    s2 = s1.copy() if equal else f32(10.0 ** np.array(draw(st.lists(log_s, min_size=n, max_size=n))))
    amp = st.one_of(st.just(0.0), st.floats(1e-6, 1e12))
    m1 = f32(draw(st.lists(amp, min_size=n, max_size=n)))
    m2 = f32(draw(st.lists(amp, min_size=n, max_size=n)))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    a1 = unit(rng.normal(size=(n, 3)))
    rel = rng.choice(len(RELATIONS), n)
    tiny = 10.0 ** rng.uniform(-7, -2, (n, 1))
    a2 = unit(rng.normal(size=(n, 3)))
    a2 = np.where((rel == 1)[:, None], a1, a2)
    a2 = np.where((rel == 2)[:, None], unit(a1 + tiny * rng.normal(size=(n, 3))), a2)
    a2 = np.where((rel == 3)[:, None], -a1, a2)
    a2 = np.where((rel == 4)[:, None], unit(-a1 + tiny * rng.normal(size=(n, 3))), a2)
    return a1, s1, m1, a2, s2, m2


def product_exponent(a1, s1, a2, s2):
    r = np.linalg.norm(s1[:, None] * a1 + s2[:, None] * a2, axis=1)
    return s1 + s2 - r, r


def check(got, ref, tol, name):
    """``|got - ref| <= tol`` element-wise, with a message naming the worst element."""
    got = np.asarray(got, np.float64)
    assert np.all(np.isfinite(got)), f"{name}: non-finite result"
    err = np.abs(got - ref)
    bad = err > tol
    if np.any(bad):
        k = int(np.argmax(np.where(bad, err / np.maximum(tol, 1e-300), 0)))
        raise AssertionError(f"{name}: element {k}: got {got.flat[k]!r}, want {ref.flat[k]!r}, "
                             f"error {err.flat[k]:.3g} > bound {np.broadcast_to(tol, err.shape).flat[k]:.3g}")


# ----------------------------------------------------------------------------------------------
@SETTINGS
@given(lobe_pairs())
def test_evaluate(gl, lobes):
    a1, s1, m1, a2, s2, m2 = lobes
    got = gl.run("sgEvaluate(w, axis, eta, mu)", {"w": a2, "axis": a1, "eta": s1, "mu": m1})
    ref = sg.evaluate(a2, a1, s1, m1)
    x = 0.5 * s1 * np.sum((a2 - a1) ** 2, axis=1)
    check(got, ref, EPS * (8 + 2 * x) * ref + UNDER * m1, "sgEvaluate")
    assert np.all(got >= 0)
    # RGB overload and the SG struct form agree with the scalar one
    rgb = gl.run("sgEvaluate(w, SG(axis, eta, vec3(mu, 2.0 * mu, 0.0)))",
                 {"w": a2, "axis": a1, "eta": s1, "mu": m1}, output="vec3")
    np.testing.assert_array_equal(rgb[:, 0], got)
    np.testing.assert_array_equal(rgb[:, 2], 0.0)


@SETTINGS
@given(lobe_pairs())
def test_product(gl, lobes):
    a1, s1, m1, a2, s2, m2 = lobes
    inputs = {"a1": a1, "s1": s1, "m1": m1, "a2": a2, "s2": s2, "m2": m2}
    body = "SG g = sgProduct(SG(a1, s1, vec3(m1)), SG(a2, s2, vec3(m2)));\n" \
           "result = vec4(g.axis, g.sharpness);"
    out = gl.run(None, inputs, output="vec4", body=body)
    amp = gl.run(None, inputs, body="result = sgProduct(SG(a1, s1, vec3(m1)), "
                                    "SG(a2, s2, vec3(m2))).amplitude.y;")
    axis, sharp, mu = sg.product(a1, s1, m1, a2, s2, m2)
    xp, r = product_exponent(a1, s1, a2, s2)
    # sharpness: the float32 r has relative error ~eps, plus the inputs' own |xi| = 1 +- eps,
    # which moves r by up to ~eps (eta1 + eta2) (see sgProductSharpness)
    check(out[:, 3], sharp, 8 * EPS * sharp + 2 * EPS * (s1 + s2), "sgProduct sharpness")
    check(amp, mu, EPS * (8 + 2 * xp) * mu + UNDER * m1 * m2, "sgProduct amplitude")
    # axis: ill-conditioned as r -> 0 (v / |v| with |v| ~ eps (eta1 + eta2))
    axis_tol = 8 * EPS * (s1 + s2) / np.maximum(r, 1e-30)
    check(out[:, :3], axis, np.minimum(axis_tol, 2.0)[:, None] + 8 * EPS, "sgProduct axis")
    assert np.all(out[:, 3] >= 0) and np.all(amp >= 0)


@SETTINGS
@given(lobe_pairs())
def test_inner_product(gl, lobes):
    a1, s1, m1, a2, s2, m2 = lobes
    inputs = {"a1": a1, "s1": s1, "m1": m1, "a2": a2, "s2": s2, "m2": m2}
    got = gl.run("sgInnerProduct(a1, s1, m1, a2, s2, m2)", inputs)
    ref = sg.inner_product(a1, s1, m1, a2, s2, m2)
    xp, _ = product_exponent(a1, s1, a2, s2)
    check(got, ref, EPS * (16 + 2 * xp) * ref + UNDER * m1 * m2, "sgInnerProduct")
    assert np.all(got >= 0)
    rgb = gl.run("sgInnerProduct(SG(a1, s1, vec3(m1)), SG(a2, s2, vec3(1.0)))", inputs, output="vec3")
    ref1 = sg.inner_product(a1, s1, m1, a2, s2, 1.0)
    check(rgb[:, 1], ref1, EPS * (16 + 2 * xp) * ref1 + UNDER * m1, "sgInnerProduct(SG, SG)")


def test_inner_product_antipodal_equal_sharpness(gl):
    # r = 0 exactly: eq. (8) is 0/0 there; the stable form gives 4 pi mu1 mu2 exp(-2 eta).
    s = f32(np.array([1e-4, 0.5, 1.0, 10.0, 44.0, 45.0, 100.0, 1e3, 1e4]))
    a = np.tile([[0.0, 0.0, 1.0]], (s.size, 1))
    got = gl.run("sgInnerProduct(a, s, 1.0, -a, s, 1.0)", {"a": a, "s": s})
    ref = 4 * np.pi * np.exp(-2 * s)
    check(got, ref, EPS * (16 + 4 * s) * ref + UNDER, "antipodal inner product")


@SETTINGS
@given(st.lists(st.floats(-4, 5), min_size=1, max_size=64))
def test_integral_and_normalized_amplitude(gl, logs):
    s = f32(10.0 ** np.array(logs))
    got = gl.run("vec2(sgIntegral(s, 1.0), sgNormalizedAmplitude(s))", {"s": s}, output="vec2")
    check(got[:, 0], sg.integral(s, 1.0), 8 * EPS * sg.integral(s, 1.0), "sgIntegral")
    na = sg.normalized_amplitude(s)
    check(got[:, 1], na, 8 * EPS * na, "sgNormalizedAmplitude")
    # the normalized SG integrates to 1 on the GPU too
    one = gl.run("sgIntegral(s, sgNormalizedAmplitude(s))", {"s": s})
    check(one, np.ones_like(s), 16 * EPS, "integral of the normalized SG")


@SETTINGS
@given(st.lists(st.floats(-4, 4), min_size=2, max_size=32), st.floats(0, 1e6))
def test_convolution_sg(gl, logs, mu):
    s = f32(10.0 ** np.array(logs))
    s1, s2 = s, s[::-1].copy()
    got = gl.run("sgConvolutionSG(s1, m, s2, 1.0)", {"s1": s1, "s2": s2, "m": f32(np.full(s.size, mu))},
                 output="vec2")
    sharp, amp = sg.convolution_sg(s1, f32(mu), s2, 1.0)
    check(got[:, 0], sharp, 8 * EPS * sharp, "sgConvolutionSG sharpness")
    check(got[:, 1], amp, 8 * EPS * amp + UNDER, "sgConvolutionSG amplitude")  # denormal mu


def test_cosine_lobe(gl):
    got = gl.run("vec3(sgCosineLobe(), sgCosineLobe(vec3(0.0, 0.0, 1.0)).amplitude.x)",
                 {"i": np.zeros(1, int)}, output="vec3")
    eta, mu = sg.cosine_lobe()
    np.testing.assert_array_equal(got[0], np.float32([eta, mu, mu]))


# ----------------------------------------------------------------------------------------------
IRRADIANCE = {"sgIrradianceInnerProduct": sg.irradiance_inner_product,
              "sgIrradianceHill": sg.irradiance_hill,
              "sgIrradianceTokuyoshi": sg.irradiance_tokuyoshi}


@pytest.mark.parametrize("name", sorted(IRRADIANCE))
@SETTINGS
@given(lobes=lobe_pairs(max_n=48))
def test_irradiance(gl, name, lobes):
    a1, s1, m1, a2, _, _ = lobes
    got = gl.run(f"{name}(axis, eta, mu, n)", {"axis": a1, "eta": s1, "mu": m1, "n": a2})
    ref = IRRADIANCE[name](a1, s1, m1, a2)
    energy = sg.integral(s1, m1)
    # the fits: 2e-6 of the SG's energy (see the module docstring; measured 6.4e-7);
    # the exact inner product: relative, as sgInnerProduct
    tol = 2e-6 * energy + UNDER * m1
    if name == "sgIrradianceInnerProduct":
        xp, _ = product_exponent(a1, s1, a2, np.full_like(s1, 2.133))
        tol = EPS * (16 + 2 * xp) * ref + UNDER * m1
    check(got, ref, tol, name)
    assert np.all(got >= 0)


@pytest.mark.parametrize("name", sorted(IRRADIANCE))
def test_irradiance_near_the_horizon(gl, name):
    # Where the irradiance changes fastest: n.xi within 3 / sqrt(eta) of 0.
    rng = np.random.default_rng(11)
    n = 20000
    s = f32(10.0 ** rng.uniform(-4, 4, n))
    normal = unit(rng.normal(size=(n, 3)))
    t = rng.normal(size=(n, 3))
    t -= np.sum(t * normal, axis=1)[:, None] * normal
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    c = np.clip(rng.uniform(-3, 3, n) / np.sqrt(s), -1, 1)
    axis = unit(c[:, None] * normal + np.sqrt(1 - c * c)[:, None] * t)
    got = gl.run(f"{name}(axis, eta, 1.0, n)", {"axis": axis, "eta": s, "n": normal})
    ref = IRRADIANCE[name](axis, s, 1.0, normal)
    check(got, ref, 2e-6 * sg.integral(s, 1.0), name + " near the horizon")


@SETTINGS
@given(st.lists(st.floats(-4, 4), min_size=1, max_size=48),
       st.lists(st.floats(-2.0, 2.0), min_size=48, max_size=48))
def test_halfspace_fraction(gl, logs, dist):
    s = f32(10.0 ** np.array(logs))
    d = f32(np.array(dist[:s.size]))
    got = gl.run("sgHalfspaceFraction(s, d)", {"s": s, "d": d})
    ref = sg.halfspace_fraction(s, d)
    check(got, ref, 1e-6, "sgHalfspaceFraction")  # measured 2.4e-7
    assert np.all((got >= 0) & (got <= 1))


@SETTINGS
@given(st.lists(st.floats(-4, 4), min_size=1, max_size=48),
       st.lists(st.floats(-1.0, 1.0), min_size=48, max_size=48))
def test_halfspace_fraction_from_sine(gl, logs, sines):
    # the SSDF taps' form (visibility.glsl): T from sin d, the sharpness part once (sgHalfspace);
    # the horizon tap passes n.w itself as sin(asin(n.w))
    s = f32(10.0 ** np.array(logs))
    x = f32(np.array(sines[:s.size]))
    got = gl.run("sgHalfspaceFractionSin(sgHalfspace(s), x)", {"s": s, "x": x})
    ref = sg.halfspace_fraction(s, np.arcsin(np.asarray(x, np.float64)))
    check(got, ref, 1e-6, "sgHalfspaceFractionSin")
    assert np.all((got >= 0) & (got <= 1))


def test_halfspace_fraction_at_zero_is_half(gl):
    s = f32(10.0 ** np.linspace(-4, 4, 33))
    got = gl.run("sgHalfspaceFraction(s, 0.0)", {"s": s})
    check(got, np.full(s.size, 0.5), 2 * EPS, "T(eta, 0)")


# ----------------------------------------------------------------------------------------------
def test_expm1_over_x(gl):
    x = -f32(np.concatenate([[0.0], 10.0 ** np.linspace(-12, 1.9, 4000), [0.4999, 0.5, 0.5001]]))
    got = gl.run("vec2(sgExpm1OverX(x), sgExpm1(x))", {"x": x}, output="vec2")
    ref = sg.expm1_over_x(x)
    check(got[:, 0], ref, 4 * EPS * ref, "sgExpm1OverX")
    ref1 = np.expm1(x)
    check(got[:, 1], ref1, 4 * EPS * np.abs(ref1), "sgExpm1")


def test_erf_erfc(gl):
    x = f32(np.concatenate([np.linspace(-9, 9, 20001), 10.0 ** np.linspace(-30, 0, 300)]))
    got = gl.run("vec2(sgErf(x), sgErfc(x))", {"x": x}, output="vec2")
    check(got[:, 0], erf(x), 3e-7, "sgErf absolute")
    small = np.abs(x) < 0.5
    # relative near 0, which sgHalfspaceFraction's erf(a)/erf(b) needs
    check(got[small, 0], erf(x[small]), 4 * EPS * np.abs(erf(x[small])), "sgErf relative")
    check(got[:, 1], erfc(x), 6e-7, "sgErfc absolute")
    ok = x <= 4
    check(got[ok, 1], erfc(x[ok]), (8e-7 + 2 * x[ok] ** 2 * EPS) * erfc(x[ok]),
          "sgErfc relative")


@SETTINGS
@given(lobe_pairs(log_lo=-4, log_hi=5))
def test_everything_finite_over_the_user_range(gl, lobes):
    # sharpness up to 1e5 and amplitudes up to 1e12: no NaN or Inf escapes any function.
    a1, s1, m1, a2, s2, m2 = lobes
    d = f32(np.linspace(-1.7, 1.7, s1.size))
    body = """
        SG a = SG(a1, s1, vec3(m1));
        SG b = SG(a2, s2, vec3(m2));
        SG p = sgProduct(a, b);
        SG c = sgConvolutionSG(a, b);
        result = vec4(p.axis.x + p.sharpness + p.amplitude.x + sgEvaluate(a2, a).x,
                      sgInnerProduct(a, b).x + c.sharpness + c.amplitude.x,
                      sgIrradianceTokuyoshi(a, a2).x + sgIrradianceHill(a, a2).x
                      + sgIrradianceInnerProduct(a, a2).x,
                      sgHalfspaceFraction(s1, d) + sgIntegral(a).x + sgNormalizedAmplitude(s1));
    """
    out = gl.run(None, {"a1": a1, "s1": s1, "m1": m1, "a2": a2, "s2": s2, "m2": m2, "d": d},
                 output="vec4", body=body)
    assert np.all(np.isfinite(out))
