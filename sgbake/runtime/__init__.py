"""A bake read for a GPU from its manifest and KTX2 files alone (:func:`load`; docs/engine-output.md)."""

from sgbake.runtime.loader import MeshVisibility, RuntimeScene, load

__all__ = ["load", "RuntimeScene", "MeshVisibility"]
