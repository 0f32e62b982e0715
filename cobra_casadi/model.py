"""Load the generated model: compiled C through ``casadi.external``, or serialized SX.

Public entry points
-------------------
load_model()          the cached ``Model`` of generated/ (compiled where a C compiler exists).
Model.function(name)  a ``casadi.Function`` of the derivation (compiled, or SX fallback).
Model.sx(name)        the same Function as SX (for ``expand=True`` solvers and AD).
Model.fd_function(name)  the compiled Function with finite-difference derivatives (CVODES).
Model.doc(name)       its docstring: order and units of every input and output.
Model.mapped(name, n) the compiled Function mapped over n columns (cached).
check_shape(), check_physical(), check_params(), check_finite()   the input checks every
                      entry point runs first.
shape_band(perimeter)  the supported shape range (b_min, b_max) in m.
ModelOutOfDate        raised when generated/ does not match derivation/.
library_dir(gen, manifest)   where the compiled libraries of gen's C live.

generated/ must match derivation/: a manifest whose source hash differs is refused with an
error that says to run ``make derive``; missing libraries are compiled from the committed C
(cobra_build.compile_libraries: in parallel, under a temporary name, renamed
into place).
"""

from __future__ import annotations

import json
import math
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from cobra_build import (
    FEASIBLE_FRACTION,
    IN_CHECKOUT,
    MASS_MODELS,
    BuildLock,
    cache_root,
    compile_libraries,
    data_dir,
    generated_dir,
    source_hash,
)


class ModelOutOfDate(RuntimeError):
    """generated/ does not match derivation/ (or is missing)."""


def shape_band(perimeter: float) -> tuple[float, float]:
    """Supported (b_min, b_max) in m for a ring of this perimeter: 1 %..99 % of P/4."""
    return FEASIBLE_FRACTION[0] * perimeter / 4, FEASIBLE_FRACTION[1] * perimeter / 4


def check_finite(name: str, value) -> None:
    """Raise ValueError naming ``name`` unless every entry of ``value`` is finite."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} = {value!r} is not finite")


def check_physical(mass: float | None = None, perimeter: float | None = None) -> None:
    """Raise ValueError unless mass and perimeter are finite and positive."""
    for name, value, unit in (("mass", mass, "kg"), ("perimeter", perimeter, "m")):
        if value is None:
            continue
        check_finite(name, value)
        if not value > 0:
            raise ValueError(f"{name} = {value} {unit} must be > 0")


def check_shape(b, perimeter: float, what: str = "b") -> None:
    """Raise ValueError unless every b lies in the supported band inside (0, P/4)."""
    check_physical(perimeter=perimeter)
    check_finite(what, b)
    lo, hi = shape_band(perimeter)
    arr = np.atleast_1d(np.asarray(b, dtype=float))
    bad = arr[(arr < lo) | (arr > hi)]
    if bad.size:
        raise ValueError(
            f"{what} = {bad[0]:.6g} m is outside the feasible band [{lo:.6g}, {hi:.6g}] m "
            f"({FEASIBLE_FRACTION[0]:.0%}..{FEASIBLE_FRACTION[1]:.0%} of P/4 = {perimeter / 4:.6g} "
            f"m for perimeter {perimeter:.6g} m; the ellipse degenerates at 0 and P/4)"
        )


@dataclass
class Model:
    """The generated Functions, loaded once per process."""

    manifest: dict
    compiled: bool
    libraries: dict | None  # {library stem: path of the compiled library}
    directory: Path | None = None  # where functions.json (the serialized SX) is
    _functions: dict = field(default_factory=dict)
    _sx: dict = field(default_factory=dict)
    _serialized: dict | None = None  # read at the first sx(): 16 MB a compiled run never needs
    _maps: dict = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return list(self.manifest["functions"])

    @property
    def output_columns(self) -> list[str]:
        return list(self.manifest["output_columns"])

    def mapped(self, name: str, n: int) -> ca.Function:
        """``function(name)`` mapped over n columns, built once per (name, n)."""
        key = (name, n)
        if key not in self._maps:
            self._maps[key] = self.function(name).map(n)
        return self._maps[key]

    def doc(self, name: str) -> str:
        return self.manifest["functions"][name]["doc"]

    def sx(self, name: str) -> ca.Function:
        if name not in self._sx:
            if self._serialized is None:
                self._serialized = json.loads((self.directory / "functions.json").read_text())
            if name not in self._serialized:
                raise KeyError(f"no generated function {name!r}; have {', '.join(self.names)}")
            self._sx[name] = ca.Function.deserialize(self._serialized[name])
        return self._sx[name]

    def function(self, name: str) -> ca.Function:
        if name not in self._functions:
            if name not in self.manifest["functions"]:
                raise KeyError(f"no generated function {name!r}; have {', '.join(self.names)}")
            if self.compiled:
                lib = self.libraries[self.manifest["functions"][name]["library"]]
                self._functions[name] = ca.external(name, str(lib))
            else:
                self._functions[name] = self.sx(name)
        return self._functions[name]

    def fd_function(self, name: str) -> ca.Function:
        """``function(name)`` with finite-difference derivatives: CVODES asks for a Jacobian
        when it builds an integrator, and the patch model's compiled pieces have none (their
        nested Newton solves, differentiated, compiled for minutes).  SX where nothing is
        compiled."""
        if not self.compiled:
            return self.sx(name)
        self.function(name)  # the KeyError for an unknown name
        lib = self.libraries[self.manifest["functions"][name]["library"]]
        return ca.external(name, str(lib), {"enable_fd": True, "fd_method": "central"})

    # --- checked, convenient entry points ---------------------------------------------------
    def semi_axis_a(self, b: float, perimeter: float) -> tuple[float, float]:
        """a = A(b) (m) and A'(b) for the fixed perimeter (m)."""
        check_shape(b, perimeter)
        a, dadb = self.function("semi_axis_a")(b, perimeter)
        return float(a), float(dadb)

    def posture(
        self, b: float, db: float, mass: float, perimeter: float, mass_model: str = "arc"
    ) -> dict:
        """Posture outputs: a (m), da (m/s), inertia [I1, I2, I3] (kg m²), inertia_rate (kg
        m²/s)."""
        _check_mass_model(mass_model)
        check_physical(mass, perimeter)
        check_shape(b, perimeter)
        check_finite("db", db)
        out = self.function(f"posture_{mass_model}")(b, db, mass, perimeter)
        return {
            "a": float(out[0]),
            "da": float(out[1]),
            "inertia": np.array(out[2]).ravel(),
            "inertia_rate": np.array(out[3]).ravel(),
        }

    def perimeter(self, a: float, b: float) -> float:
        """P(a, b) (m) of the ellipse with semi-axes a, b (m)."""
        for name, v in (("a", a), ("b", b)):
            check_finite(name, v)
            if not v > 0:
                raise ValueError(f"{name} = {v} m must be > 0")
        return float(self.function("perimeter")(a, b)[0])

    def cascade_rhs(self, x, b: float, db: float, params, mass_model: str = "arc") -> np.ndarray:
        """dx/dt of the cascade model for state x, shape (b, ḃ) and params [m, P, g, α]."""
        _check_mass_model(mass_model)
        check_params(params)
        check_shape(b, params[1])
        check_finite("x", x)
        check_finite("db", db)
        return np.array(self.function(f"cascade_rhs_{mass_model}")(x, [b, db], params)).ravel()

    def outputs(self, x, b: float, db: float, ddb: float, params, mass_model: str = "arc") -> dict:
        """User-facing outputs (SI units) of one state, keyed by the manifest's output columns."""
        _check_mass_model(mass_model)
        check_params(params)
        check_shape(b, params[1])
        check_finite("x", x)
        check_finite("shape rates", [db, ddb])
        vals = np.array(
            self.function(f"cascade_outputs_{mass_model}")(x, [b, db, ddb], params)
        ).ravel()
        return dict(zip(self.output_columns, vals))


def check_params(params) -> None:
    """params = [mass (kg), perimeter (m), gravity (m/s²), slope (rad)]."""
    if len(params) != 4:
        raise ValueError(
            f"params must be [mass, perimeter, gravity, slope], got {len(params)} values"
        )
    check_physical(params[0], params[1])
    check_finite("gravity", params[2])
    check_finite("slope", params[3])
    if not -math.pi / 2 < params[3] < math.pi / 2:
        raise ValueError(f"slope = {params[3]} rad is outside (-pi/2, pi/2)")


def _check_mass_model(mass_model: str) -> None:
    if mass_model not in MASS_MODELS:
        raise ValueError(f"mass_model = {mass_model!r}; valid: {', '.join(MASS_MODELS)}")


_LOCK = threading.Lock()
_CACHE: dict[Path, Model] = {}
_WARNED = False


def library_dir(gen: Path, manifest: dict) -> Path:
    """Where the libraries of ``gen``'s C are compiled: ``gen`` itself in a checkout or a folder
    named by COBRA_GENERATED_DIR or load_model; for the installed package's generated code,
    which is never written to, the per-user cache keyed by the manifest's C hash
    (cache_root()/models/<hash>)."""
    if IN_CHECKOUT or gen.resolve() != data_dir("generated").resolve():
        return gen
    return cache_root() / "models" / manifest["c_sha256"][:16]


def _compile_missing(gen: Path, manifest: dict) -> dict | None:
    """Compile the committed C into the libraries the manifest names; None if that fails."""
    global _WARNED
    out = library_dir(gen, manifest)
    try:
        if all((out / lib["library"]).exists() for lib in manifest["libraries"].values()):
            return {stem: out / lib["library"] for stem, lib in manifest["libraries"].items()}
        if out != gen:
            import sys

            print(
                f"cobra-casadi: compiling the generated C into {out} (first use, once per "
                "version: about a minute on 2 cores)",
                file=sys.stderr,
                flush=True,
            )
        with BuildLock(out):
            return compile_libraries(gen, manifest, out=out)
    except Exception as exc:  # no compiler, or it failed: fall back, once, loudly
        if not _WARNED:
            warnings.warn(
                f"cobra_casadi: could not compile the C of {gen} ({exc}); using the serialized SX "
                "functions (slower). Install a C compiler (in a checkout, then run `make derive`).",
                RuntimeWarning,
                stacklevel=3,
            )
            _WARNED = True
        return None


def load_model(directory: Path | None = None, *, compiled: bool = True) -> Model:
    """Load (once per process) the model in ``directory`` (default: generated/)."""
    import hashlib

    gen = Path(directory) if directory is not None else generated_dir()
    key = gen.resolve() / ("c" if compiled else "sx")
    with _LOCK:
        if key in _CACHE:
            return _CACHE[key]
        try:
            manifest = json.loads((gen / "manifest.json").read_text())
        except (OSError, ValueError) as exc:
            raise ModelOutOfDate(
                f"no usable {gen / 'manifest.json'} ({exc}): run `make derive`"
            ) from exc
        expected = source_hash()
        if manifest.get("source_hash") != expected:
            raise ModelOutOfDate(
                f"{gen} was generated from other derivation sources (manifest "
                f"{manifest.get('source_hash', '?')[:12]}, "
                f"derivation/ {expected[:12]}): run `make derive`"
            )
        for lib in manifest.get("libraries", {}).values():
            c_path = gen / lib["c_source"]
            if (
                not c_path.exists()
                or hashlib.sha256(c_path.read_bytes()).hexdigest() != lib["c_sha256"]
            ):
                raise ModelOutOfDate(
                    f"{c_path} is missing or differs from its manifest: run `make derive`"
                )
        libs = _compile_missing(gen, manifest) if compiled else None
        model = Model(manifest=manifest, compiled=libs is not None, libraries=libs, directory=gen)
        _CACHE[key] = model
        return model
