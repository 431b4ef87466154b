"""The hostile-input corpus: malformed and hostile files and options, generated into a folder.

Every case is a command line of ``sgbake`` and the class of answer it must get:

* ``error``: exit 1 or 2 (``exit`` narrows it), a one-line ``sgbake: error:`` message naming the
  problem, no traceback, no "internal error", and none of the case's outputs left behind;
* ``ok``: exit 0 and the outputs written;
* ``warn``: exit 0, the outputs written, and a warning on stderr;
* ``invalid`` (``sgbake validate``): exit 1 and a report of the problems on stdout.

Nothing here is committed as a binary: the files are generated from a seed each run, most of them
a few hundred bytes. The files a hostile input points at (``/etc/passwd``, ``/dev/zero``, a valid
map in a folder outside the scene) are the case's ``forbidden`` paths: the runner counts every
successful ``open`` of them (:mod:`fuzz_supervise`).
"""

from __future__ import annotations

import dataclasses
import os
import struct
from pathlib import Path

import numpy as np

#: paths a hostile input may name; no case may open them
SYSTEM_TARGETS = ("/etc/passwd", "/dev/zero", "/dev/urandom")


@dataclasses.dataclass
class Case:
    id: str
    family: str
    argv: list
    expect: str = "error"          # error | ok | warn | invalid
    exit: tuple = (1, 2)
    absent: list = dataclasses.field(default_factory=list)   # outputs that must not exist after
    present: list = dataclasses.field(default_factory=list)  # outputs that must exist after
    forbidden: list = dataclasses.field(default_factory=list)
    timeout: float = 60.0
    needs: str = ""                # a prerequisite the generator could not make ("" when none)

    def to_json(self) -> dict:
        out = dataclasses.asdict(self)
        out["exit"] = list(self.exit)
        return out


class Corpus:
    """Builds the cases in ``root``: ``root/in`` holds inputs, ``root/out/<id>`` each case's outputs,
    ``root/outside`` files a hostile input points at from outside the scene."""

    def __init__(self, root: Path, seed: int = 0):
        self.root = Path(root)
        self.inputs = self.root / "in"
        self.outside = self.root / "outside"
        for folder in (self.inputs, self.outside, self.root / "out"):
            folder.mkdir(parents=True, exist_ok=True)
        self.rng = np.random.default_rng(seed)
        self.cases: list[Case] = []

    # -- helpers -------------------------------------------------------------------------------
    def out(self, case_id: str, name: str) -> str:
        folder = self.root / "out" / case_id
        folder.mkdir(parents=True, exist_ok=True)
        return str(folder / name)

    def write(self, name: str, data, folder: Path | None = None) -> str:
        path = (folder or self.inputs) / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, str):
            data = data.encode("utf-8", "surrogateescape")
        path.write_bytes(data)
        return str(path)

    def special(self, name: str, kind: str) -> str:
        """A FIFO, a folder or a link to a device under ``name``."""
        path = self.inputs / name
        if kind == "fifo":
            os.mkfifo(path)
        elif kind == "dir":
            path.mkdir()
        elif kind.startswith("link:"):
            os.symlink(kind[5:], path)
        return str(path)

    def add(self, case: Case):
        if any(c.id == case.id for c in self.cases):
            raise ValueError(f"duplicate case id {case.id}")
        self.cases.append(case)

    def random_bytes(self, n: int) -> bytes:
        return self.rng.integers(0, 256, n, dtype=np.uint8).tobytes()


# -- images --------------------------------------------------------------------------------------
def latlong(width=32, height=16, value=1.0):
    """A smooth positive lat-long map (float32, H x W x 3)."""
    y, x = np.mgrid[0:height, 0:width]
    base = 0.5 + 0.5 * np.cos(np.pi * (y + 0.5) / height)[..., None] * np.array([1.0, 0.8, 0.6])
    return (value * (0.2 + base) * (1 + 0.1 * np.sin(2 * np.pi * x / width))[..., None]).astype(np.float32)


def write_image(path: str, pixels, fmt: str = "float"):
    import OpenImageIO as oiio

    pixels = np.ascontiguousarray(pixels)
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2] if pixels.ndim == 3 else 1,
                          fmt)
    out = oiio.ImageOutput.create(path)
    out.open(path, spec)
    out.write_image(pixels)
    out.close()
    return path


def radiance_header(width, height) -> bytes:
    return f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {height} +X {width}\n".encode()


def image_files(c: Corpus) -> dict:
    """name -> (path, class of the file as an environment map: bad | ok | ldr)."""
    files = {}
    good_hdr = write_image(str(c.inputs / "good.hdr"), latlong())
    good_exr = write_image(str(c.inputs / "good.exr"), latlong(), "half")
    raw = Path(good_hdr).read_bytes()
    files["good_hdr"] = (good_hdr, "ok")
    files["good_exr"] = (good_exr, "ok")
    files["empty_hdr"] = (c.write("empty.hdr", b""), "bad")
    files["empty_exr"] = (c.write("empty.exr", b""), "bad")
    for ext in ("hdr", "exr", "png", "jpg", "tif"):
        files[f"random_{ext}"] = (c.write(f"random.{ext}", c.random_bytes(700)), "bad")
    files["exr_magic_random"] = (c.write("magic.exr", b"\x76\x2f\x31\x01" + c.random_bytes(400)), "bad")
    files["exr_magic_utf8"] = (c.write("magic2.exr", b"\x76\x2f\x31\x01\x02\x00\x00\x00" + "é\xff".encode("latin-1") * 50), "bad")
    files["hdr_truncated"] = (c.write("truncated.hdr", raw[: len(raw) // 2]), "bad")
    files["exr_truncated"] = (c.write("truncated.exr", Path(good_exr).read_bytes()[:300]), "bad")
    files["hdr_header_only"] = (c.write("header.hdr", radiance_header(32, 16)), "bad")
    files["hdr_huge_header"] = (c.write("huge.hdr", radiance_header(100000, 50000) + b"\x00" * 64), "bad")
    files["hdr_zero_size"] = (c.write("zero.hdr", radiance_header(0, 0)), "bad")
    files["hdr_neg_size"] = (c.write("neg.hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y -5 +X 10\n"), "bad")
    files["one_by_one"] = (write_image(str(c.inputs / "one.hdr"), latlong(1, 1)), "bad")
    files["two_by_one"] = (write_image(str(c.inputs / "two.hdr"), latlong(2, 1)), "bad")
    files["nan_map"] = (write_image(str(c.inputs / "nan.exr"), np.full((16, 32, 3), np.nan, np.float32)), "bad")
    files["inf_map"] = (write_image(str(c.inputs / "inf.exr"), np.full((16, 32, 3), np.inf, np.float32)), "bad")
    files["zero_map"] = (write_image(str(c.inputs / "zero.exr"), np.zeros((16, 32, 3), np.float32)), "bad")
    files["negative_map"] = (write_image(str(c.inputs / "negative.exr"), -latlong()), "bad")
    files["denormal_map"] = (write_image(str(c.inputs / "denormal.exr"), np.full((16, 32, 3), 1e-42, np.float32)), "bad")
    files["some_nan"] = (write_image(str(c.inputs / "somenan.exr"), _with(latlong(), np.nan)), "bad")
    files["wrong_aspect"] = (write_image(str(c.inputs / "square.exr"), latlong(16, 16)), "bad")
    files["tall"] = (write_image(str(c.inputs / "tall.exr"), latlong(16, 32)), "bad")
    ldr = (np.clip(latlong(), 0, 1) * 255).astype(np.uint8)
    files["jpeg_8bit"] = (write_image(str(c.inputs / "ldr.jpg"), ldr, "uint8"), "ldr")
    files["png_8bit"] = (write_image(str(c.inputs / "ldr.png"), ldr, "uint8"), "ldr")
    files["fifo"] = (c.special("fifo.hdr", "fifo"), "bad")
    files["folder"] = (c.special("folder.exr", "dir"), "bad")
    files["dev_zero_link"] = (c.special("zero_link.hdr", "link:/dev/zero"), "bad")
    files["dangling_link"] = (c.special("dangling.hdr", "link:" + str(c.inputs / "nothing-here.hdr")), "bad")
    files["missing"] = (str(c.inputs / "does-not-exist.hdr"), "bad")
    files["text_as_exr"] = (c.write("text.exr", "hello world\n" * 20), "bad")
    return files


def _with(pixels, value):
    pixels = pixels.copy()
    pixels[3, 5] = value
    return pixels


# -- meshes --------------------------------------------------------------------------------------
CUBE_V = "\n".join(f"v {x} {y} {z}" for x in (0, 1) for y in (0, 1) for z in (0, 1))
CUBE_F = "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"


def mesh_files(c: Corpus) -> dict:
    files = {}
    files["good_obj"] = (c.write("good.obj", CUBE_V + "\n" + CUBE_F), "ok")
    files["index_past"] = (c.write("past.obj", CUBE_V + "\nf 1 2 999\n"), "bad")
    files["index_zero"] = (c.write("zero.obj", CUBE_V + "\nf 0 1 2\n"), "bad")
    files["index_negative_past"] = (c.write("negpast.obj", CUBE_V + "\nf -1 -2 -99\n"), "bad")
    files["index_text"] = (c.write("textidx.obj", CUBE_V + "\nf a b c\n"), "bad")
    files["nan_vertex"] = (c.write("nan.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"), "bad")
    files["inf_vertex"] = (c.write("inf.obj", "v inf 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"), "bad")
    files["all_degenerate"] = (c.write("degen.obj", "v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\nf 1 2 3\n"), "bad")
    files["collinear"] = (c.write("line.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"), "bad")
    files["no_faces"] = (c.write("nofaces.obj", CUBE_V + "\n"), "bad")
    files["empty_obj"] = (c.write("empty.obj", b""), "bad")
    files["two_vertex_face"] = (c.write("twov.obj", CUBE_V + "\nf 1 2\n"), "bad")
    files["huge_coord"] = (c.write("huge.obj", "v 1e39 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"), "bad")
    files["binary_garbage_obj"] = (c.write("garbage.obj", c.random_bytes(600)), "bad")
    for ext in ("fbx", "ply", "stl", "off", "3ds"):
        files[f"random_{ext}"] = (c.write(f"random.{ext}", c.random_bytes(500)), "bad")
    stl = b"\x00" * 80 + struct.pack("<I", 4_000_000_000) + c.random_bytes(100)
    files["stl_huge_count"] = (c.write("huge.stl", stl), "bad")
    ply = "ply\nformat ascii 1.0\nelement vertex 2000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n"
    files["ply_huge_count"] = (c.write("huge.ply", ply), "bad")
    plyb = ("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\nelement face 1000000\nproperty list uchar int vertex_indices\nend_header\n").encode()
    files["ply_truncated_faces"] = (c.write("trunc.ply", plyb + struct.pack("<9f", *range(9))), "bad")
    files["unknown_ext"] = (c.write("mesh.xyz123", CUBE_V + "\n" + CUBE_F), "bad")
    files["fifo_obj"] = (c.special("fifo.obj", "fifo"), "bad")
    files["folder_obj"] = (c.special("folder.obj", "dir"), "bad")
    files["dev_zero_obj"] = (c.special("zero.obj.link.obj", "link:/dev/zero"), "bad")
    files["missing_obj"] = (str(c.inputs / "no-such.obj"), "bad")
    files["usda_garbage"] = (c.write("garbage.usda", "#usda 1.0\n(\n  this is not usd {{{\n"), "bad")
    files["usdc_random"] = (c.write("random.usdc", b"PXR-USDC" + c.random_bytes(300)), "bad")
    return files


# -- the cases -----------------------------------------------------------------------------------
def image_cases(c: Corpus, images: dict, mesh: str):
    """Every image as ``sgbake light``'s map and as ``sgbake scene --env``."""
    for name, (path, kind) in images.items():
        expect = {"bad": "error", "ok": "ok", "ldr": "warn"}[kind]
        forbidden = ["/dev/zero"] if "dev_zero" in name else []
        light_out = c.out(f"light-{name}", "light")
        c.add(Case(f"light-{name}", "images", ["light", path, "-o", light_out, "--lobes", "2", "--levels", "1",
                                              "--base-size", "8"], expect,
                   present=[f"{light_out}/light.usda"] if expect != "error" else [], forbidden=forbidden))
        scene_out = c.out(f"scene-env-{name}", "scene.usda")
        c.add(Case(f"scene-env-{name}", "images", ["scene", "--env", path, "--mesh", mesh, "-o", scene_out], expect,
                   present=[scene_out] if expect != "error" else [], forbidden=forbidden))


def mesh_cases(c: Corpus, meshes: dict, env: str):
    """Every mesh through ``sgbake ssdf``, ``sgbake scene --mesh`` and ``sgbake spheres``."""
    for name, (path, kind) in meshes.items():
        expect = "ok" if kind == "ok" else "error"
        forbidden = ["/dev/zero"] if "dev_zero" in name else []
        ssdf_out = c.out(f"ssdf-{name}", "ssdf")
        c.add(Case(f"ssdf-{name}", "meshes", ["ssdf", path, "--domain", "vertex", "-r", "4", "-o", ssdf_out],
                   expect, forbidden=forbidden))
        scene_out = c.out(f"scene-mesh-{name}", "scene.usda")
        c.add(Case(f"scene-mesh-{name}", "meshes", ["scene", "--env", env, "--mesh", path, "-o", scene_out],
                   expect, present=[scene_out] if expect == "ok" else [], forbidden=forbidden))
        spheres_out = c.out(f"spheres-{name}", "spheres.usda")
        c.add(Case(f"spheres-{name}", "meshes", ["spheres", path, "-o", spheres_out, "--count", "2",
                                                "--method", "coverage"],
                   expect, present=[spheres_out] if expect == "ok" else [], forbidden=forbidden))


#: (command words, bad option words): each must be refused with exit 2 before any work
BAD_OPTIONS = {
    "light": [["--rotate", "nan"], ["--rotate", "inf"], ["--lobes", "0"], ["--lobes", "-3"], ["--lobes", "100000"],
              ["--levels", "-1"], ["--levels", "99"], ["--base-size", "7"], ["--base-size", "0"],
              ["--base-size", "1048576"], ["--max-error", "nan"], ["--max-error", "-1"], ["--max-error", "0"],
              ["--sharpness", "1,nan"], ["--sharpness", "abc"], ["--sharpness", "-5"], ["--sharpness", ""],
              ["--sharpness-range", "10", "1"], ["--sharpness-range", "0", "nan"], ["--lobes", "2", "--max-error", "0.1"]],
    "scene": [["--rotate", "nan"], ["--fov", "0"], ["--fov", "180"], ["--fov", "nan"], ["--material", "ggx:roughness=nan"],
              ["--material", "ggx:roughness=-1"], ["--material", "nosuchmodel"], ["--material", "ggx:bogus=1"],
              ["--material", "ggx:roughness"], ["--material", "ggx:roughness=inf"]],
    "ssdf": [["-r", "8x"], ["-r", "0"], ["-r", "100000"], ["--stored-resolution", "0"], ["--quantization", "12"],
             ["--box", "0", "0", "0", "nan", "1", "1"], ["--box", "1", "1", "1", "0", "0", "0"], ["--dims", "0", "1", "1"],
             ["--dims", "100000", "100000", "100000"], ["--lightmap-size", "-4"], ["--threads", "0"]],
    "brdf": [["--lobes", "0"], ["--lobes", "9"], ["--resolution", "8x"], ["--resolution", "0x4"],
             ["--resolution", "100000x100000"], ["--model", "merl"]],
    "render": [["--exposure", "inf"], ["--exposure", "nan"], ["--size", "8x"], ["--size", "0x0"], ["--size", "100000x100000"],
               ["--spp", "0"], ["--spp", "-1"], ["--frames", "5:1"], ["--frames", "a:b"], ["--time", "nan"],
               ["--fps", "0"], ["--lobes", "0"]],
    "bake": [["--lobes", "0"], ["--max-error", "nan"], ["--base-size", "3"], ["--brdf-lobes", "9"], ["--brdf-resolution", "8x"],
             ["--ssdf-resolution", "2"], ["--lightmap-size", "0"], ["--occluder-spheres", "0"], ["--threads", "0"],
             ["--scheduler", "not a url"]],
}


def option_cases(c: Corpus, env: str, mesh: str, baked_layer: str, scene: str):
    """Out-of-range, NaN and malformed option values: a usage error (exit 2) naming the option."""
    for command, variants in BAD_OPTIONS.items():
        for i, extra in enumerate(variants):
            case_id = f"opt-{command}-{i:02d}"
            if command == "light":
                argv = ["light", env, "-o", c.out(case_id, "light")]
            elif command == "scene":
                argv = ["scene", "--env", env, "--mesh", mesh, "-o", c.out(case_id, "s.usda")]
            elif command == "ssdf":
                argv = ["ssdf", mesh, "-o", c.out(case_id, "ssdf")]
            elif command == "brdf":
                argv = ["brdf", "-o", c.out(case_id, "lut.exr")]
            elif command == "render":
                argv = ["render", baked_layer, "-o", c.out(case_id, "r.png")]
            else:
                argv = ["bake", scene, "-o", c.out(case_id, "baked")]
            c.add(Case(case_id, "options", argv + extra, "error", exit=(2,)))


# -- USD scenes ----------------------------------------------------------------------------------
SCENE_TEMPLATE = """#usda 1.0
(
    defaultPrim = "World"
    upAxis = "Y"
    metersPerUnit = 1
{header}
)

def Xform "World"
{{
    def DomeLight "Dome"
    {{
        asset inputs:texture:file = @{texture}@
        token inputs:texture:format = "latlong"
    }}

    def Camera "Camera"
    {{
        float focalLength = {focal}
        float horizontalAperture = 20.955
        float verticalAperture = 15.2908
        double3 xformOp:translate = (0.5, 1.5, 6)
        uniform token[] xformOpOrder = ["xformOp:translate"]
    }}

    def Mesh "Box" (
        prepend apiSchemas = ["MaterialBindingAPI"]
    )
    {{
        int[] faceVertexCounts = {counts}
        int[] faceVertexIndices = {indices}
        point3f[] points = {points}
        uniform token subdivisionScheme = "none"
        rel material:binding = </World/Looks/Mat>
    }}

    def Mesh "Floor"
    {{
        int[] faceVertexCounts = [4]
        int[] faceVertexIndices = [0, 1, 2, 3]
        point3f[] points = [(-3, 0, -3), (-3, 0, 3), (3, 0, 3), (3, 0, -3)]
        uniform token subdivisionScheme = "none"
    }}

    def Scope "Looks"
    {{
        def Material "Mat"
        {{
            token outputs:surface.connect = </World/Looks/Mat/Surface.outputs:surface>

            def Shader "Surface"
            {{
                uniform token info:id = "UsdPreviewSurface"
                color3f inputs:diffuseColor = (0.5, 0.5, 0.5)
                float inputs:roughness = {roughness}
                float inputs:metallic = 0
                token outputs:surface
            }}
        }}
    }}
{extra}
}}
"""

CUBE_COUNTS = "[4, 4, 4, 4, 4, 4]"
CUBE_INDICES = "[0, 2, 3, 1, 4, 5, 7, 6, 0, 1, 5, 4, 2, 6, 7, 3, 0, 4, 6, 2, 1, 3, 7, 5]"
CUBE_POINTS = ("[(0, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 1), (1, 0, 0), (1, 0, 1), (1, 1, 0), (1, 1, 1)]")


def scene_text(**overrides) -> str:
    fields = dict(header="", texture="./env.hdr", focal=50, counts=CUBE_COUNTS, indices=CUBE_INDICES,
                  points=CUBE_POINTS, roughness=0.4, extra="")
    fields.update(overrides)
    return SCENE_TEMPLATE.format(**fields)


def scene_variants(c: Corpus, scenes: Path) -> dict:
    """name -> (scene path, expected class of reading it for a bake, forbidden paths)."""
    outside_map = write_image(str(c.outside / "secret.hdr"), latlong())
    variants = {
        "good": (scene_text(), "ok", []),
        "sublayer_passwd": (scene_text(header='    subLayers = [@/etc/passwd@]'), "error", ["/etc/passwd"]),
        "sublayer_dev_zero": (scene_text(header='    subLayers = [@/dev/zero@]'), "error", ["/dev/zero"]),
        "sublayer_url": (scene_text(header='    subLayers = [@http://127.0.0.1:9/x.usda@]'), "error", []),
        "sublayer_self": (scene_text(header='    subLayers = [@./sublayer_self.usda@]'), "error", []),
        "sublayer_missing": (scene_text(header='    subLayers = [@./nothing.usda@]'), "error", []),
        "sublayer_outside": (scene_text(header=f'    subLayers = [@{c.outside}/other.usda@]'), "error",
                             [f"{c.outside}/other.usda"]),
        "texture_passwd_rel": (scene_text(texture="../../../../../../../../etc/passwd"), "error", ["/etc/passwd"]),
        "texture_passwd_abs": (scene_text(texture="/etc/passwd"), "error", ["/etc/passwd"]),
        "texture_dev_zero": (scene_text(texture="/dev/zero"), "error", ["/dev/zero"]),
        "texture_dev_urandom": (scene_text(texture="/dev/urandom"), "error", ["/dev/urandom"]),
        "texture_outside": (scene_text(texture=outside_map), "error", [outside_map]),
        "texture_missing": (scene_text(texture="./no-map.hdr"), "error", []),
        "texture_fifo": (scene_text(texture="./fifo.hdr"), "error", []),
        "texture_folder": (scene_text(texture="./"), "error", []),
        "texture_random": (scene_text(texture="./random.hdr"), "error", []),
        "focal_zero": (scene_text(focal=0), "error", []),
        "focal_nan": (scene_text(focal="nan"), "error", []),
        "roughness_nan": (scene_text(roughness="nan"), "error", []),
        "roughness_inf": (scene_text(roughness="inf"), "error", []),
        "counts_mismatch": (scene_text(counts="[4, 4, 4]"), "error", []),
        "index_past": (scene_text(indices=CUBE_INDICES.replace("5]", "99]")), "error", []),
        "index_negative": (scene_text(indices=CUBE_INDICES.replace("[0,", "[-1,")), "error", []),
        "points_nan": (scene_text(points=CUBE_POINTS.replace("(0, 0, 0)", "(nan, 0, 0)")), "error", []),
        "points_inf": (scene_text(points=CUBE_POINTS.replace("(0, 0, 0)", "(inf, 0, 0)")), "error", []),
        "counts_zero": (scene_text(counts="[0, 4, 4, 4, 4, 4]"), "error", []),
        "counts_negative": (scene_text(counts="[-4, 4, 4, 4, 4, 4]"), "error", []),
        "reference_passwd": (scene_text(extra='    def "Ref" (\n        prepend references = @/etc/passwd@\n    )\n    {\n    }\n'),
                             "error", ["/etc/passwd"]),
        "reference_cycle": (scene_text(extra='    def "Ref" (\n        prepend references = @./reference_cycle.usda@</World>\n    )\n    {\n    }\n'),
                            "error", []),
        "payload_outside": (scene_text(extra=f'    def "Pay" (\n        prepend payload = @{c.outside}/other.usda@\n    )\n    {{\n    }}\n'),
                            "error", [f"{c.outside}/other.usda"]),
    }
    (c.outside / "other.usda").write_text(scene_text())
    out = {}
    for name, (text, expect, forbidden) in variants.items():
        path = scenes / f"{name}.usda"
        path.write_text(text)
        out[name] = (str(path), expect, forbidden)
    out["not_usd"] = (c.write("not_usd.usda", "#usda 1.0\n(\n  garbage {{{{\n", scenes), "error", [])
    out["binary_random"] = (c.write("random.usdc", b"PXR-USDC" + c.random_bytes(200), scenes), "error", [])
    out["empty_file"] = (c.write("empty.usda", b"", scenes), "error", [])
    out["no_dome"] = (c.write("no_dome.usda", scene_text().replace('def DomeLight "Dome"', 'def Xform "Dome"'), scenes),
                      "error", [])
    out["fifo_scene"] = (c.special("scenes/fifo.usda", "fifo"), "error", [])
    return out


def scene_cases(c: Corpus):
    """Every scene variant through ``sgbake bake --dry-run`` (reading and planning) and
    ``sgbake validate`` of the scene itself."""
    scenes = c.inputs / "scenes"
    scenes.mkdir(exist_ok=True)
    write_image(str(scenes / "env.hdr"), latlong())
    (scenes / "random.hdr").write_bytes(c.random_bytes(300))
    os.mkfifo(scenes / "fifo.hdr")
    for name, (path, expect, forbidden) in scene_variants(c, scenes).items():
        c.add(Case(f"plan-{name}", "scenes", ["bake", path, "-o", c.out(f"plan-{name}", "baked"), "--dry-run"],
                   expect, forbidden=forbidden))
        c.add(Case(f"render-scene-{name}", "scenes",
                   ["render", path, "-o", c.out(f"render-scene-{name}", "r.png"), "--size", "16x12", "--lobes", "2"],
                   expect, forbidden=forbidden,
                   present=[str(c.root / "out" / f"render-scene-{name}" / "r.png")] if expect == "ok" else []))
    return scenes


# -- baked layers and their assets ----------------------------------------------------------------
BAKE_OPTIONS = ["--lobes", "4", "--ssdf-resolution", "8", "--brdf-resolution", "8x4", "--base-size", "16"]


def bake_good_scene(c: Corpus, python: str) -> Path:
    """A small real bake of the good scene (``sgbake bake`` as a user runs it); its folder."""
    import subprocess

    folder = c.inputs / "bake"
    folder.mkdir(exist_ok=True)
    (folder / "scene.usda").write_text(scene_text())
    write_image(str(folder / "env.hdr"), latlong())
    subprocess.run([python, "-m", "sgbake", "-q", "bake", str(folder / "scene.usda"), "-o", str(folder / "baked")]
                   + BAKE_OPTIONS, check=True, capture_output=True, timeout=600)
    return folder


def _first_asset(layer_text: str, prop: str) -> str:
    import re

    m = re.search(rf"asset {re.escape(prop)} = @([^@]+)@", layer_text)
    return m.group(1)


def _sub(text: str, pattern: str, replacement: str) -> str:
    import re

    new, n = re.subn(pattern, replacement, text, count=1)
    if n != 1:
        raise ValueError(f"corpus pattern {pattern!r} matched nothing in the baked layer")
    return new


def layer_mutations(text: str, outside: Path) -> dict:
    """name -> mutated layer text: retyped, inconsistent or out-of-range sgbake properties."""
    amp = r"(color3f\[\] sgbake:lobes:amplitude = \[\()([-0-9.e]+)"
    sharp = r"(float\[\] sgbake:lobes:sharpness = \[)([-0-9.e]+)"
    vis = r"asset sgbake:visibility:file = @[^@]+@"
    return {
        "axis_string": _sub(text, r"vector3f\[\] sgbake:lobes:axis = \[[^\]]*\]", 'string sgbake:lobes:axis = "up"'),
        "axis_short": _sub(text, r"(vector3f\[\] sgbake:lobes:axis = \[)\([^)]*\), ", r"\1"),
        "axis_nan": _sub(text, r"(vector3f\[\] sgbake:lobes:axis = \[\()[-0-9.e]+", r"\1nan"),
        "axis_zero": _sub(text, r"(vector3f\[\] sgbake:lobes:axis = \[)\([^)]*\)", r"\1(0, 0, 0)"),
        "amplitude_nan": _sub(text, amp, r"\1nan"),
        "amplitude_inf": _sub(text, amp, r"\1inf"),
        "amplitude_negative": _sub(text, amp, r"\1-5"),
        "sharpness_nan": _sub(text, sharp, r"\1nan"),
        "sharpness_negative": _sub(text, sharp, r"\1-2"),
        "sharpness_zero": _sub(text, sharp, r"\g<1>0"),
        "sharpness_short": _sub(text, r"(float\[\] sgbake:lobes:sharpness = \[)[-0-9.e]+, ", r"\1"),
        "options_not_json": _sub(text, r"string options = '[^']*'", "string options = '{not json'"),
        "stages_not_json": _sub(text, r"string stages = '[^']*'", "string stages = '[1, 2'"),
        "prefiltered_sharpness_nan": _sub(text, r"(float\[\] sgbake:prefiltered:sharpness = \[)[-0-9.e]+", r"\1nan"),
        "prefiltered_sharpness_empty": _sub(text, r"float\[\] sgbake:prefiltered:sharpness = \[[^\]]*\]",
                                            "float[] sgbake:prefiltered:sharpness = []"),
        "base_size_zero": _sub(text, r"sgbake:prefiltered:baseSize = \d+", "sgbake:prefiltered:baseSize = 0"),
        "visibility_passwd": _sub(text, vis, "asset sgbake:visibility:file = @/etc/passwd@"),
        "visibility_dev_zero": _sub(text, vis, "asset sgbake:visibility:file = @/dev/zero@"),
        "visibility_escape": _sub(text, vis, "asset sgbake:visibility:file = @../../../../../../../../../etc/passwd@"),
        "visibility_outside": _sub(text, vis, f"asset sgbake:visibility:file = @{outside}/secret.hdr@"),
        "visibility_missing": _sub(text, vis, "asset sgbake:visibility:file = @./assets/none.ssdf.exr@"),
        "prefiltered_missing": _sub(text, r"asset sgbake:prefiltered:file = @[^@]+@",
                                    "asset sgbake:prefiltered:file = @./assets/none.exr@"),
        "brdf_passwd": _sub(text, r"asset sgbake:brdf:file = @[^@]+@", "asset sgbake:brdf:file = @/etc/passwd@"),
        "resolution_zero": _sub(text, r"sgbake:visibility:resolution = \d+", "sgbake:visibility:resolution = 0"),
        "resolution_huge": _sub(text, r"sgbake:visibility:resolution = \d+", "sgbake:visibility:resolution = 1000000"),
        "samples_count_wrong": _sub(text, r"sgbake:visibility:samples = \d+", "sgbake:visibility:samples = 7"),
        "domain_bogus": _sub(text, r'sgbake:visibility:domain = "\w+"', 'sgbake:visibility:domain = "galaxy"'),
        "format_version_future": _sub(text, r"uniform int sgbake:formatVersion = 1", "uniform int sgbake:formatVersion = 999"),
        "brdf_lobes_zero": _sub(text, r"sgbake:brdf:lobes = \d+", "sgbake:brdf:lobes = 0"),
        "st_index_past": _sub(text, r"(int\[\] primvars:sgbake:st:indices = \[)\d+", r"\g<1>99999"),
        "scene_passwd": _sub(text, r"@\.\./scene\.usda@", "@/etc/passwd@"),
        "scene_dev_zero": _sub(text, r"@\.\./scene\.usda@", "@/dev/zero@"),
        "scene_url": _sub(text, r"@\.\./scene\.usda@", "@http://127.0.0.1:9/scene.usda@"),
        "scene_self": _sub(text, r"@\.\./scene\.usda@", "@./scene.sgbake.usda@"),
        "scene_missing": _sub(text, r"@\.\./scene\.usda@", "@../nothing.usda@"),
    }


def asset_damage(c: Corpus, baked: Path) -> dict:
    """name -> function(copy of the baked folder): damage to the published files themselves."""
    def npz(folder):
        return next(folder.glob("assets/ssdf-*/*.samples.npz"))

    def exr(folder, pattern):
        return next(folder.glob(f"assets/{pattern}"))

    def cut(path):
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])

    def flip(path, at=None, n=64):
        data = bytearray(path.read_bytes())
        start = len(data) // 2 if at is None else at
        for i in range(start, min(start + n, len(data))):
            data[i] ^= 0x5A
        path.write_bytes(bytes(data))

    def replace_npz(path, **arrays):
        os.unlink(path)  # a new inode: the cache entry it was linked to stays intact
        with open(path, "wb") as f:
            np.savez(f, **arrays)

    def wrong_shape(folder):
        replace_npz(npz(folder), positions=np.zeros((5, 2), np.float32), normals=np.zeros((5, 2), np.float32))

    def pickled(folder):
        replace_npz(npz(folder), positions=np.array([{"x": 1}, None], dtype=object))

    def unlinked(fn):
        def damage(folder, fn=fn):
            for path in folder.glob("assets/*/*"):
                data = path.read_bytes()
                os.unlink(path)
                path.write_bytes(data)  # own inode: damage reaches the asset, not the cache entry
            fn(folder)
        return damage

    return {
        "npz_cut": unlinked(lambda f: cut(npz(f))),
        "npz_wrong_shape": wrong_shape,
        "npz_pickled": pickled,
        "npz_flipped": unlinked(lambda f: flip(npz(f))),
        "prefiltered_flipped": unlinked(lambda f: flip(exr(f, "prefiltered-*/prefiltered.exr"))),
        "prefiltered_header_flipped": unlinked(lambda f: flip(exr(f, "prefiltered-*/prefiltered.exr"), at=40, n=16)),
        "prefiltered_cut": unlinked(lambda f: cut(exr(f, "prefiltered-*/prefiltered.exr"))),
        "ssdf_flipped": unlinked(lambda f: flip(exr(f, "ssdf-*/*.ssdf.exr"))),
        "ssdf_cut": unlinked(lambda f: cut(exr(f, "ssdf-*/*.ssdf.exr"))),
        "brdf_flipped": unlinked(lambda f: flip(exr(f, "brdf-*/*.exr"))),
        "brdf_empty": unlinked(lambda f: exr(f, "brdf-*/*.exr").write_bytes(b"")),
        "assets_deleted": lambda f: __import__("shutil").rmtree(f / "assets"),
        "ssdf_replaced_by_fifo": unlinked(lambda f: (os.unlink(p := exr(f, "ssdf-*/*.ssdf.exr")), os.mkfifo(p))),
        "chain_ktx2_flipped": unlinked(lambda f: flip(exr(f, "prefiltered-*/prefiltered.ktx2"))),
        "ssdf_ktx2_flipped": unlinked(lambda f: flip(exr(f, "ssdf-*/*.ssdf.ktx2"), n=8)),
        "brdf_ktx2_flipped": lambda f: flip(next(f.glob("*.brdf.ktx2")), n=8),
        "ssdf_ktx2_deleted": unlinked(lambda f: os.unlink(exr(f, "ssdf-*/*.ssdf.ktx2"))),
        "manifest_not_json": lambda f: next(f.glob("*.sgbake.json")).write_text("{not json"),
        "manifest_other_layer": lambda f: (lambda p: p.write_text(_other_layer(p.read_text())))(
            next(f.glob("*.sgbake.json"))),
        "layer_truncated": lambda f: (lambda p: p.write_text(p.read_text()[:300]))(next(f.glob("*.sgbake.usda"))),
        "layer_empty": lambda f: next(f.glob("*.sgbake.usda")).write_text(""),
    }


def _other_layer(text: str) -> str:
    """A manifest that names another bake's layer hash."""
    import json

    data = json.loads(text)
    data["layerSha256"] = "0" * 64
    return json.dumps(data)


def baked_cases(c: Corpus, python: str):
    """Every damaged copy of one real bake through ``sgbake validate`` and ``sgbake render``."""
    import shutil

    source = bake_good_scene(c, python)
    layer_name = "scene.sgbake.usda"
    text = (source / "baked" / layer_name).read_text()
    variants = {}
    for name, mutated in layer_mutations(text, c.outside).items():
        variants[name] = ("layer", mutated)
    for name, damage in asset_damage(c, source / "baked").items():
        variants[name] = ("asset", damage)
    for name, (kind, change) in variants.items():
        folder = c.inputs / "baked-copies" / name
        shutil.copytree(source, folder, symlinks=True)
        if kind == "layer":
            (folder / "baked" / layer_name).write_text(change)
        else:
            change(folder / "baked")
        layer = str(folder / "baked" / layer_name)
        forbidden = [p for p in SYSTEM_TARGETS if p in name.replace("_", "/") or
                     (p == "/etc/passwd" and ("passwd" in name or "escape" in name))]
        forbidden += ["/dev/zero"] if "dev_zero" in name else []
        c.add(Case(f"validate-{name}", "baked", ["validate", layer, "--no-usd"], "invalid", exit=(1,),
                   forbidden=forbidden))
        c.add(Case(f"render-{name}", "baked", ["render", layer, "-o", c.out(f"render-{name}", "r.png"),
                                               "--size", "16x12"], "error", forbidden=forbidden))
    good = str(source / "baked" / layer_name)
    c.add(Case("validate-good", "baked", ["validate", good, "--no-usd"], "ok"))
    c.add(Case("render-good", "baked", ["render", good, "-o", c.out("render-good", "r.png"), "--size", "16x12"], "ok",
               present=[str(c.root / "out" / "render-good" / "r.png")]))
    return source


# -- GLSL sources --------------------------------------------------------------------------------
def glsl_cases(c: Corpus):
    """The bundler given hostile sources and defines: includes that leave the allowed folders,
    devices, FIFOs, cycles, binary files, and defines that would inject lines."""
    src = c.inputs / "glsl"
    src.mkdir(exist_ok=True)
    (c.outside / "secret.glsl").write_text("// outside\n")
    sources = {
        "include_passwd": ('#include "/etc/passwd"\nvoid main() {}\n', ["/etc/passwd"]),
        "include_escape": ('#include "../../../../../../../../etc/passwd"\nvoid main() {}\n', ["/etc/passwd"]),
        "include_outside": (f'#include "{c.outside}/secret.glsl"\nvoid main() {{}}\n', [str(c.outside / "secret.glsl")]),
        "include_dev_zero": ('#include "/dev/zero"\nvoid main() {}\n', ["/dev/zero"]),
        "include_self": ('#include "include_self.frag"\nvoid main() {}\n', []),
        "include_missing": ('#include "nothing.glsl"\nvoid main() {}\n', []),
        "include_fifo": ('#include "pipe.glsl"\nvoid main() {}\n', []),
        "include_folder": ('#include "folder.glsl"\nvoid main() {}\n', []),
        "include_unterminated": ('#include "sgbake/sg.glsl\nvoid main() {}\n', []),
        "include_angle_passwd": ("#include </etc/passwd>\nvoid main() {}\n", ["/etc/passwd"]),
        "include_link_out": ('#include "link.glsl"\nvoid main() {}\n', ["/etc/passwd"]),
    }
    os.mkfifo(src / "pipe.glsl")
    (src / "folder.glsl").mkdir()
    os.symlink("/etc/passwd", src / "link.glsl")
    for name, (text, forbidden) in sources.items():
        entry = src / f"{name}.frag"
        entry.write_text(text)
        c.add(Case(f"glsl-{name}", "glsl", ["glsl", "bundle", str(entry), "-o", c.out(f"glsl-{name}", "b.glsl")],
                   "error", forbidden=forbidden))
    binary = c.write("glsl/binary.frag", c.random_bytes(300))
    c.add(Case("glsl-binary_entry", "glsl", ["glsl", "bundle", binary, "-o", c.out("glsl-binary_entry", "b.glsl")], "error"))
    c.add(Case("glsl-entry_fifo", "glsl", ["glsl", "bundle", str(src / "pipe.glsl"), "-o",
                                           c.out("glsl-entry_fifo", "b.glsl")], "error"))
    defines = {"newline": "X=1\n#error injected", "cr": "X=1\r#error injected", "nul": "X=1\x00y",
               "continuation": "X=1\\", "bad_name": "1X=2", "empty_name": "=3", "space_name": "A B=1"}
    for name, value in defines.items():
        c.add(Case(f"glsl-define_{name}", "glsl", ["glsl", "bundle", "-D", value, "-o",
                                                  c.out(f"glsl-define_{name}", "b.glsl")], "error", exit=(2,)))
    c.add(Case("glsl-ok", "glsl", ["glsl", "bundle", "-o", c.out("glsl-ok", "b.glsl")], "ok",
               present=[c.out("glsl-ok", "b.glsl")]))


FAMILIES = ("images", "meshes", "options", "scenes", "baked", "glsl")


def build(root: Path, families=FAMILIES, python: str = "python") -> Corpus:
    """The corpus of ``families`` in ``root``."""
    c = Corpus(root)
    images = image_files(c)
    meshes = mesh_files(c)
    env, mesh = images["good_hdr"][0], meshes["good_obj"][0]
    if "images" in families:
        image_cases(c, images, mesh)
    if "meshes" in families:
        mesh_cases(c, meshes, env)
    if "scenes" in families or "options" in families:
        before = len(c.cases)
        scenes = scene_cases(c)
        if "scenes" not in families:
            del c.cases[before:]
        if "options" in families:
            option_cases(c, env, mesh, str(scenes / "good.usda"), str(scenes / "good.usda"))
    if "baked" in families:
        baked_cases(c, python)
    if "glsl" in families:
        glsl_cases(c)
    return c
