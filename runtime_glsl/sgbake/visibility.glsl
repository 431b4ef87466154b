// sgbake/visibility.glsl — SSDF lookups per domain and the visible fraction of an SG lobe;
// float32 twins of sgbake/visibility/runtime.py (same names in snake_case).
//
// use:   #include "sgbake/visibility.glsl"
//        SgSsdfLayout L = SgSsdfLayout(tileSize, gutter, storedResolution, tilesPerRow, dequantize);
//        float d = sgSsdfVertex(atlas, L, ivec3(id0, id1, id2), barycentrics, axis);  // vertex
//        float d = sgSsdfTexel(atlas, L, lightmapSize, lightmapUv, axis);           // texel
//        float d = sgSsdfVolume(atlas, L, dims, boxLower, boxUpper, position, axis); // volume
//        float v = sgSsdfVertexVisibleFraction(atlas, L, ids, barycentrics, normal, axis, sharpness);
//        (and sgSsdfTexelVisibleFraction, sgSsdfVolumeVisibleFraction): ∫ G V / ∫ G of a
//        normalized lobe, broad lobes over SGBAKE_SSDF_TAPS taps; sgSsdfVisibleFraction(sharpness,
//        d) is the one-direction estimate from a distance d (narrow lobes)
//        vec4 p = sgSsdfVertexVisiblePart(...same arguments...);  // (and Texel, Volume): xyz the
//        mean direction of the lobe's visible part, w the visible fraction (bent lookup)
// options: SGBAKE_SSDF_TAPS (the quality tier's: 8 FAST, 32 DEFAULT, 64 REFERENCE; sgbake/quality.glsl),
//        SGBAKE_SSDF_TAP_SHARPNESS (50.0), SGBAKE_SSDF_GRADIENT_STEP (0.1), defined before the include,
//        trade accuracy for fetches (Python: lobe_visible_fraction's taps, tap_sharpness).
// Profiles: GLSL 330 core, 450 core, ES 300 (texelFetch only; no buffers).
//
// Asset layout (sgbake/visibility/asset.py, the EXR header of an `sgbake ssdf` asset): sample s
// owns the tile at column s % tilesPerRow, row s / tilesPerRow of the atlas, tileSize =
// storedResolution + 2 gutter texels square; inner texel (i, j) is the equal-area octahedral
// texel centre ((i + 0.5)/Rs, (j + 0.5)/Rs); gutters repeat texels across the octahedral fold.
// The atlas holds code / (2^bits - 1) (an R8 or R16 UNORM texture, or float), and
// d = value * dequantize.x + dequantize.y radians (sgbake:dequantize in the header).
//
// The signed distance is interpolated bilinearly inside a tile, then across the samples around
// the shading point (the triangle's three vertices, four lightmap texels, eight probes): the
// point of an SSDF is that distances interpolate where binary visibility would ghost
// (Wang et al. 2009). The visible fraction is T(eta, d) = sgHalfspaceFraction (sgbake/sg.glsl)
// at the axis for narrow lobes, averaged over taps of the lobe for broad ones.
// Float32 parity with the Python twins on Mesa llvmpipe: distances within 2e-5 rad (measured
// 3e-6), visible fractions within 5e-4 (measured 7e-6) (tests/visibility/test_glsl.py).
#ifndef SGBAKE_VISIBILITY_GLSL
#define SGBAKE_VISIBILITY_GLSL

#include "sgbake/quality.glsl"
#include "sgbake/sg.glsl"
#include "sgbake/sphere.glsl"

struct SgSsdfLayout {
    int tileSize;          // storedResolution + 2 gutter
    int gutter;
    int storedResolution;
    int tilesPerRow;
    vec2 dequantize;       // d = value * dequantize.x + dequantize.y
};

// One texel of a tile, dequantized (radians); (x, y) in tile texels, already clamped.
float sgSsdfFetch(sampler2D atlas, SgSsdfLayout tiles, int tile, int x, int y) {
    int col = tile - (tile / tiles.tilesPerRow) * tiles.tilesPerRow;
    int row = tile / tiles.tilesPerRow;
    ivec2 p = ivec2(col * tiles.tileSize + x, row * tiles.tileSize + y);
    return texelFetch(atlas, p, 0).r * tiles.dequantize.x + tiles.dequantize.y;
}

// Where a direction falls in every tile: its bilinear footprint over the octahedral texel
// centres, x = u Rs - 0.5 + gutter (the gutter keeps both taps inside the tile). The same for all
// tiles, so the domain functions compute it once per direction and read every sample's tile with
// it (3 vertices, 4 lightmap texels, 8 probes), not once per tile.
struct SgSsdfFootprint {
    ivec2 i0;   // lower texel, tile-local
    ivec2 i1;   // upper texel
    vec2 f;     // bilinear weights
};

SgSsdfFootprint sgSsdfFootprint(SgSsdfLayout tiles, vec3 axis) {
    vec2 uv = sgDirectionToOctahedral(axis);
    vec2 x = uv * float(tiles.storedResolution) - 0.5 + float(tiles.gutter);
    vec2 x0f = floor(x);
    int last = tiles.tileSize - 1;
    SgSsdfFootprint fp;
    fp.f = x - x0f;
    fp.i0 = clamp(ivec2(x0f), ivec2(0), ivec2(last));
    fp.i1 = clamp(fp.i0 + 1, ivec2(0), ivec2(last));
    return fp;
}

// Signed distance of one sample's tile at a footprint: four texelFetch about the tile's origin,
// bilinear, dequantized once (d = value * x + y is linear, so after the blend it is the same to
// rounding).
float sgSsdfLookupAt(sampler2D atlas, SgSsdfLayout tiles, int tile, SgSsdfFootprint fp) {
    int row = tile / tiles.tilesPerRow;
    ivec2 o = ivec2(tile - row * tiles.tilesPerRow, row) * tiles.tileSize;
    float a = mix(texelFetch(atlas, o + fp.i0, 0).r, texelFetch(atlas, o + ivec2(fp.i1.x, fp.i0.y), 0).r, fp.f.x);
    float b = mix(texelFetch(atlas, o + ivec2(fp.i0.x, fp.i1.y), 0).r, texelFetch(atlas, o + fp.i1, 0).r, fp.f.x);
    return mix(a, b, fp.f.y) * tiles.dequantize.x + tiles.dequantize.y;
}

// Signed distance of one sample's tile at a direction (bilinear over the octahedral texel centres).
float sgSsdfLookup(sampler2D atlas, SgSsdfLayout tiles, int tile, vec3 axis) {
    return sgSsdfLookupAt(atlas, tiles, tile, sgSsdfFootprint(tiles, axis));
}

// Vertex domain: the signed distances of the triangle's three vertices (flat ids), interpolated
// with the barycentrics of the shading point.
float sgSsdfVertex(sampler2D atlas, SgSsdfLayout tiles, ivec3 ids, vec3 barycentrics, vec3 axis) {
    SgSsdfFootprint fp = sgSsdfFootprint(tiles, axis);
    return barycentrics.x * sgSsdfLookupAt(atlas, tiles, ids.x, fp)
         + barycentrics.y * sgSsdfLookupAt(atlas, tiles, ids.y, fp)
         + barycentrics.z * sgSsdfLookupAt(atlas, tiles, ids.z, fp);
}

// Texel domain: bilinear over the four lightmap texels around uv (texel centres at
// (k + 0.5) / size; sample index y * width + x, row 0 at v = 0), clamped at the lightmap edge.
float sgSsdfTexel(sampler2D atlas, SgSsdfLayout tiles, ivec2 lightmapSize, vec2 lightmapUv, vec3 axis) {
    vec2 x = lightmapUv * vec2(lightmapSize) - 0.5;
    vec2 x0f = floor(x);
    vec2 f = clamp(x - x0f, 0.0, 1.0);
    ivec2 i0 = clamp(ivec2(x0f), ivec2(0), lightmapSize - 1);
    ivec2 i1 = clamp(ivec2(x0f) + 1, ivec2(0), lightmapSize - 1);
    SgSsdfFootprint fp = sgSsdfFootprint(tiles, axis);
    float a = mix(sgSsdfLookupAt(atlas, tiles, i0.y * lightmapSize.x + i0.x, fp),
                  sgSsdfLookupAt(atlas, tiles, i0.y * lightmapSize.x + i1.x, fp), f.x);
    float b = mix(sgSsdfLookupAt(atlas, tiles, i1.y * lightmapSize.x + i0.x, fp),
                  sgSsdfLookupAt(atlas, tiles, i1.y * lightmapSize.x + i1.x, fp), f.x);
    return mix(a, b, f.y);
}

// Volume domain: trilinear over the eight probes around a position (probes on the grid nodes of
// the box, index ix + nx (iy + ny iz)); positions outside the box clamp to it.
float sgSsdfVolume(sampler2D atlas, SgSsdfLayout tiles, ivec3 dims, vec3 boxLower, vec3 boxUpper,
                   vec3 position, vec3 axis) {
    vec3 extent = max(boxUpper - boxLower, vec3(1e-30));
    vec3 g = clamp((position - boxLower) / extent * vec3(dims - 1), vec3(0.0), vec3(dims - 1));
    ivec3 i0 = min(ivec3(floor(g)), max(dims - 2, ivec3(0)));
    vec3 f = g - vec3(i0);
    SgSsdfFootprint fp = sgSsdfFootprint(tiles, axis);
    float d = 0.0;
    for (int c = 0; c < 8; ++c) {
        ivec3 off = ivec3(c & 1, (c >> 1) & 1, (c >> 2) & 1);
        ivec3 i = min(i0 + off, dims - 1);
        vec3 w3 = mix(vec3(1.0) - f, f, vec3(off));
        float w = w3.x * w3.y * w3.z;
        d += w * sgSsdfLookupAt(atlas, tiles, i.x + dims.x * (i.y + dims.y * i.z), fp);
    }
    return d;
}

// The shading point's own horizon joined to a volume's distance: min(d, asin(n . axis)), the
// signed distance of the intersection of the two visible sets. asin is written as atan: Mesa's
// float32 asin is off by up to 4e-4 rad, its atan by about 1e-6 (measured on llvmpipe).
float sgSsdfWithHorizon(float d, vec3 normal, vec3 axis) {
    float c = clamp(dot(normal, axis), -1.0, 1.0);
    return min(d, atan(c, sqrt(max(1.0 - c * c, 0.0))));
}

// ∫ G V / ∫ G of a normalized lobe (axis, sharpness) whose SSDF at its axis is d: the
// single-direction estimate, right for narrow lobes (sharpness >= SGBAKE_SSDF_TAP_SHARPNESS). For
// any lobe prefer sgSsdfVertexVisibleFraction / sgSsdfTexelVisibleFraction /
// sgSsdfVolumeVisibleFraction, which integrate broad lobes over taps.
float sgSsdfVisibleFraction(float sharpness, float d) {
    return sgHalfspaceFraction(sharpness, d);
}

// Broad lobes (sharpness below SGBAKE_SSDF_TAP_SHARPNESS) read the SSDF at SGBAKE_SSDF_TAPS
// equal-weight directions of the lobe and average sgHalfspaceFraction(TAPS * sharpness, d_k):
// one great circle cannot follow the boundary across a broad lobe (measured on the scenes of
// benchmarks/visibility.py, sharpness 2..20: mean error 0.043 -> 0.012 and 0.028 -> 0.007;
// docs/visibility.md). With the shading normal the exact horizon is taken out of the quadrature.
// Twins: sgbake.visibility.runtime.lobe_visible_fraction, lobe_taps.
// SGBAKE_SSDF_TAPS: the quality tier's default (sgbake/quality.glsl, included above).
#ifndef SGBAKE_SSDF_TAP_SHARPNESS
#define SGBAKE_SSDF_TAP_SHARPNESS 50.0
#endif
// Angle (radians) of the two extra SSDF reads that give a narrow lobe's distance gradient in
// the sgSsdf*VisiblePart functions (forward differences; about half a texel of an Rs 16 map).
#ifndef SGBAKE_SSDF_GRADIENT_STEP
#define SGBAKE_SSDF_GRADIENT_STEP 0.1
#endif

// The basis (t, b) of a lobe's axis that the taps and the gradient reads use:
// sgOrthonormalBasis of sphere.glsl (the name the visibility tests call).
void sgSsdfBasis(vec3 axis, out vec3 t, out vec3 b) {
    sgOrthonormalBasis(axis, t, b);
}

// Tap i of count: polar quantile xi = (i + 0.5) / count of the lobe's density
// (1 - cos theta = -log1p(xi expm1(-2 eta)) / eta), golden-angle azimuth about the Duff et al.
// 2017 basis of the axis (sgbake.sphere.orthonormal_basis).
// What the taps of one lobe share: its axis, basis and sharpness, and expm1(-2 eta). Built once
// per lobe, outside the tap loop (the loop reads it SGBAKE_SSDF_TAPS times).
struct SgSsdfLobeFrame {
    vec3 axis;
    vec3 t;
    vec3 b;
    float eta;
    float em;   // expm1(-2 eta)
};

SgSsdfLobeFrame sgSsdfLobeFrame(vec3 axis, float sharpness) {
    SgSsdfLobeFrame f;
    f.axis = axis;
    f.eta = max(sharpness, 1e-6);
    f.em = sgExpm1(-2.0 * f.eta);
    sgSsdfBasis(axis, f.t, f.b);
    return f;
}

vec3 sgSsdfLobeTapIn(SgSsdfLobeFrame f, int i, int count) {
    float xi = (float(i) + 0.5) / float(count);
    float omc = clamp(-sgLog1p(xi * f.em) / f.eta, 0.0, 2.0);
    float sinT = sqrt(max(omc * (2.0 - omc), 0.0));
    float phi = SGBAKE_TWO_PI * fract(float(i) * 0.618033988749895);
    return sinT * (cos(phi) * f.t + sin(phi) * f.b) + (1.0 - omc) * f.axis;
}

vec3 sgSsdfLobeTap(vec3 axis, float sharpness, int i, int count) {
    return sgSsdfLobeTapIn(sgSsdfLobeFrame(axis, sharpness), i, count);
}

// The mean direction of a narrow lobe's visible part in the great-circle model: the boundary
// at distance d from the axis, d's gradient (gt, gb) in the axis's basis (t, b) pointing away
// from the occluder. In the lobe's tangent plane (a Gaussian of variance 1/eta) the visible
// half-plane's centroid lies sigma phi(z) / Phi(z) along the gradient, z = d / sigma (the mean
// of a normal truncated below -d); phi / Phi = sqrt(2 / pi) / erfcx(-z / sqrt 2) (sgErfcx of
// sg.glsl), so no underflow at deep occlusion. The turn is clamped to pi/2 and scaled down by |gradient| below 1 (an SSDF is a
// distance: |grad d| = 1 except where it saturates). Twin: sgbake.visibility.runtime.bend_axis.
vec3 sgSsdfBend(vec3 axis, float sharpness, float d, float gt, float gb, vec3 t, vec3 b) {
    float g = sqrt(gt * gt + gb * gb);
    if (g < 1e-4) return axis;
    float sigma = inversesqrt(max(sharpness, 1e-6));
    float z = clamp(d, -0.5 * SGBAKE_PI, 0.5 * SGBAKE_PI) / sigma;
    // phi / Phi, zero where it is below 7e-9 (z >= 6; also keeps sgErfcx's argument above -4.3)
    float lambda = z < 6.0 ? 0.79788456080286536 / sgErfcx(-z * 0.70710678118654752) : 0.0;
    float turn = min(sigma * lambda, 0.5 * SGBAKE_PI) * min(g, 1.0);
    vec3 towards = (gt * t + gb * b) / g;
    return normalize(cos(turn) * axis + sin(turn) * towards);
}

// asin(n . w), written as atan (see sgSsdfWithHorizon).
float sgSsdfHorizon(vec3 normal, vec3 w) {
    float c = clamp(dot(normal, w), -1.0, 1.0);
    return atan(c, sqrt(max(1.0 - c * c, 0.0)));
}

// The broad-lobe estimate from the taps' mean fractions: with a normal, the horizon, known exactly,
// is taken out of the quadrature, T(eta, H(axis)) + mean T(d_k) - mean T(H(w_k)), clamped to
// [0, T(eta, H(axis))]; a zero normal (none known) keeps the plain mean.
float sgSsdfTapsCombine(float sharpness, float meanTaps, float meanHorizonTaps, vec3 normal, vec3 axis) {
    if (dot(normal, normal) <= 0.25) return meanTaps;
    float horizon = sgHalfspaceFraction(sharpness, sgSsdfHorizon(normal, axis));
    return clamp(horizon + meanTaps - meanHorizonTaps, 0.0, horizon);
}

// The visible part of a lobe, for looking the light up where the lobe is not occluded (bent
// lookup, docs/runtime.md): xyz the unit mean direction of the visible part, w its fraction
// ∫ G V / ∫ G (the same number as the sgSsdf*VisibleFraction functions, which are these
// functions' .w). Narrow lobes: sgSsdfBend from the distance and its gradient (two more SSDF reads
// SGBAKE_SSDF_GRADIENT_STEP away along the axis's basis); broad lobes: the taps' directions
// weighted by their own visible fractions (no extra reads). A lobe with nothing visible keeps its
// axis. Twins: sgbake.visibility.runtime.lobe_visible_part and the ssdf_*_visible_part functions.
vec3 sgSsdfStep(vec3 axis, vec3 tangent) {
    return cos(SGBAKE_SSDF_GRADIENT_STEP) * axis + sin(SGBAKE_SSDF_GRADIENT_STEP) * tangent;
}

// A narrow lobe's visible part from its distance d and the two reads dt, db one gradient step
// along the basis (t, b).
vec4 sgSsdfNarrowPart(vec3 axis, float sharpness, float d, float dt, float db, vec3 t, vec3 b) {
    float h = SGBAKE_SSDF_GRADIENT_STEP;
    return vec4(sgSsdfBend(axis, sharpness, d, (dt - d) / h, (db - d) / h, t, b),
                sgHalfspaceFraction(sharpness, d));
}

// A broad lobe's taps, accumulated one at a time: fractions, horizon fractions and the
// fraction-weighted directions.
struct SgSsdfTaps {
    float sum;
    float sumH;
    vec3 mean;
};

// One tap: its fraction T(sub, d) and its horizon's T(sub, asin(n.w)), whose sine is n.w itself
// (no angle taken); `sub` holds the sub-lobe sharpness's share of T (sgHalfspace, once per lobe).
void sgSsdfAddTap(inout SgSsdfTaps acc, vec3 w, float d, SgHalfspace sub, vec3 normal) {
    float f = sgHalfspaceFractionSin(sub, sin(clamp(d, -0.5 * SGBAKE_PI, 0.5 * SGBAKE_PI)));
    acc.sum += f;
    acc.mean += f * w;
    acc.sumH += sgHalfspaceFractionSin(sub, clamp(dot(normal, w), -1.0, 1.0));
}

vec4 sgSsdfBroadPart(SgSsdfTaps acc, float sharpness, vec3 normal, vec3 axis) {
    float inv = 1.0 / float(SGBAKE_SSDF_TAPS);
    float len = length(acc.mean);
    return vec4(len > 1e-6 ? acc.mean / len : axis,
                sgSsdfTapsCombine(sharpness, acc.sum * inv, acc.sumH * inv, normal, axis));
}

// Vertex domain: the visible part at a point of a triangle with shading normal `normal`
// (barycentric SSDF at every read).
vec4 sgSsdfVertexVisiblePart(sampler2D atlas, SgSsdfLayout tiles, ivec3 ids, vec3 barycentrics,
                             vec3 normal, vec3 axis, float sharpness) {
    if (sharpness >= SGBAKE_SSDF_TAP_SHARPNESS) {
        vec3 t, b;
        sgSsdfBasis(axis, t, b);
        return sgSsdfNarrowPart(axis, sharpness, sgSsdfVertex(atlas, tiles, ids, barycentrics, axis),
                                sgSsdfVertex(atlas, tiles, ids, barycentrics, sgSsdfStep(axis, t)),
                                sgSsdfVertex(atlas, tiles, ids, barycentrics, sgSsdfStep(axis, b)), t, b);
    }
    SgHalfspace sub = sgHalfspace(float(SGBAKE_SSDF_TAPS) * sharpness);
    SgSsdfTaps acc = SgSsdfTaps(0.0, 0.0, vec3(0.0));
    SgSsdfLobeFrame lobe = sgSsdfLobeFrame(axis, sharpness);
    for (int i = 0; i < SGBAKE_SSDF_TAPS; ++i) {
        vec3 w = sgSsdfLobeTapIn(lobe, i, SGBAKE_SSDF_TAPS);
        sgSsdfAddTap(acc, w, sgSsdfVertex(atlas, tiles, ids, barycentrics, w), sub, normal);
    }
    return sgSsdfBroadPart(acc, sharpness, normal, axis);
}

// Texel domain: the visible part at lightmap coordinates with shading normal `normal`.
vec4 sgSsdfTexelVisiblePart(sampler2D atlas, SgSsdfLayout tiles, ivec2 lightmapSize, vec2 lightmapUv,
                            vec3 normal, vec3 axis, float sharpness) {
    if (sharpness >= SGBAKE_SSDF_TAP_SHARPNESS) {
        vec3 t, b;
        sgSsdfBasis(axis, t, b);
        return sgSsdfNarrowPart(axis, sharpness, sgSsdfTexel(atlas, tiles, lightmapSize, lightmapUv, axis),
                                sgSsdfTexel(atlas, tiles, lightmapSize, lightmapUv, sgSsdfStep(axis, t)),
                                sgSsdfTexel(atlas, tiles, lightmapSize, lightmapUv, sgSsdfStep(axis, b)), t, b);
    }
    SgHalfspace sub = sgHalfspace(float(SGBAKE_SSDF_TAPS) * sharpness);
    SgSsdfTaps acc = SgSsdfTaps(0.0, 0.0, vec3(0.0));
    SgSsdfLobeFrame lobe = sgSsdfLobeFrame(axis, sharpness);
    for (int i = 0; i < SGBAKE_SSDF_TAPS; ++i) {
        vec3 w = sgSsdfLobeTapIn(lobe, i, SGBAKE_SSDF_TAPS);
        sgSsdfAddTap(acc, w, sgSsdfTexel(atlas, tiles, lightmapSize, lightmapUv, w), sub, normal);
    }
    return sgSsdfBroadPart(acc, sharpness, normal, axis);
}

// Volume domain: the visible part at a point with normal `normal` (its horizon joins every
// direction read).
float sgSsdfVolumeRead(sampler2D atlas, SgSsdfLayout tiles, ivec3 dims, vec3 boxLower, vec3 boxUpper,
                       vec3 position, vec3 normal, vec3 w) {
    return sgSsdfWithHorizon(sgSsdfVolume(atlas, tiles, dims, boxLower, boxUpper, position, w), normal, w);
}

vec4 sgSsdfVolumeVisiblePart(sampler2D atlas, SgSsdfLayout tiles, ivec3 dims, vec3 boxLower, vec3 boxUpper,
                             vec3 position, vec3 normal, vec3 axis, float sharpness) {
    if (sharpness >= SGBAKE_SSDF_TAP_SHARPNESS) {
        vec3 t, b;
        sgSsdfBasis(axis, t, b);
        return sgSsdfNarrowPart(
            axis, sharpness, sgSsdfVolumeRead(atlas, tiles, dims, boxLower, boxUpper, position, normal, axis),
            sgSsdfVolumeRead(atlas, tiles, dims, boxLower, boxUpper, position, normal, sgSsdfStep(axis, t)),
            sgSsdfVolumeRead(atlas, tiles, dims, boxLower, boxUpper, position, normal, sgSsdfStep(axis, b)), t, b);
    }
    SgHalfspace sub = sgHalfspace(float(SGBAKE_SSDF_TAPS) * sharpness);
    SgSsdfTaps acc = SgSsdfTaps(0.0, 0.0, vec3(0.0));
    SgSsdfLobeFrame lobe = sgSsdfLobeFrame(axis, sharpness);
    for (int i = 0; i < SGBAKE_SSDF_TAPS; ++i) {
        vec3 w = sgSsdfLobeTapIn(lobe, i, SGBAKE_SSDF_TAPS);
        sgSsdfAddTap(acc, w, sgSsdfVolumeRead(atlas, tiles, dims, boxLower, boxUpper, position, normal, w), sub,
                     normal);
    }
    return sgSsdfBroadPart(acc, sharpness, normal, axis);
}

// ∫ G V / ∫ G per domain: the visible parts' fractions (a compiler drops the unused direction,
// and with it the narrow lobes' two gradient reads).
float sgSsdfVertexVisibleFraction(sampler2D atlas, SgSsdfLayout tiles, ivec3 ids, vec3 barycentrics,
                                  vec3 normal, vec3 axis, float sharpness) {
    return sgSsdfVertexVisiblePart(atlas, tiles, ids, barycentrics, normal, axis, sharpness).w;
}

float sgSsdfTexelVisibleFraction(sampler2D atlas, SgSsdfLayout tiles, ivec2 lightmapSize, vec2 lightmapUv,
                                 vec3 normal, vec3 axis, float sharpness) {
    return sgSsdfTexelVisiblePart(atlas, tiles, lightmapSize, lightmapUv, normal, axis, sharpness).w;
}

float sgSsdfVolumeVisibleFraction(sampler2D atlas, SgSsdfLayout tiles, ivec3 dims, vec3 boxLower, vec3 boxUpper,
                                  vec3 position, vec3 normal, vec3 axis, float sharpness) {
    return sgSsdfVolumeVisiblePart(atlas, tiles, dims, boxLower, boxUpper, position, normal, axis, sharpness).w;
}

// A moving receiver's share of its lobe that the static scene leaves visible (decision 091 of
// docs/decisions): the static scene's probe volume read with the receiver's horizon, divided by
// the horizon's own fraction T(sharpness, asin(n . axis)), because the receiver's own local-frame
// SSDF, which this multiplies, holds the horizon already. 1 where the horizon alone leaves under
// 1e-6 of the lobe (there the self term is ~0). Twin: sgbake.visibility.runtime.scene_share.
// Measured on moving rigid receivers against rays of the posed scene: 0.021 mean, 0.083 p95.
float sgSsdfSceneShare(float sceneFraction, vec3 normal, vec3 axis, float sharpness) {
    float horizon = sgHalfspaceFraction(sharpness, asin(clamp(dot(normal, axis), -1.0, 1.0)));
    return horizon > 1e-6 ? clamp(sceneFraction / horizon, 0.0, 1.0) : 1.0;
}

#endif // SGBAKE_VISIBILITY_GLSL
