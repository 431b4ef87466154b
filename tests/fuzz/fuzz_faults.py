"""Faults a bake meets in a pipeline, made real: SIGKILL and SIGINT at random moments, two bakes
into one folder at once, a full disk and a read-only one (small tmpfs mounts, where the machine
lets root mount them). Each check returns a dict of counts for the test and the benchmark.

After every fault the output folder must hold either the previous complete result (its layer
validates, content hashes included) or no layer at all, and a rerun must complete and validate.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.fuzz import fuzz_corpus

#: Seconds after which ``sgbake`` handles SIGINT itself (``import sgbake.cli`` takes ~0.2 s here).
STARTUP_S = 0.5

#: Options of the small bake the faults interrupt (the corpus's, so a bake takes seconds).
OPTIONS = fuzz_corpus.BAKE_OPTIONS


def sgbake(*args, python=sys.executable, **kwargs):
    return subprocess.Popen([python, "-m", "sgbake", "-q", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **kwargs)


def write_scene(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    fuzz_corpus.write_image(str(folder / "env.hdr"), fuzz_corpus.latlong(64, 32))
    scene = folder / "scene.usda"
    scene.write_text(fuzz_corpus.scene_text())
    return scene


def layer_state(out: Path) -> str:
    """'none' (no layer), 'valid' (a complete, validating result) or what is wrong."""
    from sgbake.scene.validate import validate

    layers = list(out.glob("*.sgbake.usda")) if out.exists() else []
    if not layers:
        return "none"
    report = validate(layers[0], usd=False, stale=False)
    return "valid" if report.valid else f"invalid: {report.problems[0]}"


def _bake(scene: Path, out: Path, extra=(), timeout=600):
    proc = sgbake("bake", scene, "-o", out, *OPTIONS, *extra)
    stdout, stderr = proc.communicate(timeout=timeout)
    return proc.returncode, stderr


def kills(root: Path, n_kill: int = 20, n_int: int = 5, seed: int = 0) -> dict:
    """``n_kill`` SIGKILLs and ``n_int`` SIGINTs at uniformly random moments of full bakes
    (``--no-cache``: every stage runs), each followed by a check of the folder."""
    rng = random.Random(seed)
    scene = write_scene(root / "scene")
    out = root / "baked"
    t0 = time.perf_counter()
    code, err = _bake(scene, out, ["--no-cache"])
    full = time.perf_counter() - t0
    assert code == 0, err
    counts = {"bake_seconds": round(full, 2), "kills": 0, "interrupts": 0, "states": {}, "bad": [],
              "interrupt_exit_codes": []}
    faults = ["KILL"] * n_kill + ["INT"] * n_int
    rng.shuffle(faults)
    for fault in faults:
        proc = sgbake("bake", scene, "-o", out, *OPTIONS, "--no-cache")
        # A SIGINT in the first ~0.2 s lands while Python is still importing the command line
        # (before any handler of sgbake's exists) and gets Python's own traceback: drawn after it.
        time.sleep(rng.uniform(0.05 if fault == "KILL" else STARTUP_S, full))
        os.killpg(proc.pid, signal.SIGKILL if fault == "KILL" else signal.SIGINT)
        try:
            _, stderr = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            _, stderr = proc.communicate()
            counts["bad"].append(f"SIGINT did not stop the bake within 120 s")
        if fault == "KILL":
            counts["kills"] += 1
        else:
            counts["interrupts"] += 1
            counts["interrupt_exit_codes"].append(proc.returncode)
            # -SIGINT with nothing printed: the signal landed before the interpreter installs its
            # handler or after finalization removed it (the default action ends the process);
            # the folder check below still applies
            silent_default = proc.returncode == -signal.SIGINT and not stderr.strip()
            if (proc.returncode not in (0, 130) and not silent_default) or "Traceback" in stderr:
                counts["bad"].append(f"SIGINT: exit {proc.returncode}: {stderr.strip()[-200:]}")
        state = layer_state(out)
        counts["states"][state if state in ("none", "valid") else "invalid"] = \
            counts["states"].get(state if state in ("none", "valid") else "invalid", 0) + 1
        if state not in ("none", "valid"):
            counts["bad"].append(f"after SIG{fault}: {state}")
    code, err = _bake(scene, out)
    counts["rerun"] = "valid" if code == 0 and layer_state(out) == "valid" else f"exit {code}: {err[-200:]}"
    return counts


def concurrent(root: Path) -> dict:
    """Two bakes into one folder at once: one waits for the other's lock (or fails cleanly); both
    end without a traceback and the folder's layer validates."""
    scene = write_scene(root / "scene")
    out = root / "baked"
    procs = [sgbake("bake", scene, "-o", out, *OPTIONS, "--no-cache") for _ in range(2)]
    results = [p.communicate(timeout=900) for p in procs]
    codes = [p.returncode for p in procs]
    errors = [r[1] for r in results]
    clean = all(c == 0 or (c in (1, 2) and e.strip().startswith("sgbake: error:")) for c, e in zip(codes, errors))
    return {"exit_codes": codes, "clean": clean and "Traceback" not in "".join(errors),
            "state": layer_state(out), "one_completed": 0 in codes}


@contextlib.contextmanager
def tmpfs(folder: Path, size: str, readonly: bool = False):
    """A tmpfs of ``size`` mounted at ``folder`` for the block (PermissionError where mounting is
    not allowed)."""
    folder.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (",ro" if readonly else "")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(folder)], capture_output=True, text=True)
    if done.returncode != 0:
        raise PermissionError(done.stderr.strip() or "mount failed")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def _one_line_failure(code: int, stderr: str) -> bool:
    lines = [line for line in stderr.strip().splitlines() if line.startswith("sgbake: error:")]
    return code == 1 and len(lines) == 1 and "Traceback" not in stderr and "internal error" not in stderr


def full_and_readonly(root: Path) -> dict:
    """Every writing command into a full disk and a read-only one: exit 1 with one line, no
    layer or output left behind."""
    scene = write_scene(root / "scene")
    env = root / "scene" / "env.hdr"
    mesh = root / "scene" / "box.obj"
    mesh.write_text(fuzz_corpus.CUBE_V + "\n" + fuzz_corpus.CUBE_F)
    commands = {
        "bake": lambda d: ["bake", scene, "-o", d / "baked", *OPTIONS],
        "light": lambda d: ["light", env, "-o", d / "light", "--lobes", "2", "--levels", "1", "--base-size", "8"],
        "brdf": lambda d: ["brdf", "-o", d / "lut.exr", "--resolution", "4x4"],
        "ssdf": lambda d: ["ssdf", mesh, "-r", "4", "-o", d / "ssdf"],
        "scene": lambda d: ["scene", "--env", env, "--mesh", mesh, "-o", d / "s.usda"],
        "glsl": lambda d: ["glsl", "bundle", "-o", d / "b.glsl"],
        "example": lambda d: ["example", "spheres", "-o", d / "ex"],
    }
    results = {}
    for kind, size, readonly in (("full", "64k", False), ("readonly", "1m", True)):
        for name, argv in commands.items():
            folder = root / f"{kind}-{name}"
            with tmpfs(folder, size, readonly):
                if kind == "full":  # fill it to the last block first
                    fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT)
                    with contextlib.suppress(OSError):
                        while True:
                            os.write(fd, b"\0" * 4096)
                    os.close(fd)
                proc = sgbake(*argv(folder))
                _, stderr = proc.communicate(timeout=600)
                left = [p.name for p in folder.rglob("*") if p.is_file() and p.name not in ("filler", ".sgbake.lock")]
                results[f"{kind}:{name}"] = {"exit": proc.returncode, "one_line": _one_line_failure(proc.returncode, stderr),
                                             "left": left, "stderr": stderr.strip()[-200:]}
    return results
