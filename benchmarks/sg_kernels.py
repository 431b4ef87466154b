"""The compiled (numba) SG mixture kernel that ``sg_micro`` and ``scaling`` measure against numpy.

Kept with the benchmarks, not in the package: no baking stage calls it (the lighting fit has its
own fused kernels, :mod:`sgbake.lighting._kernels`). ``sgbake.sg`` is the reference algebra:
numpy, broadcasting, every identity in its stable form. Broadcasting a mixture of K lobes over N directions materialises an ``(N, K, 3)`` temporary, so
for large mixtures the loops here fuse the evaluation and the sum over lobes, with no temporary
and one pass over memory. They use the same stable form as ``sgbake.sg.evaluate``.

``evaluate_mixture`` is the kernel measured against numpy by ``benchmarks/sg_micro.py``; see
``benchmarks/RESULTS.md`` for the evaluations per second on the machine that produced them.
"""

from __future__ import annotations

import numba
import numpy as np

from sgbake.errors import UsageError

__all__ = ["evaluate_mixture", "max_threads"]


@numba.njit(cache=True, fastmath=False)
def _mixture_rows(directions, axis, sharpness, amplitude, out, start, stop):
    """Accumulate ``sum_k mu_k exp(-0.5 eta_k |w_i - xi_k|^2)`` into ``out[i]`` for i in [start, stop).

    Iwasaki 2013, eq. (1), ``mu exp(eta (w.xi - 1))``, with the exponent written as the half chord
    ``-0.5 eta |w - xi|^2`` (equal for unit vectors; Tokuyoshi 2025, "A numerically stable
    implementation of the vMF distribution on S2"): it is <= 0, so ``exp`` never overflows, and
    it has no cancellation near the axis where ``w.xi - 1`` loses every digit.
    """
    n_lobes = axis.shape[0]
    n_channels = amplitude.shape[1]
    for i in range(start, stop):
        wx = directions[i, 0]
        wy = directions[i, 1]
        wz = directions[i, 2]
        for k in range(n_lobes):
            dx = wx - axis[k, 0]
            dy = wy - axis[k, 1]
            dz = wz - axis[k, 2]
            f = np.exp(-0.5 * sharpness[k] * (dx * dx + dy * dy + dz * dz))
            for c in range(n_channels):
                out[i, c] += f * amplitude[k, c]


@numba.njit(cache=True)
def _mixture_serial(directions, axis, sharpness, amplitude):
    out = np.zeros((directions.shape[0], amplitude.shape[1]))
    _mixture_rows(directions, axis, sharpness, amplitude, out, 0, directions.shape[0])
    return out


@numba.njit(cache=True, parallel=True)
def _mixture_parallel(directions, axis, sharpness, amplitude):
    # Blocks of rows, not single rows: each prange iteration then does enough work to hide the
    # scheduling cost, and the blocks write disjoint rows of ``out`` (no reduction needed).
    n = directions.shape[0]
    out = np.zeros((n, amplitude.shape[1]))
    block = 256
    n_blocks = (n + block - 1) // block
    for b in numba.prange(n_blocks):
        start = b * block
        stop = min(start + block, n)
        _mixture_rows(directions, axis, sharpness, amplitude, out, start, stop)
    return out


def max_threads() -> int:
    """Threads numba may use on this machine (``NUMBA_NUM_THREADS``)."""
    return int(numba.config.NUMBA_NUM_THREADS)


def _as_array(name, value, ndim, last=None):
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim != ndim or (last is not None and array.shape[-1] != last):
        want = f"{ndim}-D" + (f" with last axis {last}" if last is not None else "")
        raise UsageError(f"{name} must be {want}, got shape {array.shape}")
    return array


def evaluate_mixture(directions, axis, sharpness, amplitude, *, threads: int | None = 1):
    """Sum of K SGs evaluated in N directions, compiled (Iwasaki 2013, eq. (1)).

    Parameters
    ----------
    directions : ndarray of shape (N, 3)
        Unit directions.
    axis : ndarray of shape (K, 3)
        Unit lobe axes.
    sharpness : ndarray of shape (K,)
        Lobe sharpness, >= 0.
    amplitude : ndarray of shape (K, C) or (K,)
        Lobe amplitudes (C channels, RGB: C = 3).
    threads : int or None
        1 (default) runs the serial kernel; n > 1 runs the ``prange`` kernel on n threads
        (``numba.set_num_threads``); None uses every thread numba has.

    Returns
    -------
    ndarray of shape (N, C) (or (N,) for an amplitude of shape (K,)), float64

    Notes
    -----
    The same value as ``sgbake.sg.evaluate(directions[:, None], axis, sharpness,
    amplitude).sum(axis=1)``, in the same stable half-chord form, summed in lobe order: it agrees
    with it to a few ulp of the sum (``tests/benchmarks/test_sg_kernels.py``: relative 1e-13 of the largest
    term). Nothing is materialised but the output.
    """
    directions = _as_array("directions", directions, 2, 3)
    axis = _as_array("axis", axis, 2, 3)
    sharpness = _as_array("sharpness", sharpness, 1)
    amplitude = np.ascontiguousarray(amplitude, dtype=np.float64)
    scalar = amplitude.ndim == 1
    if scalar:
        amplitude = amplitude[:, None]
    amplitude = _as_array("amplitude", amplitude, 2)
    k = axis.shape[0]
    if sharpness.shape[0] != k or amplitude.shape[0] != k:
        raise UsageError(f"axis, sharpness and amplitude must have the same number of lobes, got "
                         f"{k}, {sharpness.shape[0]} and {amplitude.shape[0]}")
    if np.any(sharpness < 0) or not np.all(np.isfinite(sharpness)):
        raise UsageError("sharpness must be finite and >= 0")
    if threads is not None and (int(threads) != threads or threads < 1):
        raise UsageError(f"threads must be a whole number >= 1, got {threads!r}")
    if threads == 1:
        out = _mixture_serial(directions, axis, sharpness, amplitude)
    else:
        n = max_threads() if threads is None else min(int(threads), max_threads())
        previous = numba.get_num_threads()
        numba.set_num_threads(n)
        try:
            out = _mixture_parallel(directions, axis, sharpness, amplitude)
        finally:
            numba.set_num_threads(previous)
    return out[:, 0] if scalar else out
