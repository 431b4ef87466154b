"""``sgbake view BAKED -o DIR [--serve]``: a static WebGL2 page of a bake, drawn from its engine
manifest, KTX2 files and the runtime's ES 3.00 shaders (docs/viewer.md); ``--serve`` serves DIR
on 127.0.0.1 until interrupted."""

from __future__ import annotations

from pathlib import Path

import click

from sgbake.cli.options import check_overwrite, command_options, output_option, overwrite_option


@click.command()
@click.argument("baked", type=click.Path())
@output_option("Folder to write the page into (index.html and the files it loads).", file_okay=False)
@click.option("--serve", is_flag=True, help="Serve the folder on 127.0.0.1 (Python's http.server) until interrupted.")
@click.option("--port", default=None, type=click.IntRange(0, 65535),
              help="Port for --serve (default: 8765, or a free one when it is taken; 0: a free one).")
@overwrite_option("Replace the page of an existing folder.")
@command_options
def view(run, baked, output, serve, port, overwrite):
    """Write a WebGL2 viewer page of BAKED (a bake folder, its layer or its manifest) into OUTPUT."""
    from sgbake.errors import InputError
    from sgbake.view.page import write_viewer

    out = Path(output)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", out)
    check_overwrite(out / "index.html", overwrite)
    if not Path(baked).exists():
        raise InputError("file not found", baked)
    with run.stage("write"):
        result = write_viewer(baked, out)
    for path in result["files"]:
        run.output(path)
    run.record(meshes=result["meshes"], defines=result["defines"], page=str(out / "index.html"))
    run.info(f"wrote {out / 'index.html'} ({result['meshes']} meshes)")
    if serve:
        _serve(run, out, port)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _serve(run, folder, port):
    """Serve ``folder`` until Ctrl-C (or SIGTERM); the URL on stderr (even with -q: it is the
    command's answer)."""
    import signal

    from sgbake.errors import EnvironmentError_
    from sgbake.view.serve import DEFAULT_PORT, make_server, url_of

    if port is None:
        try:
            server = make_server(folder, DEFAULT_PORT)
        except EnvironmentError_:
            server = make_server(folder, 0)
    else:
        server = make_server(folder, port)
    url = url_of(server)
    run.record(url=url)
    click.echo(f"sgbake view: serving {url} (Ctrl-C to stop)", err=True)
    signal.signal(signal.SIGTERM, _interrupt)  # a service manager's stop ends it as Ctrl-C does
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
