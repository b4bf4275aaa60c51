"""Let numba's on-disk cache of the simulation kernel survive a reinstall of unchanged sources.

numba keys its cache on the compiled file's modification time and size. ``pip install`` writes
the installed copy with the time of the install, so every reinstall (each ``make test``) would
compile the kernel again. This gives the installed ``_kernel_jit.py`` the newest modification
time of the sources it is compiled from (``_kernel_jit.py`` and the slot numbers in
``kernel.py``): unchanged sources reuse the cache, a changed one compiles anew.

    .venv/bin/python -P scripts/stamp_kernel_cache.py   (run by `make venv`)
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

SOURCES = ("_kernel_jit.py", "kernel.py")


def main() -> int:
    spec = importlib.util.find_spec("flexlink_ros")
    if spec is None or not spec.submodule_search_locations:
        print("stamp_kernel_cache: flexlink_ros is not installed", file=sys.stderr)
        return 1
    installed = Path(next(iter(spec.submodule_search_locations))) / "simulation"
    source = Path(__file__).resolve().parent.parent / "flexlink_ros" / "simulation"
    if installed.resolve() == source.resolve():
        return 0  # an editable install compiles from the sources themselves
    newest = max(os.stat(source / f).st_mtime_ns for f in SOURCES)
    target = installed / SOURCES[0]
    os.utime(target, ns=(newest, newest))
    return 0


if __name__ == "__main__":
    sys.exit(main())
