"""``sgbake validate``: USD's own validators plus the checks of the sgbake asset contract.

Each problem has a ``code`` (one per kind of corruption, listed in :data:`CHECKS`), the prim or
file it concerns and a one-line message. The checks:

* ``usd``: every ``pxr.UsdValidation`` validator on the composed stage (errors only);
* ``layer``: the file is a readable baked layer with ``customLayerData["sgbake"]`` of this format;
* ``schema``: the DomeLight, every bound Material and every Mesh has its sgbake API applied;
* ``format-version``: ``sgbake:formatVersion`` on each prim is the one this sgbake reads;
* ``token``: tokens hold allowed values;
* ``array-length``: lobe arrays agree in length and are not empty; level counts agree;
* ``non-finite``: no NaN/Inf in any sgbake array;
* ``unit-axis``: lobe axes are unit vectors (within 1e-3: float32 storage is 1e-7, anything
  further was edited or corrupted);
* ``sharpness``: lobe and level sharpness positive, levels increasing;
* ``amplitude``: amplitudes non-negative;
* ``asset-missing``: referenced files exist;
* ``asset-unreadable``: referenced files open and decode (not truncated);
* ``asset-header``: an asset's header matches USD: format version, content, sizes, level sharpness,
  lobe counts, sample counts;
* ``asset-values``: an asset's pixels are finite;
* ``domain``: visibility domain, file and sample count agree with each other and with the mesh;
* ``stale``: ``sgbake:inputHash`` no longer matches the hash of the current inputs.

Warnings (:data:`WARNINGS`; the layer stays valid, ``sgbake validate --strict`` fails on them):

* ``lighting-target``: the bake's lobe fit missed an error target it aimed at (the layer's
  ``customLayerData["sgbake"]["lighting"]``, written by the bake).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

import sgbake.usd  # noqa: F401  (schemas)
from sgbake import FORMAT_VERSION
from sgbake.errors import SgbakeError
from sgbake.usd import _spec as spec
from sgbake.usd._spec import SCHEMAS

CHECKS = ("usd", "layer", "schema", "format-version", "token", "array-length", "non-finite", "unit-axis",
          "sharpness", "amplitude", "asset-missing", "asset-unreadable", "asset-header", "asset-values",
          "domain", "stale")

#: Kinds of warning: a layer with them is valid; ``--strict`` fails it.
WARNINGS = ("lighting-target",)

#: Tolerance on |axis| - 1: float32 storage rounds a unit vector's length by about 1e-7; anything
#: beyond 1e-3 is an edit or a corruption, not rounding.
UNIT_TOLERANCE = 1e-3

#: sgbake.brdf model names whose USD token is spelled differently (tokens are camelCase).
_MODEL_TOKENS = {"blinn-phong": "blinnPhong"}


@dataclasses.dataclass
class Problem:
    code: str
    where: str
    message: str

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    def __str__(self) -> str:
        return f"{self.code}: {self.where}: {self.message}"


@dataclasses.dataclass
class Report:
    """What :func:`validate` found: ``problems`` (each with a ``code`` of :data:`CHECKS`),
    ``checked`` (prims per API) and ``skipped`` (check kinds not run, e.g. ``usd`` with
    ``--no-usd``)."""

    path: str
    problems: list
    checked: dict
    skipped: tuple = ()
    not_drawn: list = dataclasses.field(default_factory=list)
    #: :class:`Problem` records whose code is one of :data:`WARNINGS`.
    warnings: list = dataclasses.field(default_factory=list)

    @property
    def valid(self) -> bool:
        return not self.problems

    def to_json(self) -> dict:
        """The report's figures: ``path``, ``valid``, ``problems``, ``checked``, ``skipped``
        (the ``sgbake validate --json`` object adds the command's keys to these)."""
        return {"path": self.path, "valid": self.valid, "problems": [p.to_json() for p in self.problems],
                "checked": self.checked, "skipped": list(self.skipped),
                "not_drawn": [{"prim": prim, "reason": reason} for prim, reason in self.not_drawn],
                "layer_warnings": [w.to_json() for w in self.warnings]}

    def to_text(self) -> str:
        if self.valid:
            lines = [f"{self.path}: valid ({', '.join(f'{k} {v}' for k, v in self.checked.items())})"]
        else:
            lines = [f"{self.path}: {len(self.problems)} problem(s)"]
            lines += [f"  {p}" for p in self.problems]
        lines += [f"  warning: {w}" for w in self.warnings]
        # what the scene reader did not bake (not a problem: a renderer does not draw it either)
        lines += [f"  not drawn: {prim}: {reason}" for prim, reason in self.not_drawn]
        return "\n".join(lines)

    def to_junit(self, strict: bool = False) -> str:
        """JUnit XML: one test case per check kind of :data:`CHECKS`.

        Warnings are the suite's ``<system-out>`` lines; with ``strict`` (``sgbake validate
        --strict`` exits 1 on them) each kind of :data:`WARNINGS` found is a failing case too.

        A failing case holds one ``<failure>`` (JUnit readers count failures per case): its
        ``message`` says how many problems and names the first, its text lists every problem on
        its own line. A check that did not run is ``<skipped>``. The suite's ``tests``,
        ``failures``, ``errors`` and ``skipped`` attributes count the cases, so they match what a
        reader such as ``junitparser`` counts.
        """
        import xml.etree.ElementTree as ET

        suite = ET.Element("testsuite", name=f"sgbake validate {self.path}")
        failures = skipped = 0
        for code in CHECKS:
            case = ET.SubElement(suite, "testcase", classname="sgbake.validate", name=code, time="0")
            found = [p for p in self.problems if p.code == code]
            if code in self.skipped:
                skipped += 1
                ET.SubElement(case, "skipped", message=f"{code} check not run")
            elif found:
                failures += 1
                first = f"{found[0].where}: {found[0].message}"
                message = first if len(found) == 1 else f"{len(found)} problems; first: {first}"
                failure = ET.SubElement(case, "failure", message=message, type=code)
                failure.text = "\n".join(str(p) for p in found)
        cases = len(CHECKS)
        for code in WARNINGS if strict else ():
            found = [w for w in self.warnings if w.code == code]
            if found:
                cases += 1
                failures += 1
                case = ET.SubElement(suite, "testcase", classname="sgbake.validate", name=code, time="0")
                failure = ET.SubElement(case, "failure", message=f"{len(found)} warning(s); first: "
                                        f"{found[0].where}: {found[0].message}", type=code)
                failure.text = "\n".join(str(w) for w in found)
        if self.warnings:
            ET.SubElement(suite, "system-out").text = "\n".join(f"warning: {w}" for w in self.warnings)
        suite.set("tests", str(cases))
        suite.set("failures", str(failures))
        suite.set("errors", "0")
        suite.set("skipped", str(skipped))
        ET.indent(suite, "  ")
        return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suite, encoding="unicode") + "\n"


def _usd_problems(stage):
    from pxr import UsdValidation

    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    out = []
    for error in context.Validate(stage):
        if error.GetType() != UsdValidation.ValidationErrorType.Error or _sgbake_member(error):
            continue
        sites = [str(s.GetPrim().GetPath()) for s in error.GetSites() if s.GetPrim()]
        where = sites[0] if sites else str(stage.GetRootLayer().identifier)
        out.append(Problem("usd", where, f"{error.GetName()}: {' '.join(error.GetMessage().split())[:300]}"))
    return out


#: sgbake's own data files, which a usdz holds for sgbake's readers: USD's package validator lists
#: only the file types an AR viewer plays (usdz specification, "Usdz Specifics": usd*, png, jpeg,
#: exr, avif, m4a, mp3, wav), so it flags them, though ``sgbake validate`` checks each itself.
_SGBAKE_DATA = (".npz", ".ktx2", ".json")


def _sgbake_member(error) -> bool:
    message = error.GetMessage()
    return error.GetName().endswith("UnsupportedFileExtensionInPackage") and any(
        f"{ext}'" in message for ext in _SGBAKE_DATA)


def _array(value, width=None):
    """A property's values as float64 rows; an empty array for a value that is no number array
    (a retyped property, reported by :func:`_common`'s type check)."""
    empty = np.zeros((0,) if width is None else (0, width))
    if value is None or isinstance(value, (str, bytes)):
        return empty
    try:
        arr = np.asarray(value, np.float64)
        return arr.reshape(-1, width) if width else arr.reshape(-1)
    except (TypeError, ValueError):
        return empty


#: Python types a property of each schema type reads back as (read_properties' conversions).
_NUMERIC = ("float[]", "vector3f[]", "color3f[]", "float4[]", "int[]")


def _check_types(prim, schema, problems):
    """Each authored property holds the schema's type: arrays of numbers, ints, floats, strings."""
    for name, prop in SCHEMAS[schema][1].items():
        value = prim.get(name)
        if value is None:
            continue
        type_name = prop[0]
        if type_name in _NUMERIC:
            ok = not isinstance(value, (str, bytes)) and _array(value).size == np.size(value)
        elif type_name == "int":
            ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
        elif type_name == "float":
            ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
        elif type_name in ("string", "token"):
            ok = isinstance(value, str)
        else:
            ok = True
        if not ok:
            problems.append(Problem("property-type", prim.path, f"{name} holds {type(value).__name__} "
                                                                f"{str(value)[:40]!r}, expected {type_name}"))


def _asset(prim, name, problems):
    """Resolved path of an asset property of a :class:`sgbake.usd.layer.BakedPrim` (None when
    empty); reports a file that does not resolve or does not exist."""
    written = prim.assets.get(name, "")
    if not written:
        return None
    from sgbake.usd import assets

    resolved = prim.get(name)
    if not resolved or not assets.exists(resolved):  # through Ar: a usdz member exists too
        problems.append(Problem("asset-missing", prim.path, f"{name} {written!r} does not exist"))
        return None
    return Path(resolved)


def _read_asset(path, problems, where, *, pixels=True, content=None):
    """Header (and pixels) of an EXR; reports unreadable files, non-finite pixels, format version
    and, when ``content`` is given, a header whose ``sgbake:content`` is not that."""
    from sgbake.io.images import read_attributes, read_image
    from sgbake.usd import assets

    try:
        with assets.local_file(path) as local:  # opened through USD's asset resolver
            header = read_attributes(local)
            data = read_image(local)[0] if pixels else None
    except SgbakeError as exc:
        problems.append(Problem("asset-unreadable", str(path), exc.message))
        return None, None
    if content is not None and header.get("sgbake:content") != content:
        problems.append(Problem("asset-header", str(path), f"sgbake:content is {header.get('sgbake:content')!r}, "
                                                           f"expected {content!r}"))
    version = header.get("sgbake:formatVersion")
    if version != FORMAT_VERSION:
        problems.append(Problem("asset-header", str(path), f"sgbake:formatVersion is {version!r}, "
                                                           f"expected {FORMAT_VERSION} ({where})"))
    if data is not None and not np.all(np.isfinite(data)):
        bad = int((~np.isfinite(data)).sum())
        problems.append(Problem("asset-values", str(path), f"{bad} pixel value(s) are NaN or infinite"))
    return header, data


def _common(prim, schema, problems, counts):
    where = prim.path
    if schema not in prim.schemas:
        problems.append(Problem("schema", where, f"{schema} is not applied"))
    version = prim.get(spec.VERSION)
    if version != FORMAT_VERSION:
        problems.append(Problem("format-version", where, f"sgbake:formatVersion is {version!r}, "
                                                         f"expected {FORMAT_VERSION}"))
    for name, (type_name, _, _, allowed, _) in SCHEMAS[schema][1].items():
        if allowed:
            value = prim.get(name)
            if value is not None and value not in allowed:
                problems.append(Problem("token", where, f"{name} is {value!r}, expected one of {', '.join(allowed)}"))
    _check_types(prim, schema, problems)
    counts[schema] = counts.get(schema, 0) + 1


def _check_dome(prim, problems):
    where = prim.path
    axis = _array(prim.get(spec.LOBES_AXIS), 3)
    sharp = _array(prim.get(spec.LOBES_SHARPNESS))
    amp = _array(prim.get(spec.LOBES_AMPLITUDE), 3)
    if not (len(axis) == len(sharp) == len(amp)) or len(axis) == 0:
        problems.append(Problem("array-length", where, f"lobe arrays have lengths axis {len(axis)}, sharpness "
                                                       f"{len(sharp)}, amplitude {len(amp)} (equal and > 0 expected)"))
    for name, arr in (("axis", axis), ("sharpness", sharp), ("amplitude", amp)):
        if not np.all(np.isfinite(arr)):
            problems.append(Problem("non-finite", where, f"sgbake:lobes:{name} has NaN or infinite values"))
    finite_axis = axis[np.all(np.isfinite(axis), axis=1)] if axis.size else axis
    if finite_axis.size:
        dev = np.abs(np.linalg.norm(finite_axis, axis=1) - 1.0)
        if dev.max() > UNIT_TOLERANCE:
            problems.append(Problem("unit-axis", where, f"{int((dev > UNIT_TOLERANCE).sum())} lobe axis/axes are not "
                                                        f"unit length (worst |axis| - 1 = {dev.max():.3g})"))
    if np.any(sharp[np.isfinite(sharp)] <= 0):
        problems.append(Problem("sharpness", where, "sgbake:lobes:sharpness has values <= 0"))
    if np.any(amp[np.isfinite(amp)] < 0):
        problems.append(Problem("amplitude", where, "sgbake:lobes:amplitude has negative values"))

    levels = _array(prim.get(spec.PREFILTERED_SHARPNESS))
    if not np.all(np.isfinite(levels)):
        problems.append(Problem("non-finite", where, "sgbake:prefiltered:sharpness has NaN or infinite values"))
    elif levels.size and (np.any(levels <= 0) or np.any(np.diff(levels) >= 0)):
        problems.append(Problem("sharpness", where, "sgbake:prefiltered:sharpness must be positive and decreasing "
                                                    "(level 0 sharpest)"))
    if levels.size and not prim.assets.get(spec.PREFILTERED_FILE):
        problems.append(Problem("asset-missing", where, "prefiltered levels are listed but sgbake:prefiltered:file is empty"))
    path = _asset(prim, spec.PREFILTERED_FILE, problems)
    if path is None:
        return
    header, _ = _read_asset(path, problems, where, content="prefiltered-radiance")
    if header is None:
        return
    stored = header.get("sgbake:levelSharpness")
    if stored is None or len(stored) != levels.size or not np.allclose(np.asarray(stored, np.float64), levels, rtol=1e-5):
        problems.append(Problem("asset-header", str(path), f"level sharpness in the header ({stored}) does not "
                                                           f"match sgbake:prefiltered:sharpness ({levels.tolist()})"))
    base = prim.get(spec.PREFILTERED_BASE_SIZE)
    sizes = header.get("sgbake:levelSizes")
    stored_base = sizes[0] if isinstance(sizes, list) and sizes else None
    if base is not None and stored_base is not None and int(stored_base) != int(base):
        problems.append(Problem("asset-header", str(path), f"base size in the file is {stored_base}, USD says {base}"))


def _check_material(prim, problems):
    where = prim.path
    model = prim.get(spec.BRDF_MODEL) or "diffuse"
    path = _asset(prim, spec.BRDF_FILE, problems)
    lobes = prim.get(spec.BRDF_LOBES)
    if model == "diffuse":
        return
    if path is None and not prim.assets.get(spec.BRDF_FILE):
        problems.append(Problem("asset-missing", where, f"model {model} needs sgbake:brdf:file, which is empty"))
        return
    if path is None:
        return
    header, _ = _read_asset(path, problems, where, content="brdf-lut")
    if header is None:
        return
    stored_model = _MODEL_TOKENS.get(header.get("sgbake:model"), header.get("sgbake:model"))
    if stored_model != model:
        problems.append(Problem("asset-header", str(path), f"the table is for {stored_model!r}, USD says {model!r}"))
    if lobes is None or header.get("sgbake:lobes") != lobes:
        problems.append(Problem("asset-header", str(path), f"the table has {header.get('sgbake:lobes')} lobes, "
                                                           f"USD says {lobes}"))


def _check_scene_volume(prim, problems):
    """A moving prim's or an instance's ``sceneFile``: the static scene's probe volume it reads
    the rest of the scene from, present, readable and of the volume domain, with its samples."""
    path = _asset(prim, spec.VISIBILITY_SCENE_FILE, problems)
    _asset(prim, spec.VISIBILITY_SCENE_SAMPLES_FILE, problems)
    if path is None:
        return
    # the header only: every instance names the same volume, and its pixels are the bake's own
    header, _ = _read_asset(path, problems, prim.path, pixels=False)
    if header is not None and header.get("sgbake:domain") != "volume":
        problems.append(Problem("asset-header", str(path), f"sgbake:visibility:sceneFile holds domain "
                                                           f"{header.get('sgbake:domain')!r}, not a probe volume"))


def _check_mesh(prim, problems, shared=None):
    """One mesh's visibility: domain, files, the header against the layer, a shared atlas's
    region; ``shared`` (a dict) keeps what was read of a file that several meshes name (its
    header and the problems found in it, reported once)."""
    shared = {} if shared is None else shared
    where = prim.path
    domain = prim.get(spec.VISIBILITY_DOMAIN) or "none"
    _check_scene_volume(prim, problems)
    path = _asset(prim, spec.VISIBILITY_FILE, problems)
    authored = bool(prim.assets.get(spec.VISIBILITY_FILE))
    if domain == "none":
        if authored:
            problems.append(Problem("domain", where, "domain none, but sgbake:visibility:file is set"))
        return
    if not authored:
        problems.append(Problem("domain", where, f"domain {domain} needs sgbake:visibility:file, which is empty"))
        return
    _asset(prim, spec.VISIBILITY_SAMPLES_FILE, problems)
    samples = prim.get(spec.VISIBILITY_SAMPLES)
    resolution = prim.get(spec.VISIBILITY_RESOLUTION)
    if domain == "vertex" and samples != prim.points:
        problems.append(Problem("domain", where, f"vertex domain with {samples} samples, but the mesh has "
                                                 f"{prim.points} points"))
    if path is None:
        _check_samples(prim, problems)
        return
    if path not in shared:
        found = []
        _check_samples(prim, found)
        shared[path] = (_read_asset(path, found, where)[0], found)
        problems.extend(found)
    header = shared[path][0]
    if header is None:
        return
    _check_region(prim, path, header, problems)
    if header.get("sgbake:domain") != domain:
        problems.append(Problem("asset-header", str(path), f"the file holds domain {header.get('sgbake:domain')!r}, "
                                                           f"USD says {domain!r}"))
    if header.get("sgbake:sampleCount") != samples:
        problems.append(Problem("asset-header", str(path), f"the file has {header.get('sgbake:sampleCount')} samples, "
                                                           f"USD says {samples}"))
    if header.get("sgbake:storedResolution") != resolution:
        problems.append(Problem("asset-header", str(path), f"the file's tiles are {header.get('sgbake:storedResolution')} "
                                                           f"wide, USD says {resolution}"))


def _check_region(prim, path, header, problems):
    """A texel mesh's region of a lightmap atlas shared by several meshes
    (``sgbake:visibility:region``, the file's ``sgbake:regions``): named where the file is shared,
    within the regions the file holds, and absent where the file is the mesh's alone."""
    region = prim.get(spec.VISIBILITY_REGION)
    held = header.get("sgbake:regions")
    region = -1 if region is None else int(region)
    if held is None and region >= 0:
        problems.append(Problem("asset-header", str(path), f"{prim.path} names region {region}, the file is one "
                                                           "mesh's lightmap (no sgbake:regions)"))
    elif held is not None and not 0 <= region < int(held):
        problems.append(Problem("domain", prim.path, f"sgbake:visibility:region is {region}, the shared lightmap "
                                                     f"atlas holds regions 0-{int(held) - 1}"))


def _check_occluders(prim, problems, stage=None):
    """A dynamic mesh's sphere set: an (M, 4) array of finite centres and positive radii, M equal
    to sgbake:occluder:count, one joint per sphere when joints are given, each a joint of the
    mesh's skeleton."""
    where = prim.path
    raw = prim.get(spec.OCCLUDER_SPHERES)
    try:
        spheres = np.asarray([] if raw is None else raw, np.float64).reshape(-1, 4)
    except (TypeError, ValueError):
        problems.append(Problem("occluders", where, "sgbake:occluder:spheres is not a list of (x, y, z, r)"))
        return
    if spheres.shape[0] == 0:
        problems.append(Problem("occluders", where, "SgbakeOccluderAPI with no spheres"))
        return
    if not np.all(np.isfinite(spheres)) or np.any(spheres[:, 3] <= 0.0):
        problems.append(Problem("occluders", where, "sphere centres must be finite and radii positive"))
    count = prim.get(spec.OCCLUDER_COUNT)
    if count != spheres.shape[0]:
        problems.append(Problem("occluders", where, f"sgbake:occluder:count is {count}, the prim has "
                                                    f"{spheres.shape[0]} spheres"))
    joints = prim.get(spec.OCCLUDER_JOINTS)
    if joints is not None and len(joints) not in (0, spheres.shape[0]):
        problems.append(Problem("occluders", where, f"{len(joints)} joints for {spheres.shape[0]} spheres"))
    if joints is not None and len(joints) and stage is not None:
        _check_joints(stage, where, np.asarray(joints), problems)


def _check_joints(stage, where, joints, problems):
    """Sphere joints index the joint order of the skeleton the mesh is bound to."""
    from pxr import UsdSkel

    skeleton = UsdSkel.BindingAPI(stage.GetPrimAtPath(where)).GetInheritedSkeleton()
    if not skeleton:
        problems.append(Problem("occluders", where, "sgbake:occluder:joints without a bound UsdSkel skeleton"))
        return
    count = len(skeleton.GetJointsAttr().Get() or [])
    if joints.min() < 0 or joints.max() >= count:
        problems.append(Problem("occluders", where, f"sgbake:occluder:joints reach {int(joints.max())}, the "
                                                    f"skeleton {skeleton.GetPath()} has {count} joints"))


def _stale(baked, scene, prims, problems):
    """Recompute every stage key from the current inputs; report prims whose hash differs."""
    from sgbake.scene.bake import diffuse_material_key, dome_input_hash, mesh_input_hash
    from sgbake.scene.plan import BakeOptions, brdf_model_of, make_plan

    try:
        if isinstance(scene, SgbakeError):
            raise scene
        fields = {f.name for f in dataclasses.fields(BakeOptions)}
        try:
            stored = json.loads(baked.data.get("options", "{}"))
        except (TypeError, ValueError):
            return  # reported by _check_layer_data
        if not isinstance(stored, dict):
            return
        options = BakeOptions(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in stored.items() if k in fields})
        plan = make_plan(scene, options, cache=None, occlusion=lambda meshes, index: True)
    except SgbakeError as exc:
        problems.append(Problem("stale", str(baked.path), f"cannot recompute the input hashes: {exc}"))
        return
    expected = {scene.dome.path: dome_input_hash(plan)}
    for path, material in scene.materials.items():
        model = brdf_model_of(material)
        expected[path] = diffuse_material_key() if model == "diffuse" else plan.by_name(f"brdf:{model}").key
    for item in scene.meshes:
        key = mesh_input_hash(plan, item.path)
        if key:
            expected[item.path] = key
    prims = {**baked.environment, **prims}
    for prim_path, key in expected.items():
        prim = prims.get(prim_path)
        have = prim.get(spec.INPUT_HASH) if prim else None
        if have != key:
            problems.append(Problem("stale", prim_path, f"baked from other inputs (hash {str(have)[:12]}, inputs "
                                                        f"now hash to {key[:12]}): rebake"))


def validate(path, *, usd: bool = True, stale: bool = True) -> Report:
    """Validate a baked layer; returns a :class:`Report` (``.valid``, ``.problems``).

    The layer is read once, by :func:`sgbake.usd.layer.read_baked` (the renderers' reader too).
    """
    from sgbake.usd.layer import read_baked

    path = Path(path)
    problems: list = []
    counts: dict = {}
    if not path.is_file():
        return Report(str(path), [Problem("layer", str(path), "file not found")], counts)
    try:
        baked = read_baked(path)
    except SgbakeError as exc:
        return Report(str(path), [Problem("layer", str(path), exc.message)], counts)
    data = baked.data
    if not data:
        problems.append(Problem("layer", str(path), "no customLayerData['sgbake']: not a baked layer"))
    elif data.get("formatVersion") != FORMAT_VERSION:
        problems.append(Problem("layer", str(path), f"layer format version {data.get('formatVersion')!r}, "
                                                    f"expected {FORMAT_VERSION}"))
    table = _check_layer_data(data, path, problems)
    if usd:
        problems += _usd_problems(baked.stage)

    if len(baked.environment) != 1:
        problems.append(Problem("schema", str(path), f"expected one DomeLight, found {len(baked.environment)}"))
    for prim in baked.environment.values():
        _common(prim, "SgbakeEnvironmentAPI", problems, counts)
        _check_dome(prim, problems)
    scene = _read_scene(baked)
    meshes = _drawn_meshes(baked, scene)
    shared = {}  # a lightmap atlas several meshes share: read and checked once
    for prim in meshes.values():
        _common(prim, "SgbakeVisibilityAPI", problems, counts)
        _check_mesh(prim, problems, shared)
        if "SgbakeOccluderAPI" in prim.schemas:
            counts["SgbakeOccluderAPI"] = counts.get("SgbakeOccluderAPI", 0) + 1
            _check_occluders(prim, problems, baked.stage)
    materials = _drawn_materials(baked, scene)
    for prim in materials.values():
        _common(prim, "SgbakeBrdfAPI", problems, counts)
        _check_material(prim, problems)
    if stale and data:
        _stale(baked, scene, {**materials, **meshes}, problems)
    _check_lightmap_uvs(baked.stage, meshes, problems)
    _check_manifest(path, problems)
    if table is not None:
        _check_hashes([*baked.environment.values(), *meshes.values(), *materials.values()], table, problems)
    # A file shared by several prims (one BRDF table) is reported once.
    unique = list(dict.fromkeys((p.code, p.where, p.message) for p in problems))
    problems = [Problem(*key) for key in unique]
    checked = {"lights": counts.get("SgbakeEnvironmentAPI", 0), "materials": counts.get("SgbakeBrdfAPI", 0),
               "meshes": counts.get("SgbakeVisibilityAPI", 0)}
    if counts.get("SgbakeOccluderAPI"):
        checked["occluders"] = counts["SgbakeOccluderAPI"]
    drawn = [] if isinstance(scene, SgbakeError) else scene.meshes
    if any(m.prototype for m in drawn):
        checked["instances"] = sum(bool(m.prototype) for m in drawn)
    skipped = tuple(code for code, ran in (("usd", usd), ("stale", stale)) if not ran)
    not_drawn = [] if isinstance(scene, SgbakeError) else list(scene.skipped)
    return Report(str(path), problems, checked, skipped, not_drawn, _layer_warnings(data, path))


def _layer_warnings(data: dict, path: Path) -> list:
    """``lighting-target`` warnings: what the bake recorded as missed in ``sgbake.lighting``."""
    try:
        record = json.loads(data.get("lighting") or "{}")
    except (TypeError, ValueError):
        return [Problem("lighting-target", str(path), "customLayerData sgbake.lighting is not JSON")]
    texts = record.get("warnings", []) if isinstance(record, dict) else []
    return [Problem("lighting-target", str(path), str(t)) for t in texts if t]


def _check_layer_data(data: dict, path: Path, problems):
    """The layer's own JSON values (options, stage keys, the asset hash table); returns the hash
    table (None when the layer has none or it is unreadable, which is reported)."""
    from sgbake.scene import integrity

    for key in ("options", "stages"):
        if key in data:
            try:
                value = json.loads(data[key]) if isinstance(data[key], str) else data[key]
            except (TypeError, ValueError):
                problems.append(Problem("layer-data", str(path), f"customLayerData sgbake.{key} is not JSON"))
                continue
            if not isinstance(value, dict):
                problems.append(Problem("layer-data", str(path), f"customLayerData sgbake.{key} is not a JSON object"))
    try:
        return integrity.recorded(data)
    except ValueError as exc:
        problems.append(Problem("layer-data", str(path), f"customLayerData sgbake.{integrity.KEY}: {exc}"))
        return None


def _check_hashes(prims, table: dict, problems):
    """Every asset the prims name against the content hashes the bake recorded (each file once)."""
    from sgbake.scene import integrity
    from sgbake.usd import assets

    seen = set()
    for prim in prims:
        for name, written in prim.assets.items():
            resolved = prim.get(name)
            if not written or not resolved or written in seen or not assets.exists(resolved):
                continue  # empty, or missing (reported as asset-missing)
            seen.add(written)
            message = integrity.check(written, resolved, table)
            if message:
                problems.append(Problem("asset-damaged", str(resolved), f"{name} {message}"))


def _check_lightmap_uvs(stage, meshes: dict, problems):
    """The ``primvars:sgbake:st`` lightmap UVs the bake writes on texel-domain meshes: finite,
    indices in range, one index per face corner when face-varying."""
    from pxr import UsdGeom

    for path in meshes:
        prim = stage.GetPrimAtPath(path)
        if not prim or not prim.IsA(UsdGeom.Mesh):
            continue
        primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar("sgbake:st")
        if not primvar or not primvar.HasAuthoredValue():
            continue
        values = np.asarray(primvar.Get() or [], np.float64).reshape(-1, 2)
        indices = np.asarray(primvar.GetIndices() or [], np.int64)
        corners = len(UsdGeom.Mesh(prim).GetFaceVertexIndicesAttr().Get() or [])
        if not np.all(np.isfinite(values)):
            problems.append(Problem("primvar", path, "primvars:sgbake:st has NaN or infinite values"))
        if indices.size and (indices.min() < 0 or indices.max() >= len(values)):
            problems.append(Problem("primvar", path, f"primvars:sgbake:st:indices reach {int(indices.max())}, "
                                                     f"past its {len(values)} values"))
        count = indices.size if indices.size else len(values)
        if primvar.GetInterpolation() == UsdGeom.Tokens.faceVarying and count != corners:
            problems.append(Problem("primvar", path, f"primvars:sgbake:st has {count} face-varying values, "
                                                     f"the mesh {corners} face corners"))


def _manifest_textures(node):
    """Every texture entry (a dict with ``container`` and ``file``) anywhere in a manifest."""
    if isinstance(node, dict):
        if "container" in node and "file" in node:
            yield node
        for value in node.values():
            yield from _manifest_textures(value)
    elif isinstance(node, list):
        for value in node:
            yield from _manifest_textures(value)


def _check_manifest(layer: Path, problems):
    """The engine manifest beside the layer (``<scene>.sgbake.json``), when there is one: JSON,
    written for this layer (``layerSha256``), and every texture it lists present with the size and
    sha256 recorded (so flipped bytes in a KTX2 file are found like those in an EXR)."""
    from sgbake.scene import integrity

    manifest = layer.with_suffix(".json")
    if not manifest.is_file():
        return
    try:
        data = json.loads(manifest.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        problems.append(Problem("manifest", str(manifest), f"not readable JSON: {str(exc)[:120]}"))
        return
    if not isinstance(data, dict):
        problems.append(Problem("manifest", str(manifest), "not a JSON object"))
        return
    if data.get("layerSha256") != integrity.file_digest(layer)["sha256"]:
        problems.append(Problem("manifest", str(manifest), "written for another version of the layer (layerSha256 "
                                                           "differs): bake again"))
    for entry in _manifest_textures(data):
        path = manifest.parent / str(entry["file"])
        if not path.is_file():
            problems.append(Problem("asset-missing", str(path), "listed by the manifest, not found"))
            continue
        found = integrity.file_digest(path)
        if found["bytes"] != entry.get("bytes") or ("sha256" in entry and found["sha256"] != entry["sha256"]):
            problems.append(Problem("asset-damaged", str(path), "does not match the size and content hash the "
                                                                "manifest records (damaged or replaced; bake again)"))


def _check_samples(prim, problems):
    """The SSDF's samples NPZ: positions and normals (N, 3) finite, N the layer's sample count,
    read without pickles (a pickled object array is refused, never loaded)."""
    from sgbake.usd import assets

    resolved = prim.get(spec.VISIBILITY_SAMPLES_FILE)
    if not resolved or not assets.exists(resolved):
        return
    try:
        arrays = assets.load_npz(resolved)
    except SgbakeError as exc:
        problems.append(Problem("asset-unreadable", str(resolved), exc.message))
        return
    count = prim.get(spec.VISIBILITY_SAMPLES)
    for key in ("positions", "normals"):
        arr = arrays.get(key)
        if arr is None or arr.ndim != 2 or arr.shape[1] != 3 or arr.dtype.kind != "f":
            shape = None if arr is None else (arr.shape, str(arr.dtype))
            problems.append(Problem("asset-values", str(resolved), f"{key} must be a float (N, 3) array, found {shape}"))
        elif not np.all(np.isfinite(arr)):
            problems.append(Problem("asset-values", str(resolved), f"{key} has NaN or infinite values"))
        elif count is not None and arr.shape[0] != count:
            problems.append(Problem("asset-values", str(resolved), f"{key} has {arr.shape[0]} rows, the layer says "
                                                                   f"{count} samples"))


def _read_scene(baked):
    """The scene as :func:`sgbake.scene.read.read_scene` reads it from the layer's stage, or the
    error reading it raised (reported by the stale check)."""
    from sgbake.scene.read import read_scene

    try:
        return read_scene(baked.path, stage=baked.stage)
    except SgbakeError as exc:
        return exc


def _drawn_meshes(baked, scene) -> dict:
    """Prim path -> :class:`sgbake.usd.layer.BakedPrim` of every mesh the scene reader draws (the
    prims the bake wrote visibility for): what :func:`sgbake.usd.layer.read_baked` found on the
    composed stage; for an instance, what the composed stage gives it (an instance proxy composes
    its prototype's class, a PointInstancer instance reads its prototype prim:
    :func:`sgbake.scene.bake._instance_classes`); else the baked layer's own opinions at that path
    (an implicit gprim, a layer written before instances' classes). All of ``baked.meshes`` when
    the scene cannot be read."""
    if isinstance(scene, SgbakeError):
        return dict(baked.meshes)
    out = {}
    for item in scene.meshes:
        prim = baked.meshes.get(item.path)
        if prim is None and item.prototype:
            prim = _composed_instance(baked, item, _point_count(baked, item))
        out[item.path] = prim if prim is not None else _layer_prim(baked, item.path, _point_count(baked, item))
    return out


def _composed_instance(baked, item, count: int):
    """The sgbake properties the composed stage gives an instance (None when it gives none):
    the instance proxy's own, or a PointInstancer instance's prototype prim's, as the prim at
    ``item.path`` in the report."""
    from sgbake.usd._spec import VISIBILITY_DOMAIN
    from sgbake.usd.layer import _baked_prim

    for path in (item.path, item.prototype):
        prim = baked.stage.GetPrimAtPath(path)
        if prim and prim.IsDefined() and prim.GetAttribute(VISIBILITY_DOMAIN).HasAuthoredValue():
            found = _baked_prim(prim, "Mesh")
            found.path, found.points = item.path, count
            return found
    return None


def _drawn_materials(baked, scene) -> dict:
    """Like :func:`_drawn_meshes` for the materials bound to the drawn meshes (a material inside
    an instance is an instance proxy)."""
    if isinstance(scene, SgbakeError):
        return dict(baked.materials)
    return {path: baked.materials.get(path) or _layer_prim(baked, path, 0, "Material") for path in scene.materials}


def _point_count(baked, item) -> int:
    """The points of the USD mesh an item is drawn from (its prototype's for a PointInstancer
    instance), the tessellation's vertices for an implicit gprim."""
    from pxr import UsdGeom

    source = baked.stage.GetPrimAtPath(item.path) or baked.stage.GetPrimAtPath(item.prototype or item.path)
    points = UsdGeom.Mesh(source).GetPointsAttr().Get() if source and source.IsA(UsdGeom.Mesh) else None
    return len(points) if points is not None else (item.mesh.vertex_count if item.mesh is not None else 0)


def _layer_prim(baked, path: str, count: int, type_name: str = "Mesh"):
    """The sgbake opinions the baked layer writes at ``path``, read from its prim spec (asset
    paths resolved against the layer, as USD resolves them)."""
    from pxr import Sdf

    from sgbake.usd import assets as asset_paths
    from sgbake.usd.layer import BakedPrim

    layer = baked.stage.GetRootLayer()
    prim_spec = layer.GetPrimAtPath(path)
    values, assets, schemas = {}, {}, ()
    if prim_spec is not None:
        for attr in prim_spec.attributes:
            if not attr.name.startswith("sgbake:") or not attr.HasDefaultValue():
                continue
            value = attr.default
            if isinstance(value, Sdf.AssetPath):
                assets[attr.name] = value.path or ""
                resolved = asset_paths.resolve(value.path, layer) if value.path else ""
                value = resolved or None
            elif hasattr(value, "__len__") and not isinstance(value, str):
                value = np.asarray(value, np.float64)
            values[attr.name] = value
        if prim_spec.HasInfo("apiSchemas"):
            schemas = tuple(prim_spec.GetInfo("apiSchemas").GetAddedOrExplicitItems())
    return BakedPrim(path, type_name, schemas, values, assets, count)
