"""The GLSL side of sgbake: the include bundler, a headless OpenGL context and the parity harness.

* :mod:`sgbake.glsl.bundle` — ``runtime_root()``, ``resolve``, ``bundle(entry, profile)``;
* :mod:`sgbake.glsl.context` — ``create_context(require=450)`` on EGL (Mesa llvmpipe);
* :mod:`sgbake.glsl.harness` — ``Harness().run(expression, inputs, ...)``: GLSL over numpy arrays.

The runtime sources live in ``runtime_glsl/`` (see its README for the includes, defines and
profiles).
"""

from sgbake.glsl.bundle import PROFILES, runtime_root

__all__ = ["PROFILES", "runtime_root"]
