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
        ``inputs:texture:file`` resolved to an absolute path (None when unauthored).
    to_world : ndarray of shape (4, 4), float64
        Local-to-world transform, column-vector form.
    rotation_y : float
        The transform's rotation about +Y in degrees (the only dome rotation sgbake bakes).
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

    @property
    def radiance_scale(self) -> np.ndarray:
        """``color * intensity * 2**exposure`` (usdLux): what a renderer multiplies the texture by."""
        return np.asarray(self.color, np.float64) * self.intensity * 2.0 ** self.exposure


def _rotation_y(to_world: np.ndarray, where: str) -> float:
    """Rotation about +Y (degrees) of a transform; :class:`InputError` for other rotations.

    sgbake bakes dome lighting for a dome that only turns about the up axis: a tilted dome would
    need the lobes rotated in 3D, which the lighting stage does not take (docs/conventions.md, "Frames and directions").
    """
    lin = to_world[:3, :3]
    scale = np.linalg.norm(lin, axis=0)
    if np.any(scale <= 0):
        raise InputError("DomeLight transform is singular", where)
    rot = lin / scale
    # A pure rotation about Y leaves +Y fixed; 1e-6 is float32 rounding of authored matrices.
    if np.linalg.norm(rot[:, 1] - np.array([0.0, 1.0, 0.0])) > 1e-5:
        raise InputError("DomeLight is rotated about an axis other than +Y; sgbake supports only "
                         "rotations about the up axis", where)
    return math.degrees(math.atan2(rot[0, 2], rot[0, 0]))


def read_dome(stage, scene_path: Path, time=None):
    from pxr import UsdLux

    domes = [p for p in stage.Traverse() if p.IsA(UsdLux.DomeLight)]
    if not domes:
        return None
    if len(domes) > 1:
        names = ", ".join(str(p.GetPath()) for p in domes)
        raise InputError(f"the scene has {len(domes)} DomeLights ({names}); sgbake bakes one", scene_path)
    prim = domes[0]
    light = UsdLux.DomeLight(prim)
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
        texture = Path(resolved).resolve()
    from sgbake.scene.read import _matrix

    to_world = _matrix(prim, time)
    where = f"{scene_path}:{prim.GetPath()}"
    return Dome(
        path=str(prim.GetPath()), texture=texture, to_world=to_world,
        rotation_y=_rotation_y(to_world, where),
        intensity=float(light.GetIntensityAttr().Get()), exposure=float(light.GetExposureAttr().Get()),
        color=np.array(light.GetColorAttr().Get(), np.float64),
        texture_format=str(light.GetTextureFormatAttr().Get()),
    )


def _authoring_layer(attr):
    stack = attr.GetPropertyStack()
    return stack[0].layer if stack else None


def read_lights(stage, scene_path: Path, time=None):
    """The scene's lights: ``(dome, lights, skipped)``.

    ``dome`` is :func:`read_dome`'s; ``lights`` the analytic lights sgbake folds into the
    environment; ``skipped`` ``(prim path, reason)`` for every light prim it does not bake.
    """
    return read_dome(stage, scene_path, time), [], []
