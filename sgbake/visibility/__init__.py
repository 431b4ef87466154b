"""Visibility: SSDF baking per vertex, per lightmap texel and in probe volumes, and its reader.

Entry points:

* :func:`bake_visibility` — the library call the scene baker and ``sgbake ssdf`` make: a thin
  dispatcher over :func:`bake_vertex`, :func:`bake_texel` and :func:`bake_volume`, which share
  one core (:class:`OccluderScene`: the cleaned meshes and the Embree scene; :class:`BakeSettings`;
  the trace, quantize, write and spot-check steps);
* :func:`is_occluded_anywhere` — the cheap test that decides domain ``none``;
* :func:`load` — read an asset back (``.positions``, ``.normals``, ``.visible_fraction``).

The pipeline (docs/visibility.md; the SSDF of Wang et al. 2009): samples -> rays through Embree over
every mesh given (the whole scene occludes) -> binary maps on the equal-area octahedral map of
resolution R -> exact signed angular distances at resolution Rs (``sgbake.visibility.ssdf``) ->
quantized tiles with gutters in an EXR atlas (``sgbake.visibility.asset``). Conventions: a
direction ``w`` with ``dot(n, w) <= 0`` is occluded at a sample with normal ``n``.
"""

from __future__ import annotations

import dataclasses
import re
import time
from pathlib import Path

import numpy as np

from sgbake.errors import UsageError, check_range
from sgbake.visibility.ssdf import DEFAULT_MAX_DISTANCE, dequantize_constants, quantized_tiles

DOMAINS = ("vertex", "texel", "volume")
#: Defaults chosen from the accuracy table in docs/visibility.md (benchmarks/visibility.py).
DEFAULT_RESOLUTION = 32
DEFAULT_STORED_RESOLUTION = 16
DEFAULT_QUANTIZATION = 8
GUTTER = 1


@dataclasses.dataclass
class VisibilityResult:
    """What :func:`bake_visibility` did for one target mesh.

    ``domain`` is ``"none"`` (and ``path`` None) when nothing occludes the mesh.
    """

    target: int
    name: str
    domain: str
    path: Path | None = None
    samples_path: Path | None = None
    counts: dict = dataclasses.field(default_factory=dict)
    timings: dict = dataclasses.field(default_factory=dict)
    errors: dict = dataclasses.field(default_factory=dict)
    report: dict = dataclasses.field(default_factory=dict)

    def summary(self) -> dict:
        return {"target": self.target, "name": self.name, "domain": self.domain,
                "path": None if self.path is None else str(self.path),
                "samples": None if self.samples_path is None else str(self.samples_path),
                "counts": self.counts, "timings": self.timings, "errors": self.errors,
                "report": self.report}


def load(path):
    """Read an SSDF asset written by ``sgbake ssdf`` / :func:`bake_visibility`.

    Returns a :class:`sgbake.visibility.asset.VisibilityAsset` with ``.positions``, ``.normals``
    (one per sample), ``.visible_fraction(index, axis, sharpness)`` and, for volumes,
    ``.visible_fraction_at(positions, normals, axis, sharpness)``.
    """
    from sgbake.visibility.asset import read_asset

    return read_asset(path)


def _clean_all(meshes):
    """Clean every mesh for tracing (merging by position only, UVs ignored)."""
    from sgbake.io.meshes import clean_mesh

    cleaned, reports = [], []
    for m in meshes:
        c, r = clean_mesh(dataclasses.replace(m, uvs=None))
        cleaned.append(c)
        reports.append(r)
    return cleaned, reports


def _vertex_normals_for(mesh):
    """Sample normals at the original vertex ids: the mesh's own, authored or computed by its
    reader, which are the normals the renderers shade with. The cleaned mesh's are not used: it
    merges coincident points, so two walls meeting at a corner written as separate points would
    share a normal tilted 45 degrees (the Cornell box's walls), and the SSDF's horizon would not
    be the shading point's."""
    return np.asarray(mesh.normals, np.float64)


#: Samples per block of :func:`is_occluded_anywhere` (at R = 8: about 8 k rays a block).
PRETEST_BLOCK = 256


def is_occluded_anywhere(meshes, target: int, *, resolution: int = 8, max_samples: int = 4096,
                         threads=None, scene=None) -> bool:
    """Whether anything in the scene occludes any direction above the horizon of ``target``.

    A low-resolution pass: at most ``max_samples`` vertices (evenly strided), ``resolution`` x
    ``resolution`` directions. It can miss occluders thinner than about ``4 pi / resolution^2`` sr
    seen from every sampled vertex; :func:`bake_visibility` falls back to domain ``none`` after
    the full pass too when no ray hits. The samples go in interleaved blocks of
    :data:`PRETEST_BLOCK` and the test stops at the first block with a hit (the answer is the same
    as tracing them all at once).
    """
    from sgbake.visibility.rays import RayScene
    from sgbake.visibility.trace import trace_hits

    if scene is None:
        cleaned, _ = _clean_all(meshes)
        scene = RayScene(cleaned)
        mesh = cleaned[target]
    else:
        mesh = meshes[target]
    step = max(1, mesh.vertex_count // max_samples)
    positions, normals = mesh.positions[::step], mesh.normals[::step]
    # blocks of samples spread over the whole mesh (every k-th of the strided set), stopping at the
    # first hit: an occluded mesh (the usual case) pays for one block, not for all of them
    blocks = max(1, len(positions) // PRETEST_BLOCK)
    for b in range(blocks):
        hit, _ = trace_hits(scene, positions[b::blocks], normals[b::blocks], resolution, threads=threads)
        if hit.any():
            return True
    return False


def _safe_name(name: str, index: int) -> str:
    base = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_.") or f"mesh{index}"
    return base


#: Lobes in the spot check of every bake (and rays per lobe of its reference).
SPOT_CHECK_LOBES = 64
SPOT_CHECK_RAYS = 1024


def spot_check(scene, tiles, positions, normals, stored, bits, max_distance, *, covered=None,
               threads=None, seed=0, lobes=SPOT_CHECK_LOBES):
    """Visible-fraction error of the baked tiles on a few random (sample, lobe) pairs.

    ``lobes`` (default :data:`SPOT_CHECK_LOBES`) lobes of sharpness 2..2000 (log-uniform) at random samples, against
    ray-traced ``∫ G V`` with :data:`SPOT_CHECK_RAYS` rays each (``sgbake.visibility.reference``,
    integration error at most 0.005, measured). Returns ``{"spot_mean": ..., "spot_max": ..., "spot_lobes": n}``.
    A cheap guard in every bake's report, not a substitute for benchmarks/visibility.py.
    """
    from sgbake.visibility.reference import reference_visible_fraction
    from sgbake.visibility.runtime import lobe_visible_fraction
    from sgbake.visibility.ssdf import dequantize, tile_bilinear

    candidates = np.arange(len(positions)) if covered is None else np.flatnonzero(covered)
    if candidates.size == 0:
        return {}
    rng = np.random.default_rng(seed)
    idx = rng.choice(candidates, size=min(max(int(lobes), 1), candidates.size), replace=False)
    axis = rng.normal(size=(idx.size, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    n = None if normals is None else np.asarray(normals, np.float64)[idx]
    if n is not None:
        axis = np.where((np.sum(axis * n, axis=1) < 0)[:, None], -axis, axis)
    eta = np.exp(rng.uniform(np.log(2.0), np.log(2000.0), idx.size))
    ref = reference_visible_fraction(scene, np.asarray(positions, np.float64)[idx], n, axis, eta,
                                     n=SPOT_CHECK_RAYS, threads=threads)
    local = dequantize(tiles[idx], bits, max_distance)
    rows = np.arange(idx.size)
    est = lobe_visible_fraction(lambda dirs: tile_bilinear(local, rows.reshape(rows.shape + (1,) * (dirs.ndim - 2)),
                                                           dirs, stored), axis, eta, n)
    err = np.abs(est - ref)
    return {"spot_mean": float(err.mean()), "spot_max": float(err.max()), "spot_lobes": int(idx.size)}


def unique_names(meshes):
    """File-safe asset names, one per mesh; repeated names get ``-<index>`` (never two targets
    writing the same file)."""
    base = [_safe_name(m.name, i) for i, m in enumerate(meshes)]
    return [b if base.count(b) == 1 else f"{b}-{i}" for i, b in enumerate(base)]


#: Samples per chunk when a bake distributes one mesh's (or one probe grid's) samples.
CHUNK_SAMPLES = 16384


def ssdf_chunk(meshes, positions, normals, resolution: int, stored_resolution: int, max_distance: float):
    """SSDF maps of one chunk of samples, a self-contained task for a worker process.

    ``meshes`` are the cleaned meshes of the whole scene (all occlude); the worker builds its own
    Embree scene from them (the BVH cannot be pickled). Returns what ``trace.bake_ssdf`` returns.
    """
    from sgbake.visibility.rays import RayScene
    from sgbake.visibility.trace import bake_ssdf

    return bake_ssdf(RayScene(meshes), positions, normals, resolution, stored_resolution,
                     max_distance=max_distance)


def _chunked_ssdf(map_chunks, cleaned, positions, normals, resolution, stored, max_distance, size):
    """Split the samples into chunks, run :func:`ssdf_chunk` on each through ``map_chunks``, merge."""
    starts = range(0, len(positions), size)
    args = [(cleaned, np.asarray(positions[lo:lo + size]),
             None if normals is None else np.asarray(normals[lo:lo + size]),
             resolution, stored, max_distance) for lo in starts]
    parts = map_chunks(ssdf_chunk, args)
    ssdf = np.concatenate([part[0] for part in parts], axis=0)
    stats = {name: sum(part[1][name] for part in parts)
             for name in ("rays", "occluded_rays", "occluded_samples", "trace_s", "ssdf_s")}
    return ssdf, stats


@dataclasses.dataclass(frozen=True)
class BakeSettings:
    """The checked settings every domain's bake shares (see :func:`bake_visibility` for each).

    Build with :meth:`checked` (or :meth:`from_params` from a
    :class:`sgbake.visibility.params.SsdfParams`), which raises :class:`UsageError` on a bad value.
    """

    resolution: int = DEFAULT_RESOLUTION
    stored: int = DEFAULT_STORED_RESOLUTION
    quantization: int = DEFAULT_QUANTIZATION
    max_distance: float = DEFAULT_MAX_DISTANCE
    threads: int | None = None
    progress: object = None
    map_chunks: object = None
    chunk_samples: int = CHUNK_SAMPLES
    skip_unoccluded: bool = True
    #: Lobes of the spot check (:func:`spot_check`); a task of many small meshes spreads
    #: :data:`SPOT_CHECK_LOBES` over its stages (:func:`sgbake.scene.tasks.run_visibility_batch`).
    spot_lobes: int = SPOT_CHECK_LOBES

    @classmethod
    def checked(cls, resolution=DEFAULT_RESOLUTION, stored_resolution=None, quantization=DEFAULT_QUANTIZATION,
                max_distance=DEFAULT_MAX_DISTANCE, **rest) -> "BakeSettings":
        resolution = int(check_range("resolution", resolution, 4, 256, integer=True))
        stored = min(DEFAULT_STORED_RESOLUTION, resolution) if stored_resolution is None else stored_resolution
        stored = int(check_range("stored resolution", stored, 2, resolution, integer=True))
        if quantization not in (8, 16):
            raise UsageError(f"quantization must be 8 or 16 bits, got {quantization!r}")
        max_distance = check_range("max distance", max_distance, 1e-3, np.pi)
        if rest.get("chunk_samples") is None:
            rest["chunk_samples"] = CHUNK_SAMPLES
        return cls(resolution, stored, int(quantization), max_distance, **rest)

    @classmethod
    def from_params(cls, params, **rest) -> "BakeSettings":
        """From a :class:`sgbake.visibility.params.SsdfParams` (R, Rs, quantisation) plus the
        run's ``threads``, ``progress``, ``map_chunks``, ``chunk_samples``, ``max_distance``."""
        return cls.checked(params.resolution, params.stored_resolution, params.quantization, **rest)


@dataclasses.dataclass
class OccluderScene:
    """The common core of every domain's bake: the scene's meshes as given, cleaned for tracing
    (with their clean-up reports), the Embree scene over all of them, and each
    mesh's file-safe asset name."""

    meshes: list
    cleaned: list
    reports: list
    rays: object
    names: list
    prepare_s: float = 0.0

    @classmethod
    def build(cls, meshes) -> "OccluderScene":
        from sgbake.visibility.rays import RayScene

        if not meshes:
            raise UsageError("no meshes given")
        t0 = time.perf_counter()
        cleaned, reports = _clean_all(meshes)
        rays = RayScene(cleaned)
        return cls(list(meshes), cleaned, reports, rays, unique_names(meshes), time.perf_counter() - t0)

    def start(self, target: int, domain: str):
        """A fresh result for ``target`` and its timings dict."""
        result = VisibilityResult(target=target, name=self.names[target], domain=domain,
                                  report=dict(self.reports[target]))
        result.report["tracer"] = self.rays.tracer
        return result, {"prepare_s": self.prepare_s}


def _none(result, why: str, timings):
    result.domain = "none"
    result.report["why"] = f"no ray from the mesh hits any geometry ({why})"
    result.timings = timings
    return result


def _pretest_unoccluded(scene: OccluderScene, target: int, settings: BakeSettings, timings) -> bool:
    """The low-resolution occlusion test (:func:`is_occluded_anywhere`) when unoccluded targets
    are skipped; True when nothing occludes the target."""
    t = time.perf_counter()
    unoccluded = settings.skip_unoccluded and not is_occluded_anywhere(scene.cleaned, target, scene=scene.rays,
                                                                         threads=settings.threads)
    timings["occlusion_test_s"] = time.perf_counter() - t
    return unoccluded


def _trace(scene: OccluderScene, positions, normals, settings: BakeSettings, result, timings):
    """The SSDF of every sample, in chunks through ``settings.map_chunks`` when given."""
    from sgbake.visibility.trace import bake_ssdf

    size = int(settings.chunk_samples)
    if settings.map_chunks is not None and len(positions) > size:
        ssdf, stats = _chunked_ssdf(settings.map_chunks, scene.cleaned, positions, normals, settings.resolution,
                                    settings.stored, settings.max_distance, size)
        result.report["chunks"] = -(-len(positions) // size)
    else:
        ssdf, stats = bake_ssdf(scene.rays, positions, normals, settings.resolution, settings.stored,
                                max_distance=settings.max_distance, threads=settings.threads,
                                progress=settings.progress)
    timings["trace_s"] = stats["trace_s"]
    timings["ssdf_s"] = stats["ssdf_s"]
    return ssdf, stats


def _store(scene: OccluderScene, result, domain, ssdf, positions, normals, extras, stats,
           settings: BakeSettings, out_dir, timings):
    """Quantize, write the asset (EXR tiles + npz samples), count and spot-check: the end of every
    domain's bake."""
    from sgbake.visibility.asset import layout_text, write_asset

    t = result.target
    bits, stored, max_distance = settings.quantization, settings.stored, settings.max_distance
    t3 = time.perf_counter()
    tiles = quantized_tiles(ssdf, bits, max_distance, stored, GUTTER, half=bits <= 11)
    scale, bias = dequantize_constants(bits, max_distance)
    attrs = {
        "sgbake:domain": domain, "sgbake:resolution": int(settings.resolution),
        "sgbake:storedResolution": int(stored), "sgbake:tileSize": int(stored + 2 * GUTTER),
        "sgbake:gutter": GUTTER, "sgbake:quantization": int(bits),
        "sgbake:maxDistance": float(max_distance), "sgbake:sampleCount": int(len(positions)),
        "sgbake:dequantize": [scale, bias], "sgbake:mapping": "equal-area octahedral (Clarberg 2008), +Z centre",
        "sgbake:layout": layout_text(domain), "sgbake:epsilon": float(scene.rays.epsilon),
        "sgbake:mesh": _portable_source(scene.meshes[t].source or scene.meshes[t].name),
    }
    if domain == "volume":
        attrs["sgbake:volumeBox"] = np.asarray(extras["box"]).tolist()
        attrs["sgbake:volumeDims"] = np.asarray(extras["dims"]).tolist()
    if domain == "texel":
        attrs["sgbake:lightmapSize"] = np.asarray(extras["lightmap_size"]).tolist()
        if "region_rects" in extras:  # an atlas shared by several meshes (texel.pack_lightmaps)
            attrs["sgbake:regions"] = int(len(extras["region_rects"]))
    samples = {"positions": np.asarray(positions, np.float32),
               "normals": np.zeros((len(positions), 3), np.float32) if normals is None
               else np.asarray(normals, np.float32)}
    samples.update(extras)
    path, npz, size = write_asset(Path(out_dir) / f"{result.name}.ssdf.exr", tiles, attrs, samples, bits=bits)
    timings["write_s"] = time.perf_counter() - t3
    result.path, result.samples_path = path, npz
    result.timings = timings
    result.counts = {"samples": int(len(positions)), "rays": stats["rays"],
                     "occluded_rays": stats["occluded_rays"],
                     "occluded_samples": stats["occluded_samples"], "bytes": int(size),
                     "gpu_bytes": int(tiles.size * bits // 8)}
    t4 = time.perf_counter()
    result.errors = spot_check(scene.rays, tiles, positions, normals, stored, bits, max_distance,
                               covered=extras.get("covered"), threads=settings.threads,
                               lobes=settings.spot_lobes)
    timings["spot_check_s"] = time.perf_counter() - t4
    return result


def bake_vertex(scene: OccluderScene, target: int, settings: BakeSettings, out_dir=".") -> VisibilityResult:
    """SSDF per point of mesh ``target`` (at the mesh's own normals); domain ``none`` when nothing
    occludes it (low-resolution pass, then the full one)."""
    result, timings = scene.start(target, "vertex")
    if _pretest_unoccluded(scene, target, settings, timings):
        return _none(result, "low-resolution pass", timings)
    t2 = time.perf_counter()
    mesh = scene.meshes[target]
    positions = np.asarray(mesh.positions, np.float64)
    normals = _vertex_normals_for(mesh)
    timings["samples_s"] = time.perf_counter() - t2
    ssdf, stats = _trace(scene, positions, normals, settings, result, timings)
    if settings.skip_unoccluded and stats["occluded_rays"] == 0:
        return _none(result, "full pass", timings)
    return _store(scene, result, "vertex", ssdf, positions, normals, {}, stats, settings, out_dir, timings)


def bake_texel(scene: OccluderScene, target: int, settings: BakeSettings, out_dir=".",
               lightmap_size: int | None = None) -> VisibilityResult:
    """SSDF per covered lightmap texel of mesh ``target`` (:mod:`sgbake.visibility.texel`; side
    ``lightmap_size``, default the smallest side from ``default_lightmap_size`` whose measured
    interpolation error is within bounds, :func:`sgbake.visibility.lightmap_error.choose_lightmap`),
    dilated over the uncovered texels; domain ``none`` when nothing occludes it."""
    from sgbake.visibility.texel import expand_lightmap, texel_samples

    result, timings = scene.start(target, "texel")
    if _pretest_unoccluded(scene, target, settings, timings):
        return _none(result, "low-resolution pass", timings)
    t2 = time.perf_counter()
    if lightmap_size is None:  # the side by the measured interpolation error (decision 210)
        from sgbake.visibility.lightmap_error import choose_lightmap

        positions, normals, extras, chosen = choose_lightmap(scene.rays, scene.meshes[target], threads=settings.threads)
        result.report.update(chosen)
    else:
        positions, normals, extras = texel_samples(scene.meshes[target], lightmap_size)
    result.report["uv_source"] = str(extras["uv_source"])
    result.report["lightmap_size"] = int(extras["lightmap_size"][0])
    timings["samples_s"] = time.perf_counter() - t2
    ssdf, stats = _trace(scene, positions, normals, settings, result, timings)
    if settings.skip_unoccluded and stats["occluded_rays"] == 0:
        return _none(result, "full pass", timings)
    ssdf, positions, normals, covered = expand_lightmap(ssdf, positions, normals, extras)
    extras["covered"] = covered
    _store(scene, result, "texel", ssdf, positions, normals, extras, stats, settings, out_dir, timings)
    result.counts["covered_texels"] = int(covered.sum())
    return result


def bake_volume(scene: OccluderScene, settings: BakeSettings, out_dir=".", volume_box=None, volume_dims=None,
                target: int = 0) -> VisibilityResult:
    """SSDF per probe of one grid over the scene (:func:`sgbake.visibility.samples.volume_samples`:
    ``volume_box`` (2, 3) and ``volume_dims`` (3,), default the scene's bounds), reported for
    mesh ``target``; never domain ``none`` (probes are not on any mesh)."""
    from sgbake.visibility.samples import volume_samples

    result, timings = scene.start(target, "volume")
    t2 = time.perf_counter()
    positions, normals, extras = volume_samples(scene.rays, volume_box, volume_dims, threads=settings.threads)
    timings["samples_s"] = time.perf_counter() - t2
    ssdf, stats = _trace(scene, positions, normals, settings, result, timings)
    _store(scene, result, "volume", ssdf, positions, normals, extras, stats, settings, out_dir, timings)
    flags = extras["flags"]
    result.counts["probes_moved"] = int((flags == 1).sum())
    result.counts["probes_inside"] = int((flags == 2).sum())
    return result


def bake_visibility(meshes, targets=None, domain: str = "vertex", resolution: int = DEFAULT_RESOLUTION,
                    stored_resolution: int | None = None, quantization: int = DEFAULT_QUANTIZATION,
                    out_dir=".", volume_box=None, volume_dims=None, threads=None, progress=None,
                    max_distance: float = DEFAULT_MAX_DISTANCE, lightmap_size: int | None = None,
                    skip_unoccluded: bool = True, map_chunks=None, chunk_samples: int | None = None):
    """Bake SSDF visibility for each target mesh, the whole scene occluding: checks the settings,
    builds the common core once (:class:`OccluderScene`) and runs :func:`bake_vertex`,
    :func:`bake_texel` or :func:`bake_volume` per target.

    Parameters
    ----------
    meshes : list of Mesh
        Every mesh of the scene (all occlude).
    targets : list of int, optional
        Which meshes to sample (default: all). For ``domain="volume"`` one grid covers the scene
        and the result is reported once, for the first target.
    domain : {"vertex", "texel", "volume"}
    resolution : int
        Ray map resolution R (R x R directions on the equal-area octahedral map), 4..256.
    stored_resolution : int, optional
        Stored tile resolution Rs <= R (default ``min(16, R)``).
    quantization : {8, 16}
        Bits per stored distance.
    out_dir : path
        Where ``<name>.ssdf.exr`` and ``<name>.ssdf.samples.npz`` go.
    volume_box : array (2, 3), optional
    volume_dims : array (3,), optional
    threads : int, optional
        Ray-casting threads (default: every CPU).
    progress : object with ``update(n)``, optional
        Called with the number of rays of each finished chunk.
    max_distance : float
        Clamp of stored distances (radians, <= pi).
    lightmap_size : int, optional
        Texel domain: lightmap width = height (default from the mesh area, 64..1024).
    skip_unoccluded : bool
        Return domain ``"none"`` (no file) for a target nothing occludes.
    map_chunks : callable, optional
        ``map_chunks(fn, list_of_argument_tuples) -> list of results, in order``: when given, the
        samples are split into chunks of ``chunk_samples`` and each chunk's rays and SSDF run as
        one call of :func:`ssdf_chunk` through it (the scene baker passes its process pool or Dask
        cluster here). Every sample's SSDF depends only on that sample, so the asset is
        byte-identical to the unchunked bake (tests/visibility/test_chunks.py).
    chunk_samples : int, optional
        Samples per chunk with ``map_chunks`` (default :data:`CHUNK_SAMPLES`).

    Returns
    -------
    list of VisibilityResult
    """
    if domain not in DOMAINS:
        raise UsageError(f"domain must be one of {', '.join(DOMAINS)}, got {domain!r}")
    settings = BakeSettings.checked(resolution, stored_resolution, quantization, max_distance, threads=threads,
                                    progress=progress, map_chunks=map_chunks, chunk_samples=chunk_samples,
                                    skip_unoccluded=skip_unoccluded)
    if not meshes:
        raise UsageError("no meshes given")
    targets = list(range(len(meshes))) if targets is None else list(targets)
    for t in targets:
        if not 0 <= int(t) < len(meshes):
            raise UsageError(f"target {t} out of range for {len(meshes)} meshes")
    t0 = time.perf_counter()
    scene = OccluderScene.build(meshes)
    targets = targets[:1] if domain == "volume" else targets
    results = []
    for t in targets:
        if domain == "volume":
            result = bake_volume(scene, settings, out_dir, volume_box, volume_dims, target=t)
        elif domain == "texel":
            result = bake_texel(scene, t, settings, out_dir, lightmap_size)
        else:
            result = bake_vertex(scene, t, settings, out_dir)
        if result.path is not None:
            # one target: the whole call; several: the sum of the target's own stages
            result.timings["total_s"] = time.perf_counter() - t0 if len(targets) == 1 else sum(
                v for k, v in result.timings.items() if k != "total_s")
        results.append(result)
    return results


__all__ = ["load", "bake_visibility", "bake_vertex", "bake_texel", "bake_volume", "BakeSettings", "OccluderScene",
           "is_occluded_anywhere", "unique_names", "VisibilityResult", "DOMAINS", "ssdf_chunk", "CHUNK_SAMPLES"]


def _portable_source(source) -> str:
    """``file:/prim`` with the file's name only: no absolute path in a header, so a baked folder
    can move (docs/relocation.md)."""
    text = str(source)
    file_part, sep, prim = text.partition(":/")
    return f"{Path(file_part).name}{sep}{prim}" if sep else Path(text).name
