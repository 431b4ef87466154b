// sgbake/lighting.glsl — environment lighting from `sgbake light`: the SG lobes and the
// prefiltered radiance chain. Python twins: sgbake/lighting/runtime.py (sg_light_radiance,
// sg_light_irradiance) and sgbake.lighting.PrefilteredEnvironment.sample (sg_prefiltered).
//
// use:   #include "sgbake/lighting.glsl"
//        vec3 p = sgPrefiltered(xi, eta);     // P(xi, eta): SG-weighted mean radiance about xi
//        vec3 q = sgPrefilteredSqrtBlend(xi, eta);  // the same levels, blended linearly in sqrt(eta)
//        vec3 r = sgPrefilteredQuadratic(xi, eta);  // three levels, log P quadratic in log eta
//        vec3 f = sgPrefilteredTrilinear(xi, eta);  // sgPrefiltered's blend in one trilinear fetch
//        vec3 l = sgLightRadiance(w);         // the K-lobe mixture in direction w
//        vec3 e = sgLightIrradiance(n);       // its irradiance (Tokuyoshi et al. 2024 per lobe)
//
// options (#define before the include):
//   SGBAKE_LIGHTING_MAX_LOBES   size of the lobe arrays of the block (default 64): the most lobes
//                               a light may have. A shader cannot refuse a larger count, it reads
//                               min(K, MAX_LOBES) lobes; the host must check K before it packs the
//                               block (sgbake's loaders raise a UsageError naming K and the macro:
//                               sgbake.render.gl, sgbake.glsl.layout.check_lobe_count)
//   SGBAKE_LIGHTING_MAX_LEVELS  prefiltered levels at most, a multiple of 4 (default 16)
//   SGBAKE_LIGHTING_LOG_SPACED_LEVELS  (set by SGBAKE_QUALITY_FAST, sgbake/quality.glsl; the define
//                               SGBAKE_LIGHTING_LEVELS_SEARCHED keeps the search in that tier) the
//                               levels' sharpness has a constant ratio: the level of eta in closed
//                               form instead of a search (wrong levels for a chain that is not)
//
// Bindings (std140; the same block as sgbake/shade.glsl declares, so one buffer serves both;
// names, sets and bindings are sgbake/bindings.glsl's macros: SGBAKE_NAME_LIGHTING,
// SGBAKE_SET_LIGHTING, SGBAKE_BINDING_LIGHTING (default 0) and SGBAKE_*_PREFILTERED_MAP (1)):
//   uniform block SgbakeLighting:
//     vec4  sgLobeAxisSharpness[MAX_LOBES]   xyz: unit axis (world), w: sharpness eta_k
//     vec4  sgLobeAmplitude[MAX_LOBES]       rgb: mu_k (linear radiance), a: unused
//     vec4  sgLevelSharpness[MAX_LEVELS/4]   eta_m of level m, packed 4 per vec4, in level
//                                            (mip) order: level 0 is the sharpest
//     ivec4 sgLightingCounts                 x: K lobes, y: M levels
//     vec4  sgLightScale                     rgb: the DomeLight's usdLux scale, intensity
//                                            2^exposure color. sgShade (shade.glsl) multiplies
//                                            its radiance by it; the functions of this file
//                                            return texture units, unscaled (multiply yourself
//                                            when you call them directly)
//     byte offsets: lobes at 0 and 16 MAX_LOBES, levels at 32 MAX_LOBES, counts at
//     32 MAX_LOBES + 4 MAX_LEVELS, scale 16 bytes later; 32 MAX_LOBES + 4 MAX_LEVELS + 32 in all.
//   samplerCube sgPrefilteredMap: mip m is level m of the `cube-mip-strip` EXR (face size
//     S_0 >> m); filter GL_LINEAR_MIPMAP_LINEAR (or _NEAREST), GL_TEXTURE_CUBE_MAP_SEAMLESS on.
//     Faces in layer order +X -X +Y -Y +Z -Z (GL_TEXTURE_CUBE_MAP_POSITIVE_X + f; Vulkan array
//     layer f of a cube view), left to right in the EXR strip, each face's EXR row 0 uploaded as
//     its first row (t = 0). Texel (row t, column s) of a face of size S, with
//     u = 2 (s + 0.5) / S - 1 and v = 2 (t + 0.5) / S - 1, holds the direction (normalized)
//       +X (1, -v, -u)   -X (-1, -v, u)   +Y (u, 1, v)   -Y (u, -1, -v)   +Z (u, -v, 1)   -Z (-u, -v, -1)
//     in sgbake's world frame (right-handed, +Y up): the OpenGL cube-map convention (GL 4.6 table
//     8.19), which Vulkan shares, so the strip uploads unchanged in either API; an engine whose
//     world frame differs rotates the lookup direction, not the faces (sgbake.sphere.cube_to_direction).
// Profiles: GLSL 330 core, 450 core, ES 300, Vulkan (a uniform block and texture fetches only).
//
// Interpolation: bilinear inside a level with seamless cube filtering, linear in log(eta)
// between the two levels that bracket eta (the asset contract's rule for P between levels,
// docs/asset-contract.md), the end level outside the chain's range. Both level fetches use integer LODs, so the blend is exact and not limited by
// the driver's LOD precision.

#ifndef SGBAKE_LIGHTING_GLSL
#define SGBAKE_LIGHTING_GLSL

#include "sgbake/bindings.glsl"
#include "sgbake/quality.glsl"
#include "sgbake/sg.glsl"

#ifndef SGBAKE_LIGHTING_MAX_LOBES
#define SGBAKE_LIGHTING_MAX_LOBES 64
#endif
#ifndef SGBAKE_LIGHTING_MAX_LEVELS
#define SGBAKE_LIGHTING_MAX_LEVELS 16
#endif

SGBAKE_LAYOUT_BLOCK(SGBAKE_SET_LIGHTING, SGBAKE_BINDING_LIGHTING) uniform SGBAKE_NAME_LIGHTING {
    vec4 sgLobeAxisSharpness[SGBAKE_LIGHTING_MAX_LOBES];
    vec4 sgLobeAmplitude[SGBAKE_LIGHTING_MAX_LOBES];
    vec4 sgLevelSharpness[SGBAKE_LIGHTING_MAX_LEVELS / 4];
    ivec4 sgLightingCounts;
    vec4 sgLightScale;
};

SGBAKE_LAYOUT_SAMPLER(SGBAKE_SET_PREFILTERED_MAP, SGBAKE_BINDING_PREFILTERED_MAP)
uniform samplerCube SGBAKE_NAME_PREFILTERED_MAP;

float sgLightingLevelSharpness(int m) {
    vec4 v = sgLevelSharpness[m / 4];
    int c = m - 4 * (m / 4);
    return c == 0 ? v.x : (c == 1 ? v.y : (c == 2 ? v.z : v.w));
}

// Fractional level of eta: 0 at level 0 (sharpest), linear in log(eta) between levels. The search
// compares sharpnesses directly and takes two logs for the bracket found (log is monotonic), not
// two per level passed: on llvmpipe the loop runs as long as its slowest lane, and this is called
// once per BRDF lobe.
float sgPrefilteredLevel(float eta) {
    int levels = sgLightingCounts.y;
    if (levels < 2) return 0.0;
#ifdef SGBAKE_LIGHTING_LOG_SPACED_LEVELS
    // Levels log-spaced (a constant ratio, as every chain sgbake writes: sgbake.lighting.prefilter's
    // default_level_sharpness, level_sharpness_from_range, the bake's ladder of powers of 4): the
    // level in closed form, no search (the FAST tier; 1.86x -> 1.50x split-sum's frame, record 100).
    float first = sgLightingLevelSharpness(0);
    float span = log(first / sgLightingLevelSharpness(levels - 1));
    return clamp(float(levels - 1) * log(first / max(eta, 1e-30)) / max(span, 1e-6), 0.0, float(levels - 1));
#else
    float e = max(eta, 1e-30);
    float a = sgLightingLevelSharpness(0);
    if (e >= a) return 0.0;
    if (e <= sgLightingLevelSharpness(levels - 1)) return float(levels - 1);
    float x = float(levels - 1);
    for (int m = 0; m < SGBAKE_LIGHTING_MAX_LEVELS - 1; ++m) {
        if (m + 1 >= levels) break;
        float b = sgLightingLevelSharpness(m + 1);
        if (e >= b) {
            x = float(m) + log(a / e) / max(log(a / b), 1e-6);
            break;
        }
        a = b;
    }
    return x;
#endif
}

// P(xi, eta) = ∫ L G(.; xi, eta, 1) / ∫ G(.; xi, eta, 1) (Iwasaki 2013, eq. (21) over eq. (7)).
vec3 sgPrefiltered(vec3 xi, float eta) {
    float x = sgPrefilteredLevel(eta);
    float m0 = floor(x);
    float t = x - m0;
    float last = float(max(sgLightingCounts.y - 1, 0));
    vec3 p0 = textureLod(SGBAKE_NAME_PREFILTERED_MAP, xi, m0).rgb;
    vec3 p1 = textureLod(SGBAKE_NAME_PREFILTERED_MAP, xi, min(m0 + 1.0, last)).rgb;
    return mix(p0, p1, t);
}

// P(xi, eta) from the same two bracketing levels as sgPrefiltered, blended linearly in sqrt(eta)
// (the inverse lobe width) instead of log(eta). Why: the chain's levels are a factor 4 apart in
// sharpness (a mip chain halves the face size per level); across that gap P grows like eta for a
// light smaller than the lobe and stays flat for a light broader than it, so neither blend in
// log(eta) (exact for the flat case, 25 % high at the log-midpoint for the small one) nor in eta
// fits both; sqrt(eta) lies between. Measured on three environment maps (specular image error
// against texel quadrature, docs/decisions/030-runtime-variants.md): GGX 0.2 6.4/3.6/6.0 % ->
// 5.8/2.4/3.3 % against the log-eta rule, GGX 0.5 within 0.4 points of it.
// Python twin: sgbake.render.shade.prefiltered(blend="sqrt").
vec3 sgPrefilteredSqrtBlend(vec3 xi, float eta) {
    float m0 = floor(sgPrefilteredLevel(eta));
    float last = float(max(sgLightingCounts.y - 1, 0));
    float m1 = min(m0 + 1.0, last);
    float t = 0.0;
    if (m1 > m0) {
        float a = sqrt(sgLightingLevelSharpness(int(m0)));
        float b = sqrt(sgLightingLevelSharpness(int(m1)));
        // levels decrease in sharpness, so a > b; outside the chain t clamps to an end level
        t = clamp((a - sqrt(max(eta, 0.0))) / max(a - b, 1e-20), 0.0, 1.0);
    }
    vec3 p0 = textureLod(SGBAKE_NAME_PREFILTERED_MAP, xi, m0).rgb;
    vec3 p1 = textureLod(SGBAKE_NAME_PREFILTERED_MAP, xi, m1).rgb;
    return mix(p0, p1, t);
}

// P(xi, eta) as sgPrefiltered (linear in log(eta) between the bracketing levels) in one
// trilinear fetch at the fractional level: the sampler blends the two mips
// (GL_LINEAR_MIPMAP_LINEAR), so one fetch call instead of two, at the driver's precision for the
// mip weight (8 bits on some hardware: a 1/256 step between levels a factor 4 apart in eta).
// SGBAKE_QUALITY_FAST's blend (docs/decisions/100-runtime-tiers.md). Python twin:
// sgbake.render.shade.prefiltered(blend="log").
vec3 sgPrefilteredTrilinear(vec3 xi, float eta) {
    return textureLod(SGBAKE_NAME_PREFILTERED_MAP, xi, sgPrefilteredLevel(eta)).rgb;
}

// P(xi, eta) from three levels: log P interpolated quadratically in the level coordinate (log eta)
// through the level nearest eta and its two neighbours, clamped to the three values' range. Why:
// a blend of two levels cannot follow both cases of sgPrefilteredSqrtBlend's comment (P ~ eta for
// a light smaller than the lobe, P flat for a broader one) and everything between; log P against
// log eta is a line in either case and bends where the light's size is crossed, which a parabola
// through three levels follows. One more fetch than the two-level rules. Measured against the sqrt
// blend (J = 4; docs/decisions/030-runtime-variants.md): the studio example's gold torus (GL,
// bent lookup) 5.13 -> 4.57 %; a sphere under the analytic sky and seven environment maps (GGX
// 0.2 and 0.5, Python twin, 64 x 64): lower in 9 of 16, higher in 5 (most: a moon smaller than
// a texel of the 128 x 64 map, 10.8 -> 12.7 %), the mean the same (4.8 %).
// Python twin: sgbake.render.shade.prefiltered(blend="quadratic").
vec3 sgPrefilteredQuadratic(vec3 xi, float eta) {
    int levels = sgLightingCounts.y;
    // Fewer than three levels: the log(eta) blend of the two, in one trilinear fetch (a
    // uniform branch, which llvmpipe runs masked whichever way it goes: one fetch instead of
    // sgPrefiltered's two cut the DEFAULT frame by 7 %, record 100).
    if (levels < 3) return sgPrefilteredTrilinear(xi, eta);
    float x = sgPrefilteredLevel(eta);
    float c = clamp(floor(x + 0.5), 1.0, float(levels - 2));
    float u = x - c;
    vec3 a = textureLod(SGBAKE_NAME_PREFILTERED_MAP, xi, c - 1.0).rgb;
    vec3 b = textureLod(SGBAKE_NAME_PREFILTERED_MAP, xi, c).rgb;
    vec3 d = textureLod(SGBAKE_NAME_PREFILTERED_MAP, xi, c + 1.0).rgb;
    vec3 la = log(max(a, vec3(1e-30)));
    vec3 lb = log(max(b, vec3(1e-30)));
    vec3 ld = log(max(d, vec3(1e-30)));
    vec3 q = exp(0.5 * u * (u - 1.0) * la + (1.0 - u) * (1.0 + u) * lb + 0.5 * u * (u + 1.0) * ld);
    return clamp(q, min(a, min(b, d)), max(a, max(b, d)));
}

// The light as K lobes (Iwasaki 2013, section 4): sum_k mu_k exp(eta_k (w.xi_k - 1)).
vec3 sgLightRadiance(vec3 w) {
    vec3 sum = vec3(0.0);
    for (int k = 0; k < SGBAKE_LIGHTING_MAX_LOBES; ++k) {
        if (k >= sgLightingCounts.x) break;
        vec4 a = sgLobeAxisSharpness[k];
        sum += sgEvaluate(w, a.xyz, a.w, sgLobeAmplitude[k].rgb);
    }
    return sum;
}

// Irradiance of the lobes, ∫ L max(0, n.w) dw, with Tokuyoshi et al. 2024's fit per lobe
// (at most 0.0013 of each lobe's energy off; sgbake.sg.irradiance_tokuyoshi).
vec3 sgLightIrradiance(vec3 n) {
    vec3 sum = vec3(0.0);
    for (int k = 0; k < SGBAKE_LIGHTING_MAX_LOBES; ++k) {
        if (k >= sgLightingCounts.x) break;
        vec4 a = sgLobeAxisSharpness[k];
        sum += sgIrradianceTokuyoshi(a.xyz, a.w, sgLobeAmplitude[k].rgb, n);
    }
    return sum;
}

#endif
