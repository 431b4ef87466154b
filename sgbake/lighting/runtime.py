"""Python twins of ``runtime_glsl/sgbake/lighting.glsl`` and the packing of its uniform block.

``sgPrefiltered`` ↔ :meth:`sgbake.lighting.PrefilteredEnvironment.sample`;
``sgLightRadiance`` ↔ :func:`sg_light_radiance`; ``sgLightIrradiance`` ↔ :func:`sg_light_irradiance`.
"""

from __future__ import annotations

import numpy as np

from sgbake import sg


def sg_light_radiance(axis, sharpness, amplitude, directions):
    """``sum_k mu_k exp(eta_k (w.xi_k - 1))`` at ``directions (N, 3)``: ``(N, 3)`` float64."""
    d = np.asarray(directions, np.float64)[:, None, :]
    return sg.evaluate(d, np.asarray(axis)[None], np.asarray(sharpness)[None],
                       np.asarray(amplitude)[None]).sum(axis=1)


def sg_light_irradiance(axis, sharpness, amplitude, normals):
    """Tokuyoshi et al. 2024 irradiance of every lobe, summed: ``(N, 3)`` float64."""
    n = np.asarray(normals, np.float64)[:, None, :]
    return sg.irradiance_tokuyoshi(np.asarray(axis)[None], np.asarray(sharpness)[None],
                                   np.asarray(amplitude)[None], n).sum(axis=1)


def pack_lighting_block(axis, sharpness, amplitude, level_sharpness, *, max_lobes=64,
                        max_levels=16, scale=(1.0, 1.0, 1.0)) -> bytes:
    """The ``SgbakeLighting`` uniform block, std140 (layout in lighting.glsl's header)."""
    k = len(sharpness)
    m = len(level_sharpness)
    if k > max_lobes or m > max_levels or max_levels % 4:
        raise ValueError("too many lobes or levels for the block (or max_levels not a multiple of 4)")
    lobes = np.zeros((max_lobes, 4), np.float32)
    lobes[:k, :3] = axis
    lobes[:k, 3] = sharpness
    amps = np.zeros((max_lobes, 4), np.float32)
    amps[:k, :3] = amplitude
    levels = np.zeros(max_levels, np.float32)
    levels[:m] = level_sharpness
    counts = np.array([k, m, 0, 0], np.int32)
    sc = np.array([*scale, 0.0], np.float32)
    return lobes.tobytes() + amps.tobytes() + levels.tobytes() + counts.tobytes() + sc.tobytes()
