"""Measured float32 error of the GLSL runtime (sg.glsl, sphere.glsl) against sgbake's float64 twins.

Each function runs on the GPU (Mesa llvmpipe through the parity harness) over random inputs per
sharpness range, with the same float32 inputs given to the Python twin in float64. Directions mix
random, identical, nearly identical, antipodal and nearly antipodal pairs. Error measures:

* exact identities: relative error, also divided by the stated bound's form ``eps (a + b x)``;
* fitted irradiance: absolute error as a fraction of the SG's energy ``∫ G``;
* half-space fraction, maps: absolute error.

    python -m benchmarks.glsl_stability [--full] [--write-docs]

``run(mode)`` returns the table as a dict (the benchmark suite calls it); ``--write-docs``
regenerates ``docs/glsl-numerics.md``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

EPS = 2.0 ** -23
RANGES = ((1e-4, 1e-2), (1e-2, 1.0), (1.0, 100.0), (100.0, 1e4))


def _f32(x):
    return np.asarray(x, np.float32).astype(np.float64)


def _unit(v):
    return _f32(v / np.linalg.norm(v, axis=-1, keepdims=True))


def _pairs(rng, n):
    a1 = _unit(rng.normal(size=(n, 3)))
    rel = rng.integers(0, 5, n)
    tiny = 10.0 ** rng.uniform(-7, -2, (n, 1))
    a2 = _unit(rng.normal(size=(n, 3)))
    a2 = np.where((rel == 1)[:, None], a1, a2)
    a2 = np.where((rel == 2)[:, None], _unit(a1 + tiny * rng.normal(size=(n, 3))), a2)
    a2 = np.where((rel == 3)[:, None], -a1, a2)
    a2 = np.where((rel == 4)[:, None], _unit(-a1 + tiny * rng.normal(size=(n, 3))), a2)
    return a1, a2


def _rel(got, ref):
    got = np.asarray(got, np.float64)
    ok = np.abs(ref) > 1e-30  # below, float32 underflow (denormals are flushed on llvmpipe)
    return np.abs(got[ok] - ref[ok]) / np.abs(ref[ok]) if np.any(ok) else np.zeros(1)


def _max(x):
    return float(np.max(x)) if np.size(x) else 0.0


def measure(harness, n: int, seed: int = 7) -> list:
    """Rows ``{function, range, measure, max_error, bound}`` for every function and range."""
    from scipy.special import erf, erfc

    from sgbake import sg, sphere

    rng = np.random.default_rng(seed)
    rows = []

    def row(fn, rng_label, what, err, bound=None, limit=None):
        rows.append({"function": fn, "range": rng_label, "measure": what,
                     "max_error": float(err), "bound": bound, "limit": limit})

    for lo, hi in RANGES:
        label = f"{lo:g}..{hi:g}"
        s1 = _f32(np.exp(rng.uniform(np.log(lo), np.log(hi), n)))
        s2 = _f32(np.exp(rng.uniform(np.log(lo), np.log(hi), n)))
        a1, a2 = _pairs(rng, n)
        m = _f32(10.0 ** rng.uniform(-3, 6, n))
        inp = {"a1": a1, "a2": a2, "s1": s1, "s2": s2, "m": m}
        x = 0.5 * s1 * np.sum((a1 - a2) ** 2, axis=1)
        r = np.linalg.norm(s1[:, None] * a1 + s2[:, None] * a2, axis=1)
        xp = s1 + s2 - r

        got = harness.run("sgEvaluate(a2, a1, s1, m)", inp)
        ref = sg.evaluate(a2, a1, s1, m)
        ok = ref > 1e-30
        rel = np.abs(got[ok] - ref[ok]) / ref[ok]
        row("sgEvaluate", label, "relative", _max(rel))
        row("sgEvaluate", label, "relative / (eps (1 + x))", _max(rel / EPS / (1 + x[ok])), "8 + 2x", 8.0)

        out = harness.run(None, inp, output="vec4",
                          body="SG g = sgProduct(SG(a1, s1, vec3(m)), SG(a2, s2, vec3(1.0)));\n"
                               "result = vec4(g.sharpness, g.amplitude.x, 0.0, 0.0);")
        _, sharp, amp = sg.product(a1, s1, m, a2, s2, 1.0)
        row("sgProduct", label, "sharpness abs / (eps (eta1 + eta2))",
            _max(np.abs(out[:, 0] - sharp) / (EPS * (s1 + s2))), "8 r/(eta1+eta2) + 2", 10.0)
        ok = amp > 1e-30
        row("sgProduct", label, "amplitude rel / (eps (1 + x_p))",
            _max(np.abs(out[ok, 1] - amp[ok]) / amp[ok] / EPS / (1 + xp[ok])), "8 + 2 x_p", 8.0)

        got = harness.run("sgInnerProduct(a1, s1, m, a2, s2, 1.0)", inp)
        ref = sg.inner_product(a1, s1, m, a2, s2, 1.0)
        ok = ref > 1e-30
        rel = np.abs(got[ok] - ref[ok]) / ref[ok]
        row("sgInnerProduct", label, "relative", _max(rel))
        row("sgInnerProduct", label, "relative / (eps (1 + x_p))", _max(rel / EPS / (1 + xp[ok])),
            "16 + 2 x_p", 16.0)

        got = harness.run("vec2(sgIntegral(s1, 1.0), sgNormalizedAmplitude(s1))", inp, output="vec2")
        row("sgIntegral", label, "relative / eps", _max(_rel(got[:, 0], sg.integral(s1, 1.0))) / EPS, "8", 8.0)
        row("sgNormalizedAmplitude", label, "relative / eps",
            _max(_rel(got[:, 1], sg.normalized_amplitude(s1))) / EPS, "8", 8.0)

        got = harness.run("sgConvolutionSG(s1, m, s2, 1.0)", inp, output="vec2")
        cs, ca = sg.convolution_sg(s1, m, s2, 1.0)
        row("sgConvolutionSG", label, "relative / eps",
            max(_max(_rel(got[:, 0], cs)), _max(_rel(got[:, 1], ca))) / EPS, "8", 8.0)

        energy = sg.integral(s1, 1.0)
        for name, fn in (("sgIrradianceInnerProduct", sg.irradiance_inner_product),
                         ("sgIrradianceHill", sg.irradiance_hill),
                         ("sgIrradianceTokuyoshi", sg.irradiance_tokuyoshi)):
            got = harness.run(f"{name}(a1, s1, 1.0, a2)", inp)
            ref = fn(a1, s1, 1.0, a2)
            err = np.abs(got - ref) / energy
            row(name, label, "abs / energy", _max(err), "2e-6", 2e-6)

        d = _f32(rng.uniform(-0.5 * np.pi, 0.5 * np.pi, n))
        got = harness.run("sgHalfspaceFraction(s1, d)", {"s1": s1, "d": d})
        err = np.abs(got - sg.halfspace_fraction(s1, d))
        row("sgHalfspaceFraction", label, "absolute", _max(err), "1e-6", 1e-6)

    # helpers and maps: one row each over their whole domain
    xs = -_f32(10.0 ** rng.uniform(-10, 1.94, n))
    got = harness.run("sgExpm1OverX(x)", {"x": xs})
    rows.append({"function": "sgExpm1OverX", "range": "x in -87..-1e-10", "measure": "relative / eps",
                 "max_error": _max(_rel(got, sg.expm1_over_x(xs))) / EPS, "bound": "4", "limit": 4.0})
    xs = _f32(rng.uniform(-9, 9, n))
    got = harness.run("vec2(sgErf(x), sgErfc(x))", {"x": xs}, output="vec2")
    rows.append({"function": "sgErf", "range": "x in -9..9", "measure": "absolute",
                 "max_error": _max(np.abs(got[:, 0] - erf(xs))), "bound": "3e-7", "limit": 3e-7})
    rows.append({"function": "sgErfc", "range": "x in -9..9", "measure": "absolute",
                 "max_error": _max(np.abs(got[:, 1] - erfc(xs))), "bound": "6e-7", "limit": 6e-7})
    uv = _f32(rng.uniform(0, 1, (n, 2)))
    dirs = _unit(rng.normal(size=(n, 3)))
    for name, expr, inputs, ref, out in (
        ("sgOctahedralToDirection", "sgOctahedralToDirection(uv)", {"uv": uv},
         sphere.octahedral_to_direction(uv[:, 0], uv[:, 1]), "vec3"),
        ("sgLatlongToDirection", "sgLatlongToDirection(uv)", {"uv": uv},
         sphere.latlong_to_direction(uv[:, 0], uv[:, 1]), "vec3"),
        ("sgDirectionToOctahedral", "sgDirectionToOctahedral(d)", {"d": dirs},
         np.stack(sphere.direction_to_octahedral(dirs), 1), "vec2"),
        ("sgDirectionToLatlong", "sgDirectionToLatlong(d)", {"d": dirs},
         np.stack(sphere.direction_to_latlong(dirs), 1), "vec2"),
    ):
        got = harness.run(expr, inputs, output=out, includes=("sgbake/sphere.glsl",))
        err = np.abs(got - ref)
        if name == "sgDirectionToLatlong":
            err[:, 0] = np.minimum(err[:, 0], 1 - err[:, 0])  # the seam: u = 0 is u = 1
        rows.append({"function": name, "range": "random", "measure": "absolute",
                     "max_error": _max(err), "bound": "1e-6" if out == "vec3" else "2e-6",
                     "limit": 1e-6 if out == "vec3" else 2e-6})
    return rows


def run(mode: str = "quick") -> dict:
    """Measure the table; ``mode`` "quick" (20k inputs per row) or "full" (500k).

    Returns a stage result of the benchmark suite (``benchmarks/harness.py``): one row per
    function, range and measure (``error`` is the largest measured error, ``error_name`` what it
    measures), a check per row with a stated bound, and the Markdown table of
    ``docs/glsl-numerics.md`` under ``tables``.
    """
    from sgbake.glsl.context import describe
    from sgbake.glsl.harness import Harness

    n = 20_000 if mode == "quick" else 500_000
    t0 = time.perf_counter()
    harness = Harness()
    try:
        device = describe(harness.ctx)
        measured = measure(harness, n)
    finally:
        harness.release()
    seconds = time.perf_counter() - t0
    raw = {"device": device, "n": n, "mode": mode, "seconds": seconds, "rows": measured}
    rows, checks = [], []
    for r in measured:
        rows.append({"setting": {"function": r["function"], "range": r["range"]},
                     "time_s": None, "error": r["max_error"], "error_name": r["measure"],
                     "baseline": None, "metrics": {"stated bound": r["bound"]}})
        if r["limit"] is not None:
            checks.append({"name": f"{r['function']} {r['range']}: {r['measure']} <= {r['limit']:g}",
                           "value": r["max_error"], "limit": r["limit"],
                           "passed": bool(r["max_error"] <= r["limit"])})
    return {"stage": "glsl_stability", "title": "Numerical stability of sg.glsl (float32, llvmpipe)",
            "rows": rows, "checks": checks, "tables": {"float32 error against sgbake.sg": markdown(raw)},
            "notes": [f"{device['renderer']}, OpenGL {device['version']}; {n} inputs per row; "
                      f"{seconds:.1f} s on a shared machine"],
            "pareto": False, "row_table": False, "device": device, "n": n, "raw": raw}


def markdown(result: dict) -> str:
    """The table of ``docs/glsl-numerics.md``."""
    dev = result["device"]
    lines = [
        "| function | sharpness / domain | measure | max measured | stated bound |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in result["rows"]:
        lines.append(f"| `{r['function']}` | {r['range']} | {r['measure']} | {r['max_error']:.3g} "
                     f"| {r['bound'] or '-'} |")
    head = (f"Measured on {dev['renderer']} ({dev['version']}), {result['n']} random inputs per "
            f"row (`python -m benchmarks.glsl_stability{' --full' if result['mode'] == 'full' else ''}"
            f" --write-docs`, {result['seconds']:.0f} s).")
    return head + "\n\n" + "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args(argv)
    result = run("full" if args.full else "quick")
    table = markdown(result["raw"])
    print(table)
    if args.write_docs:
        from sgbake.io.atomic import write_text

        doc = Path(__file__).resolve().parents[1] / "docs" / "glsl-numerics.md"
        text = doc.read_text() if doc.exists() else ""
        begin, end = "<!-- table: begin -->", "<!-- table: end -->"
        if begin in text and end in text:
            text = text[: text.index(begin) + len(begin)] + "\n" + table + text[text.index(end):]
        else:
            text = text + f"\n{begin}\n{table}{end}\n"
        write_text(doc, text)


if __name__ == "__main__":
    main()
