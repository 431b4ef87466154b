"""Every runtime GLSL file, alone and bundled, compiles for GLSL 330 core, 450 core and ES 300.

glslangValidator (the Khronos reference front end) checks the files as a fragment shader, so they
stay within what every profile allows (no storage buffers, no compute, no extensions). The file
set is a glob: files teammates add are checked too. Each file is compiled alone, inlined by the
bundler with only the includes it names itself, so a file that forgets an include fails here.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from sgbake.glsl.bundle import PROFILES, bundle, bundle_source, runtime_root

RUNTIME = runtime_root()
FAMILY_FILES = sorted(p.relative_to(RUNTIME).as_posix() for p in (RUNTIME / "sgbake").glob("*.glsl"))
STUB_MAIN = "\nout vec4 sgbakeStubColor;\nvoid main() { sgbakeStubColor = vec4(0.0); }\n"


def _validate(glslang: str, source: str, tmp_path: Path, name: str, origins=None):
    path = tmp_path / f"{name.replace('/', '_')}.frag"
    path.write_text(source)
    proc = subprocess.run([glslang, "-S", "frag", str(path)], capture_output=True, text=True,
                          timeout=60)
    if proc.returncode != 0 and origins is not None:
        # Say which runtime file and line each error is in, not only the bundled line.
        lines = []
        for m in re.finditer(r"ERROR: \d+:(\d+): (.*)", proc.stdout):
            k = int(m.group(1))
            where = "%s:%d" % origins[k - 1] if 0 < k <= len(origins) else "?"
            lines.append(f"{where}: {m.group(2)}")
        raise AssertionError(f"{name} does not compile:\n" + "\n".join(lines or [proc.stdout]))
    assert proc.returncode == 0, f"{name}:\n{proc.stdout}{proc.stderr}"


def _compile_bundle(glslang, tmp_path, entries, profile, name, main=STUB_MAIN):
    src = bundle_source(entries, profile)
    _validate(glslang, src.text + main, tmp_path, name, src.origins)


def test_family_files_exist():
    assert "sgbake/sg.glsl" in FAMILY_FILES and "sgbake/sphere.glsl" in FAMILY_FILES


@pytest.mark.glslang
@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("name", FAMILY_FILES)
def test_file_compiles_alone(glslang, tmp_path, name, profile):
    _compile_bundle(glslang, tmp_path, [name], profile, f"{name}-{profile}")


@pytest.mark.glslang
@pytest.mark.parametrize("profile", PROFILES)
def test_aggregator_bundle_compiles(glslang, tmp_path, profile):
    _compile_bundle(glslang, tmp_path, ["sgbake.glsl"], profile, f"all-{profile}")


@pytest.mark.glslang
@pytest.mark.parametrize("profile", PROFILES)
def test_every_family_and_aggregator_together(glslang, tmp_path, profile):
    # Guards: including the aggregator and each family again must not redefine anything.
    _compile_bundle(glslang, tmp_path, ["sgbake.glsl"] + FAMILY_FILES, profile, f"together-{profile}")


@pytest.mark.glslang
@pytest.mark.parametrize("profile", PROFILES)
def test_sg_functions_are_callable(glslang, tmp_path, profile):
    # Calls every overload, so a signature that only fails when used is caught in every profile.
    body = """
out vec4 sgbakeStubColor;
void main() {
    vec3 n = vec3(0.0, 0.0, 1.0);
    SG a = SG(n, 4.0, vec3(1.0));
    SG b = SG(normalize(vec3(1.0)), 2.0, vec3(0.5));
    SG p = sgProduct(a, b);
    vec3 acc = sgEvaluate(n, a) + sgEvaluate(n, n, 1.0, vec3(1.0)) + vec3(sgEvaluate(n, n, 1.0, 1.0));
    acc += p.amplitude + sgIntegral(a) + vec3(sgIntegral(1.0, 1.0)) + sgIntegral(1.0, vec3(1.0));
    acc += sgInnerProduct(a, b) + vec3(sgInnerProduct(n, 1.0, 1.0, n, 2.0, 1.0));
    vec2 c = sgConvolutionSG(1.0, 1.0, 2.0, 1.0);
    SG cs = sgConvolutionSG(a, b);
    vec2 cl = sgCosineLobe();
    SG cn = sgCosineLobe(n);
    acc += sgIrradianceInnerProduct(a, n) + sgIrradianceHill(a, n) + sgIrradianceTokuyoshi(a, n);
    acc += vec3(sgIrradianceTokuyoshi(n, 1.0, 1.0, n) + sgIrradianceHill(n, 1.0, 1.0, n)
                + sgIrradianceInnerProduct(n, 1.0, 1.0, n));
    float f = sgHalfspaceFraction(4.0, 0.1) + sgNormalizedAmplitude(2.0) + sgExpm1(-0.1)
              + sgExpm1OverX(-0.1) + sgErf(0.2) + sgErfc(0.2) + sgLog1p(0.1)
              + SGBAKE_COSINE_SHARPNESS + SGBAKE_COSINE_AMPLITUDE + SGBAKE_FOUR_PI;
    vec3 t, bt;
    sgOrthonormalBasis(n, t, bt);
    acc += t + bt;
    vec2 uv = sgDirectionToOctahedral(sgOctahedralToDirection(vec2(0.3)))
              + sgDirectionToLatlong(sgLatlongToDirection(vec2(0.3)));
    sgbakeStubColor = vec4(acc + cs.amplitude + cn.amplitude, f + c.x + cl.x + uv.x);
}
"""
    _compile_bundle(glslang, tmp_path, ["sgbake/sg.glsl", "sgbake/sphere.glsl"], profile,
                    f"calls-{profile}", main=body)


@pytest.mark.glslang
def test_validator_rejects_broken_glsl(glslang, tmp_path):
    # The check above can fail: a file using storage buffers is refused for ES 300.
    src = bundle("sgbake/sg.glsl", "es300") + "buffer B { float b[]; };" + STUB_MAIN
    path = tmp_path / "bad.frag"
    path.write_text(src)
    proc = subprocess.run([glslang, "-S", "frag", str(path)], capture_output=True, text=True)
    assert proc.returncode != 0
