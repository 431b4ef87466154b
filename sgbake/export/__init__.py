"""Engine output: the bake's textures as KTX2 (:mod:`sgbake.export.ktx2`,
:mod:`sgbake.export.textures`), the texel lightmap as a USD primvar (:mod:`sgbake.export.primvar`)
and ``<scene>.sgbake.json``, the manifest any engine reads (:mod:`sgbake.export.manifest`;
schema ``schemas/sgbake-manifest.schema.json``; docs/engine-output.md)."""

from sgbake.export.manifest import export_layer, manifest_path

__all__ = ["export_layer", "manifest_path"]
