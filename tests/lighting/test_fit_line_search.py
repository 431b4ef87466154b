"""The lobe fit survives nlopt's generic failure (``nlopt.runtime_error``: L-BFGS's line search
giving up), which nlopt 2.9+ raises instead of Python's RuntimeError. Small procedural skies with a
sun 200x the sky made ``sgbake bake`` die with an internal error (the worker's exception could not
even be pickled back); the best point seen is a valid fit, and is returned."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake import sphere
from sgbake.lighting.fit import fit_mixture
from sgbake.lighting.metrics import fit_errors


def _sun_sky(zenith_deg, radius_deg, h=32, peak=200.0):
    d = sphere.latlong_directions(2 * h, h)
    sun = np.array([np.sin(np.radians(zenith_deg)), np.cos(np.radians(zenith_deg)), 0.0])
    img = np.where(d[..., 1:2] > 0, 0.55, 0.25) * np.ones(3)
    img[d @ sun >= np.cos(np.radians(radius_deg))] = peak
    return img


@pytest.mark.parametrize("zenith, radius", [(14.0, 4.0), (60.0, 4.0)])
def test_fit_to_error_completes_where_the_line_search_gives_up(zenith, radius):
    env = _sun_sky(zenith, radius)
    fit = fit_mixture(env, max_error=0.05)
    assert np.all(np.isfinite(fit.axis)) and np.all(np.isfinite(fit.sharpness)) and np.all(fit.amplitude >= 0)
    err = fit_errors(env, fit)["radiance"]
    one = fit_errors(env, fit_mixture(env, lobes=1))["radiance"]
    assert np.isfinite(err) and err < one  # more lobes than one, and better than one
