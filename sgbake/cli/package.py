"""``sgbake package BAKED -o scene.usdz``: the baked layer and every file it needs in one usdz.

USD computes the dependencies (``UsdUtils.ComputeAllDependencies``: the input scene it sublayers,
the environment map, every baked asset) and writes the package (``UsdUtils.CreateNewUsdzPackage``),
atomically; ``sgbake validate`` and ``sgbake render`` read the usdz through USD's asset resolver
(docs/relocation.md). The engine output beside a baked layer (``<scene>.sgbake.json`` and every
KTX2 file it names, docs/engine-output.md), which no USD property names, is added at the same
paths relative to the root layer, so an engine (or ``sgbake render``, through
:func:`sgbake.runtime.load`) reading the usdz finds it. ``--json`` lists the files packaged under
``files``.
"""

from __future__ import annotations

import click

from sgbake.cli.options import (allow_path_option, check_overwrite, command_options, output_option,
                                overwrite_option)
from sgbake.errors import UsageError


@click.command()
@click.argument("baked", type=click.Path())
@output_option("The .usdz package to write.", dir_okay=False)
@overwrite_option("Replace an existing package.")
@command_options
@allow_path_option
def package(run, baked, output, overwrite):
    """Package BAKED (a baked layer, or any USD layer) and every file it needs into a usdz."""
    import os
    from pathlib import Path

    from sgbake.usd import relocate

    if not str(output).endswith(".usdz"):
        raise UsageError(f"-o must name a .usdz file, got {output}")
    check_overwrite(output, overwrite)
    if not Path(baked).is_file():
        from sgbake.errors import InputError

        raise InputError("file not found", baked)
    with run.stage("package"):
        files = _package(baked, output, relocate)
    run.output(output)
    root = os.path.dirname(os.path.abspath(baked))
    run.record(files=[os.path.relpath(f, root) for f in files], bytes=os.path.getsize(output))
    run.info(f"wrote {output} ({len(files)} files)")


def _engine_output(baked) -> list:
    """``[(file on disk, name in the package)]`` of the manifest beside the baked layer and every
    texture file it names (relative to the manifest's folder, as in the bake folder); empty for a
    layer without a manifest."""
    import json
    from pathlib import Path

    from sgbake.errors import InputError
    from sgbake.export import manifest_path

    manifest = manifest_path(Path(baked))
    if not manifest.is_file():
        return []
    try:
        data = json.loads(manifest.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the manifest: {exc}", manifest) from None
    out, stack = [(manifest, manifest.name)], [data]
    while stack:
        node = stack.pop()
        if isinstance(node, dict) and "container" in node and "file" in node:
            name = str(node["file"])
            if name.startswith("/") or ".." in name.split("/"):
                raise InputError(f"the manifest names {name!r}, outside its folder", manifest)
            out.append((manifest.parent / name, name))
        stack.extend(node.values() if isinstance(node, dict) else node if isinstance(node, list) else [])
    return sorted(set(out), key=lambda item: item[1])


def _package(baked, output, relocate) -> list:
    """The usdz USD's packager writes (:func:`sgbake.usd.relocate.package`) with the engine output
    added (:func:`_engine_output`), written to a temporary name and renamed; the files packaged."""
    import tempfile
    import zipfile
    from pathlib import Path

    from pxr import Sdf

    from sgbake.errors import InputError
    from sgbake.io.atomic import atomic_path

    extra = _engine_output(baked)
    with tempfile.TemporaryDirectory(prefix="sgbake-package-") as work:
        usd_only = Path(work) / "usd.usdz"
        files = relocate.package(baked, usd_only)
        if not extra:
            with atomic_path(output) as tmp:
                usd_only.replace(tmp)
            return files
        with zipfile.ZipFile(usd_only) as zf:   # a usdz is a zip of stored (uncompressed) members
            names = zf.namelist()
            zf.extractall(Path(work) / "members")
        taken = set(names)
        with atomic_path(output) as tmp:
            tmp.unlink()
            writer = Sdf.ZipFileWriter.CreateNew(str(tmp))
            for name in names:   # the root layer stays first
                writer.AddFile(str(Path(work) / "members" / name), name)
            for path, name in extra:
                if name not in taken:
                    if not path.is_file():
                        raise InputError("listed by the manifest, not found (bake again)", path)
                    writer.AddFile(str(path), name)
            writer.Save()
    return list(files) + [str(path) for path, name in extra if name not in taken]
