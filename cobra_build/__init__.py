"""Build facts shared by the derivation (`make derive`) and the runtime: the one module both import.

The derivation (cobra_derivation: SymPy, code generation) and the runtime (cobra_casadi,
cobra_sim: numerics) never import each other; what both need lives here, with no SymPy and no
CasADi import.

Public entry points
-------------------
REPO, IN_CHECKOUT         the repository root (site-packages when installed); whether it is a
                          checkout (pyproject.toml and derivation/ beside the packages).
data_dir(name)            generated/, scenarios/ or sweeps/: the checkout's own folder, or the
                          installed package's copy (cobra_casadi/_data/NAME, package data).
generated_dir()           where the generated code is (COBRA_GENERATED_DIR overrides it).
cache_root()              the per-user cache folder ($COBRA_CACHE_DIR, else the platform's).
package_version()         the installed distribution's version (pyproject.toml's in a checkout).
SETTINGS                  the derivation's settings (AGM and Newton steps, the contact windows).
MASS_MODELS, FEASIBLE_FRACTION   the two mass models; the supported band of b (fractions of P/4).
source_hash()             what generated/manifest.json records: a sha256 of the derivation's
                          sources, this module and SETTINGS (the runtime refuses another).
library_of(name), library_name(stem, hash), LIBRARY_STEMS   which C library holds a Function.
compile_library(c, out, flags), compile_libraries(dir, manifest, reuse)   gcc, atomic, parallel
                          (LIBRARY_FLAGS: per-library flags).
BuildLock(dir)            an exclusive lock on <dir>/.lock around builds and their renames.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: a checkout (the repository's work tree) or an installed package (site-packages): in a
#: checkout the data folders are the repository's own and `make derive` writes generated/
IN_CHECKOUT = (REPO / "pyproject.toml").is_file() and (REPO / "derivation").is_dir()
#: the derivation's sources: derivation/ in a checkout, the installed cobra_derivation package
DERIVATION = REPO / ("derivation" if IN_CHECKOUT else "cobra_derivation")
#: the shipped data folders, mapped into the package as cobra_casadi/_data/NAME (pyproject.toml)
DATA_FOLDERS = ("generated", "scenarios", "sweeps")
MASS_MODELS = ("arc", "angle")
#: Iterations of the arithmetic–geometric mean in P(a, b); six reach machine precision for
#: b/a (or a/b) down to 1e-3.  Newton steps on u = a² for a = A(b): four reach machine
#: precision on the supported band (tests/test_posture.py).
#: contact_windows: the discrete ring's contact windows W (2W + 1 elements around the lowest
#: point), one generated twin each, and a PyBullet contact step for the first
#: pybullet_windows of them; the runtime picks the smallest that covers the patch (sim/contact.py).
SETTINGS = {
    "agm_iterations": 6,
    "newton_steps": 4,
    "coarse_agm_iterations": 4,
    "contact_windows": [8, 12, 24, 48],
    "pybullet_windows": 3,
}
#: The generated C is split in four libraries: the cascade model's (small), the discrete ring's
#: in two halves of similar size that the two cores compile side by side (the twin's Jacobians
#: make them 30 times the cascade's C), and the patch prediction's couple Jacobian.
LIBRARY_STEMS = ("cobra_model", "cobra_discrete", "cobra_twin", "cobra_patch")
#: gcc flags per library (default -O3).  The patch couple's 91 k-instruction Jacobian compiled in
#: 65 s at -O3 and in 24 s at -O1, which also ran it faster (8 stages 1.22 ms against 1.65 ms).
LIBRARY_FLAGS = {"cobra_patch": ("-O1",)}
DEFAULT_FLAGS = ("-O3",)
#: the Functions of the cobra_patch library
PATCH_LIBRARY_FUNCTIONS = ("patch_couple_pass",)
#: The supported band of b as fractions of P/4: the ellipse degenerates at both ends.
FEASIBLE_FRACTION = (0.01, 0.99)


def data_dir(name: str) -> Path:
    """The shipped folder ``name`` (one of DATA_FOLDERS): the repository's own in a checkout,
    the installed package's copy otherwise (never written to there)."""
    if name not in DATA_FOLDERS:
        raise ValueError(f"data folder {name!r}; valid: {', '.join(DATA_FOLDERS)}")
    return REPO / name if IN_CHECKOUT else REPO / "cobra_casadi" / "_data" / name


def generated_dir() -> Path:
    """generated/ (``data_dir``), or the folder COBRA_GENERATED_DIR names."""
    env = os.environ.get("COBRA_GENERATED_DIR")
    return Path(env) if env else data_dir("generated")


def cache_root() -> Path:
    """The per-user cache folder of compiled libraries (not created): $COBRA_CACHE_DIR, else
    the platform's cache folder ($XDG_CACHE_HOME or ~/.cache on Linux, ~/Library/Caches on
    macOS, %LOCALAPPDATA% on Windows) / cobra-casadi."""
    import sys

    env = os.environ.get("COBRA_CACHE_DIR")
    if env:
        return Path(env)
    if sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    elif os.name == "nt":
        base = Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local"))
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "cobra-casadi"


def package_version() -> str:
    """The version of the cobra-casadi distribution: its installed metadata, else (a checkout
    run without installing) pyproject.toml's."""
    from importlib import metadata

    try:
        return metadata.version("cobra-casadi")
    except metadata.PackageNotFoundError:
        import tomllib

        return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]


def source_hash() -> str:
    """SHA-256 of the derivation sources, this file and SETTINGS: what generated/ was built from."""
    h = hashlib.sha256()
    for path in [*sorted(DERIVATION.glob("*.py")), Path(__file__)]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(json.dumps(SETTINGS, sort_keys=True).encode())
    return h.hexdigest()


def library_of(name: str) -> str:
    """The library stem of generated Function ``name``: the twin's two largest windows go to
    cobra_twin, the rest of the discrete ring to cobra_discrete, the patch couple's Jacobian to
    cobra_patch, the cascade and patch models to cobra_model."""
    big = {
        f"twin_{kind}_w{w}" for kind in ("rhs", "outputs") for w in SETTINGS["contact_windows"][-2:]
    }
    if name in big:
        return LIBRARY_STEMS[2]
    if name in PATCH_LIBRARY_FUNCTIONS:
        return LIBRARY_STEMS[3]
    return LIBRARY_STEMS[1] if name.startswith(("twin_", "ring_contact_step")) else LIBRARY_STEMS[0]


def library_name(stem: str, c_hash: str) -> str:
    """File name of the compiled library ``stem`` for a C source of sha256 ``c_hash``."""
    return f"lib{stem}_{c_hash[:12]}.so"


def compile_library(c_path: Path, out_path: Path, flags=DEFAULT_FLAGS) -> None:
    """Compile ``c_path`` into the shared library ``out_path`` with $CC (gcc) and ``flags``,
    atomically (temporary name, then rename).  Raises OSError or CalledProcessError."""
    cc = os.environ.get("CC", "gcc")
    tmp = out_path.with_name(f".{out_path.name}.{os.getpid()}.tmp")
    cmd = [cc, *flags, "-fPIC", "-shared", str(c_path), "-o", str(tmp), "-lm"]
    try:
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        os.replace(tmp, out_path)
    finally:
        if tmp.exists():
            tmp.unlink()


def compile_libraries(
    directory: Path, manifest: dict, reuse: Path | None = None, out: Path | None = None
) -> dict:
    """Compile every library of ``manifest`` missing from ``out`` (default ``directory``) from
    its C in ``directory``, as many at a time as there are cores; a library already built in
    ``reuse`` from the same C (its name carries the C's hash) is copied instead.  Returns
    {stem: path of the library}."""
    import shutil

    out = directory if out is None else out
    todo, paths = [], {}
    for stem, lib in manifest["libraries"].items():
        paths[stem] = out / lib["library"]
        if paths[stem].exists():
            continue
        if reuse is not None and (reuse / lib["library"]).exists():
            shutil.copy2(reuse / lib["library"], paths[stem])
        else:
            flags = LIBRARY_FLAGS.get(stem, DEFAULT_FLAGS)
            todo.append((directory / lib["c_source"], paths[stem], flags))
    with ThreadPoolExecutor(max_workers=max(1, min(len(todo), os.cpu_count() or 1))) as pool:
        for future in [pool.submit(compile_library, *job) for job in todo]:
            future.result()
    return paths


class BuildLock:
    """An exclusive lock on ``<dir>/.lock`` so two builds never interleave their renames."""

    def __init__(self, directory: Path):
        directory.mkdir(parents=True, exist_ok=True)
        self.path = directory / ".lock"

    def __enter__(self):
        import fcntl

        self.fh = open(self.path, "w")
        fcntl.flock(self.fh, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        import fcntl

        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()
