"""Run small dense linear algebra on one BLAS thread.

SLSQP and the design models work on 20 x 20 matrices. With OpenBLAS's default of one thread
per core, every such call wakes the BLAS thread pool; on a loaded two-core machine that made
one SLSQP iteration take ~16 ms instead of ~0.1 ms (measured: the second-order design 186 ms
vs 1 ms). :func:`single_blas_thread` sets the OpenBLAS libraries already loaded by numpy and
scipy to one thread for the duration of a solve and restores them afterwards. Where no
OpenBLAS is found (another BLAS, another OS) it does nothing.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import threading

_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
            "openblas_set_num_threads64_", "openblas_set_num_threads")
_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
            "openblas_get_num_threads64_", "openblas_get_num_threads")

_lock = threading.Lock()
_depth = 0
_saved: list[tuple] = []
_libs: list[tuple] | None = None


def _loaded_openblas() -> list[tuple]:
    """(set, get) function pairs of every OpenBLAS mapped into this process."""
    global _libs
    if _libs is not None:
        return _libs
    _libs = []
    try:
        with open("/proc/self/maps") as maps:
            fields = (line.split() for line in maps)
            paths = sorted({f[5] for f in fields
                            if len(f) >= 6 and "openblas" in os.path.basename(f[5]).lower()})
    except OSError:
        return _libs
    mode = getattr(os, "RTLD_NOLOAD", 0) | getattr(os, "RTLD_LAZY", 1)
    for path in paths:
        try:
            lib = ctypes.CDLL(path, mode=mode)
        except OSError:
            continue
        setter = next((getattr(lib, n) for n in _SETTERS if hasattr(lib, n)), None)
        getter = next((getattr(lib, n) for n in _GETTERS if hasattr(lib, n)), None)
        if setter is not None and getter is not None:
            setter.argtypes = [ctypes.c_int]
            setter.restype = None
            getter.argtypes = []
            getter.restype = ctypes.c_int
            _libs.append((setter, getter))
    return _libs


@contextlib.contextmanager
def single_blas_thread():
    """Context manager: OpenBLAS on one thread inside, the previous setting restored after."""
    global _depth, _saved
    with _lock:
        if _depth == 0:
            _saved = []
            for setter, getter in _loaded_openblas():
                try:
                    _saved.append((setter, int(getter())))
                    setter(1)
                except (OSError, ValueError):  # pragma: no cover - defensive
                    pass
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                for setter, n in _saved:
                    setter(max(1, n))
                _saved = []
