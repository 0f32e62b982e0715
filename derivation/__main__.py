"""`python -m cobra_derivation [--out DIR] [--force] [--no-compile]`: what `make derive` runs.

Does nothing (in well under a second) when generated/ already matches the derivation sources
and its library is compiled; otherwise derives, generates C, compiles and writes the manifest.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from cobra_build import BuildLock, compile_libraries, generated_dir, source_hash


def sources_current(out: Path):
    """The manifest if generated/ was derived from the current sources (C present), else None."""
    import hashlib

    try:
        manifest = json.loads((out / "manifest.json").read_text())
        for lib in manifest["libraries"].values():
            if hashlib.sha256((out / lib["c_source"]).read_bytes()).hexdigest() != lib["c_sha256"]:
                return None
    except (OSError, ValueError, KeyError):
        return None
    return manifest if manifest.get("source_hash") == source_hash() else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m cobra_derivation", description=__doc__.splitlines()[0]
    )
    ap.add_argument(
        "--out", type=Path, default=generated_dir(), help="output folder (default: generated/)"
    )
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    ap.add_argument("--no-compile", action="store_true", help="write sources only, do not compile")
    args = ap.parse_args(argv)
    manifest = None if args.force else sources_current(args.out)
    if manifest is not None:
        missing = [
            lib["library"]
            for lib in manifest["libraries"].values()
            if not (args.out / lib["library"]).exists()
        ]
        if missing and not args.no_compile:
            # A fresh checkout: the committed C matches the derivation; only compile it.
            t0 = time.perf_counter()
            with BuildLock(args.out):
                compile_libraries(args.out, manifest)
            print(
                f"derive: sources up to date; compiled {', '.join(missing)} in "
                f"{time.perf_counter() - t0:.1f} s"
            )
            return 0
        print(f"derive: {args.out} is up to date (source hash {source_hash()[:12]})")
        return 0
    from .emit import generate  # imports SymPy and CasADi only when there is work to do

    t0 = time.perf_counter()
    manifest = generate(args.out, compile_c=not args.no_compile)
    tm = manifest["_timing"]
    print(
        f"derive: {len(manifest['functions'])} functions -> {args.out}  "
        f"(derivation {tm['derive_s']:.1f} s, code generation {tm['codegen_s']:.1f} s, "
        f"compilation {tm['compile_s']:.1f} s, total {time.perf_counter() - t0:.1f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
