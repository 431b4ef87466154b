"""``sgbake render``: preview a baked scene through the GLSL runtime, or render the Monte Carlo
reference, and compare two renders."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click
import numpy as np

from sgbake.cli.options import (FINITE, allow_path_option, check_overwrite, command_options, output_option,
                                overwrite_option, size_option)
from sgbake.errors import UsageError
from sgbake.render.supersample import MAX_FACTOR  # numpy only: cheap at import


@click.command()
@click.argument("baked", type=click.Path())
@output_option("Image to write (.exr linear RGBA, .png tone mapped); with --frames a folder or a "
               "pattern such as out/frame.####.exr.", dir_okay=True)
@size_option("--size", (256, 256), "Image size WxH (N alone: NxN).")
@click.option("--camera", "camera_path", default=None, help="Camera prim path (default: the scene's first camera, else a framing camera).")
@click.option("--time", "time_code", default=None, type=FINITE, help="Time code to render (default: the stage's start). Outside the stage's range it is held at the nearest end, with a warning, as USD does.")
@click.option("--frames", "frames", default=None, help="Render time codes A:B[:STEP] (B included when a step lands on it); -o is then a folder or a name.####.exr pattern.")
@click.option("--contact-sheet", "sheet_path", default=None, type=click.Path(dir_okay=False), help="With --frames: a tone-mapped PNG grid of the frames, labelled by time.")
@click.option("--animation", "animation_path", default=None, type=click.Path(dir_okay=False), help="With --frames: an animated preview (.gif, or .png/.apng).")
@click.option("--fps", default=None, type=FINITE, help="Animated preview rate (default: the stage's timeCodesPerSecond over the step).")
@click.option("--reference", is_flag=True, help="Monte Carlo reference of eq. (13) on the CPU instead of the GL preview (the true meshes, posed at each time).")
@click.option("--spp", default=64, show_default=True, type=int, help="Reference: samples per pixel (two shadow rays each).")
@click.option("--seed", default=0, show_default=True, type=int, help="Reference: random seed.")
@click.option("--compare", "compare_path", default=None, type=click.Path(), help="Compare with this EXR (the reference; with --frames a pattern like -o's): print metrics and write an error map.")
@click.option("--error-map", "error_map_path", default=None, type=click.Path(), help="Heat map PNG (default: OUTPUT with -error.png).")
@click.option("--no-occluders", "no_occluders", is_flag=True, help="Leave out the moving prims' occluder spheres (to see what they add).")
@click.option("--background", type=click.Choice(["env", "blur", "none"]), default="env", show_default=True,
              help="What pixels that see no surface show: the environment map, the map blurred (area-averaged "
                   "to 32 texels around), or black. Coverage stays in alpha either way.")
@click.option("--quality", type=click.Choice(["fast", "default", "reference"]), default="default", show_default=True, help="GL preview: the runtime's quality tier (SGBAKE_QUALITY_*; costs and errors in docs/runtime.md).")
@click.option("--supersample", type=click.Choice(["auto"] + [str(k) for k in range(1, MAX_FACTOR + 1)]),
              default="auto", show_default=True,
              help="GL preview: shade k x k sub-pixels and average them (auto: 2 when a material is textured, "
                   "the mip filter being wider than the pixel, and none is a cut-out; else 1).")
@click.option("--irradiance", type=click.Choice(["tokuyoshi", "cosine"]), default=None, help="GL preview: diffuse irradiance form (default: the tier's, cosine for fast, Tokuyoshi otherwise).")
@click.option("--lobes", default=32, show_default=True, type=int, help="GL preview: SG lobes to fit when the layer carries none.")
@click.option("--exposure", default=0.0, show_default=True, type=FINITE, help="Tone mapping exposure in stops (PNG and metrics on display values).")
@click.option("--tonemap", "operator", type=click.Choice(["aces", "reinhard", "clamp"]), default="aces", show_default=True)
@overwrite_option()
@command_options
@allow_path_option
def render(run, baked, output, size, camera_path, time_code, frames, sheet_path, animation_path, fps, reference,
           spp, seed, compare_path, error_map_path, no_occluders, background, quality, supersample, irradiance, lobes,
           exposure, operator, overwrite):
    """Render BAKED (the layer sgbake bake writes, or any sgbake scene) to OUTPUT, at one time
    or over a range of time codes."""
    if spp < 1:
        raise UsageError(f"--spp must be at least 1, got {spp}")
    plan = _frame_plan(output, time_code, frames, sheet_path, animation_path, fps, compare_path,
                       error_map_path, overwrite)
    with run.stage("check"):
        _check_baked(baked)
    with run.stage("read"):
        from sgbake.render.scene_input import load_inputs

        inputs = load_inputs(baked, camera_path)
    if no_occluders:
        inputs = dataclasses.replace(inputs, occluders=[None] * len(inputs.meshes), spheres=None)
    times = [_clamped(run, inputs, t) for t in plan["times"]]
    run.record(timeline=inputs.timeline.to_json() if inputs.timeline is not None else None)
    renderer = (_Reference(run, inputs, spp, seed) if reference
                else _Preview(run, inputs, irradiance, lobes, quality, supersample))
    images, records = [], []
    bar = run.progress(len(times), "frames", unit="frames") if len(times) > 1 else None
    try:
        for t, out, compare_to, heat in zip(times, plan["outputs"], plan["compare"], plan["error_maps"]):
            posed = inputs if t is None else _posed(run, inputs, t)
            image, seconds = renderer.frame(posed, *size)
            image = _with_background(image, posed, background)
            record = {"time": t, "output": str(out), "seconds": seconds}
            _write(run, out, image, exposure, operator, reference, spp, t)
            if compare_to is not None:
                record["metrics"] = _compare(run, image, compare_to, out, heat, exposure, operator)
            records.append(record)
            if plan["keep"]:
                images.append(image)
            if bar is not None:
                bar.update(1, item=f"t={t:g}")
    finally:
        if bar is not None:
            bar.close()
        renderer.release()
    _summaries(run, plan, images, times, exposure, operator)
    run.record(renderer="reference" if reference else "gl", size=list(size), frames=records)
    if not reference:
        run.record(quality=quality)
    if len(records) == 1 and "metrics" in records[0]:
        run.record(metrics=records[0]["metrics"])


#: Texels around the lat-long map the blurred background is area-averaged to (11 degrees each).
BLUR_WIDTH = 32


def _with_background(image, inputs, mode: str):
    """``image`` with the environment drawn where no surface is seen (alpha 0), as viewers show
    it: the world-frame map the renderers light with (its nearest texel along each camera ray),
    or that map area-averaged to :data:`BLUR_WIDTH` texels around (``blur``). Alpha is kept, so
    the metrics still compare covered pixels only."""
    if mode == "none":
        return image
    from sgbake.lighting.environment import resample_latlong
    from sgbake.render.reference import Environment, environment_radiance

    latlong = inputs.environment if mode == "env" else resample_latlong(inputs.environment, BLUR_WIDTH)
    height, width = image.shape[:2]
    _, dirs = inputs.camera.rays(width, height)
    miss = image[..., 3] <= 0.0
    out = np.array(image, copy=True)
    out[miss, :3] = environment_radiance(Environment.from_latlong(latlong), dirs.reshape(height, width, 3)[miss])
    return out


def _check_baked(baked):
    """A baked layer is drawn only when ``sgbake validate``'s own checks pass (without
    pxr.UsdValidation and the stale-input check): a damaged, missing, retyped or out-of-range
    asset or property is an error naming it, not a degraded picture. A scene that is not a baked
    layer has nothing to check here."""
    from sgbake.errors import AssetError
    from sgbake.scene.validate import validate
    from sgbake.usd.layer import read_layer_data

    if not Path(baked).is_file() or not read_layer_data(baked):
        return
    report = validate(baked, usd=False, stale=False)
    if not report.valid:
        raise AssetError(f"{len(report.problems)} problem(s) in the baked data, first: {report.problems[0]} "
                         "(sgbake validate lists them; bake again to repair)", baked)


def _frame_plan(output, time_code, frames, sheet_path, animation_path, fps, compare_path, error_map_path, overwrite):
    """Checked options: the time codes (None: the read time), and per frame the output, the image
    to compare with and the error map; nothing is read before the options are known to be good."""
    from sgbake.render.frames import frame_paths, parse_frames

    if frames is not None and time_code is not None:
        raise UsageError("--time and --frames are exclusive: give one time or a range")
    if frames is None and (sheet_path or animation_path):
        raise UsageError("--contact-sheet and --animation need --frames")
    if fps is not None and not (0.1 <= fps <= 1000.0):
        raise UsageError(f"--fps must be in [0.1, 1000], got {fps}")
    times = parse_frames(frames) if frames is not None else [time_code]
    if frames is None:
        outputs = [Path(output)]
    else:
        outputs = frame_paths(output, times)
    for out in outputs:
        if out.suffix.lower() not in (".exr", ".png"):
            raise UsageError(f"-o must end in .exr or .png, got {out.name!r}")
        check_overwrite(out, overwrite)
    extras = [Path(p) for p in (sheet_path, animation_path) if p]
    for extra in extras:
        check_overwrite(extra, overwrite)
    if compare_path is None:
        compare = [None] * len(times)
    else:
        compare = [Path(compare_path)] if frames is None else frame_paths(compare_path, times, folder_name="frame.####.exr")
    if error_map_path is not None and len(times) > 1:
        raise UsageError("--error-map names one file; with --frames each frame's map goes beside its image")
    heats = [None if c is None else (Path(error_map_path) if error_map_path else o.with_name(o.stem + "-error.png"))
             for c, o in zip(compare, outputs)]
    return {"times": times, "outputs": outputs, "compare": compare, "error_maps": heats,
            "sheet": sheet_path, "animation": animation_path, "fps": fps, "keep": bool(extras)}


def _clamped(run, inputs, time):
    if time is None:
        return None
    if inputs.timeline is None:
        return float(time)
    held, warning = inputs.timeline.clamp(time)
    if warning:
        run.warn(warning)
    return held


def _posed(run, inputs, time):
    from sgbake.render.scene_input import pose_inputs

    with run.stage("pose"):
        return pose_inputs(inputs, time)


def _write(run, out, image, exposure, operator, reference, spp, time):
    from sgbake.render.tonemap import write_image

    with run.stage("write"):
        attributes = {"sgbake:content": "render", "sgbake:renderer": "reference" if reference else "gl",
                      "sgbake:spp": spp if reference else 0}
        if time is not None:
            attributes["sgbake:time"] = float(time)
        out.parent.mkdir(parents=True, exist_ok=True)
        write_image(out, image, exposure, operator, attributes=attributes)
        run.output(out)


def _summaries(run, plan, images, times, exposure, operator):
    """The contact sheet and the animated preview of a frame range."""
    from sgbake.render import frames

    if plan["sheet"]:
        with run.stage("contact-sheet"):
            frames.contact_sheet(images, [f"t = {t:g}" for t in times], plan["sheet"], exposure, operator)
            run.output(plan["sheet"])
    if plan["animation"]:
        with run.stage("animation"):
            fps = plan["fps"] or _stage_fps(run, times, plan["animation"])
            frames.write_animation(images, plan["animation"], fps, exposure=exposure, operator=operator)
            run.output(plan["animation"])


def _stage_fps(run, times, path):
    """The stage's playback rate over the frames' step (``timeCodesPerSecond / step``), held to
    what the animation's format plays (a GIF at most :data:`sgbake.render.frames.GIF_MAX_FPS`)."""
    from sgbake.render.frames import GIF_MAX_FPS

    step = (times[-1] - times[0]) / (len(times) - 1) if len(times) > 1 else 1.0
    per_second = float((run.figures.get("timeline") or {}).get("per_second", 24.0))
    high = GIF_MAX_FPS if str(path).lower().endswith(".gif") else 1000.0
    return max(0.1, min(high, per_second / max(step, 1e-6)))


class _Reference:
    """The Monte Carlo reference of each frame, on the true meshes posed at its time."""

    def __init__(self, run, inputs, spp, seed):
        from sgbake.render.reference import Materials
        from sgbake.render.scene_input import reference_environment

        self.run, self.spp, self.seed = run, spp, seed
        # the dome's own map and each DistantLight as a cone: an independent check of the splat
        self.environment = reference_environment(inputs)
        self.materials = Materials.from_preview_surfaces(inputs.materials)

    def frame(self, inputs, width, height):
        import time

        from sgbake.render.reference import TriangleScene, render_reference

        run = self.run
        t0 = time.perf_counter()
        with run.stage("reference"):
            scene = TriangleScene.from_meshes(inputs.meshes, self.materials)
            bars = []  # the reporter, made once the estimator knows its point-samples

            def progress(total):
                bars.append(run.progress(total, "reference", unit="samples"))
                return bars[-1]

            try:
                image = render_reference(scene, self.environment, inputs.camera, width, height,
                                         spp=self.spp, seed=self.seed, progress=progress)
            finally:
                for bar in bars:
                    bar.close()
            if bars:
                run.record(reference_samples={"done": bars[0].done, "total": bars[0].total})
        return image, time.perf_counter() - t0

    def release(self):
        pass


class _Preview:
    """The GL preview: lighting, BRDF table and renderer made once; per frame only the posed
    meshes, the occluder spheres and the moving prims' frames change."""

    def __init__(self, run, inputs, irradiance, lobes, quality="default", supersample="auto"):
        from sgbake.render.gl import GLRenderer
        from sgbake.render.scene_input import preview_lighting, preview_lut
        from sgbake.render.supersample import auto_factor

        self.run = run
        self.factor = auto_factor(inputs.materials) if supersample == "auto" else int(supersample)
        run.record(supersample=self.factor)
        with run.stage("lighting"):
            self.light = preview_lighting(inputs, lobes, info=run.info)
            if self.light.prefiltered is not None:
                run.record(prefiltered_levels=len(self.light.prefiltered.sharpness))
        with run.stage("brdf"):
            self.lut = preview_lut(inputs, self.light, info=run.info)
        self.assets = {}
        most = max((len(s) for s in inputs.spheres), default=0) if inputs.spheres is not None else 0
        with run.stage("gl"):
            self.gl = GLRenderer(irradiance, max_lobes=len(self.light.sharpness), max_occluders=max(64, most),
                                 quality=quality)

    def frame(self, inputs, width, height):
        import time

        from sgbake.render.scene_input import preview_visibility

        run = self.run
        t0 = time.perf_counter()
        with run.stage("visibility"):
            vis = preview_visibility(inputs, self.assets, info=run.warn)  # once per mesh: the corners are kept
            run.record(visibility=[f is not None for f in vis],
                       visibility_domains=[None if f is None else f.domain for f in vis])
        with run.stage("gl"):
            from sgbake.render.supersample import box_downsample

            k = self.factor
            image, _ = self.gl.render(inputs.meshes, inputs.materials, self.light, self.lut, inputs.camera,
                                      k * width, k * height, visibility=vis, spheres=inputs.spheres)
            image = box_downsample(image, k)
        if inputs.spheres is not None:
            run.record(occluder_spheres=[len(s) for s in inputs.spheres])
        return image, time.perf_counter() - t0

    def release(self):
        self.gl.release()


def _compare(run, image, compare_path, out, heat, exposure, operator) -> dict:
    from sgbake.io.images import read_image
    from sgbake.render.metrics import compare, write_error_map

    with run.stage("compare"):
        other, _ = read_image(compare_path)
        if other.shape[:2] != image.shape[:2]:
            raise UsageError(f"--compare {compare_path} is {other.shape[1]}x{other.shape[0]}, "
                             f"the render is {image.shape[1]}x{image.shape[0]}")
        if other.shape[2] == 3:
            other = np.concatenate([other, np.ones(other.shape[:2] + (1,), np.float32)], axis=2)
        metrics = compare(image, other[..., :4], exposure, operator)
        write_error_map(heat, image, other[..., :4])
        run.output(heat)
    run.info(f"{out.name}: relative RMSE {metrics['relative_rmse']:.4f}  relMSE {metrics['relmse']:.5f}  "
             f"SSIM {metrics['ssim']:.4f}" + (f"  FLIP {metrics['flip']:.4f}" if "flip" in metrics else ""))
    return metrics
