"""Texel domain for many small meshes: one lightmap atlas shared by several meshes, each a region.

Engines pack the lightmaps of many props into one texture; a scene of many small meshes spent
most of each mesh's bake on per-file work (writing its EXR and samples, the engine's KTX2 copy,
its spot check, publishing; docs/decisions/191-small-mesh-bake-costs.md). Here the lightmaps of a
task's meshes are traced in one call and stored as one texel asset (:mod:`sgbake.visibility.asset`,
the layout of one mesh's lightmap): sample ``y W + x`` of a ``W x H`` lightmap, each mesh's
lightmap a square region of it (:func:`sgbake.visibility.texel.pack_lightmaps`), its UVs kept half a
texel inside the region (:data:`sgbake.visibility.texel.INSET_TEXELS`) so bilinear reads never
reach a neighbour's texels (docs/decisions/200-shared-lightmap-atlas.md).
"""

from __future__ import annotations

import time

import numpy as np

from sgbake.visibility import (BakeSettings, OccluderScene, _none, _store, _trace,
                               is_occluded_anywhere)


def bake_texel_atlas(scene: OccluderScene, targets, settings: BakeSettings, out_dir=".",
                     lightmap_size: int = 10):
    """One texel SSDF asset for several small meshes: each target's ``lightmap_size`` lightmap
    (:func:`sgbake.visibility.texel.texel_samples` with ``inset`` UVs) is one region of a shared
    atlas (:func:`sgbake.visibility.texel.pack_lightmaps`), traced in one call, written as one
    EXR and one samples file and spot-checked once (``settings.spot_lobes`` over the atlas), as
    engines pack the lightmaps of many props into one texture. A target that nothing occludes
    (the low-resolution pass, then the full one, as :func:`bake_texel` decides) gets no region.

    Returns ``(result, regions)``: the atlas's :class:`VisibilityResult` (domain ``none`` when
    no target is occluded; reported for the first target with a region) and ``regions``, the
    region of each target in ``targets`` order (-1: unoccluded, no SSDF)."""
    from sgbake.visibility.texel import expand_lightmaps, pack_lightmaps, texel_samples

    targets = [int(t) for t in targets]
    t0 = time.perf_counter()
    sampled = []
    for t in targets:
        if settings.skip_unoccluded and not is_occluded_anywhere(scene.cleaned, t, scene=scene.rays,
                                                                 threads=settings.threads):
            continue
        sampled.append((t, *texel_samples(scene.meshes[t], lightmap_size, inset=True)))
    result, timings = scene.start(sampled[0][0] if sampled else targets[0], "texel")
    timings["samples_s"] = time.perf_counter() - t0
    if not sampled:
        return _none(result, "low-resolution pass", timings), [-1] * len(targets)
    counts = [len(p) for _, p, _, _ in sampled]
    ssdf, stats = _trace(scene, np.concatenate([p for _, p, _, _ in sampled]),
                         np.concatenate([n for _, _, n, _ in sampled]), settings, result, timings)
    mask = stats.pop("occluded_mask", None)  # chunked traces do not return it: every target kept
    occluded = (np.ones(len(counts), bool) if mask is None or not settings.skip_unoccluded else
                np.add.reduceat(mask.astype(np.int64), np.cumsum([0] + counts[:-1])) > 0)
    parts, kept, start = [], [], 0
    for (t, positions, normals, extras), n, hit in zip(sampled, counts, occluded):
        if hit:
            parts.append((ssdf[start:start + n], positions, normals, extras))
            kept.append(t)
        start += n
    if not parts:
        return _none(result, "full pass", timings), [-1] * len(targets)
    parts = [(*grid, part[3]) for grid, part in zip(expand_lightmaps(parts), parts)]
    result.target, result.name = kept[0], "lightmap-atlas"  # the files are the atlas's, no one mesh's
    ssdf, positions, normals, covered, extras = pack_lightmaps(parts, int(lightmap_size))
    _store(scene, result, "texel", ssdf, positions, normals, extras, stats, settings, out_dir, timings)
    result.report.update(uv_source=sorted(set(str(s) for s in extras["uv_source"])), lightmap_size=int(lightmap_size),
                         regions=len(kept))
    result.counts["covered_texels"] = int(covered.sum())
    regions = {t: m for m, t in enumerate(kept)}
    return result, [regions.get(t, -1) for t in targets]
