// sgbake/visibility.glsl — SSDF lookups per domain and the visible fraction of an SG lobe;
// float32 twins of sgbake/visibility/runtime.py (same names in snake_case).
//
// use:   #include "sgbake/visibility.glsl"
//        SgSsdfLayout L = SgSsdfLayout(tileSize, gutter, storedResolution, tilesPerRow, dequantize);
//        float d = sgSsdfVertex(atlas, L, ivec3(id0, id1, id2), barycentrics, axis);  // vertex
//        float d = sgSsdfTexel(atlas, L, lightmapSize, lightmapUv, axis);           // texel
//        float d = sgSsdfVolume(atlas, L, dims, boxLower, boxUpper, position, axis); // volume
//        float v = sgSsdfVisibleFraction(sharpness, d);   // ∫ G V / ∫ G of a normalized lobe
// options: none. Profiles: GLSL 330 core, 450 core, ES 300 (texelFetch only; no buffers).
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
// (Wang et al. 2009). The visible fraction is T(eta, d) = sgHalfspaceFraction (sgbake/sg.glsl).
// Float32 parity with the Python twins on Mesa llvmpipe: distances within 2e-5 rad (measured
// 3e-6), visible fractions within 5e-4 (measured 7e-6) (tests/visibility/test_glsl.py).
#ifndef SGBAKE_VISIBILITY_GLSL
#define SGBAKE_VISIBILITY_GLSL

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

// Signed distance of one sample's tile at a direction: bilinear over the octahedral texel
// centres, x = u Rs - 0.5 + gutter (the gutter keeps both taps inside the tile).
float sgSsdfLookup(sampler2D atlas, SgSsdfLayout tiles, int tile, vec3 axis) {
    vec2 uv = sgDirectionToOctahedral(axis);
    vec2 x = uv * float(tiles.storedResolution) - 0.5 + float(tiles.gutter);
    vec2 x0f = floor(x);
    vec2 f = x - x0f;
    int last = tiles.tileSize - 1;
    ivec2 i0 = clamp(ivec2(x0f), ivec2(0), ivec2(last));
    ivec2 i1 = clamp(i0 + 1, ivec2(0), ivec2(last));
    float a = mix(sgSsdfFetch(atlas, tiles, tile, i0.x, i0.y), sgSsdfFetch(atlas, tiles, tile, i1.x, i0.y), f.x);
    float b = mix(sgSsdfFetch(atlas, tiles, tile, i0.x, i1.y), sgSsdfFetch(atlas, tiles, tile, i1.x, i1.y), f.x);
    return mix(a, b, f.y);
}

// Vertex domain: the signed distances of the triangle's three vertices (flat ids), interpolated
// with the barycentrics of the shading point.
float sgSsdfVertex(sampler2D atlas, SgSsdfLayout tiles, ivec3 ids, vec3 barycentrics, vec3 axis) {
    return barycentrics.x * sgSsdfLookup(atlas, tiles, ids.x, axis)
         + barycentrics.y * sgSsdfLookup(atlas, tiles, ids.y, axis)
         + barycentrics.z * sgSsdfLookup(atlas, tiles, ids.z, axis);
}

// Texel domain: bilinear over the four lightmap texels around uv (texel centres at
// (k + 0.5) / size; sample index y * width + x, row 0 at v = 0), clamped at the lightmap edge.
float sgSsdfTexel(sampler2D atlas, SgSsdfLayout tiles, ivec2 lightmapSize, vec2 lightmapUv, vec3 axis) {
    vec2 x = lightmapUv * vec2(lightmapSize) - 0.5;
    vec2 x0f = floor(x);
    vec2 f = clamp(x - x0f, 0.0, 1.0);
    ivec2 i0 = clamp(ivec2(x0f), ivec2(0), lightmapSize - 1);
    ivec2 i1 = clamp(ivec2(x0f) + 1, ivec2(0), lightmapSize - 1);
    float a = mix(sgSsdfLookup(atlas, tiles, i0.y * lightmapSize.x + i0.x, axis),
                  sgSsdfLookup(atlas, tiles, i0.y * lightmapSize.x + i1.x, axis), f.x);
    float b = mix(sgSsdfLookup(atlas, tiles, i1.y * lightmapSize.x + i0.x, axis),
                  sgSsdfLookup(atlas, tiles, i1.y * lightmapSize.x + i1.x, axis), f.x);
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
    float d = 0.0;
    for (int c = 0; c < 8; ++c) {
        ivec3 off = ivec3(c & 1, (c >> 1) & 1, (c >> 2) & 1);
        ivec3 i = min(i0 + off, dims - 1);
        vec3 w3 = mix(vec3(1.0) - f, f, vec3(off));
        float w = w3.x * w3.y * w3.z;
        d += w * sgSsdfLookup(atlas, tiles, i.x + dims.x * (i.y + dims.y * i.z), axis);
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

// ∫ G V / ∫ G of a normalized lobe (axis, sharpness) whose SSDF at its axis is d.
float sgSsdfVisibleFraction(float sharpness, float d) {
    return sgHalfspaceFraction(sharpness, d);
}

#endif // SGBAKE_VISIBILITY_GLSL
