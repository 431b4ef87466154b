"""Where a diffuse example's shadowed-irradiance error comes from: ``sgShade``'s diffuse term
rebuilt from exact pieces, one approximation at a time (decision 231).

``python -m benchmarks.diffuse_budget [--example diffuse] [--spp 256] [--rays 256]``: bakes the
example through the CLI with its defaults, renders the GL preview and two Monte Carlo references
(seeds 3 and 4), and on the interior pixels (benchmarks/render.py's mask) prints the
noise-corrected relative RMSE against the seed-3 reference of:

* the GL image (the runtime as shipped);
* the lobes' triple product, exact: ``kd/pi Σ_k ∫ G_k max(0, n.w) V`` (vMF samples of ``G_k``,
  Embree visibility): the lighting fit's share;
* eq. (17)'s split with exact visibility: ``kd/pi Σ_k E_k V_k``, ``E_k`` Tokuyoshi's closed form
  (the runtime's), ``V_k`` the visible fraction of the product lobe ``G_k × cosine SG`` by vMF
  rays (what the runtime asks the SSDF for, answered exactly);
* the estimator's 32 taps (:func:`sgbake.visibility.runtime.lobe_taps`) with exact binary
  visibility at each tap (Embree rays): its quadrature, with a perfect distance field;
* the runtime's estimator (:func:`sgbake.visibility.runtime.lobe_visible_fraction`) on an SSDF
  baked at each pixel's own point (ray maps of 48 (the bake's) and 96 a side, stored 16 (the
  bake's) and 48, unquantized): the estimator without the vertex or texel interpolation;
* no visibility at all.

Not a pass/fail stage of the suite (a few minutes; diagnostics for the runtime's error budget).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def _product_lobe(axis, sharpness, normals):
    """The diffuse product lobe ``G_k × cosine SG`` at every point (Iwasaki 2013, eq. (2)-(5)):
    ``(axis (N, 3), sharpness (N,))``."""
    from sgbake import sg

    pv = sharpness * axis[None] + sg.COSINE_SHARPNESS * normals
    pr = np.linalg.norm(pv, axis=-1)
    return pv / np.maximum(pr, 1e-12)[:, None], np.maximum(pr, 1e-4)


def decompose(baked, images, size, rays_per_lobe: int = 256):
    """The rows above for a baked layer and its ``images`` (paths of ``gl``, ``ref3``, ``ref4``)."""
    from benchmarks.render import interior_mask, primary_hits
    from sgbake import sg
    from sgbake.io.images import read_image
    from sgbake.io.meshes import Mesh
    from sgbake.render.scene_input import load_inputs, preview_lighting
    from sgbake.visibility.params import SsdfParams
    from sgbake.visibility.rays import RayScene
    from sgbake.visibility.reference import vmf_directions
    from sgbake.visibility.runtime import lobe_taps, lobe_visible_fraction
    from sgbake.visibility.ssdf import add_gutter, tile_bilinear
    from sgbake.visibility.trace import bake_ssdf

    w, h = size
    inputs = load_inputs(baked)
    hits, mat, params = primary_hits(inputs, w, h)
    sel = interior_mask(mat).reshape(-1) & (mat.reshape(-1) >= 0)
    rows = (np.cumsum(hits.mask) - 1)[sel]
    p, n = hits.points[rows], hits.shading_normals[rows]
    kd = np.array([params[m][0] for m in mat.reshape(-1)[sel]]) / np.pi
    img = {k: np.asarray(read_image(v)[0][..., :3], np.float64).reshape(-1, 3)[sel] for k, v in images.items()}
    light = preview_lighting(inputs)
    axis, eta, mu = (np.asarray(x, np.float64) for x in (light.axis, light.sharpness, light.amplitude))
    scale = np.asarray(light.scale, np.float64)
    scene = RayScene([Mesh(positions=m[0], faces=m[2], normals=m[1], name=f"m{k}") for k, m in enumerate(inputs.meshes)])
    irradiance = sg.irradiance_tokuyoshi(axis[None], eta[None], mu[None], n[:, None, :])  # (N, K, 3)
    origin = np.repeat(p + scene.epsilon * n, rays_per_lobe, axis=0)

    def visible(dirs):
        return ~scene.occluded(origin, dirs.reshape(-1, 3)).reshape(len(p), rays_per_lobe)

    terms = {k: np.zeros((len(p), 3)) for k in ("triple", "split", "taps", "none")}
    for k in range(len(eta)):
        paxis, peta = _product_lobe(axis[k], eta[k], n)
        d = vmf_directions(paxis, peta, rays_per_lobe)
        above = np.einsum("nk,nrk->nr", n, d) > 0
        terms["split"] += irradiance[:, k] * (above & visible(d)).mean(1)[:, None]
        taps = lobe_taps(paxis, peta)
        tap_origin = np.repeat(p + scene.epsilon * n, taps.shape[1], axis=0)
        tap_visible = (np.einsum("nk,ntk->nt", n, taps) > 0) & ~scene.occluded(
            tap_origin, taps.reshape(-1, 3)).reshape(taps.shape[:2])
        terms["taps"] += irradiance[:, k] * tap_visible.mean(1)[:, None]
        d = vmf_directions(np.broadcast_to(axis[k], n.shape), np.full(len(p), eta[k]), rays_per_lobe)
        cosine = np.maximum(np.einsum("nk,nrk->nr", n, d), 0.0)
        terms["triple"] += sg.integral(eta[k], mu[k])[None] * (cosine * visible(d)).mean(1)[:, None]
        terms["none"] += irradiance[:, k]
    for resolution, stored in ((SsdfParams.BAKE_RESOLUTION, 16), (SsdfParams.BAKE_RESOLUTION, 48), (96, 16), (96, 48)):
        maps, _ = bake_ssdf(scene, p, n, resolution, stored)
        tiles, idx = add_gutter(maps, stored), np.arange(len(p))

        def distance(dirs):
            ix = idx if dirs.ndim == 2 else np.broadcast_to(idx[:, None], dirs.shape[:-1])
            return tile_bilinear(tiles, ix, dirs, stored)
        est = np.zeros((len(p), 3))
        for k in range(len(eta)):
            paxis, peta = _product_lobe(axis[k], eta[k], n)
            est += irradiance[:, k] * lobe_visible_fraction(distance, paxis, peta, n)[:, None]
        terms[f"estimator {resolution} {stored}"] = est

    ref = img["ref3"]
    noise = float(np.sqrt(np.sum((img["ref4"] - ref) ** 2) / np.sum(ref ** 2)) / np.sqrt(2.0))

    def corrected(a):
        r = float(np.sqrt(np.sum((a - ref) ** 2) / np.sum(ref ** 2)))
        return float(np.sqrt(max(0.0, r * r - noise * noise)))
    labels = {"triple": "exact triple product per lobe (the lighting fit's share)",
              "split": "eq. (17) split, E_k (Tokuyoshi) x exact V_k of the product lobe",
              "taps": "the estimator's 32 taps with exact binary visibility at each tap",
              **{f"estimator {r} {s}": f"the runtime's estimator on a per-pixel SSDF (R {r}, stored {s}, unquantized)"
                 for r in (SsdfParams.BAKE_RESOLUTION, 96) for s in (16, 48)},
              "none": "no visibility"}
    out = {"pixels": int(sel.sum()), "reference noise": noise, "GL image": corrected(img["gl"])}
    for key, label in labels.items():
        out[label] = corrected(kd * terms[key] * scale)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--example", default="diffuse")
    parser.add_argument("--spp", type=int, default=256)
    parser.add_argument("--rays", type=int, default=256, help="vMF rays per lobe and pixel")
    parser.add_argument("--size", default="128x96")
    args = parser.parse_args(argv)
    exe = str(Path(sys.executable).with_name("sgbake"))
    size = tuple(int(x) for x in args.size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        subprocess.run([exe, "example", args.example, "-o", str(d / "ex"), "-q"], check=True)
        subprocess.run([exe, "bake", str(d / "ex" / "scene.usda"), "-o", str(d / "baked"), "-q"], check=True)
        baked = next((d / "baked").glob("*.sgbake.usda"))
        images = {}
        for key, extra in (("gl", []), ("ref3", ["--reference", "--spp", str(args.spp), "--seed", "3"]),
                           ("ref4", ["--reference", "--spp", str(args.spp), "--seed", "4"])):
            images[key] = d / f"{key}.exr"
            subprocess.run([exe, "render", str(baked), "-o", str(images[key]), "--size", args.size, "-q", *extra],
                           check=True)
        result = decompose(baked, images, size, args.rays)
    print(f"{args.example}, {result.pop('pixels')} interior pixels, {args.spp} spp x 2 "
          f"(noise {100 * result.pop('reference noise'):.2f} %), noise-corrected")
    for label, value in result.items():
        print(f"  {100 * value:6.2f} %  {label}")


if __name__ == "__main__":
    main()
