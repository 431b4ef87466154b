"""Occlusion rays in packets of 16 through the Embree 4 library that ``embreex`` ships.

``embreex``'s ``EmbreeScene.run`` traces one ray per ``rtcOccluded1`` call. The rays of an SSDF
bake come 16 at a time from one origin in neighbouring directions (one row of an octahedral map),
which is what Embree's packet traversal (``rtcOccluded16``: one SIMD lane per ray, a single AVX-512 register on this machine) is built for.
This module builds its own Embree scene from the same vertex and index arrays, through ``ctypes``
on the ``libembree4`` inside ``embreex.libs``, and calls ``rtcOccluded16`` from numba kernels
(GIL released), so that ray generation, tracing and the hit scatter run in one compiled loop per
chunk with no float32 ray arrays in between.

On the bunny at R = 32, one thread, packets over rows of the map trace about 1.7x the rays per
second of ``embreex``'s ``run``, with identical hits (docs/decisions/070-packet-tracer.md).

One difference between the kernels needs care: for a ray whose origin lies exactly on a triangle
(a box's side-face vertex standing exactly on the floor: its origin ``p + eps n`` stays in the
floor's plane), Embree's one-ray kernel reports the touch at t = 0 as a hit and the 16-wide kernel
does not, in every direction (tests/visibility/test_packets.py). Where the origin is only near
the surface (the same box moved by a float32 rounding, 1.2e-8 above the floor) both kernels agree,
and both are right: rays down hit the floor, rays up do not. Starting every packet ray a little
behind its origin would turn the exact touch into a hit, but the near one too, so
:func:`sgbake.visibility.trace.trace_hits` instead finds the samples whose origin touches
something (two short one-ray probes each) and traces those through ``embreex``: the maps equal
``embreex``'s on every scene checked (all 18.4 M rays of a bunny bake, the test scenes, the
examples), and the touching samples keep its contact shadow (a floor that let
the rays under a box through would leak light).

Where the library is not found, is not Embree 4, or ``SGBAKE_EMBREE_PACKETS=0`` is set,
:func:`packet_scene` returns None and callers use ``embreex``'s ``run`` (same rays, same hits).

Embree 4 API used (Embree 4 manual, ``rtcore_*.h``): ``rtcNewDevice``, ``rtcNewScene``,
``rtcNewGeometry(RTC_GEOMETRY_TYPE_TRIANGLE)``, ``rtcSetSharedGeometryBuffer``,
``rtcCommitGeometry``, ``rtcAttachGeometry``, ``rtcCommitScene``, ``rtcOccluded16`` (an occluded
ray's ``tfar`` becomes -inf), ``rtcGetDeviceProperty(RTC_DEVICE_PROPERTY_VERSION_MAJOR)``.
"""

from __future__ import annotations

import ctypes
import glob
import os

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

#: Embree 4 enumerants (``rtcore_common.h``, ``rtcore_buffer.h``, ``rtcore_geometry.h``,
#: ``rtcore_device.h``).
_GEOMETRY_TRIANGLE = 0
_BUFFER_INDEX, _BUFFER_VERTEX = 0, 1
_FORMAT_UINT3, _FORMAT_FLOAT3 = 0x5003, 0x9003
_PROPERTY_VERSION_MAJOR = 1

#: Floats in one ``RTCRay16`` (structure of arrays, 64-byte aligned): org_x, org_y, org_z, tnear,
#: dir_x, dir_y, dir_z, time, tfar, then mask, id, flags as unsigned ints; 16 lanes each.
_LANES = 16
_RAY16_FLOATS = 12 * _LANES
_TFAR = 8 * _LANES


@intrinsic
def _call4(typingctx, fn, a, b, c):
    """``((void (*)(void*, void*, void*, void*)) fn)(a, b, c, NULL)``: a C call through an address
    held in an integer, so that the kernels stay cacheable (a ctypes function object would bake
    this process's address into numba's on-disk cache)."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr, ptr, ptr])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr),
                              builder.inttoptr(args[3], ptr), ir.Constant(ptr, None)])
        return context.get_dummy_value()

    return sig, codegen


@numba.njit(cache=True, nogil=True)
def _packet_buffers():
    """A 64-byte aligned ``RTCRay16`` (float32 view and uint32 view) and its ``valid`` mask."""
    buf = np.empty(_RAY16_FLOATS + _LANES + 16, np.float32)
    off = ((64 - buf.ctypes.data % 64) % 64) // 4
    ray = buf[off:off + _RAY16_FLOATS]
    valid = buf[off + _RAY16_FLOATS:off + _RAY16_FLOATS + _LANES].view(np.int32)
    return ray, ray.view(np.uint32), valid


@numba.njit(cache=True, nogil=True, inline="always")
def _set_lane(ray, iray, j, ox, oy, oz, dx, dy, dz):
    ray[j] = ox
    ray[16 + j] = oy
    ray[32 + j] = oz
    ray[48 + j] = 0.0  # tnear
    ray[64 + j] = dx
    ray[80 + j] = dy
    ray[96 + j] = dz
    ray[112 + j] = 0.0  # time
    ray[128 + j] = np.inf  # tfar
    iray[144 + j] = 0xFFFFFFFF  # mask: every geometry
    iray[160 + j] = j  # id
    iray[176 + j] = 0  # flags


@numba.njit(cache=True, nogil=True, inline="always")
def _trace_packet(fn, scene, ray, valid, m, slot, hit, base):
    """Trace the first ``m`` lanes of ``ray`` and set ``hit[base + slot[j]]`` for the occluded."""
    for j in range(_LANES):
        valid[j] = -1 if j < m else 0
    _call4(fn, valid.ctypes.data, scene, ray.ctypes.data)
    for j in range(m):
        if ray[_TFAR + j] < 0.0:
            hit[base + slot[j]] = True


@numba.njit(cache=True, nogil=True)
def trace_maps(fn, scene, positions, normals, has_normal, dirs, epsilon, skip, hit, base):
    """Binary maps of samples, traced in packets of 16: ``hit[base + s * R^2 + t] = True`` where
    the ray of sample ``s`` in direction ``t`` is occluded. Returns the rays traced.

    The rays are those of :func:`sgbake.visibility.trace.make_rays` (float64 origins
    ``p + eps n``, or ``p + eps w`` for a sample without a normal, rounded to float32; directions
    above the horizon only), taken in the same order, 16 to a packet (a packet may span two
    samples). Samples with ``skip[s]`` are left out (their rows untouched)."""
    ray, iray, valid = _packet_buffers()
    slot = np.empty(_LANES, np.int64)
    n_dirs = dirs.shape[0]
    traced = 0
    m = 0
    for s in range(positions.shape[0]):
        if skip[s]:
            continue
        px = positions[s, 0]
        py = positions[s, 1]
        pz = positions[s, 2]
        nx = normals[s, 0]
        ny = normals[s, 1]
        nz = normals[s, 2]
        for t in range(n_dirs):
            dx = dirs[t, 0]
            dy = dirs[t, 1]
            dz = dirs[t, 2]
            if has_normal:
                if nx * dx + ny * dy + nz * dz <= 0.0:
                    continue
                ox = px + epsilon * nx
                oy = py + epsilon * ny
                oz = pz + epsilon * nz
            else:
                ox = px + epsilon * dx
                oy = py + epsilon * dy
                oz = pz + epsilon * dz
            _set_lane(ray, iray, m, np.float32(ox), np.float32(oy), np.float32(oz),
                      np.float32(dx), np.float32(dy), np.float32(dz))
            slot[m] = s * n_dirs + t
            m += 1
            if m == _LANES:
                _trace_packet(fn, scene, ray, valid, m, slot, hit, base)
                traced += m
                m = 0
    if m > 0:
        _trace_packet(fn, scene, ray, valid, m, slot, hit, base)
        traced += m
    return traced


@numba.njit(cache=True, nogil=True)
def trace_arrays(fn, scene, origins, directions, out):
    """``out[k] = True`` where prepared float32 ray ``k`` is occluded, in packets of 16 taken in
    order: the bare packet throughput (the benchmark's second yardstick)."""
    ray, iray, valid = _packet_buffers()
    ray_addr = ray.ctypes.data
    valid_addr = valid.ctypes.data
    n = origins.shape[0]
    for lo in range(0, n, _LANES):
        m = min(_LANES, n - lo)
        for j in range(_LANES):
            if j < m:
                k = lo + j
                _set_lane(ray, iray, j, origins[k, 0], origins[k, 1], origins[k, 2],
                          directions[k, 0], directions[k, 1], directions[k, 2])
                valid[j] = -1
            else:
                valid[j] = 0
        _call4(fn, valid_addr, scene, ray_addr)
        for j in range(m):
            out[lo + j] = ray[_TFAR + j] < 0.0
    return out


def _library_path():
    """The ``libembree4`` shared library inside the installed ``embreex`` wheel, or None."""
    try:
        import embreex
    except ImportError:  # pragma: no cover - embreex is a hard dependency
        return None
    here = os.path.dirname(embreex.__file__)
    found = sorted(glob.glob(os.path.join(here, "..", "embreex.libs", "libembree4*.so*")))
    return found[0] if found else None


_LIB = None


def _library():
    """The loaded library with its prototypes declared, or None (once per process)."""
    global _LIB
    if _LIB is None:
        path = _library_path()
        lib = False
        if path is not None:
            try:
                lib = ctypes.CDLL(path)
                vp, u, i, sz = ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t
                for name, res, args in (
                        ("rtcNewDevice", vp, [ctypes.c_char_p]), ("rtcReleaseDevice", None, [vp]),
                        ("rtcGetDeviceError", i, [vp]), ("rtcGetDeviceProperty", ctypes.c_ssize_t, [vp, i]),
                        ("rtcNewScene", vp, [vp]), ("rtcReleaseScene", None, [vp]),
                        ("rtcCommitScene", None, [vp]), ("rtcNewGeometry", vp, [vp, i]),
                        ("rtcSetSharedGeometryBuffer", None, [vp, i, u, i, vp, sz, sz, sz]),
                        ("rtcCommitGeometry", None, [vp]), ("rtcAttachGeometry", u, [vp, vp]),
                        ("rtcReleaseGeometry", None, [vp])):
                    f = getattr(lib, name)
                    f.restype, f.argtypes = res, args
            except (OSError, AttributeError):
                lib = False
        _LIB = lib
    return _LIB or None


class PacketScene:
    """Triangle meshes as one Embree 4 scene for :func:`trace_maps` / :func:`trace_arrays`.

    ``fn`` and ``scene`` are the integers those kernels take. The vertex and index arrays are
    shared with Embree (not copied) and kept alive here; the scene lives as long as this object.
    """

    def __init__(self, lib, meshes):
        self._lib = lib
        self.device = lib.rtcNewDevice(None)
        if not self.device:
            raise OSError("rtcNewDevice failed")
        if lib.rtcGetDeviceProperty(self.device, _PROPERTY_VERSION_MAJOR) != 4:
            lib.rtcReleaseDevice(self.device)
            self.device = None
            raise OSError("not Embree 4")
        self.scene = lib.rtcNewScene(self.device)
        self._keep = []
        for m in meshes:
            # Embree reads vertices with 16-byte loads: one padding vertex after the last
            v = np.zeros((m.vertex_count + 1, 3), np.float32)
            v[:-1] = m.positions
            f = np.ascontiguousarray(m.faces, np.uint32)
            geom = lib.rtcNewGeometry(self.device, _GEOMETRY_TRIANGLE)
            lib.rtcSetSharedGeometryBuffer(geom, _BUFFER_VERTEX, 0, _FORMAT_FLOAT3, v.ctypes.data, 0, 12,
                                           m.vertex_count)
            lib.rtcSetSharedGeometryBuffer(geom, _BUFFER_INDEX, 0, _FORMAT_UINT3, f.ctypes.data, 0, 12, len(f))
            lib.rtcCommitGeometry(geom)
            lib.rtcAttachGeometry(self.scene, geom)
            lib.rtcReleaseGeometry(geom)
            self._keep.append((v, f))
        lib.rtcCommitScene(self.scene)
        error = lib.rtcGetDeviceError(self.device)
        if error:
            self.close()
            raise OSError(f"Embree error {error} while building the scene")
        self.fn = ctypes.cast(lib.rtcOccluded16, ctypes.c_void_p).value

    def close(self):
        if getattr(self, "scene", None):
            self._lib.rtcReleaseScene(self.scene)
            self.scene = None
        if getattr(self, "device", None):
            self._lib.rtcReleaseDevice(self.device)
            self.device = None

    def __del__(self):
        self.close()

    def occluded(self, origins, directions):
        """Occlusion of prepared rays, one thread: ``(N,)`` bool (a touch at t = 0 is no hit)."""
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(directions, np.float32)
        return trace_arrays(self.fn, self.scene, o, d, np.zeros(len(o), np.bool_))


def packet_scene(meshes):
    """A :class:`PacketScene` of ``meshes``, or None where packets are off or unavailable."""
    if os.environ.get("SGBAKE_EMBREE_PACKETS", "1") == "0":
        return None
    lib = _library()
    if lib is None:
        return None
    try:
        return PacketScene(lib, meshes)
    except OSError:
        return None
