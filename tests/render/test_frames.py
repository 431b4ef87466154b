"""Frame ranges against USD's own (``UsdUtils.TimeCodeRange``), names against printf, and sheets
and animations read back with Pillow against ``sgbake.render.tonemap``."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.errors import EnvironmentError_, UsageError
from sgbake.render.frames import MAX_FRAMES, contact_sheet, frame_paths, parse_frames, write_animation
from sgbake.render.tonemap import to_uint8, tonemap

# -- parse_frames ------------------------------------------------------------------------------


def _usd_range(start, end, step):
    from pxr import UsdUtils

    return [t.GetValue() for t in UsdUtils.TimeCodeRange(start, end, step)]


@pytest.mark.parametrize("text, expected", [
    ("1:2:0.25", [1.0, 1.25, 1.5, 1.75, 2.0]),
    ("5:1:-1", [5.0, 4.0, 3.0, 2.0, 1.0]),
    ("-2:2:2", [-2.0, 0.0, 2.0]),
    ("1:10:4", [1.0, 5.0, 9.0]),       # END not on a step: the range stops before it
    (" 1 : 3 ", [1.0, 2.0, 3.0]),
    ("1:1", [1.0]),
    ("7", [7.0]),
    ("-0.5", [-0.5]),
])
def test_frame_ranges(text, expected):
    assert parse_frames(text) == expected


def test_decimal_steps_give_the_decimal_frames():
    frames = parse_frames("0:1:0.1")
    assert frames[3] == 0.3 and frames[-1] == 1.0 and len(frames) == 11  # not 0.30000000000000004
    np.testing.assert_allclose(frames, _usd_range(0.0, 1.0, 0.1), atol=1e-12)
    assert len(parse_frames(f"0:{MAX_FRAMES - 1}")) == MAX_FRAMES


@pytest.mark.parametrize("text, says", [
    ("", "expected START:END"), ("1:", "empty field"), (":5", "empty field"), ("a:b", "a is not a number"),
    ("1:2:3:4", "expected START:END"), ("5:1", "never reaches 1 from 5"), ("1:5:-1", "never reaches 5"),
    ("1:2:0", "step must be at least"), ("1:2:-0", "step must be at least"), ("0:1:1e-9", "step must be"),
    ("nan:3", "not a finite"), ("1:inf", "not a finite"), ("1:2:nan", "not a finite"), ("1e300:2", "finite"),
    (f"0:{MAX_FRAMES}", f"at most {MAX_FRAMES}"), ("0:1e12:1e-6", f"at most {MAX_FRAMES}"),
])
def test_malformed_ranges_are_one_line_usage_errors(text, says):
    with pytest.raises(UsageError) as info:
        parse_frames(text)
    message = str(info.value)
    assert says in message and repr(text.strip()) in message and "\n" not in message
    assert info.value.exit_code == 2


@settings(max_examples=300, deadline=None)
@given(start=st.floats(-1000, 1000), step=st.floats(1e-3, 50), steps=st.integers(0, 400),
       over=st.one_of(st.just(0.0), st.floats(0.01, 0.99)), down=st.booleans())
def test_valid_ranges_match_usd(start, step, steps, over, down):
    # END is START plus a whole number of steps, or a fraction past it (then it is not a frame)
    step = -step if down else step
    end = start + step * (steps + over)
    text = f"{start!r}:{end!r}:{step!r}"
    frames = np.array(parse_frames(text))
    assert len(frames) == steps + 1
    assert np.all(np.isfinite(frames))
    assert frames[0] == pytest.approx(start, abs=1e-9)
    assert np.all(np.diff(frames) * np.sign(step) > 0)  # monotone in the step's direction
    np.testing.assert_allclose(np.diff(frames), step, atol=2e-9)
    if over == 0.0:
        assert frames[-1] == end  # END itself, exactly
    else:
        assert (end - frames[-1]) * np.sign(step) > 0
    # USD floors (END - START) / STEP with no tolerance, so where END is START + k STEP in floats it
    # may drop END by a rounding; given END plus a millionth of a step it counts the same frames
    np.testing.assert_allclose(frames, _usd_range(start, end + 1e-6 * step, step), atol=2e-9)


# -- frame_paths -------------------------------------------------------------------------------

def test_hash_and_printf_patterns_pad_like_printf(tmp_path):
    times = [1, 2, 10, 999, 10000, 0, -1, -12]
    printf = [tmp_path / ("beauty.%04d.exr" % t) for t in times]  # the oracle: C printf semantics
    assert frame_paths(tmp_path / "beauty.####.exr", times) == printf
    assert frame_paths(str(tmp_path / "beauty.%04d.exr"), times) == printf
    assert frame_paths(tmp_path / "b.%d.png", [3, 12]) == [tmp_path / "b.3.png", tmp_path / "b.12.png"]
    assert frame_paths(tmp_path / "#.exr", [5]) == [tmp_path / "5.exr"]


def test_fractional_frames_share_the_fewest_decimals_and_sort_in_time_order(tmp_path):
    names = [p.name for p in frame_paths(tmp_path / "f.####.exr", parse_frames("1:2:0.25"))]
    assert names == ["f.0001.00.exr", "f.0001.25.exr", "f.0001.50.exr", "f.0001.75.exr", "f.0002.00.exr"]
    names = [p.name for p in frame_paths(tmp_path / "f.%04d.exr", parse_frames("9:11:0.5"))]
    assert names == sorted(names) and names[0] == "f.0009.0.exr" and names[-1] == "f.0011.0.exr"
    assert frame_paths(tmp_path / "f.##.exr", [-1.5])[0].name == "f.-1.5.exr"


@settings(max_examples=100, deadline=None)
@given(start=st.floats(0, 5000), step=st.sampled_from([0.125, 0.25, 0.5, 1.0, 2.0, 0.1]),
       steps=st.integers(1, 60))
def test_names_are_unique_and_sort_in_time_order(start, step, steps):
    times = parse_frames(f"{start!r}:{start + step * steps!r}:{step!r}")
    try:
        names = [p.name for p in frame_paths("out/f.####.exr", times)]
    except UsageError as error:  # a start with more than 6 decimals cannot name its frames apart
        assert "would both write" in str(error)
        return
    assert len(set(names)) == len(names) and names == sorted(names)


def test_folders_get_numbered_pngs_and_a_plain_name_takes_one_frame(tmp_path):
    assert frame_paths(tmp_path, [1, 2]) == [tmp_path / "frame.0001.png", tmp_path / "frame.0002.png"]
    assert frame_paths(f"{tmp_path}/new/", [3])[0] == tmp_path / "new" / "frame.0003.png"
    assert frame_paths(tmp_path / "still.png", [12.5]) == [tmp_path / "still.png"]


@pytest.mark.parametrize("output, times, says", [
    ("still.png", [1, 2], "names one file but there are 2 frames"),
    ("a.##.b.%04d.exr", [1], "2 frame-number fields"),
    ("a.%4d.exr", [1], "write %04d"),
    ("a.####.exr", [1, 1], "would both write"),
    ("a.####.exr", [1, 1.0000001], "would both write"),
    ("a.####.exr", [], "no frames"),
])
def test_bad_outputs_are_usage_errors(output, times, says):
    with pytest.raises(UsageError, match=says):
        frame_paths(output, times)


# -- contact_sheet, write_animation --------------------------------------------------------------

def _frames(count=4, h=20, w=30):
    """Linear RGBA frames spanning the tone curve: a ramp from black to 4x over-exposed."""
    rng = np.random.default_rng(7)
    ramp = np.linspace(0.0, 4.0, h * w).reshape(h, w, 1)
    out = []
    for k in range(count):
        rgb = ramp * rng.uniform(0.2, 1.0, 3) * (k + 1) / count
        out.append(np.concatenate([rgb, np.ones((h, w, 1))], axis=2).astype(np.float32))
    return out


def _expected(image, exposure=0.0, operator="aces"):
    return to_uint8(tonemap(image[..., :3], exposure, operator)).astype(int)


def _ink_width(strip):
    """Columns of a label strip with text in them (pixels brighter than the background)."""
    return int(np.sum(strip.max(axis=(0, 2)) > 120))


@pytest.mark.parametrize("exposure, operator", [(0.0, "aces"), (1.5, "reinhard"), (-1.0, "clamp")])
def test_contact_sheet_tiles_are_the_tone_mapped_frames(tmp_path, exposure, operator):
    from PIL import Image

    frames = _frames(5)
    frames[4][3, 4, :3] = np.nan  # non-finite radiance shows black, it does not escape
    path = contact_sheet(frames, [1, 12.5, 24, 36, 48], tmp_path / "sheet.png", exposure, operator, columns=2,
                         gap=4)
    with Image.open(path) as image:
        assert image.format == "PNG" and image.mode == "RGB"
        sheet = np.asarray(image).astype(int)
    rows, h, w, gap = 3, 20, 30, 4
    assert sheet.shape[1] == gap + 2 * (w + gap)
    strip = (sheet.shape[0] - gap) // rows - h - gap
    assert sheet.shape[0] == gap + rows * (h + strip + gap) and strip >= 10
    for i, frame in enumerate(frames):
        x, y = gap + (i % 2) * (w + gap), gap + (i // 2) * (h + strip + gap)
        expected = _expected(frame, exposure, operator)
        expected[3, 4] = 0 if i == 4 else expected[3, 4]
        assert np.abs(sheet[y:y + h, x:x + w] - expected).max() <= 1
    under = [sheet[gap + h:gap + h + strip, gap + i * (w + gap):gap + i * (w + gap) + w] for i in (0, 1)]
    assert 0 < _ink_width(under[0]) < _ink_width(under[1])  # "t = 1" is narrower than "t = 12.5"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sheet.png"]  # no temporary left


def test_a_sheet_too_large_is_scaled_down_to_fit(tmp_path):
    from PIL import Image

    from sgbake.render.frames import MAX_SHEET_SIDE

    # two 9000-pixel-wide frames side by side would be 18012 pixels wide: tiles are halved to fit
    frames = [np.full((40, 9000, 3), value, np.float32) for value in (0.2, 3.0)]
    path = contact_sheet(frames, ["a", "b"], tmp_path / "wide.png", columns=2)
    with Image.open(path) as image:
        sheet = np.asarray(image).astype(int)
    assert sheet.shape[1] <= MAX_SHEET_SIDE and sheet.shape[1] > 0.95 * MAX_SHEET_SIDE
    tile_w = (sheet.shape[1] - 3 * 4) // 2
    for i, frame in enumerate(frames):  # a box filter keeps a constant tile's value
        tile = sheet[4:4 + 10, 4 + i * (tile_w + 4):4 + i * (tile_w + 4) + tile_w]
        assert np.abs(tile - _expected(frame[:1, :1])).max() <= 1


def test_contact_sheet_refuses_mismatched_input_and_writes_nothing(tmp_path):
    frames = _frames(2)
    for call, says in [(lambda: contact_sheet(frames, [1], tmp_path / "s.png"), "1 labels for 2 images"),
                       (lambda: contact_sheet([frames[0], frames[1][:10]], [1, 2], tmp_path / "s.png"), "differ"),
                       (lambda: contact_sheet(frames, [1, 2], tmp_path / "s.jpg"), "is a .png"),
                       (lambda: contact_sheet([], [], tmp_path / "s.png"), "no images"),
                       (lambda: contact_sheet(frames, [1, 2], tmp_path / "s.png", operator="filmic"), "operator")]:
        with pytest.raises(UsageError, match=says):
            call()
    assert list(tmp_path.iterdir()) == []


def _read_animation(path):
    from PIL import Image, ImageSequence

    with Image.open(path) as image:
        frames = [(np.asarray(f.convert("RGB")).astype(int), f.info.get("duration"))
                  for f in ImageSequence.Iterator(image)]
        return image.format, image.n_frames, image.size, image.info.get("loop"), frames


@pytest.mark.parametrize("suffix", [".png", ".apng"])
def test_apng_keeps_the_tone_mapped_frames_and_the_frame_rate(tmp_path, suffix):
    frames = _frames(4)
    path = write_animation(frames, tmp_path / f"turn{suffix}", fps=24)
    fmt, count, size, loop, read = _read_animation(path)
    assert (fmt, count, size, loop) == ("PNG", 4, (30, 20), 0)
    for frame, (pixels, duration) in zip(frames, read):
        assert np.abs(pixels - _expected(frame)).max() <= 1
        assert duration == pytest.approx(1000 / 24, abs=1e-6)  # APNG delays are fractions: 1/24 s
    assert [p.name for p in tmp_path.iterdir()] == [f"turn{suffix}"]


def test_gif_has_every_frame_at_its_hundredths_of_a_second(tmp_path):
    frames = _frames(4, 16, 24)
    path = write_animation(frames, tmp_path / "turn.gif", fps=24, exposure=0.5)
    fmt, count, size, loop, read = _read_animation(path)
    assert (fmt, count, size, loop) == ("GIF", 4, (24, 16), 0)
    for frame, (pixels, duration) in zip(frames, read):
        # GIF delays are hundredths of a second: 1/24 s is written as 0.04 s
        assert duration == 40
        # each frame has fewer than 256 colours, so the palette holds them: within one level
        assert np.abs(pixels - _expected(frame, 0.5)).max() <= 1


def test_animation_refusals(tmp_path):
    frames = _frames(2)
    with pytest.raises(UsageError, match="at most 50 frames per second"):
        write_animation(frames, tmp_path / "a.gif", fps=60)
    with pytest.raises(UsageError, match="fps must be in"):
        write_animation(frames, tmp_path / "a.png", fps=0)
    with pytest.raises(UsageError, match=r"\.gif, \.png, \.apng or \.mp4"):
        write_animation(frames, tmp_path / "a.avi")
    if importlib.util.find_spec("imageio_ffmpeg") is None:
        with pytest.raises(EnvironmentError_, match="imageio-ffmpeg"):
            write_animation(frames, tmp_path / "a.mp4")
    assert list(tmp_path.iterdir()) == []
