"""What a sweep is: its axes or points over scenario fields, its chunks, its fingerprint.

Public entry points
-------------------
load_sweep(path) -> Sweep            parse and check a sweep file (schema: docs/guide/sweeps.md).
Sweep.from_dict(data, where, root)   the same from a dict (``root``: folder for a relative base).
Axis, sweepable_fields(model), SWEEPABLE_TABLES, STATUSES, MODELS, PREDICTIONS, PATCH_FIELDS
field_type(base, name)               the Python type of a swept field.
PYBULLET_MAX_POINTS                  PyBullet sweeps with more points need ``--yes``.
DEFAULT_TOLERANCE_DEG                a compare sweep's heading tolerance unless it sets one.
grid_index(grid, t)                  the index of time t on the output grid (or None).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..discrete_settings import LAW_FIELDS
from ..scenario import Scenario, field_names
from ..settings import coerce, read_toml, resolve_path

#: Tables whose fields change a cascade run (discrete/mpc fields do not).
SWEEPABLE_TABLES = ("ring", "slope", "initial", "input", "run")
#: what a sweep runs: a reduced-order model (the cascade model, the patch model) or one of the
#: discrete rings (its [discrete] engine)
MODELS = ("cascade", "patch", "twin", "pybullet")
#: the reduced-order models a compare sweep sets against its ring (the sweep's ``prediction``)
PREDICTIONS = ("cascade", "patch")
#: the [discrete] fields the patch model reads (its contact law, elements and spheres); the rest
#: of that table describe a ring's numerics and are not sweepable with model = "patch"
PATCH_FIELDS = tuple(f"discrete.{k}" for k in ("elements", "sphere_radius", *LAW_FIELDS))
SWEEP_KEYS = (
    "name",
    "base",
    "model",
    "compare",
    "prediction",
    "tolerance_deg",
    "grid",
    "points",
    "times",
    "chunk_size",
    "max_points",
)
RANGE_KEYS = ("start", "stop", "num", "scale")
#: window_exceeded: the ring's contact reached the edge of its contact window (a ring lying
#: down or a patch wider than the window: the ring has left the model's domain)
STATUSES = ("ok", "contact_loss", "window_exceeded", "infeasible", "solver_failed")
MAX_CHUNK_POINTS = 50
#: a PyBullet point costs ~90 s (two 4 s runs at 11 s per simulated second): more need --yes
PYBULLET_MAX_POINTS = 8
#: heading tolerance (deg) of a compare sweep's VALIDITY.md unless the file sets tolerance_deg
DEFAULT_TOLERANCE_DEG = 2.0


def sweepable_fields(model: str = "cascade") -> list[str]:
    """Dotted scenario fields a sweep of ``model`` may vary: every field of the tables in
    SWEEPABLE_TABLES; for a ring the [discrete] table's too (but its engine, the model); for the
    patch model the [discrete] fields it reads (PATCH_FIELDS)."""
    tables = SWEEPABLE_TABLES if model == "cascade" else (*SWEEPABLE_TABLES, "discrete")
    return [
        f
        for f in field_names()
        if f.partition(".")[0] in tables
        and f != "discrete.engine"
        and (model != "patch" or not f.startswith("discrete.") or f in PATCH_FIELDS)
    ]


def field_type(base: Scenario, name: str):
    """The Python type of sweep field ``name`` (``table.leaf``) in the scenario ``base``."""
    table, _, leaf = name.partition(".")
    return typing.get_type_hints(type(getattr(base, table)))[leaf]


def _base_value(base: Scenario, name: str):
    table, _, leaf = name.partition(".")
    return getattr(getattr(base, table), leaf)


def _check_field(name: str, where: str, model: str) -> None:
    if name not in sweepable_fields(model):
        hint = (
            ' ([discrete] fields need model = "patch", "twin" or "pybullet")'
            if name.startswith("discrete.") and model == "cascade"
            else " (the patch model reads only its contact law from [discrete])"
            if name.startswith("discrete.") and model == "patch"
            else ""
        )
        raise ValueError(
            f"{where}: unknown field {name!r}{hint}; valid fields: "
            f"{', '.join(sweepable_fields(model))}"
        )


def _check_discrete(base: Scenario, fields, rows, where: str) -> None:
    """Every combination of the sweep's [discrete] values within its bounds (ValueError naming
    it): a ring setting out of range is a mistake in the file, not a point to report as
    infeasible.  ``rows``: the values of ``fields``, one tuple per point (or combination)."""
    cols = [j for j, f in enumerate(fields) if f.startswith("discrete.")]
    for combo in dict.fromkeys(tuple(r[j] for j in cols) for r in rows):
        updates = {fields[j]: v for j, v in zip(cols, combo)}
        try:
            base.with_updates(updates)
        except ValueError as exc:
            named = ", ".join(f"{k} = {v!r}" for k, v in updates.items())
            raise ValueError(f"{where}: {named}: {exc}") from None


def _flatten(table: dict, prefix: str = "") -> dict:
    """{"input": {"t0": v}} and {"input.t0": v} both give {"input.t0": v}; range tables stay
    whole."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and not (set(value) & set(RANGE_KEYS)):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


@dataclass(frozen=True)
class Axis:
    """One swept field of a grid.

    field: dotted scenario field, e.g. "input.t0".
    values: its values, in the order given (a range: linearly or geometrically spaced).
    log: True if the values came from a range with scale = "log" (figures use a log axis).
    """

    field: str
    values: tuple
    log: bool = False


def _parse_axis(name: str, spec, base: Scenario, where: str) -> Axis:
    where = f"{where}: {name}"
    tp = field_type(base, name)
    if isinstance(spec, dict):
        unknown = sorted(set(spec) - set(RANGE_KEYS))
        if unknown:
            raise ValueError(
                f"{where}: unknown range key(s) {', '.join(unknown)}; valid: "
                f"{', '.join(RANGE_KEYS)}"
            )
        missing = [k for k in ("start", "stop", "num") if k not in spec]
        if missing:
            raise ValueError(
                f"{where}: a range needs start, stop and num; missing {', '.join(missing)}"
            )
        if tp is not float:
            raise ValueError(
                f"{where}: a range needs a numeric field; {name} takes {tp.__name__} values, give "
                "a list"
            )
        start = coerce(spec["start"], float, f"{where}.start")
        stop = coerce(spec["stop"], float, f"{where}.stop")
        num = coerce(spec["num"], int, f"{where}.num")
        scale = spec.get("scale", "linear")
        if scale not in ("linear", "log"):
            raise ValueError(f"{where}: scale = {scale!r}; valid: linear, log")
        if num < 1:
            raise ValueError(f"{where}: num = {num} gives an empty range; it must be >= 1")
        if num > 1 and start == stop:
            raise ValueError(
                f"{where}: start = stop = {start} with num = {num} gives {num} identical values"
            )
        if scale == "log":
            if not (start > 0 and stop > 0):
                raise ValueError(
                    f'{where}: scale = "log" needs start > 0 and stop > 0, got start = {start}, '
                    f"stop = {stop}"
                )
            values = np.geomspace(start, stop, num)
        else:
            values = np.linspace(start, stop, num)
        # 12 significant digits: 1.85, not linspace's 1.8499999999999999
        return Axis(name, tuple(float(f"{v:.12g}") for v in values), log=scale == "log")
    if not isinstance(spec, list):
        raise ValueError(
            f"{where} = {spec!r} must be a list of values or a range table "
            f"{{start, stop, num, scale}}"
        )
    if not spec:
        raise ValueError(f"{where}: the list of values is empty")
    values = tuple(coerce(v, tp, f"{where}[{k}]") for k, v in enumerate(spec))
    dup = sorted({v for v in values if values.count(v) > 1}, key=str)
    if dup:
        raise ValueError(f"{where}: value(s) {', '.join(map(repr, dup))} appear more than once")
    return Axis(name, values)


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file.

    name: sweep name (figure titles, progress bar); default: the file's stem.
    base: the scenario every point modifies.
    fields: the swept dotted fields, in column order.
    axes: the grid's axes (the grid is their product, the last axis varying fastest), or None
      when the sweep lists explicit ``points``.
    explicit: the explicit points (tuples of values in ``fields`` order), or () for a grid.
    model: "cascade" (the cascade model), "patch" (the patch model, its contact law from the
      base's [discrete] table), "twin" or "pybullet" (the discrete ring on that engine: the
      base's [discrete] table with engine = model).
    compare: run the prediction *and* the ring on every point and tabulate their differences
      (model must be a ring); VALIDITY.md states where they agree.
    prediction: the reduced-order model a compare sweep sets against the ring: "cascade" or
      "patch" (its columns are named after it: cascade_heading_effect_deg, patch_...).
    tolerance_deg: heading tolerance (deg) of a compare sweep: its agreement_time_s column and
      VALIDITY.md's region of agreement.
    times: fixed times (s), on the base's output grid, at which the effects are also reported.
    chunk_size: points per chunk, the unit of work, of writing and of ``--resume``.
    max_points: sweeps with more points need ``--yes``.
    """

    name: str
    base: Scenario
    fields: tuple
    axes: tuple | None
    explicit: tuple = ()
    model: str = "cascade"
    compare: bool = False
    prediction: str = "cascade"
    tolerance_deg: float = DEFAULT_TOLERANCE_DEG
    times: tuple = ()
    chunk_size: int = 1
    max_points: int = 10_000

    @classmethod
    def from_dict(cls, data: dict, where: str = "sweep", root: Path | None = None) -> "Sweep":
        unknown = sorted(set(data) - set(SWEEP_KEYS))
        if unknown:
            raise ValueError(
                f"{where}: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(SWEEP_KEYS)}"
            )
        name = data.get("name", "sweep")
        if not isinstance(name, str) or not name or any(c in name for c in "/\\"):
            raise ValueError(f"{where}: name = {name!r} must be a non-empty string without slashes")
        model = data.get("model", "cascade")
        if model not in MODELS:
            raise ValueError(f"{where}: model = {model!r}; valid: {', '.join(MODELS)}")
        compare = data.get("compare", False)
        if not isinstance(compare, bool):
            raise ValueError(f"{where}: compare = {compare!r} must be true or false")
        if compare and model in PREDICTIONS:
            raise ValueError(
                f"{where}: compare = true compares a reduced-order model (prediction = "
                f'"cascade" or "patch") with a ring: set model = "twin" or "pybullet", not '
                f"{model!r}"
            )
        prediction = data.get("prediction", "cascade")
        if prediction not in PREDICTIONS:
            raise ValueError(
                f"{where}: prediction = {prediction!r}; valid: {', '.join(PREDICTIONS)}"
            )
        if "prediction" in data and not compare:
            raise ValueError(
                f"{where}: prediction applies to compare sweeps (compare = true); an effect "
                'sweep of the patch model is model = "patch"'
            )
        tolerance = coerce(
            data.get("tolerance_deg", DEFAULT_TOLERANCE_DEG), float, f"{where}: tolerance_deg"
        )
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"{where}: tolerance_deg = {tolerance} must be > 0 (deg)")
        if "tolerance_deg" in data and not compare:
            raise ValueError(f"{where}: tolerance_deg applies to compare sweeps (compare = true)")
        base = data.get("base")
        ring = None if model in PREDICTIONS else model  # the engine whose bounds apply
        if isinstance(base, str):
            path = Path(base)
            if not path.is_absolute():
                path = (root or Path.cwd()) / path
            base = Scenario.from_toml(path, engine=ring)
        elif isinstance(base, dict):
            base = Scenario.from_dict(
                {"name": f"{name}_base", **base}, where=f"{where}: [base]", engine=ring
            )
        else:
            raise ValueError(
                f'{where}: needs base = "scenario.toml" (a path) or a [base] table of scenario '
                "tables"
            )
        if ("grid" in data) == ("points" in data):
            raise ValueError(
                f"{where}: give either a [grid] table or [[points]], not "
                f"{'both' if 'grid' in data else 'neither'}"
            )
        if "grid" in data:
            if not isinstance(data["grid"], dict) or not data["grid"]:
                raise ValueError(f"{where}: [grid] must be a table naming at least one field")
            axes = []
            for fname, spec in _flatten(data["grid"]).items():
                _check_field(fname, f"{where}: [grid]", model)
                axes.append(_parse_axis(fname, spec, base, f"{where}: [grid]"))
            fields, explicit, axes = tuple(a.field for a in axes), (), tuple(axes)
            n = math.prod(len(a.values) for a in axes)
        else:
            pts = data["points"]
            if not isinstance(pts, list) or not pts:
                raise ValueError(f"{where}: points is empty; give at least one [[points]] table")
            flat = []
            for k, p in enumerate(pts):
                if not isinstance(p, dict) or not p:
                    raise ValueError(f"{where}: points[{k}] must be a table of field = value")
                flat.append(_flatten(p))
            fields = tuple(dict.fromkeys(f for p in flat for f in p))
            for f in fields:
                _check_field(f, f"{where}: [[points]]", model)
            explicit = tuple(
                tuple(
                    coerce(p[f], field_type(base, f), f"{where}: points[{k}].{f}")
                    if f in p
                    else _base_value(base, f)
                    for f in fields
                )
                for k, p in enumerate(flat)
            )
            axes, n = None, len(explicit)
        if axes is not None:
            ring_axes = [a for a in axes if a.field.startswith("discrete.")]
            _check_discrete(
                base,
                [a.field for a in ring_axes],
                list(itertools.product(*(a.values for a in ring_axes))),
                f"{where}: [grid]",
            )
        else:
            _check_discrete(base, fields, explicit, f"{where}: [[points]]")
        times = data.get("times")
        if times is None:  # whole seconds inside (0, duration) that lie on the output grid
            grid = base.output_times()
            times = [
                float(s)
                for s in range(1, math.ceil(base.run.duration))
                if grid_index(grid, s) is not None
            ]
        if not isinstance(times, list):
            raise ValueError(f"{where}: times = {times!r} must be a list of times (s)")
        times = tuple(coerce(t, float, f"{where}: times[{k}]") for k, t in enumerate(times))
        grid = base.output_times()
        for t in times:
            if not 0 < t < grid[-1]:
                raise ValueError(
                    f"{where}: times: {t} s is outside (0, {grid[-1]:g}) s, the base run's "
                    "duration (the end is always reported)"
                )
            if grid_index(grid, t) is None:
                raise ValueError(
                    f"{where}: times: {t} s is not on the output grid (run.output_dt = "
                    f"{base.run.output_dt} s)"
                )
        if len(set(times)) != len(times):
            raise ValueError(f"{where}: times {list(times)} repeat a value")
        chunk_size = data.get("chunk_size", min(MAX_CHUNK_POINTS, max(1, math.ceil(n / 64))))
        chunk_size = coerce(chunk_size, int, f"{where}: chunk_size")
        max_points = coerce(data.get("max_points", 10_000), int, f"{where}: max_points")
        for key, v in (("chunk_size", chunk_size), ("max_points", max_points)):
            if v < 1:
                raise ValueError(f"{where}: {key} = {v} must be >= 1")
        return cls(
            name=name,
            base=base,
            fields=fields,
            axes=axes,
            explicit=explicit,
            model=model,
            compare=compare,
            prediction=prediction,
            tolerance_deg=tolerance,
            times=tuple(sorted(times)),
            chunk_size=chunk_size,
            max_points=max_points,
        )

    # --- the points -----------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return (
            math.prod(len(a.values) for a in self.axes)
            if self.axes is not None
            else len(self.explicit)
        )

    @property
    def point_limit(self) -> int:
        """Points above which running needs --yes (max_points, and PYBULLET_MAX_POINTS on the
        PyBullet ring)."""
        if self.model == "pybullet":
            return min(self.max_points, PYBULLET_MAX_POINTS)
        return self.max_points

    @property
    def n_chunks(self) -> int:
        return -(-self.n_points // self.chunk_size)

    def chunk_points(self, k: int) -> list[tuple]:
        """The points (tuples of values in ``fields`` order) of chunk ``k``."""
        lo, hi = k * self.chunk_size, min(self.n_points, (k + 1) * self.chunk_size)
        if self.axes is None:
            return list(self.explicit[lo:hi])
        shape = [len(a.values) for a in self.axes]
        return [
            tuple(a.values[j] for a, j in zip(self.axes, np.unravel_index(i, shape)))
            for i in range(lo, hi)
        ]

    def spec(self) -> dict:
        """Everything that decides the results (names aside), as JSON-ready data."""
        base = self.base.to_dict()
        base.pop("name")
        spec = {
            "base": base,
            "fields": list(self.fields),
            "axes": None if self.axes is None else [dataclasses.asdict(a) for a in self.axes],
            "points": [list(p) for p in self.explicit],
            "times": list(self.times),
            "chunk_size": self.chunk_size,
        }
        if self.model != "cascade":  # (a cascade sweep's spec, and fingerprint, as before)
            spec["sweep_model"] = self.model
        if self.compare:
            spec.update(compare=True, tolerance_deg=self.tolerance_deg)
            if self.prediction != "cascade":
                spec["prediction"] = self.prediction
        return json.loads(json.dumps(spec, default=list))

    def fingerprint(self) -> str:
        """Hash of spec() and of the generated model's C source: what --resume must match."""
        from ..model import load_model

        spec = {**self.spec(), "model": load_model().manifest.get("c_sha256")}
        return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()


def grid_index(grid: np.ndarray, t: float):
    """The index of time t (s) on the output grid, or None if t is not one of its points."""
    k = int(np.searchsorted(grid, t - 1e-9 * max(1.0, abs(t))))
    return k if k < len(grid) and abs(grid[k] - t) <= 1e-9 * max(1.0, abs(t)) else None


def load_sweep(path) -> Sweep:
    """Read and check a sweep TOML file, or a shipped sweep by name (a relative ``base`` path is
    relative to the file)."""
    path = resolve_path(path, "sweep")
    data = read_toml(path, "sweep")
    return Sweep.from_dict(data, where=str(path), root=path.resolve().parent)
