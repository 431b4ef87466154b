// Minimal fragment shader: one UsdPreviewSurface material shaded by sgShade (sgbake/shade.glsl).
// Bindings: the SgbakeLighting uniform block, sgPrefilteredMap (both from sgbake/lighting.glsl), sgBrdfLut, sgBrdfLutInfo (see
// shade.glsl and docs/runtime.md), plus the material inputs and the eye position below.
// Output: linear radiance in rgb (tone map it in your post-process), coverage 1 in alpha.
// option: SGBAKE_EXAMPLE_SSDF_VERTEX — visibility from a vertex-domain SSDF asset
// (sgbake/visibility.glsl): uniforms sgSsdfAtlas (the atlas, R32F radians or UNORM codes),
// sgSsdfTiles (x tile size, y gutter, z stored resolution, w tiles per row), sgSsdfDequantize
// (d = value * x + y) and sgSsdfEnabled (0 for a mesh that nothing occludes: no asset); broad
// lobes read SGBAKE_SSDF_TAPS taps each (define it lower before the include to trade accuracy
// for fetches).

#ifdef SGBAKE_EXAMPLE_SSDF_VERTEX
float sgExampleVisibility(vec3 axis, float sharpness, vec3 normal);
#define SGBAKE_SHADE_VISIBILITY(axis, sharpness, position, normal) sgExampleVisibility(axis, sharpness, normal)
#endif

#include "sgbake/shade.glsl"

#ifdef SGBAKE_EXAMPLE_SSDF_VERTEX
#include "sgbake/visibility.glsl"
uniform sampler2D sgSsdfAtlas;
uniform ivec4 sgSsdfTiles;
uniform vec2 sgSsdfDequantize;
uniform int sgSsdfEnabled;
flat in ivec3 vSsdfIds;
in vec3 vBarycentric;

float sgExampleVisibility(vec3 axis, float sharpness, vec3 normal) {
    if (sgSsdfEnabled == 0) return 1.0;
    SgSsdfLayout tiles = SgSsdfLayout(sgSsdfTiles.x, sgSsdfTiles.y, sgSsdfTiles.z, sgSsdfTiles.w,
                                      sgSsdfDequantize);
    return sgSsdfVertexVisibleFraction(sgSsdfAtlas, tiles, vSsdfIds, vBarycentric, normal, axis, sharpness);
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
