"""Run GLSL expressions over numpy arrays on a real OpenGL driver: the parity harness.

Every runtime GLSL function has a Python twin (``sgbake.sg.inner_product`` ↔ ``sgInnerProduct``);
the parity tests evaluate both over the same arrays and compare. The GL side is a compute shader
(OpenGL 4.3+, std430 storage buffers), one invocation per element, on Mesa's llvmpipe in tests.

>>> h = Harness()                                                         # doctest: +SKIP
>>> h.run("sgEvaluate(w, axis, eta, 1.0)", {"w": w, "axis": xi, "eta": eta})   # doctest: +SKIP
array([...], dtype=float32)

The compute shader is only the harness's vehicle: the runtime files themselves stay within what
GLSL 330 core / ES 300 fragment shaders allow (no storage buffers, no compute), and are checked
for that separately with glslangValidator (``tests/glsl/test_compile.py``).
"""

from __future__ import annotations

import ctypes
import re

import numpy as np

from sgbake.errors import SgbakeError, UsageError
from sgbake.glsl.bundle import bundle_source
from sgbake.glsl.context import create_context, gl_function

_OUTPUTS = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4}
_FLOAT_TYPES = {1: "float", 2: "vec2", 3: "vec3", 4: "vec4"}
_INT_TYPES = {1: "int", 2: "ivec2", 3: "ivec3", 4: "ivec4"}
_SAMPLERS = {"2d": "sampler2D", "2darray": "sampler2DArray", "cube": "samplerCube"}

# GL enums used through ctypes (OpenGL 4.5 core specification, table 8.x / appendix).
_GL_FLOAT = 0x1406
_GL_FORMATS = {1: 0x1903, 2: 0x8227, 3: 0x1907, 4: 0x1908}  # RED, RG, RGB, RGBA
_GL_TEXTURE_2D_ARRAY = 0x8C1A
_GL_TEXTURE_CUBE_MAP_POSITIVE_X = 0x8515
_GL_TEXTURE_CUBE_MAP_SEAMLESS = 0x884F

_ERROR_LINE = re.compile(r"^\s*(\d+):(\d+)\((\d+)\):\s*(.*)$")


class ShaderCompileError(SgbakeError):
    """GLSL that the driver refused; the message maps each error to its runtime file and line."""


class Harness:
    """Evaluate GLSL over arrays of inputs with a compute shader; read float32 results back.

    Parameters
    ----------
    ctx : moderngl.Context, optional
        A context of OpenGL 4.3 or later. By default the harness creates (and owns) one with
        :func:`sgbake.glsl.context.create_context`.

    Raises
    ------
    EnvironmentError_
        No OpenGL 4.5 context could be created (no EGL driver).
    """

    #: Invocations per work group.
    LOCAL_SIZE = 64
    #: Elements per dispatch: bounds the buffer sizes (llvmpipe allows 128 MiB per storage
    #: block) and the work-group count (at most 65535 per dimension).
    CHUNK = 1 << 18

    def __init__(self, ctx=None):
        self._owns = ctx is None
        self.ctx = create_context(450) if ctx is None else ctx
        self._programs: dict = {}
        self._make_current()
        # Cube maps filter across faces, as every engine that shades with them does.
        gl_function("glEnable", None, ctypes.c_uint)(_GL_TEXTURE_CUBE_MAP_SEAMLESS)

    # ------------------------------------------------------------------------------------------
    def run(self, expression, inputs, *, output="float", includes=("sgbake/sg.glsl",), prelude="",
            body=None, textures=None, uniforms=None, defines=None) -> np.ndarray:
        """Evaluate ``expression`` (or ``body``) once per element of ``inputs``.

        Parameters
        ----------
        expression : str or None
            A GLSL expression of type ``output``, using the input names as variables.
        inputs : dict of str -> ndarray of shape (N,) or (N, k), k in 2..4
            One array per variable, all with the same N. Floating arrays become ``float``/``vecK``
            (converted to float32), integer or bool arrays ``int``/``ivecK``.
        output : {"float", "vec2", "vec3", "vec4"}
        includes : sequence of str
            Runtime files (paths relative to ``runtime_glsl/``), inlined by
            :mod:`sgbake.glsl.bundle`.
        prelude : str
            GLSL placed after the includes and the sampler declarations: helper functions,
            ``uniform`` declarations.
        body : str, optional
            Statements that assign ``result`` (declared by the harness with type ``output``);
            replaces ``expression``.
        textures : dict of str -> dict, optional
            Sampler name -> ``dict(kind="2d"|"2darray"|"cube", data=array, filter="linear")``,
            data float32 of shape (H, W, C), (L, H, W, C) or (6, S, S, C) with C in 1..4 (cube
            faces in OpenGL order +X -X +Y -Y +Z -Z, ``data[face][t][s]`` as in
            :func:`sgbake.sphere.cube_directions`), or ``levels=[level0, level1, ...]`` (a mip
            chain, each level half the size of the one before, for ``textureLod``); 2d and
            2darray textures take ``wrap="clamp"`` (default), ``"repeat"`` or a ``(u, v)`` pair
            (a lat-long map: ``("repeat", "clamp")``). The harness
            declares the sampler uniforms (unless an include already does) and binds them.
            Cube maps are filtered seamlessly.
        uniforms : dict of str -> value, optional
            Values of uniforms declared in ``prelude`` (scalars, vectors, arrays; a uniform
            block takes std140-packed bytes).
        defines : dict, optional
            ``#define K V`` placed before the includes.

        Returns
        -------
        ndarray of shape (N,) or (N, k), float32

        Raises
        ------
        UsageError
            Inconsistent inputs, an unknown output type or texture kind, an undeclared uniform.
        ShaderCompileError
            The driver's compile log, each line mapped to the runtime file and line.

        Long: half of it is this parameter documentation (the harness is the test suite's one
        door to the GPU); the code is one chunked dispatch loop with its resource cleanup.
        """
        if output not in _OUTPUTS:
            raise UsageError(f"output must be one of {', '.join(_OUTPUTS)}, got {output!r}")
        if (expression is None) == (body is None):
            raise UsageError("give exactly one of expression and body")
        arrays, n = _prepare_inputs(inputs)
        textures = dict(textures or {})
        for name, spec in textures.items():
            _check_texture(name, spec)

        source = self._source(expression, arrays, output, includes, prelude, body, textures,
                              defines)
        program = self._program(source)
        width = _OUTPUTS[output]
        out_stride = 4 if width == 3 else width  # std430: vec3 arrays have a 16-byte stride
        result = np.empty((n, out_stride), np.float32)
        if n == 0:
            return result[:, :width] if width > 1 else result[:, 0]

        self._make_current()
        resources = []
        try:
            self._bind_textures(program, textures, resources)
            self._set_uniforms(program, source.text, uniforms or {}, resources)
            chunk = min(n, self.CHUNK)
            buffers = []
            for k, (name, (packed, _)) in enumerate(arrays.items()):
                buf = self.ctx.buffer(reserve=chunk * packed.strides[0])
                resources.append(buf)
                buffers.append((buf, packed))
            out_buf = self.ctx.buffer(reserve=chunk * out_stride * 4)
            resources.append(out_buf)
            for start in range(0, n, chunk):
                stop = min(start + chunk, n)
                count = stop - start
                for k, (buf, packed) in enumerate(buffers):
                    buf.write(np.ascontiguousarray(packed[start:stop]).tobytes())
                    buf.bind_to_storage_buffer(k)
                out_buf.bind_to_storage_buffer(len(buffers))
                program["_sgbakeCount"].value = count
                groups = -(-count // self.LOCAL_SIZE)
                program.run(group_x=groups)
                self.ctx.memory_barrier()
                raw = out_buf.read(size=count * out_stride * 4)
                result[start:stop] = np.frombuffer(raw, np.float32).reshape(count, out_stride)
        finally:
            for res in resources:
                res.release()
        if width == 1:
            return result[:, 0].copy()
        return result[:, :width].copy()

    def _make_current(self):
        """Make the harness's context current, and leave it current (as moderngl leaves a new
        standalone context): callers may use ``harness.ctx`` directly between runs, and another
        context created meanwhile (a renderer's) must not receive the harness's calls."""
        self.ctx.__enter__()  # glcontext: eglMakeCurrent; __exit__ would restore the previous one

    def release(self):
        """Release the compiled programs, and the context if the harness created it."""
        for prog in self._programs.values():
            prog.release()
        self._programs.clear()
        if self._owns and self.ctx is not None:
            self.ctx.release()
            self.ctx = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    # ------------------------------------------------------------------------------------------
    def _source(self, expression, arrays, output, includes, prelude, body, textures, defines):
        src = bundle_source(list(includes or ()), "450", defines=defines)
        # Look for existing declarations in code only: a usage comment must not count; runtime
        # files name their samplers through SGBAKE_NAME_* macros (bindings.glsl).
        declared = _expand_names(_strip_comments(src.text + "\n" + prelude))
        lines = []
        for name, spec in textures.items():
            sampler = _SAMPLERS[spec.get("kind", "2d")]
            if re.search(rf"\buniform\s+(highp\s+|mediump\s+|lowp\s+)?{sampler}\s+{name}\b",
                         declared):
                continue  # an include (or the prelude) declares it already
            lines.append(f"uniform {sampler} {name};")
        src.add(lines, "<harness>", 1)
        src.add(prelude.splitlines(), "<prelude>", 1)
        main = [f"layout(local_size_x = {self.LOCAL_SIZE}) in;"]
        for k, (name, (packed, gtype)) in enumerate(arrays.items()):
            store = {"vec3": "vec4", "ivec3": "ivec4"}.get(gtype, gtype)
            main.append(f"layout(std430, binding = {k}) readonly buffer SgbakeIn{k} "
                        f"{{ {store} _sgbakeIn{k}[]; }};")
        otype = output
        ostore = "vec4" if output == "vec3" else output
        main.append(f"layout(std430, binding = {len(arrays)}) writeonly buffer SgbakeOut "
                    f"{{ {ostore} _sgbakeOut[]; }};")
        main.append("uniform uint _sgbakeCount;")
        main.append("void main() {")
        main.append("    uint _sgbakeI = gl_GlobalInvocationID.x;")
        main.append("    if (_sgbakeI >= _sgbakeCount) return;")
        for k, (name, (packed, gtype)) in enumerate(arrays.items()):
            swz = ".xyz" if gtype in ("vec3", "ivec3") else ""
            main.append(f"    {gtype} {name} = _sgbakeIn{k}[_sgbakeI]{swz};")
        main.append(f"    {otype} result;")
        src.add(main, "<harness>", 100)
        if body is not None:
            src.add(["    {"], "<harness>", 200)
            src.add(body.splitlines(), "<body>", 1)
            src.add(["    }"], "<harness>", 201)
        else:
            src.add([f"    result = ({expression});"], "<expression>", 1)
        store = "vec4(result, 0.0)" if output == "vec3" else "result"
        src.add([f"    _sgbakeOut[_sgbakeI] = {store};", "}"], "<harness>", 300)
        return src

    def _program(self, source):
        program = self._programs.get(source.text)
        if program is not None:
            return program
        self._make_current()
        try:
            program = self.ctx.compute_shader(source.text)
        except Exception as exc:
            raise ShaderCompileError(_format_log(str(exc), source)) from None
        if len(self._programs) > 256:  # parity tests compile a few hundred variants at most
            oldest = next(iter(self._programs))
            self._programs.pop(oldest).release()
        self._programs[source.text] = program
        return program

    def _bind_textures(self, program, textures, resources):
        for unit, (name, spec) in enumerate(textures.items()):
            tex = _make_texture(self.ctx, spec)
            resources.append(tex)
            tex.use(location=unit)
            member = program.get(name, None)
            if member is not None:  # inactive samplers are optimised away: nothing to bind
                member.value = unit

    def _set_uniforms(self, program, text, uniforms, resources):
        blocks = 0
        for name, value in uniforms.items():
            member = program.get(name, None)
            if member is None:
                if not re.search(rf"\b{re.escape(name)}\b", text):
                    raise UsageError(f"uniform {name!r} is not declared (declare it in prelude)")
                continue  # declared but unused: the driver removed it
            if type(member).__name__ == "UniformBlock":
                data = value if isinstance(value, (bytes, bytearray)) else np.asarray(value).tobytes()
                buf = self.ctx.buffer(data)
                resources.append(buf)
                member.binding = blocks
                buf.bind_to_uniform_block(blocks)
                blocks += 1
                continue
            dtype = {"f": np.float32, "i": np.int32, "I": np.uint32, "d": np.float64}.get(
                member.fmt[-1], np.float32)
            data = np.asarray(value, dtype).ravel()
            expected = member.element_size * member.array_length // np.dtype(dtype).itemsize
            if data.size > expected or data.size % max(member.dimension, 1):
                raise UsageError(f"uniform {name!r} takes {expected} values, got {data.size}")
            member.write(data.tobytes())


# ----------------------------------------------------------------------------------------------
def _strip_comments(text: str) -> str:
    """GLSL source without ``//`` and ``/* */`` comments."""
    return re.sub(r"//[^\n]*|/\*.*?\*/", " ", text, flags=re.S)


def _expand_names(text: str) -> str:
    """``text`` with each ``SGBAKE_NAME_*`` macro replaced by its first definition (a define given
    before the includes wins over bindings.glsl's ``#ifndef`` default, which comes later)."""
    names = {}
    for macro, value in re.findall(r"^[ \t]*#[ \t]*define[ \t]+(SGBAKE_NAME_\w+)[ \t]+(\w+)", text, re.M):
        names.setdefault(macro, value)
    if not names:
        return text
    return re.sub(r"\bSGBAKE_NAME_\w+\b", lambda m: names.get(m.group(0), m.group(0)), text)


def _prepare_inputs(inputs):
    """Pack each input as its std430 array: ``name -> (packed (N, stride), glsl type)``."""
    if not inputs:
        raise UsageError("inputs must hold at least one array (it sets the element count)")
    arrays, n = {}, None
    for name, value in inputs.items():
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
            raise UsageError(f"input name must be a GLSL identifier, got {name!r}")
        arr = np.asarray(value)
        if arr.ndim == 2 and arr.shape[1] == 1:
            arr = arr[:, 0]
        if arr.ndim not in (1, 2) or (arr.ndim == 2 and arr.shape[1] not in (2, 3, 4)):
            raise UsageError(f"input {name!r} must have shape (N,) or (N, 2..4), got {arr.shape}")
        if n is None:
            n = arr.shape[0]
        elif arr.shape[0] != n:
            raise UsageError(f"input {name!r} has {arr.shape[0]} elements, expected {n}")
        width = 1 if arr.ndim == 1 else arr.shape[1]
        if np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_:
            dtype, gtype = np.int32, _INT_TYPES[width]
        elif np.issubdtype(arr.dtype, np.floating):
            dtype, gtype = np.float32, _FLOAT_TYPES[width]
        else:
            raise UsageError(f"input {name!r} must be a float or integer array, got {arr.dtype}")
        arr = arr.astype(dtype).reshape(n, width)
        if width == 3:
            arr = np.concatenate([arr, np.zeros((n, 1), dtype)], axis=1)
        arrays[name] = (np.ascontiguousarray(arr), gtype)
    return arrays, n


def _levels(spec):
    if "levels" in spec:
        return [np.asarray(lv, np.float32) for lv in spec["levels"]]
    return [np.asarray(spec["data"], np.float32)]


def _check_texture(name, spec):
    if not isinstance(spec, dict):
        raise UsageError(f"texture {name!r} must be a dict(kind=..., data=...)")
    kind = spec.get("kind", "2d")
    if kind not in _SAMPLERS:
        raise UsageError(f"texture {name!r}: kind must be 2d, 2darray or cube, got {kind!r}")
    if ("data" in spec) == ("levels" in spec):
        raise UsageError(f"texture {name!r}: give exactly one of data and levels")
    if spec.get("filter", "linear") not in ("linear", "nearest"):
        raise UsageError(f"texture {name!r}: filter must be linear or nearest")
    _wrap_modes(spec.get("wrap", "clamp"))
    levels = _levels(spec)
    ndim = {"2d": 3, "2darray": 4, "cube": 4}[kind]
    base = levels[0].shape
    for lv, arr in enumerate(levels):
        if arr.ndim != ndim or not 1 <= arr.shape[-1] <= 4:
            raise UsageError(f"texture {name!r} level {lv}: expected {ndim} dimensions with 1..4 "
                             f"channels last, got shape {arr.shape}")
        if kind == "cube" and (arr.shape[0] != 6 or arr.shape[1] != arr.shape[2]):
            raise UsageError(f"texture {name!r} level {lv}: a cube map is (6, S, S, C), "
                             f"got {arr.shape}")
        want = tuple(max(s >> lv, 1) for s in base[-3:-1])
        if arr.shape[-3:-1] != want or arr.shape[-1] != base[-1] or arr.shape[:-3] != base[:-3]:
            raise UsageError(f"texture {name!r} level {lv}: shape {arr.shape} does not halve "
                             f"level 0's {base}")
        if not np.all(np.isfinite(arr)):
            raise UsageError(f"texture {name!r} level {lv} holds NaN or Inf values")


def _wrap_modes(wrap):
    """``"clamp"``, ``"repeat"`` or a pair ``(u, v)`` of them -> ``(u, v)``."""
    modes = (wrap, wrap) if isinstance(wrap, str) else tuple(wrap)
    if len(modes) != 2 or any(m not in ("clamp", "repeat") for m in modes):
        raise UsageError(f"texture wrap must be 'clamp', 'repeat' or a (u, v) pair of them, got {wrap!r}")
    return modes


def _make_texture(ctx, spec):
    import moderngl

    kind = spec.get("kind", "2d")
    levels = _levels(spec)
    base = np.ascontiguousarray(levels[0])
    comps = base.shape[-1]
    if kind == "2d":
        tex = ctx.texture((base.shape[1], base.shape[0]), comps, base.tobytes(), dtype="f4")
    elif kind == "2darray":
        tex = ctx.texture_array((base.shape[2], base.shape[1], base.shape[0]), comps,
                                base.tobytes(), dtype="f4")
    else:
        tex = ctx.texture_cube((base.shape[2], base.shape[1]), comps, base.tobytes(), dtype="f4")
    linear = spec.get("filter", "linear") == "linear"
    if len(levels) > 1:
        tex.build_mipmaps(0, len(levels) - 1)  # allocates the chain; overwritten below
        tex.use(location=0)
        for lv, arr in enumerate(levels[1:], start=1):
            arr = np.ascontiguousarray(arr)
            if kind == "2d":
                tex.write(arr.tobytes(), level=lv)
            elif kind == "2darray":
                sub3d = gl_function("glTexSubImage3D", None, *([ctypes.c_uint] + [ctypes.c_int] * 8
                                                               + [ctypes.c_uint, ctypes.c_void_p]))
                sub3d(_GL_TEXTURE_2D_ARRAY, lv, 0, 0, 0, arr.shape[2], arr.shape[1], arr.shape[0],
                      _GL_FORMATS[comps], _GL_FLOAT, arr.ctypes.data)
            else:
                sub2d = gl_function("glTexSubImage2D", None, *([ctypes.c_uint] + [ctypes.c_int] * 6
                                                               + [ctypes.c_uint, ctypes.c_void_p]))
                for face in range(6):
                    f = np.ascontiguousarray(arr[face])
                    sub2d(_GL_TEXTURE_CUBE_MAP_POSITIVE_X + face, lv, 0, 0, f.shape[1], f.shape[0],
                          _GL_FORMATS[comps], _GL_FLOAT, f.ctypes.data)
        tex.filter = ((moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR) if linear
                      else (moderngl.NEAREST_MIPMAP_NEAREST, moderngl.NEAREST))
    else:
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR) if linear else (moderngl.NEAREST,
                                                                         moderngl.NEAREST)
    if kind != "cube":
        # Clamp to edge unless asked: a lat-long map wraps in u only, an octahedral map not at all.
        wrap_u, wrap_v = _wrap_modes(spec.get("wrap", "clamp"))
        tex.repeat_x = wrap_u == "repeat"
        tex.repeat_y = wrap_v == "repeat"
    return tex


def _format_log(log: str, source) -> str:
    """The driver's log with each ``0:LINE(COL)`` mapped to ``file:line`` and the source line."""
    text_lines = source.text.splitlines()
    out = []
    for raw in log.splitlines():
        m = _ERROR_LINE.match(raw)
        if not m:
            continue
        line = int(m.group(2))
        origin = source.origin(line)
        where = f"{origin[0]}:{origin[1]}" if origin else "?"
        code = text_lines[line - 1].strip() if 1 <= line <= len(text_lines) else ""
        out.append(f"  {where} (bundled line {line}, col {m.group(3)}): {m.group(4)}\n"
                   f"      | {code}")
    if not out:  # an unrecognised log format: give it whole
        out = ["  " + " ".join(log.split())]
    return "GLSL compile failed:\n" + "\n".join(out)
