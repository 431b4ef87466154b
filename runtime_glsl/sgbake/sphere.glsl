// sgbake/sphere.glsl — maps of the sphere as inverse pairs, float32 twins of sgbake/sphere.py.
//
// use:   #include "sgbake/sphere.glsl"
//        vec3 w = sgOctahedralToDirection(uv);   vec2 uv = sgDirectionToOctahedral(w);
//        vec3 w = sgLatlongToDirection(uv);      vec2 uv = sgDirectionToLatlong(w);
// options: none. Profiles: GLSL 330 core, 450 core, ES 300.
//
// Conventions (docs/architecture.md, "Units and conventions"): right-handed, +Y up.
//   Lat-long (OpenEXR / USD DomeLight / OpenImageIO): u = 0.5 is +Z, u = 0.25 is +X, v = 0 (the
//   top row) is +Y; a = 2 pi (0.5 - u), theta = pi v, w = (sin theta sin a, cos theta,
//   sin theta cos a). Sample a lat-long texture uploaded top row first at vec2(u, v).
//   Octahedral: equal-area (Clarberg 2008, "Fast equal-area mapping of the (hemi)sphere using
//   SIMD"; the form of pbrt-v4's EqualAreaSquareToSphere), +Z at the centre of the unit square,
//   -Z at the corners; uv = (0.5 (u' + 1), 0.5 (v' + 1)) with u' along +X, v' along +Y.
//
// Float32 error bounds against sgbake.sphere in float64 on the same float32 inputs, measured on
// Mesa llvmpipe (tests/glsl/test_parity_sphere.py, docs/glsl-numerics.md):
//   sgOctahedralToDirection, sgLatlongToDirection   absolute <= 1e-6 per component
//   sgDirectionToOctahedral, sgDirectionToLatlong   absolute <= 2e-6 in uv away from the poles
//   and the seam; at a pole the lat-long u is arbitrary (0.5 here, as in Python); at the seam
//   u = 0 and u = 1 are the same place (the tests compare on the circle).
#ifndef SGBAKE_SPHERE_GLSL
#define SGBAKE_SPHERE_GLSL

#define SGBAKE_PI 3.14159265358979
#define SGBAKE_TWO_PI 6.28318530717959
#define SGBAKE_FOUR_PI 12.5663706143592

// An orthonormal basis (t, b) of the plane normal to the unit vector n, with (t, b, n)
// right-handed: Duff et al. 2017, "Building an orthonormal basis, revisited" (no square root, no
// normalization; |s + n.z| >= 1, so the one division is safe; the basis jumps across n.z = 0,
// where s flips, which callers that only need some basis do not see). Twin of
// sgbake.sphere.orthonormal_basis.
void sgOrthonormalBasis(vec3 n, out vec3 t, out vec3 b) {
    float s = n.z >= 0.0 ? 1.0 : -1.0;
    float a = -1.0 / (s + n.z);
    float c = n.x * n.y * a;
    t = vec3(1.0 + s * n.x * n.x * a, s * c, -s * n.x);
    b = vec3(c, s + n.y * n.y * a, -n.y);
}

// Direction of lat-long coordinates uv in [0, 1]^2 (twin of latlong_to_direction).
vec3 sgLatlongToDirection(vec2 uv) {
    float a = SGBAKE_TWO_PI * (0.5 - uv.x);
    float theta = SGBAKE_PI * uv.y;
    float st = sin(theta);
    return vec3(st * sin(a), cos(theta), st * cos(a));
}

// Lat-long uv of a unit direction; u in [0, 1), v in [0, 1] (twin of direction_to_latlong).
vec2 sgDirectionToLatlong(vec3 w) {
    // GLSL leaves atan(0, 0) undefined: at the poles u is arbitrary, 0.5 as atan2(0, 0) = 0 gives.
    float u = (w.x == 0.0 && w.z == 0.0) ? 0.5 : fract(0.5 - atan(w.x, w.z) / SGBAKE_TWO_PI);
    // atan of the half chord keeps precision near the poles, where acos(y) does not.
    float v = atan(length(w.xz), w.y) / SGBAKE_PI;
    return vec2(u, v);
}

// Direction of equal-area octahedral uv in [0, 1]^2 (twin of octahedral_to_direction).
vec3 sgOctahedralToDirection(vec2 uv) {
    vec2 p = 2.0 * uv - 1.0;
    float up = abs(p.x);
    float vp = abs(p.y);
    float signedDistance = 1.0 - (up + vp);
    float a = abs(signedDistance);
    float r = 1.0 - a;
    float phi = (r > 0.0 ? (vp - up) / r + 1.0 : 1.0) * (0.25 * SGBAKE_PI);
    // 1 - r^2 = a (2 - a): exact near -Z (the corners, a -> 0), where 1 - r*r cancels in float32.
    float oneMinusR2 = a * (2.0 - a);
    float z = signedDistance >= 0.0 ? oneMinusR2 : -oneMinusR2;
    float scale = r * sqrt(max(1.0 + oneMinusR2, 0.0));  // r sqrt(2 - r^2)
    float x = (p.x < 0.0 ? -cos(phi) : cos(phi)) * scale;
    float y = (p.y < 0.0 ? -sin(phi) : sin(phi)) * scale;
    return vec3(x, y, z);
}

// Equal-area octahedral uv in [0, 1]^2 of a unit direction (twin of direction_to_octahedral).
vec2 sgDirectionToOctahedral(vec3 w) {
    vec3 d = abs(w);
    // r = sqrt(1 - |z|), written (x^2 + y^2) / (1 + |z|) as the Python twin does: near the poles
    // a float32 z rounds to 1 and 1 - |z| loses every digit (hypothesis found x = y = 6.1e-5,
    // z = 1: uv off by 1.5e-5, 4e-5 rad); elsewhere the two differ by (|w|^2 - 1) / (1 + |z|).
    float r = sqrt((d.x * d.x + d.y * d.y) / (1.0 + d.z));
    float a = max(d.x, d.y);
    float b = min(d.x, d.y);
    float phi = a > 0.0 ? atan(b / a) * (2.0 / SGBAKE_PI) : 0.0;  // in [0, 1/2]
    if (d.x < d.y) {
        phi = 1.0 - phi;
    }
    float v = phi * r;
    float u = r - v;
    if (w.z < 0.0) {
        float t = u;
        u = 1.0 - v;
        v = 1.0 - t;
    }
    u = w.x < 0.0 ? -u : u;
    v = w.y < 0.0 ? -v : v;
    return 0.5 * vec2(u + 1.0, v + 1.0);
}

#endif // SGBAKE_SPHERE_GLSL
