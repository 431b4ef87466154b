"""Parity of runtime_glsl/sgbake/occluders.glsl (float32, Mesa llvmpipe) with
sgbake.occluders.visibility (float64), on the same float32 inputs.

Bounds (stated in the header of occluders.glsl): one cap 2e-5 absolute (measured 2e-6: float32
rounding of the versines and of the band's nodes); unions 5e-3 (measured 3.4e-4), since an arc end
that float32 puts on the other side of a sector centre moves one bit, 1/1024 of the lobe's energy,
before the exposed-share correction; on average 2e-7. The stress test drives float32 to extreme distances, radii and
sharpness: finite, in [0, 1].
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sgbake.glsl.bundle import PROFILES, bundle_source
from sgbake.occluders.visibility import cap_blocked_fraction, lobe_visibility

MAX = 64
CAP = 2e-5
UNION = 5e-3
INCLUDES = ("sgbake/occluders.glsl",)
CALL = "sgOccluderVisibility(position, normal, axis, sharpness)"


def f32(x):
    return np.asarray(x, np.float32).astype(np.float64)


def block(spheres):
    """std140 bytes of SgbakeOccluders: ivec4 count, vec4 spheres[MAX]."""
    s = np.zeros((MAX, 4), np.float32)
    s[:len(spheres)] = spheres
    return np.array([len(spheres), 0, 0, 0], np.int32).tobytes() + s.tobytes()


def run_both(gl, points, axes, eta, spheres, normals):
    points, eta, spheres, normals = f32(points), f32(eta), f32(spheres), f32(normals)
    axes = f32(axes / np.linalg.norm(axes, axis=1, keepdims=True))
    got = gl.run(CALL, {"position": points, "normal": normals, "axis": axes, "sharpness": eta},
                 includes=INCLUDES, uniforms={"SgbakeOccluders": block(spheres)})
    ref = lobe_visibility(points, axes, eta, spheres, normals=normals)
    return got.astype(np.float64), ref


@pytest.mark.gl
def test_one_sphere(gl):
    rows = []
    for ratio in [1e-6, 1e-3, 0.05, 0.3, 0.9, 1.0]:
        a = np.arcsin(ratio)
        for eta in [0.5, 2.0, 10.0, 100.0, 1e3, 1e4]:
            for ang in np.clip(np.r_[0.0, 0.5 * a, a, 1.5 * a, a + 1 / np.sqrt(eta), a - 1 / np.sqrt(eta), 1.0, 2.5], 0, np.pi):
                rows.append((ratio, eta, ang))
    worst = 0.0
    # one sphere per draw: group the rows by sphere
    for ratio in sorted({r[0] for r in rows}):
        sub = [r for r in rows if r[0] == ratio]
        ang = np.array([r[2] for r in sub])
        axes = np.stack([np.sin(ang), np.zeros_like(ang), np.cos(ang)], 1)
        got, ref = run_both(gl, np.zeros((len(sub), 3)), axes, np.array([r[1] for r in sub]),
                            np.array([[0, 0, 1.0, ratio]]), np.zeros((len(sub), 3)))
        worst = max(worst, np.max(np.abs(got - ref)))
    assert worst <= CAP, worst


@pytest.mark.gl
def test_cap_blocked_fraction(gl):
    rng = np.random.default_rng(3)
    n = 4000
    b = f32(rng.uniform(0, np.pi, n))
    a = f32(10 ** rng.uniform(-6, np.log10(np.pi / 2), n))
    e = f32(10 ** rng.uniform(-0.3, 4, n))
    got = gl.run("sgOccluderCapBlockedFraction(b, a, e)", {"b": b, "a": a, "e": e}, includes=INCLUDES)
    assert np.max(np.abs(got - cap_blocked_fraction(b, a, e))) <= CAP


def limb(n=6):
    k = np.arange(n)
    c = np.stack([0.3 * (k - (n - 1) / 2), 0.05 * (k - (n - 1) / 2) ** 2, np.full(n, 1.5)], 1)
    return np.c_[c, 0.35 * (1 - 0.05 * np.abs(k - (n - 1) / 2))]


@pytest.mark.gl
@pytest.mark.parametrize("m", [2, 6, 16, 64])
def test_unions(gl, m):
    rng = np.random.default_rng(m)
    s = limb() if m == 6 else np.c_[rng.normal(size=(m, 3)) * 0.5 + [0, 0, 2.0], 10 ** rng.uniform(-1.3, -0.3, m)]
    n = 2000
    p = rng.normal(size=(n, 3)) * 0.2
    target = s[rng.integers(len(s), size=n), :3] + rng.normal(size=(n, 3)) * 0.4
    normals = np.where(rng.random((n, 1)) < 0.5, 0.0, rng.normal(size=(n, 3)))
    eta = 10 ** rng.uniform(-0.3, 4, n)
    got, ref = run_both(gl, p, target - p, eta, s, normals)
    err = np.abs(got - ref)
    assert np.max(err) <= UNION
    assert np.mean(err) <= 1e-5


@pytest.mark.gl
@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 32 - 1), log_dist=st.floats(-6, 18), log_ratio=st.floats(-6, 6),
       log_eta=st.floats(-4, 6), m=st.integers(1, 64))
def test_float32_stress(gl, seed, log_dist, log_ratio, log_eta, m):
    rng = np.random.default_rng(seed)
    n = 256
    dist = 10.0 ** log_dist
    s = np.c_[dist * rng.normal(size=(m, 3)), np.minimum(10.0 ** log_ratio * dist * rng.uniform(0.1, 1, m), 1e18)]
    p = dist * 0.1 * rng.normal(size=(n, 3))
    axes = rng.normal(size=(n, 3))
    normals = np.where(rng.random((n, 1)) < 0.5, 0.0, rng.normal(size=(n, 3)))
    eta = np.full(n, 10.0 ** log_eta)
    got = gl.run(CALL, {"position": f32(p), "normal": f32(normals),
                        "axis": f32(axes / np.linalg.norm(axes, axis=1, keepdims=True)), "sharpness": f32(eta)},
                 includes=INCLUDES, uniforms={"SgbakeOccluders": block(f32(s))})
    assert np.all(np.isfinite(got)) and np.all((got >= 0.0) & (got <= 1.0))


@pytest.mark.glslang
@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("count", [64, 256])
def test_functions_are_callable(glslang, tmp_path, profile, count):
    # Both entry points called, at the default block size and at SGBAKE_OCCLUDERS_MAX = 256.
    import subprocess

    main = """
out vec4 sgbakeStubColor;
void main() {
    float v = sgOccluderVisibility(vec3(0.0), vec3(0.0, 1.0, 0.0), vec3(0.0, 0.0, 1.0), 8.0);
    sgbakeStubColor = vec4(v + sgOccluderCapBlockedFraction(0.3, 0.2, 8.0));
}
"""
    src = bundle_source(list(INCLUDES), profile, defines={"SGBAKE_OCCLUDERS_MAX": count})
    path = tmp_path / f"occluders-{profile}-{count}.frag"
    path.write_text(src.text + main)
    proc = subprocess.run([glslang, "-S", "frag", str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
