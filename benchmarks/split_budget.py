"""Where a glossy example's image error comes from: the specular term of ``sgShade`` rebuilt from
exact pieces, one approximation at a time (docs/runtime.md, "Accuracy"; docs/decisions/064-bent-lookup.md).

``python -m benchmarks.split_budget [--example studio] [--brdf-lobes 4] [--spp 4096]``: bakes the
example through the CLI, renders the GL preview and two Monte Carlo references (seeds 5 and 6),
and on the interior pixels of the specular material prints the relative RMSE against the
references' mean of:

* the GL image (the runtime as shipped);
* the exact triple product ``Σ_j ∫ L G_j V`` per BRDF lobe (vMF-sampled, Embree visibility): the
  lobes' own error;
* eq. (20)'s split ``(∫ L G_j)(∫ G_j V)/∫ G_j`` with both factors exact; then with the chain's
  ``P``; without visibility;
* the split with ``P`` looked up at the mean direction of the lobe's visible part ("bent"): what a
  runtime that knew the SSDF's gradient could reach.

Not a pass/fail stage of the suite (a few minutes; diagnostics for the runtime's error budget).
Specular-only materials (metallic) are assumed: the diffuse term is left out.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

#: Directions per lobe for the exact integrals (vMF samples of the normalized lobe).
RAYS = 512


def decompose(baked, gl_image, references, size):
    """The rows above for a baked layer, its GL image and reference images (paths)."""
    from benchmarks.render import interior_mask, primary_hits
    from sgbake import sg
    from sgbake.io.images import read_image
    from sgbake.io.meshes import Mesh
    from sgbake.render.scene_input import load_inputs, preview_lighting, preview_lut
    from sgbake.render.shade import prefiltered
    from sgbake.sphere import direction_to_latlong
    from sgbake.visibility.rays import RayScene
    from sgbake.visibility.reference import vmf_directions

    w, h = size
    inputs = load_inputs(baked)
    hits, mat, params = primary_hits(inputs, w, h)
    mat = mat.reshape(-1)
    specular = [k for k, p in enumerate(params) if max(p[1]) > 0]
    if not specular:
        raise SystemExit("the example has no specular material")
    _, f0, rough = params[specular[0]]
    sel = (interior_mask(mat.reshape(h, w)) & (mat.reshape(h, w) == specular[0])).reshape(-1)
    rows = (np.cumsum(hits.mask) - 1)[sel]
    p, n, v = hits.points[rows], hits.shading_normals[rows], hits.wo[rows]
    refs = [np.asarray(read_image(r)[0][..., :3], np.float64).reshape(-1, 3)[sel] for r in references]
    ref = np.mean(refs, axis=0)
    gl = np.asarray(read_image(gl_image)[0][..., :3], np.float64).reshape(-1, 3)[sel]

    light = preview_lighting(inputs)   # the engine output, as sgbake render reads it
    scale = np.asarray(light.scale, np.float64)
    la, ls, lm = preview_lut(inputs, light).lobes(n, v, rough, np.asarray(f0)[None])
    rays = RayScene([Mesh(positions=m[0], faces=m[2], normals=m[1], name=f"m{k}") for k, m in enumerate(inputs.meshes)])
    env = np.asarray(inputs.environment, np.float64)

    def radiance(wd):
        u, t = direction_to_latlong(wd)
        x = np.clip((u * env.shape[1]).astype(int), 0, env.shape[1] - 1)
        y = np.clip((t * env.shape[0]).astype(int), 0, env.shape[0] - 1)
        return env[y, x]

    def mean_radiance(axis, sharpness):
        d = vmf_directions(axis, sharpness, RAYS)
        return radiance(d.reshape(-1, 3)).reshape(len(axis), RAYS, 3).mean(1)

    terms = {k: np.zeros((len(p), 3)) for k in ("triple", "split", "chain", "none", "bent")}
    for j in range(la.shape[0]):
        d = vmf_directions(la[j], ls[j], RAYS)
        above = np.einsum("nk,nrk->nr", n, d) > 0
        occluded = rays.occluded(np.repeat(p + rays.epsilon * n, RAYS, axis=0), d.reshape(-1, 3)).reshape(len(p), RAYS)
        visible = above & ~occluded
        lum = radiance(d.reshape(-1, 3)).reshape(len(p), RAYS, 3)
        total = sg.integral(ls[j], lm[j])
        mean_v = visible.mean(1)[:, None]
        terms["triple"] += total * (lum * visible[..., None]).mean(1)
        terms["split"] += total * lum.mean(1) * mean_v
        terms["chain"] += total * prefiltered(light, la[j], ls[j], "quadratic") * mean_v
        terms["none"] += total * lum.mean(1)
        m = (d * visible[..., None]).sum(1)
        length = np.linalg.norm(m, axis=1, keepdims=True)
        bent_axis = np.where(length > 1e-9, m / np.maximum(length, 1e-12), la[j])
        terms["bent"] += total * mean_radiance(bent_axis, ls[j]) * mean_v

    def rel(a):
        return float(np.sqrt(np.sum((a - ref) ** 2) / np.sum(ref ** 2)))

    out = {"pixels": int(sel.sum()), "reference noise": float(np.sqrt(np.sum((refs[0] - refs[1]) ** 2)
                                                                       / np.sum(ref ** 2)) / 2.0),
           "GL image": rel(gl)}
    labels = {"triple": "exact triple product per lobe (the lobes' error)",
              "split": "eq. (20) split, exact P and V", "chain": "split, the chain's P (three-level rule), exact V",
              "none": "exact P, no visibility", "bent": "split, exact P at the visible part's mean axis"}
    for key, label in labels.items():
        out[label] = rel(terms[key] * scale)
    return out


def main(argv=None):
    from sgbake.brdf.params import BrdfTableParams

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--example", default="studio")
    parser.add_argument("--brdf-lobes", type=int, default=BrdfTableParams.BAKE_LOBES)
    parser.add_argument("--spp", type=int, default=4096)
    parser.add_argument("--size", default="128x96")
    args = parser.parse_args(argv)
    exe = str(Path(sys.executable).with_name("sgbake"))
    size = tuple(int(x) for x in args.size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        subprocess.run([exe, "example", args.example, "-o", str(d / "ex"), "-q"], check=True)
        subprocess.run([exe, "bake", str(d / "ex" / "scene.usda"), "-o", str(d / "baked"), "-q",
                        "--brdf-lobes", str(args.brdf_lobes)], check=True)
        baked = next((d / "baked").glob("*.sgbake.usda"))
        subprocess.run([exe, "render", str(baked), "-o", str(d / "gl.exr"), "--size", args.size, "-q"], check=True)
        refs = []
        for seed in (5, 6):
            refs.append(d / f"ref{seed}.exr")
            subprocess.run([exe, "render", str(baked), "-o", str(refs[-1]), "--size", args.size, "-q", "--reference",
                            "--spp", str(args.spp), "--seed", str(seed)], check=True)
        result = decompose(baked, d / "gl.exr", refs, size)
    print(f"{args.example}, J = {args.brdf_lobes}, {result.pop('pixels')} interior pixels, "
          f"{args.spp} spp x 2 (noise of their mean {100 * result.pop('reference noise'):.2f} %)")
    for label, value in result.items():
        print(f"  {100 * value:6.2f} %  {label}")


if __name__ == "__main__":
    main()
