"""Chunked visibility (samples split across worker processes) gives the same asset bytes."""

import concurrent.futures
import multiprocessing

import numpy as np

from sgbake.visibility import bake_visibility, load
from sgbake.scene.procedural import plane_with_box


def _pool_map(pool):
    def map_chunks(fn, args):
        return [f.result() for f in [pool.submit(fn, *a) for a in args]]
    return map_chunks


def _bake(tmp_path, name, **kw):
    (result,) = bake_visibility(plane_with_box(), [0], domain="vertex", resolution=8,
                                out_dir=tmp_path / name, **kw)
    return result


def test_chunked_vertex_bake_is_byte_identical(tmp_path):
    whole = _bake(tmp_path, "whole")
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool:
        chunked = _bake(tmp_path, "chunked", map_chunks=_pool_map(pool), chunk_samples=7)
    n = whole.counts["samples"]
    assert n > 7 * 3  # several chunks really ran
    assert chunked.report["chunks"] == -(-n // 7)
    assert chunked.counts["rays"] == whole.counts["rays"]
    assert chunked.counts["occluded_rays"] == whole.counts["occluded_rays"]
    assert whole.path.read_bytes() == chunked.path.read_bytes()
    assert whole.samples_path.read_bytes() == chunked.samples_path.read_bytes()
    a, b = load(whole.path), load(chunked.path)
    axis = np.tile([[0.0, 0.0, 1.0]], (n, 1))
    assert np.array_equal(a.visible_fraction(np.arange(n), axis, 10.0), b.visible_fraction(np.arange(n), axis, 10.0))


def test_chunked_volume_bake_is_byte_identical(tmp_path):
    kw = dict(domain="volume", resolution=8, volume_dims=(4, 4, 4))
    (whole,) = bake_visibility(plane_with_box(), [0], out_dir=tmp_path / "whole", **kw)
    calls = []

    def inline(fn, args):  # an executor in the same process: counts the chunks it is handed
        calls.append(len(args))
        return [fn(*a) for a in args]

    (chunked,) = bake_visibility(plane_with_box(), [0], out_dir=tmp_path / "chunked",
                                 map_chunks=inline, chunk_samples=10, **kw)
    assert len(calls) == 1 and calls[0] == chunked.report["chunks"] == -(-chunked.counts["samples"] // 10) > 1
    assert whole.path.read_bytes() == chunked.path.read_bytes()
