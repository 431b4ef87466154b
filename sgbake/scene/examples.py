"""Procedural example scenes (``sgbake example NAME -o DIR``), written entirely by sgbake's code.

Each example writes ``DIR/scene.usda`` and the environment map it references (``DIR/*.exr``).
``detail`` scales the tessellation and the map size (1 = the documented scene; tests use less).
"""

from __future__ import annotations

from pathlib import Path

from sgbake.errors import UsageError, check_range
from sgbake.io.images import write_exr
from sgbake.scene import procedural as proc
from sgbake.scene.compose import MaterialSpec, MeshPart, write_scene


def _map_size(detail: float):
    width = max(32, int(round(256 * detail / 16)) * 16)
    return width, width // 2


def _n(base: int, detail: float, low: int = 4) -> int:
    return max(low, int(round(base * detail)))


def _spheres(out: Path, detail: float):
    w, h = _map_size(detail)
    write_exr(out / "sky.exr", proc.sky_map(w, h), {"sgbake:content": "environment",
                                                     "sgbake:generator": "sgbake.scene.procedural.sky_map"})
    roughness = (0.05, 0.25, 0.45, 0.7, 0.95)
    colours = ((0.8, 0.1, 0.1), (0.8, 0.5, 0.1), (0.2, 0.7, 0.2), (0.1, 0.4, 0.8), (0.6, 0.2, 0.7))
    materials = [MaterialSpec("ggx", color=c, roughness=r, f0=(0.04, 0.04, 0.04), name=f"Rough{int(r * 100):02d}")
                 for r, c in zip(roughness, colours)]
    materials.append(MaterialSpec("diffuse", color=(0.5, 0.5, 0.5), name="Ground"))
    parts = [MeshPart(f"Sphere{i}", proc.uv_sphere(0.5, _n(16, detail), _n(32, detail), name=f"Sphere{i}"),
                      material=i, translate=(-2.4 + 1.2 * i, 0.5, 0.0)) for i in range(5)]
    parts.append(MeshPart("Ground", proc.plane(8.0, _n(24, detail)), material=5))
    return write_scene(out / "scene.usda", env=out / "sky.exr", parts=parts, materials=materials,
                       camera=((0.0, 2.4, 8.8), (0.0, 0.4, 0.0)))


def _studio(out: Path, detail: float):
    w, h = _map_size(detail)
    write_exr(out / "studio.exr", proc.studio_map(w, h), {"sgbake:content": "environment",
                                                           "sgbake:generator": "sgbake.scene.procedural.studio_map"})
    materials = [MaterialSpec("ggx", color=(1.0, 0.78, 0.34), roughness=0.3, metallic=1.0, name="Gold"),
                 MaterialSpec("diffuse", color=(0.6, 0.6, 0.6), name="Floor")]
    parts = [MeshPart("Torus", proc.torus(1.0, 0.4, _n(32, detail), _n(16, detail)), material=0,
                      translate=(0.0, 0.4, 0.0)),
             # vertex-domain visibility interpolates across the floor's cells: 32 a side keep the
             # floor within 1.9 % of the reference (16 a side: 2.9 %)
             MeshPart("Floor", proc.plane(6.0, _n(32, detail)), material=1)]
    return write_scene(out / "scene.usda", env=out / "studio.exr", parts=parts, materials=materials,
                       dome_rotation=30.0, camera=((0.0, 2.6, 5.4), (0.0, 0.3, 0.0)))


def _diffuse(out: Path, detail: float):
    w, h = _map_size(detail)
    write_exr(out / "sky.exr", proc.sky_map(w, h, sun_direction=(-0.4, 0.5, 0.6)),
              {"sgbake:content": "environment", "sgbake:generator": "sgbake.scene.procedural.sky_map"})
    materials = [MaterialSpec("diffuse", color=(0.7, 0.3, 0.2), name="Clay"),
                 MaterialSpec("diffuse", color=(0.2, 0.4, 0.7), name="Paint"),
                 MaterialSpec("diffuse", color=(0.5, 0.5, 0.5), name="Ground")]
    parts = [MeshPart("Sphere", proc.uv_sphere(0.6, _n(16, detail), _n(32, detail)), material=0,
                      translate=(-0.8, 0.6, 0.0)),
             MeshPart("Box", proc.box((0.9, 0.9, 0.9)), material=1, translate=(0.8, 0.45, -0.2)),
             # 32 cells a side, so vertex-domain shadows have vertices to land on (16: 11.3 %
             # diffuse error against the reference, 32: 8.7 %, both with the vertex domain)
             MeshPart("Ground", proc.plane(6.0, _n(32, detail)), material=2)]
    return write_scene(out / "scene.usda", env=out / "sky.exr", parts=parts, materials=materials,
                       camera=((0.4, 1.9, 4.4), (0.0, 0.45, 0.0)))


#: name -> (builder, one-line description)
EXAMPLES = {
    "spheres": (_spheres, "a roughness ramp of five GGX spheres on a plane under a procedural sky with a sun"),
    "studio": (_studio, "a self-occluding gold torus on a floor under procedural studio softboxes"),
    "diffuse": (_diffuse, "diffuse-only objects on a plane under a sky (no specular stages)"),
}


def build_example(name: str, out_dir, *, detail: float = 1.0) -> Path:
    """Write example ``name`` into ``out_dir``; returns the path of ``scene.usda``."""
    if name not in EXAMPLES:
        raise UsageError(f"unknown example {name!r}; expected one of {', '.join(EXAMPLES)}")
    check_range("detail", detail, 0.05, 8.0)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return EXAMPLES[name][0](out, float(detail))
