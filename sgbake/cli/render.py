"""``sgbake render``: preview a baked scene through the GLSL runtime, or render the Monte Carlo
reference, and compare two renders."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from sgbake.cli.options import check_overwrite, command_options, output_option, overwrite_option, size_option
from sgbake.errors import UsageError


@click.command()
@click.argument("baked", type=click.Path())
@output_option("Image to write (.exr linear RGBA, .png tone mapped).", dir_okay=False)
@size_option("--size", (256, 256), "Image size WxH (N alone: NxN).")
@click.option("--camera", "camera_path", default=None, help="Camera prim path (default: the scene's first camera, else a framing camera).")
@click.option("--reference", is_flag=True, help="Monte Carlo reference of eq. (13) on the CPU instead of the GL preview.")
@click.option("--spp", default=64, show_default=True, type=int, help="Reference: samples per pixel (two shadow rays each).")
@click.option("--seed", default=0, show_default=True, type=int, help="Reference: random seed.")
@click.option("--compare", "compare_path", default=None, type=click.Path(), help="Compare with this EXR (the reference): print metrics and write an error map.")
@click.option("--error-map", "error_map_path", default=None, type=click.Path(), help="Heat map PNG (default: OUTPUT with -error.png).")
@click.option("--irradiance", type=click.Choice(["tokuyoshi", "cosine"]), default="tokuyoshi", show_default=True, help="GL preview: diffuse irradiance form.")
@click.option("--lobes", default=32, show_default=True, type=int, help="GL preview: SG lobes to fit when the layer carries none.")
@click.option("--exposure", default=0.0, show_default=True, type=float, help="Tone mapping exposure in stops (PNG and metrics on display values).")
@click.option("--tonemap", "operator", type=click.Choice(["aces", "reinhard", "clamp"]), default="aces", show_default=True)
@overwrite_option()
@command_options
def render(run, baked, output, size, camera_path, reference, spp, seed, compare_path, error_map_path,
           irradiance, lobes, exposure, operator, overwrite):
    """Render BAKED (the layer sgbake bake writes, or any sgbake scene) to OUTPUT."""
    from sgbake.render.tonemap import write_image

    width, height = size
    out = Path(output)
    if out.suffix.lower() not in (".exr", ".png"):
        raise UsageError(f"-o must end in .exr or .png, got {out.name!r}")
    check_overwrite(out, overwrite)
    if spp < 1:
        raise UsageError(f"--spp must be at least 1, got {spp}")
    with run.stage("read"):
        from sgbake.render.scene_input import load_inputs

        inputs = load_inputs(baked, camera_path)
    if reference:
        image = _reference(run, inputs, width, height, spp, seed)
    else:
        image = _preview(run, inputs, width, height, irradiance, lobes)
    with run.stage("write"):
        write_image(out, image, exposure, operator,
                    attributes={"sgbake:content": "render", "sgbake:renderer": "reference" if reference else "gl",
                                "sgbake:spp": spp if reference else 0})
        run.output(out)
    run.record(renderer="reference" if reference else "gl", size=[width, height])
    if compare_path is not None:
        _compare(run, image, compare_path, out, error_map_path, exposure, operator)


def _reference(run, inputs, width, height, spp, seed):
    from sgbake.render.reference import Environment, Materials, TriangleScene, render_reference

    with run.stage("reference"):
        scene = TriangleScene.from_meshes(inputs.meshes, Materials.from_preview_surfaces(inputs.materials))
        bars = []  # the reporter, made once the estimator knows its point-samples

        def progress(total):
            bars.append(run.progress(total, "reference", unit="samples"))
            return bars[-1]

        try:
            image = render_reference(scene, Environment.from_latlong(inputs.environment), inputs.camera,
                                     width, height, spp=spp, seed=seed, progress=progress)
        finally:
            for bar in bars:
                bar.close()
        if bars:
            run.record(reference_samples={"done": bars[0].done, "total": bars[0].total})
    return image


def _preview(run, inputs, width, height, irradiance, lobes):
    from sgbake.render.gl import GLRenderer
    from sgbake.render.scene_input import preview_lighting, preview_lut, preview_visibility

    with run.stage("lighting"):
        light = preview_lighting(inputs, lobes, info=run.info)
        if light.prefiltered is not None:
            run.record(prefiltered_levels=len(light.prefiltered.sharpness))
    with run.stage("brdf"):
        lut = preview_lut(inputs, light, info=run.info)
    with run.stage("visibility"):
        vis = preview_visibility(inputs)
        run.record(visibility=[f is not None for f in vis],
                   visibility_domains=[None if f is None else f.domain for f in vis])
    with run.stage("gl"):
        most = max((len(s) for s in inputs.spheres), default=0) if inputs.spheres is not None else 0
        gl = GLRenderer(irradiance, max_lobes=len(light.sharpness), max_occluders=max(64, most))
        try:
            image, _ = gl.render(inputs.meshes, inputs.materials, light, lut, inputs.camera, width, height,
                                 visibility=vis, spheres=inputs.spheres)
        finally:
            gl.release()
    if inputs.spheres is not None:
        run.record(occluder_spheres=[len(s) for s in inputs.spheres])
    return image


def _compare(run, image, compare_path, out, error_map_path, exposure, operator):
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
        heat = Path(error_map_path) if error_map_path else out.with_name(out.stem + "-error.png")
        write_error_map(heat, image, other[..., :4])
        run.output(heat)
    run.record(metrics=metrics)
    run.info("relative RMSE {relative_rmse:.4f}  relMSE {relmse:.5f}  SSIM {ssim:.4f}".format(**metrics)
             + (f"  FLIP {metrics['flip']:.4f}" if "flip" in metrics else ""))
