// Minimal fragment shader: one UsdPreviewSurface material shaded by sgShade (sgbake/shade.glsl).
// Bindings: the SgbakeLighting uniform block, sgPrefilteredMap (both from sgbake/lighting.glsl),
// sgBrdfLut and the SgbakeBrdfInfo block (sgBrdfLutInfo; see shade.glsl and docs/runtime.md),
// the SgbakeExampleDraw block below (the eye, this draw's material and SSDF inputs, std140,
// one fixed layout whatever the options; byte offsets beside each member), the atlases sgSsdfAtlas and
// sgSceneAtlas. Names, sets and bindings: the macros of sgbake/bindings.glsl.
// Output: linear radiance in rgb (tone map it in your post-process), coverage 1 in alpha.
// options: SGBAKE_EXAMPLE_SSDF_VERTEX, SGBAKE_EXAMPLE_SSDF_TEXEL, SGBAKE_EXAMPLE_SSDF_VOLUME —
// visibility from an `sgbake ssdf` asset of that domain (sgbake/visibility.glsl); define any of
// them (the vertex shader's attributes of the first two are in sgbake_example.vert). Inputs:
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
// option: SGBAKE_EXAMPLE_TEXTURES — UsdPreviewSurface inputs read from textures (the vertex
// shader's sgTexcoord, the mesh's st): sgTextured (x diffuseColor, y specularColor, z roughness,
// w metallic; 1 where the input is the texture's, else the draw block's constant),
// sgDiffuseTexture (RGB), sgSpecularTexture (RGB), sgRoughnessTexture (R), sgMetallicTexture (R),
// sgOpacityTexture (R, k = 4, used where sgOpacityTextured != 0) holding the input's linear values
// (decoded, scaled and biased: sgbake.scene.materials.Texture), sgOpacity and sgOpacityThreshold
// (UsdPreviewSurface: where threshold > 0 and opacity < threshold the fragment is cut out),
// sgNormalTexture (RGB, k = 5, used where sgNormalTextured != 0: a tangent-space normal, already
// scaled and biased to [-1, 1], in the frame of vTangent and the interpolated normal),
// sgTextureS[k] / sgTextureT[k] (st' = (dot(S, (st, 1)), dot(T, (st, 1))), UsdTransform2d) and
// sgTextureWrap[k] (per axis 0 repeat, 1 clamp, 2 black, 3 mirror; bind repeat axes GL_REPEAT,
// the others GL_CLAMP_TO_EDGE: mirror and black are made here), mip-mapped (trilinear). Loose
// uniforms: an OpenGL option of the example (an engine reads its own material textures and
// passes the values to sgMaterialFromPreviewSurface, docs/runtime.md).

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

#include "sgbake/bindings.glsl"
#include "sgbake/shade.glsl"

// One draw's inputs (sgbake.glsl.layout.EXAMPLE_DRAW_LAYOUT; 256 bytes).
SGBAKE_LAYOUT_BLOCK(SGBAKE_SET_EXAMPLE_DRAW, SGBAKE_BINDING_EXAMPLE_DRAW) uniform SGBAKE_NAME_EXAMPLE_DRAW {
    vec3 sgDiffuseColor;             //   0  UsdPreviewSurface inputs
    float sgMetallic;                //  12
    vec3 sgSpecularColor;            //  16
    float sgRoughness;               //  28
    float sgIor;                     //  32
    int sgUseSpecularWorkflow;       //  36
    int sgSsdfEnabled;               //  40  0 none, 1 vertex, 2 texel, 3 volume
    int sgSceneEnabled;              //  44  1: read the static scene's probe volume
    vec2 sgSsdfDequantize;           //  48  d = value * x + y
    ivec2 sgSsdfLightmapSize;        //  56
    ivec4 sgSsdfTiles;               //  64  tile size, gutter, stored resolution, tiles per row
    ivec4 sgSceneTiles;              //  80
    mat3 sgSsdfFrame;                //  96  world -> the SSDF's frame (3 columns of 16 bytes)
    ivec3 sgSsdfVolumeDims;          // 144
    int sgBrdfLayer;                 // 156  the material's layer with SGBAKE_BRDF_LUT_ARRAY
    vec3 sgSsdfVolumeLower;          // 160
    vec3 sgSsdfVolumeUpper;          // 176
    ivec3 sgSceneVolumeDims;         // 192
    vec3 sgSceneVolumeLower;         // 208
    vec3 sgSceneVolumeUpper;         // 224
    vec3 sgEyePosition;              // 240  camera position, world frame (the same in every draw)
};

#ifdef SGBAKE_EXAMPLE_SSDF
#include "sgbake/visibility.glsl"
SGBAKE_LAYOUT_SAMPLER(SGBAKE_SET_SSDF_ATLAS, SGBAKE_BINDING_SSDF_ATLAS)
uniform sampler2D SGBAKE_NAME_SSDF_ATLAS;
#ifdef SGBAKE_EXAMPLE_SSDF_VERTEX
SGBAKE_LAYOUT_VARYING(2) flat in ivec3 vSsdfIds;
SGBAKE_LAYOUT_VARYING(3) in vec3 vBarycentric;
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_TEXEL
SGBAKE_LAYOUT_VARYING(4) in vec2 vLightmapUv;
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_VOLUME
SGBAKE_LAYOUT_SAMPLER(SGBAKE_SET_SCENE_ATLAS, SGBAKE_BINDING_SCENE_ATLAS)
uniform sampler2D SGBAKE_NAME_SCENE_ATLAS;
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
        float seen = sgSsdfVolumeVisibleFraction(SGBAKE_NAME_SCENE_ATLAS, scene, sgSceneVolumeDims, sgSceneVolumeLower,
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
        return sgSsdfVertexVisiblePart(SGBAKE_NAME_SSDF_ATLAS, tiles, vSsdfIds, vBarycentric, normal, axis, sharpness);
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_TEXEL
    if (sgSsdfEnabled == 2)
        return sgSsdfTexelVisiblePart(SGBAKE_NAME_SSDF_ATLAS, tiles, sgSsdfLightmapSize, vLightmapUv, normal, axis,
                                      sharpness);
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_VOLUME
    if (sgSsdfEnabled == 3)
        return sgSsdfVolumeVisiblePart(SGBAKE_NAME_SSDF_ATLAS, tiles, sgSsdfVolumeDims, sgSsdfVolumeLower,
                                       sgSsdfVolumeUpper, position, normal, axis, sharpness);
#endif
    return vec4(axis, 1.0);
}
#endif

SGBAKE_LAYOUT_VARYING(0) in vec3 vWorldPosition;
SGBAKE_LAYOUT_VARYING(1) in vec3 vWorldNormal;

#ifdef SGBAKE_EXAMPLE_TEXTURES
SGBAKE_LAYOUT_VARYING(5) in vec2 vTexcoord;
SGBAKE_LAYOUT_VARYING(6) in vec4 vTangent;
uniform ivec4 sgTextured;
uniform int sgOpacityTextured;
uniform int sgNormalTextured;
uniform float sgOpacity;
uniform float sgOpacityThreshold;
uniform ivec2 sgTextureWrap[6];
uniform vec3 sgTextureS[6];
uniform vec3 sgTextureT[6];
uniform sampler2D sgDiffuseTexture;
uniform sampler2D sgSpecularTexture;
uniform sampler2D sgRoughnessTexture;
uniform sampler2D sgMetallicTexture;
uniform sampler2D sgOpacityTexture;
uniform sampler2D sgNormalTexture;

// Input k's texel at the fragment: GL's wrap on the transformed st, mirror folded into [0, 1]
// (then edge-clamped: MIRRORED_REPEAT's taps, OpenGL 4.5 8.14.2) and black as the clamped tap
// times the bilinear weight inside the image (CLAMP_TO_BORDER with a zero border; exact at
// level 0, the reference's level); the footprint from the unfolded st, so folds keep their mip.
vec4 sgExampleTexel(sampler2D tex, int k) {
    vec3 st1 = vec3(vTexcoord, 1.0);
    vec2 st = vec2(dot(sgTextureS[k], st1), dot(sgTextureT[k], st1));
    vec2 size = vec2(textureSize(tex, 0));
    vec2 c = st;
    float weight = 1.0;
    for (int a = 0; a < 2; ++a) {
        int mode = sgTextureWrap[k][a];
        if (mode == 3) c[a] = 1.0 - abs(mod(st[a], 2.0) - 1.0);
        if (mode == 2) weight *= clamp(st[a] * size[a] + 0.5, 0.0, 1.0) * clamp((1.0 - st[a]) * size[a] + 0.5, 0.0, 1.0);
    }
    return textureGrad(tex, c, dFdx(st), dFdy(st)) * weight;
}
#endif

layout(location = 0) out vec4 fragColor;

void main() {
    vec3 n = normalize(vWorldNormal);
#ifdef SGBAKE_EXAMPLE_TEXTURES
    if (sgNormalTextured != 0) {  // tangent space: x along s, y along t, z the normal
        vec3 tn = sgExampleTexel(sgNormalTexture, 5).xyz;
        vec3 t = normalize(vTangent.xyz - n * dot(n, vTangent.xyz));
        vec3 b = cross(n, t) * (vTangent.w < 0.0 ? -1.0 : 1.0);
        vec3 mapped = tn.x * t + tn.y * b + tn.z * n;
        if (dot(mapped, mapped) > 1e-24) n = normalize(mapped);
    }
#endif
    vec3 v = normalize(sgEyePosition - vWorldPosition);
    // Two-sided shading: a back face is shaded with its flipped normal, as the reference does.
    if (dot(n, v) < 0.0) n = -n;
    vec3 diffuseColor = sgDiffuseColor, specularColor = sgSpecularColor;
    float roughness = sgRoughness, metallic = sgMetallic;
#ifdef SGBAKE_EXAMPLE_TEXTURES
    if (sgTextured.x != 0) diffuseColor = sgExampleTexel(sgDiffuseTexture, 0).rgb;
    if (sgTextured.y != 0) specularColor = sgExampleTexel(sgSpecularTexture, 1).rgb;
    if (sgTextured.z != 0) roughness = sgExampleTexel(sgRoughnessTexture, 2).r;
    if (sgTextured.w != 0) metallic = sgExampleTexel(sgMetallicTexture, 3).r;
    float opacity = sgOpacityTextured != 0 ? sgExampleTexel(sgOpacityTexture, 4).r : sgOpacity;
    if (sgOpacityThreshold > 0.0 && opacity < sgOpacityThreshold) discard;
#endif
    SgMaterial m = sgMaterialFromPreviewSurface(diffuseColor, specularColor, metallic,
                                                roughness, sgIor, sgUseSpecularWorkflow != 0);
    m.brdfLayer = sgBrdfLayer;
    fragColor = vec4(sgShade(vWorldPosition, n, v, m), 1.0);
}
