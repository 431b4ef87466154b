"""Compose a USD scene from loose parts: an environment map, meshes, material parameters, a camera.

Used by ``sgbake scene`` (files from the user) and ``sgbake example`` (procedural parts). The stage
is built in memory and written atomically as one ``.usda``; the environment map is referenced by a
path relative to the scene file, so the scene folder can move as a whole.

Material specs (``--material``) read ``MODEL:key=value,key=value``: ``diffuse:color=0.8,0.2,0.1``,
``ggx:roughness=0.3,f0=0.04``, ``ggx:roughness=0.2,metallic=1,color=0.9,0.6,0.2``. A value of three
numbers (a colour) may use commas or slashes; a comma not followed by ``key=`` continues the previous
value.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from pathlib import Path

import numpy as np

import sgbake.usd  # noqa: F401  (schemas before the first stage)
from sgbake.errors import InputError, UsageError
from sgbake.io.atomic import write_text

#: Material models a spec may name, and what each becomes in UsdPreviewSurface.
MODELS = ("diffuse", "ggx")

#: spec key -> (UsdPreviewSurface input, number of components, allowed range)
_KEYS = {
    "color": ("diffuseColor", 3, (0.0, 1.0)),
    "roughness": ("roughness", 1, (0.0, 1.0)),
    "f0": ("specularColor", 3, (0.0, 1.0)),
    "metallic": ("metallic", 1, (0.0, 1.0)),
    "ior": ("ior", 1, (1.0, 4.0)),
    "clearcoat": ("clearcoat", 1, (0.0, 1.0)),
}


@dataclasses.dataclass
class MaterialSpec:
    """A material as the user wrote it.

    Attributes
    ----------
    model : str
        ``diffuse`` or ``ggx``.
    color : tuple of 3 float
        Diffuse albedo (base colour for metals).
    roughness : float
        Perceptual roughness; GGX alpha = roughness^2 (UsdPreviewSurface convention).
    f0 : tuple of 3 float or None
        Specular F0 (specular workflow). None with ``metallic`` set uses the metallic workflow.
    metallic : float or None
    ior : float
    clearcoat : float
    name : str
    textures : dict
        UsdPreviewSurface input -> ``(image file, UsdUVTexture output, sourceColorSpace[, scale
        (4,)[, (wrapS, wrapT)]])``, e.g. ``{"diffuseColor": (Path("albedo.png"), "rgb", "auto")}``:
        written as a UsdUVTexture network reading the mesh's ``st`` (repeat wrap unless given),
        the file named relative to the scene.
    """

    model: str = "diffuse"
    color: tuple = (0.8, 0.8, 0.8)
    roughness: float = 0.5
    f0: tuple | None = None
    metallic: float | None = None
    ior: float = 1.5
    clearcoat: float = 0.0
    name: str = ""
    textures: dict = dataclasses.field(default_factory=dict)

    def surface_inputs(self) -> dict:
        """UsdPreviewSurface inputs ``name -> value`` for this material."""
        inputs = {"diffuseColor": tuple(self.color), "roughness": float(self.roughness),
                  "ior": float(self.ior), "clearcoat": float(self.clearcoat)}
        if self.model == "diffuse":
            # Specular workflow with zero specularColor is UsdPreviewSurface's way of saying
            # "no specular lobe"; the metallic workflow always has F0 = ((ior-1)/(ior+1))^2.
            inputs.update(useSpecularWorkflow=1, specularColor=(0.0, 0.0, 0.0), clearcoat=0.0)
        elif self.metallic is not None and self.f0 is None:
            inputs.update(useSpecularWorkflow=0, metallic=float(self.metallic))
        else:
            f0 = self.f0 if self.f0 is not None else (0.04, 0.04, 0.04)
            inputs.update(useSpecularWorkflow=1, specularColor=tuple(f0))
        return inputs


def parse_material(spec: str) -> MaterialSpec:
    """Parse ``MODEL:key=value,...`` into a :class:`MaterialSpec`; :class:`UsageError` if malformed."""
    text = str(spec).strip()
    model, _, rest = text.partition(":")
    model = model.strip().lower()
    if model == "lambert":
        model = "diffuse"
    if model not in MODELS:
        raise UsageError(f"--material {spec!r}: unknown model {model!r}; expected one of {', '.join(MODELS)}")
    values: dict[str, list[str]] = {}
    current = None
    for part in filter(None, (p.strip() for p in re.split(r"[,]", rest))):
        if "=" in part:
            key, _, value = part.partition("=")
            current = key.strip().lower()
            if current not in _KEYS:
                raise UsageError(f"--material {spec!r}: unknown key {current!r}; expected one of "
                                 f"{', '.join(_KEYS)}")
            values[current] = [v for v in value.split("/") if v.strip()]
        elif current is None:
            raise UsageError(f"--material {spec!r}: expected key=value, got {part!r}")
        else:
            values[current].append(part)
    out = MaterialSpec(model=model)
    for key, raw in values.items():
        _, count, (lo, hi) = _KEYS[key]
        try:
            numbers = [float(v) for v in raw]
        except ValueError:
            raise UsageError(f"--material {spec!r}: {key} must be numbers, got {'/'.join(raw)!r}") from None
        if len(numbers) == 1 and count == 3:
            numbers = numbers * 3
        if len(numbers) != count:
            raise UsageError(f"--material {spec!r}: {key} takes {count} number(s), got {len(numbers)}")
        for n in numbers:
            if not (math.isfinite(n) and lo <= n <= hi):
                raise UsageError(f"--material {spec!r}: {key} must be in [{lo:g}, {hi:g}], got {n:g}")
        setattr(out, key, tuple(numbers) if count == 3 else numbers[0])
    if model == "diffuse" and any(k in values for k in ("f0", "metallic", "clearcoat")):
        raise UsageError(f"--material {spec!r}: a diffuse material takes no f0, metallic or clearcoat")
    return out


@dataclasses.dataclass
class MeshPart:
    """A mesh to place in the scene: geometry in its local frame plus a translation; ``dynamic``
    marks it ``sgbake:dynamic = true`` (it moves: the bake gives it occluder spheres).
    ``face_materials`` (F,) indexes the scene's materials per triangle (an OBJ's ``usemtl``
    groups): written as ``UsdGeomSubset`` material bindings, ``material`` bound to the mesh."""

    name: str
    mesh: object  # sgbake.io.meshes.Mesh
    material: int = 0
    translate: tuple = (0.0, 0.0, 0.0)
    dynamic: bool = False
    face_materials: np.ndarray | None = None


def _prim_name(name: str, used: set) -> str:
    clean = re.sub(r"[^A-Za-z0-9_]", "_", name) or "Mesh"
    if clean[0].isdigit():
        clean = "_" + clean
    base, k = clean, 1
    while clean in used:
        k += 1
        clean = f"{base}_{k}"
    used.add(clean)
    return clean


def auto_camera(parts, fov_y_degrees: float = 35.0, direction=(0.0, 0.45, 1.0)):
    """Eye, target, near, far of a camera framing the parts' bounding sphere from ``direction``."""
    lo = np.min([p.mesh.positions.min(axis=0) + p.translate for p in parts], axis=0)
    hi = np.max([p.mesh.positions.max(axis=0) + p.translate for p in parts], axis=0)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
    d = np.asarray(direction, np.float64)
    d /= np.linalg.norm(d)
    # The bounding sphere fits the vertical field of view (the narrower one for aspect >= 1).
    dist = radius / math.sin(0.5 * math.radians(fov_y_degrees)) * 1.02
    return centre + d * dist, centre, max(dist - radius, 1e-3 * dist) * 0.5, dist + 2.0 * radius


def write_scene(path, *, env, parts, materials, camera=None, dome_rotation: float = 0.0,
                dome_intensity: float = 1.0, fov_y_degrees: float = 35.0, aspect: float = 16 / 9):
    """Write a USD scene: DomeLight, meshes with normals and UVs, materials bound, a camera.

    Parameters
    ----------
    path : str or Path
        The ``.usda`` to write (atomically).
    env : str or Path
        The environment map (lat-long .exr/.hdr); referenced relative to the scene file.
    parts : list of MeshPart
    materials : list of MaterialSpec
        ``parts[i].material`` indexes this list.
    camera : tuple (eye, target) or None
        None frames every part (:func:`auto_camera`).
    dome_rotation : float
        Rotation of the dome about +Y, degrees.
    """
    from pxr import Sdf, Usd, UsdGeom, UsdLux

    path = Path(path)
    if path.suffix != ".usda":
        raise UsageError(f"the scene must be a .usda file, got {path.name!r}")
    env = Path(env)
    if not env.is_file():
        raise InputError("environment map not found", env)
    if not parts:
        raise UsageError("a scene needs at least one mesh")
    for part in parts:
        if not 0 <= part.material < len(materials):
            raise UsageError(f"mesh {part.name!r} refers to material {part.material}, but there are "
                             f"{len(materials)}")

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())

    dome = UsdLux.DomeLight.Define(stage, "/World/Lights/Environment")
    rel = os.path.relpath(env.resolve(), path.resolve().parent)
    dome.CreateTextureFileAttr(Sdf.AssetPath(rel if rel.startswith("..") else f"./{rel}"))
    dome.CreateTextureFormatAttr(UsdLux.Tokens.latlong)
    dome.CreateIntensityAttr(float(dome_intensity))
    if dome_rotation:
        UsdGeom.Xformable(dome).AddRotateYOp().Set(float(dome_rotation))

    mat_prims = _define_materials(stage, materials, path.resolve().parent)
    used_names: set = set()
    for part in parts:
        prim = _define_mesh(stage, part, _prim_name(part.name, used_names), mat_prims[part.material])
        if part.face_materials is not None:
            _define_subsets(prim, part, mat_prims)

    if camera is None:
        eye, target, near, far = auto_camera(parts, fov_y_degrees)
    else:
        eye, target = (np.asarray(c, np.float64) for c in camera)
        dist = float(np.linalg.norm(eye - target))
        near, far = 0.01 * dist, 100.0 * dist
    _define_camera(stage, "/World/Camera", eye, target, fov_y_degrees, aspect, near, far)

    text = stage.GetRootLayer().ExportToString()
    write_text(path, text)
    return path


def _relative(file, folder: Path) -> str:
    """``file`` as an asset path relative to ``folder`` (``./x`` inside it, ``../x`` outside)."""
    rel = os.path.relpath(Path(file).resolve(), folder)
    return rel if rel.startswith("..") else f"./{rel}"


def _define_texture(stage, material, name: str, texture, folder: Path):
    """A UsdUVTexture reading ``texture = (file, output, colour space[, scale (4,)[, (wrapS,
    wrapT)]])`` at the mesh's ``st`` (UsdPrimvarReader_float2; repeat wrap unless given); returns
    its output to connect."""
    from pxr import Gf, Sdf, UsdShade

    file, output, space = texture[:3]
    scale = texture[3] if len(texture) > 3 else None
    wrap = texture[4] if len(texture) > 4 else ("repeat", "repeat")
    base = material.GetPath()
    reader = UsdShade.Shader.Define(stage, base.AppendChild(f"{name}St"))
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    node = UsdShade.Shader.Define(stage, base.AppendChild(f"{name}Texture"))
    node.CreateIdAttr("UsdUVTexture")
    node.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(_relative(file, folder)))
    node.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
        reader.CreateOutput("result", Sdf.ValueTypeNames.Float2))
    for axis, mode in zip(("wrapS", "wrapT"), wrap):
        node.CreateInput(axis, Sdf.ValueTypeNames.Token).Set(mode)
    node.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(space)
    if scale is not None:
        node.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*map(float, scale)))
    kind = Sdf.ValueTypeNames.Float3 if output == "rgb" else Sdf.ValueTypeNames.Float
    return node.CreateOutput(output, kind)


def _define_subsets(prim, part, mat_prims):
    """One ``materialBind`` GeomSubset per material of the part's faces but its own."""
    from pxr import UsdShade

    binding = UsdShade.MaterialBindingAPI.Apply(prim.GetPrim())
    per_face = np.asarray(part.face_materials, np.int64)
    if per_face.shape != (part.mesh.face_count,) or per_face.min() < 0 or per_face.max() >= len(mat_prims):
        raise UsageError(f"mesh {part.name!r}: face_materials must give one material index per face")
    for m in np.unique(per_face):
        if m == part.material:
            continue
        faces = np.flatnonzero(per_face == m).astype(np.int32).tolist()
        subset = binding.CreateMaterialBindSubset(f"{mat_prims[m].GetPrim().GetName()}_faces", faces)
        UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(mat_prims[m])


def _define_materials(stage, materials, folder: Path = Path(".")) -> list:
    """One UsdPreviewSurface Material per spec under ``/World/Materials``, textures named
    relative to ``folder`` (the scene's); returns them in order."""
    from pxr import Gf, Sdf, UsdShade

    used_names: set = set()
    mat_prims = []
    for i, spec in enumerate(materials):
        name = _prim_name(spec.name or f"Material{i}", used_names)
        mat = UsdShade.Material.Define(stage, f"/World/Materials/{name}")
        shader = UsdShade.Shader.Define(stage, f"/World/Materials/{name}/PreviewSurface")
        shader.CreateIdAttr("UsdPreviewSurface")
        for key, value in spec.surface_inputs().items():
            if isinstance(value, tuple):
                shader.CreateInput(key, Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*value))
            elif key == "useSpecularWorkflow":
                shader.CreateInput(key, Sdf.ValueTypeNames.Int).Set(int(value))
            else:
                shader.CreateInput(key, Sdf.ValueTypeNames.Float).Set(float(value))
        for key, texture in spec.textures.items():
            kind = Sdf.ValueTypeNames.Color3f if key in ("diffuseColor", "specularColor") else Sdf.ValueTypeNames.Float
            source = _define_texture(stage, mat, key[0].upper() + key[1:], texture, folder)
            (shader.GetInput(key) or shader.CreateInput(key, kind)).ConnectToSource(source)
        mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        mat_prims.append(mat)
    return mat_prims


def _define_mesh(stage, part, name: str, material):
    """``/World/Geometry/<name>``: the part's triangles, vertex normals, ``st`` when it has UVs,
    its translation, the bound material, and ``sgbake:dynamic`` when it moves."""
    from pxr import Gf, Sdf, UsdGeom, UsdShade, Vt

    m = part.mesh
    prim = UsdGeom.Mesh.Define(stage, f"/World/Geometry/{name}")
    pts = np.asarray(m.positions, np.float32)
    prim.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
    prim.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(m.faces.shape[0], 3, np.int32)))
    prim.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(m.faces, np.int32).reshape(-1)))
    prim.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    prim.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, pts.min(axis=0))),
                                         Gf.Vec3f(*map(float, pts.max(axis=0)))]))
    pv = UsdGeom.PrimvarsAPI(prim)
    normals = pv.CreatePrimvar("normals", Sdf.ValueTypeNames.Normal3fArray, UsdGeom.Tokens.vertex)
    normals.Set(Vt.Vec3fArray.FromNumpy(np.asarray(m.normals, np.float32)))
    if m.uvs is not None:
        st = pv.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
        st.Set(Vt.Vec2fArray.FromNumpy(np.asarray(m.uvs, np.float32)))
    if any(part.translate):
        prim.AddTranslateOp().Set(Gf.Vec3d(*map(float, part.translate)))
    UsdShade.MaterialBindingAPI.Apply(prim.GetPrim()).Bind(material)
    if part.dynamic:
        from sgbake.usd._spec import DYNAMIC

        prim.GetPrim().CreateAttribute(DYNAMIC, Sdf.ValueTypeNames.Bool, custom=True).Set(True)
    return prim


def _define_camera(stage, prim_path, eye, target, fov_y_degrees, aspect, near, far):
    from pxr import Gf, UsdGeom

    eye, target = np.asarray(eye, np.float64), np.asarray(target, np.float64)
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 1.0, 0.0], back)
    if np.linalg.norm(right) < 1e-9:
        raise UsageError("the camera looks straight up or down; give it another direction")
    right /= np.linalg.norm(right)
    # USD cameras look down their local -Z with +Y up: columns are right, up, back.
    m = np.eye(4)
    m[:3, :3] = np.stack([right, np.cross(back, right), back], axis=1)
    m[:3, 3] = eye
    usd_cam = UsdGeom.Camera.Define(stage, prim_path)
    # USD matrices are row-vector form: the transpose of the column-vector camera-to-world.
    usd_cam.AddTransformOp().Set(Gf.Matrix4d(*m.T.reshape(-1).tolist()))
    vertical = 24.0  # mm, the 35 mm still-frame height, so the focal length reads naturally
    usd_cam.CreateVerticalApertureAttr(vertical)
    usd_cam.CreateHorizontalApertureAttr(vertical * aspect)
    usd_cam.CreateFocalLengthAttr(0.5 * vertical / math.tan(0.5 * math.radians(fov_y_degrees)))
    usd_cam.CreateClippingRangeAttr(Gf.Vec2f(float(near), float(far)))
    return usd_cam
