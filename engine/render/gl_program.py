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


__all__ = ["shader_source", "gl_matrix", "set_uniform"]
