"""Fit a mixture of K spherical Gaussians to a lat-long environment map.

``L(w) ≈ sum_k mu_k exp(eta_k (w . xi_k - 1))`` (Iwasaki 2013, eq. (1), the light as K lobes of
section 4), found by minimising the solid-angle-weighted squared error

    E = sum_texels Omega_j |f(w_j) - L(w_j)|^2 / sum_texels Omega_j |L(w_j)|^2

(the square of the relative L2 error over the sphere, with exact texel solid angles) with
nlopt's LD_LBFGS and analytic gradients over every axis, sharpness and amplitude.

Parameterisation (one 7-vector per lobe): a free 3-vector ``v`` with ``xi = v / |v|``,
``eta = exp(s)`` and ``mu_c = exp(a_c)``, so sharpness and amplitudes stay positive without
constraints; ``s`` is bounded to the sharpness the sample set can resolve.

Coarse to fine, deterministic (no random numbers anywhere):

1. a coarse adaptive sample set (:func:`adaptive_samples`): the map averaged to 64 x 32 blocks,
   except the blocks holding most of the within-block variance (a sun, lamps, window edges),
   which keep every texel of the full map. Two deterministic starts, each followed by 40
   L-BFGS evaluations on all lobes, the one with the lower loss going on: the fixed-layout NNLS
   fit (wins on studios and overcast skies), and :func:`hybrid_init`, which places lobes greedily
   on the compact sources (each lobe on the largest residual radiance, with the sharpness and
   amplitude that remove the most residual energy, while one removes at least 2 % of it) and
   the fixed layout on the rest (docs/decisions/066-lighting-fit-loss-and-start.md);
2. a finer adaptive set (128 x 64 blocks, more texels kept, and the 8 neighbours of the blocks
   holding a sun or a lamp kept too, so a sharp lobe's tail is on full-resolution texels);
   L-BFGS again. The loss of an adaptive set differs from the full-resolution loss by the
   variance that the averaged blocks hide (which no fit can change) and by the lobes' variation
   inside a block; an averaged block only bounds a lobe to at least its own width (a sharper one
   would sit between the samples and carry a different energy on them than on the map);
3. the amplitudes re-solved (:func:`resolve_amplitudes`, non-negative least squares per channel,
   axes and sharpness fixed) on radiance plus ``w`` times the irradiance at 32 x 16 normals, for
   ``w`` in :data:`RESOLVE_WEIGHTS`; the smallest ``w`` whose irradiance error on the samples is
   under 1 % is kept (else the lowest irradiance error within 2 x the best radiance error + 0.05).
   The radiance loss is dominated by a sun's few texels, irradiance is a low-pass quantity that
   the optimiser trades away; irradiance is linear in the amplitudes, so this costs a few
   ``K x K`` solves (it lowers the irradiance error on every shared map, to 0.24-1.02 % at
   1024x512, K = 32: docs/lighting.md, docs/decisions/067-lighting-amplitude-resolve.md). In this
   term a lobe narrower than its samples (a sun of one texel on a small map) weighs with its
   exact energy, as the runtime integrates it, not with its texel sum.

The error reported (:mod:`sgbake.lighting.metrics`) is always measured on the full map.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import functools
import time
from typing import NamedTuple

import numpy as np

from sgbake import sphere
from sgbake.errors import UsageError, check_range
from sgbake.lighting import _kernels
from sgbake.lighting.environment import resample_latlong
from sgbake.lighting.metrics import radiance_error

#: Largest lobe count accepted (the runtime's uniform block holds at most this many).
MAX_LOBES = 256
#: Candidate sharpness values of the greedy placement.
_GREEDY_SHARPNESS = np.geomspace(0.5, 131072.0, 19)


@dataclass
class FitResult:
    """An SG mixture: ``axis (K, 3)``, ``sharpness (K,)``, ``amplitude (K, 3)``, float64.

    ``loss`` is the relative squared error on the last stage's sample set; ``stages`` holds per
    stage ``{"samples", "evaluations", "loss", "seconds"}``.
    """

    axis: np.ndarray
    sharpness: np.ndarray
    amplitude: np.ndarray
    loss: float = float("nan")
    stages: list = field(default_factory=list)

    @property
    def lobes(self) -> int:
        return int(self.sharpness.shape[0])

    def evaluate(self, directions):
        """Radiance of the mixture in ``directions (..., 3)``: ``(..., 3)`` float64."""
        d = np.asarray(directions, np.float64)
        flat = np.ascontiguousarray(d.reshape(-1, 3))
        out = _kernels.mixture_evaluate(flat, self.axis, self.sharpness, self.amplitude)
        return out.reshape(d.shape[:-1] + (3,))


# --------------------------------------------------------------------------------------------
# sample sets
# --------------------------------------------------------------------------------------------

@dataclass
class SampleSet:
    """Directions ``(N, 3)``, solid angles ``(N,)`` and radiance ``(N, 3)`` standing for a map."""

    dirs: np.ndarray
    omega: np.ndarray
    radiance: np.ndarray
    max_sharpness: float
    #: Per sample, the largest sharpness it resolves (``max_sharpness`` for full-resolution
    #: texels, less for averaged blocks); a lobe may not be sharper than its nearest sample
    #: resolves, or it could hide between the samples of an averaged region.
    resolves: np.ndarray | None = None
    #: What the optimiser derives from the set alone (its blur terms), kept for the next
    #: optimisation on the same set.
    derived: dict = field(default_factory=dict, repr=False, compare=False)

    def sharpness_bound(self, axis):
        """Upper sharpness bound of lobes on ``axis (K, 3)``: what their nearest sample resolves."""
        if self.resolves is None:
            return np.full(axis.shape[0], self.max_sharpness)
        cos = axis @ self.dirs.T
        nearest = np.argmax(cos, axis=1)
        out = self.resolves[nearest].copy()
        # a lobe just outside a run of full-resolution texels has one of them as its nearest
        # sample, but its nearest texel of the map is in the averaged block next to it, which the
        # samples do not see (measured on moonless_golf: sampled energy 0.001 of the map's); such
        # a lobe is resolved only as an averaged block is. 0.75 texel: past the half diagonal.
        texel = np.sqrt(2.0 * np.pi / self.max_sharpness)   # see _resolvable_sharpness
        far = np.max(cos, axis=1) < np.cos(0.75 * texel)
        out[far] = np.minimum(out[far], float(np.min(self.resolves)))
        return out

    @property
    def energy(self) -> float:
        return float(np.sum(self.omega[:, None] * self.radiance ** 2))


def _texel_sharpness(height: int) -> float:
    """Sharpness of a lobe one texel wide (``1/sqrt(eta) = pi / height``) on a map of ``height`` rows."""
    h = np.pi / height
    return 1.0 / (h * h)


def _resolvable_sharpness(height: int) -> float:
    """Largest sharpness a map of ``height`` rows resolves: ``2 pi / h^2``, the lobe whose energy
    ``2 pi mu / eta`` is its peak times an equatorial texel's solid angle ``h^2`` (width
    ``h / sqrt(2 pi)``, 0.4 texel). A sharper lobe can match a one-texel sun at the texel's centre
    while carrying a fraction of its energy (a one-texel sun on a 64 x 32 sky: 0.76 % irradiance
    error with this bound; docs/decisions/067-lighting-amplitude-resolve.md)."""
    return 2.0 * np.pi * _texel_sharpness(height)


def uniform_samples(latlong, width: int) -> SampleSet:
    """The map area-averaged to ``width x width/2`` texels (exact band solid angles)."""
    width = int(min(width, latlong.shape[1]))
    img = resample_latlong(latlong, width).astype(np.float64)
    h = img.shape[0]
    dirs = sphere.latlong_directions(width, h).reshape(-1, 3)
    omega = np.broadcast_to(sphere.latlong_solid_angles(width, h), (h, width)).reshape(-1)
    return SampleSet(np.ascontiguousarray(dirs), np.ascontiguousarray(omega),
                     np.ascontiguousarray(img.reshape(-1, 3)), _resolvable_sharpness(h))


def adaptive_samples(latlong, block_width: int = 128, budget: int = 8192,
                     keep: float = 0.999999, dilate: bool = False) -> SampleSet:
    """Blocks of the map averaged, except the high-variance blocks, which keep their texels.

    The map is cut into ``block_width x block_width/2`` blocks (of ``b x b`` texels). Blocks are
    split back into their texels in decreasing order of their hidden variance
    ``sum Omega |L - mean|^2`` until ``keep`` of the total hidden variance is kept or ``budget``
    extra samples are used; with ``dilate``, when 99 % of it is in at most 16 blocks (a sun,
    lamps), those blocks also split their 8 neighbours, within another quarter of ``budget``.
    Falls back to :func:`uniform_samples` when the map does not divide into blocks.
    """
    latlong = np.asarray(latlong)
    h, w = latlong.shape[:2]
    if w <= block_width or w % block_width or h % (block_width // 2) or w // block_width != h // (block_width // 2):
        return uniform_samples(latlong, min(w, 2 * block_width))
    b = w // block_width
    hb, wb = h // b, w // b
    img = latlong.astype(np.float64)
    omega_row = sphere.latlong_solid_angles(w, h)[:, 0]                      # (h,)
    blocks = img.reshape(hb, b, wb, b, 3)
    om = omega_row.reshape(hb, b)[:, :, None, None, None]                   # (hb, b, 1, 1, 1)
    om_block = om.sum(axis=1)[:, 0, 0, 0] * b                                  # (hb,)
    mean = (blocks * om).sum(axis=(1, 3)) / om_block[:, None, None]          # (hb, wb, 3)
    dev = blocks - mean[:, None, :, None, :]
    hidden = (om * dev * dev).sum(axis=(1, 3, 4))                            # (hb, wb)
    order = np.argsort(hidden.ravel(), kind="stable")[::-1]
    cum = np.cumsum(hidden.ravel()[order])
    total = cum[-1] if cum.size else 0.0
    n_split = 0
    if total > 0:
        n_split = int(np.searchsorted(cum, keep * total) + 1)
        n_split = min(n_split, budget // (b * b - 1), order.size)
    split = np.zeros(hb * wb, bool)
    split[order[:n_split]] = True
    split = split.reshape(hb, wb)
    if n_split and dilate:
        # the blocks holding 99 % of the hidden variance (a sun, a lamp: at most 16) take their
        # 8 neighbours with them, so that a sharp lobe on the edge of such a block has its tail
        # on full-resolution texels too (else such a lobe's energy on the samples is not its
        # energy on the map)
        n_core = int(np.searchsorted(cum, 0.99 * total) + 1)
        # only compact sources: where 99 % of the hidden variance is spread over more than 16
        # blocks (an overcast sky, a city), no lobe is sharp enough to need it
        for blk in order[:n_core if n_core <= 16 else 0]:
            ci, cj = divmod(int(blk), wb)
            grown = split.copy()
            grown[max(ci - 1, 0):ci + 2, [(cj - 1) % wb, cj, (cj + 1) % wb]] = True
            if int(grown.sum()) - n_split > budget // (4 * (b * b - 1)):
                break  # at most a quarter of the budget more
            split = grown
        n_split = int(split.sum())

    cdirs = sphere.latlong_directions(wb, hb)
    comega = np.broadcast_to(om_block[:, None], (hb, wb))
    parts_d = [cdirs[~split]]
    parts_o = [comega[~split]]
    parts_l = [mean[~split]]
    if n_split:
        fdirs = sphere.latlong_directions(w, h).reshape(hb, b, wb, b, 3)
        fom = np.broadcast_to(omega_row.reshape(hb, b)[:, :, None, None], (hb, b, wb, b))
        bi, bj = np.nonzero(split)
        parts_d.append(fdirs[bi, :, bj].reshape(-1, 3))
        parts_o.append(fom[bi, :, bj].reshape(-1))
        parts_l.append(blocks[bi, :, bj].reshape(-1, 3))
    dirs = np.concatenate([p.reshape(-1, 3) for p in parts_d])
    omega = np.concatenate([p.reshape(-1) for p in parts_o])
    rad = np.concatenate([p.reshape(-1, 3) for p in parts_l])
    max_eta = _resolvable_sharpness(h if n_split else hb)
    # an averaged block's sample is the block mean, a lobe's value at its centre is not: only a
    # lobe at least a block wide (sharpness <= 1 / block^2) is seen faithfully. Measured on
    # rooitou_park with the quarter-block bound: a lobe of sharpness 6640 on an averaged block had
    # 2.5 times its map energy on the samples.
    resolves = np.full(dirs.shape[0], _texel_sharpness(hb))
    resolves[parts_d[0].reshape(-1, 3).shape[0]:] = _resolvable_sharpness(h)
    return SampleSet(np.ascontiguousarray(dirs), np.ascontiguousarray(omega),
                     np.ascontiguousarray(rad), max_eta, resolves)


# --------------------------------------------------------------------------------------------
# the fit
# --------------------------------------------------------------------------------------------

def greedy_init(samples: SampleSet, lobes: int, min_gain: float = 0.0):
    """Deterministic placement: each lobe on the largest remaining residual radiance.

    The axis is the sample with the largest positive residual luminance; the sharpness is the
    candidate (geometric, 0.5..4096, capped by the samples' resolution) whose least-squares
    amplitude ``mu_c = <r_c, G> / <G, G>`` (solid-angle weighted) removes the most residual
    energy ``sum_c <r_c, G>^2 / <G, G>``. Ties go to the first sample in scan order. With
    ``min_gain``, placement stops (and fewer lobes are returned) at the first lobe that would
    remove less than that share of the samples' energy.
    """
    dirs, om = samples.dirs, samples.omega
    resid = samples.radiance.copy()
    lum_w = np.array([0.2126, 0.7152, 0.0722])
    cands = _GREEDY_SHARPNESS[_GREEDY_SHARPNESS <= samples.max_sharpness]
    if cands.size == 0:
        cands = _GREEDY_SHARPNESS[:1]
    axis = np.zeros((lobes, 3))
    eta = np.zeros(lobes)
    mu = np.zeros((lobes, 3))
    # a floor well above 0: the log-amplitude's gradient is proportional to the amplitude, so a
    # lobe started at 1e-6 of the mean could never come back to life
    floor = max(1e-3 * float(np.mean(samples.radiance)), 1e-12)
    blocked = np.zeros(dirs.shape[0], bool)
    for k in range(lobes):
        score = np.where(blocked, -np.inf, resid @ lum_w)
        j = int(np.argmax(score))
        xi = dirs[j]
        h = 0.5 * np.sum((dirs - xi) ** 2, axis=1)
        # no sharper than the chosen sample resolves: a sharp lobe on an averaged block would sit
        # between the samples, with no gradient to bring it back (measured: 17 of 32 lobes on
        # rooitou_park were such dead lobes)
        limit = samples.max_sharpness if samples.resolves is None else samples.resolves[j]
        usable = cands[cands <= limit]
        usable = usable if usable.size else cands[:1]
        best = (-np.inf, usable[0], np.full(3, floor))
        for c in usable:
            g = np.exp(-c * h)
            gg = np.sum(om * g * g)
            proj = (om * g) @ resid
            amp = np.maximum(proj / gg, floor)
            gain = float(np.sum(2.0 * amp * proj - amp * amp * gg))
            if gain > best[0]:
                best = (gain, c, amp)
        gain, c, amp = best
        if gain < min_gain * samples.energy:
            return axis[:k], eta[:k], mu[:k]
        axis[k], eta[k], mu[k] = xi, c, amp
        # a second lobe on the same sample would only repeat this one
        blocked |= h < 0.5 / c
        resid -= np.exp(-c * h)[:, None] * amp[None, :]
    return axis, eta, mu


def _pack(axis, eta, mu):
    return np.concatenate([axis, np.log(eta)[:, None], np.log(mu)], axis=1).ravel()


def _unpack(x, k):
    p = x.reshape(k, 7)
    v = p[:, :3]
    # |v| -> 0 would make the axis undefined; the bounds keep v in a box, not off the origin
    norm = np.maximum(np.linalg.norm(v, axis=1), 1e-9)
    axis = v / norm[:, None]
    return axis, np.exp(p[:, 3]), np.exp(p[:, 4:7]), v, norm


#: Sharpness of the blur in the low-frequency term of the loss (a lobe about as wide as the
#: clamped cosine's best single-SG fit, 2.133, Wang et al. 2009), and its weight: without the term
#: a sun decides the fit and irradiance errors reach 14-25 % on sun maps
#: (docs/decisions/066-lighting-fit-loss-and-start.md).
BLUR_SHARPNESS = 2.0
BLUR_WEIGHT = 10.0
_BLUR_AXES = 128
#: A second, narrower blur term ``(sharpness, axes, weight)``: it keeps the energy right at the
#: scale that shadows see (a lobe about 10 degrees wide). Without it a sun's lobe, broader than
#: its disk, overshoots in a ring around it and L2 drives every neighbouring lobe towards zero, so
#: everything in a shadow loses the sky (the `diffuse` example's shadowed ground: 1.3 % RMS
#: irradiance error with the term; radiance error up by at most 0.024 on the shared maps;
#: docs/decisions/066-lighting-fit-loss-and-start.md).
LOCAL_BLUR = (32.0, 384, 10.0)
_BLUR_CELLS = 64
#: Entries of the narrow blur below this fraction of its peak are dropped (a sparse matrix).
BLUR_SPARSE = 1e-3


def _blur_operator(samples: SampleSet, sharpness: float = None, n_axes: int = None):
    """The blur ``B r`` as ``(matrix, cell)``: residuals are summed (solid-angle weighted) into a
    64 x 32 lat-long grid of cells, and ``B[i, c] = G(x_c; a_i, sharpness)`` for ``n_axes``
    spherical-Fibonacci axes ``a_i`` and cell centres ``x_c`` (default: BLUR_SHARPNESS, 128 axes).
    Moving a sample to its cell centre (at most 0.07 rad) changes a sharpness-2 kernel by under
    15 %: enough for a term that only has to keep the low frequencies in the loss, and 30 times
    cheaper than the per-sample matrix."""
    sharpness = BLUR_SHARPNESS if sharpness is None else float(sharpness)
    u, v = sphere.direction_to_latlong(samples.dirs)
    cols = np.minimum((u * _BLUR_CELLS).astype(np.int64), _BLUR_CELLS - 1)
    rows = np.minimum((v * (_BLUR_CELLS // 2)).astype(np.int64), _BLUR_CELLS // 2 - 1)
    cell = rows * _BLUR_CELLS + cols
    return _blur_matrix(sharpness, _BLUR_AXES if n_axes is None else int(n_axes)), cell


@functools.lru_cache(maxsize=4)
def _blur_matrix(sharpness: float, n_axes: int):
    """``G(x_c; a_i, sharpness)`` for the Fibonacci axes and the cell centres: the same for every
    sample set, so it is built once per process (each fit runs four optimisations); the narrow
    blur's is sparse (entries under :data:`BLUR_SPARSE` of the peak dropped: it multiplies several
    times faster). Read-only."""
    axes = sphere.fibonacci_directions(n_axes)
    centres = sphere.latlong_directions(_BLUR_CELLS, _BLUR_CELLS // 2).reshape(-1, 3)
    mat = np.exp(sharpness * (axes @ centres.T - 1.0))
    if sharpness > BLUR_SHARPNESS:
        from scipy import sparse

        return sparse.csr_matrix(np.where(mat >= BLUR_SPARSE, mat, 0.0))
    mat.flags.writeable = False
    return mat


def _cell_sum(values, cell, n):
    return np.stack([np.bincount(cell, weights=values[:, c], minlength=n) for c in range(values.shape[1])], axis=1)


#: :func:`optimise` keeps its start when the best point's radiance loss (a squared relative
#: error) exceeds this multiple of the start's: the relative L2 error doubled.
START_GUARD = 4.0


class Optimised(NamedTuple):
    """What :func:`optimise` returns: the best lobes found, the radiance term of the loss and the
    whole loss (radiance plus blur terms) at them, and the loss evaluations it took."""

    axis: np.ndarray
    sharpness: np.ndarray
    amplitude: np.ndarray
    radiance_loss: float
    total_loss: float
    evaluations: int


def _blur_terms(samples: SampleSet):
    """``(terms, cell)``: ``(matrix, weight, norm)`` per blur scale of the loss (the broad blur at
    :data:`BLUR_WEIGHT`, then :data:`LOCAL_BLUR`), every scale sharing the cells ``cell``."""
    terms = []
    cell = None
    scales = [(BLUR_SHARPNESS, _BLUR_AXES, BLUR_WEIGHT)]
    if BLUR_WEIGHT > 0 and LOCAL_BLUR[2] > 0:
        scales.append(LOCAL_BLUR)
    for sharp, n_axes, weight in scales:
        if weight <= 0:
            continue
        mat, cell = _blur_operator(samples, sharp, int(n_axes))
        bl = mat @ _cell_sum(samples.omega[:, None] * samples.radiance, cell, mat.shape[1])
        norm_b = float(np.sum(bl * bl))
        if norm_b > 0:
            terms.append((mat, float(weight), norm_b))
    return terms, cell


def _derived_blur(samples: SampleSet):
    """``(cell, rows)``: each sample's blur cell and the stacked blur rows (:func:`_blur_rows`) of
    ``samples``, built on first use and kept in ``samples.derived`` for later optimisations."""
    if "blur" not in samples.derived:
        terms, cell = _blur_terms(samples)
        if cell is None:  # no blur term: every sample in one (unused) cell
            cell = np.zeros(samples.dirs.shape[0], np.int64)
        samples.derived["blur"] = (cell, _blur_rows(terms, _BLUR_CELLS * (_BLUR_CELLS // 2)))
    return samples.derived["blur"]


def _blur_rows(terms, ncell):
    """The blur terms as stacked rows for :func:`_kernels.fit_objective`: the dense matrices' rows
    and the sparse ones' (CSR), each row with its term's ``weight / norm``."""
    from scipy import sparse as sp

    dense = [(m, w / nb) for m, w, nb in terms if isinstance(m, np.ndarray)]
    csr = [(sp.csr_matrix(m), w / nb) for m, w, nb in terms if not isinstance(m, np.ndarray)]
    d = np.ascontiguousarray(np.concatenate([m for m, _ in dense]) if dense else np.zeros((0, ncell)), np.float64)
    dc = np.concatenate([np.full(m.shape[0], c) for m, c in dense]) if dense else np.zeros(0)
    s = sp.vstack([m for m, _ in csr], format="csr") if csr else sp.csr_matrix((0, ncell))
    s.indptr, s.indices = s.indptr.astype(np.int64), s.indices.astype(np.int64)
    s.data = np.ascontiguousarray(s.data, np.float64)
    sc = np.concatenate([np.full(m.shape[0], c) for m, c in csr]) if csr else np.zeros(0)
    return d, dc, s, sc


def _start_and_bounds(samples: SampleSet, axis, eta, mu):
    """``(x0, lower, upper)`` of the packed parameters: a lobe sharper than its samples resolve
    starts at the bound with its energy (~ mu / eta) kept; amplitudes up to 1e3 x the brightest
    sample."""
    k = eta.shape[0]
    bound = np.maximum(samples.sharpness_bound(axis), 0.06)
    clipped = np.minimum(eta, bound)
    mu = mu * (clipped / eta)[:, None]
    eta = clipped
    x0 = _pack(axis, eta, mu)
    lo = np.tile(np.array([-2.0, -2.0, -2.0, np.log(0.05), -60.0, -60.0, -60.0]), k)
    hi_amp = np.log(max(float(samples.radiance.max()), 1e-30) * 1e3)
    hi = np.tile(np.array([2.0, 2.0, 2.0, 0.0, hi_amp, hi_amp, hi_amp]), k).reshape(k, 7)
    hi[:, 3] = np.log(bound)
    hi = hi.ravel()
    return np.clip(x0, lo + 1e-9, hi - 1e-9), lo, hi


def _lbfgs(objective, x0, lo, hi, max_evaluations: int):
    """nlopt's LD_LBFGS from ``x0`` within ``[lo, hi]``; the caller keeps the best point the
    objective saw (an nlopt failure ends the run, see :func:`optimise`)."""
    import nlopt

    opt = nlopt.opt(nlopt.LD_LBFGS, x0.size)
    opt.set_lower_bounds(lo)
    opt.set_upper_bounds(hi)
    opt.set_min_objective(objective)
    opt.set_maxeval(int(max_evaluations))
    opt.set_ftol_rel(1e-9)
    opt.set_vector_storage(12)
    try:
        opt.optimize(x0)
    except (nlopt.RoundoffLimited, getattr(nlopt, "runtime_error", RuntimeError), RuntimeError, ValueError):
        pass


class Cancelled(Exception):
    """A fit stopped through its ``cancel`` event (:func:`fit_mixture`): its result is not wanted."""


def optimise(samples: SampleSet, axis, eta, mu, max_evaluations: int = 150, cancel=None) -> Optimised:
    """L-BFGS (nlopt LD_LBFGS) on all lobe parameters over ``samples``; returns the best found.

    The loss is ``|r|^2 / |L|^2 + Σ_b w_b |B_b r|^2 / |B_b L|^2`` with ``r = f - L`` solid-angle
    weighted and ``B_b`` SG blurs: a broad one (sharpness 2 at 128 axes, w = ``BLUR_WEIGHT``) and
    :data:`LOCAL_BLUR` (sharpness 32 at 384 axes). The first term is the radiance error, the blurs
    keep the low and middle frequencies (what irradiance and shadows see) from being traded away
    for the last digits of a sun, whose texels dominate the first term by 1e5 on
    maps with one. ``nlopt.RoundoffLimited`` (the line search cannot improve further in
    floating point) ends the run with the best point seen, which is what it means; so does
    nlopt's generic failure (``nlopt.runtime_error``, which nlopt 2.9+ raises instead of
    Python's ``RuntimeError`` when L-BFGS's line search gives up, e.g. with a sun 200x the sky
    whose lobe sits at the sharpness bound): the best point seen is still a valid fit.
    ``cancel`` (a ``threading.Event``): once set, the next evaluation raises :class:`Cancelled`.
    """
    k = eta.shape[0]
    norm_e = samples.energy
    if norm_e <= 0:
        return Optimised(axis, eta, mu, 0.0, 0.0, 0)
    cell, (dense, dense_coef, sparse, sparse_coef) = _derived_blur(samples)
    best = {"loss": np.inf, "x": None, "n": 0, "radiance": np.inf}
    gstore = np.empty((samples.dirs.shape[0], k))   # the lobes' values, shared by value and gradient
    no_grad = np.empty(0)

    def objective(x, grad):
        if cancel is not None and cancel.is_set():
            raise Cancelled()
        # one compiled call (it releases the GIL: the next rung fits on a thread while one is scored)
        loss, rad = _kernels.fit_objective(x, samples.dirs, samples.radiance, samples.omega, cell, dense,
                                           dense_coef, sparse.indptr, sparse.indices, sparse.data, sparse_coef,
                                           norm_e, gstore, grad if grad.size else no_grad)
        best["n"] += 1
        if best["n"] == 1:
            best["start"] = (rad, x.copy(), float(loss))
        if loss < best["loss"]:
            best["loss"], best["x"], best["radiance"] = loss, x.copy(), rad
        return float(loss)

    x0, lo, hi = _start_and_bounds(samples, axis, eta, mu)
    _lbfgs(objective, x0, lo, hi, max_evaluations)
    x = best["x"] if best["x"] is not None else x0
    rad = best["radiance"]
    total = best["loss"]
    if "start" in best and rad > START_GUARD * best["start"][0]:
        # the blur terms bought their frequencies with far more radiance error than the start had:
        # keep the start (a guard; measured on venice_sunset with a blur weight of 30: radiance
        # error 1.33). Its total loss is kept too, so that two starts still compare fairly (with
        # an infinite one moonless_golf's hybrid start, the only one with a lobe on the moon, lost
        # to the layout start: radiance error 0.99 at 512x256).
        rad, x, total = best["start"]
    ax, et, am, _, _ = _unpack(x, k)
    return Optimised(ax, et, am, float(rad), float(total), int(best["n"]))


#: Normals of the irradiance term of the amplitude re-solve: centres of a 32 x 16 lat-long grid
#: (solid-angle weighted, as in the error report), and the 64 x 32 cells the samples are pooled in.
_IRR_NORMALS = 32
_IRR_CELLS = 64


def _irradiance_operator(samples: SampleSet):
    """``(C, cell, weight)``: irradiance at the 32 x 16 normals of values ``x`` on the samples is
    ``C @ cellsum(Omega x)`` with ``C[i, c] = max(0, n_i . x_c)`` over the 64 x 32 cell centres."""
    u, v = sphere.direction_to_latlong(samples.dirs)
    cols = np.minimum((u * _IRR_CELLS).astype(np.int64), _IRR_CELLS - 1)
    rows = np.minimum((v * (_IRR_CELLS // 2)).astype(np.int64), _IRR_CELLS // 2 - 1)
    cell = rows * _IRR_CELLS + cols
    centres = sphere.latlong_directions(_IRR_CELLS, _IRR_CELLS // 2).reshape(-1, 3)
    normals = sphere.latlong_directions(_IRR_NORMALS, _IRR_NORMALS // 2).reshape(-1, 3)
    weight = np.broadcast_to(sphere.latlong_solid_angles(_IRR_NORMALS, _IRR_NORMALS // 2),
                             (_IRR_NORMALS // 2, _IRR_NORMALS)).reshape(-1)
    return np.maximum(normals @ centres.T, 0.0), cell, weight


def _nnls_gram(gram, rhs):
    """``min |A x - b|^2, x >= 0`` from ``A^T A`` and ``A^T b`` (columns scaled to unit norm,
    a 1e-10 ridge against duplicate lobes), by ``scipy.optimize.nnls`` on the Cholesky factor."""
    from scipy.optimize import nnls

    d = np.sqrt(np.maximum(np.diag(gram), 0.0))
    live = d > 0
    x = np.zeros(gram.shape[0])
    if not np.any(live):
        return x
    g = gram[np.ix_(live, live)] / np.outer(d[live], d[live]) + 1e-10 * np.eye(int(live.sum()))
    chol = np.linalg.cholesky(g)
    y = np.linalg.solve(chol, rhs[live] / d[live])
    sol, _ = nnls(chol.T, y, maxiter=50 * g.shape[0])
    x[live] = sol / d[live]
    return x


def resolve_amplitudes(samples: SampleSet, axis, eta, mu, weights):
    """Amplitudes re-solved per channel (non-negative least squares), axes and sharpness fixed,
    on ``|r|^2 / |L|^2 + w |E r|^2 / |E L|^2`` with ``E`` the irradiance at 32 x 16 normals.

    Irradiance is linear in the amplitudes, so this is a small ``K x K`` problem per weight.
    Lobes sharper than their nearest sample resolves are dropped (amplitude 0). Returns
    ``[(mu, radiance_loss, irradiance_loss), ...]`` per weight in ``weights``, the losses being
    the two squared relative errors on the samples.
    """
    from sgbake.sg import integral

    k = eta.shape[0]
    dirs, om, rad = samples.dirs, samples.omega, samples.radiance
    g = np.exp(-0.5 * eta[None, :] * np.sum((dirs[:, None, :] - axis[None]) ** 2, axis=2))  # (N, K)
    # a lobe is free when the samples see it faithfully (SampleSet.sharpness_bound)
    free = eta <= samples.sharpness_bound(axis) * (1.0 + 1e-9)
    # a lobe sharper than its samples resolve is dropped (amplitude 0 here, the floor later): its
    # energy on the samples is not its energy on the map, so neither term can weigh it
    mu = np.where(free[:, None], mu, 0.0)
    target = rad
    cos, cell, wn = _irradiance_operator(samples)
    ncell = cos.shape[1]
    e_lobe = cos @ _cell_sum(om[:, None] * g, cell, ncell)                 # (normals, K)
    # A lobe narrower than the coarsest samples around it (a sun, a lamp) has a texel sum that is
    # not its energy: at a texel centre it is sampled at its peak, beside one it is missed. The
    # runtime integrates the lobe exactly, so its irradiance here takes the lobe's exact energy
    # (Iwasaki 2013, eq. (7); docs/decisions/067-lighting-amplitude-resolve.md). "Narrower" is
    # sharper than one texel (see _resolvable_sharpness).
    broad = samples.max_sharpness / (2.0 * np.pi) if samples.resolves is None else float(np.min(samples.resolves))
    on_samples = np.sum(om[:, None] * g, axis=0)
    sharp = (eta > broad) & (on_samples > 0)
    scale = np.ones(k)
    scale[sharp] = integral(eta[sharp], 1.0) / on_samples[sharp]
    e_lobe *= scale[None, :]
    e_map = cos @ _cell_sum(om[:, None] * rad, cell, ncell)                 # (normals, 3)
    e_target = e_map
    norm_r = max(samples.energy, 1e-300)
    norm_e = max(float(np.sum(wn[:, None] * e_map ** 2)), 1e-300)
    gf, ef = g[:, free], e_lobe[:, free]
    gram_r = (gf * om[:, None]).T @ gf / norm_r
    gram_e = (ef * wn[:, None]).T @ ef / norm_e
    rhs_r = (gf * om[:, None]).T @ target / norm_r
    rhs_e = (ef * wn[:, None]).T @ e_target / norm_e
    out = []
    for w in weights:
        m = mu.copy()
        for c in range(3):
            m[free, c] = _nnls_gram(gram_r + w * gram_e, rhs_r[:, c] + w * rhs_e[:, c])
        f = g @ m
        lr = float(np.sum(om[:, None] * (f - rad) ** 2)) / norm_r
        le = float(np.sum(wn[:, None] * (e_lobe @ m - e_map) ** 2)) / norm_e
        out.append((m, lr, le))
    return out


#: Weights of the irradiance term tried by the final amplitude re-solve, the irradiance error
#: (relative, on the samples) it aims under, and how much radiance error (relative to the best
#: weight's) a lower irradiance error may cost when no weight reaches the aim; see
#: :func:`_pick_amplitudes` (the values: docs/decisions/067-lighting-amplitude-resolve.md).
RESOLVE_WEIGHTS = (0.0, 1.0, 3.0, 10.0, 30.0, 100.0)
RESOLVE_IRRADIANCE = 0.01
RESOLVE_RADIANCE_SLACK = 2.0
#: ... plus this much radiance error (relative L2): with a tiny best radiance error the slack
#: alone allows no trade at all.
RESOLVE_RADIANCE_MARGIN = 0.05


def _pick_amplitudes(samples: SampleSet, axis, eta, mu):
    """The final re-solve: of the :data:`RESOLVE_WEIGHTS`, the smallest whose irradiance error on
    the samples is under :data:`RESOLVE_IRRADIANCE`; when none is, the one with the lowest
    irradiance error among those whose radiance error is within ``RESOLVE_RADIANCE_SLACK`` x the
    best one plus :data:`RESOLVE_RADIANCE_MARGIN`. Returns
    ``(axis, eta, mu, radiance_loss, irradiance_loss, weight)``."""
    cands = resolve_amplitudes(samples, axis, eta, mu, RESOLVE_WEIGHTS)
    pick = None
    for w, (m, lr, le) in zip(RESOLVE_WEIGHTS, cands):
        if le <= RESOLVE_IRRADIANCE ** 2:
            pick = (m, lr, le, w)
            break
    if pick is None:
        best_r = min(c[1] for c in cands)
        allowed = (RESOLVE_RADIANCE_SLACK * np.sqrt(best_r) + RESOLVE_RADIANCE_MARGIN) ** 2
        ok = [(c[2], i) for i, c in enumerate(cands) if c[1] <= allowed]
        i = min(ok)[1]
        pick = (*cands[i], RESOLVE_WEIGHTS[i])
    m, lr, le, w = pick
    # NNLS may zero a lobe; keep it alive (a positive floor, as the starts do) so the result stays
    # a valid mixture with positive amplitudes
    floor = max(1e-9 * float(np.mean(samples.radiance)), 1e-30)
    return axis, eta, np.maximum(m, floor), lr, le, w


def fixed_layout_fit(samples, lobes: int, sharpness_grid=None):
    """Amplitude-only non-negative least squares on a fixed spherical-Fibonacci layout.

    One shared sharpness for all lobes, the best (lowest loss on ``samples``) of
    ``sharpness_grid`` (default: 12 values log-spaced around the layout's spacing
    ``eta ≈ K / (4 pi) * 4``); amplitudes per channel by ``scipy.optimize.nnls`` on the
    solid-angle-weighted system. Returns a :class:`FitResult`. The baseline of the error tables
    (:mod:`sgbake.lighting.metrics`) and the start of :func:`layout_init`.
    """
    from scipy.optimize import nnls

    axis = sphere.fibonacci_directions(int(lobes))
    if sharpness_grid is None:
        centre = max(lobes / np.pi, 0.25)
        sharpness_grid = centre * np.geomspace(0.125, 8.0, 12)
    sw = np.sqrt(samples.omega)
    b = samples.radiance * sw[:, None]
    best = None
    for eta in sharpness_grid:
        a = np.exp(eta * (samples.dirs @ axis.T - 1.0)) * sw[:, None]
        amp = np.zeros((lobes, 3))
        loss = 0.0
        for c in range(3):
            amp[:, c], rn = nnls(a, b[:, c], maxiter=50 * lobes)
            loss += rn * rn
        if best is None or loss < best[0]:
            best = (loss, eta, amp)
    loss, eta, amp = best
    return FitResult(axis, np.full(lobes, float(eta)), amp, float(loss / samples.energy), [])


def layout_init(samples: SampleSet, lobes: int):
    """The fixed-layout NNLS fit (spherical-Fibonacci axes, best shared sharpness) as a start."""
    base = fixed_layout_fit(samples, lobes, np.geomspace(0.25, 4.0, 5) * max(lobes / np.pi, 0.25))
    floor = max(1e-3 * float(np.mean(samples.radiance)), 1e-12)
    return base.axis.copy(), base.sharpness.copy(), np.maximum(base.amplitude, floor)


#: A greedy lobe of :func:`hybrid_init` must remove at least this share of the samples' energy.
HYBRID_GAIN = 0.02
#: Evaluations each start gets on the coarse set before the better one goes on (measured at
#: 1024x512, K = 32, every shared map: 40 trial + 110 evaluations give the same or lower errors
#: than 150 on each start, in 0.6 of the time).
START_EVALUATIONS = 40


def hybrid_init(samples: SampleSet, lobes: int):
    """Greedy lobes on the compact sources, the fixed layout on what is left.

    :func:`greedy_init` places lobes while each removes at least :data:`HYBRID_GAIN` of the
    samples' energy (a sun, a moon, a lamp), and the fixed-layout NNLS fit of the remaining lobes
    takes the residual (the sky, the walls); without such a source this is :func:`layout_init`.
    """
    a, e, mu = greedy_init(samples, lobes, min_gain=HYBRID_GAIN)
    m = e.shape[0]
    if m == 0:
        return layout_init(samples, lobes)
    if m == lobes:
        return a, e, mu
    resid = samples.radiance - np.exp(e[None, :] * (samples.dirs @ a.T - 1.0)) @ mu
    rest = SampleSet(samples.dirs, samples.omega, resid, samples.max_sharpness, samples.resolves)
    k = lobes - m
    base = fixed_layout_fit(rest, k, np.geomspace(0.25, 4.0, 5) * max(k / np.pi, 0.25))
    floor = max(1e-3 * float(np.mean(samples.radiance)), 1e-12)
    return (np.concatenate([a, base.axis]), np.concatenate([e, base.sharpness]),
            np.concatenate([mu, np.maximum(base.amplitude, floor)]))


def fit_mixture(latlong, lobes: int | None = None, max_error: float | None = None,
                *, coarse_width: int = 64, block_width: int = 128, evaluations=(150, 60),
                to_world=None, sample_sets: dict | None = None, cancel=None) -> FitResult:
    """Fit K SG lobes to a lat-long map ``(H, 2H, 3)`` (see the module doc for the method).

    Parameters
    ----------
    latlong : ndarray of shape (H, 2H, 3)
        Linear radiance, finite and non-negative.
    lobes : int, optional
        K, 1..256.
    max_error : float, optional
        Instead of ``lobes``: the smallest K (searched by doubling up to :data:`SEARCH_MAX_LOBES`,
        then bisection) whose relative L2 radiance error on the full map is at most this; when
        none is, the best K tried, with a ``search`` stage saying so (:func:`search_miss`).
    to_world : ndarray of shape (3, 3), optional
        The map is in a frame with ``w_world = to_world @ w_map`` (a DomeLight turned other than
        about +Y, :meth:`sgbake.lighting.environment.FramedMap.source`): it is fitted in its own
        frame and the axes are turned into the world's, exactly (docs/decisions/004-dome-rotation.md).
    sample_sets : dict, optional
        Keeps the sample sets built from ``latlong`` (and what the optimiser derives from them)
        for the next call with the same map and widths, as a lobe-count search makes: the fits
        are the same, without building the sets again. Pass a new dict for another map; fits on
        several threads share one only after :func:`prepare_sample_sets` filled it.
    cancel : threading.Event, optional
        Stops a fit of ``lobes`` whose result is no longer wanted: once it is set, the fit raises
        :class:`Cancelled` at its next loss evaluation.

    Returns
    -------
    FitResult
        float64 parameters; same input, same output (bit for bit on the same machine).
    """
    if (lobes is None) == (max_error is None):
        raise UsageError("give exactly one of lobes and max_error")
    if to_world is not None:
        fit = fit_mixture(latlong, lobes, max_error, coarse_width=coarse_width,
                          block_width=block_width, evaluations=evaluations, sample_sets=sample_sets)
        return dataclasses.replace(fit, axis=np.asarray(fit.axis, np.float64) @ np.asarray(to_world, np.float64).T)
    latlong = np.asarray(latlong)
    if latlong.ndim != 3 or latlong.shape[2] != 3 or latlong.shape[1] != 2 * latlong.shape[0]:
        raise UsageError(f"expected a lat-long map of shape (H, 2H, 3), got {latlong.shape}")
    if max_error is not None:
        return _fit_to_error(latlong, check_range("max_error", max_error, 1e-6, 10.0),
                             coarse_width=coarse_width, block_width=block_width,
                             evaluations=evaluations, sample_sets={} if sample_sets is None else sample_sets)
    lobes = int(check_range("lobes", lobes, 1, MAX_LOBES, integer=True))
    with _kernels.threads(1):
        return _fit_k(latlong, lobes, coarse_width, block_width, evaluations, sample_sets, cancel)


def _sample_set(latlong, cache: dict, kind: str, width: int) -> SampleSet:
    """The coarse or fine adaptive set of ``latlong`` at ``width`` blocks, built once per ``cache``."""
    if (kind, width) not in cache:
        cache[kind, width] = (adaptive_samples(latlong, width, budget=2048) if kind == "coarse"
                              else adaptive_samples(latlong, width, dilate=True))
    return cache[kind, width]


def prepare_sample_sets(latlong, sample_sets: dict, *, coarse_width: int = 64, block_width: int = 128) -> dict:
    """Fill ``sample_sets`` with both sets of :func:`fit_mixture` (defaults as there) and their blur
    terms, so fits running at once on several threads only read it."""
    latlong = np.asarray(latlong)
    for kind, width in (("coarse", coarse_width), ("fine", block_width)):
        samples = _sample_set(latlong, sample_sets, kind, width)
        if samples.energy > 0:
            _derived_blur(samples)
    return sample_sets


def _fit_k(latlong, lobes, coarse_width, block_width, evaluations, sample_sets=None, cancel=None) -> FitResult:
    """K lobes: two starts on the coarse set, L-BFGS coarse then fine, the amplitude re-solve
    (steps 1-3 of the module doc)."""
    cache = {} if sample_sets is None else sample_sets

    def sample_set(kind, width):
        return _sample_set(latlong, cache, kind, width)

    stages = []
    t0 = time.perf_counter()
    coarse = sample_set("coarse", coarse_width)
    # two deterministic starts, each optimised briefly on the coarse set; the one with the lower
    # total loss goes on for the rest of the coarse evaluations
    trial = min(START_EVALUATIONS, evaluations[0])
    best = None
    n_trial = 0
    for start in (hybrid_init, layout_init):
        cand = optimise(coarse, *start(coarse, lobes), trial, cancel)
        n_trial += cand.evaluations
        if best is None or cand.total_loss < best.total_loss:
            best = cand
    axis, eta, mu, loss, n = best.axis, best.sharpness, best.amplitude, best.radiance_loss, best.evaluations
    if evaluations[0] > trial:
        res = optimise(coarse, axis, eta, mu, evaluations[0] - trial, cancel)
        axis, eta, mu, loss, n = res.axis, res.sharpness, res.amplitude, res.radiance_loss, res.evaluations
    n += n_trial
    stages.append({"name": "coarse", "samples": int(coarse.dirs.shape[0]), "evaluations": n,
                   "loss": loss, "seconds": time.perf_counter() - t0})
    fine = None
    if len(evaluations) > 1 and evaluations[1] > 0:
        t1 = time.perf_counter()
        fine = sample_set("fine", block_width)
        res = optimise(fine, axis, eta, mu, evaluations[1], cancel)
        axis, eta, mu, loss = res.axis, res.sharpness, res.amplitude, res.radiance_loss
        stages.append({"name": "adaptive", "samples": int(fine.dirs.shape[0]), "evaluations": res.evaluations,
                       "loss": loss, "seconds": time.perf_counter() - t1})
    t2 = time.perf_counter()
    fine = fine if fine is not None else sample_set("fine", block_width)
    axis, eta, mu, lr, le, w = _pick_amplitudes(fine, axis, eta, mu)
    stages.append({"name": "amplitudes", "samples": int(fine.dirs.shape[0]),
                   "evaluations": len(RESOLVE_WEIGHTS), "loss": lr, "irradiance_loss": le,
                   "weight": w, "seconds": time.perf_counter() - t2})
    axis, eta, mu = drop_dead_lobes(axis, eta, mu)
    order = np.lexsort((axis[:, 2], axis[:, 1], axis[:, 0], -eta))  # a stable, readable order
    return FitResult(axis[order], eta[order], mu[order], lr, stages)


#: A lobe whose largest amplitude channel is below this fraction of the mixture's largest adds
#: less than 1e-6 of the brightest lobe's radiance anywhere: it is dropped, never written (an
#: unreachable error target once left lobes of amplitude ~1e-8 in a 256-lobe mixture).
DEAD_LOBE = 1e-6


def drop_dead_lobes(axis, sharpness, amplitude):
    """The lobes whose peak amplitude is at least :data:`DEAD_LOBE` of the largest (at least one)."""
    peak = np.max(np.asarray(amplitude, np.float64), axis=1)
    keep = peak >= DEAD_LOBE * max(float(peak.max(initial=0.0)), 1e-300)
    if not keep.any():
        keep[int(np.argmax(peak))] = True
    return axis[keep], sharpness[keep], amplitude[keep]


#: The largest K the lobe-count search of ``max_error`` tries (doubling from 1): past it the
#: search stops at the best K fitted and reports the miss. A count, not a clock, so the same map
#: gives the same lobes on any machine; K = 1..64 by doubling is 7 fits, about 5 s on a
#: 1024 x 512 map on two cores, where an unreachable target ran K up to 256 for 33 s
#: (docs/decisions/141). ``--lobes`` still takes up to :data:`MAX_LOBES`.
SEARCH_MAX_LOBES = 64


def _fit_to_error(latlong, target, max_lobes: int = SEARCH_MAX_LOBES, **kw) -> FitResult:
    cache = {}

    def fit_k(k):
        if k not in cache:
            res = fit_mixture(latlong, lobes=k, **kw)
            cache[k] = (res, radiance_error(latlong, res))
        return cache[k]

    k = 1
    while True:
        res, err = fit_k(k)
        if err <= target or k >= max_lobes:
            break
        k = min(2 * k, max_lobes)
    if err > target:
        # the best fit tried; the search's record says the target was missed
        best_k = min(cache, key=lambda j: (cache[j][1], j))
        return _with_search(cache[best_k][0], target, cache[best_k][1], cache)
    lo, hi = k // 2, k  # fit_k(lo) misses (or lo == 0), fit_k(hi) meets
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if fit_k(mid)[1] <= target:
            hi = mid
        else:
            lo = mid
    return _with_search(fit_k(hi)[0], target, fit_k(hi)[1], cache)


def _with_search(fit, target, reached, cache):
    """``fit`` with a ``search`` stage: the target, the error reached, whether it was missed and
    the K tried."""
    stage = {"name": "search", "target": float(target), "reached": float(reached),
             "missed": bool(reached > target), "tried": sorted(int(k) for k in cache)}
    return dataclasses.replace(fit, stages=list(fit.stages) + [stage])


def search_miss(fit):
    """The ``search`` stage of a fit to ``max_error`` when its target was missed, else None."""
    for stage in getattr(fit, "stages", ()):
        if stage.get("name") == "search" and stage.get("missed"):
            return stage
    return None
