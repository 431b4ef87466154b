"""Read a scene's lights: the DomeLight (its texture, frame and radiance scale).

:func:`read_dome` is called by :func:`sgbake.scene.read.read_scene`; the other light types a
scene may hold are read here too, so the reader has one place that interprets UsdLux.

Matrices are float64 4x4 in **column-vector** form (``p_world = M @ p_local``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from sgbake.errors import InputError


@dataclasses.dataclass
class Dome:
    """The scene's DomeLight.

    Attributes
    ----------
    path : str
        Prim path.
    texture : Path or None
        ``inputs:texture:file`` resolved to an absolute path, or a package member
        (``scene.usdz[sky.exr]``) that readers open through Ar (None when unauthored).
    to_world : ndarray of shape (4, 4), float64
        Local-to-world transform, column-vector form.
    rotation_y : float
        The dome's turn about +Y in degrees when it turns only about +Y (the lighting records'
        ``rotate``), else 0 (:attr:`tilted`; the turn is then :attr:`rotation`, carried by an
        :class:`sgbake.lighting.environment.EnvironmentFrame`, :func:`environment_frame`).
    rotation : ndarray of shape (3, 3)
        Dome-to-world rotation ``R`` (``w_world = R @ w_map``), the transform's polar factor
        times DomeLight_1's ``poleAxis`` turn.
    intensity, exposure : float
        ``inputs:intensity`` and ``inputs:exposure``; the radiance scale is ``intensity * 2**exposure``.
    color : ndarray of shape (3,)
        ``inputs:color``.
    texture_format : str
        ``inputs:texture:format`` (``automatic``, ``latlong``, ...).
    """

    path: str
    texture: Path | None
    to_world: np.ndarray
    rotation_y: float = 0.0
    intensity: float = 1.0
    exposure: float = 0.0
    color: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))
    texture_format: str = "automatic"
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    tilted: bool = False

    @property
    def radiance_scale(self) -> np.ndarray:
        """``color * intensity * 2**exposure`` (usdLux): what a renderer multiplies the texture by."""
        return np.asarray(self.color, np.float64) * self.intensity * 2.0 ** self.exposure


#: ``poleAxis`` Z (DomeLight_1; "scene" on a Z-up stage): the dome's top pole, +Y of the map's
#: frame, turned onto +Z by +90 degrees about +X (UsdLux DomeLight_1, "poleAxis"; the same turn a
#: Z-up exporter writes on its root, so a legacy DomeLight under such a root lands the same way).
POLE_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def dome_rotation(to_world: np.ndarray, where: str, pole=None) -> np.ndarray:
    """The dome-to-world rotation ``R`` (3, 3) of a DomeLight's transform (column-vector form),
    times the ``pole`` turn of DomeLight_1's ``poleAxis`` (applied to the dome itself, first).

    Scale does not move a direction: the rotation is the polar factor of the linear part
    (``U V^T`` of its SVD), which is the matrix itself for a rotation times a uniform scale.
    :class:`InputError` for a singular or mirroring transform (a mirrored dome has no rotation
    that maps its map onto the sky).
    """
    lin = np.asarray(to_world, np.float64)[:3, :3]
    u, sv, vt = np.linalg.svd(lin)
    if not np.all(sv > 1e-300) or sv[-1] <= 1e-12 * sv[0]:
        raise InputError("DomeLight transform is singular", where)
    if np.linalg.det(lin) < 0:
        raise InputError("DomeLight transform mirrors the dome (negative determinant)", where)
    rot = u @ vt
    return rot if pole is None else rot @ pole


def _rotation_y(to_world: np.ndarray, where: str, pole=None):
    """``(degrees about +Y, rotation, tilted)`` of a DomeLight: the turn about +Y computed as it
    always was (so such bakes keep their keys and bytes) when the dome only turns about +Y, else
    0 with ``tilted`` set (docs/decisions/004-dome-rotation.md)."""
    from sgbake.lighting.environment import ABOUT_Y_TOLERANCE

    rot = dome_rotation(to_world, where, pole)
    if pole is None:
        lin = to_world[:3, :3]
        rot_cols = lin / np.linalg.norm(lin, axis=0)
        if np.linalg.norm(rot_cols[:, 1] - np.array([0.0, 1.0, 0.0])) <= ABOUT_Y_TOLERANCE:
            return math.degrees(math.atan2(rot_cols[0, 2], rot_cols[0, 0])), rot, False
    return 0.0, rot, True


def _pole(prim, stage):
    """The ``poleAxis`` turn of a DomeLight_1 (None for the legacy DomeLight, which has none)."""
    from pxr import UsdGeom, UsdLux

    if not prim.IsA(UsdLux.DomeLight_1):
        return None
    axis = str(UsdLux.DomeLight_1(prim).GetPoleAxisAttr().Get() or "scene")
    if axis == "scene":
        axis = str(UsdGeom.GetStageUpAxis(stage))
    return POLE_Z if axis == "Z" else None


def read_dome(stage, scene_path: Path, time=None):
    from pxr import Ar, UsdLux

    domes = [p for p in stage.Traverse() if p.IsA(UsdLux.DomeLight) or p.IsA(UsdLux.DomeLight_1)]
    if not domes:
        return None
    if len(domes) > 1:
        names = ", ".join(str(p.GetPath()) for p in domes)
        raise InputError(f"the scene has {len(domes)} DomeLights ({names}); sgbake bakes one", scene_path)
    prim = domes[0]
    light = UsdLux.DomeLight(prim) if prim.IsA(UsdLux.DomeLight) else UsdLux.DomeLight_1(prim)
    tex_attr = light.GetTextureFileAttr()
    texture = None
    value = tex_attr.Get()
    if value is not None and value.path:
        resolved = value.resolvedPath
        if not resolved:
            # Unresolved: anchor to the layer that authored the value, then report a missing file.
            spec_layer = _authoring_layer(tex_attr)
            base = Path(spec_layer.realPath).parent if spec_layer and spec_layer.realPath else scene_path.parent
            candidate = (base / value.path).resolve()
            raise InputError(f"DomeLight texture {value.path!r} not found (looked for {candidate})",
                             scene_path)
        # A usdz member (``scene.usdz[env.exr]``) is opened through Ar as it is, not as a folder path.
        texture = Path(resolved) if Ar.IsPackageRelativePath(resolved) else Path(resolved).resolve()
    from sgbake.scene.read import _matrix

    to_world = _matrix(prim, time)
    where = f"{scene_path}:{prim.GetPath()}"
    yaw, rotation, tilted = _rotation_y(to_world, where, _pole(prim, stage))
    return Dome(
        path=str(prim.GetPath()), texture=texture, to_world=to_world,
        rotation_y=yaw, rotation=rotation, tilted=tilted,
        intensity=float(light.GetIntensityAttr().Get()), exposure=float(light.GetExposureAttr().Get()),
        color=np.array(light.GetColorAttr().Get(), np.float64),
        texture_format=str(light.GetTextureFormatAttr().Get()),
    )


def _authoring_layer(attr):
    stack = attr.GetPropertyStack()
    return stack[0].layer if stack else None



@dataclasses.dataclass
class Sun:
    """A ``UsdLux.DistantLight``: a uniform cone of light from infinitely far away, which sgbake
    folds into the environment (docs/decisions/005-distant-lights.md).

    Attributes
    ----------
    path : str
    direction : ndarray of shape (3,)
        World direction toward the light: the prim's local +Z (the light emits along -Z, UsdLux).
    angle : float
        ``inputs:angle``, the cone's angular diameter in degrees, clipped to ``[0, 360)`` as the
        spec says.
    intensity, exposure : float
    color : ndarray of shape (3,)
    normalize : bool
        ``inputs:normalize``.
    """

    path: str
    direction: np.ndarray
    angle: float = 0.53
    intensity: float = 50000.0
    exposure: float = 0.0
    color: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))
    normalize: bool = False

    @property
    def half_angle(self) -> float:
        """``theta_max = clamp(radians(angle) / 2, 0, pi)`` (UsdLux LightAPI, ``inputs:normalize``)."""
        return min(max(math.radians(self.angle) / 2.0, 0.0), math.pi)

    @property
    def solid_angle(self) -> float:
        """The cone's solid angle ``2 pi (1 - cos theta_max)``, sr."""
        return 2.0 * math.pi * (1.0 - math.cos(self.half_angle))

    @property
    def size_factor(self) -> float:
        """UsdLux's ``sizeFactor_distant``: 1 without ``normalize`` (or at angle 0), else
        ``pi sin^2 theta_max`` (``pi (2 - sin^2 theta_max)`` past a hemisphere), which makes
        ``intensity`` the illuminance on a surface facing the light."""
        t = self.half_angle
        if not self.normalize or t == 0.0:
            return 1.0
        s2 = math.sin(t) ** 2
        return math.pi * s2 if t <= math.pi / 2 else math.pi * (2.0 - s2)

    @property
    def radiance(self) -> np.ndarray:
        """Radiance inside the cone (3,): ``color intensity 2^exposure / sizeFactor`` (UsdLux)."""
        return np.asarray(self.color, np.float64) * self.intensity * 2.0 ** self.exposure / self.size_factor

    @property
    def energy(self) -> np.ndarray:
        """``∫ L dw`` over the cone (3,): radiance times solid angle. At angle 0 (a delta light,
        where UsdLux's radiance has no power) the light is read as its normalized limit: the
        irradiance on a facing surface is ``color intensity 2^exposure``."""
        if self.half_angle == 0.0:
            return np.asarray(self.color, np.float64) * self.intensity * 2.0 ** self.exposure
        return self.radiance * self.solid_angle

    @property
    def facing_irradiance(self) -> np.ndarray:
        """Irradiance on a surface facing the light (3,): ``L pi sin^2 theta_max`` (the cap's
        projected solid angle; ``L pi`` past a hemisphere), the energy itself at angle 0."""
        t = self.half_angle
        if t == 0.0:
            return self.energy
        return self.radiance * math.pi * (math.sin(t) ** 2 if t <= math.pi / 2 else 1.0)

    def describe(self) -> str:
        """One line for the plan's reasons and ``--dry-run``."""
        d = ", ".join(f"{v:.3f}" for v in self.direction)
        e = float(np.max(self.facing_irradiance))
        return (f"sun {self.path} (DistantLight, angle {self.angle:g} deg, toward ({d}), "
                f"irradiance {e:.4g} on a facing surface{', normalized' if self.normalize else ''})")


#: Why a light prim of each other type is not baked (``Scene.skipped``).
UNSUPPORTED = {
    "SphereLight": "local light (SphereLight): sgbake bakes distant lighting only (the DomeLight and DistantLights)",
    "RectLight": "local light (RectLight): sgbake bakes distant lighting only (the DomeLight and DistantLights)",
    "DiskLight": "local light (DiskLight): sgbake bakes distant lighting only (the DomeLight and DistantLights)",
    "CylinderLight": "local light (CylinderLight): sgbake bakes distant lighting only (the DomeLight and DistantLights)",
    "GeometryLight": "local light (GeometryLight): emissive geometry is not baked",
    "PortalLight": "PortalLight: a sampling guide for a dome; sgbake integrates the dome's whole map and ignores it",
    "PluginLight": "PluginLight: a renderer's own light, not baked",
    "LightFilter": "light filter: sgbake applies no light filters",
    "PluginLightFilter": "light filter: sgbake applies no light filters",
}


def _light_kind(prim) -> str | None:
    """The UsdLux type name of a light prim sgbake does not bake, or None."""
    from pxr import UsdLux

    for name in UNSUPPORTED:
        if prim.IsA(getattr(UsdLux, name)):
            return name
    if prim.HasAPI(UsdLux.MeshLightAPI) or prim.HasAPI(UsdLux.VolumeLightAPI) or prim.HasAPI(UsdLux.LightAPI):
        return "GeometryLight"
    return None


def read_sun(prim, time=None) -> Sun:
    """A DistantLight prim as a :class:`Sun` at ``time``."""
    from pxr import Usd, UsdLux

    from sgbake.scene.read import _matrix

    when = Usd.TimeCode.Default() if time is None else time
    light = UsdLux.DistantLight(prim)
    m = _matrix(prim, time)[:3, :3]
    d = m @ np.array([0.0, 0.0, 1.0])
    norm = float(np.linalg.norm(d))
    if not norm > 0.0:
        layer = prim.GetStage().GetRootLayer()
        raise InputError("the DistantLight's transform is singular (no direction)",
                         f"{layer.realPath or layer.identifier}:{prim.GetPath()}")
    api = UsdLux.LightAPI(prim)
    angle = float(light.GetAngleAttr().Get(when))
    sun = Sun(path=str(prim.GetPath()), direction=d / norm, angle=min(max(angle, 0.0), 360.0 - 1e-9),
              intensity=float(light.GetIntensityAttr().Get(when)), exposure=float(api.GetExposureAttr().Get(when)),
              color=np.array(api.GetColorAttr().Get(when), np.float64),
              normalize=bool(api.GetNormalizeAttr().Get(when)))
    values = np.concatenate([[angle, sun.intensity, sun.exposure], sun.color])
    energy = sun.energy if np.all(np.isfinite(values)) else np.full(3, np.nan)
    if not np.all(np.isfinite(energy)) or np.any(energy < 0) or sun.intensity < 0 or np.any(sun.color < 0):
        layer = prim.GetStage().GetRootLayer()
        raise InputError(f"the DistantLight's intensity, exposure, color and angle must give finite, non-negative "
                         f"light (intensity {sun.intensity:g}, exposure {sun.exposure:g}, color "
                         f"{np.array2string(sun.color, precision=4)}, angle {angle:g})",
                         f"{layer.realPath or layer.identifier}:{prim.GetPath()}")
    return sun


def read_lights(stage, scene_path: Path, time=None):
    """The scene's lights: ``(dome, lights, skipped)``.

    ``dome`` is :func:`read_dome`'s; ``lights`` the DistantLights (:class:`Sun`), which sgbake
    folds into the environment (:func:`environment_frame`); ``skipped`` ``(prim path, reason)``
    for every other light prim (local lights, portals, filters) and for invisible DistantLights.
    """
    from pxr import Usd, UsdGeom, UsdLux

    when = Usd.TimeCode.Default() if time is None else time
    lights, skipped = [], []
    for prim in stage.Traverse():
        if prim.IsA(UsdLux.DomeLight) or prim.IsA(UsdLux.DomeLight_1):
            continue
        if prim.IsA(UsdLux.DistantLight):
            if UsdGeom.Imageable(prim).ComputeVisibility(when) == UsdGeom.Tokens.invisible:
                skipped.append((str(prim.GetPath()), "invisible DistantLight"))
            else:
                lights.append(read_sun(prim, time))
            continue
        kind = _light_kind(prim)
        if kind is not None:
            skipped.append((str(prim.GetPath()), UNSUPPORTED[kind]))
    return read_dome(stage, scene_path, time), lights, skipped


def environment_frame(dome: Dome, lights=()):
    """The ``frame`` of the lighting records (:func:`sgbake.lighting.environment.load_framed`):
    None for a dome turned only about +Y with no DistantLight (the records' ``rotate`` is then
    :attr:`Dome.rotation_y`, and such bakes keep their keys and bytes), else an
    :class:`sgbake.lighting.environment.EnvironmentFrame` of the dome's rotation with every sun's
    energy in the dome texture's units (divided by the dome's usdLux scale, which the runtime
    multiplies back).

    Raises
    ------
    InputError
        A sun whose colour has light in a channel where the dome's scale is 0 (the runtime's one
        scale could not give it back).
    """
    from sgbake.lighting.environment import EnvironmentFrame

    suns = [s for s in lights if isinstance(s, Sun)]
    if not suns and not dome.tilted:
        return None
    scale = np.broadcast_to(dome.radiance_scale, 3)
    out = []
    for sun in suns:
        energy = np.broadcast_to(sun.energy, 3)
        if np.any((energy > 0) & ~(scale > 0)):
            raise InputError(f"the DomeLight's intensity * 2^exposure * color is 0 in a channel where the "
                             f"DistantLight {sun.path} has light: sgbake folds the sun into the dome's map, "
                             "whose scale the runtime applies", dome.path)
        unit = np.where(scale > 0, energy / np.where(scale > 0, scale, 1.0), 0.0)
        out.append((*sun.direction, sun.half_angle, *unit))
    return EnvironmentFrame(dome.rotation, out)
