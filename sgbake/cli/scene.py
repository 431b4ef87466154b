"""``sgbake scene``: compose a USD scene from an environment map, meshes and material specs."""

from __future__ import annotations

from pathlib import Path

import click

from sgbake.cli.options import (FINITE, allow_path_option, check_overwrite, command_options, output_option,
                                overwrite_option)
from sgbake.errors import UsageError


@click.command()
@click.option("--env", required=True, type=click.Path(), help="Lat-long environment map (.exr/.hdr).")
@click.option("--mesh", "meshes", multiple=True, required=True, type=click.Path(),
              help="A mesh file (OBJ, PLY, STL, USD ...); repeatable.")
@click.option("--material", "materials", multiple=True,
              help="MODEL:key=value,... e.g. ggx:roughness=0.3,f0=0.04 or diffuse:color=0.8,0.2,0.1. "
                   "Once for every mesh, or once per mesh in order. Default diffuse:color=0.8.")
@click.option("--dynamic", "dynamic_meshes", multiple=True, type=click.Path(),
              help="A mesh file that moves (repeatable): added like --mesh, after them, and marked "
                   "sgbake:dynamic so the bake gives it occluder spheres.")
@click.option("--rotate", type=FINITE, default=0.0, show_default=True, help="Dome rotation about +Y, degrees.")
@click.option("--fov", type=FINITE, default=35.0, show_default=True, help="Camera vertical field of view, degrees.")
@click.option("--localize/--no-localize", default=True, show_default=True,
              help="Copy an env map that lies outside SCENE.usda's folder into it, so the folder holds all "
                   "the scene reads (--no-localize: name it where it is; a bake then needs --allow-path).")
@output_option("SCENE.usda to write.", dir_okay=False)
@overwrite_option()
@command_options
@allow_path_option
def scene(run, env, meshes, materials, dynamic_meshes, rotate, fov, output, overwrite, localize):
    """Compose a scene from loose files: one command from an env map and meshes to SCENE.usda."""
    from sgbake.errors import check_range
    from sgbake.io.meshes import clean_mesh, load_mesh
    from sgbake.lighting.environment import load_environment
    from sgbake.scene.compose import MaterialSpec, MeshPart, parse_material, write_scene

    check_overwrite(output, overwrite)
    check_range("--fov", fov, 1.0, 170.0)
    specs = [parse_material(m) for m in materials] or [MaterialSpec("diffuse")]
    files = [(p, False) for p in meshes] + [(p, True) for p in dynamic_meshes]
    if len(specs) not in (1, len(files)):
        raise UsageError(f"give --material once or once per mesh (--mesh, then --dynamic: {len(files)}), "
                         f"got {len(specs)}")
    with run.stage("load"):
        load_environment(env)  # the map is checked as the bake will read it (size, layout, values)
        parts = []
        for i, (path, dynamic) in enumerate(files):
            mesh = load_mesh(path)
            clean_mesh(mesh)  # refuses a mesh whose faces are all degenerate now, not at bake time
            parts.append(MeshPart(Path(path).stem, mesh, material=i if len(specs) > 1 else 0, dynamic=dynamic))
    for i, spec in enumerate(specs):
        spec.name = spec.name or (parts[i].name + "_material" if len(specs) > 1 else "Material")
    if not materials:  # an OBJ's own mtllib / usemtl materials, textures copied in with --localize
        from sgbake.scene.obj_materials import adopt_obj_materials

        for note in adopt_obj_materials(parts, [f for f, _ in files], specs, Path(output).parent, localize):
            run.warn(note)
    with run.stage("write"):
        if localize:  # docs/relocation.md: a bake reads assets inside the scene's folder by default
            from sgbake.usd.relocate import localize_file

            env = localize_file(env, Path(output).parent)
        out = write_scene(output, env=env, parts=parts, materials=specs, dome_rotation=rotate,
                          fov_y_degrees=fov)
    run.output(out)
    run.record(meshes=len(parts), dynamic=sum(p.dynamic for p in parts), materials=len(specs),
               triangles=int(sum(p.mesh.face_count for p in parts)))
    run.info(f"wrote {out}")
