"""Which lobe sharpness the runtime looks up for a given roughness: the range the prefiltered
chain must cover for a scene's specular materials.

The runtime reads the chain at the sharpness of each specular lobe of the BRDF table, that is of
the product of the warped NDF lobe (sharpness ``eta_w = eta_ndf / (4 n.v)``; Wang et al. 2009,
"All-frequency rendering of dynamic, spatially-varying reflectance", sec. 4) and the cosine lobe
(:data:`sgbake.sg.COSINE_SHARPNESS`): its sharpness lies in ``[eta_w - 2.133, eta_w + 2.133]``.
"""

from __future__ import annotations

import numpy as np

from sgbake.sg import COSINE_SHARPNESS

#: Roughness below which the NDF lobe's sharpness stops growing here: UsdPreviewSurface allows
#: roughness 0, where the lobe is a delta; 0.01 (alpha = 1e-4) gives a finite sharpness of 2e8.
ROUGHNESS_FLOOR = 0.01

#: The chain covers the lobes of views with ``n.v >= NDOTV_MIN``. The BRDF table itself runs to
#: ``n.v = 0.01`` (:data:`sgbake.brdf.lut.COS_MIN`); at more grazing views than 0.1 a lobe can
#: be sharper than the chain's top level and reads that level, i.e. up to 10x blurrier than the
#: lobe — a region a few pixels wide at silhouettes, where the Fresnel-weighted highlight is
#: foreshortened anyway. Covering it would need a chain level ten times sharper (a face 3.2x
#: larger, 10x the bytes) for every glossy scene.
NDOTV_MIN = 0.1

#: Factor by which the J fitted lobes of a BRDF table may be sharper or broader than the single
#: NDF lobe ``2/alpha^2``. Fits of 3-4 lobes to GGX spread their sharpness over about 3x either
#: side of it; 4 keeps every lookup on the chain.
LOBE_SPREAD = 4.0


def ndf_sharpness(roughness):
    """Sharpness of the GGX NDF as one SG: ``2 / alpha^2`` with ``alpha = roughness^2``
    (Wang et al. 2009; the form BakingLab uses). Roughness is clamped below at
    :data:`ROUGHNESS_FLOOR`."""
    r = np.maximum(np.asarray(roughness, np.float64), ROUGHNESS_FLOOR)
    alpha = r * r
    return 2.0 / (alpha * alpha)


def lookup_sharpness_range(roughness_values):
    """``(low, high)``: the sharpness of every lobe the runtime looks up for these roughness
    values,

    ``[min eta_ndf / 4 / LOBE_SPREAD - 2.133, max eta_ndf / (4 NDOTV_MIN) * LOBE_SPREAD + 2.133]``

    (``eta_ndf / 4`` is the warped lobe at normal view). ``None`` when the list is empty.
    """
    values = np.asarray(list(roughness_values), np.float64)
    if values.size == 0:
        return None
    eta = ndf_sharpness(values)
    lo = float(eta.min() / 4.0 / LOBE_SPREAD - COSINE_SHARPNESS)
    hi = float(eta.max() / (4.0 * NDOTV_MIN) * LOBE_SPREAD + COSINE_SHARPNESS)
    return lo, hi
