"""Serve a viewer folder over HTTP on the loopback interface (Python's ``http.server``).

A page that fetches its files cannot be opened from ``file://`` in most browsers, so
``sgbake view --serve`` serves the folder; :func:`make_server` binds the socket (port 0: one the
system picks) and the caller runs ``serve_forever`` until interrupted.
"""

from __future__ import annotations

import functools
import http.server

from sgbake.errors import EnvironmentError_

#: The port ``sgbake view --serve`` asks for first (then any free one).
DEFAULT_PORT = 8765


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    """Static files with the types the page needs, and no request log on stderr."""

    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map,
                      ".js": "text/javascript", ".json": "application/json", ".ktx2": "image/ktx2",
                      ".bin": "application/octet-stream", ".vert": "text/plain", ".frag": "text/plain"}

    def log_message(self, format, *args):  # noqa: A002 (the base class's name)
        pass


def make_server(directory, port: int = 0, host: str = "127.0.0.1"):
    """A threading HTTP server of ``directory`` on ``host:port`` (``server.server_address``
    holds the port bound); :class:`EnvironmentError_` when the port cannot be bound."""
    handler = functools.partial(_QuietHandler, directory=str(directory))
    try:
        return http.server.ThreadingHTTPServer((host, int(port)), handler)
    except OSError as exc:
        raise EnvironmentError_(f"cannot serve on {host}:{port}: {exc.strerror or exc}") from None


def url_of(server) -> str:
    host, port = server.server_address[:2]
    return f"http://{host}:{port}/index.html"


__all__ = ["make_server", "url_of", "DEFAULT_PORT"]
