"""How many threads numpy's BLAS (OpenBLAS) may use while the track stage runs.

The solve's dense products (the bundle adjustment's reduced camera system, a few hundred rows)
are too small for a second BLAS thread to pay: OpenBLAS's helper thread spins between calls and
takes the core the decoder and the keyframe-pair matching run on (sfm.pipeline). With one thread
the track stage took 7–9 % less wall time on the 1920 benchmark clips, the SfM stage 13–17 % less
(bench/results/sfm_speed.md). Results do not depend on it (the same products, one thread).

The library is found the way threadpoolctl finds it (not a dependency here): numpy's bundled
OpenBLAS, or any OpenBLAS mapped into the process; where none is found this does nothing.
"""
from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from typing import Iterator

_SET = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
        "openblas_set_num_threads")
_GET = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads", "openblas_get_num_threads64_",
        "openblas_get_num_threads")
_libs: list | None = None


def _candidates() -> list[str]:
    import numpy as np

    site = os.path.dirname(os.path.dirname(np.__file__))
    paths = []
    for pattern in ("numpy.libs/*openblas*", "numpy/.dylibs/*openblas*", "numpy/.libs/*openblas*"):
        paths += glob.glob(os.path.join(site, pattern))
    try:
        with open("/proc/self/maps") as fh:          # a system numpy linked to the system OpenBLAS
            paths += [line.split()[-1] for line in fh if "openblas" in line and line.split()[-1].startswith("/")]
    except OSError:
        pass
    return list(dict.fromkeys(paths))


def _openblas() -> list:
    """(get, set) function pairs of every OpenBLAS found (loaded once)."""
    global _libs
    if _libs is None:
        _libs = []
        for path in _candidates():
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            get = next((getattr(lib, n) for n in _GET if hasattr(lib, n)), None)
            put = next((getattr(lib, n) for n in _SET if hasattr(lib, n)), None)
            if get is not None and put is not None:
                get.restype, put.argtypes = ctypes.c_int, [ctypes.c_int]
                _libs.append((get, put))
    return _libs


@contextlib.contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """Limit OpenBLAS to ``n`` threads inside the block (process-wide), restored after."""
    libs = _openblas()
    before = [get() for get, _ in libs]
    for (_, put), b in zip(libs, before):
        if b > n:
            put(n)
    try:
        yield
    finally:
        for (_, put), b in zip(libs, before):
            put(b)


__all__ = ["blas_threads"]
