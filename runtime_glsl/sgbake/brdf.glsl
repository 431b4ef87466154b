// sgbake/brdf.glsl — world-space BRDF lobes from a baked lobe LUT; twin of sgbake/brdf/lut.py.
//
// use:   #include "sgbake/brdf.glsl"
//        (a sampler2D uniform `lut` holding the LUT EXR, RGBA float; any filter, it uses texelFetch;
//        GL_LINEAR with SGBAKE_BRDF_LUT_SAMPLER)
//        SG lobes[SGBAKE_BRDF_MAX_LOBES];
//        sgBrdfLobes(lut, lobeCount, roughnessRange, n, v, roughness, f0, lobes);
//        // or one lobe: SG g = sgBrdfLobe(lut, lobeCount, roughnessRange, j, n, v, roughness, f0);
//        // then  radiance = sum_j sgInnerProduct(lobes[j], light) ... (Iwasaki 2013, eq. (18)-(20))
// options: SGBAKE_BRDF_MAX_LOBES (default 6), the size of the array sgBrdfLobes fills;
//          SGBAKE_BRDF_LUT_SAMPLER (set by SGBAKE_QUALITY_FAST, sgbake/quality.glsl; the define
//          SGBAKE_BRDF_LUT_TEXEL_FETCH keeps texelFetch in that tier): one bilinear sample per
//          lobe instead of four texelFetch, the LUT bound with GL_LINEAR (its weights are the
//          sampler's: 8 bits on llvmpipe and many GPUs, a 1/256 step of the texel spacing).
// Profiles: GLSL 330 core, 450 core, ES 300, Vulkan (texelFetch, texture lookups and textureSize
// only).
//
// The LUT (layout "lobes-side-by-side", docs/brdf.md): lobeCount tiles of nCos x nRough texels side
// by side, texel (j nCos + i, k) holds lobe j at node cos(theta_o) = i / (nCos - 1) and roughness
// r0 (r1 / r0)^(k / (nRough - 1)) (a log axis), as RGBA = (delta, log sharpness, E_A, E_B). All of it is
// prescaled by the baker: this file only applies definitions, it has no fitted constant.
//   axis      = cos(theta_o + delta) n - sin(theta_o + delta) t,  t = unit(v - (n.v) n)
//   sharpness = exp(log sharpness)
//   amplitude = (f0 E_A + E_B) * sgNormalizedAmplitude(sharpness)   (Schlick is linear in f0)
// f0 = vec3(1.0) is the F = 1 mode (Python: f0=None).
// Exact-cosine tables (sgbake:variant "exact-cosine", contract version 2; SgbakeBrdfInfo.w = 1,
// shade.glsl): the lobes times max(0, n.w), not the lobes alone, approximate rho_s max(0, n.w).
// sgBrdfCosineLobe turns such a lobe into what a caller integrates against the light: its
// cosine-weighted integral (Tokuyoshi's fit, sgIrradianceTokuyoshi) and the lobe to look the
// light up with, the product with the cosine SG (as sgShadeDiffuse does).
// Several tables in one texture: every function that takes `sampler2D lut` has a
// `sampler2DArray lut, int layer` twin (sgBrdfLutCoords(lut, layer, ...) keeps the layer in the
// coordinates for sgBrdfLutParamsAt; sgBrdfLobe / sgBrdfLobes(lut, layer, ...)): layer l holds
// one material's table, every layer the same size (a texture array's constraint; sgbake bake
// writes every material's table at the same size), each with its own lobeCount and roughness range.
//
// Interpolation is bilinear between texel centres, done here with texelFetch and float weights, not
// by the sampler: hardware filtering uses 8-bit weights on many GPUs (and in llvmpipe), a 1/256 step
// of the parameter spacing that would show as banding in sharp lobes.
// Parity with Lut.lobes (tests/brdf/test_glsl_parity.py, llvmpipe, float32 against float64): axis
// within 2e-5 absolute, sharpness and amplitude within 1e-4 relative (the tested bounds).

#ifndef SGBAKE_BRDF_GLSL
#define SGBAKE_BRDF_GLSL

#include "sgbake/quality.glsl"
#include "sgbake/sg.glsl"

#ifndef SGBAKE_BRDF_MAX_LOBES
#define SGBAKE_BRDF_MAX_LOBES 6
#endif

// Where one shading point reads the table: the two cos(theta_o) columns and two roughness rows
// around it (inside lobe 0's tile; lobe j adds j nCos) and the bilinear weights. Every lobe of a
// point shares it, so sgShade computes it once per point instead of once per lobe
// (docs/decisions/100-runtime-tiers.md).
struct SgBrdfLutCoords {
    ivec4 texels;   // x0, x1 (columns in lobe 0's tile), y0, y1 (rows)
    vec2 weights;   // fractions along cos(theta_o) and roughness
    int nCos;       // columns per lobe
    vec2 position;  // (x, y) in lobe 0's tile, texel units from the first centre
    int layer;      // the table's layer in a sampler2DArray (0 for a sampler2D)
};

// The coordinates in a table of size (J nCos, nRough) texels.
SgBrdfLutCoords sgBrdfLutCoordsOfSize(ivec2 size, int lobeCount, vec2 roughnessRange, float cosO,
                                      float roughness) {
    int nCos = size.x / max(lobeCount, 1);
    int nRough = size.y;
    float x = clamp(cosO, 0.0, 1.0) * float(nCos - 1);
    int i0 = clamp(int(floor(x)), 0, max(nCos - 2, 0));
    float y = 0.0;
    if (nRough > 1 && roughnessRange.y > roughnessRange.x) {
        // logarithmic roughness axis (sgbake:roughnessAxis = "log")
        float r = clamp(roughness, roughnessRange.x, roughnessRange.y);
        y = log(r / roughnessRange.x) / log(roughnessRange.y / roughnessRange.x) * float(nRough - 1);
    }
    int k0 = clamp(int(floor(y)), 0, max(nRough - 2, 0));
    SgBrdfLutCoords c;
    c.texels = ivec4(i0, min(i0 + 1, nCos - 1), k0, min(k0 + 1, nRough - 1));
    c.weights = vec2(x - float(i0), y - float(k0));
    c.nCos = nCos;
    c.position = vec2(x, y);
    c.layer = 0;
    return c;
}

SgBrdfLutCoords sgBrdfLutCoords(sampler2D lut, int lobeCount, vec2 roughnessRange, float cosO, float roughness) {
    return sgBrdfLutCoordsOfSize(textureSize(lut, 0), lobeCount, roughnessRange, cosO, roughness);
}

SgBrdfLutCoords sgBrdfLutCoords(sampler2DArray lut, int layer, int lobeCount, vec2 roughnessRange,
                                float cosO, float roughness) {
    SgBrdfLutCoords c = sgBrdfLutCoordsOfSize(textureSize(lut, 0).xy, lobeCount, roughnessRange,
                                              cosO, roughness);
    c.layer = layer;
    return c;
}

// The four stored parameters of lobe j at coordinates c: four texelFetch, bilinear (or one
// sample with SGBAKE_BRDF_LUT_SAMPLER).
vec4 sgBrdfLutParamsAt(sampler2D lut, SgBrdfLutCoords c, int j) {
#ifdef SGBAKE_BRDF_LUT_SAMPLER
    // One bilinear sample between the same four texel centres (x, y stay inside the tile's
    // centres, so nothing bleeds from the next lobe's tile); needs GL_LINEAR on the LUT.
    vec2 size = vec2(textureSize(lut, 0));
    return textureLod(lut, (c.position + vec2(float(j * c.nCos) + 0.5, 0.5)) / size, 0.0);
#else
    int base = j * c.nCos;
    vec4 p00 = texelFetch(lut, ivec2(base + c.texels.x, c.texels.z), 0);
    vec4 p01 = texelFetch(lut, ivec2(base + c.texels.y, c.texels.z), 0);
    vec4 p10 = texelFetch(lut, ivec2(base + c.texels.x, c.texels.w), 0);
    vec4 p11 = texelFetch(lut, ivec2(base + c.texels.y, c.texels.w), 0);
    return mix(mix(p00, p01, c.weights.x), mix(p10, p11, c.weights.x), c.weights.y);
#endif
}

// The same from layer c.layer of a table array.
vec4 sgBrdfLutParamsAt(sampler2DArray lut, SgBrdfLutCoords c, int j) {
#ifdef SGBAKE_BRDF_LUT_SAMPLER
    vec2 size = vec2(textureSize(lut, 0).xy);
    return textureLod(lut, vec3((c.position + vec2(float(j * c.nCos) + 0.5, 0.5)) / size, float(c.layer)), 0.0);
#else
    int base = j * c.nCos;
    vec4 p00 = texelFetch(lut, ivec3(base + c.texels.x, c.texels.z, c.layer), 0);
    vec4 p01 = texelFetch(lut, ivec3(base + c.texels.y, c.texels.z, c.layer), 0);
    vec4 p10 = texelFetch(lut, ivec3(base + c.texels.x, c.texels.w, c.layer), 0);
    vec4 p11 = texelFetch(lut, ivec3(base + c.texels.y, c.texels.w, c.layer), 0);
    return mix(mix(p00, p01, c.weights.x), mix(p10, p11, c.weights.x), c.weights.y);
#endif
}

// The four stored parameters of lobe j, bilinear in (cos theta_o, roughness) between texel centres,
// clamped at the table's edges (Lut.interpolate).
vec4 sgBrdfLutParams(sampler2D lut, int lobeCount, vec2 roughnessRange, int j, float cosO, float roughness) {
    return sgBrdfLutParamsAt(lut, sgBrdfLutCoords(lut, lobeCount, roughnessRange, cosO, roughness), j);
}

vec4 sgBrdfLutParams(sampler2DArray lut, int layer, int lobeCount, vec2 roughnessRange, int j, float cosO,
                     float roughness) {
    return sgBrdfLutParamsAt(lut, sgBrdfLutCoords(lut, layer, lobeCount, roughnessRange, cosO, roughness), j);
}

// The view's frame at a shading point, shared by its lobes: n, the unit tangent t toward v and
// (cos, sin) of theta_o. A view below the horizon is treated as grazing (n.v = 0), as on the
// Python side.
struct SgBrdfFrame {
    vec3 n;
    vec3 t;
    float cosO;
    float sinO;
};

SgBrdfFrame sgBrdfViewFrame(vec3 n, vec3 v) {
    SgBrdfFrame f;
    f.n = n;
    f.cosO = clamp(dot(n, v), 0.0, 1.0);
    f.sinO = sqrt(max(1.0 - f.cosO * f.cosO, 0.0));
    vec3 t = v - f.cosO * n;
    float len = length(t);
    // Below 1e-6 the projected view is float32 rounding noise: take a fixed tangent (delta is 0
    // at normal incidence, so the lobes do not depend on it).
    // (sgOrthonormalBasis of sphere.glsl, the same tangent as sgbake.sphere.orthonormal_basis(n)[0]).
    vec3 fallback, unused;
    sgOrthonormalBasis(n, fallback, unused);
    f.t = len > 1e-6 ? t / len : fallback;
    return f;
}

// The unit axis of a lobe whose stored offset from the view's mirror angle is delta = p.x:
// cos(theta_o + delta) n - sin(theta_o + delta) t.
vec3 sgBrdfLobeAxis(SgBrdfFrame f, float delta) {
    float cd = cos(delta);
    float sd = sin(delta);
    float c = f.cosO * cd - f.sinO * sd;  // cos(theta_o + delta)
    float s = f.sinO * cd + f.cosO * sd;  // sin(theta_o + delta)
    return normalize(c * f.n - s * f.t);
}

// Lobe j of the BRDF at normal n, view v (unit, towards the viewer), roughness in [0, 1] and
// Schlick f0; its sum over j approximates rho_s(wi, v) max(0, n.wi) (Lut.lobes).
// Lobe j from its stored parameters p (sgBrdfLutParams*) in the view's frame f.
SG sgBrdfLobeOf(SgBrdfFrame f, vec4 p, vec3 f0) {
    SG g;
    g.axis = sgBrdfLobeAxis(f, p.x);
    g.sharpness = exp(p.y);
    g.amplitude = (f0 * p.z + vec3(p.w)) * sgNormalizedAmplitude(g.sharpness);
    return g;
}

// An exact-cosine table's lobe g as the runtime integrates it: amplitude ∫ g max(0, n.w) dw
// (Tokuyoshi's fit, at most 0.0013 of ∫ g off, sg.glsl), axis and sharpness those of g times
// the cosine SG about n (where the light is looked up and visibility taken).
// Python twin: sgbake.brdf.lut.cosine_lobes.
SG sgBrdfCosineLobe(SG g, vec3 n) {
    SG c;
    c.amplitude = g.amplitude * sgIrradianceTokuyoshiFactor(g.axis, g.sharpness, n);
    vec3 pv = g.sharpness * g.axis + SGBAKE_COSINE_SHARPNESS * n;
    float pr = length(pv);
    c.axis = pr > 1e-6 ? pv / pr : n;
    c.sharpness = max(pr, 1e-4);
    return c;
}

SG sgBrdfLobe(sampler2D lut, int lobeCount, vec2 roughnessRange, int j, vec3 n, vec3 v,
              float roughness, vec3 f0) {
    SgBrdfFrame f = sgBrdfViewFrame(n, v);
    return sgBrdfLobeOf(f, sgBrdfLutParams(lut, lobeCount, roughnessRange, j, f.cosO, roughness), f0);
}

SG sgBrdfLobe(sampler2DArray lut, int layer, int lobeCount, vec2 roughnessRange, int j, vec3 n, vec3 v,
              float roughness, vec3 f0) {
    SgBrdfFrame f = sgBrdfViewFrame(n, v);
    return sgBrdfLobeOf(f, sgBrdfLutParams(lut, layer, lobeCount, roughnessRange, j, f.cosO, roughness), f0);
}

// All lobes (lobeCount <= SGBAKE_BRDF_MAX_LOBES); unused slots get amplitude 0.
void sgBrdfLobes(sampler2D lut, int lobeCount, vec2 roughnessRange, vec3 n, vec3 v, float roughness,
                 vec3 f0, out SG lobes[SGBAKE_BRDF_MAX_LOBES]) {
    for (int j = 0; j < SGBAKE_BRDF_MAX_LOBES; ++j) {
        if (j < lobeCount) {
            lobes[j] = sgBrdfLobe(lut, lobeCount, roughnessRange, j, n, v, roughness, f0);
        } else {
            lobes[j] = SG(n, 1.0, vec3(0.0));
        }
    }
}

void sgBrdfLobes(sampler2DArray lut, int layer, int lobeCount, vec2 roughnessRange, vec3 n, vec3 v,
                 float roughness, vec3 f0, out SG lobes[SGBAKE_BRDF_MAX_LOBES]) {
    for (int j = 0; j < SGBAKE_BRDF_MAX_LOBES; ++j) {
        if (j < lobeCount) {
            lobes[j] = sgBrdfLobe(lut, layer, lobeCount, roughnessRange, j, n, v, roughness, f0);
        } else {
            lobes[j] = SG(n, 1.0, vec3(0.0));
        }
    }
}

#endif  // SGBAKE_BRDF_GLSL
