"""Image metrics between a test render and a reference render, and error heat maps.

All inputs are linear RGB(A) float images ``(H, W, 3|4)``; when both carry alpha, only pixels
covered in both (alpha > 0.5) count for the radiance metrics, so the background (which neither
method shades) does not dilute the error.

* ``relative_rmse``: ``sqrt(Σ (a - b)^2 / Σ b^2)`` over covered pixels and the three channels —
  the RMSE divided by the reference's RMS, the figure the issue's thresholds are stated in.
* ``relmse``: Rousselle et al. 2011's per-pixel relative MSE ``mean((a - b)^2 / (b^2 + 0.01))``,
  the usual figure in denoising papers (dominated by dark pixels, so reported, not thresholded).
* ``ssim``: Wang et al. 2004, "Image quality assessment: from error visibility to structural
  similarity", eq. 13, on tone-mapped luminance (dynamic range L = 1, K1 = 0.01, K2 = 0.03,
  11-tap Gaussian window of sigma 1.5, as in the paper's section III.C), mean over the image.
* ``flip``: NVIDIA's LDR-FLIP (Andersson et al. 2020) through the maintained ``flip-evaluator``
  package when it is installed, else absent.
"""

from __future__ import annotations

import numpy as np

from sgbake.errors import UsageError
from sgbake.render.tonemap import tonemap

LUMA = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 (ITU-R BT.709-6)


def _split(image):
    image = np.asarray(image, np.float64)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise UsageError(f"images must be (H, W, 3) or (H, W, 4), got {image.shape}")
    alpha = image[..., 3] if image.shape[2] == 4 else None
    return image[..., :3], alpha


def coverage_mask(test, reference):
    """Pixels covered in both images (``(H, W)`` bool); all pixels when one has no alpha."""
    a, aa = _split(test)
    b, ba = _split(reference)
    if a.shape != b.shape:
        raise UsageError(f"image sizes differ: {a.shape[1]}x{a.shape[0]} and {b.shape[1]}x{b.shape[0]}")
    mask = np.ones(a.shape[:2], bool)
    if aa is not None and ba is not None:
        mask = (aa > 0.5) & (ba > 0.5)
    return mask


def relative_rmse(test, reference, mask=None) -> float:
    """``sqrt(Σ (a - b)^2 / Σ b^2)`` over ``mask`` (default: covered in both)."""
    a, _ = _split(test)
    b, _ = _split(reference)
    mask = coverage_mask(test, reference) if mask is None else mask
    num = np.sum((a[mask] - b[mask]) ** 2)
    den = np.sum(b[mask] ** 2)
    if den <= 0.0:
        return 0.0 if num == 0.0 else float("inf")
    return float(np.sqrt(num / den))


def relmse(test, reference, mask=None, eps: float = 0.01) -> float:
    """Rousselle et al. 2011's relative MSE ``mean((a - b)^2 / (b^2 + eps))`` over ``mask``."""
    a, _ = _split(test)
    b, _ = _split(reference)
    mask = coverage_mask(test, reference) if mask is None else mask
    if not mask.any():
        return 0.0
    return float(np.mean((a[mask] - b[mask]) ** 2 / (b[mask] ** 2 + eps)))


def _gaussian_window(sigma=1.5, radius=5):
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    g = np.exp(-0.5 * (x / sigma) ** 2)
    return g / g.sum()


def _blur(x, g):
    from scipy.ndimage import correlate1d

    # 'reflect' borders: the paper does not specify; any choice changes only the border pixels.
    return correlate1d(correlate1d(x, g, axis=0, mode="reflect"), g, axis=1, mode="reflect")


def ssim(test, reference, exposure: float = 0.0, operator: str = "aces") -> float:
    """Mean SSIM (Wang et al. 2004, eq. 13) of the tone-mapped luminance, in [-1, 1]."""
    a, _ = _split(test)
    b, _ = _split(reference)
    x = tonemap(a, exposure, operator) @ LUMA
    y = tonemap(b, exposure, operator) @ LUMA
    g = _gaussian_window()
    c1, c2 = (0.01 * 1.0) ** 2, (0.03 * 1.0) ** 2
    mx, my = _blur(x, g), _blur(y, g)
    sxx = _blur(x * x, g) - mx * mx
    syy = _blur(y * y, g) - my * my
    sxy = _blur(x * y, g) - mx * my
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return float(np.mean(s))


def flip(test, reference, exposure: float = 0.0, operator: str = "aces"):
    """Mean LDR-FLIP of the tone-mapped images (``flip-evaluator``), or None when not installed."""
    try:
        import flip_evaluator
    except ImportError:
        return None
    a, _ = _split(test)
    b, _ = _split(reference)
    ta = tonemap(a, exposure, operator).astype(np.float32)
    tb = tonemap(b, exposure, operator).astype(np.float32)
    _, mean, _ = flip_evaluator.evaluate(tb, ta, "LDR")
    return float(mean)


def compare(test, reference, exposure: float = 0.0, operator: str = "aces") -> dict:
    """Every metric of this module as a dict (``flip`` only when available)."""
    mask = coverage_mask(test, reference)
    out = {
        "relative_rmse": relative_rmse(test, reference, mask),
        "relmse": relmse(test, reference, mask),
        "ssim": ssim(test, reference, exposure, operator),
        "covered_pixels": int(mask.sum()),
    }
    f = flip(test, reference, exposure, operator)
    if f is not None:
        out["flip"] = f
    return out


def error_map(test, reference, vmax: float = 0.2):
    """Per-pixel relative luminance error ``|a - b| / (b + 0.01 mean(b))``, clipped to ``vmax``
    and divided by it: ``(H, W)`` in [0, 1]. Uncovered pixels are 0."""
    a, _ = _split(test)
    b, _ = _split(reference)
    mask = coverage_mask(test, reference)
    la, lb = a @ LUMA, b @ LUMA
    scale = 0.01 * (lb[mask].mean() if mask.any() else 1.0)
    e = np.abs(la - lb) / (np.abs(lb) + max(scale, 1e-12))
    return np.where(mask, np.clip(e / vmax, 0.0, 1.0), 0.0)


def _colormap(x):
    """Colours of ``x`` in [0, 1]: matplotlib's perceptually uniform 'inferno'."""
    import matplotlib

    return matplotlib.colormaps["inferno"](x)[..., :3]


def write_error_map(path, test, reference, vmax: float = 0.2):
    """Write the heat map of :func:`error_map` as a PNG (black 0 → yellow ``vmax`` relative)."""
    from sgbake.render.tonemap import write_png

    return write_png(path, _colormap(error_map(test, reference, vmax)))
