// sgbake.glsl — the whole sgbake GLSL runtime in one include.
//
// use:   #include "sgbake.glsl"       (or a single family: #include "sgbake/sg.glsl")
// Each family file is guarded, so including this and a family file both is harmless.
#ifndef SGBAKE_GLSL
#define SGBAKE_GLSL

#include "sgbake/bindings.glsl"
#include "sgbake/sg.glsl"
#include "sgbake/sphere.glsl"
#include "sgbake/brdf.glsl"
#include "sgbake/lighting.glsl"
#include "sgbake/visibility.glsl"
#include "sgbake/occluders.glsl"
#include "sgbake/shade.glsl"

#endif // SGBAKE_GLSL
