"""A headless OpenGL context through EGL (Mesa's llvmpipe on machines without a GPU).

moderngl creates the context; the few GL entry points moderngl does not expose (mip levels of
array and cube textures, seamless cube filtering) are called through ``libOpenGL`` with ctypes, on
whichever context is current.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

from sgbake.errors import EnvironmentError_

_APT_FIX = "install the system packages libegl1 libgl1 libgl1-mesa-dri (apt-get install ...)"


def create_context(require: int = 450):
    """A standalone moderngl context on EGL with at least OpenGL ``require`` (e.g. 450 = 4.5).

    Parameters
    ----------
    require : int
        Minimum OpenGL version times 100 (``330``, ``430``, ``450``).

    Returns
    -------
    moderngl.Context

    Raises
    ------
    EnvironmentError_
        moderngl is missing, or no EGL/OpenGL driver gives a context of that version; the message
        says why in one line and names the apt packages that provide a driver.
    """
    try:
        import moderngl
    except ImportError as exc:  # pragma: no cover - moderngl is a hard dependency
        raise EnvironmentError_(f"moderngl is not installed ({exc}); pip install moderngl") from None
    want = f"{require // 100}.{require % 100 // 10}"
    try:
        ctx = moderngl.create_context(standalone=True, backend="egl", require=int(require))
    except Exception as exc:  # moderngl/glcontext raise plain Exceptions with the EGL reason
        reason = " ".join(str(exc).split()) or type(exc).__name__
        have = _available_version(moderngl)
        if have is not None:  # a driver is there, only too old: installing packages won't help
            raise EnvironmentError_(f"cannot create an OpenGL {want} context through EGL: the "
                                    f"driver ({have}) is older ({reason})") from None
        raise EnvironmentError_(f"cannot create an OpenGL {want} context through EGL: {reason}; "
                                f"{_APT_FIX}") from None
    return ctx


def _available_version(moderngl):
    """Renderer and version of the best context EGL gives at all, or None when it gives none."""
    try:
        ctx = moderngl.create_context(standalone=True, backend="egl")
    except Exception:
        return None
    try:
        return f"{ctx.info.get('GL_RENDERER')}, OpenGL {ctx.info.get('GL_VERSION')}"
    finally:
        ctx.release()


def describe(ctx) -> dict:
    """Renderer, version and vendor strings of a context (for reports and ``sgbake doctor``)."""
    info = ctx.info
    return {"renderer": info.get("GL_RENDERER"), "version": info.get("GL_VERSION"),
            "vendor": info.get("GL_VENDOR"), "version_code": ctx.version_code}


@functools.lru_cache(maxsize=None)
def _libgl():
    for name in ("libOpenGL.so.0", "libGL.so.1", ctypes.util.find_library("OpenGL"),
                 ctypes.util.find_library("GL")):
        if not name:
            continue
        try:
            return ctypes.CDLL(name)
        except OSError:
            continue
    raise EnvironmentError_(f"cannot load libOpenGL/libGL; {_APT_FIX}")


def gl_function(name: str, restype, *argtypes):
    """A raw GL entry point (``glTexSubImage3D`` ...) from libOpenGL, dispatched to the current
    context by libglvnd."""
    fn = getattr(_libgl(), name)
    fn.restype = restype
    fn.argtypes = argtypes
    return fn
