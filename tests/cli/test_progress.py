"""The progress reporter: the form each ``--progress`` mode takes, the ETA, the end at 100 %."""

from __future__ import annotations

import io
import json

import pytest

from sgbake.cli.progress import Progress, resolve_mode


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_resolve_mode():
    assert resolve_mode("auto", 0, _Tty()) == "bar"
    assert resolve_mode("auto", 0, io.StringIO()) == "lines"
    assert resolve_mode("json", 1, io.StringIO()) == "json"
    assert resolve_mode("bar", -1, _Tty()) == "none"  # -q wins
    assert resolve_mode("none", 2, _Tty()) == "none"


def test_lines_first_interval_and_last():
    out = io.StringIO()
    with Progress(4, "bake", "lines", stream=out, interval=3600, unit="stages") as bar:
        bar.update(1, item="lighting")
        bar.update(1, item="prefiltered")  # within the interval: not printed
        bar.update(2, item="brdf:ggx")
    lines = out.getvalue().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("sgbake: bake: 1/4 stages (25%), last lighting, elapsed ")
    assert ", eta " in lines[0]
    assert lines[1].startswith("sgbake: bake: 4/4 stages (100%), last brdf:ggx, elapsed ")
    assert "eta" not in lines[1]


def test_json_events_and_eta():
    out = io.StringIO()
    bar = Progress(10, "reference", "json", stream=out, interval=0.0)
    bar.update(5)
    event = json.loads(out.getvalue().splitlines()[0])
    assert event["progress"] == "reference" and (event["done"], event["total"]) == (5, 10)
    # the mean rate so far: 5 more units take as long as the first 5
    assert event["eta"] == pytest.approx(event["elapsed"], rel=0.2, abs=0.01)
    assert bar.eta() is not None and bar.eta() >= 0


def test_an_estimated_total_ends_at_100_percent():
    out = io.StringIO()
    with Progress(2528, "rays", "lines", stream=out, interval=3600) as bar:
        bar.update(800)
        bar.update(1584)  # fewer rays than estimated (the horizon test drops some)
    last = out.getvalue().splitlines()[-1]
    assert last.startswith("sgbake: rays: 2384/2384 (100%)")


def test_error_leaves_the_count_as_it_was():
    out = io.StringIO()
    with pytest.raises(RuntimeError):
        with Progress(10, "rays", "lines", stream=out, interval=3600) as bar:
            bar.update(3)
            raise RuntimeError("stop")
    assert out.getvalue().splitlines() == [out.getvalue().splitlines()[0]]
    assert "3/10 (30%)" in out.getvalue()


def test_bar_shows_label_item_count_and_eta():
    out = _Tty()
    with Progress(3, "bake", "bar", stream=out) as bar:
        bar.update(1, item="lighting")
        bar.update(2, item="brdf:ggx")
    text = out.getvalue()
    assert "bake:" in text and "3/3" in text and "brdf:ggx" in text and "100%" in text
    assert "<" in text  # tqdm's [elapsed<remaining]


def test_none_prints_nothing():
    out = io.StringIO()
    with Progress(3, "bake", "none", stream=out) as bar:
        bar.update(3)
    assert out.getvalue() == ""
