"""A bake killed (SIGKILL) at random moments never leaves a broken output, and a rerun completes."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time

import pytest

from sgbake.scene.validate import validate

from .conftest import TINY_CLI, copy_baked


def _bake_cmd(scene, out, cache):
    return [sys.executable, "-m", "sgbake", "-q", "bake", str(scene), "-o", str(out), "--cache", str(cache),
            "-j", "1", *TINY_CLI]


def _set_roughness(scene, material, value):
    from pxr import Usd, UsdShade

    stage = Usd.Stage.Open(str(scene))
    UsdShade.Shader(stage.GetPrimAtPath(f"{material}/PreviewSurface")).GetInput("roughness").Set(float(value))
    stage.Save()


@pytest.mark.slow  # 20 bakes in subprocesses: about 60 s on 2 shared cores
def test_random_sigkill_never_breaks_the_output(baked, tmp_path):
    layer, scene, out = copy_baked(baked["studio"], tmp_path)
    assert validate(layer).valid
    rng = random.Random(1234)
    env = dict(os.environ)
    # Measure one complete bake in a subprocess (fresh cache: every stage runs), to aim the kills.
    t0 = time.perf_counter()
    subprocess.run(_bake_cmd(scene, tmp_path / "timing", tmp_path / "timing-cache"), check=True, env=env,
                   capture_output=True)
    full = time.perf_counter() - t0
    outcomes = {"old": 0, "new": 0}
    for trial in range(20):
        # Alternate the input so each bake has a new layer to write, and use a fresh cache half the
        # time so the kill lands inside real stage work as well as in planning and publishing.
        rough = 0.05 if trial % 2 == 0 else 0.9
        _set_roughness(scene, "/World/Materials/Gold", rough)
        cache = tmp_path / (f"cache-{trial}" if trial % 2 else "cache")
        before = layer.read_bytes()
        proc = subprocess.Popen(_bake_cmd(scene, out, cache), env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE)
        time.sleep(rng.uniform(0.0, 1.2 * full))  # up to past the end: some bakes complete
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        report = validate(layer, usd=False, stale=False)
        # Either the previous complete set or the new complete set: the layer and every asset it
        # names must be intact whatever moment the kill hit.
        assert report.valid, f"trial {trial}: {report.to_text()}"
        outcomes["old" if layer.read_bytes() == before else "new"] += 1
    # A rerun after the last kill completes, and its result is current.
    subprocess.run(_bake_cmd(scene, out, tmp_path / "cache"), check=True, env=env, capture_output=True)
    final = validate(layer)
    assert final.valid, final.to_text()
    # The rerun cleared the killed bakes' leftovers: temporary cache folders and temporary files.
    assert not list((tmp_path / "cache").glob(".tmp-*"))
    assert not list(out.glob(".*.tmp.*")) and not list((out / "assets").glob(".*.tmp.*"))
    # Only assets the final layer names remain.
    text = layer.read_text()
    assert all(f"/assets/{p.name}/" in text for p in (out / "assets").iterdir())
    print("kill outcomes", outcomes, "full bake", round(full, 2), "s")
