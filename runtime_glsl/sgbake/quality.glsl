// sgbake/quality.glsl — the runtime's quality tier: one define picks a point on the error/cost
// plane for sgShade (shade.glsl) and the SSDF visibility (visibility.glsl), which both include
// this file first (brdf.glsl and visibility.glsl too). Measured costs and errors: docs/runtime.md ("Quality tiers") and
// docs/decisions/100-runtime-tiers.md.
//
// use:   #define SGBAKE_QUALITY_FAST        (or _DEFAULT, or _REFERENCE; none: _DEFAULT)
//        #include "sgbake/shade.glsl"
//
// Each tier gives defaults to the options below, under #ifndef: an option the engine defines
// itself before the include wins over its tier's value (a tier is a starting point, not a lock).
//
//   option                           FAST        DEFAULT      REFERENCE
//   irradiance (SGBAKE_SHADE_IRRADIANCE_*)  COSINE_SG  TOKUYOSHI  TOKUYOSHI
//   blend of P (SGBAKE_SHADE_BLEND_*)   TRILINEAR   QUADRATIC    QUADRATIC
//   SGBAKE_BRDF_LUT_SAMPLER          defined     undefined    undefined   (LUT bilinear by the sampler)
//   SGBAKE_LIGHTING_LOG_SPACED_LEVELS defined    undefined    undefined   (chain level in closed form)
//   SGBAKE_SSDF_TAPS                 8           32           64          (taps per broad lobe)
//   SGBAKE_SHADE_BENT_LOOKUP         0           1            1           (P at the visible part)
//
//   FAST       the lighting lobes' irradiance as the inner product with the cosine SG (Iwasaki
//              2013, eq. (16); half the ALU of Tokuyoshi et al. 2024's fit, up to 0.17 of a lobe's
//              energy off), the BRDF lobes' LUT parameters in one bilinear sample per lobe
//              (GL_LINEAR on sgBrdfLut; the sampler's weights, 8 bits on llvmpipe), P in one
//              trilinear fetch per BRDF lobe (sgPrefilteredTrilinear, the log(eta) blend) at a
//              level found in closed form (the chain's levels log-spaced, as sgbake writes them),
//              the specular lobes looked up at their axes, 8 taps per broad lobe.
//   DEFAULT    the shipped accuracy: three-level P (record 065), bent lookup (record 064),
//              32 taps (record 069).
//   REFERENCE  DEFAULT with 64 taps per broad lobe (record 069: 0.012 -> 0.010 and
//              0.007 -> 0.006 mean visibility error); for judging the other two.
//
// Profiles: GLSL 330 core, 450 core, ES 300 (preprocessor only).

#ifndef SGBAKE_QUALITY_GLSL
#define SGBAKE_QUALITY_GLSL

#if defined(SGBAKE_QUALITY_FAST) && (defined(SGBAKE_QUALITY_DEFAULT) || defined(SGBAKE_QUALITY_REFERENCE))
#error define at most one SGBAKE_QUALITY_* tier
#endif
#if defined(SGBAKE_QUALITY_DEFAULT) && defined(SGBAKE_QUALITY_REFERENCE)
#error define at most one SGBAKE_QUALITY_* tier
#endif
#if !defined(SGBAKE_QUALITY_FAST) && !defined(SGBAKE_QUALITY_REFERENCE) && !defined(SGBAKE_QUALITY_DEFAULT)
#define SGBAKE_QUALITY_DEFAULT
#endif

// The irradiance family of shade.glsl takes its tier's member when the engine names none.
#if !defined(SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI) && !defined(SGBAKE_SHADE_IRRADIANCE_COSINE_SG)
#ifdef SGBAKE_QUALITY_FAST
#define SGBAKE_SHADE_IRRADIANCE_COSINE_SG
#else
#define SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI
#endif
#endif

// So does the blend family.
#if !defined(SGBAKE_SHADE_BLEND_QUADRATIC) && !defined(SGBAKE_SHADE_BLEND_SQRT) && !defined(SGBAKE_SHADE_BLEND_TRILINEAR)
#ifdef SGBAKE_QUALITY_FAST
#define SGBAKE_SHADE_BLEND_TRILINEAR
#else
#define SGBAKE_SHADE_BLEND_QUADRATIC
#endif
#endif

#if defined(SGBAKE_QUALITY_FAST) && !defined(SGBAKE_BRDF_LUT_TEXEL_FETCH)
#define SGBAKE_BRDF_LUT_SAMPLER
#endif

#if defined(SGBAKE_QUALITY_FAST) && !defined(SGBAKE_LIGHTING_LEVELS_SEARCHED)
#define SGBAKE_LIGHTING_LOG_SPACED_LEVELS
#endif

#ifndef SGBAKE_SSDF_TAPS
#if defined(SGBAKE_QUALITY_FAST)
#define SGBAKE_SSDF_TAPS 8
#elif defined(SGBAKE_QUALITY_REFERENCE)
#define SGBAKE_SSDF_TAPS 64
#else
#define SGBAKE_SSDF_TAPS 32
#endif
#endif

#ifndef SGBAKE_SHADE_BENT_LOOKUP
#ifdef SGBAKE_QUALITY_FAST
#define SGBAKE_SHADE_BENT_LOOKUP 0
#else
#define SGBAKE_SHADE_BENT_LOOKUP 1
#endif
#endif

#endif // SGBAKE_QUALITY_GLSL
