"""Candidate estimators of an SG lobe's visibility against spheres, measured against the oracle
(sgbake.occluders.reference) for docs/decisions/010-occluder-visibility.md. Run as a script:

    .venv/bin/python -m sgbake.occluders._candidates

This file exists only in the commit that measured the candidates; the winner lives in
sgbake/occluders/visibility.py.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from scipy.special import i0e

from sgbake.occluders import reference as R
from sgbake.sg import halfspace_fraction
from sgbake.sphere import orthonormal_basis
from sgbake.visibility.runtime import lobe_visible_fraction

TWO_PI = 2.0 * np.pi


def geometry(points, axes, spheres):
    """Per (lobe, sphere): inside, alpha, 1 - cos alpha, beta, 1 - cos beta, phi (lobe frame)."""
    x = np.asarray(points, np.float64)[:, None, :]
    s = np.asarray(spheres, np.float64)
    v = s[None, :, :3] - x
    dist = np.linalg.norm(v, axis=-1)
    r = s[None, :, 3]
    inside = dist < r
    sa = np.clip(r / np.maximum(dist, 1e-300), 0.0, 1.0)
    va = sa * sa / (1.0 + np.sqrt(np.maximum(1.0 - sa * sa, 0.0)))
    alpha = np.arcsin(sa)
    u = v / np.maximum(dist, 1e-300)[..., None]
    z = np.asarray(axes, np.float64)[:, None, :]
    chord2 = np.sum((u - z) ** 2, axis=-1)
    vb = 0.5 * chord2
    sb = np.linalg.norm(np.cross(u, z), axis=-1)
    beta = np.arctan2(sb, 1.0 - vb)
    tx, ty = orthonormal_basis(np.asarray(axes, np.float64))
    phi = np.arctan2(np.sum(u * ty[:, None], -1), np.sum(u * tx[:, None], -1))
    return dict(inside=inside, alpha=alpha, va=va, sa=sa, beta=beta, vb=vb, sb=sb, phi=phi, u=u)


def arc_half(t, g):
    """Half-angle of the arc where the circle 1 - cos(theta) = t meets each cap: (..., M)."""
    sin_t = np.sqrt(np.maximum(t * (2.0 - t), 0.0))
    a = g["va"] - g["vb"] - t + g["vb"] * t  # cos b cos t - cos a, without cancellation
    b = g["sb"] * sin_t
    ratio = np.clip(-a / np.where(b > 0, b, 1.0), -1.0, 1.0)
    return np.where(a >= b, np.pi, np.where(a <= -b, 0.0, np.arccos(ratio)))


# ---------------------------------------------------------------------------------- per cap
def cap_exact(points, axes, eta, spheres):
    """Exact blocked fraction of each cap alone (the oracle, one sphere at a time): (N, M)."""
    out = np.zeros((len(points), len(spheres)))
    for i in range(len(points)):
        for k in range(len(spheres)):
            out[i, k] = R.reference_blocked_fraction(points[i], axes[i], eta[i], spheres[k:k + 1])
    return out


def cap_lobe_frame(g, eta, nodes=8):
    """Blocked fraction of each cap alone: the circles fully inside in closed form, the band of
    partly covered circles by Gauss-Legendre in s, u = exp(-eta t) = u2 + (u1 - u2)(1 - cos s)/2."""
    e = eta[:, None]
    alpha, beta = g["alpha"], g["beta"]
    norm = -np.expm1(-2.0 * e)
    inner = np.maximum(alpha - beta, 0.0)
    t_in = 2.0 * np.sin(0.5 * inner) ** 2
    full_in = -np.expm1(-e * t_in) / norm
    th1, th2 = np.abs(beta - alpha), np.minimum(beta + alpha, TWO_PI - beta - alpha)
    t1, t2 = 2.0 * np.sin(0.5 * th1) ** 2, 2.0 * np.sin(0.5 * th2) ** 2
    outer = beta + alpha > np.pi
    full_out = np.where(outer, (np.exp(-e * t2) - np.exp(-2.0 * e)) / norm, 0.0)
    q = -np.expm1(-e * np.maximum(t2 - t1, 0.0))
    xs, ws = np.polynomial.legendre.leggauss(nodes)
    s = 0.5 * np.pi * (xs + 1.0)
    w = 0.5 * np.pi * ws * 0.5 * np.sin(s)
    part = 0.0
    for sj, wj in zip(s, w):
        t = t1 - np.log1p(-q * 0.5 * (1.0 - np.cos(sj))) / e
        t = np.clip(t, t1, t2)
        part = part + wj * arc_half(t, g) / np.pi
    band = np.exp(-e * t1) * q / norm * part
    out = full_in + band + full_out
    return np.where(g["inside"], 1.0, np.clip(out, 0.0, 1.0))


def cap_bessel(g, eta, nodes=16):
    """(c) 1D quadrature about the cap's axis: 2 pi ∫_0^a exp(eta (cos(b - t) - 1)) I0e(eta sin b
    sin t) sin t dt, Gauss-Legendre on [0, a], normalised by 2 pi (1 - e^{-2 eta}) / eta."""
    e = eta[:, None]
    xs, ws = np.polynomial.legendre.leggauss(nodes)
    alpha, beta = g["alpha"], g["beta"]
    acc = 0.0
    for xj, wj in zip(xs, ws):
        th = 0.5 * alpha * (xj + 1.0)
        acc = acc + 0.5 * alpha * wj * np.exp(e * (np.cos(beta - th) - 1.0)) * i0e(e * np.sin(beta) * np.sin(th)) * np.sin(th)
    out = acc * e / -np.expm1(-2.0 * e)
    return np.where(g["inside"], 1.0, np.clip(out, 0.0, 1.0))


def _equal_area_half_width(alpha):
    """w with 4 w sin w = 2 pi (1 - cos alpha) (a w x w rectangle in longitude-latitude has area
    2 w * 2 sin w): Newton from the small-angle w = alpha sqrt(pi) / 2."""
    target = 2.0 * np.pi * (1.0 - np.cos(alpha))
    w = np.minimum(alpha * np.sqrt(np.pi) / 2.0, 0.5 * np.pi)
    for _ in range(30):
        f = 4.0 * w * np.sin(w) - target
        df = 4.0 * (np.sin(w) + w * np.cos(w))
        w = np.clip(w - f / np.where(np.abs(df) > 1e-300, df, 1.0), 0.0, 0.5 * np.pi)
    return w


def cap_isg_rectangle(g, eta, grid=64):
    """(a) The paper's ISG rectangle with an exact S: the cap's equal-area rectangle about its
    centre in a longitude (theta)-latitude (phi) frame whose equator runs through the lobe axis
    and the cap centre, w = (cos phi sin theta, sin phi, cos phi cos theta), dw = cos phi; the
    rectangle's SG integral by 2D Gauss-Legendre on the part where the lobe has mass (the best an
    ISG table can do: S itself exact)."""
    e = eta[:, None]
    w = _equal_area_half_width(g["alpha"])
    th0, th1 = g["beta"] - w, g["beta"] + w
    ph0, ph1 = -w, w
    win = np.minimum(12.0 / np.sqrt(e), np.pi)
    th0c, th1c = np.maximum(th0, -win), np.minimum(th1, win)
    ph0c, ph1c = np.maximum(ph0, -np.minimum(win, 0.5 * np.pi)), np.minimum(ph1, np.minimum(win, 0.5 * np.pi))
    xs, ws = np.polynomial.legendre.leggauss(grid)
    acc = 0.0
    for xi, wi in zip(xs, ws):
        th = 0.5 * (th1c - th0c) * xi + 0.5 * (th1c + th0c)
        inner = 0.0
        for xj, wj in zip(xs, ws):
            ph = 0.5 * (ph1c - ph0c) * xj + 0.5 * (ph1c + ph0c)
            inner = inner + wj * np.exp(e * (np.cos(ph) * np.cos(th) - 1.0)) * np.cos(ph)
        acc = acc + wi * inner
    acc = acc * 0.25 * np.maximum(th1c - th0c, 0) * np.maximum(ph1c - ph0c, 0)
    out = acc * e / (TWO_PI * -np.expm1(-2.0 * e))
    return np.where(g["inside"], 1.0, np.clip(out, 0.0, 1.0))


# ---------------------------------------------------------------------------------- unions
def product(blocked):
    return np.prod(1.0 - blocked, axis=1)


def signed_distance(dirs, g):
    """Union's spherical signed distance at ``dirs`` (N, K, 3): min_k angle(w, u_k) - alpha_k."""
    u = g["u"]  # (N, M, 3)
    cosang = np.clip(np.einsum("nkc,nmc->nkm", dirs, u), -1.0, 1.0)
    return np.min(np.arccos(cosang) - g["alpha"][:, None, :], axis=-1)


def ssdf_axis(axes, eta, g):
    """(b) T(eta, theta_d(axis)) with the half-space model."""
    d = np.min(g["beta"] - g["alpha"], axis=1)
    return np.where(np.any(g["inside"], 1), 0.0, halfspace_fraction(eta, d))


def ssdf_taps(points, axes, eta, spheres, g, taps=32):
    """(b') the runtime's multi-tap estimator (sgbake.visibility.runtime.lobe_visible_fraction)."""
    s = np.asarray(spheres, np.float64)

    def distance(dirs):
        x = points if dirs.ndim == 2 else points[:, None, :]
        v = s[(None,) * (dirs.ndim - 1)][..., :3] - x[..., None, :]
        dist = np.linalg.norm(v, axis=-1)
        cosang = np.clip(np.sum(v * dirs[..., None, :], -1) / dist, -1, 1)
        alpha = np.arcsin(np.clip(s[..., 3] / dist, 0, 1))
        return np.min(np.arccos(cosang) - alpha, axis=-1)

    out = lobe_visible_fraction(distance, axes, eta, taps=taps, tap_sharpness=1e30)
    return np.where(np.any(g["inside"], 1), 0.0, out)


def ring_t(eta, rings):
    """Ring centres, equal shares of the lobe's energy: t_i (N, R)."""
    xi = (np.arange(rings) + 0.5) / rings
    e = eta[:, None]
    return np.clip(-np.log1p(xi[None, :] * np.expm1(-2.0 * e)) / e, 0.0, 2.0)


def cells_aa(axes, eta, g, rings=8, sectors=16):
    """(d) rings x sectors of equal energy, each cell's blocked share clamp(0.5 - d / width, 0, 1)
    from the union's signed distance at its centre."""
    t = ring_t(eta, rings)  # (N, R)
    xi_lo = np.arange(rings) / rings
    xi_hi = (np.arange(rings) + 1) / rings
    e = eta[:, None]
    t_lo = np.clip(-np.log1p(xi_lo[None] * np.expm1(-2 * e)) / e, 0, 2)
    t_hi = np.clip(-np.log1p(xi_hi[None] * np.expm1(-2 * e)) / e, 0, 2)
    width = np.sqrt(TWO_PI * (t_hi - t_lo) / sectors)  # (N, R)
    phi = TWO_PI * (np.arange(sectors) + 0.5) / sectors
    tx, ty = orthonormal_basis(axes)
    sin_t = np.sqrt(np.maximum(t * (2 - t), 0))
    dirs = (sin_t[..., None, None] * (np.cos(phi)[None, None, :, None] * tx[:, None, None] + np.sin(phi)[None, None, :, None] * ty[:, None, None])
            + (1 - t)[..., None, None] * axes[:, None, None])
    n = len(axes)
    d = signed_distance(dirs.reshape(n, -1, 3), g).reshape(n, rings, sectors)
    cover = np.clip(0.5 - d / width[..., None], 0.0, 1.0)
    vis = 1.0 - cover.mean(axis=(1, 2))
    return np.where(np.any(g["inside"], 1), 0.0, vis)


def ring_masks(eta, g, rings=16, sectors=32):
    """Per lobe, ring and sphere: the bit mask of the sectors whose centres the cap's arc covers."""
    t = ring_t(eta, rings)[:, :, None]  # (N, R, 1)
    gg = {k: v[:, None, :] for k, v in g.items() if k != "u"}
    h = arc_half(t, gg)  # (N, R, M)
    width = TWO_PI / sectors
    phi = np.mod(gg["phi"], TWO_PI)
    first = np.ceil((phi - h) / width - 0.5)
    last = np.floor((phi + h) / width - 0.5)
    count = np.clip(last - first + 1, 0, sectors).astype(np.int64)
    start = np.mod(first, sectors).astype(np.uint64)
    full = np.uint64((1 << sectors) - 1) if sectors < 64 else np.uint64(0xFFFFFFFFFFFFFFFF)
    base = np.where(count >= sectors, full,
                    (np.left_shift(np.uint64(1), np.minimum(count, 63).astype(np.uint64)) - np.uint64(1)))
    sh = start
    rot = (np.left_shift(base, sh) | np.where(sh > 0, np.right_shift(base, (np.uint64(sectors) - sh) % np.uint64(64)), np.uint64(0))) & full
    rot = np.where(count == 0, np.uint64(0), rot)
    return rot


def ring_union(eta, g, rings=16, sectors=32):
    """(e0) rings x exact arcs, union by OR of sector bit masks."""
    m = ring_masks(eta, g, rings, sectors)
    union = np.bitwise_or.reduce(m, axis=2)
    cov = np.bitwise_count(union).astype(np.float64).mean(axis=1) / sectors
    return np.where(np.any(g["inside"], 1), 0.0, 1.0 - cov)


def exact_caps_grid_overlap(eta, g, nodes=8, rings=16, sectors=32):
    """(e) per-cap integrals in the lobe frame, the union's overlap (sum of caps minus union)
    from the ring masks; clamped to [max_k B_k, min(1, sum_k B_k)]."""
    b = cap_lobe_frame(g, eta, nodes)
    m = ring_masks(eta, g, rings, sectors)
    per = np.bitwise_count(m).astype(np.float64).mean(axis=1) / sectors  # (N, M)
    union = np.bitwise_count(np.bitwise_or.reduce(m, axis=2)).astype(np.float64).mean(axis=1) / sectors
    overlap = np.maximum(per.sum(1) - union, 0.0)
    blocked = np.clip(b.sum(1) - overlap, b.max(1), np.minimum(b.sum(1), 1.0))
    return np.where(np.any(g["inside"], 1), 0.0, 1.0 - blocked)


def exact_caps_exposed(eta, g, nodes=8, rings=16, sectors=32):
    """(f) the union on the ring masks, corrected by each cap's own discretisation error
    (exact B_k minus its mask's share) weighted by the share of its bits no other cap covers."""
    b = cap_lobe_frame(g, eta, nodes)
    m = ring_masks(eta, g, rings, sectors)
    per_bits = np.bitwise_count(m).astype(np.float64)  # (N, R, M)
    per = per_bits.mean(axis=1) / sectors
    once = np.zeros(m.shape[:2], np.uint64)
    twice = np.zeros(m.shape[:2], np.uint64)
    for k in range(m.shape[2]):
        twice |= once & m[:, :, k]
        once |= m[:, :, k]
    union = np.bitwise_count(once).astype(np.float64).mean(axis=1) / sectors
    exposed_bits = np.bitwise_count(m & ~twice[:, :, None]).astype(np.float64).sum(axis=1)
    total_bits = per_bits.sum(axis=1)
    share = np.where(total_bits > 0, exposed_bits / np.maximum(total_bits, 1), 1.0)
    blocked = union + np.sum(share * (b - per), axis=1)
    blocked = np.clip(blocked, b.max(1), np.minimum(b.sum(1), 1.0))
    return np.where(np.any(g["inside"], 1), 0.0, 1.0 - blocked)


# ---------------------------------------------------------------------------------- scenarios
def single_sphere_cases():
    """One sphere at distance 1: r/D, the axis angle from the centre (in cap radii and absolute)
    and the sharpness swept."""
    rows = []
    for ratio in [1e-6, 1e-3, 0.01, 0.05, 0.1, 0.3, 0.6, 0.9, 0.99, 1.0]:
        a = np.arcsin(ratio)
        for eta in [0.5, 2.0, 10.0, 100.0, 1e3, 1e4]:
            sig = 1.0 / np.sqrt(eta)
            angles = sorted(set(np.clip(np.concatenate([a * np.array([0, 0.5, 0.9, 1.0, 1.1, 1.5]),
                                                        a + sig * np.array([-2, -1, 1, 2, 4]),
                                                        [0.5, 1.5, 3.0]]), 0, np.pi).tolist()))
            for ang in angles:
                rows.append((ratio, eta, ang))
    points, axes, etas, spheres = [], [], [], []
    for ratio, eta, ang in rows:
        points.append([0, 0, 0]); axes.append([np.sin(ang), 0, np.cos(ang)]); etas.append(eta)
        spheres.append([[0, 0, 1.0, ratio]])
    return np.array(points, float), np.array(axes, float), np.array(etas, float), spheres


def limb(n=6):
    """A limb: n overlapping spheres along a slightly bent line (radius 0.35, spacing 0.3)."""
    k = np.arange(n)
    c = np.stack([0.3 * (k - (n - 1) / 2), 0.05 * (k - (n - 1) / 2) ** 2, np.full(n, 1.5)], 1)
    r = np.full(n, 0.35) * (1 - 0.05 * np.abs(k - (n - 1) / 2))
    return np.c_[c, r]


def limb_cases(rng, count=120):
    s = limb()
    pts, axs, etas = [], [], []
    for _ in range(count):
        p = rng.normal(size=3) * [0.4, 0.3, 0.3]
        target = s[rng.integers(len(s)), :3] + rng.normal(size=3) * 0.4
        a = target - p
        pts.append(p); axs.append(a / np.linalg.norm(a)); etas.append(10 ** rng.uniform(-0.3, 4))
    return np.array(pts), np.array(axs), np.array(etas), s


def cluster_cases(rng, m, count):
    pts, axs, etas = [], [], []
    centre = np.array([0, 0, 2.0])
    c = centre + rng.normal(size=(m, 3)) * 0.5
    r = 10 ** rng.uniform(-1.3, -0.3, m)
    s = np.c_[c, r]
    for _ in range(count):
        p = rng.normal(size=3) * 0.2
        target = c[rng.integers(m)] + rng.normal(size=3) * 0.3
        a = target - p
        pts.append(p); axs.append(a / np.linalg.norm(a)); etas.append(10 ** rng.uniform(-0.3, 4))
    return np.array(pts), np.array(axs), np.array(etas), s


def evaluate(points, axes, etas, s, oracle, table, label, with_exact=True):
    g = geometry(points, axes, s)
    est = {}
    if with_exact:
        exact = cap_exact(points, axes, etas, s)
        est["(c*) exact caps, product"] = product(exact)
    est["(a*) ISG rectangle (exact S), product"] = product(cap_isg_rectangle(g, etas))
    est["(c) Bessel I0 caps 16 nodes, product"] = product(cap_bessel(g, etas, 16))
    est["(c') lobe-frame caps 8 nodes, product"] = product(cap_lobe_frame(g, etas, 8))
    est["(b) SSDF at the axis, T(eta, d)"] = ssdf_axis(axes, etas, g)
    est["(b') SSDF 32 taps"] = ssdf_taps(points, axes, etas, s, g, 32)
    est["(d) cells 8x16 AA, union distance"] = cells_aa(axes, etas, g, 8, 16)
    est["(d) cells 16x32 AA, union distance"] = cells_aa(axes, etas, g, 16, 32)
    est["(e0) rings 16 x mask 32"] = ring_union(etas, g, 16, 32)
    for nodes, rings, sectors in [(4, 8, 32), (6, 8, 32), (8, 8, 32), (8, 16, 32), (8, 16, 64)]:
        est[f"(e) caps {nodes} nodes + overlap rings {rings} x mask {sectors}"] = exact_caps_grid_overlap(etas, g, nodes, rings, sectors)
    for nodes, rings, sectors in [(6, 8, 32), (6, 16, 32), (6, 16, 64), (6, 32, 32), (6, 32, 64)]:
        est[f"(f) caps {nodes} nodes + exposed correction, rings {rings} x mask {sectors}"] = exact_caps_exposed(etas, g, nodes, rings, sectors)
    for name, v in est.items():
        err = v - oracle
        table.append((label, name, float(np.max(np.abs(err))), float(np.mean(np.abs(err))),
                      float(np.mean(err)), bool(np.all(np.isfinite(v)))))


def main(argv=()):
    rng = np.random.default_rng(2026)
    table = []
    t0 = time.time()
    p, a, e, sph = single_sphere_cases()
    oracle = np.array([1 - R.reference_blocked_fraction(p[i], a[i], e[i], sph[i]) for i in range(len(p))])
    # single spheres: evaluate per row with its own sphere (stack as M = 1 per call)
    groups = {}
    for i, sp in enumerate(sph):
        groups.setdefault(tuple(np.ravel(sp)), []).append(i)
    single = []
    for key, idx in groups.items():
        idx = np.array(idx)
        sub = []
        evaluate(p[idx], a[idx], e[idx], np.array(key).reshape(1, 4), oracle[idx], sub, "single")
        single.append((idx, sub))
    names = [row[1] for row in single[0][1]]
    for j, name in enumerate(names):
        mx = max(sub[j][2] for _, sub in single)
        tot = sum(sub[j][3] * len(idx) for idx, sub in single) / len(p)
        bias = sum(sub[j][4] * len(idx) for idx, sub in single) / len(p)
        fin = all(sub[j][5] for _, sub in single)
        table.append(("single sphere (%d lobes)" % len(p), name, mx, tot, bias, fin))
    print(f"single: {time.time() - t0:.1f} s", file=sys.stderr)
    p, a, e, s = limb_cases(rng)
    oracle = R.reference_visibility(p, a, e, s)
    evaluate(p, a, e, s, oracle, table, "6-sphere limb (%d lobes)" % len(p))
    print(f"limb: {time.time() - t0:.1f} s", file=sys.stderr)
    for m, count in [(2, 60), (4, 60), (8, 40), (16, 30), (32, 16), (64, 8)]:
        p, a, e, s = cluster_cases(rng, m, count)
        oracle = R.reference_visibility(p, a, e, s)
        evaluate(p, a, e, s, oracle, table, f"cluster of {m} ({count} lobes)", with_exact=m <= 16)
        print(f"cluster {m}: {time.time() - t0:.1f} s", file=sys.stderr)
    print("| scenario | method | max abs error | mean abs error | mean signed error | finite |")
    print("| --- | --- | --- | --- | --- | --- |")
    for row in table:
        if row[0] == "single":
            continue
        print(f"| {row[0]} | {row[1]} | {row[2]:.4f} | {row[3]:.4f} | {row[4]:+.4f} | {row[5]} |")


if __name__ == "__main__":
    main(sys.argv[1:])
