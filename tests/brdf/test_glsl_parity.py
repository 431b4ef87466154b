"""sgBrdfLobes (runtime_glsl/sgbake/brdf.glsl) against Lut.lobes on Mesa llvmpipe, and compiling."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from sgbake.glsl.bundle import PROFILES, bundle_source

PRELUDE = """
uniform int uLobeCount;
uniform vec2 uRoughRange;
"""


def _inputs(n=200, seed=5):
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(n, 3)); nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    v = rng.normal(size=(n, 3)); v /= np.linalg.norm(v, axis=-1, keepdims=True)
    # include the degenerate views: normal incidence, grazing, below the horizon
    v[0] = nrm[0]
    v[1] = np.cross(nrm[1], [0.0, 0.0, 1.0]); v[1] /= np.linalg.norm(v[1])
    v[2] = -nrm[2]
    rough = rng.uniform(0.0, 1.0, n)
    f0 = rng.uniform(0.0, 1.0, (n, 3))
    return nrm, v, rough, f0


@pytest.mark.gl
def test_lobes_parity(gl, small_lut):
    nrm, v, rough, f0 = _inputs()
    tex = small_lut.texture()
    axis, eta, amp = small_lut.lobes(nrm, v, rough, f0)
    for j in range(small_lut.lobe_count):
        common = dict(output="vec4", includes=("sgbake/brdf.glsl",), prelude=PRELUDE,
                      textures={"uBrdfLut": {"kind": "2d", "data": tex, "filter": "nearest"}},
                      uniforms={"uLobeCount": small_lut.lobe_count,
                                "uRoughRange": tuple(float(x) for x in small_lut.roughness_range)})
        inputs = {"n": nrm, "v": v, "r": rough, "f0": f0}
        lobe = f"sgBrdfLobe(uBrdfLut, uLobeCount, uRoughRange, {j}, n, v, r, f0)"
        got = gl.run(None, inputs, body=f"SG g = {lobe}; result = vec4(g.axis, g.sharpness);", **common)
        got_amp = gl.run(None, inputs, body=f"SG g = {lobe}; result = vec4(g.amplitude, 0.0);", **common)
        # float32 inputs and arithmetic: axes within 2e-5 absolute (cos/sin of float32 angles near
        # grazing), sharpness and amplitudes within 1e-4 relative (exp of a float32 log).
        assert np.allclose(got[:, :3], axis[j], atol=2e-5)
        assert np.allclose(got[:, 3], eta[j], rtol=1e-4)
        assert np.allclose(got_amp[:, :3], amp[j], rtol=1e-4, atol=1e-30)


@pytest.mark.gl
def test_cosine_lobe_parity(gl):
    # sgBrdfCosineLobe (an exact-cosine table's lobe as shade.glsl integrates it) against
    # sgbake.brdf.lut.cosine_lobes on llvmpipe: random lobes, sharpness 1e-3..1e4, axes on both
    # sides of the horizon and at the normal; lookup axis within 2e-5, sharpness and integral
    # within 1e-4 relative (float32 against float64; Tokuyoshi's erfc in float32, sg.glsl).
    from sgbake.brdf.lut import cosine_lobes

    rng = np.random.default_rng(11)
    n_pts = 200
    nrm = rng.normal(size=(n_pts, 3)); nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    axis = rng.normal(size=(n_pts, 3)); axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    axis[0], axis[1] = nrm[0], -nrm[1]
    eta = 10.0 ** rng.uniform(-3.0, 4.0, n_pts)
    amp = rng.uniform(0.0, 2.0, (n_pts, 3))
    look, sharp, integral = cosine_lobes(axis[None], eta[None], amp[None], nrm[None])
    inputs = {"n": nrm, "a": axis, "e": eta, "m": amp}
    common = dict(output="vec4", includes=("sgbake/brdf.glsl",))
    got = gl.run(None, inputs, body="SG c = sgBrdfCosineLobe(SG(a, e, m), n); result = vec4(c.axis, c.sharpness);",
                 **common)
    got_i = gl.run(None, inputs, body="SG c = sgBrdfCosineLobe(SG(a, e, m), n); result = vec4(c.amplitude, 0.0);",
                   **common)
    assert np.allclose(got[:, :3], look[0], atol=2e-5)
    assert np.allclose(got[:, 3], sharp[0], rtol=1e-4)
    assert np.allclose(got_i[:, :3], integral[0], rtol=1e-4, atol=1e-6 * float(amp.max()))


@pytest.mark.glslang
@pytest.mark.parametrize("profile", PROFILES)
def test_brdf_glsl_compiles(glslang, tmp_path, profile):
    main = ("\nuniform sampler2D uBrdfLut;\nout vec4 color;\nvoid main() {\n"
            "  SG lobes[SGBAKE_BRDF_MAX_LOBES];\n"
            "  sgBrdfLobes(uBrdfLut, 3, vec2(0.05, 1.0), vec3(0, 0, 1), vec3(0, 0.6, 0.8), 0.3, vec3(0.04), lobes);\n"
            "  SG c = sgBrdfCosineLobe(lobes[5], vec3(0, 0, 1));\n"
            "  color = vec4(lobes[0].axis * lobes[2].sharpness, lobes[1].amplitude.x + c.amplitude.y);\n}\n")
    text = bundle_source(["sgbake/brdf.glsl"], profile).text + main
    path = tmp_path / f"brdf_{profile}.frag"
    path.write_text(text)
    proc = subprocess.run([glslang, "-S", "frag", str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
