"""The dynamic-occluder product on a scene with moving rigid occluders (benchmarks/dynamic_occluders.py's
scene, its first pose): at static receivers in the moving objects' shadow, ``V_ssdf x
lobe_visibility(spheres)`` is closer to the Embree reference (true posed meshes and the horizon)
than ``V_ssdf`` alone."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("embreex")

from benchmarks import dynamic_occluders as D  # noqa: E402

#: Measured on this pose (8 coverage-fitted spheres per object, R = 32, 1024 reference
#: directions, seed 3; 239 of 768 lobes shadowed, |V_ssdf - V_ref| > 0.05): over the shadowed
#: lobes the runtime's mean error is 0.099 against 0.304 for V_ssdf alone. The bounds leave 20 %
#: for changes of the fit, the SSDF and Embree's float32 rays, not room for the spheres being
#: ignored.
RUNTIME_BOUND = 0.12
#: The runtime's error over V_ssdf's on those lobes (measured 0.325).
RATIO_BOUND = 0.4
#: Mean change of the unshadowed lobes (|V_ssdf - V_ref| <= 0.02) by the sphere factor (measured
#: 0.0015 over 428 lobes).
CLEAR_BOUND = 0.004


@pytest.fixture(scope="module")
def pose_errors(tmp_path_factory):
    from sgbake.occluders.fit import fit_spheres
    from sgbake.occluders.params import SphereFitParams
    from sgbake.occluders.visibility import lobe_visibility
    from sgbake.visibility import bake_visibility
    from sgbake.visibility.asset import read_asset
    from sgbake.visibility.rays import RayScene
    from sgbake.visibility.reference import reference_visible_fraction

    scene = D.build_scene()
    transforms = D.pose_transforms(D.POSES[0])
    D.check_pose(transforms)
    out = tmp_path_factory.mktemp("ssdf")
    baked = bake_visibility(scene["static"], [0, 1], domain="vertex", resolution=D.RESOLUTION, out_dir=out,
                            skip_unoccluded=False)
    assets = [read_asset(r.path) for r in baked]
    spheres = np.concatenate([
        D.posed_spheres(fit_spheres(mesh, SphereFitParams(count=8, method="coverage", samples=10000),
                                    evaluate=False).spheres, *transforms[name])
        for name, mesh in scene["moving"].items()])
    moving = [D.posed(m, *transforms[k]) for k, m in scene["moving"].items()]
    world = RayScene(list(scene["static"]) + moving)

    rng = np.random.default_rng(3)
    mesh_i, vert_i = D.static_receivers(scene, transforms, rng, 96)
    pos = np.stack([scene["static"][m].positions[v] for m, v in zip(mesh_i, vert_i)])
    nrm = np.stack([scene["static"][m].normals[v] for m, v in zip(mesh_i, vert_i)])
    rec, axes, sharp = D.lobes_for(nrm, 2, rng)
    p, n = pos[rec], nrm[rec]
    v_ssdf = np.empty(len(rec))
    for m, asset in enumerate(assets):
        sel = mesh_i[rec] == m
        v_ssdf[sel] = asset.visible_fraction(vert_i[rec][sel], axes[sel], sharp[sel])
    v_ref = reference_visible_fraction(world, p, n, axes, sharp, n=1024)
    v_rt = v_ssdf * lobe_visibility(p, axes, sharp, spheres, normals=n)
    return v_ref, v_ssdf, v_rt


def test_runtime_beats_ssdf_alone_in_the_moving_shadow(pose_errors):
    v_ref, v_ssdf, v_rt = pose_errors
    shadowed = np.abs(v_ssdf - v_ref) > 0.05
    assert shadowed.sum() >= 40  # the pose puts the floor and the block in the objects' shadow
    err_rt = float(np.abs(v_rt - v_ref)[shadowed].mean())
    err_ssdf = float(np.abs(v_ssdf - v_ref)[shadowed].mean())
    assert err_rt < RUNTIME_BOUND, err_rt
    assert err_rt < RATIO_BOUND * err_ssdf, (err_rt, err_ssdf)


def test_runtime_does_not_darken_unshadowed_lobes(pose_errors):
    """Where the moving objects change nothing, the sphere factor must leave V_ssdf as it is."""
    v_ref, v_ssdf, v_rt = pose_errors
    clear = np.abs(v_ssdf - v_ref) <= 0.02
    assert float(np.abs(v_rt - v_ssdf)[clear].mean()) < CLEAR_BOUND
