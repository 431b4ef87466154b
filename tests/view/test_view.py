"""``sgbake view``: the page in a real headless Chromium (Debian's package; WebGL2 through
SwiftShader), its first frame against ``sgbake render`` of the same bake, camera and size.

The page draws from the manifest, the KTX2 files and the ES 3.00 bundle; ``sgbake render`` from
the baked layer and its EXRs through OpenGL 4.5 on Mesa: two consumers, two drivers, one runtime.
They are compared on display values (the render's EXR tone mapped by sgbake.render.tonemap, as its
PNGs are) over the pixels the render covers; the page's backdrop against the chain's level 0
sampled by the Python twin of the runtime's lookup (sgbake.lighting.chain).
"""

from __future__ import annotations

import base64
import http.server
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import bake_example, require_or_skip

#: Small settings, so each bake takes seconds; visibility fine enough (12^2 directions a sample, 8
#: lobes) that a lightmap texel the two rasterizers assign differently at its edge differs by a
#: shade, not by black against lit (as it can with 4^2 directions and 2 lobes).
SMALL = dict(lobes=8, base_size=32, brdf_resolution=(8, 8), brdf_lobes=2, ssdf_resolution=12)
#: WebGL2 without a GPU: ANGLE on SwiftShader (the flags the issue checked Chromium 156 with).
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--force-device-scale-factor=1", "--enable-logging=stderr", "--v=0", "--no-first-run",
                  "--disable-gpu-shader-disk-cache")
SIZE = (128, 96)
#: The target of the comparison: 2 % relative RMSE of display values, away from the reference's
#: hard edges (:func:`hard_edges`) and over every covered pixel. SwiftShader snaps vertices to
#: 1/16 pixel (GL_SUBPIXEL_BITS 4), llvmpipe to 1/256 (8), so a pixel whose centre lies within
#: 1/16 pixel of a silhouette may go to different triangles, black rim against lit floor: 4 or 5
#: such pixels at any size, 2.7 % of the studio view at 128 x 96, 1.07 % at 256 x 192 (the size
#: the studio comparison runs at; docs/decisions/181-viewer-silhouettes.md).
TOLERANCE = 0.02
STUDIO_SIZE = (256, 192)


@pytest.fixture(scope="module")
def chromium() -> str:
    exe = shutil.which("chromium")
    if exe is None:
        require_or_skip("chromium not found (scripts/setup installs Debian's chromium package)")
    return exe


def _bake(name, root, **options):
    bake_example(name, root, dict(SMALL, **options))
    return root / "baked" / name


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    """The studio example (a gold torus on a floor), texel-domain SSDFs."""
    return _bake("studio", tmp_path_factory.mktemp("view"), visibility="texel")


@pytest.fixture(scope="module")
def spheres(tmp_path_factory):
    """The spheres example, vertex-domain SSDFs."""
    return _bake("spheres", tmp_path_factory.mktemp("view"), visibility="vertex")


@pytest.fixture(scope="module")
def occluded(tmp_path_factory):
    """The spheres example with the middle sphere marked moving (``sgbake:dynamic``, authored with
    plain pxr): 8 fitted occluder spheres in its own frame shade the other meshes at run time."""
    from pxr import Sdf, Usd

    from sgbake.scene.bake import bake_scene
    from sgbake.scene.examples import build_example
    from sgbake.scene.plan import BakeOptions

    root = tmp_path_factory.mktemp("view")
    scene = build_example("spheres", root / "scene", detail=0.25)
    stage = Usd.Stage.Open(str(scene))
    stage.GetPrimAtPath(MOVING).CreateAttribute("sgbake:dynamic", Sdf.ValueTypeNames.Bool, custom=True).Set(True)
    stage.GetRootLayer().Save()
    bake_scene(scene, root / "baked", BakeOptions(**SMALL, visibility="vertex", occluder_spheres=8), jobs=1)
    return root / "baked"


#: The prim the occluder test marks moving.
MOVING = "/World/Geometry/Sphere2"


def _sgbake(*args, expect=0):
    proc = subprocess.run([sys.executable, "-m", "sgbake", *map(str, args)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == expect, proc.stderr
    return proc


def _layer(baked: Path) -> Path:
    return next(baked.glob("*.sgbake.usda"))


def _server(folder, results, done):
    """A static server of ``folder`` that takes the page's report (POST /report)."""

    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, directory=str(folder), **kwargs)

        def log_message(self, format, *args):  # noqa: A002
            pass

        def do_GET(self):
            if self.path.startswith("/index.html"):
                results.setdefault("requested", time.perf_counter())
            super().do_GET()

        def do_POST(self):
            body = self.rfile.read(int(self.headers["Content-Length"]))
            results["reported"] = time.perf_counter()
            results["report"] = json.loads(body)
            self.send_response(204)
            self.end_headers()
            done.set()

    return http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)


def open_page(chromium, folder, query="", size=SIZE, timeout=300) -> dict:
    """Load the page in headless Chromium until it reports its first frame: ``{"image": (H, W, 3)
    float64 display values or None, "stats", "console": Chromium's log lines, "seconds": from the
    request of index.html to the report}``."""
    from PIL import Image

    results, done = {}, threading.Event()
    server = _server(folder, results, done)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    port = server.server_address[1]
    url = f"http://127.0.0.1:{port}/index.html?width={size[0]}&height={size[1]}&report=/report&{query}"
    with tempfile.TemporaryDirectory() as profile, tempfile.TemporaryFile("w+") as log:
        proc = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                 f"--window-size={size[0]},{size[1]}", url],
                                stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)
        try:
            arrived = done.wait(timeout)
        finally:
            os.killpg(proc.pid, signal.SIGTERM)  # the browser and the helpers it started
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(30)
            server.shutdown()
            server.server_close()
        log.seek(0)
        console = log.read().splitlines()
    assert arrived, "the page sent no report:\n" + "\n".join(console[-30:])
    report = results["report"]
    image = None
    if report["image"]:
        png = base64.b64decode(report["image"].split(",", 1)[1])
        image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), np.float64) / 255.0
    return {"image": image, "stats": report["stats"], "console": console,
            "seconds": results["reported"] - results["requested"]}


def webgl_problems(page) -> list:
    """The page's own reports (GL errors, shader logs, failures) and Chromium's WebGL messages,
    less the driver's performance notices (KHR_debug type PERFORMANCE, e.g. "GPU stall due to
    ReadPixels" when the test reads the canvas back under load): advice, not an error."""
    lines = [line for line in page["console"]
             if ("sgbake view:" in line or "WebGL" in line or "GL_INVALID" in line or "GL ERROR" in line)
             and not ("GL Driver Message (" in line and ", Performance," in line)]
    return list(page["stats"].get("problems", [])) + lines


def render_reference(baked, tmp, size=SIZE, *options):
    """``sgbake render`` of the bake at ``size`` (and ``options``): linear RGBA (H, W, 4)."""
    from sgbake.io.images import read_image

    out = tmp / f"render-{baked.name}{''.join(options)}.exr"
    _sgbake("render", _layer(baked), "-o", out, "--size", f"{size[0]}x{size[1]}", "-q", "--overwrite", *options)
    image, _ = read_image(out)
    return image


def display(linear, exposure):
    """Display values as the render's PNG holds them (8 bits)."""
    from sgbake.render.tonemap import tonemap, to_uint8

    return to_uint8(tonemap(linear, exposure)) / 255.0


def hard_edges(display_values, jump: float = 0.25):
    """Pixels of the reference whose 3 x 3 neighbourhood spans more than ``jump`` in display
    luminance (silhouettes, hard shadow boundaries): where a sub-pixel difference in coverage
    shows as a full step. A mask of the reference alone, so the page cannot move it."""
    from scipy.ndimage import maximum_filter, minimum_filter

    y = display_values.mean(-1)
    return maximum_filter(y, size=3) - minimum_filter(y, size=3) > jump


def relative_rmse(a, b, mask) -> float:
    d = (a - b)[mask]
    return float(np.sqrt(np.sum(d * d) / np.sum(b[mask] ** 2)))


def write_page(baked, out) -> dict:
    proc = _sgbake("view", baked, "-o", out, "--json", "-q")
    return json.loads(proc.stdout)


def backdrop_reference(baked, size=SIZE):
    """The environment behind the scene: the chain's level 0 (read by sgbake.runtime.load from
    the KTX2) at each pixel centre's ray from the scene camera (sgbake.render.camera), looked
    up by the Python twin of the runtime's seamless bilinear filtering, times the light's scale."""
    from sgbake.lighting.chain import PrefilteredEnvironment
    from sgbake.render.camera import Camera
    from sgbake.runtime import load
    from sgbake.scene.read import read_scene

    runtime = load(baked)
    light = runtime.manifest["lighting"]
    chain = PrefilteredEnvironment([m[..., :3].astype(np.float64) for m in runtime.prefiltered],
                                   light["prefiltered"]["levelSharpness"])
    info = read_scene(_layer(baked)).camera
    camera = Camera.from_matrix(info.to_world, info.fov_y, info.near, info.far)
    _, directions = camera.rays(*size)
    rgb = chain.sample_level(0, directions.reshape(-1, 3)) * np.asarray(light["lightScale"]["rgb"])
    return rgb.reshape(size[1], size[0], 3)


def test_studio_page_matches_sgbake_render(chromium, studio, tmp_path, record_property):
    """The gold torus and the floor (texel-domain SSDF, GGX table, metallic workflow) at the
    scene camera, 256 x 192 and -1 EV (the backdrop unclipped): within 2 % of sgbake render on
    display values away from hard edges and over every covered pixel (0.07 % and 1.07 % measured),
    the backdrop within 2 % of the chain it shows, no WebGL error, no shader log."""
    summary = write_page(studio, tmp_path / "page")
    assert summary["command"] == "view" and summary["meshes"] >= 2
    assert "SGBAKE_EXAMPLE_SSDF_TEXEL" in summary["defines"]
    page = open_page(chromium, tmp_path / "page", "exposure=-1", size=STUDIO_SIZE)
    assert webgl_problems(page) == []
    reference = render_reference(studio, tmp_path, STUDIO_SIZE)
    covered = reference[..., 3] > 0.5
    assert 0.2 < covered.mean() < 0.95  # the view shows both the scene and the backdrop
    target = display(reference[..., :3], -1.0)
    smooth = covered & ~hard_edges(target)
    assert smooth.sum() > 0.7 * covered.sum()  # 83 % measured at 128 x 96, more at 256 x 192
    error = relative_rmse(page["image"], target, smooth)
    everywhere = relative_rmse(page["image"], target, covered)
    sky = display(backdrop_reference(studio, STUDIO_SIZE), -1.0)
    assert np.ptp(sky[~covered]) > 0.3  # a gradient, not a clipped white
    backdrop = relative_rmse(page["image"], sky, ~covered & ~hard_edges(target))
    record_property("relative_rmse", error)
    record_property("relative_rmse_all_covered", everywhere)
    record_property("backdrop_relative_rmse", backdrop)
    record_property("load_seconds", page["seconds"])
    print(f"studio: relative RMSE {error:.4f} ({everywhere:.4f} over every covered pixel), backdrop "
          f"{backdrop:.4f}, load {page['seconds']:.2f} s, page stats {page['stats']}")
    assert error <= TOLERANCE
    assert everywhere <= TOLERANCE
    assert backdrop <= TOLERANCE


def test_spheres_page_matches_sgbake_render_in_the_vertex_domain(chromium, spheres, tmp_path):
    """Five glossy spheres on a ground, vertex-domain SSDFs (the corners' USD points as sample ids)."""
    summary = write_page(spheres, tmp_path / "page")
    assert "SGBAKE_EXAMPLE_SSDF_VERTEX" in summary["defines"]
    page = open_page(chromium, tmp_path / "page")
    assert webgl_problems(page) == []
    reference = render_reference(spheres, tmp_path)
    covered = reference[..., 3] > 0.5
    target = display(reference[..., :3], 0.0)
    error = relative_rmse(page["image"], target, covered & ~hard_edges(target))
    everywhere = relative_rmse(page["image"], target, covered)
    print(f"spheres: relative RMSE {error:.4f} ({everywhere:.4f} over every covered pixel), "
          f"load {page['seconds']:.2f} s")
    assert error <= TOLERANCE
    assert everywhere <= TOLERANCE  # 1.7 % measured at 128 x 96


def test_occluder_toggle_matches_sgbake_render(chromium, occluded, tmp_path):
    """Dynamic occluders in the page: the manifest's spheres of the moving sphere, posed at the
    scene's time by sgbake view, applied by the ES 3.00 bundle built with SGBAKE_SHADE_OCCLUDERS.
    With the toggle on the page matches sgbake render, off it matches sgbake render
    --no-occluders (within 2 % away from hard edges: measured 1.03 % either way at the 96 x 72 of
    this test, 0.82 % and 0.81 % at 128 x 96); on the pixels where the spheres' shadow changes the
    render, the page with them is near the render with them (mean display error measured 0.018 at
    128 x 96) and the page without them is not (0.25)."""
    size = (96, 72)
    summary = write_page(occluded, tmp_path / "page")
    assert summary["defines"]["SGBAKE_SHADE_OCCLUDERS"] == 1
    view = json.loads((tmp_path / "page" / "view.json").read_text())
    spheres = {m["prim"]: m["occluders"] for m in view["meshes"]}
    assert spheres[MOVING] == [] and all(len(v) == 8 for k, v in spheres.items() if k != MOVING)
    pages, targets = {}, {}
    for key, query, options in (("on", "", ()), ("off", "occluders=0", ("--no-occluders",))):
        page = open_page(chromium, tmp_path / "page", query, size=size)
        assert webgl_problems(page) == []
        reference = render_reference(occluded, tmp_path, size, *options)
        covered = reference[..., 3] > 0.5
        targets[key], pages[key] = display(reference[..., :3], 0.0), page["image"]
        error = relative_rmse(page["image"], targets[key], covered & ~hard_edges(targets[key]))
        print(f"occluders {key}: relative RMSE {error:.4f} "
              f"({relative_rmse(page['image'], targets[key], covered):.4f} over every covered pixel)")
        assert error <= TOLERANCE
    shadow = np.abs(targets["on"] - targets["off"]).max(-1) > 0.05
    assert shadow.sum() >= 10
    near = np.abs(pages["on"] - targets["on"])[shadow].mean()
    far = np.abs(pages["off"] - targets["on"])[shadow].mean()
    assert near < 0.25 * far, (near, far)


def test_term_toggles(chromium, studio, tmp_path):
    """Diffuse and specular off with no backdrop: every pixel black. The diffuse term with the SSDF
    off: no pixel darker than with it (visibility only removes light from a diffuse surface; the
    specular lobes look the light up toward their visible part, which may be brighter) and the
    floor under the torus brighter."""
    write_page(studio, tmp_path / "page")
    dark = open_page(chromium, tmp_path / "page", "diffuse=0&specular=0&backdrop=0")
    assert webgl_problems(dark) == []
    assert dark["image"].max() == 0.0
    lit = open_page(chromium, tmp_path / "page", "backdrop=0&specular=0")
    open_sky = open_page(chromium, tmp_path / "page", "backdrop=0&specular=0&ssdf=0")
    assert webgl_problems(lit) == [] and webgl_problems(open_sky) == []
    gain = open_sky["image"] - lit["image"]
    assert gain.min() >= -2.0 / 255.0  # 8-bit rounding
    assert gain.max() > 0.05  # the shadow the SSDF casts


def test_bad_input_is_one_line_and_nothing_is_written(tmp_path, studio):
    out = tmp_path / "page"
    proc = _sgbake("view", tmp_path / "missing", "-o", out, expect=1)
    assert proc.stderr.strip().splitlines() == [f"sgbake: error: {tmp_path / 'missing'}: file not found"]
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = _sgbake("view", empty, "-o", out, expect=1)
    assert proc.stderr.strip().startswith(f"sgbake: error: {empty}: expected one *.sgbake.json")
    assert not out.exists()
    write_page(studio, out)
    proc = _sgbake("view", studio, "-o", out, expect=2)
    assert "--overwrite" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_page_files_hold_no_absolute_path(studio, tmp_path):
    """The folder is relocatable: every file it names is relative (the manifest's own rule); and
    it holds nothing of sgbake's own formats (no EXR, NPZ or USD): the page draws from the
    engine output alone."""
    out = tmp_path / "page"
    write_page(studio, out)
    suffixes = {p.suffix for p in out.rglob("*") if p.is_file()}
    assert suffixes <= {".html", ".js", ".json", ".ktx2", ".vert", ".frag", ".bin"}, suffixes
    for path in out.rglob("*"):
        if path.suffix in (".json", ".html", ".js", ".vert", ".frag"):
            text = path.read_text()
            assert str(tmp_path) not in text and str(studio) not in text, path
    view = json.loads((out / "view.json").read_text())
    manifest = json.loads((out / view["manifest"]).read_text())
    chain = manifest["lighting"]["prefiltered"]["texture"]["file"]
    assert (out / "bake" / chain).is_file()
    mesh = view["meshes"][0]
    assert (out / mesh["file"]).stat().st_size == mesh["corners"] * 4 * (3 + 3 + 2 + 1)


def test_serve_answers_on_loopback(studio, tmp_path):
    """``sgbake view --serve`` serves the folder on 127.0.0.1 until stopped (SIGTERM here)."""
    import urllib.request

    out = tmp_path / "page"
    proc = subprocess.Popen([sys.executable, "-m", "sgbake", "view", str(studio), "-o", str(out), "--serve",
                             "--port", "0"], stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        while "serving" not in line:
            line = proc.stderr.readline()
            assert line, "sgbake view --serve stopped before serving"
        url = line.split("serving ", 1)[1].split()[0]
        assert url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(url, timeout=30) as response:
            assert b"viewer.js" in response.read()
    finally:
        proc.terminate()
        assert proc.wait(60) == 0
