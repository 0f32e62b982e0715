"""Compiled solver functions, cached by hash under the cache folder.

Public entry points
-------------------
compile_function(f, folder, flags)   ``f``'s C code compiled (cobra_build.compile_library) into a
                                     library named by the hash of source, flags and CPU; loaded
                                     with casadi.external (``f`` itself if no compiler works).
cache_dir(settings), COMPILE_FLAGS
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from cobra_build import cache_root, compile_library

from .settings import MPCSettings


def cache_dir(settings: MPCSettings) -> Path:
    """The folder compiled controller libraries are cached in (created if missing):
    ``settings.solver.cache_dir``, else the per-user cache (cobra_build.cache_root:
    $COBRA_CACHE_DIR, else the platform's, e.g. ~/.cache/cobra-casadi)."""
    d = Path(settings.solver.cache_dir) if settings.solver.cache_dir else cache_root()
    d.mkdir(parents=True, exist_ok=True)
    return d


def _cpu_identity() -> str:
    """What -march=native compiles for: the CPU model and feature flags (a library cached on a
    shared home folder must not be loaded on another CPU)."""
    import platform

    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        keys = ("model name", "flags", "Features", "CPU part")
        return "|".join(sorted({ln for ln in lines if ln.split(":")[0].strip() in keys}))
    except OSError:
        return platform.machine() + platform.processor()


#: -O3 -march=native: the QP data evaluate in 1.10 ms instead of 1.48-1.56 ms (-O1, -O2, -O3
#: alone measured the same), at 37 s of compilation instead of 16 s; -ffast-math would save
#: another 0.1 ms but lets NaN through unnoticed, which the fallback logic relies on seeing
COMPILE_FLAGS = ("-O3", "-march=native")


def compile_function(f: ca.Function, folder: Path, flags=COMPILE_FLAGS) -> ca.Function:
    """C code of ``f`` compiled into a shared library under ``folder``, cached by the hash of the
    source, flags and CPU, loaded with casadi.external.  Returns ``f`` itself if no compiler
    works."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
        cg.add(f)
        src = Path(cg.generate(tmp + os.sep))
        code = src.read_text()
    digest = hashlib.sha256(
        (code + " ".join(flags) + ca.__version__ + _cpu_identity()).encode()
    ).hexdigest()[:16]
    lib = folder / f"{f.name()}_{digest}.so"
    if not lib.exists():
        part = folder / f".{lib.name}.{os.getpid()}.c"
        part.write_text(code)
        try:
            compile_library(part, lib, flags)
        except (OSError, subprocess.CalledProcessError):
            return f
        finally:
            part.unlink(missing_ok=True)
    return ca.external(f.name(), str(lib))
