"""Where a glossy sphere's image error comes from: the render benchmark's shared-map scenes with
each approximation of ``sgShade``'s specular term replaced by its exact counterpart.

``python -m benchmarks.glossy_budget [--maps studio_small_03,moonless_golf] [--size 64]
[--tables 4x32x32,5x32x32] [--base-size 128]``: for every shared map (resampled to 128 x 64, as
``benchmarks/render.py`` does), a GGX sphere of roughness 0.2 and 0.5 (the render benchmark's
``glossy`` materials), relative RMSE against the noise-free texel quadrature of eq. (13)
(:func:`sgbake.render.budget.exact_image`'s pieces) of:

* ``lobes``: the BRDF table's lobes under exactly convolved light, ``Σ_j ∫ L G_j`` by the same
  quadrature (the table's own error: lobe form, J, interpolation between nodes);
* ``clamp``: the same with each lobe's light convolved at ``min(eta_j, eta_0)``, ``eta_0`` the
  chain's sharpest level (what a chain exact at its levels could give);
* ``chain``: the Python twin of ``sgShade`` (:func:`sgbake.render.shade.sg_shade`, the three-level
  ``P``) with the exact diffuse term (the lighting fit's share of a glossy-0.05-kd image is below
  0.03 %, so it is left out);
* ``chain vs clamp``: the image with the chain's ``P`` at the clamped sharpness against the image
  ``clamp`` (the chain against quadrature of its own source map, where the runtime reads it).

Not a pass/fail stage of the suite (minutes per map; diagnostics for decision 230). The tables are
fitted in the process (``sgbake.render.inputs.brdf_lut``: about 1 minute each at 32 x 32).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "render"))

#: The render benchmark's glossy materials (benchmarks/render.py, ``MATERIALS``).
KD = np.full(3, 0.05)
F0 = np.array([0.9, 0.8, 0.7])
ROUGHNESS = (0.2, 0.5)


def sphere_points(size: int):
    """Shading normals and view directions of the render benchmark's unit sphere at ``size``²."""
    from render_helpers import scene_of, uv_sphere

    from sgbake.render.camera import Camera
    from sgbake.render.reference import Materials, intersect

    v, n, f = uv_sphere(rings=32, segments=64)
    cam = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
    origins, dirs = cam.rays(size, size)
    scene = scene_of((v, n, f, 0), materials=Materials.single(kd=KD, f0=F0, roughness=0.2))
    hits = intersect(scene, origins.reshape(-1, 3), dirs.reshape(-1, 3))
    return hits.shading_normals, hits.wo


def lobe_light(normals, axis, sharpness, weight, cells):
    """``Σ_j weight_j ∫ L G_j / ∫ G_j`` by quadrature of ``cells`` (lobes ``(J, N, 3)``, ``(J, N)``,
    ``weight (J, N, 3)`` = each lobe's integral): ``(N, 3)``."""
    from sgbake.render import budget

    conv, gint, _ = budget.lobe_convolutions(normals, axis, sharpness, *cells)
    return np.sum(weight * conv / gint[..., None], axis=0)


def decompose(px, lut, normals, views, roughness, base_size: int = 128):
    """The rows of the module docstring for one map ``px`` (H, 2H, 3), one table and roughness."""
    from sgbake import sg
    from sgbake.render import budget
    from sgbake.render.inputs import Lighting, prefiltered_from_latlong
    from sgbake.render.shade import prefiltered

    cells = budget.cells(px, 4 if roughness < 0.35 else 2)
    diffuse = KD / np.pi * budget.exact_irradiance(normals, *cells)
    total = diffuse + budget.exact_specular(normals, views, roughness, F0, *cells)
    chain = prefiltered_from_latlong(px, base_size=base_size, levels=int(np.log2(base_size)) + 1)
    light = Lighting(np.array([[0.0, 1.0, 0.0]]), np.ones(1), np.zeros((1, 3)), chain)
    axis, eta, amp = lut.lobes(normals, views, roughness, F0)
    if lut.exact_cosine:
        from sgbake.brdf.lut import cosine_lobes

        axis, eta, weight = cosine_lobes(axis, eta, amp, normals[None])
    else:
        weight = sg.integral(eta, amp)
    clamped = np.minimum(eta, chain.sharpness[0])
    exact_clamped = diffuse + lobe_light(normals, axis, clamped, weight, cells)
    chain_clamped = diffuse + np.sum(weight * prefiltered(light, axis, clamped, "quadratic"), axis=0)
    twin = diffuse + np.sum(weight * prefiltered(light, axis, eta, "quadratic"), axis=0)
    rel = budget.relative_rmse
    return {"lobes": rel(diffuse + lobe_light(normals, axis, eta, weight, cells), total),
            "clamp": rel(exact_clamped, total), "chain": rel(twin, total),
            "chain vs clamp": rel(chain_clamped, exact_clamped),
            "sharpest lobe": float(eta.max()), "sharpest level": float(chain.sharpness[0])}


def main(argv=None):
    from sgbake.lighting.environment import load_environment, resample_latlong
    from sgbake.render.inputs import brdf_lut

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", default="", help="comma-separated name parts (default: every shared map)")
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--tables", default="4x32x32", help="comma-separated JxCOSxROUGHNESS")
    parser.add_argument("--base-size", type=int, default=128)
    args = parser.parse_args(argv)
    root = Path(__file__).resolve().parents[2] / "shared" / "data" / "envmaps"
    maps = [p for p in sorted(root.glob("*.hdr")) if not args.maps or any(m in p.stem for m in args.maps.split(","))]
    if not maps:
        raise SystemExit(f"no shared maps under {root}")
    tables = {}
    for spec in args.tables.split(","):
        j, c, r = (int(x) for x in spec.split("x"))
        t0 = time.perf_counter()
        tables[spec] = brdf_lut(j, resolution=(c, r))
        print(f"table J={j} {c}x{r}: {time.perf_counter() - t0:.0f} s", flush=True)
    normals, views = sphere_points(args.size)
    print(f"{'map':24s} {'rough':>5s} {'table':>8s} {'lobes':>6s} {'clamp':>6s} {'chain':>6s} {'ch-vs-cl':>8s}  (%)")
    for path in maps:
        env, _ = load_environment(path)
        px = np.asarray(resample_latlong(np.asarray(env, np.float64), 128), np.float64)
        for rough in ROUGHNESS:
            for spec, lut in tables.items():
                r = decompose(px, lut, normals, views, rough, args.base_size)
                print(f"{path.stem:24s} {rough:5.2f} {spec:>8s} {100 * r['lobes']:6.2f} {100 * r['clamp']:6.2f} "
                      f"{100 * r['chain']:6.2f} {100 * r['chain vs clamp']:8.2f}", flush=True)


if __name__ == "__main__":
    main()
