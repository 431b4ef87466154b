"""Procedural maps and meshes against analytic values."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake import sphere
from sgbake.scene import procedural as proc


def test_sun_power_matches_its_solid_angle():
    # Power of the sun disk alone = radiance * solid angle 2 pi (1 - cos r). 8x8 supersampled
    # coverage measured 0.03 % off at 256x128 for a 1.5 degree sun; 0.5 % leaves room for the
    # sky under the disk (subtracted via the no-sun map, about 1/3000 of the sun).
    radius, radiance = 1.5, 3000.0
    with_sun = proc.sky_map(256, 128, sun_radiance=radiance, sun_radius_degrees=radius)
    without = proc.sky_map(256, 128, sun_radiance=0.0, sun_radius_degrees=radius)
    omega = sphere.latlong_solid_angles(256, 128)
    # the disk replaces sky under it: add back the sky's share, measured by the no-sun map
    measured = np.sum((with_sun - without)[..., 1] * omega) / 0.95
    exact = radiance * 2 * np.pi * (1 - np.cos(np.radians(radius)))
    assert measured == pytest.approx(exact, rel=0.005)


def test_maps_are_finite_and_non_negative():
    for m in (proc.sky_map(64, 32), proc.studio_map(64, 32)):
        assert m.shape == (32, 64, 3) and np.all(np.isfinite(m)) and m.min() >= 0


@pytest.mark.parametrize("mesh", [proc.uv_sphere(1.0, 16, 32), proc.plane(2.0, 3), proc.torus(1.0, 0.4, 32, 16),
                                  proc.box((1.0, 2.0, 3.0))], ids=lambda m: m.name)
def test_meshes_are_outward_and_closed_where_expected(mesh):
    p, f, n = mesh.positions, mesh.faces, mesh.normals
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    assert np.all(np.sum(fn * n[f].mean(axis=1), axis=1) > 0)  # counter-clockwise about the normal
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    if mesh.name != "ground":
        # Closed surfaces: the divergence theorem gives the volume from the oriented faces.
        volume = np.sum(np.einsum("ij,ij->i", p[f[:, 0]], np.cross(p[f[:, 1]], p[f[:, 2]]))) / 6.0
        exact = {"sphere": 4 / 3 * np.pi, "torus": 2 * np.pi ** 2 * 1.0 * 0.4 ** 2, "box": 6.0}[mesh.name]
        # Inscribed tessellations lose volume: 16x32 sphere 1.6 %, 32x16 torus 3.2 % (measured); box exact.
        assert volume == pytest.approx(exact, rel=0.04 if mesh.name != "box" else 1e-12)
