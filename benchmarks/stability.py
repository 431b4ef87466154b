"""Numerical stability of ``sgbake.sg`` in float64: stress sweeps against independent references.

Every function of ``sgbake.sg`` is evaluated over sharpness 1e-6..1e6 and over the angle classes
where SG formulas break (identical axes, 1e-8 rad apart, generic, 1e-8 rad from antipodal,
antipodal), and compared with a reference that shares no formula with it:

==========================  ==============================================================  =========================
function                    reference                                                       error
==========================  ==============================================================  =========================
evaluate                    the definition in 80-bit long double from the same float64      relative
                            inputs
product                     ``G1(w) G2(w)`` in long double, at the product axis and both    relative
                            input axes
integral                    ``sgbake.testing.reference_integral`` (graded Gauss quadrature) relative
inner_product               ``sgbake.testing.reference_inner_product`` (2D quadrature)      relative
convolution_sg (eq. (12))   the quadrature inner product at the same angle                  abs. / exact at 0 angle
irradiance_*                ``sgbake.testing.reference_irradiance``                         abs. / SG energy ∫G
halfspace_fraction          ``sgbake.testing.reference_halfspace_fraction``                 absolute
expm1_over_x                long double ``expm1(x) / x``                                    relative
normalized_amplitude        ``1 / reference_integral``                                      relative
==========================  ==============================================================  =========================

Relative errors are taken where the reference is a normal float64 (> 1e-290); where it underflows
the case counts as exact if the tested value is below 1e-290 too and as an error of 1 otherwise.
Every output is also checked for NaN/Inf: the expected count is zero.

The exact functions are tested for round-off; the approximations (eq. (12), the irradiance fits,
the half-space fraction) for their approximation error, which is the figure their docstrings
quote. ``python -m benchmarks.stability --doc`` rewrites ``docs/numerics.md`` from a full run.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from sgbake import sg, testing

TINY = 1e-290

#: Sharpness bands of the report (lower edge inclusive).
BANDS = [(1e-6, 1e-2), (1e-2, 1.0), (1.0, 10.0), (10.0, 100.0), (100.0, 1e4), (1e4, 1e6 * 1.0001)]

#: Angle classes between two axes (or between lobe axis and normal), radians.
ANGLES = {
    "identical": [0.0],
    "1e-8 apart": [1e-8],
    "generic": [1e-3, 0.3, 1.0, 2.0, 3.0],  # full mode adds 24 more between 0.05 and 3.1
    "1e-8 from antipodal": [np.pi - 1e-8],
    "antipodal": [np.pi],
}

#: Signed distances d of the half-space fraction (radians), by class.
DISTANCES = {
    "d = 0": [0.0],
    "d = ±1e-8": [1e-8, -1e-8],
    "generic": [0.01, -0.05, 0.3, -0.3, 1.0, -1.2],  # full mode adds 30 more in [-1.5, 1.5]
    "d = ±pi/2": [0.5 * np.pi, -0.5 * np.pi],
}

SHARPNESS_PER_DECADE = {"smoke": 0.5, "quick": 1, "full": 8}
#: Sharpness ratios eta2 / eta1 of the two-lobe functions.
RATIOS = {"smoke": [1.0], "quick": [1.0, 100.0], "full": [1.0, 1e-2, 10.0, 1e3]}


def _band(eta: float) -> str:
    for lo, hi in BANDS:
        if lo <= eta < hi:
            return _band_label(lo, hi)
    return _band_label(*BANDS[-1])


def _band_label(lo, hi) -> str:
    def f(x):
        x = float(f"{x:.3g}")
        return f"{x:g}" if 1e-2 <= x <= 1e4 else f"1e{int(round(np.log10(x)))}"
    return f"{f(lo)}..{f(hi)}"


def _axis_at(theta: float) -> np.ndarray:
    """Unit vector at angle ``theta`` from +Z (exactly -Z at pi)."""
    if theta == np.pi:
        return np.array([0.0, 0.0, -1.0])
    return np.array([np.sin(theta), 0.0, np.cos(theta)])


Z = np.array([0.0, 0.0, 1.0])


def _rel(got, ref) -> float:
    got, ref = float(got), float(ref)
    if not np.isfinite(got):
        return np.inf
    if abs(ref) <= TINY:
        return 0.0 if abs(got) <= TINY else 1.0
    return abs(got - ref) / abs(ref)


def _ld_sg(w, axis, eta) -> np.longdouble:
    """The SG definition in long double from float64 inputs: ``exp(-eta/2 |w - xi|^2)``; the
    chord of the float64 vectors is exact to ~1e-19 in long double."""
    d = np.asarray(w, np.longdouble) - np.asarray(axis, np.longdouble)
    return np.exp(-np.longdouble(eta) / 2 * np.sum(d * d))


# --------------------------------------------------------------------------------------------
# one sweep per function: yields (sharpness, angle class, angle, error, finite)
# --------------------------------------------------------------------------------------------

def sweep_evaluate(etas, angles=ANGLES):
    for eta in etas:
        for cls, thetas in angles.items():
            for theta in thetas:
                w = _axis_at(theta)
                got = sg.evaluate(w, Z, eta, 1.0)
                ref = float(_ld_sg(w, Z, eta))
                yield eta, cls, theta, _rel(got, ref), bool(np.isfinite(got))


def _pairs(etas, ratios):
    for eta in etas:
        for ratio in ratios:
            eta2 = eta * ratio
            if 1e-6 <= eta2 <= 1e6 * 1.0001:
                yield eta, eta2


def sweep_product(etas, ratios, angles=ANGLES):
    for eta1, eta2 in _pairs(etas, ratios):
        for cls, thetas in angles.items():
            for theta in thetas:
                a2 = _axis_at(theta)
                axis, sharp, amp = sg.product(Z, eta1, 1.0, a2, eta2, 1.0)
                finite = bool(np.all(np.isfinite(axis)) and np.isfinite(sharp) and np.isfinite(amp))
                err = 0.0
                for w in (axis, Z, a2):
                    wn = np.asarray(w) / np.linalg.norm(w)
                    got = sg.evaluate(wn, axis, sharp, amp)
                    ref = float(_ld_sg(wn, Z, eta1) * _ld_sg(wn, a2, eta2))
                    finite &= bool(np.isfinite(got))
                    err = max(err, _rel(got, ref))
                yield eta1, cls, theta, err, finite


def sweep_integral(etas, angles=None):
    for eta in etas:
        got = sg.integral(eta, 1.0)
        yield eta, "-", 0.0, _rel(got, testing.reference_integral(eta)), bool(np.isfinite(got))


def sweep_expm1_over_x(etas, angles=None):
    for eta in etas:
        for x in (-2.0 * eta, -eta, eta):
            got = sg.expm1_over_x(x)
            xl = np.longdouble(x)
            ref = float(np.expm1(xl) / xl) if np.isfinite(np.expm1(xl)) else np.inf
            if not np.isfinite(ref):  # the true value overflows float64 too: only finiteness counts
                yield eta, "-", x, 0.0, True
                continue
            yield eta, "-", x, _rel(got, ref), bool(np.isfinite(got))


def sweep_normalized_amplitude(etas, angles=None):
    for eta in etas:
        got = sg.normalized_amplitude(eta)
        ref = 1.0 / testing.reference_integral(eta)
        yield eta, "-", 0.0, _rel(got, ref), bool(np.isfinite(got))


def sweep_inner_product(etas, ratios, angles=ANGLES):
    for eta1, eta2 in _pairs(etas, ratios):
        for cls, thetas in angles.items():
            for theta in thetas:
                a2 = _axis_at(theta)
                got = sg.inner_product(Z, eta1, 1.0, a2, eta2, 1.0)
                ref = testing.reference_inner_product(Z, eta1, a2, eta2)
                yield eta1, cls, theta, _rel(got, ref), bool(np.isfinite(got))


def sweep_convolution_sg(etas, ratios, angles=ANGLES):
    for eta1, eta2 in _pairs(etas, ratios):
        exact0 = testing.reference_inner_product(Z, eta1, Z, eta2)
        sharp, amp = sg.convolution_sg(eta1, 1.0, eta2, 1.0)
        for cls, thetas in angles.items():
            for theta in thetas:
                a2 = _axis_at(theta)
                got = sg.evaluate(Z, a2, sharp, amp)
                ref = testing.reference_inner_product(Z, eta1, a2, eta2)
                finite = bool(np.isfinite(got) and np.isfinite(sharp) and np.isfinite(amp))
                yield eta1, cls, theta, abs(float(got) - ref) / exact0, finite


def _sweep_irradiance(fn):
    def sweep(etas, angles=ANGLES):
        for eta in etas:
            energy = testing.reference_integral(eta)
            for cls, betas in {**angles, "horizon": [0.5 * np.pi]}.items():
                for beta in betas:
                    axis = _axis_at(beta)
                    got = fn(axis, eta, 1.0, Z)
                    ref = testing.reference_irradiance(eta, float(np.dot(axis, Z)))
                    yield eta, cls, beta, abs(float(got) - ref) / energy, bool(np.isfinite(got))
    return sweep


def sweep_halfspace_fraction(etas, angles=None, distances=DISTANCES):
    for eta in etas:
        for cls, ds in distances.items():
            for d in ds:
                got = sg.halfspace_fraction(eta, d)
                ref = testing.reference_halfspace_fraction(eta, d)
                yield eta, cls, d, abs(float(got) - ref), bool(np.isfinite(got))


#: name -> (sweep, takes ratios, error name, kind)
FUNCTIONS = {
    "evaluate": (sweep_evaluate, False, "relative", "exact"),
    "product": (sweep_product, True, "relative (pointwise)", "exact"),
    "integral": (sweep_integral, False, "relative", "exact"),
    "inner_product": (sweep_inner_product, True, "relative", "exact"),
    "expm1_over_x": (sweep_expm1_over_x, False, "relative", "exact"),
    "normalized_amplitude": (sweep_normalized_amplitude, False, "relative", "exact"),
    "convolution_sg": (sweep_convolution_sg, True, "abs. / exact at coincident axes", "approximation"),
    "irradiance_inner_product": (_sweep_irradiance(sg.irradiance_inner_product), False,
                                 "abs. / SG energy", "approximation"),
    "irradiance_hill": (_sweep_irradiance(sg.irradiance_hill), False, "abs. / SG energy",
                        "approximation"),
    "irradiance_tokuyoshi": (_sweep_irradiance(sg.irradiance_tokuyoshi), False, "abs. / SG energy",
                             "approximation"),
    "halfspace_fraction": (sweep_halfspace_fraction, False, "absolute", "approximation"),
}


def angle_classes(mode: str) -> dict:
    """ANGLES, with 24 more generic angles in full mode (the approximations' maxima are sharp)."""
    if mode != "full":
        return ANGLES
    return {**ANGLES, "generic": sorted(ANGLES["generic"] + np.linspace(0.05, 3.1, 24).tolist())}


def distance_classes(mode: str) -> dict:
    if mode != "full":
        return DISTANCES
    return {**DISTANCES, "generic": sorted(DISTANCES["generic"] + np.linspace(-1.5, 1.5, 30).tolist())}


def sharpness_grid(mode: str) -> np.ndarray:
    per = SHARPNESS_PER_DECADE.get(mode, 1)
    n = int(round(12 * per)) + 1
    return np.logspace(-6.0, 6.0, n)


def sweep_all(mode: str = "quick", functions=None):
    """Run every sweep; return ``{function: {"cells": {(band, class): stats}, "nonfinite": n,
    "cases": n, "worst": (err, eta, angle), "error_name", "kind", "seconds"}}``."""
    from benchmarks.harness import Budget

    etas = sharpness_grid(mode)
    ratios = RATIOS.get(mode, RATIOS["quick"])
    out, clock = {}, Budget()
    for name in functions or FUNCTIONS:
        if clock.spent(0.6):
            out[name] = None  # not run: the stage's budget was nearly spent
            continue
        sweep, takes_ratios, error_name, kind = FUNCTIONS[name]
        t0 = time.perf_counter()
        cells, nonfinite, cases, worst = {}, 0, 0, (-1.0, None, None)
        with np.errstate(all="ignore"):  # the sweeps count non-finite values; no warnings
            angles = angle_classes(mode)
            if name == "halfspace_fraction":
                gen = sweep(etas, distances=distance_classes(mode))
            elif takes_ratios:
                gen = sweep(etas, ratios, angles=angles)
            else:
                gen = sweep(etas, angles=angles)
            for eta, cls, angle, err, finite in gen:
                cases += 1
                nonfinite += 0 if finite else 1
                key = (_band(eta), cls)
                cell = cells.setdefault(key, {"max": 0.0, "eta": None, "angle": None, "n": 0})
                cell["n"] += 1
                if not np.isfinite(err) or err >= cell["max"]:
                    cell.update(max=float(err), eta=float(eta), angle=float(angle))
                if not np.isfinite(err) or err > worst[0]:
                    worst = (float(err), float(eta), float(angle))
        out[name] = {"cells": cells, "nonfinite": nonfinite, "cases": cases, "worst": worst,
                     "error_name": error_name, "kind": kind, "seconds": time.perf_counter() - t0}
    return out


# --------------------------------------------------------------------------------------------
# eq. (12): the convolution table of docs/numerics.md
# --------------------------------------------------------------------------------------------

def convolution_error(eta1: float, eta2: float, n_angles: int = 20001, verify: bool = True):
    """Largest ``|approx(theta) - exact(theta)|`` over the angle, divided by ``exact(0)``.

    The exact inner product over a dense grid of angles is ``sgbake.sg.inner_product`` (exact up
    to rounding, checked against quadrature in the sweep above); with ``verify`` the maximum is
    recomputed with the quadrature reference at the worst angle, and that value is returned.

    Returns
    -------
    error : float
    theta : float
        The angle of the largest error (radians).
    """
    c = eta1 * eta2 / (eta1 + eta2)
    # dense near 0 on the lobe's own scale, and over the whole range
    theta = np.unique(np.concatenate([np.linspace(0.0, min(np.pi, 8.0 / np.sqrt(max(c, 1e-12))),
                                                  n_angles // 2),
                                      np.linspace(0.0, np.pi, n_angles // 2)]))
    axes = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
    exact = sg.inner_product(Z, np.full(theta.shape, eta1), 1.0, axes, np.full(theta.shape, eta2), 1.0)
    sharp, amp = sg.convolution_sg(eta1, 1.0, eta2, 1.0)
    approx = amp * np.exp(sharp * (np.cos(theta) - 1.0))
    exact0 = testing.reference_inner_product(Z, eta1, Z, eta2)
    diff = np.abs(approx - exact)
    i = int(np.argmax(diff))
    if verify:
        ref = testing.reference_inner_product(Z, eta1, axes[i], eta2)
        return abs(approx[i] - ref) / exact0, float(theta[i])
    return float(diff[i] / exact0), float(theta[i])


#: (eta1, eta2) pairs of the published table (sgbake.sg.convolution_sg's docstring).
CONVOLUTION_PAIRS = [(1, 1), (2, 2), (5, 5), (10, 10), (100, 100), (1000, 1000), (1e4, 1e4),
                     (1, 10), (10, 100), (2, 1000), (100, 1e4)]
#: Quoted in sgbake.sg.convolution_sg's docstring, for the check column.
CONVOLUTION_QUOTED = {(1, 1): 0.18, (2, 2): 0.074, (10, 10): 0.012, (100, 100): 0.0012,
                      (1000, 1000): 0.00012}


def convolution_table(mode: str = "quick"):
    """Rows for the eq. (12) table and the measured constant c of the bound ``c / (eta1 + eta2)``."""
    rows = []
    for e1, e2 in CONVOLUTION_PAIRS:
        err, theta = convolution_error(float(e1), float(e2))
        rows.append({"eta1": e1, "eta2": e2, "error": err, "theta": theta,
                     "bound": 0.26 / (e1 + e2), "quoted": CONVOLUTION_QUOTED.get((e1, e2))})
    # The bound over pairs with eta1 + eta2 >= 10 (the docstring's claim): sums log-spaced from 10
    # to 1e5, the smaller sharpness a fraction 0.001..0.5 of the sum (equal lobes included).
    n_sum, n_frac = (5, 12) if mode in ("smoke", "quick") else (13, 40)
    worst = {10: (0.0, None, None), 20: (0.0, None, None)}
    for total in np.logspace(1, 5, n_sum):
        for frac in np.linspace(0.001, 0.5, n_frac):
            e1, e2 = total * frac, total * (1.0 - frac)
            err, _ = convolution_error(e1, e2, n_angles=4001, verify=False)
            for floor in worst:
                if total >= floor and err * total > worst[floor][0]:
                    worst[floor] = (err * total, e1, e2)
    return rows, worst


def _convolution_markdown(rows, worst) -> str:
    lines = ["| eta1 | eta2 | max error / exact(0) | at angle (deg) | 0.26/(eta1+eta2) | "
             "within bound | quoted in sg.py |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        within = "yes" if r["error"] <= r["bound"] else ("n/a (eta1+eta2 < 10)" if r["eta1"] + r["eta2"] < 10 else "**no**")
        quoted = f"{100 * r['quoted']:.3g} %" if r["quoted"] else "–"
        lines.append(f"| {r['eta1']:g} | {r['eta2']:g} | {100 * r['error']:.3g} % | "
                     f"{np.degrees(r['theta']):.3g} | {100 * r['bound']:.3g} % | {within} | {quoted} |")
    lines.append("")
    for floor, (c, e1, e2) in worst.items():
        lines.append(f"Largest `error * (eta1 + eta2)` over pairs with eta1 + eta2 >= {floor} (sums up "
                     f"to 1e5, every ratio): **{c:.4f}**, at ({e1:.3g}, {e2:.3g}).  ")
    lines.append("So the error is below `0.26 / (eta1 + eta2)` when eta1 + eta2 >= 10 (the largest "
                 "constant is reached at a sum of 10) and below `0.25 / (eta1 + eta2)` when "
                 "eta1 + eta2 >= 20; for large sharpness it tends to about `0.23 / (eta1 + eta2)`. "
                 "The bound `0.24 / (eta1 + eta2)` for eta1 + eta2 >= 10 that `sgbake.sg.convolution_sg` "
                 "quoted is exceeded between sums 10 and about 20 (by up to 5 %).")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# the stage
# --------------------------------------------------------------------------------------------

def _fmt_err(x: float) -> str:
    if not np.isfinite(x):
        return "**inf**"
    if x == 0:
        return "0"
    return f"{x:.1e}"


def _function_table(name: str, data: dict) -> str:
    classes = []
    for (_, cls) in data["cells"]:
        if cls not in classes:
            classes.append(cls)
    bands = [_band_label(lo, hi) for lo, hi in BANDS]
    lines = ["| sharpness | " + " | ".join(classes) + " |", "|" + " --- |" * (len(classes) + 1)]
    for band in bands:
        cells = [data["cells"].get((band, c)) for c in classes]
        if not any(cells):
            continue
        lines.append(f"| {band} | " + " | ".join(_fmt_err(c["max"]) if c else "–" for c in cells) + " |")
    return "\n".join(lines)


def _summary_table(data: dict) -> str:
    lines = ["| function | kind | error measure | cases | largest error | at sharpness | at angle (rad) | "
             "NaN/Inf outputs |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, d in data.items():
        err, eta, angle = d["worst"]
        lines.append(f"| {name} | {d['kind']} | {d['error_name']} | {d['cases']} | {_fmt_err(err)} | "
                     f"{eta:.3g} | {angle:.3g} | {d['nonfinite']} |")
    return "\n".join(lines)


#: Error bounds quoted in sgbake.sg's docstrings: (function, smallest sharpness, bound). Checked
#: against the sweep, so that a docstring that understates its error shows up as a failed check.
QUOTED_BOUNDS = [
    ("irradiance_inner_product", 0.5, 0.17),
    ("irradiance_hill", 1.0, 0.037),  # REFERENCES.md quotes 0.020; the docstring the measured 0.037
    ("irradiance_tokuyoshi", 0.0, 0.0013),
    ("halfspace_fraction", 0.0, 0.0050),
]


def _max_from(data: dict, name: str, min_eta: float):
    """Largest error of ``name`` over the sweep's cases with sharpness >= ``min_eta`` (per band
    maxima; the bands' edges include 1)."""
    best, at = 0.0, None
    for (band, _), cell in data[name]["cells"].items():
        if cell["eta"] is not None and cell["eta"] >= min_eta and cell["max"] > best:
            best, at = cell["max"], (cell["eta"], cell["angle"])
    return best, at


def run(mode: str = "quick") -> dict:
    """The stability sweeps and the eq. (12) table as a stage result (``benchmarks.harness``)."""
    data = sweep_all(mode)
    skipped = [name for name, d in data.items() if d is None]
    data = {name: d for name, d in data.items() if d is not None}
    rows = []
    for name, d in data.items():
        for (band, cls), cell in d["cells"].items():
            rows.append({"setting": {"function": name, "sharpness": band, "angle": cls},
                         "time_s": None, "error": cell["max"] if np.isfinite(cell["max"]) else None,
                         "error_name": d["error_name"], "baseline": None, "group": name,
                         "metrics": {"cases": cell["n"], "worst_sharpness": cell["eta"],
                                     "worst_angle": cell["angle"]}})
    conv_rows, conv_worst = convolution_table(mode)
    total_nonfinite = sum(d["nonfinite"] for d in data.values())
    tables = {"Summary (float64)": _summary_table(data),
              "Eq. (12) convolution SG against the exact inner product": _convolution_markdown(conv_rows, conv_worst)}
    for name, d in data.items():
        tables[f"{name}: largest {d['error_name']} error"] = _function_table(name, d)
    checks = [{"name": "NaN/Inf outputs over every sweep (float64)", "value": total_nonfinite,
               "limit": 0, "passed": total_nonfinite == 0}]
    for name in ("evaluate", "product", "integral", "inner_product", "expm1_over_x",
                 "normalized_amplitude"):
        if name in data:
            # exact identities: 1e-9 relative is what sgbake.sg's module docstring promises.
            checks.append({"name": f"{name}: largest relative error <= 1e-9", "value": data[name]["worst"][0],
                           "limit": 1e-9, "passed": data[name]["worst"][0] <= 1e-9})
    for r in conv_rows:
        if r["quoted"]:
            # the docstring rounds to 2 significant digits: within 10 % of the quoted value.
            checks.append({"name": f"eq. (12) error at ({r['eta1']:g}, {r['eta2']:g}) matches the "
                                   f"quoted {100 * r['quoted']:.3g} % within 10 %",
                           "value": r["error"], "limit": r["quoted"],
                           "passed": abs(r["error"] - r["quoted"]) <= 0.1 * r["quoted"]})
    for name, min_eta, bound in QUOTED_BOUNDS:
        if name in data:
            worst, at = _max_from(data, name, min_eta)
            where = f" (worst at sharpness {at[0]:.3g}, angle {at[1]:.3g} rad)" if at else ""
            checks.append({"name": f"{name}: docstring bound {bound:g} for sharpness >= {min_eta:g}"
                                   + where,
                           "value": worst, "limit": bound, "passed": worst <= bound})
    for floor, limit in ((10, 0.26), (20, 0.25)):
        c = conv_worst[floor][0]
        checks.append({"name": f"eq. (12): max error*(eta1+eta2) <= {limit} when eta1+eta2 >= {floor}",
                       "value": c, "limit": limit, "passed": c <= limit})
    notes = [f"sharpness grid: {len(sharpness_grid(mode))} values from 1e-6 to 1e6; pair ratios "
             f"eta2/eta1 in {RATIOS.get(mode, RATIOS['quick'])}; angle classes {list(ANGLES)}.",
             "'exact' functions: round-off against an independent reference; 'approximation': the "
             "approximation's own error (the figure its docstring quotes).",
             "GLSL float32 rows are the glsl_stability stage."]
    if skipped:
        notes.append("not swept (the stage's time budget was nearly spent): " + ", ".join(skipped))
    return {"stage": "stability", "title": "Numerical stability of sgbake.sg (float64)", "rows": rows,
            "tables": tables, "checks": checks, "notes": notes, "pareto": False, "row_table": False,
            "convolution": conv_rows}


# --------------------------------------------------------------------------------------------
# docs/numerics.md
# --------------------------------------------------------------------------------------------

DOC_HEAD = """# Numerics of sgbake's SG algebra

Generated by `python -m benchmarks.stability --doc` ({mode} mode, commit `{commit}`, {machine},
{date}); do not edit the tables by hand. The sweeps are `benchmarks/stability.py`; the float32
GLSL counterpart is `docs/glsl-numerics.md` (from `benchmarks/glsl_stability.py`).

Every function of `sgbake.sg` is swept over sharpness 1e-6..1e6 and over the angle classes where
SG formulas break: identical axes, axes 1e-8 rad apart, generic angles (1e-3, 0.3, 1, 2, 3 rad;
full mode adds 24 from 0.05 to 3.1), 1e-8 rad from antipodal, and antipodal (for the irradiance
functions also the horizon; for the half-space fraction the signed distance d instead). Each is compared with a reference that shares no formula
with it (long-double evaluation of the definition, or the graded Gauss quadrature of
`sgbake.testing`). Exact identities are measured for round-off (relative error), approximations
for their approximation error (the measure named in each table). Relative errors are taken where
the reference is a normal float64 (> 1e-290); where the true value underflows, the case is exact
when sgbake's value underflows too.

## The eq. (12) approximation (SG-closed convolution)

`sgbake.sg.convolution_sg` replaces the exact inner product of two SGs (Iwasaki 2013, eq. (8)) by
an SG in the angle between their axes (eq. (12), after Iwasaki et al. 2012). Its error, the
largest absolute difference over every angle divided by the exact value at coincident axes, the
worst angle verified with quadrature:

{convolution}

It falls like `1/(eta1 + eta2)`: the approximation linearises `sqrt(1 + x)` in `r` and drops
`exp(-r - eta1 - eta2)`, both of order `1/eta`. For broad lobes it fails: 18 % at (1, 1), and in
the sweep below it is off by 49 times the value for sharpness 0.01..1 and by 2.5e5 times for
1e-6..0.01 (its amplitude `2 pi / (eta1 + eta2)` grows without bound while the true integral
tends to 4 pi). Use `inner_product` there.

How to read the tables of exact functions: an SG value is `exp(x)` with `x = -eta |w - xi|^2 / 2`;
rounding the inputs and `x` to float64 costs a relative error of about `|x| * 2.2e-16`, so errors
up to ~1e-13 at large sharpness and generic angles are the conditioning of the problem, not a
loss of accuracy in the formula (the textbook `exp(eta * (cos - 1))` loses every digit at 1e-8 rad
instead, and `sinh(r)/r` overflows past `eta1 + eta2 = 710`).

## Summary: largest error and NaN/Inf count per function

{summary}

## Largest error per sharpness range and angle class
"""


def write_doc(result: dict, path: Path, record: dict | None = None) -> Path:
    """Write docs/numerics.md from a stage result of :func:`run`."""
    from benchmarks.harness import commit_id, machine_info, _now
    from sgbake.io.atomic import write_text

    tables = result["tables"]
    text = DOC_HEAD.format(
        mode=result.get("_mode", "full"), commit=(record or {}).get("commit", commit_id()),
        machine=(record or {}).get("machine", {}).get("id", machine_info()["id"]),
        date=(record or {}).get("date", _now()),
        convolution=tables["Eq. (12) convolution SG against the exact inner product"],
        summary=tables["Summary (float64)"])
    parts = [text]
    for name, table in tables.items():
        if name.endswith(" error") and ": largest" in name:
            parts.append(f"### {name}\n\n{table}\n")
    parts.append("## Checks\n\n| check | value | passed |\n| --- | --- | --- |\n" + "\n".join(
        f"| {c['name']} | {c['value']:.3g} | {'yes' if c['passed'] else '**no**'} |"
        for c in result["checks"]) + "\n")
    return write_text(path, "\n".join(parts))


if __name__ == "__main__":
    args = sys.argv[1:]
    if "--doc-from" in args:
        # docs/numerics.md from a stored harness record (python -m benchmarks --full --stage stability)
        import json

        record = json.loads(Path(args[args.index("--doc-from") + 1]).read_text())
        result = dict(record["result"], _mode=record["mode"])
        path = write_doc(result, Path(__file__).resolve().parents[1] / "docs" / "numerics.md", record)
        print(f"wrote {path}")
        sys.exit(0)
    mode = "full" if "--full" in args else ("smoke" if "--smoke" in args else "quick")
    t0 = time.perf_counter()
    result = run(mode)
    result["_mode"] = mode
    if "--doc" in args:
        path = write_doc(result, Path(__file__).resolve().parents[1] / "docs" / "numerics.md")
        print(f"wrote {path}")
    for name in ("Summary (float64)", "Eq. (12) convolution SG against the exact inner product"):
        print(f"## {name}\n{result['tables'][name]}\n")
    for c in result["checks"]:
        print(("PASS " if c["passed"] else "FAIL ") + c["name"] + f": {c['value']:.3g}")
    print(f"{time.perf_counter() - t0:.1f} s")
