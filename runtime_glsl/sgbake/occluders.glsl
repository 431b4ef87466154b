// sgbake/occluders.glsl — visibility of an SG lobe against dynamic sphere-set occluders; float32
// twins of sgbake/occluders/visibility.py (same names in snake_case).
//
// use:   #include "sgbake/occluders.glsl"
//        // the application fills the block each frame: count in sgOccluderCount.x, world-space
//        // centre xyz and radius w per sphere
//        float v = sgOccluderVisibility(position, normal, axis, sharpness);
//        // v = ∫ G V_spheres / ∫ G of the unit lobe exp(sharpness (w.axis - 1)), in [0, 1];
//        // multiply with the static (SSDF) visibility, which includes the horizon
//        float b = sgOccluderCapBlockedFraction(axisAngle, halfAngle, sharpness);  // one cap
// options: SGBAKE_OCCLUDERS_MAX (64), spheres per draw, defined before the include; the host
// refuses more (sgbake.render.gl.occluder_block). The block's name, set and binding (default 4):
// SGBAKE_NAME_OCCLUDERS, SGBAKE_SET_OCCLUDERS, SGBAKE_BINDING_OCCLUDERS (sgbake/bindings.glsl).
// Profiles: GLSL 330 core, 450 core, ES 300, Vulkan (a std140 uniform block; no bitCount, which
// needs GLSL 4.00 / ES 3.10, so the popcount is written out).
//
// Method (docs/occluders.md, "Visibility against spheres"): a sphere seen from x blocks the cap
// of half-angle asin(r / |c - x|) about c - x (Iwasaki et al. 2012a, "Real-time rendering of
// dynamic scenes under all-frequency lighting using integral spherical Gaussian"). In the lobe's
// frame (t = 1 - cos theta about the axis, azimuth about sgOrthonormalBasis(axis)) each cap
// meets the circle t in one arc of known half-angle. One cap: circles wholly inside in closed form, the
// band its boundary crosses by 6 Gauss-Legendre nodes in s, u = exp(-eta t) = u2 + (u1 - u2)
// (1 - cos s) / 2. A union: 16 circles at equal shares of the lobe's energy, 64 sectors each
// (a uvec2 bit mask), caps OR-ed, so overlaps count once; each cap's own error on that grid is
// replaced by its exact integral where it is exposed (the share of its bits no other cap sets):
// blocked = U_grid + sum_k s_k (B_k - B_k,grid), clamped to [max_k B_k, min(1, sum_k B_k)].
// Culled: spheres wholly below the horizon plane (n.(c - x) <= -r; a zero normal culls nothing)
// and caps beyond the lobe's extent (eta (1 - cos(b - a)) > ln 1e4: at most 1e-4 of the energy).
//
// Bounds against the float64 oracle (sgbake/occluders/reference.py), sharpness 0.5..1e4: one
// sphere 4e-4, a 6-sphere limb 0.006, clusters of 2..64 spheres 0.014 (the Python twin's,
// tests/occluders/test_visibility.py). Float32 parity with the Python twin on Mesa llvmpipe
// (tests/glsl/test_parity_occluders.py): one cap <= 2e-5 absolute (measured 2e-6); a union can
// differ by whole sectors where a float32 arc end falls on the other side of a sector centre
// (1/1024 of the energy each, partly taken back by the exposed-share correction): <= 5e-3
// (measured 3.4e-4 at worst, 2e-7 on average over 8000 lobes). Finite and in [0, 1] for
// |c - x| and r up to 1e18 and sharpness 1e-4..1e6. Cost per lobe and kept sphere: 2 x 16 + 6
// + 1 atan (arcs in both passes, the cap's band, the centre's azimuth), 4 sqrt, 1 division per
// arc; a lobe with one kept sphere: 16 + 6 + 1 atan.
#ifndef SGBAKE_OCCLUDERS_GLSL
#define SGBAKE_OCCLUDERS_GLSL

#include "sgbake/bindings.glsl"
#include "sgbake/sg.glsl"
#include "sgbake/sphere.glsl"

#ifndef SGBAKE_OCCLUDERS_MAX
#define SGBAKE_OCCLUDERS_MAX 64
#endif

// Twins of RINGS, SECTORS (64: two words), CAP_NODES and CULL_EXPONENT in visibility.py.
#define SGBAKE_OCCLUDERS_RINGS 16
#define SGBAKE_OCCLUDERS_CAP_NODES 6
#define SGBAKE_OCCLUDERS_CULL 9.21034037

SGBAKE_LAYOUT_BLOCK(SGBAKE_SET_OCCLUDERS, SGBAKE_BINDING_OCCLUDERS) uniform SGBAKE_NAME_OCCLUDERS {
    ivec4 sgOccluderCount;                          // x: sphere count
    vec4 sgOccluderSpheres[SGBAKE_OCCLUDERS_MAX];   // world-space centre xyz, radius w
};

// Gauss-Legendre in s on [0, pi]: (1 - cos s_j) / 2 and weights (pi/4) w_j sin s_j, so that the
// weights integrate du / (u1 - u2) (visibility.py: CAP_S, CAP_W).
const float SG_OCCLUDER_HALF_VERS[6] = float[6](0.002810427, 0.069146250, 0.316946488,
                                                0.683053512, 0.930853750, 0.997189573);
const float SG_OCCLUDER_WEIGHT[6] = float[6](0.014246701, 0.143768980, 0.341984318,
                                             0.341984318, 0.143768980, 0.014246701);

// Half-angle of the arc of the circle 1 - cos(theta) = t inside a cap; va = 1 - cos a,
// vb = 1 - cos b, sb = sin b. The circle meets the cap where A + B cos(phi) >= 0, with
// A = cos b cos theta - cos a = va - vb - t + vb t (the versines keep the digits that cancel for
// small angles) and B = sin b sin theta: acos(-A / B) = atan(sqrt((B - A)(B + A)), -A), scaled
// by max(|A|, B) against underflow. atan, not acos or asin: llvmpipe's float32 acos errs by up
// to 1.6e-4 and asin by 3.9e-4 (atan: 3.3e-6).
float sgOccluderArcHalf(float t, float va, float vb, float sb) {
    float sinT = sqrt(max(t * (2.0 - t), 0.0));
    float a = va - vb - t + vb * t;
    float b = sb * sinT;
    if (a >= b) return SGBAKE_PI;
    if (a <= -b) return 0.0;
    float scale = max(abs(a), b);
    a /= scale;
    b /= scale;
    return atan(sqrt(max((b - a) * (b + a), 0.0)), -a);
}

// 1 - cos(b - a) from the versines and sines of a and b, and whether b > a (the axis lies
// outside the cap). No angles: an atan'd angle errs by ~3e-6 rad, which a lobe of sharpness 1e4
// on the cap's edge would show. cos(b - a) = cos a cos b + sin a sin b; near 1, sin^2 / (1 + cos)
// with sin(b - a) = sin b cos a - cos b sin a. Twin of _gap_versine.
float sgOccluderGapVersine(float va, float sa, float vb, float sb, out bool outside) {
    float ca = 1.0 - va;
    float cb = 1.0 - vb;
    float cg = ca * cb + sa * sb;
    float sg = sb * ca - cb * sa;
    outside = sg > 0.0 || cg < 0.0;
    return max(cg < 0.5 ? 1.0 - cg : sg * sg / (1.0 + cg), 0.0);
}

// Blocked fraction of a normalized lobe (sharpness eta) by one cap: half-angle a (1 - cos a =
// va, sin a = sa), centre at angle b from the axis (1 - cos b = vb, sin b = sb). Twin of
// _cap_blocked.
float sgOccluderCapBlocked(float va, float sa, float vb, float sb, float eta) {
    float norm = -sgExpm1(-2.0 * eta);
    bool outside;
    float t1 = sgOccluderGapVersine(va, sa, vb, sb, outside);  // the cap's nearest circle
    float t2 = min(va + vb - va * vb + sa * sb, 2.0);           // 1 - cos(b + a): its farthest
    float full = 0.0;
    if (!outside) full += -sgExpm1(-eta * t1) / norm;  // circles about the axis inside the cap
    if (sb * (1.0 - va) + (1.0 - vb) * sa < 0.0) {      // b + a > pi: about the antipode
        full += (exp(-eta * t2) - exp(-2.0 * eta)) / norm;
    }
    float gap = t2 - t1;
    if (gap <= 0.0) return clamp(full, 0.0, 1.0);
    float q = -sgExpm1(-eta * gap);
    float part = 0.0;
    for (int j = 0; j < SGBAKE_OCCLUDERS_CAP_NODES; ++j) {
        float t = clamp(t1 - sgLog1p(-q * SG_OCCLUDER_HALF_VERS[j]) / eta, t1, t2);
        part += SG_OCCLUDER_WEIGHT[j] * sgOccluderArcHalf(t, va, vb, sb);
    }
    float band = exp(-eta * t1) * q / norm * part / SGBAKE_PI;
    return clamp(full + band, 0.0, 1.0);
}

// Twin of cap_blocked_fraction: the part of a normalized SG inside a cap of half-angle halfAngle
// whose centre makes the angle axisAngle with the lobe axis.
float sgOccluderCapBlockedFraction(float axisAngle, float halfAngle, float sharpness) {
    float ha = sin(0.5 * halfAngle);
    float hb = sin(0.5 * axisAngle);
    return sgOccluderCapBlocked(2.0 * ha * ha, sin(halfAngle), 2.0 * hb * hb, sin(axisAngle),
                                max(sharpness, 1e-6));
}

// Bits [lo, hi) of a 32-bit word, 0 <= lo <= hi <= 32.
uint sgOccluderBits(int lo, int hi) {
    uint upTo = hi >= 32 ? 0xFFFFFFFFu : (1u << uint(hi)) - 1u;
    uint below = lo >= 32 ? 0xFFFFFFFFu : (1u << uint(lo)) - 1u;
    return upTo & ~below;
}

// Sectors [lo, hi) of 64, 0 <= lo <= hi <= 64, as (bits 0..31, bits 32..63).
uvec2 sgOccluderRange(int lo, int hi) {
    return uvec2(sgOccluderBits(min(lo, 32), min(hi, 32)),
                 sgOccluderBits(max(lo, 32) - 32, max(hi, 32) - 32));
}

// The sectors (of 64 about the circle) whose centres lie within h of the azimuth phi in [0, 2 pi).
uvec2 sgOccluderArcMask(float phi, float h) {
    if (h >= SGBAKE_PI) return uvec2(0xFFFFFFFFu);
    const float width = SGBAKE_TWO_PI / 64.0;
    float first = ceil((phi - h) / width - 0.5);
    float last = floor((phi + h) / width - 0.5);
    int count = int(last - first) + 1;
    if (count <= 0) return uvec2(0u);
    if (count >= 64) return uvec2(0xFFFFFFFFu);
    int start = int(mod(first, 64.0));
    int end = start + count;
    if (end <= 64) return sgOccluderRange(start, end);
    return sgOccluderRange(start, 64) | sgOccluderRange(0, end - 64);
}

int sgOccluderPopcount(uint v) {
    v = v - ((v >> 1u) & 0x55555555u);
    v = (v & 0x33333333u) + ((v >> 2u) & 0x33333333u);
    return int((((v + (v >> 4u)) & 0x0F0F0F0Fu) * 0x01010101u) >> 24u);
}

int sgOccluderPopcount(uvec2 v) {
    return sgOccluderPopcount(v.x) + sgOccluderPopcount(v.y);
}

// One sphere seen from x for the lobe (z, basis tt, tb): 0 culled, 1 kept (cap = (1 - cos a,
// sin a, 1 - cos b, sin b), phi its centre's azimuth), 2 the point is inside.
int sgOccluderCap(vec4 sphere, vec3 x, vec3 n, bool hasNormal, vec3 z, vec3 tt, vec3 tb, float eta,
                  out vec4 cap, out float phi) {
    cap = vec4(0.0);
    phi = 0.0;
    float r = sphere.w;
    if (!(r > 0.0)) return 0;
    vec3 v = sphere.xyz - x;
    float dist = length(v);
    if (dist < r) return 2;
    if (hasNormal && dot(v, n) <= -r) return 0;  // wholly below the horizon plane
    float sa = min(r / dist, 1.0);
    float va = sa * sa / (1.0 + sqrt(max(1.0 - sa * sa, 0.0)));
    vec3 u = v / dist;
    vec3 chord = u - z;
    float vb = 0.5 * dot(chord, chord);
    float sb = length(cross(u, z));
    bool outside;
    float t1 = sgOccluderGapVersine(va, sa, vb, sb, outside);
    if (outside && eta * t1 > SGBAKE_OCCLUDERS_CULL) return 0;  // where the lobe has no energy
    phi = atan(dot(u, tb), dot(u, tt));
    if (phi < 0.0) phi += SGBAKE_TWO_PI;
    cap = vec4(va, sa, vb, sb);
    return 1;
}

// Twin of lobe_visibility(position, axis, sharpness, spheres, normals=normal) over the spheres
// of the SgbakeOccluders block.
float sgOccluderVisibility(vec3 position, vec3 normal, vec3 axis, float sharpness) {
    float eta = max(sharpness, 1e-6);
    vec3 tt, tb;
    sgOrthonormalBasis(axis, tt, tb);
    bool hasNormal = dot(normal, normal) > 0.25;
    int count = min(sgOccluderCount.x, SGBAKE_OCCLUDERS_MAX);
    float ringT[SGBAKE_OCCLUDERS_RINGS];
    float em = sgExpm1(-2.0 * eta);
    for (int j = 0; j < SGBAKE_OCCLUDERS_RINGS; ++j) {
        float xj = (float(j) + 0.5) / float(SGBAKE_OCCLUDERS_RINGS);
        ringT[j] = clamp(-sgLog1p(xj * em) / eta, 0.0, 2.0);
    }
    uvec2 once[SGBAKE_OCCLUDERS_RINGS];
    uvec2 twice[SGBAKE_OCCLUDERS_RINGS];
    for (int j = 0; j < SGBAKE_OCCLUDERS_RINGS; ++j) {
        once[j] = uvec2(0u);
        twice[j] = uvec2(0u);
    }
    int kept = 0;
    vec4 cap0 = vec4(0.0);
    for (int k = 0; k < count; ++k) {
        vec4 cap;
        float phi;
        int state = sgOccluderCap(sgOccluderSpheres[k], position, normal, hasNormal, axis, tt, tb,
                                  eta, cap, phi);
        if (state == 2) return 0.0;
        if (state == 0) continue;
        if (kept == 0) cap0 = cap;
        kept += 1;
        for (int j = 0; j < SGBAKE_OCCLUDERS_RINGS; ++j) {
            uvec2 mask = sgOccluderArcMask(phi, sgOccluderArcHalf(ringT[j], cap.x, cap.z, cap.w));
            twice[j] |= once[j] & mask;
            once[j] |= mask;
        }
    }
    if (kept == 0) return 1.0;
    if (kept == 1) {  // one cap: the grid terms cancel exactly
        return 1.0 - sgOccluderCapBlocked(cap0.x, cap0.y, cap0.z, cap0.w, eta);
    }
    const float total = float(SGBAKE_OCCLUDERS_RINGS * 64);
    int unionBits = 0;
    for (int j = 0; j < SGBAKE_OCCLUDERS_RINGS; ++j) unionBits += sgOccluderPopcount(once[j]);
    float correction = 0.0;
    float largest = 0.0;
    float summed = 0.0;
    for (int k = 0; k < count; ++k) {  // the kept caps again: their masks and exact integrals
        vec4 cap;
        float phi;
        if (sgOccluderCap(sgOccluderSpheres[k], position, normal, hasNormal, axis, tt, tb, eta,
                          cap, phi) != 1) continue;
        int bits = 0;
        int alone = 0;
        for (int j = 0; j < SGBAKE_OCCLUDERS_RINGS; ++j) {
            uvec2 mask = sgOccluderArcMask(phi, sgOccluderArcHalf(ringT[j], cap.x, cap.z, cap.w));
            bits += sgOccluderPopcount(mask);
            alone += sgOccluderPopcount(mask & ~twice[j]);
        }
        float exact = sgOccluderCapBlocked(cap.x, cap.y, cap.z, cap.w, eta);
        float share = bits > 0 ? float(alone) / float(bits) : 1.0;
        correction += share * (exact - float(bits) / total);
        largest = max(largest, exact);
        summed += exact;
    }
    float blocked = clamp(float(unionBits) / total + correction, largest, min(summed, 1.0));
    return 1.0 - blocked;
}

#endif // SGBAKE_OCCLUDERS_GLSL
