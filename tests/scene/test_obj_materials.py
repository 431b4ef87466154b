"""``sgbake scene`` keeps an OBJ's materials: ``usemtl`` groups as GeomSubsets, MTL ``Kd``,
``Ks``/``Ns``, ``Pr``/``Pm``, ``map_Kd`` as UsdPreviewSurface networks with the texture named
relative to the scene (copied in with --localize); the Cornell box's groups through bake, validate
and both renderers."""

from __future__ import annotations

import re

import numpy as np
import pytest

from sgbake.scene.read import read_scene

from .material_scenes import TINY_CLI, checker, sgbake, write_png


@pytest.fixture
def sky(tmp_path):
    from sgbake.io.images import write_exr
    from sgbake.scene.procedural import sky_map

    return write_exr(tmp_path / "sky.exr", sky_map(32, 16))


OBJ = """mtllib parts.mtl
v 0 0 0
v 1 0 0
v 1 0 -1
v 0 0 -1
v 2 0 0
v 2 0 -1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
usemtl Checker
f 1/1 2/2 3/3 4/4
usemtl Shiny
f 2/1 5/2 6/3
usemtl Metal
f 2/1 6/3 3/4
"""

MTL = """newmtl Checker
Kd 0.5 0.5 0.5
map_Kd tex/checker.png
newmtl Shiny
Kd 0.2 0.3 0.4
Ks 0.04 0.04 0.04
Ns 100
newmtl Metal
Kd 0.9 0.6 0.2
Pr 0.3
Pm 1
"""


def test_obj_groups_and_mtl_become_preview_surfaces(tmp_path, sky):
    src = tmp_path / "src"
    (src / "tex").mkdir(parents=True)
    (src / "parts.obj").write_text(OBJ)
    (src / "parts.mtl").write_text(MTL)
    write_png(src / "tex" / "checker.png", checker(8, 2))
    out = tmp_path / "out" / "scene.usda"
    res = sgbake("scene", "--env", sky, "--mesh", src / "parts.obj", "-o", out, "-q")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "checker.png").is_file()  # localized beside the scene
    assert "./checker.png" in out.read_text()
    scene = read_scene(out)
    (item,) = scene.meshes
    paths, per_face = item.face_materials
    names = [None if p is None else p.rsplit("/", 1)[1] for p in paths]
    # triangles in file order: the quad's two, then one each (pymeshlab keeps the order)
    got = [names[i] if names[i] else item.material.rsplit("/", 1)[1] for i in per_face]
    assert got == ["Checker", "Checker", "Shiny", "Metal"]
    checker_m = scene.materials[next(p for p in scene.materials if p.endswith("/Checker"))]
    texture = checker_m.textures["diffuseColor"]
    stored = np.round(checker(8, 2) * 255) / 255
    srgb = np.where(stored <= 0.04045, stored / 12.92, ((stored + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(texture.values, srgb, atol=1e-6)
    assert texture.wrap == ("repeat", "repeat") and not checker_m.is_specular
    shiny = scene.materials[next(p for p in scene.materials if p.endswith("/Shiny"))]
    # Walter et al. 2007: alpha = sqrt(2 / (Ns + 2)); roughness = sqrt(alpha)
    assert shiny.roughness == pytest.approx((2.0 / 102.0) ** 0.25, rel=1e-6)
    np.testing.assert_allclose(shiny.specular_color, 0.04, rtol=1e-6)
    assert shiny.use_specular_workflow and shiny.is_specular
    metal = scene.materials[next(p for p in scene.materials if p.endswith("/Metal"))]
    assert (metal.metallic, metal.roughness, metal.use_specular_workflow) == (pytest.approx(1.0), pytest.approx(0.3),
                                                                              False)
    np.testing.assert_allclose(metal.f0, (0.9, 0.6, 0.2), rtol=1e-6)


def test_obj_with_a_bad_texture_fails_at_compose(tmp_path, sky):
    (tmp_path / "parts.obj").write_text(OBJ)
    (tmp_path / "parts.mtl").write_text(MTL)
    (tmp_path / "tex").mkdir()
    (tmp_path / "tex" / "checker.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 20)  # truncated
    out = tmp_path / "out" / "scene.usda"
    res = sgbake("scene", "--env", sky, "--mesh", tmp_path / "parts.obj", "-o", out)
    assert res.exit_code == 1 and "checker.png" in res.output and not out.exists()
    assert len([line for line in res.output.splitlines() if line.startswith("sgbake: error:")]) == 1


def _kd_by_group(mtl_text: str) -> dict:
    """``newmtl`` -> ``Kd`` straight from the file's text (the test's own reading)."""
    out, name = {}, None
    for line in mtl_text.splitlines():
        words = line.split("#")[0].split()
        if words[:1] == ["newmtl"]:
            name = words[1]
        elif words[:1] == ["Kd"] and name:
            out[name] = tuple(float(w) for w in words[1:4])
    return out


def test_cornell_box_groups_bake_validate_render(tmp_path, sky, shared_data, gl):
    from sgbake.render.reference import Materials, TriangleScene, intersect
    from sgbake.render.scene_input import load_inputs
    from sgbake.io.images import read_image

    obj = shared_data / "meshes" / "CornellBox-Original.obj"
    out = tmp_path / "box" / "scene.usda"
    res = sgbake("scene", "--env", sky, "--mesh", obj, "-o", out, "-q")
    assert res.exit_code == 0, res.output
    scene = read_scene(out)
    (item,) = scene.meshes
    paths, per_face = item.face_materials
    text = obj.read_text()
    groups = re.findall(r"^usemtl\s+(\S+)", text, flags=re.M)
    assert len(groups) == 10  # ten usemtl statements, eight distinct materials
    kd = _kd_by_group((shared_data / "meshes" / "CornellBox-Original.mtl").read_text())
    face_kd = np.array([scene.materials[paths[i] or item.material].diffuse_color for i in per_face])
    # the group of each face line, read from the OBJ text (quads: two triangles each)
    order, current = [], None
    for line in text.splitlines():
        if line.startswith("usemtl"):
            current = line.split()[1]
        elif line.startswith("f "):
            order += [current] * (len(line.split()) - 3)
    want = np.array([kd.get(g, (0.8, 0.8, 0.8)) for g in order])
    np.testing.assert_allclose(face_kd, want, rtol=1e-6)
    # bake, validate, and both renderers see the red and green walls in their colours
    res = sgbake("bake", out, "-o", tmp_path / "baked", "-q", *TINY_CLI)
    assert res.exit_code == 0, res.output
    layer = tmp_path / "baked" / "scene.sgbake.usda"
    assert sgbake("validate", layer, "-q").exit_code == 0
    images = {}
    for name, extra in (("gl", ()), ("ref", ("--reference", "--spp", "16"))):
        res = sgbake("render", layer, "-o", tmp_path / f"{name}.exr", "--size", 48, "-q", *extra)
        assert res.exit_code == 0, res.output
        images[name] = read_image(tmp_path / f"{name}.exr")[0].reshape(-1, 4)
    inputs = load_inputs(layer)
    tri = TriangleScene.from_meshes(inputs.meshes, Materials.from_preview_surfaces(inputs.materials))
    origins, dirs = inputs.camera.rays(48, 48)
    hits = intersect(tri, origins.reshape(-1, 3), dirs.reshape(-1, 3))
    names = {k: path.rsplit("/", 1)[1] for path, k in inputs.material_index[0].items()}
    for wall, (hot, cold) in (("leftWall", (0, 1)), ("rightWall", (1, 0))):
        k = next(i for i, n in names.items() if n == wall)
        pixels = np.flatnonzero(hits.mask)[hits.material == k]
        assert pixels.size > 10, wall
        for image in images.values():
            rgb = image[pixels, :3].sum(axis=0)
            # Kd red 0.63 / green 0.065, green 0.45 / red 0.14: the wall's own channel leads
            assert rgb[hot] > 2.0 * rgb[cold], (wall, rgb)


def _glb(path, png_bytes: bytes, rough_png: str):
    """A GLB written with pygltflib: two quads (one node translated by +2 in x), the first with an
    embedded baseColorTexture times baseColorFactor, the second with an external
    metallicRoughnessTexture; uv v = 0 at the image's top (glTF)."""
    import pygltflib as g

    quad = np.array([[0, 0, 0], [1, 0, 0], [1, 0, -1], [0, 0, -1]], np.float32)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32) * np.float32(0.5)
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    blob = quad.tobytes() + uv.tobytes() + idx.tobytes()
    image_offset = len(blob)
    blob += png_bytes + b"\0" * (-len(png_bytes) % 4)
    views = [g.BufferView(buffer=0, byteOffset=0, byteLength=48), g.BufferView(buffer=0, byteOffset=48, byteLength=32),
             g.BufferView(buffer=0, byteOffset=80, byteLength=12),
             g.BufferView(buffer=0, byteOffset=image_offset, byteLength=len(png_bytes))]
    accessors = [g.Accessor(bufferView=0, componentType=5126, count=4, type="VEC3", min=[0, 0, -1], max=[1, 0, 0]),
                 g.Accessor(bufferView=1, componentType=5126, count=4, type="VEC2"),
                 g.Accessor(bufferView=2, componentType=5123, count=6, type="SCALAR")]
    prim = dict(attributes=g.Attributes(POSITION=0, TEXCOORD_0=1), indices=2)
    gltf = g.GLTF2(
        scene=0, scenes=[g.Scene(nodes=[0, 1])],
        nodes=[g.Node(mesh=0), g.Node(mesh=1, translation=[2.0, 0.0, 0.0])],
        meshes=[g.Mesh(primitives=[g.Primitive(material=0, **prim)]), g.Mesh(primitives=[g.Primitive(material=1, **prim)])],
        materials=[g.Material(name="Painted", pbrMetallicRoughness=g.PbrMetallicRoughness(
                       baseColorFactor=[0.5, 1.0, 1.0, 1.0], baseColorTexture=g.TextureInfo(index=0), metallicFactor=0.0)),
                   g.Material(name="Brushed", pbrMetallicRoughness=g.PbrMetallicRoughness(
                       baseColorFactor=[0.9, 0.9, 0.9, 1.0], metallicRoughnessTexture=g.TextureInfo(index=1),
                       roughnessFactor=0.5))],
        textures=[g.Texture(source=0, sampler=0), g.Texture(source=1, sampler=1)],
        samplers=[g.Sampler(wrapS=10497, wrapT=33071), g.Sampler()],
        images=[g.Image(bufferView=3, mimeType="image/png"), g.Image(uri=rough_png)],
        accessors=accessors, bufferViews=views, buffers=[g.Buffer(byteLength=len(blob))])
    gltf.set_binary_blob(blob)
    gltf.save_binary(str(path))
    return path


def test_glb_metallic_roughness_becomes_preview_surfaces(tmp_path, sky):
    src = tmp_path / "src"
    src.mkdir()
    albedo = write_png(src / "albedo.png", checker(8, 2))
    mr = np.zeros((4, 4, 3), np.float32)
    mr[..., 1], mr[..., 2] = np.linspace(0.2, 1.0, 16).reshape(4, 4), 1.0  # G roughness, B metallic
    write_png(src / "mr.png", mr)
    glb = _glb(src / "parts.glb", albedo.read_bytes(), "mr.png")
    out = tmp_path / "out" / "scene.usda"
    res = sgbake("scene", "--env", sky, "--mesh", glb, "-o", out, "-q")
    assert res.exit_code == 0, res.output
    scene = read_scene(out)
    (item,) = scene.meshes
    paths, per_face = item.face_materials
    names = [(p or item.material).rsplit("/", 1)[1] for p in paths]
    assert [names[i] for i in per_face] == ["Painted"] * 2 + ["Brushed"] * 2
    np.testing.assert_allclose(item.mesh.bounds()[1][0], 3.0, atol=1e-6)  # the node's translation
    # glTF's v runs down the image: st = (u, 1 - v)
    st = {tuple(np.round(p, 6)): tuple(np.round(t, 6)) for p, t in zip(item.mesh.positions, item.mesh.uvs)}
    assert st[(1.0, 0.0, -1.0)] == (0.5, 0.5) and st[(0.0, 0.0, 0.0)] == (0.0, 1.0)
    painted = scene.materials[next(p for p in scene.materials if p.endswith("/Painted"))]
    stored = np.round(checker(8, 2) * 255) / 255
    srgb = np.where(stored <= 0.04045, stored / 12.92, ((stored + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(painted.textures["diffuseColor"].values, srgb * [0.5, 1.0, 1.0], atol=1e-6)
    assert painted.textures["diffuseColor"].wrap == ("repeat", "clamp")
    brushed = scene.materials[next(p for p in scene.materials if p.endswith("/Brushed"))]
    want = np.round(np.linspace(0.2, 1.0, 16).reshape(4, 4) * 255) / 255 * 0.5
    np.testing.assert_allclose(brushed.textures["roughness"].values[..., 0], want, atol=1e-6)
    np.testing.assert_allclose(brushed.textures["metallic"].values, 1.0, atol=1e-6)  # metallicFactor 1 (glTF default)
    assert brushed.roughness_range() == pytest.approx((want.min(), want.max()), abs=1e-6)
    assert not brushed.use_specular_workflow and brushed.is_specular
