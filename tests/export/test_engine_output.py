"""What ``sgbake bake`` writes for engines (sgbake.export): the manifest against its JSON Schema
with no absolute path, every KTX2 file read back by ktx-parse against the EXR it came from, and the
lightmap primvar read with plain pxr against the texel SSDF's own samples."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from sgbake.export.manifest import manifest_path

from .conftest import spec_levels

SCHEMA = Path(__file__).resolve().parents[2] / "schemas" / "sgbake-manifest.schema.json"


def _manifest(report):
    return json.loads(manifest_path(report.layer).read_text())


def _strings(value):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _strings(v)


@pytest.mark.parametrize("bake", ["studio_texel", "spheres_vertex"])
def test_manifest_validates_and_names_only_relative_files(bake, request):
    report = request.getfixturevalue(bake)
    manifest = _manifest(report)
    jsonschema.Draft202012Validator(json.loads(SCHEMA.read_text())).validate(manifest)
    root = report.layer.parent
    text = manifest_path(report.layer).read_text()
    assert str(root) not in text and str(Path.home()) not in text and "\\" not in text
    files = [s for s in _strings(manifest) if s.endswith((".ktx2", ".exr", ".usda"))]
    assert files and all(not s.startswith("/") and (root / s).is_file() for s in files)
    assert manifest["layer"] == report.layer.name
    import hashlib

    assert manifest["layerSha256"] == hashlib.sha256(report.layer.read_bytes()).hexdigest()
    # the manifest and the layer say the same: lobes, levels, tables, domains
    from sgbake.usd.layer import read_baked

    baked = read_baked(report.layer)
    dome = next(iter(baked.environment.values()))
    assert np.allclose(manifest["lighting"]["lobes"]["sharpness"], dome["sgbake:lobes:sharpness"])
    assert np.allclose(manifest["lighting"]["lobes"]["axis"], np.asarray(dome["sgbake:lobes:axis"]))
    assert np.allclose(manifest["lighting"]["prefiltered"]["levelSharpness"], dome["sgbake:prefiltered:sharpness"])
    domains = {m["prim"]: m["visibility"]["domain"] for m in manifest["meshes"]}
    assert domains == {p: m.value("sgbake:visibility:domain") for p, m in baked.meshes.items()}
    assert report.layer.parent.joinpath(manifest["brdf"]["textures"][0]["file"]).is_file()


def test_schema_ships_with_the_package():
    import importlib.resources

    packaged = importlib.resources.files("sgbake") / "_data" / "schemas" / SCHEMA.name
    assert json.loads(packaged.read_text()) == json.loads(SCHEMA.read_text())


def test_a_failed_export_leaves_no_manifest_of_an_earlier_bake(studio_texel, tmp_path):
    import shutil

    from sgbake.errors import InputError
    from sgbake.export import export_layer

    out = tmp_path / "baked" / "studio"   # the layer's sublayer is ../../scenes/studio/scene.usda
    shutil.copytree(studio_texel.layer.parent, out, ignore=shutil.ignore_patterns(".sgbake-cache"))
    shutil.copytree(studio_texel.layer.parent.parent.parent / "scenes", tmp_path / "scenes")
    layer = out / studio_texel.layer.name
    chain = next(out.glob("assets/prefiltered-*/prefiltered.exr"))
    chain.write_bytes(chain.read_bytes()[:200])   # truncated: the export cannot read it
    with pytest.raises(InputError, match="prefiltered.exr"):
        export_layer(layer)
    assert not manifest_path(layer).exists()


def test_chain_reads_back_as_the_exr_rounded_to_half(studio_texel, ktx_parse, tmp_path):
    from sgbake.lighting.chain import load_prefiltered

    manifest = _manifest(studio_texel)
    entry = manifest["lighting"]["prefiltered"]
    root = studio_texel.layer.parent
    info, raw = ktx_parse.read(root / entry["texture"]["file"], tmp_path)
    assert info["problems"] == [] and info["vkFormat"] == 97 and info["faceCount"] == 6
    assert json.loads(info["keyValue"]["sgbake:levelSharpness"]) == entry["levelSharpness"]
    assert info["keyValue"]["KTXorientation"] == "rd" and info["levelCount"] == len(entry["levelSizes"])
    chain = load_prefiltered(root / entry["texture"]["file"].replace(".ktx2", ".exr"))
    for m, level in enumerate(spec_levels(info, raw, "<f2", 4)):
        exr = chain.levels[m].astype(np.float32)               # (6, S, S, 3) as stored in the EXR
        assert level[0, ..., :3].tobytes() == exr.astype(np.float16).tobytes()   # IEEE rounding
        assert np.all(level[0, ..., 3] == 1.0)
        got = level[0, ..., :3].astype(np.float64)
        # half's stated error: relative 2^-11 in its normal range, 2^-25 absolute below it
        assert np.all(np.abs(got - exr) <= np.maximum(2.0 ** -11 * np.abs(exr), 2.0 ** -25))
        # faces and orientation as docs/runtime.md states them, against the chain's direction reader
        s = level.shape[2]
        u = 2 * (np.arange(s) + 0.5) / s - 1
        uu, vv = np.meshgrid(u, u)             # [t][s]: uu varies along s, vv along t
        one = np.ones_like(uu)
        table = [(one, -vv, -uu), (-one, -vv, uu), (uu, one, vv), (uu, -one, -vv), (uu, -vv, one), (-uu, -vv, -one)]
        for f, d in enumerate(table):
            dirs = np.stack(d, -1).reshape(-1, 3)
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            want = chain.sample_level(m, dirs).reshape(s, s, 3)
            assert np.allclose(got[f], want, rtol=2.0 ** -10, atol=1e-6)


def test_brdf_array_reads_back_bit_exact(studio_texel, ktx_parse, tmp_path):
    from sgbake.io.images import read_image

    manifest = _manifest(studio_texel)
    root = studio_texel.layer.parent
    (texture,) = manifest["brdf"]["textures"]
    info, raw = ktx_parse.read(root / texture["file"], tmp_path)
    assert info["problems"] == [] and info["vkFormat"] == 109 and info["layerCount"] == texture["layers"]
    (layers,) = spec_levels(info, raw, "<f4", 4)
    for table in manifest["brdf"]["tables"]:
        exr, header = read_image(root / table["source"])
        assert layers[table["layer"], 0].tobytes() == exr.astype("<f4").tobytes()
        assert table["info"][:3] == [header["sgbake:lobes"], *header["sgbake:roughnessRange"]]
    gold = next(m for m in manifest["materials"] if m["model"] == "ggx")
    assert manifest["brdf"]["tables"][gold["table"]]["model"] == "ggx"
    assert "roughness" in gold["previewSurface"]


@pytest.mark.parametrize("bake", ["studio_texel", "spheres_vertex"])
def test_ssdf_atlases_read_back_as_the_codes(bake, request, ktx_parse, tmp_path):
    from sgbake.io.images import read_image
    from sgbake.visibility.asset import read_asset, unpack_atlas

    report = request.getfixturevalue(bake)
    root = report.layer.parent
    entries = [m["visibility"] for m in _manifest(report)["meshes"] if m["visibility"]["domain"] != "none"]
    assert entries
    for k, vis in enumerate(entries):
        info, raw = ktx_parse.read(root / vis["atlas"]["file"], tmp_path / str(k))
        enc = vis["encoding"]
        dtype = "<u1" if enc["storedBits"] == 8 else "<u2"
        assert info["problems"] == [] and info["vkFormat"] == (9 if dtype == "<u1" else 70)
        (level,) = spec_levels(info, raw, dtype, 1)
        exr_path = root / vis["atlas"]["file"].replace(".ktx2", ".exr")
        codes, _ = read_image(exr_path)
        assert np.array_equal(level[0, 0, ..., 0], codes[..., 0].astype(dtype))   # lossless
        # the sampler's value v = code / (2^B - 1) and the manifest's constants give the asset's radians
        v = level[0, 0, ..., 0].astype(np.float64) / (255.0 if dtype == "<u1" else 65535.0)
        d = v * enc["dequantize"][0] + enc["dequantize"][1]
        asset = read_asset(exr_path)
        tiles = unpack_atlas(d, vis["sampleCount"], vis["tileSize"], vis["tilesPerRow"])   # the manifest's layout
        # the EXR's scalar sgbake:maxDistance is float32 (the reader's radians carry its 1e-7 rounding),
        # the dequantize pair is JSON (double)
        assert np.allclose(tiles, asset.tiles, rtol=0, atol=1e-6)
        assert enc["maxError"] == pytest.approx(2 * asset.max_distance / (2 ** asset.bits - 1) / 2)


def _world_points(prim):
    from pxr import UsdGeom

    pts = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(), np.float64)
    xf = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(0), np.float64)
    return pts @ xf[:3, :3] + xf[3, :3]


def test_lightmap_primvar_addresses_the_texels_the_ssdf_was_traced_at(studio_texel):
    """Rasterize each polygon of the USD mesh at its ``primvars:sgbake:st`` (fan triangles, read
    with plain pxr) and interpolate the mesh's points: every covered texel's centre lands at the
    position the SSDF sample of that texel was traced from (the sidecar's positions)."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(studio_texel.layer))
    meshes = [m for m in _manifest(studio_texel)["meshes"] if m["visibility"]["domain"] == "texel"]
    assert len(meshes) == 2
    for entry in meshes:
        prim = stage.GetPrimAtPath(entry["prim"])
        primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar("sgbake:st")
        assert entry["visibility"]["uvPrimvar"] == "primvars:sgbake:st"
        assert primvar.GetInterpolation() == UsdGeom.Tokens.faceVarying
        assert primvar.GetTypeName() == "texCoord2f[]"
        assert prim.GetAttribute("sgbake:visibility:uvSet").Get() == "sgbake:st"
        uv = np.asarray(primvar.ComputeFlattened(), np.float64)
        mesh = UsdGeom.Mesh(prim)
        counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get())
        index = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())
        assert len(uv) == len(index)
        points = _world_points(prim)
        samples = np.load(studio_texel.layer.parent / entry_samples(stage, prim))
        w, h = entry["visibility"]["lightmapSize"]
        found = _rasterize(uv, counts, index, points, w, h)
        covered = np.flatnonzero(samples["covered"])
        hit = [s for s in covered if s in found]
        assert len(hit) == len(covered) > 0
        size = np.linalg.norm(points.max(0) - points.min(0))
        err = max(np.linalg.norm(found[s] - samples["positions"][s]) for s in hit)
        assert err <= 1e-5 * size


def entry_samples(stage, prim):
    return prim.GetAttribute("sgbake:visibility:samplesFile").Get().path


def _rasterize(uv, counts, index, points, w, h):
    """``{texel y * w + x: world position}`` at texel centres inside the fan triangles of each polygon."""
    out = {}
    start = 0
    for n in counts:
        for k in range(1, n - 1):
            c = [start, start + k, start + k + 1]
            a, b, cc = (uv[i] * (w, h) for i in c)
            area = (b[0] - a[0]) * (cc[1] - a[1]) - (b[1] - a[1]) * (cc[0] - a[0])
            if abs(area) < 1e-12:
                continue
            lo = np.floor(np.minimum(np.minimum(a, b), cc)).astype(int)
            hi = np.ceil(np.maximum(np.maximum(a, b), cc)).astype(int)
            for y in range(max(lo[1], 0), min(hi[1], h)):
                for x in range(max(lo[0], 0), min(hi[0], w)):
                    p = np.array([x + 0.5, y + 0.5])
                    w0 = ((b[0] - p[0]) * (cc[1] - p[1]) - (b[1] - p[1]) * (cc[0] - p[0])) / area
                    w1 = ((cc[0] - p[0]) * (a[1] - p[1]) - (cc[1] - p[1]) * (a[0] - p[0])) / area
                    w2 = 1 - w0 - w1
                    if min(w0, w1, w2) >= -1e-9:   # edges included: a centre on a shared edge is on both
                        out.setdefault(y * w + x, w0 * points[index[c[0]]] + w1 * points[index[c[1]]]
                                       + w2 * points[index[c[2]]])
        start += n
    return out


def test_engine_files_survive_a_second_bake_and_follow_the_layer(studio_texel, tmp_path):
    import shutil

    from sgbake.scene.bake import bake_scene
    from sgbake.scene.plan import BakeOptions

    from .conftest import TINY

    src = studio_texel.layer.parent
    scene = (src / json.loads(manifest_path(studio_texel.layer).read_text())["layer"]).resolve()
    shutil.copytree(src.parent.parent / "scenes" / "studio", tmp_path / "scenes" / "studio")
    out = tmp_path / "baked" / "studio"
    report = bake_scene(tmp_path / "scenes" / "studio" / "scene.usda", out, BakeOptions(**TINY, visibility="texel"))
    again = bake_scene(tmp_path / "scenes" / "studio" / "scene.usda", out, BakeOptions(**TINY, visibility="texel"))
    assert again.ran == [] and scene.exists()
    manifest = _manifest(again)
    for s in _strings(manifest):
        if s.endswith(".ktx2"):
            assert (out / s).is_file(), s
    written = {Path(p).name for p in report.outputs}
    assert "scene.sgbake.json" in written and "scene.sgbake.brdf.ktx2" in written
    assert _manifest(report) == manifest   # the same inputs give the same manifest


def _add_wall(stage, path, x, *, left_handed=False, mirrored=False):
    """A vertical 4 x 3 quad grid on the studio's floor, without UVs (xatlas unwraps it): one
    leftHanded, one mirrored by its transform, the two ways the bake reverses triangles."""
    from pxr import Gf, UsdGeom

    mesh = UsdGeom.Mesh.Define(stage, path)
    xs, ys = np.linspace(-0.5, 0.5, 5), np.linspace(0.0, 0.6, 4)
    pts = [(px, py, 0.0) for py in ys for px in xs]
    quads = [(j * 5 + i, j * 5 + i + 1, (j + 1) * 5 + i + 1, (j + 1) * 5 + i) for j in range(3) for i in range(4)]
    if left_handed:
        quads = [q[::-1] for q in quads]
        mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    mesh.CreatePointsAttr([Gf.Vec3f(*p) for p in pts])
    mesh.CreateFaceVertexCountsAttr([4] * len(quads))
    mesh.CreateFaceVertexIndicesAttr([i for q in quads for i in q])
    xf = UsdGeom.Xformable(mesh)
    xf.AddTranslateOp().Set(Gf.Vec3d(x, 0.0, -2.0))
    if mirrored:
        xf.AddScaleOp().Set(Gf.Vec3f(-1.0, 1.0, 1.0))


def test_lightmap_primvar_of_quads_unwrapped_by_xatlas(tmp_path):
    """Quads (fan-triangulated by the bake), no authored UVs (xatlas charts), a leftHanded mesh and
    a mirrored one: the primvar still addresses the texels the SSDF was traced at."""
    from pxr import Usd

    from sgbake.scene.bake import bake_scene
    from sgbake.scene.examples import build_example
    from sgbake.scene.plan import BakeOptions

    from .conftest import TINY

    scene = build_example("studio", tmp_path / "scene", detail=0.25)
    stage = Usd.Stage.Open(str(scene))
    _add_wall(stage, "/World/Geometry/WallLeft", -1.5, left_handed=True)
    _add_wall(stage, "/World/Geometry/WallMirror", 1.5, mirrored=True)
    stage.Save()
    report = bake_scene(scene, tmp_path / "baked", BakeOptions(**TINY, visibility="texel", lightmap_size=16))
    baked = Usd.Stage.Open(str(report.layer))
    walls = {m["prim"]: m["visibility"] for m in _manifest(report)["meshes"] if "Wall" in m["prim"]}
    assert set(walls) == {"/World/Geometry/WallLeft", "/World/Geometry/WallMirror"}
    for path, vis in walls.items():
        assert vis["domain"] == "texel" and vis["uvPrimvar"] == "primvars:sgbake:st", vis
        prim = baked.GetPrimAtPath(path)
        samples = np.load(report.layer.parent / entry_samples(baked, prim))
        assert str(samples["uv_source"]).startswith("xatlas")
        from pxr import UsdGeom

        uv = np.asarray(UsdGeom.PrimvarsAPI(prim).GetPrimvar("sgbake:st").ComputeFlattened(), np.float64)
        mesh = UsdGeom.Mesh(prim)
        points = _world_points(prim)
        found = _rasterize(uv, np.asarray(mesh.GetFaceVertexCountsAttr().Get()),
                           np.asarray(mesh.GetFaceVertexIndicesAttr().Get()), points, *vis["lightmapSize"])
        covered = np.flatnonzero(samples["covered"])
        assert len(covered) > 20 and all(s in found for s in covered)
        err = max(np.linalg.norm(found[s] - samples["positions"][s]) for s in covered)
        assert err <= 1e-5


@pytest.mark.parametrize("example,visibility", [
    pytest.param("dynamic", "vertex", marks=pytest.mark.slow),   # the sphere fits: about 30 s on 2 shared cores
    ("spheres", "volume"), ("diffuse", "auto")])
def test_every_example_and_domain_exports(tmp_path, ktx_parse, example, visibility):
    """Moving prims (spheres in their own frame, the static scene's probe volume), probe volumes,
    a diffuse-only scene (no chain, no table): the manifest validates and every KTX2 file it
    names reads back through ktx-parse with the layout the specification fixes."""
    from sgbake.scene.bake import bake_scene
    from sgbake.scene.examples import build_example
    from sgbake.scene.plan import BakeOptions

    from .conftest import TINY

    scene = build_example(example, tmp_path / "scene", detail=0.25)
    report = bake_scene(scene, tmp_path / "baked", BakeOptions(**TINY, visibility=visibility))
    manifest = _manifest(report)
    jsonschema.Draft202012Validator(json.loads(SCHEMA.read_text())).validate(manifest)
    files = sorted({s for s in _strings(manifest) if s.endswith(".ktx2")})
    assert files
    for k, name in enumerate(files):
        info, _ = ktx_parse.read(report.layer.parent / name, tmp_path / f"levels{k}")
        assert info["problems"] == [], name
    meshes = {m["prim"]: m for m in manifest["meshes"]}
    if example == "dynamic":
        moving = [m for m in meshes.values() if "occluders" in m]
        assert moving and all(m["visibility"]["space"] == "local" and "sceneVolume" in m["visibility"]
                              and len(m["occluders"]["spheres"]) > 0 for m in moving)
        assert all(m["visibility"]["sceneVolume"]["domain"] == "volume" for m in moving)
        from sgbake.io.images import read_image
        from sgbake.runtime import load

        loaded = load(report.layer)   # the loader reads the volume a moving prim's points look up
        assert set(loaded.scene_volumes) == {m["prim"] for m in moving}
        for m in moving:
            exr = report.layer.parent / m["visibility"]["sceneVolume"]["atlas"]["file"].replace(".ktx2", ".exr")
            assert np.array_equal(loaded.scene_volumes[m["prim"]].atlas, read_image(exr)[0][..., 0])
    if example == "spheres":
        vol = [m["visibility"] for m in meshes.values()]
        assert all(v["domain"] == "volume" and v["sampleCount"] == int(np.prod(v["volumeDims"])) for v in vol)
    if example == "diffuse":
        assert manifest["lighting"]["prefiltered"] is None and manifest["brdf"]["tables"] == []
        assert all(m["table"] is None for m in manifest["materials"])
