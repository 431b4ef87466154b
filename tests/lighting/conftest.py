"""Small synthetic maps for the lighting tests (sizes keep the directory under a minute)."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake import sphere


def sg_map(width, axes, sharp, amps, floor=0.0):
    """A lat-long map made of known SG lobes (plus a constant floor): ``(W/2, W, 3)`` float32."""
    d = sphere.latlong_directions(width, width // 2)
    out = np.full(d.shape[:2] + (3,), float(floor))
    for a, e, m in zip(axes, sharp, amps):
        out += np.exp(-0.5 * e * np.sum((d - np.asarray(a)) ** 2, axis=-1))[..., None] * np.asarray(m)
    return out.astype(np.float32)


@pytest.fixture
def sun_map():
    """A sky-like map: broad blue sky, a ground bounce and a sharp, 1e4-bright sun."""
    rng = np.random.default_rng(3)
    img = sg_map(128, [sphere.normalize([0.3, 0.8, 0.5]), [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]],
                 [3000.0, 1.5, 2.0], [[1e4, 9e3, 7e3], [0.4, 0.6, 1.0], [0.2, 0.15, 0.1]], 0.05)
    return (img * (1.0 + 0.05 * rng.random(img.shape))).astype(np.float32)
