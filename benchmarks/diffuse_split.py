"""Where the Cornell box's diffuse error comes from (decision 212): on the interior pixels of
``benchmarks/interior.py``'s view, noise-free quadratures of the diffuse radiance with Embree
visibility, against each other and against the two Monte Carlo references:

* **A, the map**: ``kd/π ∫ L V cos`` over the dome's own map (box-averaged to 256 x 128 texels,
  exact solid angles) — the reference's expectation, up to the quadrature;
* **B, the mixture**: the same with the lobes' radiance ``Σ μ_k G_k`` (each texel's mean over 4 x 4
  sub-directions) — which equals the split ``Σ_k E_k V_k`` with the exact cosine-weighted
  visible fraction of each lobe;
* **B for fits of more lobes** (``sgbake.lighting.fit.fit_mixture`` on the same map);
* **GL**: the preview image of the bake.

``python -m benchmarks.diffuse_split [--full]`` (quick: empty_warehouse_01; full: it and
pedestrian_overpass, fits of 64 and 128 lobes). Needs the shared meshes and maps.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.interior import FULL_MAPS, SIZE, _data, _place_camera

#: The quadrature's lat-long size and the sub-directions per texel side for the lobes.
WIDTH, HEIGHT, SUB = 256, 128, 4
#: Pixels traced per block (block x WIDTH x HEIGHT rays at most).
BLOCK = 32


def _bake(root: Path, envmap: Path, spp: int):
    exe = str(Path(sys.executable).with_name("sgbake"))
    subprocess.run([exe, "scene", "--env", str(envmap), "--mesh", str(_data() / "meshes" / "CornellBox-Original.obj"),
                    "-o", str(root / "scene.usda"), "-q"], check=True)
    _place_camera(root / "scene.usda")
    subprocess.run([exe, "bake", str(root / "scene.usda"), "-o", str(root / "out"), "-q"], check=True)
    layer = root / "out" / "scene.sgbake.usda"
    subprocess.run([exe, "render", str(layer), "-o", str(root / "gl.exr"), "--size", str(SIZE), "-q"], check=True)
    for seed in (3, 4):
        subprocess.run([exe, "render", str(layer), "-o", str(root / f"ref{seed}.exr"), "--size", str(SIZE),
                        "--reference", "--spp", str(spp), "--seed", str(seed), "-q"], check=True)
    return layer


def _mixture_texels(axis, sharpness, amplitude, dirs_fine, omega_fine):
    """Each quadrature texel's mean of ``Σ μ G`` over its SUB x SUB sub-directions: ``(N, 3)``."""
    m = np.zeros(dirs_fine.shape[:2] + (3,))
    for xi, eta, mu in zip(axis, sharpness, amplitude):
        m += np.exp(-0.5 * eta * np.sum((dirs_fine - xi) ** 2, axis=-1))[..., None] * mu
    total = (m * omega_fine[..., None]).reshape(HEIGHT, SUB, WIDTH, SUB, 3).sum(axis=(1, 3)).reshape(-1, 3)
    return total / omega_fine.reshape(HEIGHT, SUB, WIDTH, SUB).sum(axis=(1, 3)).reshape(-1, 1)


def _quadrature(env):
    """``(directions (N, 3) world, solid angles (N,), map radiance (N, 3), fine directions, fine
    solid angles)``: the map box-averaged to WIDTH x HEIGHT with exact texel solid angles."""
    from sgbake.sphere import latlong_directions, latlong_solid_angles

    rad = env.radiance
    h0, w0 = rad.shape[:2]
    om0 = latlong_solid_angles(w0, h0) * np.ones((1, w0))
    fy, fx = h0 // HEIGHT, w0 // WIDTH
    omega = om0.reshape(HEIGHT, fy, WIDTH, fx).sum(axis=(1, 3))
    radiance = (rad * om0[..., None]).reshape(HEIGHT, fy, WIDTH, fx, 3).sum(axis=(1, 3)) / omega[..., None]
    dirs = latlong_directions(WIDTH, HEIGHT).reshape(-1, 3) @ env.to_world.T
    fine = latlong_directions(SUB * WIDTH, SUB * HEIGHT) @ env.to_world.T
    fine_omega = latlong_solid_angles(SUB * WIDTH, SUB * HEIGHT) * np.ones((1, SUB * WIDTH))
    return dirs, omega.reshape(-1), radiance.reshape(-1, 3), fine, fine_omega


def decompose(layer: Path, root: Path, fits=()) -> dict:
    """The errors of A, B (the bake's lobes and ``fits`` lobe counts) and GL (module docstring)."""
    from benchmarks.render import interior_mask, primary_hits
    from sgbake.io.images import read_image
    from sgbake.io.meshes import Mesh
    from sgbake.lighting.fit import fit_mixture
    from sgbake.render.scene_input import load_inputs, preview_lighting, reference_environment
    from sgbake.render.shade import preview_surface_terms
    from sgbake.visibility.rays import RayScene

    inputs = load_inputs(layer)
    light = preview_lighting(inputs, 32)
    env = reference_environment(inputs)
    hits, mat, _ = primary_hits(inputs, SIZE, SIZE)
    mask = (interior_mask(mat) & (mat >= 0)).reshape(-1)
    pix = np.flatnonzero(mask)
    rows = np.searchsorted(np.flatnonzero(hits.mask), pix)
    points, normals = hits.points[rows], hits.shading_normals[rows]
    kds = [np.asarray(preview_surface_terms(m)[0], np.float64) for m in inputs.materials]
    kd = np.array([kds[m] for m in mat.reshape(-1)[pix]])
    dirs, omega, radiance, fine, fine_omega = _quadrature(env)
    mixtures = {f"bake, K = {len(light.sharpness)}": (light.axis, light.sharpness, light.amplitude * light.scale)}
    for k in fits:
        fit = fit_mixture(env.radiance, int(k), to_world=env.to_world)
        mixtures[f"fit, K = {k}"] = (fit.axis, fit.sharpness, fit.amplitude * light.scale)
    mix = {name: _mixture_texels(*m, fine, fine_omega) for name, m in mixtures.items()}
    rays = RayScene([Mesh(np.asarray(m[0], np.float64), np.asarray(m[2], np.int64), np.asarray(m[1], np.float64))
                     for m in inputs.meshes])
    eps = 1e-4 * float(np.linalg.norm(np.ptp(np.concatenate([m[0] for m in inputs.meshes]), axis=0)))
    terms = {"A": [], **{name: [] for name in mix}}
    for lo in range(0, len(pix), BLOCK):
        p, n = points[lo:lo + BLOCK], normals[lo:lo + BLOCK]
        cos = n @ dirs.T  # (b, N)
        up = cos > 0
        b_idx, d_idx = np.nonzero(up)
        visible = np.zeros(up.shape, bool)
        visible[b_idx, d_idx] = ~rays.occluded(p[b_idx] + eps * n[b_idx], dirs[d_idx])
        wv = np.where(visible, cos, 0.0) * omega / np.pi
        terms["A"].append(wv @ radiance)
        for name, m in mix.items():
            terms[name].append(wv @ m)
    t = {k: np.concatenate(v) for k, v in terms.items()}
    images = {"A: the map, exact visibility": t["A"],
              **{f"B: the mixture ({name}), exact visibility": t[name] for name in mix}}
    images = {k: kd * v for k, v in images.items()}

    def read(name):
        return np.asarray(read_image(root / name)[0][..., :3], np.float64).reshape(-1, 3)[pix]

    images["GL preview"] = read("gl.exr")
    r3, r4 = read("ref3.exr"), read("ref4.exr")
    ref = 0.5 * (r3 + r4)
    noise2 = float(np.sum((r3 - r4) ** 2) / np.sum(ref ** 2)) / 4.0
    exact = images["A: the map, exact visibility"]
    out = {}
    for name, img in images.items():
        against_ref = float(np.sum((img - ref) ** 2) / np.sum(ref ** 2))
        out[name] = {"vs_map_exact": float(np.sqrt(np.sum((img - exact) ** 2) / np.sum(exact ** 2))),
                     "vs_reference": float(np.sqrt(max(0.0, against_ref - noise2))),
                     "mean_over_map_exact": float(img.sum() / exact.sum())}
    return {"pixels": int(len(pix)), "noise": float(np.sqrt(noise2)), "rows": out}


def run(mode: str = "quick") -> dict:
    maps = [m for m in sorted((_data() / "envmaps").glob("*.hdr")) if m.name in FULL_MAPS]
    title = "The Cornell box's diffuse error, decomposed"
    if not (_data() / "meshes" / "CornellBox-Original.obj").exists() or not maps:
        return {"stage": "diffuse_split", "title": title, "mode": mode, "rows": [],
                "notes": ["the shared Cornell box or maps are absent: nothing measured"]}
    maps = maps[:1] if mode == "quick" else maps
    fits = () if mode == "quick" else (64, 128)
    rows, table = [], ["| map | image | vs A (map exact) | vs MC reference, corrected | mean / A |",
                       "| --- | --- | --- | --- | --- |"]
    for envmap in maps:
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp)
            result = decompose(_bake(root, envmap, 128 if mode == "quick" else 512), root, fits)
        for name, m in result["rows"].items():
            rows.append({"setting": {"map": envmap.name, "image": name}, "baseline": None, "group": envmap.stem,
                         "time_s": 0.0, "error": m["vs_map_exact"], "error_name": "rel. RMSE vs A (map exact)",
                         "metrics": dict(m, pixels=result["pixels"], reference_noise=result["noise"])})
            table.append(f"| {envmap.stem} | {name} | {100 * m['vs_map_exact']:.2f} % | "
                         f"{100 * m['vs_reference']:.2f} % | {m['mean_over_map_exact']:.3f} |")
    return {"stage": "diffuse_split", "title": title, "mode": mode, "rows": rows, "pareto": False,
            "tables": {"diffuse split": "\n".join(table)},
            "notes": [f"{SIZE}x{SIZE}, interior pixels, quadrature over {WIDTH}x{HEIGHT} map texels; decision 212"]}


def main(argv=None):
    from benchmarks.harness import stage_main

    return stage_main(run, "The Cornell box's diffuse error, decomposed", argv)


if __name__ == "__main__":
    main()
