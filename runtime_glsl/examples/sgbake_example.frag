// Minimal fragment shader: one UsdPreviewSurface material shaded by sgShade (sgbake/shade.glsl).
// Bindings: the SgbakeLighting uniform block, sgPrefilteredMap (both from sgbake/lighting.glsl), sgBrdfLut, sgBrdfLutInfo (see
// shade.glsl and docs/runtime.md), plus the material inputs and the eye position below.
// Output: linear radiance in rgb (tone map it in your post-process), coverage 1 in alpha.
// options: SGBAKE_EXAMPLE_SSDF_VERTEX, SGBAKE_EXAMPLE_SSDF_TEXEL, SGBAKE_EXAMPLE_SSDF_VOLUME —
// visibility from an `sgbake ssdf` asset of that domain (sgbake/visibility.glsl); define any of
// them (the vertex shader's attributes of the first two are in sgbake_example.vert). Uniforms:
// sgSsdfAtlas (the atlas, R32F radians or UNORM codes), sgSsdfTiles (x tile size, y gutter,
// z stored resolution, w tiles per row), sgSsdfDequantize (d = value * x + y) and sgSsdfEnabled,
// the domain of this draw's asset: 0 none (a mesh that nothing occludes), 1 vertex, 2 texel,
// 3 volume; texel: sgSsdfLightmapSize (the asset's sgbake:lightmapSize); volume: sgSsdfVolumeDims,
// sgSsdfVolumeLower, sgSsdfVolumeUpper (sgbake:volumeDims and the two corners of
// sgbake:volumeBox). Broad lobes read SGBAKE_SSDF_TAPS taps each (define it lower before the
// include to trade accuracy for fetches). The specular lobes look the light up at the mean
// direction of their visible part (SGBAKE_SHADE_VISIBILITY_PART of shade.glsl; narrow lobes read
// the SSDF three times); SGBAKE_EXAMPLE_BENT_LOOKUP 0 looks it up at the axis.
// Quality tier: define SGBAKE_QUALITY_FAST, _DEFAULT (none defined) or _REFERENCE before the
// first include (sgbake/quality.glsl); FAST reads the light at the lobes' axes whatever
// SGBAKE_EXAMPLE_BENT_LOOKUP says, samples sgBrdfLut through the sampler (bind it GL_LINEAR) and
// reads 8 taps per broad lobe.
// Dynamic occluders: define SGBAKE_SHADE_OCCLUDERS (and SGBAKE_OCCLUDERS_MAX, default 64) and
// bind the SgbakeOccluders block of sgbake/occluders.glsl (world-space spheres, refilled when
// they move); their visible fraction multiplies the SSDF's in every lobe (shade.glsl).
// A moving prim (sgbake:visibility:space local): sgSsdfFrame rotates world directions into the
// prim's frame for its own SSDF (identity for static prims), and with SGBAKE_EXAMPLE_SSDF_VOLUME
// sgSceneEnabled = 1 reads the static scene's probe volume (sgbake:visibility:sceneFile:
// sgSceneAtlas, sgSceneTiles, sgSceneVolumeDims/Lower/Upper), whose share sgSsdfSceneShare
// multiplies the lobe's visible fraction.

#ifndef SGBAKE_EXAMPLE_BENT_LOOKUP
#define SGBAKE_EXAMPLE_BENT_LOOKUP 1
#endif
#if defined(SGBAKE_EXAMPLE_SSDF_VERTEX) || defined(SGBAKE_EXAMPLE_SSDF_TEXEL) || defined(SGBAKE_EXAMPLE_SSDF_VOLUME)
#define SGBAKE_EXAMPLE_SSDF 1
vec4 sgExampleVisiblePart(vec3 axis, float sharpness, vec3 position, vec3 normal);
#define SGBAKE_SHADE_VISIBILITY(axis, sharpness, position, normal) sgExampleVisiblePart(axis, sharpness, position, normal).w
#if SGBAKE_EXAMPLE_BENT_LOOKUP
#define SGBAKE_SHADE_VISIBILITY_PART(axis, sharpness, position, normal) sgExampleVisiblePart(axis, sharpness, position, normal)
#endif
#endif

#include "sgbake/shade.glsl"

#ifdef SGBAKE_EXAMPLE_SSDF
#include "sgbake/visibility.glsl"
uniform sampler2D sgSsdfAtlas;
uniform ivec4 sgSsdfTiles;
uniform vec2 sgSsdfDequantize;
uniform int sgSsdfEnabled;
uniform mat3 sgSsdfFrame;
#ifdef SGBAKE_EXAMPLE_SSDF_VERTEX
flat in ivec3 vSsdfIds;
in vec3 vBarycentric;
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_TEXEL
uniform ivec2 sgSsdfLightmapSize;
in vec2 vLightmapUv;
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_VOLUME
uniform ivec3 sgSsdfVolumeDims;
uniform vec3 sgSsdfVolumeLower;
uniform vec3 sgSsdfVolumeUpper;
uniform int sgSceneEnabled;
uniform sampler2D sgSceneAtlas;
uniform ivec4 sgSceneTiles;
uniform ivec3 sgSceneVolumeDims;
uniform vec3 sgSceneVolumeLower;
uniform vec3 sgSceneVolumeUpper;
#endif

vec4 sgExampleOwnPart(vec3 axis, float sharpness, vec3 position, vec3 normal);

vec4 sgExampleVisiblePart(vec3 axis, float sharpness, vec3 position, vec3 normal) {
    // The prim's own SSDF in its frame (world for static prims), the bent direction back in world.
    vec4 part = sgExampleOwnPart(sgSsdfFrame * axis, sharpness, position, sgSsdfFrame * normal);
    part.xyz = transpose(sgSsdfFrame) * part.xyz;
#ifdef SGBAKE_EXAMPLE_SSDF_VOLUME
    if (sgSceneEnabled != 0) {
        SgSsdfLayout scene = SgSsdfLayout(sgSceneTiles.x, sgSceneTiles.y, sgSceneTiles.z, sgSceneTiles.w,
                                          vec2(1.0, 0.0));
        float seen = sgSsdfVolumeVisibleFraction(sgSceneAtlas, scene, sgSceneVolumeDims, sgSceneVolumeLower,
                                                 sgSceneVolumeUpper, position, normal, axis, sharpness);
        part.w *= sgSsdfSceneShare(seen, normal, axis, sharpness);
    }
#endif
    return part;
}

vec4 sgExampleOwnPart(vec3 axis, float sharpness, vec3 position, vec3 normal) {
    if (sgSsdfEnabled == 0) return vec4(axis, 1.0);
    SgSsdfLayout tiles = SgSsdfLayout(sgSsdfTiles.x, sgSsdfTiles.y, sgSsdfTiles.z, sgSsdfTiles.w,
                                      sgSsdfDequantize);
#ifdef SGBAKE_EXAMPLE_SSDF_VERTEX
    if (sgSsdfEnabled == 1)
        return sgSsdfVertexVisiblePart(sgSsdfAtlas, tiles, vSsdfIds, vBarycentric, normal, axis, sharpness);
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_TEXEL
    if (sgSsdfEnabled == 2)
        return sgSsdfTexelVisiblePart(sgSsdfAtlas, tiles, sgSsdfLightmapSize, vLightmapUv, normal, axis,
                                      sharpness);
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_VOLUME
    if (sgSsdfEnabled == 3)
        return sgSsdfVolumeVisiblePart(sgSsdfAtlas, tiles, sgSsdfVolumeDims, sgSsdfVolumeLower,
                                       sgSsdfVolumeUpper, position, normal, axis, sharpness);
#endif
    return vec4(axis, 1.0);
}
#endif

uniform vec3 sgEyePosition;
uniform vec3 sgDiffuseColor;
uniform vec3 sgSpecularColor;
uniform float sgMetallic;
uniform float sgRoughness;
uniform float sgIor;
uniform int sgUseSpecularWorkflow;

in vec3 vWorldPosition;
in vec3 vWorldNormal;

layout(location = 0) out vec4 fragColor;

void main() {
    vec3 n = normalize(vWorldNormal);
    vec3 v = normalize(sgEyePosition - vWorldPosition);
    // Two-sided shading: a back face is shaded with its flipped normal, as the reference does.
    if (dot(n, v) < 0.0) n = -n;
    SgMaterial m = sgMaterialFromPreviewSurface(sgDiffuseColor, sgSpecularColor, sgMetallic,
                                                sgRoughness, sgIor, sgUseSpecularWorkflow != 0);
    fragColor = vec4(sgShade(vWorldPosition, n, v, m), 1.0);
}
