"""Textured, multi-material test scenes: procedural textures written by the test (OpenImageIO),
UsdPreviewSurface networks written with plain pxr (UsdUVTexture, UsdPrimvarReader_float2,
UsdTransform2d) and per-face materials through GeomSubsets. Shared by the scene and render tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np


#: A bake of the material scenes that takes seconds: every stage runs, at the smallest sizes.
TINY_CLI = ["--lobes", "8", "--base-size", "16", "--brdf-resolution", "4x4", "--brdf-lobes", "2",
            "--ssdf-resolution", "4", "--visibility", "vertex"]


def sgbake(*args):
    """``sgbake ARGS`` in process (click's runner); an exception other than an exit is raised."""
    from click.testing import CliRunner

    from sgbake.cli import cli

    res = CliRunner().invoke(cli, [str(a) for a in args], prog_name="sgbake")
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise res.exception
    return res


def write_png(path: Path, pixels, bits: str = "uint8") -> Path:
    """``pixels`` (H, W, C) in [0, 1] as a PNG stored as given (alpha unassociated)."""
    import OpenImageIO as oiio

    pixels = np.asarray(pixels, np.float32)
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, bits)
    spec.attribute("oiio:UnassociatedAlpha", 1)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(pixels), oiio.geterror()
    out.close()
    return path


def checker(size: int = 8, cells: int = 4, low=0.1, high=0.9, channels: int = 3):
    """A ``cells`` x ``cells`` checkerboard of ``size`` texels a side (top-left cell ``high``)."""
    i, j = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    on = ((i * cells // size + j * cells // size) % 2 == 0)
    return np.repeat(np.where(on, high, low)[..., None], channels, axis=2).astype(np.float32)


def texture_node(stage, material, name: str, file: str, *, output="rgb", colorspace=None, wrap="repeat",
                 st_name="st", transform=None, scale=None, bias=None):
    """A UsdUVTexture under ``material`` reading ``file`` through a primvar reader (and a
    UsdTransform2d ``(scale, rotation, translation)``); returns its output ``output``."""
    from pxr import Sdf, UsdShade

    path = material.GetPath()
    reader = UsdShade.Shader.Define(stage, path.AppendChild(f"{name}Reader"))
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set(st_name)
    st = reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    if transform is not None:
        node = UsdShade.Shader.Define(stage, path.AppendChild(f"{name}Transform"))
        node.CreateIdAttr("UsdTransform2d")
        node.CreateInput("in", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
        node.CreateInput("scale", Sdf.ValueTypeNames.Float2).Set(transform[0])
        node.CreateInput("rotation", Sdf.ValueTypeNames.Float).Set(transform[1])
        node.CreateInput("translation", Sdf.ValueTypeNames.Float2).Set(transform[2])
        st = node.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    tex = UsdShade.Shader.Define(stage, path.AppendChild(name))
    tex.CreateIdAttr("UsdUVTexture")
    tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(file)
    tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
    tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set(wrap)
    tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set(wrap)
    if colorspace:
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(colorspace)
    if scale is not None:
        tex.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(tuple(scale))
    if bias is not None:
        tex.CreateInput("bias", Sdf.ValueTypeNames.Float4).Set(tuple(bias))
    kind = Sdf.ValueTypeNames.Float3 if output == "rgb" else Sdf.ValueTypeNames.Float
    return tex.CreateOutput(output, kind)


def preview_material(stage, path: str, **constants):
    """A Material with a UsdPreviewSurface; ``constants`` are its constant inputs."""
    from pxr import Sdf, UsdShade

    material = UsdShade.Material.Define(stage, path)
    surface = UsdShade.Shader.Define(stage, f"{path}/Surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    for name, value in constants.items():
        kind = (Sdf.ValueTypeNames.Color3f if isinstance(value, tuple) else
                Sdf.ValueTypeNames.Int if isinstance(value, int) and not isinstance(value, bool) and name == "useSpecularWorkflow"
                else Sdf.ValueTypeNames.Float)
        surface.CreateInput(name, kind).Set(value)
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    return material, surface


def connect(surface, name: str, output):
    from pxr import Sdf

    kind = (Sdf.ValueTypeNames.Color3f if name in ("diffuseColor", "specularColor") else
            Sdf.ValueTypeNames.Normal3f if name == "normal" else Sdf.ValueTypeNames.Float)
    surface.CreateInput(name, kind).ConnectToSource(output)


def write_textured_scene(out: Path, *, texture="checker.png", roughness_texture=None, map_width: int = 32,
                         cells: int = 4, inverse: bool = False, divisions: int = 8) -> Path:
    """A floor (``divisions``^2 quads) whose left half is a checker-textured diffuse material and
    whose right half (a GeomSubset) is a constant red one, under a sky map and a camera looking
    down at it. The checker material is diffuse; ``roughness_texture`` (a file name) also drives
    its roughness and makes it specular (F0 0.04). ``inverse`` writes the checker's inverse (1 - texel)."""
    from pxr import Sdf, Usd, UsdGeom, UsdShade

    from sgbake.io.images import write_exr
    from sgbake.scene import procedural as proc
    from sgbake.scene.compose import MaterialSpec, MeshPart, write_scene

    out.mkdir(parents=True, exist_ok=True)
    write_exr(out / "sky.exr", proc.sky_map(map_width, map_width // 2))
    pixels = checker(16, cells)
    write_png(out / texture, 1.0 - pixels if inverse else pixels)
    floor = proc.plane(2.0, divisions, name="Floor")
    scene = write_scene(out / "scene.usda", env=out / "sky.exr",
                        parts=[MeshPart("Floor", floor, material=0)],
                        materials=[MaterialSpec("diffuse", color=(0.5, 0.5, 0.5), name="Grey")],
                        camera=((0.0, 2.2, 0.01), (0.0, 0.0, 0.0)), aspect=1.0, fov_y_degrees=50.0)
    stage = Usd.Stage.Open(str(scene))
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    looks = mesh.GetPath().GetParentPath().AppendChild("TexLooks")
    # diffuse (specular workflow, specularColor black) unless a roughness texture makes it specular:
    # an unbaked preview has no chain, so a specular material would differ from the reference by
    # its missing specular term
    checkered, surface = preview_material(stage, str(looks.AppendChild("Checker")), useSpecularWorkflow=1)
    connect(surface, "diffuseColor", texture_node(stage, checkered, "Albedo", f"./{texture}"))
    if roughness_texture is not None:
        surface.CreateInput("specularColor", Sdf.ValueTypeNames.Color3f).Set((0.04, 0.04, 0.04))
        connect(surface, "roughness", texture_node(stage, checkered, "Rough", f"./{roughness_texture}",
                                                   output="r", colorspace="raw"))
    red, _ = preview_material(stage, str(looks.AppendChild("Red")), diffuseColor=(0.7, 0.1, 0.1),
                              useSpecularWorkflow=1)
    counts = np.asarray(UsdGeom.Mesh(mesh).GetFaceVertexCountsAttr().Get())
    points = np.asarray(UsdGeom.Mesh(mesh).GetPointsAttr().Get())
    indices = np.asarray(UsdGeom.Mesh(mesh).GetFaceVertexIndicesAttr().Get())
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    centre_x = np.array([points[indices[s:s + c]][:, 0].mean() for s, c in zip(starts, counts)])
    binding = UsdShade.MaterialBindingAPI.Apply(mesh)
    for material, faces, name in ((checkered, np.flatnonzero(centre_x < 0), "left"),
                                  (red, np.flatnonzero(centre_x >= 0), "right")):
        subset = binding.CreateMaterialBindSubset(name, faces.astype(np.int32).tolist())
        UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(material)
    stage.GetRootLayer().Save()
    return scene
