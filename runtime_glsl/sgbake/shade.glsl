// sgbake/shade.glsl — one entry point, sgShade(), for the outgoing radiance of Iwasaki 2013,
// eq. (13)-(20), from baked SG assets. Python twin: sg_shade in sgbake/render/shade.py (float64;
// parity on llvmpipe within 0.1 % + 1e-4, tests/render/test_shade_parity.py).
//
// use:   #include "sgbake/shade.glsl"
//        SgMaterial m = sgMaterialFromPreviewSurface(diffuseColor, specularColor, metallic,
//                                                    roughness, ior, useSpecularWorkflow);
//        vec3 L = sgShade(position, normal, viewDir, m);     // linear radiance, texture units
//
// options (#define before the include):
//   SGBAKE_LIGHTING_MAX_LOBES   size of the lobe arrays of the lighting block (lighting.glsl's, 64)
//   SGBAKE_LIGHTING_MAX_LEVELS  prefiltered levels at most (lighting.glsl's, 16)
//   SGBAKE_BRDF_MAX_LOBES       J at most (brdf.glsl's option, default 4)
//   SGBAKE_SHADE_IRRADIANCE     0: the seed's single cosine SG (Iwasaki 2013, eq. (16)-(17), Wang et
//                               al. 2009, 2.133/1.170; up to 0.17 of the SG energy wrong);
//                               1 (default): Tokuyoshi et al. 2024's fitted SG irradiance
//                               (<= 0.001 of the SG energy; sgIrradianceTokuyoshi in sg.glsl)
//   SGBAKE_SHADE_PREFILTERED    how P(xi, eta) blends the chain levels around eta:
//                               0: linear in log(eta), sgPrefiltered (the asset contract's rule);
//                               1: linear in sqrt(eta), sgPrefilteredSqrtBlend of lighting.glsl
//                               (same two fetches; on the shared maps the glossy error at
//                               roughness 0.2 falls by up to 2.7 points against 0, at 0.5 it is
//                               within 0.2 points; docs/runtime.md "Error budget" (d));
//                               2 (default): log P quadratic in log(eta) through three levels,
//                               sgPrefilteredQuadratic (one more fetch; measured against 1 in
//                               lighting.glsl and docs/runtime.md)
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
//                               light that the visible part sees; the studio example's gold
//                               torus, J = 4: 5.45 -> 4.57 % image error, docs/runtime.md); the
//                               diffuse term keeps SGBAKE_SHADE_VISIBILITY.
//
// Bindings (all documented in docs/runtime.md):
//   uniform block SgbakeLighting (std140) and samplerCube sgPrefilteredMap: declared by
//     sgbake/lighting.glsl (byte offsets in its header). The lobes are the `sgbake:lobes:*` of the
//     DomeLight, sgLevelSharpness the `sgbake:prefiltered:sharpness` in level (mip) order, level 0
//     the sharpest; sgPrefilteredMap holds level m of the baked `cube-mip-strip` EXR
//     (`sgbake:prefiltered:file`) as mip m, GL_LINEAR_MIPMAP_LINEAR, seamless cube filtering on.
//     sgLightScale.rgb: usdLux intensity * 2^exposure * color (lobes and chain are in texture
//     units, asset contract "Radiance units").
//   sampler2D      sgBrdfLut       the baked BRDF lobe LUT (sgbake:brdf:file), RGBA32F, layout
//                                  "lobes-side-by-side" of sgbake/brdf.glsl (texelFetch only)
//   uniform vec4   sgBrdfLutInfo   x: J lobes (0: no specular; also when the scene has no
//                                  prefiltered chain), y, z: the LUT's roughness range
// Profiles: GLSL 330 core, 450 core, ES 300 (texture fetches and a uniform block only).

#ifndef SGBAKE_SHADE_GLSL
#define SGBAKE_SHADE_GLSL

#include "sgbake/sg.glsl"
#include "sgbake/brdf.glsl"
#include "sgbake/lighting.glsl"

#ifndef SGBAKE_SHADE_IRRADIANCE
#define SGBAKE_SHADE_IRRADIANCE 1
#endif
#ifndef SGBAKE_SHADE_PREFILTERED
#define SGBAKE_SHADE_PREFILTERED 2
#endif
#ifndef SGBAKE_SHADE_VISIBILITY
#define SGBAKE_SHADE_VISIBILITY(axis, sharpness, position, normal) 1.0
#endif

uniform sampler2D sgBrdfLut;
uniform vec4 sgBrdfLutInfo;

// Material from UsdPreviewSurface inputs (specification of UsdPreviewSurface: metallic workflow
// f0 = mix(((1 - ior)/(1 + ior))^2, diffuseColor, metallic), kd = diffuseColor (1 - metallic);
// specular workflow f0 = specularColor). Twin: sgbake.render.reference.material_from_preview_surface.
struct SgMaterial {
    vec3 kd;          // diffuse albedo; the diffuse BRDF is kd / pi
    vec3 f0;          // Fresnel reflectance at normal incidence (Schlick)
    float roughness;  // perceptual roughness; GGX alpha = roughness^2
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
    return m;
}

// Diffuse term, Iwasaki 2013, eq. (14), (16)-(17): kd/pi sum_k E_k(n) V_k, with E_k the
// irradiance of lighting lobe k (cosine-SG product or Tokuyoshi 2024, SGBAKE_SHADE_IRRADIANCE).
// V_k is the visible fraction of the product lobe G_k x cosine SG (eq. (17): the visibility
// integral is taken against the product, whose axis leans toward the normal), so a light lobe low
// on the horizon is weighted by the part of it that actually reaches the surface.
vec3 sgShadeDiffuse(vec3 position, vec3 normal, vec3 kd) {
    vec3 sum = vec3(0.0);
    int count = sgLightingCounts.x;
    for (int k = 0; k < SGBAKE_LIGHTING_MAX_LOBES; ++k) {
        if (k >= count) break;
        vec3 axis = sgLobeAxisSharpness[k].xyz;
        float eta = sgLobeAxisSharpness[k].w;
        vec3 mu = sgLobeAmplitude[k].rgb;
#if SGBAKE_SHADE_IRRADIANCE == 0
        vec3 e = sgIrradianceInnerProduct(axis, eta, mu, normal);
#else
        vec3 e = sgIrradianceTokuyoshi(axis, eta, mu, normal);
#endif
        // Product axis and sharpness (Iwasaki 2013, eq. (2)-(4)) with the cosine SG (2.133).
        vec3 pv = eta * axis + 2.133 * normal;
        float pr = length(pv);
        vec3 paxis = pr > 1e-6 ? pv / pr : normal;
        sum += e * (SGBAKE_SHADE_VISIBILITY(paxis, max(pr, 1e-4), position, normal));
    }
    return kd * (1.0 / SGBAKE_PI) * sum;
}

// Specular term, Iwasaki 2013, eq. (15), (18)-(20): the cosine-weighted BRDF slice as J lobes
// G_j from the baked LUT (sgbake/brdf.glsl, amplitudes normalized so that ∫ G_j = f0 E_A + E_B),
// and the triple product split as ∫ L G_j V = (∫ L G_j) (∫ G_j V)/(∫ G_j)
// = ∫G_j P(xi_j, eta_j) V_j (eq. (20) with the erratum: the product lobe's own sharpness in the
// denominator; the prefiltered mean radiance P by eq. (21), sgPrefiltered of lighting.glsl).
vec3 sgShadeSpecular(vec3 position, vec3 normal, vec3 viewDir, vec3 f0, float roughness) {
    vec3 sum = vec3(0.0);
    int lobes = int(sgBrdfLutInfo.x);
    vec2 range = sgBrdfLutInfo.yz;
    for (int j = 0; j < SGBAKE_BRDF_MAX_LOBES; ++j) {
        if (j >= lobes) break;
        SG g = sgBrdfLobe(sgBrdfLut, lobes, range, j, normal, viewDir, roughness, f0);
#ifdef SGBAKE_SHADE_VISIBILITY_PART
        vec4 part = SGBAKE_SHADE_VISIBILITY_PART(g.axis, g.sharpness, position, normal);
        vec3 lookup = part.xyz;
        float visible = part.w;
#else
        vec3 lookup = g.axis;
        float visible = SGBAKE_SHADE_VISIBILITY(g.axis, g.sharpness, position, normal);
#endif
#if SGBAKE_SHADE_PREFILTERED == 0
        vec3 incoming = sgIntegral(g) * sgPrefiltered(lookup, g.sharpness);
#elif SGBAKE_SHADE_PREFILTERED == 1
        vec3 incoming = sgIntegral(g) * sgPrefilteredSqrtBlend(lookup, g.sharpness);
#else
        vec3 incoming = sgIntegral(g) * sgPrefilteredQuadratic(lookup, g.sharpness);
#endif
        sum += incoming * visible;
    }
    return sum;
}

// Outgoing radiance toward viewDir (unit, from the surface to the eye) at a surface point with
// unit shading normal `normal`: diffuse + specular, times the light's usdLux scale.
vec3 sgShade(vec3 position, vec3 normal, vec3 viewDir, SgMaterial m) {
    vec3 radiance = sgShadeDiffuse(position, normal, m.kd);
    if (sgBrdfLutInfo.x > 0.0 && dot(m.f0, m.f0) > 0.0) {
        radiance += sgShadeSpecular(position, normal, viewDir, m.f0, m.roughness);
    }
    return radiance * sgLightScale.rgb;
}

#endif
