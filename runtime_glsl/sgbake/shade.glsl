// sgbake/shade.glsl — one entry point, sgShade(), for the outgoing radiance of Iwasaki 2013,
// eq. (13)-(20), from baked SG assets. Python twin: sg_shade in sgbake/render/shade.py (float64;
// parity on llvmpipe within 0.1 % + 1e-4, tests/render/test_shade_parity.py).
//
// use:   #include "sgbake/shade.glsl"
//        SgMaterial m = sgMaterialFromPreviewSurface(diffuseColor, specularColor, metallic,
//                                                    roughness, ior, useSpecularWorkflow);
//        vec3 L = sgShade(position, normal, viewDir, m);     // linear radiance, texture units
//
// options (#define before the include; each variant family takes at most one name, the default
// when none is given; docs/decisions/030-runtime-variants.md has the measurements):
//   quality tier, one of SGBAKE_QUALITY_FAST, SGBAKE_QUALITY_DEFAULT (default),
//                               SGBAKE_QUALITY_REFERENCE: the defaults of the blend below, of
//                               SGBAKE_SHADE_BENT_LOOKUP and of visibility.glsl's SGBAKE_SSDF_TAPS
//                               (sgbake/quality.glsl has the table; docs/runtime.md the costs)
//   SGBAKE_LIGHTING_MAX_LOBES   size of the lobe arrays of the lighting block (lighting.glsl's, 64)
//   SGBAKE_LIGHTING_MAX_LEVELS  prefiltered levels at most (lighting.glsl's, 16)
//   SGBAKE_BRDF_MAX_LOBES       J at most (brdf.glsl's option, default 4)
//   SGBAKE_BRDF_LUT_ARRAY       defined: several BRDF tables per draw. sgBrdfLut is a
//                               sampler2DArray, one layer per table (all the same size), and
//                               sgBrdfLutInfo an array of SGBAKE_BRDF_LUT_LAYERS (default 8) vec4,
//                               one per layer; SgMaterial.brdfLayer (a material input, 0 from
//                               sgMaterialFromPreviewSurface) picks both. Undefined: one sampler2D
//                               and one vec4, the table of the draw's material
//   resource names, descriptor sets and bindings: sgbake/bindings.glsl (SGBAKE_NAME_*,
//                               SGBAKE_SET_*, SGBAKE_BINDING_*)
//   irradiance of a lighting lobe, sgIrradiance():
//     SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI (default)  Tokuyoshi et al. 2024's fit, sgIrradianceTokuyoshi
//                                 (<= 0.0013 of the lobe's energy off)
//     SGBAKE_SHADE_IRRADIANCE_COSINE_SG  Iwasaki 2013, eq. (16): the inner product with the single
//                                 cosine SG of Wang et al. 2009 (up to 0.17 of the energy off);
//                                 kept to reproduce the paper's images
//   blend of the prefiltered chain's levels around eta, sgPrefilteredBlend():
//     SGBAKE_SHADE_BLEND_QUADRATIC (default of the DEFAULT and REFERENCE tiers)  log P quadratic
//                                 in log eta through three levels, sgPrefilteredQuadratic (3 fetches)
//     SGBAKE_SHADE_BLEND_SQRT     the two bracketing levels blended linearly in sqrt(eta),
//                                 sgPrefilteredSqrtBlend (2 fetches)
//     SGBAKE_SHADE_BLEND_TRILINEAR (default of the FAST tier)  linear in log eta, one trilinear
//                                 fetch at the fractional level, sgPrefilteredTrilinear (1 fetch)
//   SGBAKE_SHADE_BENT_LOOKUP    1 (DEFAULT, REFERENCE): with SGBAKE_SHADE_VISIBILITY_PART defined,
//                               P is read at the visible part's direction; 0 (FAST): at the axis,
//                               with the PART's fraction (a compiler drops the direction's reads)
//   SGBAKE_SHADE_VISIBILITY(axis, sharpness, position, normal)
//                               visible fraction in [0, 1] of a normalized lobe (the ratio
//                               (∫ G V) / (∫ G) of eq. (17) and (20)); default 1.0 (unoccluded).
//                               An engine maps it to its SSDF lookup (visibility.glsl) or a
//                               value interpolated from the vertices.
//   SGBAKE_SHADE_VISIBILITY_PART(axis, sharpness, position, normal)
//                               optional, for the specular lobes: vec4(xyz the unit mean
//                               direction of the lobe's visible part, w its visible fraction),
//                               e.g. visibility.glsl's sgSsdf*VisiblePart. When defined, P is
//                               looked up there instead of at the lobe's axis (bent lookup: the
//                               light that the visible part sees); the diffuse term keeps
//                               SGBAKE_SHADE_VISIBILITY.
//   SGBAKE_SHADE_OCCLUDERS      defined: dynamic sphere occluders (sgbake/occluders.glsl and its
//                               SgbakeOccluders block, SGBAKE_OCCLUDERS_MAX spheres) also hide
//                               part of every lobe: the diffuse product lobes and the specular
//                               lobes are weighted by sgOccluderVisibility times the static
//                               visibility above (eq. (20)'s ratio for each, multiplied: exact
//                               where either hides nothing, or where the parts they hide
//                               overlap as independent events would, b1 b2 of the lobe; a
//                               sphere in front of static geometry that already hides the
//                               same directions darkens twice, one beside it lightens by
//                               b1 b2); the bent direction stays the static one's.
// The numbered spellings of earlier releases (SGBAKE_SHADE_IRRADIANCE 0/1,
// SGBAKE_SHADE_PREFILTERED 0/1/2) stop the compile with #error naming the replacement.
//
// Bindings (all documented in docs/runtime.md; names, sets and bindings are the macros of
// sgbake/bindings.glsl, the defaults below):
//   uniform block SgbakeLighting (std140, binding 0) and samplerCube sgPrefilteredMap
//     (binding 1): declared by
//     sgbake/lighting.glsl (byte offsets in its header). The lobes are the `sgbake:lobes:*` of the
//     DomeLight, sgLevelSharpness the `sgbake:prefiltered:sharpness` in level (mip) order, level 0
//     the sharpest; sgPrefilteredMap holds level m of the baked `cube-mip-strip` EXR
//     (`sgbake:prefiltered:file`) as mip m, GL_LINEAR_MIPMAP_LINEAR, seamless cube filtering on.
//     sgLightScale.rgb: usdLux intensity * 2^exposure * color (lobes and chain are in texture
//     units, asset contract "Radiance units"); sgShade multiplies its result by it. The chain's
//     face order and orientation: lighting.glsl's header.
//   sampler2D      sgBrdfLut       (binding 3) the baked BRDF lobe LUT (sgbake:brdf:file),
//                                  RGBA32F, layout "lobes-side-by-side" of sgbake/brdf.glsl
//                                  (texelFetch; GL_LINEAR in the FAST tier); with
//                                  SGBAKE_BRDF_LUT_ARRAY a sampler2DArray, one table per layer
//   uniform block SgbakeBrdfInfo (std140, binding 2), 16 bytes (16 SGBAKE_BRDF_LUT_LAYERS with
//                                  SGBAKE_BRDF_LUT_ARRAY, one vec4 per layer):
//     vec4 sgBrdfLutInfo           x: J lobes (0: no specular; also when the scene has no
//                                  prefiltered chain), y, z: the LUT's roughness range, w: 1 for
//                                  an exact-cosine table (sgbake:variant, brdf.glsl), else 0
//   with SGBAKE_SHADE_OCCLUDERS: uniform block SgbakeOccluders (std140, binding 4,
//     sgbake/occluders.glsl)
// Profiles: GLSL 330 core, 450 core, ES 300, Vulkan (texture fetches and uniform blocks only).

#ifndef SGBAKE_SHADE_GLSL
#define SGBAKE_SHADE_GLSL

// Earlier releases' numbered switches: refused with the name that replaces them.
#ifdef SGBAKE_SHADE_IRRADIANCE
#error SGBAKE_SHADE_IRRADIANCE was replaced: define SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI (was 1, default) or SGBAKE_SHADE_IRRADIANCE_COSINE_SG (was 0)
#endif
#ifdef SGBAKE_SHADE_PREFILTERED
#error SGBAKE_SHADE_PREFILTERED was replaced: define SGBAKE_SHADE_BLEND_QUADRATIC (was 2, default) or SGBAKE_SHADE_BLEND_SQRT (was 1); the log blend (was 0) was removed from sgShade, sgPrefiltered of lighting.glsl remains
#endif
#if defined(SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI) && defined(SGBAKE_SHADE_IRRADIANCE_COSINE_SG)
#error define at most one SGBAKE_SHADE_IRRADIANCE_* variant
#endif
#if defined(SGBAKE_SHADE_BLEND_QUADRATIC) && defined(SGBAKE_SHADE_BLEND_SQRT)
#error define at most one SGBAKE_SHADE_BLEND_* variant
#endif
#if defined(SGBAKE_SHADE_BLEND_TRILINEAR) && (defined(SGBAKE_SHADE_BLEND_QUADRATIC) || defined(SGBAKE_SHADE_BLEND_SQRT))
#error define at most one SGBAKE_SHADE_BLEND_* variant
#endif

// The tier first: it gives the blend family its member when none is named.
#include "sgbake/bindings.glsl"
#include "sgbake/quality.glsl"
#include "sgbake/sg.glsl"
#include "sgbake/brdf.glsl"
#include "sgbake/lighting.glsl"
// The bundler inlines a file once, at its first include: a shader that wants occluders.glsl
// whether or not SGBAKE_SHADE_OCCLUDERS is defined includes it before this file (sgbake.glsl does).
#ifdef SGBAKE_SHADE_OCCLUDERS
#include "sgbake/occluders.glsl"
#endif

#ifndef SGBAKE_SHADE_VISIBILITY
#define SGBAKE_SHADE_VISIBILITY(axis, sharpness, position, normal) 1.0
#endif

// The BRDF table(s) and what each holds (one vec4 per table: J, roughness range).
#ifdef SGBAKE_BRDF_LUT_ARRAY
#ifndef SGBAKE_BRDF_LUT_LAYERS
#define SGBAKE_BRDF_LUT_LAYERS 8
#endif
SGBAKE_LAYOUT_SAMPLER(SGBAKE_SET_BRDF_LUT, SGBAKE_BINDING_BRDF_LUT)
uniform sampler2DArray SGBAKE_NAME_BRDF_LUT;
SGBAKE_LAYOUT_BLOCK(SGBAKE_SET_BRDF_INFO, SGBAKE_BINDING_BRDF_INFO) uniform SGBAKE_NAME_BRDF_INFO {
    vec4 sgBrdfLutInfo[SGBAKE_BRDF_LUT_LAYERS];
};
#else
SGBAKE_LAYOUT_SAMPLER(SGBAKE_SET_BRDF_LUT, SGBAKE_BINDING_BRDF_LUT)
uniform sampler2D SGBAKE_NAME_BRDF_LUT;
SGBAKE_LAYOUT_BLOCK(SGBAKE_SET_BRDF_INFO, SGBAKE_BINDING_BRDF_INFO) uniform SGBAKE_NAME_BRDF_INFO {
    vec4 sgBrdfLutInfo;
};
#endif

// Material from UsdPreviewSurface inputs (specification of UsdPreviewSurface: metallic workflow
// f0 = mix(((1 - ior)/(1 + ior))^2, diffuseColor, metallic), kd = diffuseColor (1 - metallic);
// specular workflow f0 = specularColor). Twin: sgbake.render.shade.preview_surface_terms.
struct SgMaterial {
    vec3 kd;          // diffuse albedo; the diffuse BRDF is kd / pi
    vec3 f0;          // Fresnel reflectance at normal incidence (Schlick)
    float roughness;  // perceptual roughness; GGX alpha = roughness^2
    int brdfLayer;    // the material's BRDF table: its layer with SGBAKE_BRDF_LUT_ARRAY, else unused
};

SgMaterial sgMaterialFromPreviewSurface(vec3 diffuseColor, vec3 specularColor, float metallic,
                                        float roughness, float ior, bool useSpecularWorkflow) {
    SgMaterial m;
    if (useSpecularWorkflow) {
        m.kd = diffuseColor;
        m.f0 = specularColor;
    } else {
        float k = clamp(metallic, 0.0, 1.0);
        float d = (1.0 - ior) / (1.0 + ior);
        m.f0 = mix(vec3(d * d), diffuseColor, k);
        m.kd = diffuseColor * (1.0 - k);
    }
    m.roughness = clamp(roughness, 0.0, 1.0);
    m.brdfLayer = 0;  // set it after the call when the draw holds several tables
    return m;
}

// What the table of `layer` holds: (J, roughness range, unused); the one table's without
// SGBAKE_BRDF_LUT_ARRAY.
vec4 sgShadeBrdfInfo(int layer) {
#ifdef SGBAKE_BRDF_LUT_ARRAY
    return sgBrdfLutInfo[clamp(layer, 0, SGBAKE_BRDF_LUT_LAYERS - 1)];
#else
    return sgBrdfLutInfo;
#endif
}

// ------------------------------------------------------------------------------------------------
// the variant families, one dispatch function each (callers see no #if)
// ------------------------------------------------------------------------------------------------

// Irradiance ∫ G_k max(0, n.w) dw of lighting lobe k (SGBAKE_SHADE_IRRADIANCE_*).
vec3 sgIrradiance(vec3 axis, float sharpness, vec3 amplitude, vec3 normal) {
#ifdef SGBAKE_SHADE_IRRADIANCE_COSINE_SG
    return sgIrradianceInnerProduct(axis, sharpness, amplitude, normal);
#else
    return sgIrradianceTokuyoshi(axis, sharpness, amplitude, normal);
#endif
}

// P(xi, eta) from the prefiltered chain (SGBAKE_SHADE_BLEND_*).
vec3 sgPrefilteredBlend(vec3 axis, float sharpness) {
#if defined(SGBAKE_SHADE_BLEND_SQRT)
    return sgPrefilteredSqrtBlend(axis, sharpness);
#elif defined(SGBAKE_SHADE_BLEND_TRILINEAR)
    return sgPrefilteredTrilinear(axis, sharpness);
#else
    return sgPrefilteredQuadratic(axis, sharpness);
#endif
}

// The dynamic occluders' unblocked fraction of a normalized lobe (1 without SGBAKE_SHADE_OCCLUDERS).
// An empty block skips the call (sgOccluderVisibility sets up its ring grid before its sphere
// loop): a uniform branch, which GPUs skip; llvmpipe runs both sides masked, so there the
// occluder program with no sphere costs the same with or without it (2.5x the static frame,
// benchmarks/occluders_runtime.py).
float sgShadeOccluders(vec3 axis, float sharpness, vec3 position, vec3 normal) {
#ifdef SGBAKE_SHADE_OCCLUDERS
    if (sgOccluderCount.x > 0) return sgOccluderVisibility(position, normal, axis, sharpness);
#endif
    return 1.0;
}

// Visible fraction of a normalized lobe: the static hook times the dynamic occluders' fraction.
float sgShadeVisibility(vec3 axis, float sharpness, vec3 position, vec3 normal) {
    return SGBAKE_SHADE_VISIBILITY(axis, sharpness, position, normal)
           * sgShadeOccluders(axis, sharpness, position, normal);
}

// A lobe's visible part: vec4(unit direction to look the light up at, visible fraction).
// Without SGBAKE_SHADE_VISIBILITY_PART, or with SGBAKE_SHADE_BENT_LOOKUP 0: the lobe's axis and
// sgShadeVisibility.
vec4 sgShadeVisiblePart(vec3 axis, float sharpness, vec3 position, vec3 normal) {
#if defined(SGBAKE_SHADE_VISIBILITY_PART) && SGBAKE_SHADE_BENT_LOOKUP
    vec4 part = SGBAKE_SHADE_VISIBILITY_PART(axis, sharpness, position, normal);
    part.w *= sgShadeOccluders(axis, sharpness, position, normal);
    return part;
#else
    return vec4(axis, sgShadeVisibility(axis, sharpness, position, normal));
#endif
}

// ------------------------------------------------------------------------------------------------
// the two terms
// ------------------------------------------------------------------------------------------------

// Diffuse term, Iwasaki 2013, eq. (14), (16)-(17): kd/pi sum_k E_k(n) V_k, with E_k the
// irradiance of lighting lobe k (sgIrradiance). V_k is the visible fraction of the product lobe
// G_k x cosine SG (eq. (17): the visibility integral is taken against the product, whose axis
// leans toward the normal), so a light lobe low on the horizon is weighted by the part of it
// that actually reaches the surface.
vec3 sgShadeDiffuse(vec3 position, vec3 normal, vec3 kd) {
    vec3 sum = vec3(0.0);
    int count = sgLightingCounts.x;
    for (int k = 0; k < SGBAKE_LIGHTING_MAX_LOBES; ++k) {
        if (k >= count) break;
        vec3 axis = sgLobeAxisSharpness[k].xyz;
        float eta = sgLobeAxisSharpness[k].w;
        vec3 e = sgIrradiance(axis, eta, sgLobeAmplitude[k].rgb, normal);
        // Product axis and sharpness (Iwasaki 2013, eq. (2)-(4)) with the cosine SG.
        vec3 pv = eta * axis + SGBAKE_COSINE_SHARPNESS * normal;
        float pr = length(pv);
        vec3 paxis = pr > 1e-6 ? pv / pr : normal;
        sum += e * sgShadeVisibility(paxis, max(pr, 1e-4), position, normal);
    }
    return kd * (1.0 / SGBAKE_PI) * sum;
}

// Specular term, Iwasaki 2013, eq. (15), (18)-(20): the cosine-weighted BRDF slice as J lobes
// G_j from the baked LUT (sgbake/brdf.glsl, amplitudes normalized so that ∫ G_j = f0 E_A + E_B),
// and the triple product split as ∫ L G_j V = (∫ L G_j) (∫ G_j V)/(∫ G_j)
// = ∫G_j P(xi_j, eta_j) V_j (eq. (20); its denominator is the integral of the product lobe G_j
// itself, with G_j's own sharpness in both places; P is the prefiltered mean radiance of
// eq. (21), sgPrefilteredBlend).
// `layer`: the material's table (SgMaterial.brdfLayer; ignored without SGBAKE_BRDF_LUT_ARRAY).
vec3 sgShadeSpecular(vec3 position, vec3 normal, vec3 viewDir, vec3 f0, float roughness, int layer) {
    vec3 sum = vec3(0.0);
    vec4 info = sgShadeBrdfInfo(layer);
    int lobes = int(info.x);
    // The view's frame and the LUT coordinates are the same for every lobe: computed once
    // (sgBrdfLobe's steps, split; docs/decisions/100-runtime-tiers.md).
    SgBrdfFrame frame = sgBrdfViewFrame(normal, viewDir);
#ifdef SGBAKE_BRDF_LUT_ARRAY
    SgBrdfLutCoords coords = sgBrdfLutCoords(SGBAKE_NAME_BRDF_LUT, layer, lobes, info.yz, frame.cosO, roughness);
#else
    SgBrdfLutCoords coords = sgBrdfLutCoords(SGBAKE_NAME_BRDF_LUT, lobes, info.yz, frame.cosO, roughness);
#endif
    // info.w = 1: an exact-cosine table (brdf.glsl): each lobe is weighted by its
    // cosine-weighted integral and looked up as its product with the cosine SG.
    bool exactCosine = info.w > 0.5;
    for (int j = 0; j < SGBAKE_BRDF_MAX_LOBES; ++j) {
        if (j >= lobes) break;
        vec4 p = sgBrdfLutParamsAt(SGBAKE_NAME_BRDF_LUT, coords, j);
        vec3 axis = sgBrdfLobeAxis(frame, p.x);
        float eta = exp(p.y);
        // ∫ G_j = f0 E_A + E_B: the LUT's amplitudes are normalized to it (brdf.glsl), so the
        // normalization and the integral, which cancel, are not evaluated.
        vec3 integral = f0 * p.z + vec3(p.w);
        if (exactCosine) {
            SG c = sgBrdfCosineLobe(SG(axis, eta, integral * sgNormalizedAmplitude(eta)), normal);
            integral = c.amplitude;
            axis = c.axis;
            eta = c.sharpness;
        }
        vec4 part = sgShadeVisiblePart(axis, eta, position, normal);
        sum += integral * sgPrefilteredBlend(part.xyz, eta) * part.w;
    }
    return sum;
}

// The specular term with the first (or only) table.
vec3 sgShadeSpecular(vec3 position, vec3 normal, vec3 viewDir, vec3 f0, float roughness) {
    return sgShadeSpecular(position, normal, viewDir, f0, roughness, 0);
}

// Outgoing radiance toward viewDir (unit, from the surface to the eye) at a surface point with
// unit shading normal `normal`: diffuse + specular, times the light's usdLux scale.
vec3 sgShade(vec3 position, vec3 normal, vec3 viewDir, SgMaterial m) {
    vec3 radiance = sgShadeDiffuse(position, normal, m.kd);
    if (sgShadeBrdfInfo(m.brdfLayer).x > 0.0 && dot(m.f0, m.f0) > 0.0) {
        radiance += sgShadeSpecular(position, normal, viewDir, m.f0, m.roughness, m.brdfLayer);
    }
    return radiance * sgLightScale.rgb;
}

#endif
