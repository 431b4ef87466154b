"""``sgbake view``: a static WebGL2 page that draws a bake from its engine manifest alone.

:func:`write_viewer` writes, into one folder that any static web server can serve:

* ``index.html``, ``viewer.js``, ``ktx2.js`` (package data, ``sgbake/view/static/``): the page;
* ``bake/``: the manifest ``<scene>.sgbake.json`` and every KTX2 file it names, at the same
  relative paths (hard links where the file system allows, else copies);
* ``shaders/sgbake.vert``, ``shaders/sgbake.frag``: the runtime's example shaders bundled for
  GLSL ES 3.00 (:func:`sgbake.glsl.bundle.bundle`) with the defines ``sgbake render`` compiles
  its preview with (quality tier, ``SGBAKE_LIGHTING_MAX_LOBES``, the SSDF domains of the scene);
* ``geometry/<k>.bin`` and ``view.json``: what the manifest leaves in the USD scene, the meshes'
  corners and the start camera (:mod:`sgbake.view.geometry`), each mesh's occluder spheres posed
  at the scene's read time (the manifest's own-frame spheres through the stage's transforms and
  joints), and the std140 offsets of the example shaders' two blocks.

The page reads the lighting, BRDF tables, materials, SSDF atlases and bindings from the manifest
and the KTX2 files only (docs/viewer.md).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from sgbake.errors import InputError

#: The page's own files, shipped as package data beside this module.
STATIC_FILES = ("index.html", "viewer.js", "ktx2.js")
#: The format of ``view.json`` (docs/viewer.md).
VIEW_FORMAT = "sgbake-view"
VIEW_VERSION = 1


def manifest_path(baked) -> Path:
    """The manifest of a bake folder (one ``*.sgbake.json`` in it), of a baked layer, or the
    manifest itself; :class:`InputError` when there is none (the loader's own lookup)."""
    from sgbake.runtime.loader import find_manifest

    return find_manifest(baked)


def read_manifest(path: Path) -> dict:
    """The manifest's JSON, checked to be version 1 with a light."""
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the manifest: {exc}", path) from None
    if not isinstance(manifest, dict) or manifest.get("manifestVersion") != 1:
        version = manifest.get("manifestVersion") if isinstance(manifest, dict) else None
        raise InputError(f"manifest version {version!r}, this viewer knows 1", path)
    if manifest.get("lighting") is None:
        raise InputError("the manifest has no lighting to draw with", path)
    return manifest


def texture_files(manifest: dict) -> list:
    """Every file the manifest names (relative paths, ``/`` separators), each once."""
    files = []
    chain = manifest["lighting"].get("prefiltered")
    if chain:
        files.append(chain["texture"]["file"])
    files += [t["file"] for t in manifest["brdf"]["textures"]]
    for mesh in manifest["meshes"]:
        vis = mesh["visibility"]
        for entry in (vis, vis.get("sceneVolume") or {}):
            if "atlas" in entry:
                files.append(entry["atlas"]["file"])
    return list(dict.fromkeys(files))


def _publish(source: Path, target: Path):
    """``target`` as a hard link to ``source`` (a copy across file systems), made under a
    temporary name and renamed into place."""
    from sgbake.io.atomic import atomic_path

    if target.exists() and os.path.samefile(source, target):
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as tmp:
        tmp.unlink()  # the link takes the temporary name itself
        try:
            os.link(source, tmp)
        except OSError:
            import shutil

            shutil.copyfile(source, tmp)


def copy_bake(manifest_file: Path, manifest: dict, out: Path) -> list:
    """The manifest and its files under ``out/bake/``; returns the paths written."""
    root = manifest_file.parent
    written = []
    for name in texture_files(manifest):
        source = root / name
        if not source.is_file() or Path(name).is_absolute() or ".." in Path(name).parts:
            raise InputError(f"the manifest names {name!r}, which is not a file inside the bake", manifest_file)
        _publish(source, out / "bake" / name)
        written.append(out / "bake" / name)
    _publish(manifest_file, out / "bake" / manifest_file.name)
    written.append(out / "bake" / manifest_file.name)
    return written


def shader_defines(manifest: dict) -> dict:
    """The defines of ``sgbake render``'s preview program for this bake's scene: the default
    quality tier, ``SGBAKE_LIGHTING_MAX_LOBES`` for the light's lobes, one SSDF option per domain."""
    from sgbake.render.gl import QUALITY_DEFINES, SSDF_DEFINES, block_lobes

    domains = {m["visibility"]["domain"] for m in manifest["meshes"]} - {"none"}
    if any("sceneVolume" in m["visibility"] for m in manifest["meshes"]):
        domains.add("volume")
    defines = {QUALITY_DEFINES["default"]: 1,
               "SGBAKE_LIGHTING_MAX_LOBES": block_lobes(manifest["lighting"]["lobes"]["count"])}
    defines.update({SSDF_DEFINES[d]: 1 for d in sorted(domains) if d in SSDF_DEFINES})
    counts = [len(m["occluders"]["spheres"]) if "occluders" in m else 0 for m in manifest["meshes"]]
    if any(counts):  # each mesh sees every other mesh's spheres, as sgbake render's program holds them
        from sgbake.render.gl import MAX_OCCLUDERS

        defines.update(SGBAKE_SHADE_OCCLUDERS=1, SGBAKE_OCCLUDERS_MAX=max(MAX_OCCLUDERS, sum(counts) - min(counts)))
    return defines


def write_shaders(defines: dict, out: Path) -> dict:
    """The ES 3.00 bundles of the example shaders; returns their paths relative to ``out``."""
    from sgbake.glsl.bundle import bundle
    from sgbake.io.atomic import write_text

    options = {k: v for k, v in defines.items() if k.startswith("SGBAKE_EXAMPLE_")}
    vertex = bundle("examples/sgbake_example.vert", "es300", defines=options)
    fragment = bundle("examples/sgbake_example.frag", "es300", defines=defines)
    (out / "shaders").mkdir(parents=True, exist_ok=True)
    write_text(out / "shaders" / "sgbake.vert", vertex)
    write_text(out / "shaders" / "sgbake.frag", fragment)
    return {"vertex": "shaders/sgbake.vert", "fragment": "shaders/sgbake.frag"}


def block_layouts() -> dict:
    """The std140 members of the example shaders' blocks: name -> ``[offset, type, components]``."""
    from sgbake.glsl.layout import EXAMPLE_DRAW_LAYOUT, EXAMPLE_DRAW_SIZE, EXAMPLE_VIEW_LAYOUT, EXAMPLE_VIEW_SIZE

    def members(layout):
        return {name: [offset, "int32" if dtype.__name__.startswith("int") else "float32", count]
                for name, (offset, dtype, count) in layout.items()}

    return {"EXAMPLE_VIEW": {"size": EXAMPLE_VIEW_SIZE, "members": members(EXAMPLE_VIEW_LAYOUT)},
            "EXAMPLE_DRAW": {"size": EXAMPLE_DRAW_SIZE, "members": members(EXAMPLE_DRAW_LAYOUT)}}


def posed_occluders(manifest: dict, stage, scene) -> dict:
    """Per mesh prim, the world-space occluder spheres ``(M, 4)`` of every OTHER mesh, posed at
    the scene's read time: the manifest's spheres (in each prim's own frame) through the prim's
    transform, or through its joints for a skinned prim, as ``sgbake render`` poses them
    (:func:`sgbake.render.scene_input.occluder_sources`, :func:`~sgbake.render.scene_input.posed_spheres`);
    empty when the bake has none."""
    from sgbake.render.scene_input import occluder_sources, posed_spheres

    sources = occluder_sources(manifest, scene.meshes)
    posed = posed_spheres(stage, scene.meshes, sources, scene.time)
    if posed is None:
        return {}
    return {item.path: spheres for item, spheres in zip(scene.meshes, posed)}


def write_geometry(layer: Path, out: Path, manifest: dict) -> tuple:
    """The meshes' files and the camera of the baked ``layer``; returns ``(mesh entries, camera,
    time)``, the time code they are posed at (None: a still scene). Each entry carries the
    occluder spheres that mesh is shaded with (:func:`posed_occluders`)."""
    from sgbake.io.atomic import write_bytes
    from sgbake.scene.read import read_scene
    from sgbake.usd.layer import open_stage
    from sgbake.view.geometry import view_camera, view_meshes

    stage = open_stage(layer)
    scene = read_scene(layer, stage=stage)
    meshes = view_meshes(scene, stage, manifest)
    if not meshes:
        raise InputError("the scene has no meshes to draw", layer)
    occluders = posed_occluders(manifest, stage, scene)
    (out / "geometry").mkdir(parents=True, exist_ok=True)
    entries = []
    for k, mesh in enumerate(meshes):
        name = f"geometry/{k}.bin"
        write_bytes(out / name, mesh.to_bytes())
        entries.append({"prim": mesh.prim, "material": mesh.material, "file": name,
                        "corners": len(mesh.corners["position"]), "attributes": mesh.layout(),
                        "lightmap": mesh.has_lightmap,
                        "ssdfFrame": [[float(x) for x in row] for row in mesh.frame],
                        "occluders": [[float(x) for x in row] for row in occluders.get(mesh.path, [])]})
    return entries, view_camera(scene, meshes), scene.time


def write_static(out: Path) -> list:
    """The page's own files (package data) into ``out``."""
    from importlib import resources

    from sgbake.io.atomic import write_text

    static = resources.files("sgbake.view") / "static"
    written = []
    for name in STATIC_FILES:
        write_text(out / name, (static / name).read_text(encoding="utf-8"))
        written.append(out / name)
    return written


def write_viewer(baked, output) -> dict:
    """Write the viewer page of ``baked`` (a bake folder, its layer or its manifest) into the
    folder ``output`` (module docstring). Returns ``{"files": [...], "meshes": n, "defines": {...}}``;
    :class:`InputError` for a folder without a manifest, a manifest of another version, a file
    it names that is missing, or a layer without meshes."""
    from sgbake.io.atomic import write_text

    out = Path(output)
    source = manifest_path(baked)
    manifest = read_manifest(source)
    layer = source.parent / manifest["layer"]
    if not layer.is_file():
        raise InputError("the manifest's layer is missing", layer)
    out.mkdir(parents=True, exist_ok=True)
    files = copy_bake(source, manifest, out)
    meshes, camera, time = write_geometry(layer, out, manifest)
    files += [out / m["file"] for m in meshes]
    defines = shader_defines(manifest)
    shaders = write_shaders(defines, out)
    files += [out / p for p in shaders.values()]
    view = {"format": VIEW_FORMAT, "version": VIEW_VERSION, "manifest": f"bake/{source.name}",
            "camera": camera, "meshes": meshes, "shaders": shaders, "defines": defines,
            "maxLobes": defines["SGBAKE_LIGHTING_MAX_LOBES"], "maxLevels": _max_levels(),
            "maxOccluders": defines.get("SGBAKE_OCCLUDERS_MAX", 0), "time": time,
            "blocks": block_layouts()}
    write_text(out / "view.json", json.dumps(view, indent=1) + "\n")
    files.append(out / "view.json")
    files += write_static(out)
    return {"files": [str(f) for f in files], "meshes": len(meshes), "defines": defines}


def _max_levels() -> int:
    from sgbake.render.gl import MAX_LEVELS

    return MAX_LEVELS


__all__ = ["write_viewer", "manifest_path", "read_manifest", "texture_files", "STATIC_FILES"]
