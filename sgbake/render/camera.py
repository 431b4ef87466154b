"""Pinhole cameras shared by the GL preview and the Monte Carlo reference.

Conventions (the USD / OpenGL camera): the camera looks down its local ``-Z`` with ``+Y`` up and
``+X`` to the right. Image row 0 is the top of the picture, column 0 its left edge. One ray per
pixel through the pixel centre, so the reference sees the same visible points as a rasterizer with
no multisampling (the GL preview samples pixel centres too).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgbake.errors import UsageError, check_range


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Attributes
    ----------
    eye : ndarray of shape (3,)
        Position in the world frame.
    to_world : ndarray of shape (3, 3)
        Columns are the camera's ``+X`` (right), ``+Y`` (up) and ``+Z`` (backwards) axes in world
        coordinates (orthonormal, right-handed).
    fov_y : float
        Full vertical field of view in radians.
    near, far : float
        Clip distances for the rasterizer (the ray tracer ignores ``far``).
    """

    eye: np.ndarray
    to_world: np.ndarray
    fov_y: float
    near: float = 0.01
    far: float = 1000.0

    @staticmethod
    def look_at(eye, target, up=(0.0, 1.0, 0.0), fov_y_degrees: float = 40.0,
                near: float = 0.01, far: float = 1000.0) -> "Camera":
        """A camera at ``eye`` looking at ``target``, with ``up`` as the picture's up direction."""
        eye = np.asarray(eye, np.float64)
        forward = np.asarray(target, np.float64) - eye
        if np.linalg.norm(forward) == 0.0:
            raise UsageError("camera target equals the eye position")
        back = -forward / np.linalg.norm(forward)
        right = np.cross(np.asarray(up, np.float64), back)
        if np.linalg.norm(right) < 1e-12:
            raise UsageError("camera up direction is parallel to the view direction")
        right /= np.linalg.norm(right)
        true_up = np.cross(back, right)
        check_range("field of view (degrees)", fov_y_degrees, 1e-3, 179.0)
        return Camera(eye, np.stack([right, true_up, back], axis=1), np.radians(fov_y_degrees),
                      near, far)

    @staticmethod
    def from_matrix(camera_to_world, fov_y: float, near: float = 0.01, far: float = 1000.0):
        """A camera from a 4x4 camera-to-world matrix in column-vector form (``p_w = M p_c``).

        USD stores row-vector matrices (``p_w = p_c M``): pass ``M.T`` of ``GfMatrix4d``. Any scale
        in the matrix is removed.
        """
        m = np.asarray(camera_to_world, np.float64)
        rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0, keepdims=True)
        return Camera(m[:3, 3].copy(), rot, float(fov_y), near, far)

    # ----------------------------------------------------------------------------------------
    def rays(self, width: int, height: int):
        """Primary rays through the pixel centres.

        Returns
        -------
        origins : ndarray of shape (height, width, 3), float64
        directions : ndarray of shape (height, width, 3), float64, unit
        """
        tan_half = np.tan(0.5 * self.fov_y)
        aspect = width / height
        x = ((np.arange(width) + 0.5) / width * 2.0 - 1.0) * tan_half * aspect
        y = (1.0 - (np.arange(height) + 0.5) / height * 2.0) * tan_half
        xx, yy = np.meshgrid(x, y)
        local = np.stack([xx, yy, -np.ones_like(xx)], axis=-1)
        d = local @ self.to_world.T
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        o = np.broadcast_to(self.eye, d.shape).copy()
        return o, d

    def view_matrix(self) -> np.ndarray:
        """World-to-camera 4x4 matrix, column-vector form, float64."""
        m = np.eye(4)
        m[:3, :3] = self.to_world.T
        m[:3, 3] = -self.to_world.T @ self.eye
        return m

    def projection_matrix(self, width: int, height: int) -> np.ndarray:
        """OpenGL perspective projection (clip z in [-w, w]), column-vector form, float64."""
        f = 1.0 / np.tan(0.5 * self.fov_y)
        n, fa = self.near, self.far
        p = np.zeros((4, 4))
        p[0, 0] = f * height / width
        p[1, 1] = f
        p[2, 2] = (fa + n) / (n - fa)
        p[2, 3] = 2.0 * fa * n / (n - fa)
        p[3, 2] = -1.0
        return p


def frame_bounds(lo, hi, fov_y_degrees: float = 35.0, direction=(0.35, 0.45, 1.0)) -> Camera:
    """A camera that looks at the box ``[lo, hi]`` from ``direction``, framing it fully."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * np.linalg.norm(hi - lo)
    d = np.asarray(direction, np.float64)
    d /= np.linalg.norm(d)
    dist = radius / np.sin(0.5 * np.radians(fov_y_degrees)) * 1.05
    return Camera.look_at(centre + d * dist, centre, fov_y_degrees=fov_y_degrees,
                          near=max(dist - 2 * radius, 1e-3 * dist) * 0.5, far=dist + 2 * radius)
