"""Measured isotropic BRDFs in the MERL binary format (Matusik et al. 2003, "A data-driven
reflectance model").

File layout (the format of the MERL database's ``BRDFRead.cpp``): three little-endian int32
dimensions ``(90, 90, 180)`` = (theta_half, theta_diff, phi_diff), then ``3 * 90 * 90 * 180``
float64 values, the red block, the green block, the blue block, each indexed
``phi_d + 180 (theta_d + 90 theta_h)``. Stored values are multiplied by the channel scales
``(1/1500, 1.15/1500, 1.66/1500)`` on reading. Negative values mark unmeasured bins (read as 0).

Bins, in Rusinkiewicz's half/difference angles (Rusinkiewicz 1998, "A new change of variables
for efficient BRDF representation"): ``theta_h`` index ``floor(90 sqrt(theta_h / (pi/2)))``
(denser near the specular peak), ``theta_d`` index ``floor(90 theta_d / (pi/2))``, ``phi_d``
folded into [0, pi) by reciprocity and indexed ``floor(180 phi_d / pi)``. Lookup is
nearest-bin, as in ``BRDFRead.cpp``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from sgbake.errors import InputError

DIMS = (90, 90, 180)
SCALES = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
_LUMA = np.array([0.2126, 0.7152, 0.0722])


def _rot_z(v, a):
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


def _rot_y(v, a):
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * v[..., 0] + s * v[..., 2], v[..., 1], -s * v[..., 0] + c * v[..., 2]], axis=-1)


def half_diff_angles(wi, wo):
    """Rusinkiewicz's ``(theta_h, theta_d, phi_d)`` of local directions (normal +Z) ``(..., 3)``."""
    wi, wo = np.asarray(wi, np.float64), np.asarray(wo, np.float64)
    h = wi + wo
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    theta_h = np.arccos(np.clip(h[..., 2], -1.0, 1.0))
    phi_h = np.arctan2(h[..., 1], h[..., 0])
    d = _rot_y(_rot_z(np.broadcast_to(wi, h.shape), -phi_h), -theta_h)
    theta_d = np.arccos(np.clip(d[..., 2], -1.0, 1.0))
    phi_d = np.arctan2(d[..., 1], d[..., 0])
    return theta_h, theta_d, phi_d


def bin_indices(theta_h, theta_d, phi_d):
    """Flat indices into one channel block (nearest bin, as BRDFRead.cpp)."""
    th = np.where(theta_h > 0.0, np.floor(90.0 * np.sqrt(np.maximum(theta_h, 0.0) / (0.5 * math.pi))), 0.0)
    th = np.clip(th, 0, 89).astype(np.int64)
    td = np.clip(np.floor(theta_d / (0.5 * math.pi) * 90.0), 0, 89).astype(np.int64)
    pd = np.where(phi_d < 0.0, phi_d + math.pi, phi_d)
    pd = np.clip(np.floor(pd / math.pi * 180.0), 0, 179).astype(np.int64)
    return pd + 180 * (td + 90 * th)


def bin_directions():
    """A representative ``(wi, wo)`` pair per bin (the bin's centre in its index variables),
    each ``(90 * 90 * 180, 3)`` in the order of the file."""
    th = (0.5 * math.pi) * ((np.arange(90) + 0.5) / 90.0) ** 2
    td = (0.5 * math.pi) * (np.arange(90) + 0.5) / 90.0
    pd = math.pi * (np.arange(180) + 0.5) / 180.0
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    d = np.stack([np.sin(TD) * np.cos(PD), np.sin(TD) * np.sin(PD), np.cos(TD)], axis=-1)
    d_mirror = np.stack([-d[..., 0], -d[..., 1], d[..., 2]], axis=-1)
    wi = _rot_y(d, TH).reshape(-1, 3)
    wo = _rot_y(d_mirror, TH).reshape(-1, 3)
    return wi, wo


class MeasuredBrdf:
    """A MERL BRDF: ``values`` ``(3, 90 * 90 * 180)`` float64, already scaled."""

    def __init__(self, values, path=None):
        self.values = np.asarray(values, np.float64)
        self.path = path

    def evaluate(self, wi, wo):
        """RGB BRDF (no cosine) at local directions ``(..., 3)`` (normal +Z); 0 below the horizon."""
        wi, wo = np.broadcast_arrays(np.asarray(wi, np.float64), np.asarray(wo, np.float64))
        idx = bin_indices(*half_diff_angles(wi, wo))
        rgb = np.maximum(self.values[:, idx], 0.0)
        rgb = np.moveaxis(rgb, 0, -1)
        ok = (wi[..., 2] > 0.0) & (wo[..., 2] > 0.0)
        return np.where(ok[..., None], rgb, 0.0)

    def local_brdf(self):
        """The luminance BRDF as the fitter's callable ``(wi (K, 3), wo (3,)) -> (K,)``."""
        def f(wi, wo):
            return self.evaluate(wi, np.broadcast_to(wo, wi.shape)) @ _LUMA

        return f

    def width_alpha(self):
        """A GGX-equivalent alpha for the quadrature grid, from the half-maximum of the luminance
        at ``theta_d`` = 0: GGX's D halves at ``tan^2 theta_h = alpha^2 (sqrt 2 - 1)``."""
        lum = (self.values.reshape(3, 90, 90, 180)[:, :, 0, :].mean(axis=-1).T @ _LUMA)
        th = (0.5 * math.pi) * ((np.arange(90) + 0.5) / 90.0) ** 2
        peak = lum.max()
        if not np.isfinite(peak) or peak <= 0:
            return 0.5
        k = int(np.argmax(lum < 0.5 * peak)) if np.any(lum < 0.5 * peak) else 89
        return float(np.clip(math.tan(th[k]) / math.sqrt(math.sqrt(2.0) - 1.0), 0.01, 1.0))


def load_merl(path) -> MeasuredBrdf:
    """Read a MERL binary file; a malformed one is an :class:`InputError` naming the problem."""
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", path)
    size = path.stat().st_size
    if size < 12:
        raise InputError(f"not a MERL BRDF: {size} bytes, shorter than the 12-byte header", path)
    with open(path, "rb") as fh:
        dims = np.frombuffer(fh.read(12), dtype="<i4")
        if tuple(int(d) for d in dims) != DIMS:
            raise InputError(f"not a MERL BRDF: dimensions {tuple(int(d) for d in dims)}, expected {DIMS}", path)
        n = DIMS[0] * DIMS[1] * DIMS[2]
        expected = 12 + 3 * n * 8
        if size != expected:
            raise InputError(f"MERL BRDF is {size} bytes, expected {expected} (truncated?)", path)
        data = np.frombuffer(fh.read(), dtype="<f8").reshape(3, n)
    if not np.all(np.isfinite(data)):
        raise InputError("MERL BRDF contains NaN or infinite values", path)
    return MeasuredBrdf(data * SCALES[:, None], path=os.fspath(path))


def write_merl(path, rgb_values):
    """Write scaled RGB values ``(3, 90 * 90 * 180)`` as a MERL binary file (atomically)."""
    from sgbake.io.atomic import write_bytes

    values = np.asarray(rgb_values, np.float64).reshape(3, -1)
    raw = values / SCALES[:, None]
    return write_bytes(path, np.asarray(DIMS, "<i4").tobytes() + raw.astype("<f8").tobytes())


def tabulate(model: str, roughness: float, f0=None):
    """RGB values ``(3, 90 * 90 * 180)`` of an analytic model at every bin's representative pair,
    ready for :func:`write_merl` (sgbake's own GGX as a MERL file, for tests and comparisons)."""
    from sgbake.brdf import models

    wi, wo = bin_directions()
    n = np.array([0.0, 0.0, 1.0])
    v = models.evaluate(model, wi, wo, n, roughness, f0=f0)
    if v.ndim == 1:
        v = np.repeat(v[:, None], 3, axis=1)
    return v.T
