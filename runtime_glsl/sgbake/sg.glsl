// sgbake/sg.glsl — Spherical Gaussian algebra, float32 twins of sgbake/sg.py.
//
// use:   #include "sgbake/sg.glsl"
//        SG g = SG(axis, sharpness, amplitude);      // G(w) = amplitude exp(sharpness (w.axis - 1))
//        vec3 v = sgEvaluate(w, g);  vec3 e = sgInnerProduct(a, b);  ...
// options: none. Profiles: GLSL 330 core, 450 core, ES 300 (no extensions, no storage buffers).
//
// An SG is G(w; xi, eta, mu) = mu exp(eta (w.xi - 1)) (Iwasaki 2013, eq. (1)). Every function has a
// Python twin of the same name in snake_case in sgbake/sg.py and uses the same stable forms:
//   * eta (w.xi - 1) = -0.5 eta |w - xi|^2 (no cancellation near the axis, no overflow; Tokuyoshi
//     2025, "A numerically stable implementation of the vMF distribution on S2");
//   * r - eta1 - eta2 = -eta1 eta2 |xi1 - xi2|^2 / (r + eta1 + eta2) (Tokuyoshi, VSGL);
//   * (1 - exp(-2 eta)) / eta = 2 sgExpm1OverX(-2 eta).
// Float32 (float64 on the Python side) changes only rounding; GLSL has no expm1/erf/erfc, so
// sgExpm1OverX, sgErf and sgErfc below replace them.
//
// Float32 error bounds, measured on Mesa llvmpipe against sgbake.sg in float64 on the same
// float32 inputs (tests/glsl/test_parity_sg.py; table in docs/glsl-numerics.md). eps = 2^-23.
// x = 0.5 eta |w - xi|^2 is the magnitude of an exponent; exp amplifies a relative error of its
// argument by |x|, so every bound with an exponent grows like eps * x:
//   sgExpm1OverX(x), x <= 0  relative <= 4 eps            (series below |x| = 0.5, see there)
//   sgErf absolute <= 3e-7 (relative <= 4 eps below |x| = 0.5); sgErfc absolute <= 6e-7,
//                            relative <= 8e-7 + 2 x^2 eps for x <= 4 (2.7e-6 at x = 4)
//   sgEvaluate               relative <= eps (8 + 2 x)
//   sgProduct                amplitude relative <= eps (8 + 2 x_p), x_p = |r - eta1 - eta2|;
//                            sharpness absolute <= 8 eps r + 2 eps (eta1 + eta2) (the second
//                            term is the inputs' own |xi| = 1 +- eps, see sgProductSharpness);
//                            axis absolute <= 8 eps (eta1 + eta2) / r (ill-conditioned as r -> 0)
//   sgIntegral, sgNormalizedAmplitude   relative <= 8 eps
//   sgInnerProduct           relative <= eps (16 + 2 x_p)
//   sgConvolutionSG          relative <= 8 eps
//   sgIrradianceInnerProduct relative <= eps (16 + 2 x_p)
//   sgIrradianceHill, sgIrradianceTokuyoshi  absolute <= 2e-6 of the SG's energy 4 pi mu
//                            expm1_over_x(-2 eta) (measured 6.4e-7): irradiance / energy is
//                            1-Lipschitz in the cosine n.xi, so its rounding (eps) costs at most
//                            eps; the rest is a few eps of rounding in the fits and in sgErfc
//   sgHalfspaceFraction      absolute <= 1e-6 (measured 2.4e-7): T has slope ~ sqrt(eta) in d
//                            only where |d| < 3 / sqrt(eta), so d's rounding (eps |d|) costs ~3 eps
// Other drivers: llvmpipe's exp and division are within about an ulp; the GLSL 4.50 spec
// (sec. 4.7.1) allows exp 3 + 2|x| ulp and division 2.5 ulp, so on a GPU the coefficients above may
// be a few times larger (the form, eps times the exponent's magnitude, stays).
#ifndef SGBAKE_SG_GLSL
#define SGBAKE_SG_GLSL

// SGBAKE_PI, SGBAKE_TWO_PI, SGBAKE_FOUR_PI and sgOrthonormalBasis live in sphere.glsl.
#include "sgbake/sphere.glsl"

// The L2-optimal single SG for the clamped cosine max(0, n.w): sharpness 2.133, amplitude 1.170
// (Wang et al. 2009, "All-frequency rendering of dynamic, spatially-varying reflectance", sec. 4;
// relative L2 error 17.7 %, tests/sg/test_irradiance.py). Twins: sgbake.sg.COSINE_SHARPNESS,
// sgbake.sg.COSINE_AMPLITUDE.
#define SGBAKE_COSINE_SHARPNESS 2.133
#define SGBAKE_COSINE_AMPLITUDE 1.170

// One SG with an RGB amplitude (linear, the units of the environment map's radiance).
struct SG {
    vec3 axis;        // unit lobe axis xi
    float sharpness;  // eta >= 0
    vec3 amplitude;   // mu
};

// ------------------------------------------------------------------------------------------------
// helpers GLSL lacks
// ------------------------------------------------------------------------------------------------

// (exp(x) - 1) / x, 1 at x = 0; twin of sgbake.sg.expm1_over_x, for x <= 0 (and x < 88).
// Below |x| = 0.5 the Taylor series 1 + x/2 + x^2/6 + ... to x^7/8! (truncation x^8/9! <= 1.1e-8,
// under eps/8 of the value >= 0.78); above it exp(x) - 1 loses at most a factor
// e^x/|e^x - 1| <= 1.55 of exp's own error: the crossover where both are a few eps.
float sgExpm1OverX(float x) {
    if (abs(x) < 0.5) {
        return 1.0 + x * (1.0 / 2.0 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (1.0 / 120.0
               + x * (1.0 / 720.0 + x * (1.0 / 5040.0 + x * (1.0 / 40320.0)))))));
    }
    return (exp(x) - 1.0) / x;
}

// exp(x) - 1 without the cancellation near 0 (x * sgExpm1OverX(x) there); x < 88.
float sgExpm1(float x) {
    if (abs(x) < 0.5) {
        return x * sgExpm1OverX(x);
    }
    return exp(x) - 1.0;
}

// log(1 + x) without the cancellation near 0, x > -1: Goldberg 1991 ("What every computer
// scientist should know about floating-point arithmetic", Theorem 4): with u = 1 + x rounded,
// log(u) x / (u - 1) is within a few eps of log1p(x), since (u - 1) is exact.
float sgLog1p(float x) {
    float u = 1.0 + x;
    return u == 1.0 ? x : log(u) * x / (u - 1.0);
}

// erfc(x), Press et al., "Numerical Recipes in C", 2nd ed. (1992), sec. 6.2, erfcc: a Chebyshev
// fit with fractional error below 1.2e-7 for every x. In float32 the exponent -x^2 - 1.27 + ...
// rounds with absolute error ~ x^2 eps and exp adds its own: measured relative error
// <= 8e-7 + 2 x^2 eps for x <= 4 (2.7e-6 at x = 4), absolute <= 6e-7 (4.5e-7 measured).
// The fit's exponent without -x^2: erfc(x) = t exp(-x^2 + q), t = 1 / (1 + x/2), x >= 0.
float sgErfcExponent(float t) {
    return -1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418
           + t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587
           + t * (-0.82215223 + t * 0.17087277))))))));
}

float sgErfc(float x) {
    float z = abs(x);
    float t = 1.0 / (1.0 + 0.5 * z);
    float r = t * exp(-z * z + sgErfcExponent(t));
    return x >= 0.0 ? r : 2.0 - r;
}

// erfcx(x) = exp(x^2) erfc(x), the same fit without its exp(-x^2) for x >= 0 (no underflow at
// any x), and 2 exp(x^2) - erfcx(-x) below 0 (overflows past x = -9.4 in float32: callers clamp).
float sgErfcx(float x) {
    float z = abs(x);
    float t = 1.0 / (1.0 + 0.5 * z);
    float r = t * exp(sgErfcExponent(t));
    return x >= 0.0 ? r : 2.0 * exp(z * z) - r;
}

// erf(x): below |x| = 0.5 its Maclaurin series to x^13 (truncation <= 2e-9 relative), keeping
// the relative precision sgHalfspaceFraction needs for erf(a)/erf(b) at small arguments; above,
// 1 - sgErfc(x) (absolute error <= 1.2e-7 * erfc(0.5) + rounding, below 3e-7).
float sgErf(float x) {
    float z = abs(x);
    if (z < 0.5) {
        float z2 = x * x;
        // 2/sqrt(pi) sum (-1)^n x^(2n+1) / (n! (2n+1))
        return 1.12837916709551 * x * (1.0 + z2 * (-1.0 / 3.0 + z2 * (1.0 / 10.0 + z2 * (-1.0 / 42.0
               + z2 * (1.0 / 216.0 + z2 * (-1.0 / 1320.0 + z2 * (1.0 / 9360.0)))))));
    }
    float r = 1.0 - sgErfc(z);
    return x >= 0.0 ? r : -r;
}

// |a - b|^2 of unit vectors: 2 (1 - a.b) without the cancellation.
float sgChord2(vec3 a, vec3 b) {
    vec3 d = a - b;
    return dot(d, d);
}

// ------------------------------------------------------------------------------------------------
// exact identities
// ------------------------------------------------------------------------------------------------

// Value of an SG in direction w (Iwasaki 2013, eq. (1)), as exp(-0.5 eta |w - xi|^2).
float sgEvaluate(vec3 w, vec3 axis, float sharpness, float amplitude) {
    return amplitude * exp(-0.5 * sharpness * sgChord2(w, axis));
}
vec3 sgEvaluate(vec3 w, vec3 axis, float sharpness, vec3 amplitude) {
    return amplitude * exp(-0.5 * sharpness * sgChord2(w, axis));
}
vec3 sgEvaluate(vec3 w, SG g) {
    return sgEvaluate(w, g.axis, g.sharpness, g.amplitude);
}

// |eta1 xi1 + eta2 xi2| without cancellation (float32 matters here): expanding the square,
// r^2 = (eta1 + eta2)^2 - eta1 eta2 |xi1 - xi2|^2 = (eta1 - eta2)^2 + eta1 eta2 |xi1 + xi2|^2;
// the second form for nearly antipodal axes, where the first (and the direct norm) cancels.
// Both assume |xi| = 1: float32 axes are unit only to +-eps, which moves r^2 by up to
// |eta1 - eta2| max(eta1, eta2) 2 eps, i.e. r by up to ~eps (eta1 + eta2); sgbake.sg's direct
// norm in float64 is exact for the non-unit vector, hence that term in the stated bound.
float sgProductSharpness(vec3 axis1, float sharpness1, vec3 axis2, float sharpness2) {
    float cross12 = sharpness1 * sharpness2;
    if (dot(axis1, axis2) >= 0.0) {
        float s = sharpness1 + sharpness2;
        return sqrt(max(s * s - cross12 * sgChord2(axis1, axis2), 0.0));
    }
    float d = sharpness1 - sharpness2;
    vec3 h = axis1 + axis2;
    return sqrt(max(d * d + cross12 * dot(h, h), 0.0));
}

// r - eta1 - eta2 = -eta1 eta2 |xi1 - xi2|^2 / (r + eta1 + eta2) <= 0 (Tokuyoshi, VSGL).
float sgProductExponent(vec3 axis1, float sharpness1, vec3 axis2, float sharpness2, float r) {
    // max(): both sharpnesses 0 give 0/0; the exponent is then 0.
    return -sharpness1 * sharpness2 * sgChord2(axis1, axis2)
           / max(r + sharpness1 + sharpness2, 1e-30);
}

// Product of two SGs, itself an SG (Iwasaki 2013, eq. (2)-(5); the amplitude's exponent is
// r - eta1 - eta2, as expanding the two exponents gives, not the printed form):
// xi = (eta1 xi1 + eta2 xi2) / r, eta = r, mu = mu1 mu2 exp(r - eta1 - eta2). Antipodal lobes
// of equal sharpness give r = 0: a constant, returned as sharpness 0 with axis1 as its axis.
SG sgProduct(vec3 axis1, float sharpness1, vec3 amplitude1,
             vec3 axis2, float sharpness2, vec3 amplitude2) {
    float r = sgProductSharpness(axis1, sharpness1, axis2, sharpness2);
    vec3 v = sharpness1 * axis1 + sharpness2 * axis2;
    float lv = length(v);
    SG g;
    g.axis = lv > 0.0 ? v / lv : axis1;
    g.sharpness = r;
    g.amplitude = amplitude1 * amplitude2
                  * exp(sgProductExponent(axis1, sharpness1, axis2, sharpness2, r));
    return g;
}
SG sgProduct(SG a, SG b) {
    return sgProduct(a.axis, a.sharpness, a.amplitude, b.axis, b.sharpness, b.amplitude);
}

// Integral over the sphere (Iwasaki 2013, eq. (7), times the amplitude mu, which the printed
// equation leaves out): 4 pi mu expm1_over_x(-2 eta) = 2 pi mu (1 - e^{-2 eta}) / eta, exact
// for every eta >= 0 (the common 2 pi mu / eta is not, below 0.5).
float sgIntegral(float sharpness, float amplitude) {
    return SGBAKE_FOUR_PI * sgExpm1OverX(-2.0 * sharpness) * amplitude;
}
vec3 sgIntegral(float sharpness, vec3 amplitude) {
    return SGBAKE_FOUR_PI * sgExpm1OverX(-2.0 * sharpness) * amplitude;
}
vec3 sgIntegral(SG g) {
    return sgIntegral(g.sharpness, g.amplitude);
}

// Integral of the product of two SGs (Iwasaki 2013, eq. (8)-(9)) in the form
// 4 pi mu1 mu2 exp(r - eta1 - eta2) expm1_over_x(-2 r): finite for antipodal lobes of equal
// sharpness (r = 0, where eq. (8) is 0/0) and for eta1 + eta2 > 88 (where eq. (8)'s exp(eta1 +
// eta2) overflows float32).
float sgInnerProductFactor(vec3 axis1, float sharpness1, vec3 axis2, float sharpness2) {
    float r = sgProductSharpness(axis1, sharpness1, axis2, sharpness2);
    return SGBAKE_FOUR_PI * exp(sgProductExponent(axis1, sharpness1, axis2, sharpness2, r))
           * sgExpm1OverX(-2.0 * r);
}
float sgInnerProduct(vec3 axis1, float sharpness1, float amplitude1,
                     vec3 axis2, float sharpness2, float amplitude2) {
    return sgInnerProductFactor(axis1, sharpness1, axis2, sharpness2) * amplitude1 * amplitude2;
}
vec3 sgInnerProduct(vec3 axis1, float sharpness1, vec3 amplitude1,
                    vec3 axis2, float sharpness2, vec3 amplitude2) {
    return sgInnerProductFactor(axis1, sharpness1, axis2, sharpness2) * amplitude1 * amplitude2;
}
vec3 sgInnerProduct(SG a, SG b) {
    return sgInnerProduct(a.axis, a.sharpness, a.amplitude, b.axis, b.sharpness, b.amplitude);
}

// The SG-closed convolution (Iwasaki 2013, eq. (12); Iwasaki et al. 2012): the inner product as
// an SG in xi1 about xi2, sharpness eta1 eta2 / (eta1 + eta2), amplitude 2 pi mu1 mu2 /
// (eta1 + eta2). Returns vec2(sharpness, amplitude). An approximation: 18 % of the peak at
// (1, 1), 1.2 % at (10, 10), 0.12 % at (100, 100) (sgbake.sg.convolution_sg, docs/numerics.md).
vec2 sgConvolutionSG(float sharpness1, float amplitude1, float sharpness2, float amplitude2) {
    float total = max(sharpness1 + sharpness2, 1e-30);
    return vec2(sharpness1 * sharpness2 / total,
                SGBAKE_TWO_PI / total * amplitude1 * amplitude2);
}
// The same, as an SG with b's axis: sgEvaluate(a.axis, sgConvolutionSG(a, b)) ~ sgInnerProduct.
SG sgConvolutionSG(SG a, SG b) {
    float total = max(a.sharpness + b.sharpness, 1e-30);
    return SG(b.axis, a.sharpness * b.sharpness / total,
              SGBAKE_TWO_PI / total * a.amplitude * b.amplitude);
}

// ------------------------------------------------------------------------------------------------
// clamped cosine and irradiance
// ------------------------------------------------------------------------------------------------

// The single-SG clamped cosine (SGBAKE_COSINE_SHARPNESS, _AMPLITUDE above). Returns
// vec2(sharpness, amplitude); the second form is the SG about the normal.
vec2 sgCosineLobe() {
    return vec2(SGBAKE_COSINE_SHARPNESS, SGBAKE_COSINE_AMPLITUDE);
}
SG sgCosineLobe(vec3 normal) {
    return SG(normal, SGBAKE_COSINE_SHARPNESS, vec3(SGBAKE_COSINE_AMPLITUDE));
}

// Irradiance as the inner product with the cosine SG (Iwasaki 2013, eq. (16)). Up to 0.17 of
// the SG's energy wrong; leaks light from below the horizon (sgbake.sg.irradiance_inner_product).
float sgIrradianceInnerProduct(vec3 axis, float sharpness, float amplitude, vec3 normal) {
    return sgInnerProduct(axis, sharpness, amplitude, normal, SGBAKE_COSINE_SHARPNESS,
                          SGBAKE_COSINE_AMPLITUDE);
}
vec3 sgIrradianceInnerProduct(vec3 axis, float sharpness, vec3 amplitude, vec3 normal) {
    return sgInnerProductFactor(axis, sharpness, normal, SGBAKE_COSINE_SHARPNESS)
           * SGBAKE_COSINE_AMPLITUDE * amplitude;
}
vec3 sgIrradianceInnerProduct(SG g, vec3 normal) {
    return sgIrradianceInnerProduct(g.axis, g.sharpness, g.amplitude, normal);
}

// Hill's fitted SG irradiance (BakingLab; MJP 2016, "SG Series part 3"), times BakingLab's
// approximate integral 2 pi mu / eta the fit was made for. Largest error 0.020 of the SG's
// energy for eta >= 1; it turns negative below eta ~ 0.7 and is clamped at 0 (do not use it
// there). 1 - scale is written 1/eta - 2 e^{-2 eta} (the same value): in float32 the literal
// 1 - (1 + 2 e^{-2 eta} - 1/eta) loses eps * eta of it, 1e-3 at eta = 1e4.
float sgIrradianceHillFactor(vec3 axis, float sharpness, vec3 normal) {
    float s = max(sharpness, 1e-12);
    float muDotN = dot(axis, normal);
    float e1 = exp(-s);
    float e2 = exp(-2.0 * s);
    float oneMinusScale = 1.0 / s - 2.0 * e2;
    float scale = 1.0 - oneMinusScale;
    float bias = (e1 - e2) / s - e2;
    float x = sqrt(max(oneMinusScale, 0.0));
    const float c0 = 0.36;
    const float c1 = 1.0 / (4.0 * 0.36);
    float x0 = c0 * muDotN;
    float x1 = c1 * x;
    float n = x0 + x1;
    float y = abs(x0) <= x1 ? n * n / (x > 0.0 ? x : 1.0) : clamp(muDotN, 0.0, 1.0);
    return max(scale * y + bias, 0.0) * (SGBAKE_TWO_PI / s);
}
float sgIrradianceHill(vec3 axis, float sharpness, float amplitude, vec3 normal) {
    return sgIrradianceHillFactor(axis, sharpness, normal) * amplitude;
}
vec3 sgIrradianceHill(vec3 axis, float sharpness, vec3 amplitude, vec3 normal) {
    return sgIrradianceHillFactor(axis, sharpness, normal) * amplitude;
}
vec3 sgIrradianceHill(SG g, vec3 normal) {
    return sgIrradianceHill(g.axis, g.sharpness, g.amplitude, normal);
}

// Cosine-weighted hemispherical integrals of exp(s (cos - 1)) about the pole, / 2 pi
// (twin of sgbake.sg._upper_lower_hemisphere): vec2(upper, lower) with
// upper = (1 - expm1_over_x(-s)) / s, lower = e^{-s} (expm1_over_x(-s) - e^{-s}) / s.
// Both cancel for small s: below 0.5 they are summed as the Taylor series
// upper = sum (-s)^{n-1} / (n+1)!, lower = e^{-s} sum n (-s)^{n-1} / (n+1)!, n = 1..10
// (truncation 0.5^10 / 12! < 3e-12).
vec2 sgUpperLowerHemisphere(float s) {
    if (s <= 0.5) {
        // the two series in Horner form, x = -s (constant coefficients 1/(n+1)! and n/(n+1)!:
        // no loop, no division; the same sums to rounding)
        float x = -s;
        float upper = 5.000000000e-01 + x * (1.666666667e-01 + x * (4.166666667e-02 + x * (8.333333333e-03
            + x * (1.388888889e-03 + x * (1.984126984e-04 + x * (2.480158730e-05 + x * (2.755731922e-06
            + x * (2.755731922e-07 + x * (2.505210839e-08)))))))));
        float lower = 5.000000000e-01 + x * (3.333333333e-01 + x * (1.250000000e-01 + x * (3.333333333e-02
            + x * (6.944444444e-03 + x * (1.190476190e-03 + x * (1.736111111e-04 + x * (2.204585538e-05
            + x * (2.480158730e-06 + x * (2.505210839e-07)))))))));
        return vec2(upper, lower * exp(-s));
    }
    float e = exp(-s);
    float em = sgExpm1OverX(-s);
    return vec2((1.0 - em) / s, e * (em - e) / s);
}

// SG times clamped cosine, Tokuyoshi et al. 2024 ("Hierarchical light sampling with accurate
// spherical Gaussian lighting", erf-based fit): with c = n.xi,
// t = eta sqrt(0.5 ((eta + 2.73608316) eta + 17.0212978)
//              / (((eta + 4.01008267) eta + 15.2191563) eta + 76.0878963)),
// lerp = 0.5 (c erfc(-t c) + erfc(t)) - 0.5/sqrt(pi) e^{-t^2 c^2} expm1(t^2 (c^2 - 1)) / t,
// result 2 pi mu mix(lower, upper, lerp). Largest error 0.0013 of the SG's energy (eta 1e-6..1e6;
// sgbake.sg.irradiance_tokuyoshi). Valid for eta < 6e12 (t^2 stays finite in float32).
float sgIrradianceTokuyoshiFactor(vec3 axis, float sharpness, vec3 normal) {
    float s = sharpness;
    float c = clamp(dot(axis, normal), -1.0, 1.0);
    vec2 ul = sgUpperLowerHemisphere(s);
    float t = s * sqrt(0.5 * ((s + 2.73608316) * s + 17.0212978)
                       / (((s + 4.01008267) * s + 15.2191563) * s + 76.0878963));
    // (c^2 - 1) as -(1 - c)(1 + c): no cancellation at c ~ +-1.
    float tail = 0.0;
    if (t > 1e-30) {
        // t -> 0: tail -> t (c^2 - 1) -> 0, the exact limit lerp = 0.5 (c + 1).
        tail = exp(-t * t * c * c) * sgExpm1(-t * t * (1.0 - c) * (1.0 + c)) / t;
    }
    float lerpV = 0.5 * (c * sgErfc(-t * c) + sgErfc(t)) - (0.5 / sqrt(SGBAKE_PI)) * tail;
    lerpV = clamp(lerpV, 0.0, 1.0);
    return SGBAKE_TWO_PI * (ul.y + (ul.x - ul.y) * lerpV);
}
float sgIrradianceTokuyoshi(vec3 axis, float sharpness, float amplitude, vec3 normal) {
    return sgIrradianceTokuyoshiFactor(axis, sharpness, normal) * amplitude;
}
vec3 sgIrradianceTokuyoshi(vec3 axis, float sharpness, vec3 amplitude, vec3 normal) {
    return sgIrradianceTokuyoshiFactor(axis, sharpness, normal) * amplitude;
}
vec3 sgIrradianceTokuyoshi(SG g, vec3 normal) {
    return sgIrradianceTokuyoshi(g.axis, g.sharpness, g.amplitude, normal);
}

// ------------------------------------------------------------------------------------------------
// visibility: the SSDF lookup
// ------------------------------------------------------------------------------------------------

// Visible fraction T(eta, d) of a normalized SG cut by a great circle at signed angular distance
// d (radians, > 0 when the axis is visible; clamped to [-pi/2, pi/2]). Tokuyoshi 2022 (erf form
// of the normalized hemispherical SG integral):
// steepness = eta sqrt((0.5 eta + 0.65173288269) / ((eta + 1.34182800331) eta + 7.22166877990)),
// lerp = clamp(0.5 + 0.5 erf(steepness sin d) / erf(steepness), 0, 1),
// T = mix(e^{-eta}, 1, lerp) / (1 + e^{-eta}). Largest error against quadrature 0.0046 (near
// eta = 6, d = 45 degrees), below 0.001 for eta > 200 (sgbake.sg.halfspace_fraction).
// What T(eta, .) needs of eta alone, so that a loop of distances under one sharpness (an SSDF
// lobe's taps, visibility.glsl) evaluates it once: the steepness, 1 / erf(steepness), e^{-eta}
// and expm1(-eta).
struct SgHalfspace {
    float steep;
    float invDenom;   // 1 / erf(steep); 0 where the ratio tends to sin d (steep -> 0)
    float e;
    float em;
};

SgHalfspace sgHalfspace(float sharpness) {
    float s = sharpness;
    SgHalfspace h;
    h.steep = s * sqrt((0.5 * s + 0.65173288269) / ((s + 1.34182800331) * s + 7.22166877990));
    float denom = sgErf(h.steep);
    h.invDenom = (h.steep > 1e-8 && denom > 0.0) ? 1.0 / denom : 0.0;
    h.e = exp(-s);
    h.em = sgExpm1(-s);
    return h;
}

// T from sin d (d in [-pi/2, pi/2]): a caller that has sin d (the horizon's is n.w) skips the
// angle.
float sgHalfspaceFractionSin(SgHalfspace h, float sinD) {
    // erf(steep) -> 2 steep / sqrt(pi) as steep -> 0: the ratio tends to sin d.
    float ratio = h.invDenom > 0.0 ? sgErf(h.steep * sinD) * h.invDenom : sinD;
    float lerpV = clamp(0.5 + 0.5 * ratio, 0.0, 1.0);
    // 1 - e^{-eta} as -expm1(-eta): exact also for small eta.
    return (h.e - h.em * lerpV) / (1.0 + h.e);
}

float sgHalfspaceFraction(float sharpness, float signedDistance) {
    float d = clamp(signedDistance, -0.5 * SGBAKE_PI, 0.5 * SGBAKE_PI);
    return sgHalfspaceFractionSin(sgHalfspace(sharpness), sin(d));
}

// Amplitude that makes an SG integrate to 1: 1 / (4 pi expm1_over_x(-2 eta))
// = eta / (2 pi (1 - e^{-2 eta})), the von Mises-Fisher density; 1 / (4 pi) at eta = 0.
float sgNormalizedAmplitude(float sharpness) {
    return 1.0 / (SGBAKE_FOUR_PI * sgExpm1OverX(-2.0 * sharpness));
}

#endif // SGBAKE_SG_GLSL
