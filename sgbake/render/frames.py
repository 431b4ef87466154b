"""Frame ranges, per-frame output names, contact sheets and animated previews of ``sgbake render``.

* :func:`parse_frames` reads ``--frames START:END[:STEP]`` (END included when the step lands on
  it, as in USD's and Houdini's frame ranges);
* :func:`frame_paths` names one output per frame: a folder, a ``#`` run (``beauty.####.exr``) or a
  printf field (``beauty.%04d.exr``, as ffmpeg and Nuke read them);
* :func:`contact_sheet` writes the frames as one tone-mapped PNG grid, each tile labelled;
* :func:`write_animation` writes an animated GIF or APNG (Pillow), or an MP4 when
  ``imageio-ffmpeg`` is installed.

Display values come from :func:`sgbake.render.tonemap.tonemap` and :func:`~sgbake.render.tonemap.to_uint8`,
so a tile of a sheet or a frame of an APNG has the bytes ``sgbake render -o frame.png`` would write.
Every file is written under a temporary name and renamed (:mod:`sgbake.io.atomic`). The rules are
documented for users in ``docs/animation.md``.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from sgbake.errors import EnvironmentError_, UsageError, check_range

#: Most frames one range may name: 10000 frames are seven minutes at 24 fps, far past a preview.
MAX_FRAMES = 10000

#: Frame times are rounded to this many decimals, so ``0:1:0.1`` gives 0.3, not 0.30000000000000004
#: (USD time codes are doubles; 1e-9 frames is far below any sampling a scene has).
TIME_DECIMALS = 9

#: Smallest step: a millionth of a frame, so frames rounded to :data:`TIME_DECIMALS` stay distinct.
MIN_STEP = 1e-6

#: Most decimals a fractional frame number gets in a file name (``frame.0001.25.png``).
MAX_NAME_DECIMALS = 6

#: File name inside an output folder.
FOLDER_NAME = "frame.####.png"

#: Longest side of a contact sheet, pixels: larger grids are scaled down to fit (many viewers
#: refuse images over 16384 pixels a side).
MAX_SHEET_SIDE = 16384

#: Fastest GIF: delays are whole hundredths of a second, and browsers play delays under 0.02 s
#: at 0.1 s, so a GIF above 50 frames per second is refused.
GIF_MAX_FPS = 50.0

_HASHES = re.compile(r"#+")
_PRINTF = re.compile(r"%(\d*)d")


def parse_frames(text) -> list[float]:
    """Frame times of ``START:END[:STEP]`` (a single number is one frame).

    ``STEP`` defaults to 1 and may be fractional or negative (``5:1:-1``); ``END`` is included when
    ``START + k STEP`` lands on it within 1e-9 of a step. :class:`UsageError` (naming ``text``) for an
    empty or malformed range, a non-finite number, a zero step, a step that never reaches ``END``
    and more than :data:`MAX_FRAMES` frames.

    >>> parse_frames("1:2:0.25")
    [1.0, 1.25, 1.5, 1.75, 2.0]
    """
    raw = str(text).strip()
    fields = raw.split(":")
    if not raw or len(fields) > 3:
        raise UsageError(f"--frames {raw!r}: expected START:END[:STEP], e.g. 1:48 or 1:2:0.25")
    numbers = [_frame_number(raw, f) for f in fields]
    if len(numbers) == 1:
        return numbers
    start, end = numbers[:2]
    step = numbers[2] if len(numbers) == 3 else 1.0
    if abs(step) < MIN_STEP:
        raise UsageError(f"--frames {raw!r}: the step must be at least {MIN_STEP:g} frames, got {step:g}")
    if (end - start) * step < 0:
        raise UsageError(f"--frames {raw!r}: a step of {step:g} never reaches {end:g} from {start:g}"
                         + ("; give a negative step to count down" if step > 0 else ""))
    steps = (end - start) / step
    if steps >= MAX_FRAMES:
        raise UsageError(f"--frames {raw!r}: {math.floor(steps + 1e-9) + 1:.0f} frames; at most {MAX_FRAMES}")
    count = math.floor(steps + 1e-9) + 1
    times = np.round(start + step * np.arange(count, dtype=np.float64), TIME_DECIMALS)
    if abs(steps - (count - 1)) <= 1e-9:
        times[-1] = end  # the last step lands on END: exactly END, not END + rounding
    return [float(t) for t in times]


def _frame_number(raw: str, field: str) -> float:
    try:
        value = float(field)
    except ValueError:
        raise UsageError(f"--frames {raw!r}: {field.strip() or 'an empty field'!s} is not a number; "
                         "expected START:END[:STEP]") from None
    if not math.isfinite(value) or abs(value) > 1e15:
        raise UsageError(f"--frames {raw!r}: {field.strip()} is not a finite frame number")
    return value


def frame_paths(output, times, *, folder_name: str = FOLDER_NAME) -> list[Path]:
    """One output path per frame time.

    Parameters
    ----------
    output : str or Path
        * a pattern with one run of ``#`` (``beauty.####.exr``: the frame number zero-padded to the
          run's width) or one printf field ``%d`` / ``%04d``;
        * a folder (an existing directory, or a name ending in ``/``): ``folder_name`` inside it;
        * a plain file name: only for a single frame.
    times : sequence of float
    folder_name : str
        The pattern used inside a folder (default :data:`FOLDER_NAME`).

    Whole frames are written as integers (``-1`` as ``-001`` in a 4-wide run: the sign counts in the
    width, as in printf). When any frame is fractional, every frame gets the same number of
    decimals, the fewest (at most :data:`MAX_NAME_DECIMALS`) that name each frame exactly:
    ``1:2:0.5`` gives ``0001.0``, ``0001.5``, ``0002.0``, so names sort in frame order.
    :class:`UsageError` for no pattern with several frames, two patterns, or two frames that would
    share a name.
    """
    times = [float(t) for t in times]
    if not times:
        raise UsageError("no frames to name")
    text = os.fspath(output)
    if text.endswith(("/", os.sep)) or Path(text).is_dir():
        text = os.path.join(text, folder_name)
    runs = _HASHES.findall(text) + _PRINTF.findall(text)
    if not runs:
        if len(times) > 1:
            raise UsageError(f"output {text!r} names one file but there are {len(times)} frames; give a "
                             "pattern such as frame.####.png or frame.%04d.png, or a folder ending in /")
        return [Path(text)]
    if len(runs) > 1:
        raise UsageError(f"output {text!r} has {len(runs)} frame-number fields; give one (#### or %04d)")
    hashes = _HASHES.search(text)
    if hashes:
        head, width, tail = text[:hashes.start()], len(hashes.group()), text[hashes.end():]
    else:
        field = _PRINTF.search(text)
        head, tail = text[:field.start()], text[field.end():]
        digits = field.group(1)
        if digits and not digits.startswith("0"):
            raise UsageError(f"output {text!r}: %{digits}d pads with spaces; write %0{digits}d")
        width = int(digits) if digits else 1
    decimals = _name_decimals(times)
    paths = [Path(head + _format_frame(t, width, decimals) + tail) for t in times]
    seen: dict = {}
    for t, p in zip(times, paths):
        if p in seen:
            raise UsageError(f"frames {seen[p]:g} and {t:g} would both write {p}")
        seen[p] = t
    return paths


def _name_decimals(times) -> int:
    for decimals in range(MAX_NAME_DECIMALS + 1):
        if all(abs(t - round(t, decimals)) < 1e-9 for t in times):
            return decimals
    return MAX_NAME_DECIMALS


def _format_frame(t: float, width: int, decimals: int) -> str:
    if decimals == 0:
        return f"{int(round(t)):0{width}d}"
    return f"{t:0{width + 1 + decimals}.{decimals}f}"


def _labels(labels, count: int) -> list[str]:
    if len(labels) != count:
        raise UsageError(f"{len(labels)} labels for {count} images")
    return [lab if isinstance(lab, str) else f"t = {float(lab):g}" for lab in labels]


def _display_frames(images, exposure: float, operator: str) -> list[np.ndarray]:
    """Tone-mapped uint8 RGB of each linear ``(H, W, 3 or 4)`` image; alpha is dropped (previews
    show what the renderer drew behind the objects). :class:`UsageError` if the sizes differ."""
    from sgbake.render.tonemap import to_uint8, tonemap

    if not len(images):
        raise UsageError("no images to write")
    shapes = {np.shape(im)[:2] for im in images}
    if len(shapes) != 1:
        raise UsageError(f"images differ in size: {', '.join(f'{w}x{h}' for h, w in sorted(shapes))}")
    for im in images:
        if np.ndim(im) != 3 or np.shape(im)[2] not in (3, 4):
            raise UsageError(f"images must be (H, W, 3 or 4) arrays, got shape {np.shape(im)}")
    return [to_uint8(tonemap(np.asarray(im)[..., :3], exposure, operator)) for im in images]


def contact_sheet(images, labels, path, exposure: float = 0.0, operator: str = "aces", *,
                  columns: int | None = None, gap: int = 4) -> Path:
    """Write the frames as one tone-mapped PNG grid with a label strip under each tile.

    Parameters
    ----------
    images : sequence of ndarray of shape (H, W, 3 or 4)
        Linear radiance, one per frame, all the same size.
    labels : sequence of str or float
        One per image; a number ``t`` is written ``t = <t>``.
    path : str or Path
        The ``.png`` to write (atomically).
    exposure, operator
        As :func:`sgbake.render.tonemap.tonemap`.
    columns : int or None
        Tiles per row; None gives ``ceil(sqrt(n))``.
    gap : int
        Pixels between tiles (and around the grid), dark grey.

    Tiles keep their size (so a tile's pixels are :func:`~sgbake.render.tonemap.to_uint8` of the
    tone-mapped image), unless the sheet would exceed :data:`MAX_SHEET_SIDE`; then tiles are
    box-filtered down to fit. Labels use Pillow's default font.
    """
    from PIL import Image, ImageDraw, ImageFont

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise UsageError(f"a contact sheet is a .png, got {path.name!r}")
    tiles = _display_frames(images, exposure, operator)
    texts = _labels(labels, len(tiles))
    n = len(tiles)
    cols = int(columns) if columns else math.ceil(math.sqrt(n))
    check_range("columns", cols, 1, n, integer=True)
    rows = math.ceil(n / cols)
    h, w = tiles[0].shape[:2]
    scale = min(1.0, (MAX_SHEET_SIDE - gap * (cols + 1)) / (cols * w),
                (MAX_SHEET_SIDE - (gap + 40) * (rows + 1)) / (rows * h))
    tw, th = max(1, int(w * scale)), max(1, int(h * scale))
    font = _label_font(th)
    strip = int(font.getbbox("Tg0.")[3]) + 6
    sheet = Image.new("RGB", (gap + cols * (tw + gap), gap + rows * (th + strip + gap)), (24, 24, 24))
    draw = ImageDraw.Draw(sheet)
    for i, (tile, text) in enumerate(zip(tiles, texts)):
        x, y = gap + (i % cols) * (tw + gap), gap + (i // cols) * (th + strip + gap)
        image = Image.fromarray(tile, "RGB")
        if (tw, th) != (w, h):
            image = image.resize((tw, th), Image.Resampling.BOX)
        sheet.paste(image, (x, y))
        left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
        draw.text((x + (tw - right - left) / 2, y + th + (strip - bottom - top) / 2), text,
                  fill=(235, 235, 235), font=font)
    _save(sheet, path, "PNG")
    return path


def _label_font(tile_height: int):
    """Pillow's default font, a twelfth of the tile high within [10, 32] px where Pillow has
    FreeType (its default is then a scalable font), else its fixed bitmap font."""
    from PIL import ImageFont, features

    if features.check_module("freetype2"):
        return ImageFont.load_default(size=min(32, max(10, tile_height // 12)))
    return ImageFont.load_default()


def write_animation(images, path, fps: float = 24.0, exposure: float = 0.0, operator: str = "aces") -> Path:
    """Write the frames as an animation chosen by suffix: ``.gif``, ``.png`` / ``.apng`` (APNG),
    ``.mp4`` (H.264, only with the ``imageio-ffmpeg`` package installed).

    Frames are tone mapped like :func:`contact_sheet`; each lasts ``1 / fps`` seconds. APNG stores
    the delay as a fraction (1/24 s exactly), GIF in hundredths of a second (1/24 s becomes 0.04 s,
    so 24 fps plays at 25; above :data:`GIF_MAX_FPS` browsers slow GIFs down, so a GIF refuses it). GIF
    quantizes each frame to 256 colours; APNG and MP4 keep the 8-bit values (MP4 as 4:2:0 video,
    lossy). Pillow merges identical consecutive frames into one longer frame (same playback).
    The file is written under a temporary name and renamed.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    check_range("fps", fps, 0.1, 1000.0)
    if suffix not in (".gif", ".png", ".apng", ".mp4"):
        raise UsageError(f"an animation must end in .gif, .png, .apng or .mp4, got {path.name!r}")
    if suffix == ".gif" and fps > GIF_MAX_FPS:
        raise UsageError(f"a GIF plays at most {GIF_MAX_FPS:g} frames per second (delays are in 1/100 s), "
                         f"got {fps:g}; write .png (APNG) or lower --fps")
    frames = _display_frames(images, exposure, operator)
    if suffix == ".mp4":
        return _write_mp4(frames, path, fps)
    from PIL import Image

    pictures = [Image.fromarray(f, "RGB") for f in frames]
    duration = 1000.0 / fps  # milliseconds; Pillow rounds a GIF's to 10 ms
    options = dict(save_all=True, append_images=pictures[1:], duration=duration, loop=0)
    if suffix == ".gif":
        options["duration"] = int(round(duration))
    _save(pictures[0], path, "GIF" if suffix == ".gif" else "PNG", **options)
    return path


def _save(image, path: Path, image_format: str, **options):
    from sgbake.io.atomic import atomic_path

    with atomic_path(path) as tmp:
        image.save(tmp, format=image_format, **options)


def _write_mp4(frames, path: Path, fps: float) -> Path:
    """H.264 through imageio-ffmpeg's bundled ffmpeg; frames padded to even sizes (4:2:0 needs them)."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise EnvironmentError_("writing .mp4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
                                "or write .gif or .png", path) from None
    from sgbake.io.atomic import atomic_path

    h, w = frames[0].shape[:2]
    pad = ((0, h % 2), (0, w % 2), (0, 0))
    with atomic_path(path) as tmp:
        writer = imageio_ffmpeg.write_frames(str(tmp), (w + w % 2, h + h % 2), fps=float(fps), codec="libx264",
                                             pix_fmt_in="rgb24", pix_fmt_out="yuv420p", macro_block_size=1)
        writer.send(None)
        for frame in frames:
            writer.send(np.ascontiguousarray(np.pad(frame, pad, mode="edge")).tobytes())
        writer.close()
    return path
