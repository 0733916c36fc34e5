"""The GL plumbing the renderer's passes share: shader sources from ``resources/shaders`` and uniforms."""
from __future__ import annotations

from importlib import resources as _res

import numpy as np

_GLSL_VERSION = "#version 330 core\n"


def shader_source(*names: str, defines: tuple[str, ...] = ()) -> str:
    """The GLSL version line, a ``#define`` per name of ``defines`` and the named files of
    ``resources/shaders``, in order."""
    folder = _res.files("panocomp.resources") / "shaders"
    return (_GLSL_VERSION + "".join(f"#define {d}\n" for d in defines)
            + "".join((folder / n).read_text(encoding="utf-8") for n in names))


def gl_matrix(m: np.ndarray) -> bytes:
    """A matrix (or a stack of them) as GLSL reads it: column-major float32."""
    m = np.asarray(m, np.float32)
    return np.ascontiguousarray(np.swapaxes(m, -1, -2)).tobytes()


def set_uniform(prog, name: str, value) -> None:
    """Set a uniform the compiler kept (scalars, tuples, or raw bytes for matrices and arrays)."""
    try:
        u = prog[name]
    except KeyError:
        return
    if isinstance(value, bytes):
        u.write(value[:u.array_length * u.element_size])   # an array the compiler trimmed: its head
    else:
        u.value = value




class ProgramVariants:
    """One shader program per set of ``#define`` s, compiled on first use. A CPU rasteriser such as
    llvmpipe executes both sides of every branch and a loop's body at least once, so features a draw
    does not use are compiled out rather than switched off by a uniform. Uniforms given to ``set``
    are kept and written to a variant when ``get`` hands it out; per-draw uniforms go to the program
    ``get`` returns."""

    def __init__(self, ctx, vertex: tuple[str, ...], fragment: tuple[str, ...]):
        self.ctx, self.vertex, self.fragment = ctx, tuple(vertex), tuple(fragment)
        self._programs: dict[frozenset, object] = {}
        self._state: dict[str, tuple[object, int]] = {}
        self._applied: dict[frozenset, int] = {}
        self._version = 0

    def set(self, name: str, value) -> None:
        self._version += 1
        self._state[name] = (value, self._version)

    def get(self, defines=frozenset()):
        defines = frozenset(defines)
        prog = self._programs.get(defines)
        if prog is None:
            names = tuple(sorted(defines))
            prog = self._programs[defines] = self.ctx.program(
                vertex_shader=shader_source(*self.vertex, defines=names),
                fragment_shader=shader_source(*self.fragment, defines=names))
            self._applied[defines] = 0
        seen = self._applied[defines]
        if seen < self._version:
            for name, (value, version) in self._state.items():
                if version > seen:
                    set_uniform(prog, name, value)
            self._applied[defines] = self._version
        return prog

    def release(self) -> None:
        for prog in self._programs.values():
            prog.release()
        self._programs, self._applied = {}, {}


__all__ = ["shader_source", "gl_matrix", "set_uniform", "ProgramVariants"]
