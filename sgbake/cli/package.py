"""``sgbake package BAKED -o scene.usdz``: the baked layer and every file it needs in one usdz.

USD computes the dependencies (``UsdUtils.ComputeAllDependencies``: the input scene it sublayers,
the environment map, every baked asset) and writes the package (``UsdUtils.CreateNewUsdzPackage``),
atomically; ``sgbake validate`` and ``sgbake render`` read the usdz through USD's asset resolver
(docs/relocation.md). ``--json`` lists the files packaged under ``files``.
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
        files = relocate.package(baked, output)
    run.output(output)
    root = os.path.dirname(os.path.abspath(baked))
    run.record(files=[os.path.relpath(f, root) for f in files], bytes=os.path.getsize(output))
    run.info(f"wrote {output} ({len(files)} files)")
