"""``sgbake validate``: one JSON shape for ``--json`` and ``--format json``; a JUnit report whose
counts are what a JUnit reader (junitparser) counts; ``-o`` with ``--overwrite``; skipped checks."""

from __future__ import annotations

import json

import pytest

from sgbake.scene.validate import CHECKS

from .conftest import copy_tree, sgbake

junitparser = pytest.importorskip("junitparser")


def _without_timings(doc):
    return {k: v for k, v in doc.items() if k != "timings"}


def test_json_and_format_json_print_one_object(baked):
    flag = sgbake("validate", baked, "--json")
    fmt = sgbake("validate", baked, "--format", "json")
    assert flag.exit_code == fmt.exit_code == 0, flag
    a, b = flag.json, fmt.json
    assert _without_timings(a) == _without_timings(b)
    assert a["command"] == "validate" and a["valid"] is True and a["problems"] == []
    assert a["path"] == str(baked) and a["checked"] == {"lights": 1, "materials": 6, "meshes": 6}
    assert set(a["timings"]) == {"validate", "total"} and a["skipped"] == []
    both = sgbake("validate", baked, "--format", "json", "--json")
    assert _without_timings(both.json) == _without_timings(a)  # still one object


def test_text_report_and_report_file(baked, tmp_path):
    text = sgbake("validate", baked, "--format", "text")
    assert text.exit_code == 0 and text.stdout.startswith(f"{baked}: valid (lights 1")
    report = tmp_path / "report.txt"
    r = sgbake("validate", baked, "-o", report, "--json")
    assert r.exit_code == 0 and r.json["outputs"] == [str(report)]
    assert report.read_text() == text.stdout
    refused = sgbake("validate", baked, "--output", report, "--format", "json")
    assert refused.exit_code == 2 and "--overwrite" in refused.stderr
    assert report.read_text() == text.stdout
    r = sgbake("validate", baked, "--output", report, "--format", "json", "--overwrite")
    doc = json.loads(report.read_text())
    assert r.exit_code == 0 and r.stdout == "" and doc["outputs"] == [str(report)] and doc["valid"] is True


def test_junit_with_json_needs_a_file(baked, tmp_path):
    r = sgbake("validate", baked, "--format", "junit", "--json")
    assert r.exit_code == 2 and r.json["error"]["code"] == "usage" and "-o FILE" in r.json["error"]["message"]
    report = tmp_path / "junit.xml"
    r = sgbake("validate", baked, "--format", "junit", "--json", "-o", report)
    assert r.exit_code == 0 and r.json["valid"] is True and r.json["outputs"] == [str(report)]
    (suite,) = list(junitparser.JUnitXml.fromfile(str(report)))
    assert suite.tests == len(CHECKS) and suite.failures == 0


def test_junit_counts_match_what_junitparser_counts(baked, spheres, tmp_path):
    # the layer names its input scene by a relative path: copy both folders side by side
    copy_tree(spheres.parent, tmp_path / spheres.parent.name)
    out = copy_tree(baked.parent, tmp_path / baked.parent.name)
    layer = out / baked.name
    removed = sorted((out / "assets").rglob("*.ssdf.exr"))
    assert len(removed) == 6
    for path in removed:
        path.unlink()
    report = tmp_path / "junit.xml"
    r = sgbake("validate", layer, "--format", "junit", "-o", report, "--no-stale", "--no-usd", "--json")
    assert r.exit_code == 1, r
    codes = [p["code"] for p in r.json["problems"]]
    assert codes.count("asset-missing") == 6 and r.json["skipped"] == ["usd", "stale"]

    (suite,) = list(junitparser.JUnitXml.fromfile(str(report)))
    stated = (suite.tests, suite.failures, suite.errors, suite.skipped)
    results = {case.name: case.result for case in suite}
    assert set(results) == set(CHECKS)
    assert all(len(r) <= 1 for r in results.values())  # one <failure> per failing case
    failing = {name for name, r in results.items() if r and isinstance(r[0], junitparser.Failure)}
    skipped = {name for name, r in results.items() if r and isinstance(r[0], junitparser.Skipped)}
    assert failing == set(codes) and skipped == {"usd", "stale"}
    suite.update_statistics()  # recount from the cases
    assert (suite.tests, suite.failures, suite.errors, suite.skipped) == stated
    assert stated == (len(CHECKS), len(failing), 0, 2)
    (failure,) = results["asset-missing"]
    assert failure.message.startswith("6 problems; first: /World/Geometry/")
    assert len(failure.text.splitlines()) == 6 and all(".ssdf.exr" in line for line in failure.text.splitlines())
    # on stdout without --json: the same XML
    stdout = sgbake("validate", layer, "--format", "junit", "--no-stale", "--no-usd")
    assert stdout.exit_code == 1 and stdout.stdout == report.read_text()


def test_strict_passes_a_layer_without_warnings(baked):
    # --strict turns warnings into failures (tests/lighting/test_select.py makes a layer with a
    # missed lobe-count target and sees exit 1); a clean layer stays exit 0 with the same report
    plain = sgbake("validate", baked, "--json")
    strict = sgbake("validate", baked, "--strict", "--json")
    assert plain.exit_code == strict.exit_code == 0, strict
    assert strict.json["valid"] is True and strict.json.get("layer_warnings", []) == []
    assert _without_timings(strict.json) == _without_timings(plain.json)
