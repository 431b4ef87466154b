"""Sphere-set fitting: quality bounds measured with the report (tests/occluders/test_metrics.py
checks the report itself), determinism, bad inputs, and the optimiser's gradient."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.errors import InputError, UsageError
from sgbake.io.meshes import Mesh, clean_mesh, load_mesh
from sgbake.occluders._fit_kernels import soft_union_loss
from sgbake.occluders.fit import fit_spheres
from sgbake.occluders.params import SphereFitParams
from sgbake.scene.procedural import icosphere, plane, torus

#: Small sample counts so that a fit takes a few seconds in tests.
QUICK = dict(samples=12000, rays=8000, iterations=45)


@pytest.fixture(scope="module")
def torus_fits():
    mesh = torus()
    return {m: fit_spheres(mesh, SphereFitParams(count=16, method=m, **QUICK)) for m in
            ("coverage", "optimized")}


def test_torus_quality_bound(torus_fits):
    """16 spheres on the torus (minor radius 0.4 of 1.4): measured 0.004 / 0.013 (mean / p95)."""
    rep = torus_fits["optimized"].report
    assert rep["visibility_error_mean"] < 0.01
    assert rep["visibility_error_p95"] < 0.04
    assert rep["volume_outside"] < 0.08 and rep["volume_uncovered"] < 0.10
    assert rep["hausdorff_mesh_to_spheres"] < 0.1 and rep["hausdorff_spheres_to_mesh"] < 0.1
    # the optimisation improves on its start, the greedy medial cover
    assert rep["visibility_error_mean"] < 0.7 * torus_fits["coverage"].report["visibility_error_mean"]


def test_one_sphere_fits_a_sphere_mesh():
    fit = fit_spheres(icosphere(4, radius=2.0, center=(1.0, -3.0, 0.5)),
                      SphereFitParams(count=1, **QUICK))
    c, r = fit.spheres[0, :3], fit.spheres[0, 3]
    assert np.linalg.norm(c - [1.0, -3.0, 0.5]) < 0.02 * 2.0
    assert r == pytest.approx(2.0, rel=0.02)
    assert fit.report["visibility_error_mean"] < 0.01
    assert fit.spheres.dtype == np.float64 and fit.spheres.shape == (1, 4)


def test_fit_is_deterministic():
    mesh = torus(rings=24, sides=12)
    p = SphereFitParams(count=8, samples=4000, rays=2000, iterations=15)
    a = fit_spheres(mesh, p, evaluate=False)
    b = fit_spheres(mesh, p, evaluate=False)
    assert a.spheres.tobytes() == b.spheres.tobytes()
    c = fit_spheres(mesh, p.replace(seed=1), evaluate=False)
    assert c.spheres.tobytes() != a.spheres.tobytes()
    # the optimiser sums in fixed blocks: the thread count changes nothing
    t = fit_spheres(mesh, p.replace(threads=2), evaluate=False)
    assert t.spheres.tobytes() == a.spheres.tobytes()
    assert p.replace(threads=2).digest() == p.digest()


def test_fit_in_the_mesh_coordinates():
    """Scaling and moving the mesh scales and moves the spheres (the fit is frame-free)."""
    mesh = torus(rings=24, sides=12)
    p = SphereFitParams(count=8, samples=4000, rays=2000, iterations=15)
    a = fit_spheres(mesh, p, evaluate=False).spheres
    moved = Mesh(mesh.positions * 1000.0 + [5e3, 0.0, -2e3], mesh.faces, mesh.normals, name="big")
    b = fit_spheres(moved, p, evaluate=False).spheres
    np.testing.assert_allclose(b[:, :3], a[:, :3] * 1000.0 + [5e3, 0.0, -2e3], rtol=0, atol=1e-6 * 1000)
    np.testing.assert_allclose(b[:, 3], a[:, 3] * 1000.0, rtol=1e-6)


def test_bad_inputs():
    with pytest.raises(InputError, match="flat|no volume"):
        fit_spheres(plane(2.0, 4), SphereFitParams(count=4))
    p = icosphere(1).positions
    with pytest.raises(InputError, match="no volume"):
        fit_spheres(Mesh(p, np.array([[0, 1, 2]]), p), SphereFitParams(count=4))
    for bad in (0, 1000000):
        with pytest.raises(UsageError, match="--count"):
            SphereFitParams(count=bad).check()
    with pytest.raises(UsageError, match="--method"):
        SphereFitParams(method="kmeans").check()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(1, 6), tau=st.floats(0.003, 0.1))
def test_soft_union_gradient_against_finite_differences(seed, m, tau):
    rng = np.random.default_rng(seed)
    spheres = np.concatenate([rng.normal(size=(m, 3)) * 0.5, rng.uniform(0.1, 0.6, (m, 1))], axis=1)
    n = 400
    o = rng.normal(size=(n, 3)) * 0.8
    d = np.zeros((n, 3))
    d[n // 2:] = rng.normal(size=(n - n // 2, 3))
    d[n // 2:] /= np.linalg.norm(d[n // 2:], axis=1, keepdims=True)
    o[n // 2:] -= 2.0 * d[n // 2:]
    y = (rng.random(n) < 0.4).astype(np.float64)
    w = np.full(n, 1.0 / n)
    loss, grad = soft_union_loss(spheres, o, d, y, w, tau)
    assert np.isfinite(loss) and np.all(np.isfinite(grad))
    h = 1e-6
    for k in range(m):
        for c in range(4):
            e = np.zeros_like(spheres)
            e[k, c] = h
            lp, _ = soft_union_loss(spheres + e, o, d, y, w, tau)
            lm, _ = soft_union_loss(spheres - e, o, d, y, w, tau)
            assert grad[k, c] == pytest.approx((lp - lm) / (2 * h), rel=1e-3, abs=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bun_zipper.ply", "dragon_vrip_res3.ply", "teapot.obj"])
def test_shared_meshes_meet_the_targets(shared_data, name):
    """The acceptance targets at the default 64 spheres: mean <= 0.03, p95 <= 0.10."""
    path = shared_data / "meshes" / name
    if not path.exists():
        pytest.skip(f"{path} is not present")
    mesh, _ = clean_mesh(load_mesh(path))
    rep = fit_spheres(mesh, SphereFitParams()).report
    assert rep["visibility_error_mean"] <= 0.03
    assert rep["visibility_error_p95"] <= 0.10
