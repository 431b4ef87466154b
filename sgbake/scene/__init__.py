"""Scenes: composing them (``compose``, ``examples``), reading them (``read``), and baking them
(``plan``, ``cache``, ``tasks``, ``bake``), and validating what was baked (``validate``)."""

from sgbake.scene.lights import Dome
from sgbake.scene.read import CameraInfo, Material, Scene, SceneMesh, read_scene

__all__ = ["read_scene", "Scene", "Dome", "Material", "SceneMesh", "CameraInfo"]
