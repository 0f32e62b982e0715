"""generated/ from the model Functions: C sources, headers, libraries, manifest (atomic, locked).

generate(out_dir)       write generated/: C sources and headers (the libraries of
                        cobra_build.library_of), serialized SX functions, manifest.json; compile
                        the shared libraries.  Atomic and locked.
write_sources(out_dir)  the same without compiling.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import casadi as ca
import sympy as sp

from cobra_build import (
    LIBRARY_STEMS,
    MASS_MODELS,
    SETTINGS,
    BuildLock,
    compile_libraries,
    library_name,
    library_of,
    package_version,
    source_hash,
)

from . import discrete, patch
from .codegen import OUTPUT_COLUMNS, PARAM_NAMES, build_functions


def _signature(f):
    return {
        "inputs": [[f.name_in(i), f.size1_in(i), f.size2_in(i)] for i in range(f.n_in())],
        "outputs": [[f.name_out(i), f.size1_out(i), f.size2_out(i)] for i in range(f.n_out())],
    }


#: Functions that CVODES differentiates through casadi.external get their Jacobian compiled too.
WITH_JACOBIAN = (
    tuple(f"cascade_{k}_{m}" for k in ("ode", "rhs") for m in MASS_MODELS)
    + ("tumbling_rhs", "torus_rhs")
    + tuple(f"twin_rhs_w{w}" for w in SETTINGS["contact_windows"])
)


def write_sources(out_dir: Path, funcs=None) -> dict:
    """Write the C source, header, serialized SX functions and manifest into ``out_dir``."""
    t0 = time.perf_counter()
    funcs = funcs if funcs is not None else build_functions()
    t_derive = time.perf_counter() - t0
    t0 = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    libraries, combined = {}, hashlib.sha256()
    for stem in LIBRARY_STEMS:
        mine = {name: fd for name, fd in funcs.items() if library_of(name) == stem}
        cg = ca.CodeGenerator(f"{stem}.c", {"with_header": True})
        for name, (f, _doc) in mine.items():
            cg.add(f)
            if name in WITH_JACOBIAN:
                cg.add(f.jacobian())
        cg.generate(str(out_dir) + os.sep)
        c_path = out_dir / f"{stem}.c"
        header = ["/* cobra-casadi generated model: DO NOT EDIT, run `make derive`.", " *"]
        for name, (_f, doc) in mine.items():
            header += (
                [f" * {name}"]
                + [f" *   {line}" if line else " *" for line in doc.splitlines()]
                + [" *"]
            )
        header += [" */", ""]
        c_path.write_text("\n".join(header) + c_path.read_text())
        c_hash = hashlib.sha256(c_path.read_bytes()).hexdigest()
        combined.update(c_hash.encode())
        libraries[stem] = {
            "c_source": c_path.name,
            "c_sha256": c_hash,
            "library": library_name(stem, c_hash),
        }
    serialized = {name: f.serialize() for name, (f, _doc) in funcs.items()}
    (out_dir / "functions.json").write_text(json.dumps(serialized, indent=0, sort_keys=True) + "\n")
    manifest = {
        "source_hash": source_hash(),
        "package_version": package_version(),  # which release of cobra-casadi derived it
        "settings": SETTINGS,
        "casadi_version": ca.__version__,
        "sympy_version": sp.__version__,
        "c_sha256": combined.hexdigest(),  # of all the C: what sweeps fingerprint
        "libraries": libraries,
        "parameters": list(PARAM_NAMES),
        "output_columns": list(OUTPUT_COLUMNS),
        "patch_columns": list(patch.PATCH_COLUMNS),
        "twin_output_columns": list(discrete.TWIN_OUTPUT_COLUMNS),
        "functions": {
            name: {**_signature(f), "doc": doc, "library": library_of(name)}
            for name, (f, doc) in funcs.items()
        },
    }
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    manifest["_timing"] = {"derive_s": t_derive, "codegen_s": time.perf_counter() - t0}
    return manifest


def generate(out_dir: Path, compile_c: bool = True) -> dict:
    """Regenerate ``out_dir`` (normally generated/): build in a temporary folder, then rename.

    Returns the manifest with a ``_timing`` entry (derive_s, codegen_s, compile_s).
    """
    out_dir = Path(out_dir)
    with BuildLock(out_dir):
        tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=out_dir))
        try:
            manifest = write_sources(tmp)
            t0 = time.perf_counter()
            if compile_c:
                compile_libraries(tmp, manifest, reuse=out_dir)
            manifest["_timing"]["compile_s"] = time.perf_counter() - t0
            # Old libraries go first; the manifest is renamed last, so a reader that sees the
            # new manifest also finds the new C sources and libraries.
            keep = {lib["library"] for lib in manifest["libraries"].values()}
            for stem in LIBRARY_STEMS:
                for old in out_dir.glob(f"lib{stem}_*.so"):
                    if old.name not in keep:
                        old.unlink()
            for item in sorted(tmp.iterdir(), key=lambda p: p.name == "manifest.json"):
                os.replace(item, out_dir / item.name)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return manifest
