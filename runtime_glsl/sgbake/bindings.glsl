// sgbake/bindings.glsl — where the runtime's resources live: the name, descriptor set and binding
// of every uniform block and sampler the runtime files and the example shaders declare, each a
// macro with its default under #ifndef (define it before the first sgbake include to move it),
// and the layout qualifiers those numbers turn into for the profile being compiled.
//
// use:   #define SGBAKE_SET 1                      // (all optional) every resource in set 1
//        #define SGBAKE_BINDING_BRDF_LUT 9          // one resource's binding
//        #define SGBAKE_NAME_BRDF_LUT uBrdfTable    // one resource's name
//        #include "sgbake/shade.glsl"
//
// resource (declared in)                 name macro, default                      binding macro, default
//   uniform block (lighting.glsl)        SGBAKE_NAME_LIGHTING  SgbakeLighting            SGBAKE_BINDING_LIGHTING         0
//   samplerCube (lighting.glsl)          SGBAKE_NAME_PREFILTERED_MAP  sgPrefilteredMap  SGBAKE_BINDING_PREFILTERED_MAP  1
//   uniform block (shade.glsl)           SGBAKE_NAME_BRDF_INFO  SgbakeBrdfInfo          SGBAKE_BINDING_BRDF_INFO        2
//   sampler2D / sampler2DArray (shade)   SGBAKE_NAME_BRDF_LUT  sgBrdfLut                SGBAKE_BINDING_BRDF_LUT         3
//   uniform block (occluders.glsl)       SGBAKE_NAME_OCCLUDERS  SgbakeOccluders         SGBAKE_BINDING_OCCLUDERS        4
//   uniform block (example .vert)        SGBAKE_NAME_EXAMPLE_VIEW  SgbakeExampleView    SGBAKE_BINDING_EXAMPLE_VIEW     5
//   uniform block (example .frag)        SGBAKE_NAME_EXAMPLE_DRAW  SgbakeExampleDraw    SGBAKE_BINDING_EXAMPLE_DRAW     6
//   sampler2D (example .frag)            SGBAKE_NAME_SSDF_ATLAS  sgSsdfAtlas            SGBAKE_BINDING_SSDF_ATLAS       7
//   sampler2D (example .frag)            SGBAKE_NAME_SCENE_ATLAS  sgSceneAtlas          SGBAKE_BINDING_SCENE_ATLAS      8
// Each resource's set is SGBAKE_SET_<RESOURCE> (SGBAKE_SET_LIGHTING, ...), default SGBAKE_SET,
// default 0. The default bindings are distinct across blocks and samplers, as one Vulkan
// descriptor set needs; sgbake.glsl.layout.BINDINGS mirrors this table (tests/glsl/test_vulkan.py
// checks the two against the SPIR-V).
//
// What the numbers become, by the profile the compiler sees (__VERSION__, GL_ES, VULKAN):
//   Vulkan (VULKAN, predefined by glslang -V and shaderc): layout(std140, set = S, binding = B) on
//     blocks, layout(set = S, binding = B) on samplers, layout(location = L) on the example's
//     varyings;
//   GLSL 420+ core, ES 310+: binding = B only (GL has no sets): the block's binding point and the
//     sampler's texture unit, initial values the host may still change by name
//     (glUniformBlockBinding, glUniform1i; the GL preview does);
//   GLSL 330 core, ES 300 (no binding qualifier): nothing but std140; the host binds by name.
// Varying locations are written for Vulkan only (or with SGBAKE_VARYING_LOCATIONS defined, e.g.
// for OpenGL SPIR-V, glslangValidator -G): in GL a stage with locations only matches another
// stage that has them too, and a GL engine's own shader may declare the varyings without.
// Profiles: GLSL 330 core, 450 core, ES 300, Vulkan (450 with VULKAN) (preprocessor only).

#ifndef SGBAKE_BINDINGS_GLSL
#define SGBAKE_BINDINGS_GLSL

// ------------------------------------------------------------------------------------------------
// names (the defaults are the names the GL preview binds, sgbake/render/gl.py)
// ------------------------------------------------------------------------------------------------
#ifndef SGBAKE_NAME_LIGHTING
#define SGBAKE_NAME_LIGHTING SgbakeLighting
#endif
#ifndef SGBAKE_NAME_PREFILTERED_MAP
#define SGBAKE_NAME_PREFILTERED_MAP sgPrefilteredMap
#endif
#ifndef SGBAKE_NAME_BRDF_INFO
#define SGBAKE_NAME_BRDF_INFO SgbakeBrdfInfo
#endif
#ifndef SGBAKE_NAME_BRDF_LUT
#define SGBAKE_NAME_BRDF_LUT sgBrdfLut
#endif
#ifndef SGBAKE_NAME_OCCLUDERS
#define SGBAKE_NAME_OCCLUDERS SgbakeOccluders
#endif
#ifndef SGBAKE_NAME_EXAMPLE_VIEW
#define SGBAKE_NAME_EXAMPLE_VIEW SgbakeExampleView
#endif
#ifndef SGBAKE_NAME_EXAMPLE_DRAW
#define SGBAKE_NAME_EXAMPLE_DRAW SgbakeExampleDraw
#endif
#ifndef SGBAKE_NAME_SSDF_ATLAS
#define SGBAKE_NAME_SSDF_ATLAS sgSsdfAtlas
#endif
#ifndef SGBAKE_NAME_SCENE_ATLAS
#define SGBAKE_NAME_SCENE_ATLAS sgSceneAtlas
#endif

// ------------------------------------------------------------------------------------------------
// descriptor sets and bindings
// ------------------------------------------------------------------------------------------------
#ifndef SGBAKE_SET
#define SGBAKE_SET 0
#endif
#ifndef SGBAKE_SET_LIGHTING
#define SGBAKE_SET_LIGHTING SGBAKE_SET
#endif
#ifndef SGBAKE_SET_PREFILTERED_MAP
#define SGBAKE_SET_PREFILTERED_MAP SGBAKE_SET
#endif
#ifndef SGBAKE_SET_BRDF_INFO
#define SGBAKE_SET_BRDF_INFO SGBAKE_SET
#endif
#ifndef SGBAKE_SET_BRDF_LUT
#define SGBAKE_SET_BRDF_LUT SGBAKE_SET
#endif
#ifndef SGBAKE_SET_OCCLUDERS
#define SGBAKE_SET_OCCLUDERS SGBAKE_SET
#endif
#ifndef SGBAKE_SET_EXAMPLE_VIEW
#define SGBAKE_SET_EXAMPLE_VIEW SGBAKE_SET
#endif
#ifndef SGBAKE_SET_EXAMPLE_DRAW
#define SGBAKE_SET_EXAMPLE_DRAW SGBAKE_SET
#endif
#ifndef SGBAKE_SET_SSDF_ATLAS
#define SGBAKE_SET_SSDF_ATLAS SGBAKE_SET
#endif
#ifndef SGBAKE_SET_SCENE_ATLAS
#define SGBAKE_SET_SCENE_ATLAS SGBAKE_SET
#endif

#ifndef SGBAKE_BINDING_LIGHTING
#define SGBAKE_BINDING_LIGHTING 0
#endif
#ifndef SGBAKE_BINDING_PREFILTERED_MAP
#define SGBAKE_BINDING_PREFILTERED_MAP 1
#endif
#ifndef SGBAKE_BINDING_BRDF_INFO
#define SGBAKE_BINDING_BRDF_INFO 2
#endif
#ifndef SGBAKE_BINDING_BRDF_LUT
#define SGBAKE_BINDING_BRDF_LUT 3
#endif
#ifndef SGBAKE_BINDING_OCCLUDERS
#define SGBAKE_BINDING_OCCLUDERS 4
#endif
#ifndef SGBAKE_BINDING_EXAMPLE_VIEW
#define SGBAKE_BINDING_EXAMPLE_VIEW 5
#endif
#ifndef SGBAKE_BINDING_EXAMPLE_DRAW
#define SGBAKE_BINDING_EXAMPLE_DRAW 6
#endif
#ifndef SGBAKE_BINDING_SSDF_ATLAS
#define SGBAKE_BINDING_SSDF_ATLAS 7
#endif
#ifndef SGBAKE_BINDING_SCENE_ATLAS
#define SGBAKE_BINDING_SCENE_ATLAS 8
#endif

// ------------------------------------------------------------------------------------------------
// layout qualifiers: SGBAKE_LAYOUT_BLOCK(set, binding) before `uniform Block { ... };`,
// SGBAKE_LAYOUT_SAMPLER(set, binding) before `uniform sampler...`, SGBAKE_LAYOUT_VARYING(location)
// before a stage's `in` / `out` between stages
// ------------------------------------------------------------------------------------------------
#if defined(VULKAN)
#define SGBAKE_LAYOUT_BLOCK(s, b) layout(std140, set = s, binding = b)
#define SGBAKE_LAYOUT_SAMPLER(s, b) layout(set = s, binding = b)
#elif (defined(GL_ES) && __VERSION__ >= 310) || (!defined(GL_ES) && __VERSION__ >= 420)
#define SGBAKE_LAYOUT_BLOCK(s, b) layout(std140, binding = b)
#define SGBAKE_LAYOUT_SAMPLER(s, b) layout(binding = b)
#else
#define SGBAKE_LAYOUT_BLOCK(s, b) layout(std140)
#define SGBAKE_LAYOUT_SAMPLER(s, b)
#endif

#if defined(VULKAN) || defined(SGBAKE_VARYING_LOCATIONS)
#define SGBAKE_LAYOUT_VARYING(l) layout(location = l)
#else
#define SGBAKE_LAYOUT_VARYING(l)
#endif

#endif // SGBAKE_BINDINGS_GLSL
