"""Procedural example scenes (``sgbake example NAME -o DIR``), written entirely by sgbake's code.

Each example writes ``DIR/scene.usda`` and the environment map it references (``DIR/*.exr``).
``detail`` scales the tessellation and the map size (1 = the documented scene; tests use less).
"""

from __future__ import annotations

from pathlib import Path

from sgbake.errors import UsageError, check_range
from sgbake.io.atomic import atomic_path
from sgbake.io.images import write_exr
from sgbake.scene import animated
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


#: The dynamic example's sun: 60 degrees above the horizon, so the orbiter's shadow is a short,
#: clear ellipse (0.70 x 0.81 m) 0.92 m from the point under it (its height 1.6 m / tan 60 deg).
DYNAMIC_SUN = (0.35, 0.8, 0.3)
#: The orbiter: a 0.35 m sphere whose centre circles +Y at 1.5 m from the axis and 1.6 m up.
ORBIT_RADIUS, ORBIT_HEIGHT, ORBITER_RADIUS = 1.5, 1.6, 0.35
#: The static block: 0.7 m a side, centred under the point where the sun's ray through the
#: orbiter's centre meets the plane y = 0.7 at half a turn (frame 25), so the shadow crosses its top.
BLOCK_SIZE, BLOCK_CENTRE = 0.7, (-1.9, -0.35)


def _dynamic(out: Path, detail: float):
    w, h = _map_size(detail)
    write_exr(out / "sky.exr", proc.sky_map(w, h, sun_direction=DYNAMIC_SUN),
              {"sgbake:content": "environment", "sgbake:generator": "sgbake.scene.procedural.sky_map"})
    materials = [MaterialSpec("diffuse", color=(0.5, 0.5, 0.5), name="Ground"),
                 MaterialSpec("diffuse", color=(0.2, 0.4, 0.7), name="Paint"),
                 MaterialSpec("ggx", color=(0.95, 0.64, 0.54), roughness=0.3, metallic=1.0, name="Copper"),
                 MaterialSpec("diffuse", color=(0.7, 0.3, 0.2), name="Clay")]
    half = 0.5 * BLOCK_SIZE
    arm = animated.Arm()
    parts = [# the moving shadow is 0.7-0.8 m across: 48 cells a side (0.125 m) put six floor
             # vertices across it (the static examples' 32 would put four)
             MeshPart("Floor", proc.plane(6.0, _n(48, detail)), material=0),
             # the block's faces are tessellated too, so the orbiter's shadow on its top has
             # vertices to land on (8 x 8 cells of 0.09 m per face)
             MeshPart("Block", proc.box_between((-half, 0.0, -half), (half, BLOCK_SIZE, half), _n(8, detail, 2),
                                                name="Block"), material=1,
                      translate=(BLOCK_CENTRE[0], 0.0, BLOCK_CENTRE[1])),
             MeshPart("Orbiter", proc.uv_sphere(ORBITER_RADIUS, _n(16, detail), _n(32, detail)), material=2,
                      translate=(ORBIT_RADIUS, ORBIT_HEIGHT, 0.0)),
             # rings along the whole capsule (1.24 m): 32 at detail 1, 4 cm apart, so it bends smoothly
             MeshPart("Arm", arm.mesh(proc.uv_sphere(1.0, _n(32, detail, 8), _n(24, detail, 8))), material=3)]
    with atomic_path(out / "scene.usda") as tmp:
        write_scene(tmp, env=out / "sky.exr", parts=parts, materials=materials,
                    camera=((0.7, 3.3, 4.8), (-0.1, 0.6, -0.5)))
        animated.animate(tmp, animated.Orbit(), arm)
    return out / "scene.usda"


#: name -> (builder, one-line description)
EXAMPLES = {
    "spheres": (_spheres, "a roughness ramp of five GGX spheres on a plane under a procedural sky with a sun"),
    "studio": (_studio, "a self-occluding gold torus on a floor under procedural studio softboxes"),
    "diffuse": (_diffuse, "diffuse-only objects on a plane under a sky (no specular stages)"),
    "dynamic": (_dynamic, "an orbiting copper sphere whose shadow sweeps a floor and a block, and a skinned "
                          "arm bending (48 frames of USD time samples and UsdSkel)"),
}


def build_example(name: str, out_dir, *, detail: float = 1.0) -> Path:
    """Write example ``name`` into ``out_dir``; returns the path of ``scene.usda``."""
    if name not in EXAMPLES:
        raise UsageError(f"unknown example {name!r}; expected one of {', '.join(EXAMPLES)}")
    check_range("detail", detail, 0.05, 8.0)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return EXAMPLES[name][0](out, float(detail))
