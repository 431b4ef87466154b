// Minimal vertex shader for sgbake_example.frag: world-space position and normal to the fragment.
// Bundle it with sgbake.glsl.bundle (or `sgbake glsl`) for your GLSL profile (it has no #version).
// Attributes: sgPosition (location 0), sgNormal (location 1), world space (apply your model matrix
// here if the mesh is not pre-transformed).
// option: SGBAKE_EXAMPLE_SSDF_VERTEX — vertex-domain SSDF visibility. The mesh is drawn
// de-indexed (three vertices per triangle) with two more attributes: sgSsdfIds (location 2), the
// SSDF sample indices of the triangle's three corners (the same ivec3 on all three), and
// sgBarycentric (location 3), (1,0,0), (0,1,0), (0,0,1) at the three corners.
// option: SGBAKE_EXAMPLE_SSDF_TEXEL — texel-domain SSDF visibility: one more attribute,
// sgLightmapUv (location 4), the vertex's coordinates in the asset's lightmap (its `uvs`, drawn
// with its `uv_faces`; xatlas may have split vertices along chart seams).
// (The volume domain needs no attribute: the fragment reads the probe grid at its position.)
// option: SGBAKE_EXAMPLE_TEXTURES — textured materials: two more attributes, sgTexcoord
// (location 5), the mesh's st primvar, and sgTangent (location 6), the vertex's tangent along s
// (xyz) and handedness (w, +-1; sgbake.render.textures.vertex_tangents), passed on as vTexcoord
// and vTangent.
// Uniforms: the SgbakeExampleView block (std140, binding 5: sgbake/bindings.glsl's
// SGBAKE_*_EXAMPLE_VIEW), mat4 sgViewProjection, 64 bytes. Only this stage declares it, so a
// fragment shader of the engine's own may declare what it likes (the eye is in the example
// fragment shader's draw block).
// Varyings carry locations for Vulkan (SGBAKE_LAYOUT_VARYING): 0 vWorldPosition, 1 vWorldNormal,
// 2 vSsdfIds, 3 vBarycentric, 4 vLightmapUv, 5 vTexcoord, 6 vTangent.

#include "sgbake/bindings.glsl"

layout(location = 0) in vec3 sgPosition;
layout(location = 1) in vec3 sgNormal;
#ifdef SGBAKE_EXAMPLE_SSDF_VERTEX
layout(location = 2) in ivec3 sgSsdfIds;
layout(location = 3) in vec3 sgBarycentric;
SGBAKE_LAYOUT_VARYING(2) flat out ivec3 vSsdfIds;
SGBAKE_LAYOUT_VARYING(3) out vec3 vBarycentric;
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_TEXEL
layout(location = 4) in vec2 sgLightmapUv;
SGBAKE_LAYOUT_VARYING(4) out vec2 vLightmapUv;
#endif

#ifdef SGBAKE_EXAMPLE_TEXTURES
layout(location = 5) in vec2 sgTexcoord;
layout(location = 6) in vec4 sgTangent;
SGBAKE_LAYOUT_VARYING(5) out vec2 vTexcoord;
SGBAKE_LAYOUT_VARYING(6) out vec4 vTangent;
#endif

SGBAKE_LAYOUT_BLOCK(SGBAKE_SET_EXAMPLE_VIEW, SGBAKE_BINDING_EXAMPLE_VIEW) uniform SGBAKE_NAME_EXAMPLE_VIEW {
    mat4 sgViewProjection;   // clip = sgViewProjection * vec4(world, 1), column-major
};

SGBAKE_LAYOUT_VARYING(0) out vec3 vWorldPosition;
SGBAKE_LAYOUT_VARYING(1) out vec3 vWorldNormal;

void main() {
    vWorldPosition = sgPosition;
    vWorldNormal = sgNormal;
#ifdef SGBAKE_EXAMPLE_SSDF_VERTEX
    vSsdfIds = sgSsdfIds;
    vBarycentric = sgBarycentric;
#endif
#ifdef SGBAKE_EXAMPLE_SSDF_TEXEL
    vLightmapUv = sgLightmapUv;
#endif
#ifdef SGBAKE_EXAMPLE_TEXTURES
    vTexcoord = sgTexcoord;
    vTangent = sgTangent;
#endif
    gl_Position = sgViewProjection * vec4(sgPosition, 1.0);
}
