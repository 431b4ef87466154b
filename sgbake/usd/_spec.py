"""The single Python statement of sgbake's USD API schemas (asset contract, version 1).

``schemas/schema.usda`` (the usdGenSchema source) and ``schemas/generatedSchema.usda`` (written
by hand: usd-core's wheel has no usdGenSchema) say the same thing in USD's own words; the tests
in ``tests/usd`` check that the three agree and that the registered prim definitions carry every
property with this type, variability and fallback.

Each entry: ``name -> (sdf type name, uniform?, fallback, allowed tokens or None, doc)``.
"""

from __future__ import annotations

#: Properties every sgbake API schema carries.
_COMMON = {
    "sgbake:formatVersion": (
        "int", True, 0, None,
        "Version of the sgbake asset contract the data on this prim follows (docs/asset-contract.md). "
        "0 (the fallback) means the prim holds no sgbake data; readers refuse versions they do not know."),
    "sgbake:inputHash": (
        "string", True, "", None,
        "sha256 (hex) of the inputs, parameters and format version that produced the data on this "
        "prim; `sgbake validate` reports the data as stale when the inputs no longer hash to it."),
}

ENVIRONMENT = dict(_COMMON, **{
    "sgbake:lobes:axis": (
        "vector3f[]", False, [], None,
        "Unit axes xi_k of the K lighting lobes, in the DomeLight's world frame at bake time "
        "(+Y up, right-handed). Same length as sgbake:lobes:sharpness."),
    "sgbake:lobes:sharpness": (
        "float[]", False, [], None,
        "Sharpness eta_k > 0 of each lobe G(w) = mu exp(eta (w.xi - 1)) (Iwasaki 2013, eq. (1)); "
        "dimensionless (1/steradian scale)."),
    "sgbake:lobes:amplitude": (
        "color3f[]", False, [], None,
        "Amplitude mu_k >= 0 of each lobe, linear RGB, in the units of the dome texture's radiance "
        "(before inputs:intensity, inputs:exposure and inputs:color, which a renderer applies)."),
    "sgbake:lobes:fitError": (
        "float", True, -1.0, None,
        "Relative L2 error of the lobe mixture against the environment map, measured at bake time; "
        "-1 when unknown."),
    "sgbake:prefiltered:file": (
        "asset", False, "", None,
        "EXR holding the prefiltered lighting P(xi, eta_m), the SG-weighted mean radiance, one level "
        "per entry of sgbake:prefiltered:sharpness. Empty when the scene has no specular material."),
    "sgbake:prefiltered:sharpness": (
        "float[]", False, [], None,
        "Sharpness eta_m of each prefiltered level, decreasing (level 0 is the sharpest and widest, "
        "level m is baseSize >> m texels wide); the runtime interpolates between levels in log(eta). "
        "Must equal the sgbake:levelSharpness header of the file."),
    "sgbake:prefiltered:layout": (
        "token", True, "cube", ["cube", "latlong", "octahedral"],
        "Parameterization of each level of the prefiltered file: latlong (OpenEXR lat-long), "
        "octahedral (equal-area, +Z at the centre) or cube (OpenGL face order)."),
    "sgbake:prefiltered:baseSize": (
        "int", True, 0, None,
        "Width in texels of the first (sharpest, widest) prefiltered level, a power of two; 0 when "
        "there is no file."),
})

BRDF = dict(_COMMON, **{
    "sgbake:brdf:model": (
        "token", True, "diffuse", ["diffuse", "ggx", "blinnPhong", "ward", "merl"],
        "BRDF model the lobe table was fitted to. diffuse: no specular lobes and no file; the "
        "runtime shades the material's diffuse term only."),
    "sgbake:brdf:file": (
        "asset", False, "", None,
        "EXR lobe table: J lobes per (cos theta_o, roughness) texel (docs/asset-contract.md). "
        "Empty for the diffuse model."),
    "sgbake:brdf:lobes": (
        "int", True, 0, None,
        "Number J of SG lobes per texel of sgbake:brdf:file; 0 for the diffuse model."),
})

VISIBILITY = dict(_COMMON, **{
    "sgbake:visibility:domain": (
        "token", True, "none", ["none", "vertex", "texel", "volume"],
        "Where the SSDF is sampled: none (nothing occludes the mesh, no file), vertex (one map per "
        "mesh point), texel (one map per lightmap texel of sgbake:visibility:uvSet) or volume "
        "(probes on a grid around the mesh)."),
    "sgbake:visibility:file": (
        "asset", False, "", None,
        "EXR of signed angular distances in radians (positive: visible), one equal-area "
        "octahedral map of sgbake:visibility:resolution texels square per sample. Empty for none."),
    "sgbake:visibility:samplesFile": (
        "asset", False, "", None,
        "NPZ of the sample positions and normals (float32, one row per sample) the SSDF was traced "
        "from; probes and texels are located through it. Empty for domain none."),
    "sgbake:visibility:resolution": (
        "int", True, 0, None,
        "Side in texels of each sample's stored octahedral SSDF tile (without gutter); equals the "
        "file's sgbake:storedResolution header. 0 for domain none."),
    "sgbake:visibility:samples": (
        "int", True, 0, None,
        "Number of samples in the file: the mesh's point count (vertex), texel count (texel) or probe "
        "count (volume); equals the file's sgbake:sampleCount header. 0 for none."),
    "sgbake:visibility:region": (
        "int", True, -1, None,
        "Texel domain, a lightmap atlas shared by several meshes: this mesh's region in the file "
        "(its rectangle and lightmap UVs are row region of the samples file's region_rects, "
        "region_uvs and region_faces; primvars:sgbake:st already points into it). -1: the file is "
        "this mesh's alone."),
    "sgbake:visibility:uvSet": (
        "token", True, "st", None,
        "Name of the texture-coordinate primvar the texel domain is laid out in."),
    "sgbake:visibility:reason": (
        "string", True, "", None,
        "Why the domain is what it is (for example 'unoccluded: nothing blocks any direction above "
        "the horizon'), written by the planner for people reading the asset."),
    "sgbake:visibility:sceneFile": (
        "asset", False, "", None,
        "A dynamic prim only: the static scene's probe-volume SSDF (world frame), from which its points "
        "read the occlusion by static geometry, with the horizon's share divided out (its own file holds "
        "the self-occlusion). Empty for static prims."),
    "sgbake:visibility:sceneSamplesFile": (
        "asset", False, "", None,
        "The samples file (probe positions) of sgbake:visibility:sceneFile; empty for static prims."),
    "sgbake:visibility:space": (
        "token", True, "world", ["world", "local"],
        "Frame of the SSDF's directions: world (the whole static scene occludes, directions in the "
        "world frame at bake time) or local (a dynamic rigid prim's self-occlusion, baked from its own "
        "geometry in its local frame: rotate world directions into the prim's frame before the lookup)."),
})

OCCLUDER = dict(_COMMON, **{
    "sgbake:occluder:spheres": (
        "float4[]", False, [], None,
        "Spheres standing in for the prim's geometry as a dynamic occluder: centre xyz and radius w, "
        "in the prim's local space (the space of its points), in stage units; for a skinned mesh "
        "(sgbake:occluder:joints authored), in its skeleton's space at the bind pose. The runtime moves "
        "them with the prim's transform (or their joint's skinning transform and the skeleton's) every frame."),
    "sgbake:occluder:count": (
        "int", True, 0, None,
        "Number of spheres in sgbake:occluder:spheres."),
    "sgbake:occluder:method": (
        "token", True, "", None,
        "Fitting method that produced the spheres (docs/occluder-fitting.md)."),
    "sgbake:occluder:fitError": (
        "float", True, -1.0, None,
        "Mean visibility error of the spheres against rays of the true geometry, "
        "|integral of G V_spheres - integral of G V_mesh| / integral of G over lobes of sharpness "
        "1..1000 aimed at the prim from points around it (docs/occluder-fitting.md); -1 when unknown."),
    "sgbake:occluder:fitErrorP95": (
        "float", True, -1.0, None,
        "95th percentile of the same visibility error; -1 when unknown."),
    "sgbake:occluder:joints": (
        "int[]", False, [], None,
        "For a skinned mesh: the index (into the skeleton's joint order) of the joint each sphere "
        "follows; empty when every sphere moves with the prim itself."),
    "sgbake:occluder:source": (
        "asset", False, "", None,
        "The mesh file the spheres were fitted to, relative to the layer; empty when fitted to the "
        "prim's own points."),
})

#: schema name -> (prim type it applies to, property table, one-line doc)
SCHEMAS = {
    "SgbakeEnvironmentAPI": ("DomeLight", ENVIRONMENT,
                             "SG lighting lobes and the prefiltered lighting chain of a DomeLight."),
    "SgbakeBrdfAPI": ("Material", BRDF,
                      "The SG lobe table a Material's specular term is shaded with."),
    "SgbakeVisibilityAPI": ("Mesh", VISIBILITY,
                            "The SSDF visibility baked for a Mesh."),
    "SgbakeOccluderAPI": ("Xformable", OCCLUDER,
                          "Sphere set standing in for a prim that moves, as a dynamic occluder."),
}

# Property names, for code that reads or writes them: a name is spelt once, in the tables above,
# and these constants are checked against them (tests/usd/test_schemas.py), so a typo is an
# import-time NameError, not a silently missing attribute.
VERSION = "sgbake:formatVersion"
INPUT_HASH = "sgbake:inputHash"
LOBES_AXIS = "sgbake:lobes:axis"
LOBES_SHARPNESS = "sgbake:lobes:sharpness"
LOBES_AMPLITUDE = "sgbake:lobes:amplitude"
LOBES_FIT_ERROR = "sgbake:lobes:fitError"
PREFILTERED_FILE = "sgbake:prefiltered:file"
PREFILTERED_SHARPNESS = "sgbake:prefiltered:sharpness"
PREFILTERED_LAYOUT = "sgbake:prefiltered:layout"
PREFILTERED_BASE_SIZE = "sgbake:prefiltered:baseSize"
BRDF_MODEL = "sgbake:brdf:model"
BRDF_FILE = "sgbake:brdf:file"
BRDF_LOBES = "sgbake:brdf:lobes"
VISIBILITY_DOMAIN = "sgbake:visibility:domain"
VISIBILITY_FILE = "sgbake:visibility:file"
VISIBILITY_SAMPLES_FILE = "sgbake:visibility:samplesFile"
VISIBILITY_RESOLUTION = "sgbake:visibility:resolution"
VISIBILITY_SAMPLES = "sgbake:visibility:samples"
VISIBILITY_UV_SET = "sgbake:visibility:uvSet"
VISIBILITY_REGION = "sgbake:visibility:region"
VISIBILITY_REASON = "sgbake:visibility:reason"
VISIBILITY_SPACE = "sgbake:visibility:space"
VISIBILITY_SCENE_FILE = "sgbake:visibility:sceneFile"
VISIBILITY_SCENE_SAMPLES_FILE = "sgbake:visibility:sceneSamplesFile"
OCCLUDER_SPHERES = "sgbake:occluder:spheres"
OCCLUDER_COUNT = "sgbake:occluder:count"
OCCLUDER_METHOD = "sgbake:occluder:method"
OCCLUDER_FIT_ERROR = "sgbake:occluder:fitError"
OCCLUDER_FIT_ERROR_P95 = "sgbake:occluder:fitErrorP95"
OCCLUDER_JOINTS = "sgbake:occluder:joints"
OCCLUDER_SOURCE = "sgbake:occluder:source"
#: The texel domain's lightmap UVs as an indexed faceVarying texCoord2f[] primvar on the mesh
#: (sgbake.export.primvar writes it; sgbake:visibility:uvSet then names it), read by any DCC.
LIGHTMAP_PRIMVAR = "primvars:sgbake:st"
#: Input attribute a user authors (not part of a schema): a prim with ``sgbake:dynamic = true``
#: moves or deforms, and so do its descendants; the bake gives it occluder spheres.
DYNAMIC = "sgbake:dynamic"
#: Names a user authors on the input scene (no schema carries them).
USER_INPUTS = (DYNAMIC,)


def fallback(name: str):
    """The fallback of the property ``name`` (the value a reader assumes when it is not authored)."""
    for _, props, _ in SCHEMAS.values():
        if name in props:
            return props[name][2]
    raise KeyError(name)
