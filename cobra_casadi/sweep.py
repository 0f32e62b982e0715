"""Parameter sweeps: the input's heading effect over grids of scenarios, on every core or on Dask.

Public entry points
-------------------
load_sweep(path) -> Sweep            parse and check a sweep file (schema: docs/sweep.md).
Sweep.from_dict(data, where, root)   the same from a dict (``root``: folder for a relative base).
run_sweep(sweep, out, ...) -> SweepResult    run it (local processes or Dask), write DIR.
point_metrics(scenario, times)       the numbers one run contributes (equal to simulate()'s).
main_sweep(args) -> int              ``cobra sweep SWEEP.toml --out DIR [...]``.

Each point is the base scenario with the swept fields replaced; it runs twice: as given and as
its no-input baseline (the same scenario with ``input.kind = "constant"``; the baseline's
amplitude, t0 and sharpness, which a constant b ignores, are reset to the base's so that points
differing only in them share one baseline run, cached per process).  The table's "effect"
columns are (with input) minus (without) at the end and at the fixed ``times``.

DIR holds sweep.json (what is being run), chunks/chunk-NNNNNN.parquet (one per finished chunk,
written under a temporary name and renamed, so a killed sweep loses only the chunks in flight),
and, when every chunk is done, results.parquet, results.csv and the PNG figures.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
import os
import threading
import time
import typing
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scenario import Scenario, field_names
from .settings import coerce, read_toml

#: Tables whose fields change a cascade run (discrete/mpc fields do not).
SWEEPABLE_TABLES = ("ring", "slope", "initial", "input", "run")
SWEEP_KEYS = ("name", "base", "grid", "points", "times", "chunk_size", "max_points")
RANGE_KEYS = ("start", "stop", "num", "scale")
STATUSES = ("ok", "contact_loss", "infeasible", "solver_failed")
MAX_CHUNK_POINTS = 50


def sweepable_fields() -> list[str]:
    """Dotted scenario fields a sweep may vary (every field of the tables in SWEEPABLE_TABLES)."""
    return [f for f in field_names() if f.partition(".")[0] in SWEEPABLE_TABLES]


def _field_type(base: Scenario, name: str):
    table, _, leaf = name.partition(".")
    return typing.get_type_hints(type(getattr(base, table)))[leaf]


def _base_value(base: Scenario, name: str):
    table, _, leaf = name.partition(".")
    return getattr(getattr(base, table), leaf)


def _check_field(name: str, where: str) -> None:
    if name not in sweepable_fields():
        raise ValueError(f"{where}: unknown field {name!r}; valid fields: {', '.join(sweepable_fields())}")


def _flatten(table: dict, prefix: str = "") -> dict:
    """{"input": {"t0": v}} and {"input.t0": v} both give {"input.t0": v}; range tables stay whole."""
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
    tp = _field_type(base, name)
    if isinstance(spec, dict):
        unknown = sorted(set(spec) - set(RANGE_KEYS))
        if unknown:
            raise ValueError(f"{where}: unknown range key(s) {', '.join(unknown)}; valid: {', '.join(RANGE_KEYS)}")
        missing = [k for k in ("start", "stop", "num") if k not in spec]
        if missing:
            raise ValueError(f"{where}: a range needs start, stop and num; missing {', '.join(missing)}")
        if tp is not float:
            raise ValueError(f"{where}: a range needs a numeric field; {name} takes {tp.__name__} values, give a list")
        start = coerce(spec["start"], float, f"{where}.start")
        stop = coerce(spec["stop"], float, f"{where}.stop")
        num = coerce(spec["num"], int, f"{where}.num")
        scale = spec.get("scale", "linear")
        if scale not in ("linear", "log"):
            raise ValueError(f"{where}: scale = {scale!r}; valid: linear, log")
        if num < 1:
            raise ValueError(f"{where}: num = {num} gives an empty range; it must be >= 1")
        if num > 1 and start == stop:
            raise ValueError(f"{where}: start = stop = {start} with num = {num} gives {num} identical values")
        if scale == "log":
            if not (start > 0 and stop > 0):
                raise ValueError(f"{where}: scale = \"log\" needs start > 0 and stop > 0, got start = {start}, stop = {stop}")
            values = np.geomspace(start, stop, num)
        else:
            values = np.linspace(start, stop, num)
        # 12 significant digits: 1.85, not linspace's 1.8499999999999999
        return Axis(name, tuple(float(f"{v:.12g}") for v in values), log=scale == "log")
    if not isinstance(spec, list):
        raise ValueError(f"{where} = {spec!r} must be a list of values or a range table {{start, stop, num, scale}}")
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
    times: fixed times (s), on the base's output grid, at which the effects are also reported.
    chunk_size: points per chunk, the unit of work, of writing and of ``--resume``.
    max_points: sweeps with more points need ``--yes``.
    """

    name: str
    base: Scenario
    fields: tuple
    axes: tuple | None
    explicit: tuple = ()
    times: tuple = ()
    chunk_size: int = 1
    max_points: int = 10_000

    @classmethod
    def from_dict(cls, data: dict, where: str = "sweep", root: Path | None = None) -> "Sweep":
        unknown = sorted(set(data) - set(SWEEP_KEYS))
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(SWEEP_KEYS)}")
        name = data.get("name", "sweep")
        if not isinstance(name, str) or not name or any(c in name for c in "/\\"):
            raise ValueError(f"{where}: name = {name!r} must be a non-empty string without slashes")
        base = data.get("base")
        if isinstance(base, str):
            path = Path(base)
            if not path.is_absolute():
                path = (root or Path.cwd()) / path
            base = Scenario.from_toml(path)
        elif isinstance(base, dict):
            base = Scenario.from_dict({"name": f"{name}_base", **base}, where=f"{where}: [base]")
        else:
            raise ValueError(f"{where}: needs base = \"scenario.toml\" (a path) or a [base] table of scenario tables")
        if ("grid" in data) == ("points" in data):
            raise ValueError(f"{where}: give either a [grid] table or [[points]], not {'both' if 'grid' in data else 'neither'}")
        if "grid" in data:
            if not isinstance(data["grid"], dict) or not data["grid"]:
                raise ValueError(f"{where}: [grid] must be a table naming at least one field")
            axes = []
            for fname, spec in _flatten(data["grid"]).items():
                _check_field(fname, f"{where}: [grid]")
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
                _check_field(f, f"{where}: [[points]]")
            explicit = tuple(
                tuple(coerce(p[f], _field_type(base, f), f"{where}: points[{k}].{f}") if f in p else _base_value(base, f)
                      for f in fields)
                for k, p in enumerate(flat))
            axes, n = None, len(explicit)
        times = data.get("times")
        if times is None:  # whole seconds inside (0, duration) that lie on the output grid
            grid = base.output_times()
            times = [float(s) for s in range(1, math.ceil(base.run.duration)) if _grid_index(grid, s) is not None]
        if not isinstance(times, list):
            raise ValueError(f"{where}: times = {times!r} must be a list of times (s)")
        times = tuple(coerce(t, float, f"{where}: times[{k}]") for k, t in enumerate(times))
        grid = base.output_times()
        for t in times:
            if not 0 < t < grid[-1]:
                raise ValueError(f"{where}: times: {t} s is outside (0, {grid[-1]:g}) s, the base run's duration "
                                 "(the end is always reported)")
            if _grid_index(grid, t) is None:
                raise ValueError(f"{where}: times: {t} s is not on the output grid (run.output_dt = {base.run.output_dt} s)")
        if len(set(times)) != len(times):
            raise ValueError(f"{where}: times {list(times)} repeat a value")
        chunk_size = data.get("chunk_size", min(MAX_CHUNK_POINTS, max(1, math.ceil(n / 64))))
        chunk_size = coerce(chunk_size, int, f"{where}: chunk_size")
        max_points = coerce(data.get("max_points", 10_000), int, f"{where}: max_points")
        for key, v in (("chunk_size", chunk_size), ("max_points", max_points)):
            if v < 1:
                raise ValueError(f"{where}: {key} = {v} must be >= 1")
        return cls(name=name, base=base, fields=fields, axes=axes, explicit=explicit, times=tuple(sorted(times)),
                   chunk_size=chunk_size, max_points=max_points)

    # --- the points -----------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return math.prod(len(a.values) for a in self.axes) if self.axes is not None else len(self.explicit)

    @property
    def n_chunks(self) -> int:
        return -(-self.n_points // self.chunk_size)

    def chunk_points(self, k: int) -> list[tuple]:
        """The points (tuples of values in ``fields`` order) of chunk ``k``."""
        lo, hi = k * self.chunk_size, min(self.n_points, (k + 1) * self.chunk_size)
        if self.axes is None:
            return list(self.explicit[lo:hi])
        shape = [len(a.values) for a in self.axes]
        return [tuple(a.values[j] for a, j in zip(self.axes, np.unravel_index(i, shape))) for i in range(lo, hi)]

    def spec(self) -> dict:
        """Everything that decides the results (names aside), as JSON-ready data."""
        base = self.base.to_dict()
        base.pop("name")
        spec = {"base": base, "fields": list(self.fields),
                "axes": None if self.axes is None else [dataclasses.asdict(a) for a in self.axes],
                "points": [list(p) for p in self.explicit], "times": list(self.times), "chunk_size": self.chunk_size}
        return json.loads(json.dumps(spec, default=list))

    def fingerprint(self) -> str:
        """Hash of spec() and of the generated model's C source: what --resume must match."""
        from .model import load_model

        spec = {**self.spec(), "model": load_model().manifest.get("c_sha256")}
        return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()


def load_sweep(path) -> Sweep:
    """Read and check a sweep TOML file (a relative ``base`` path is relative to the file)."""
    path = Path(path)
    data = read_toml(path, "sweep")
    return Sweep.from_dict(data, where=str(path), root=path.resolve().parent)


# --- one point ----------------------------------------------------------------------------------
def _grid_index(grid: np.ndarray, t: float):
    k = int(np.searchsorted(grid, t - 1e-9 * max(1.0, abs(t))))
    return k if k < len(grid) and abs(grid[k] - t) <= 1e-9 * max(1.0, abs(t)) else None


def _finite(v):
    return float(v) if v is not None and math.isfinite(v) else None


def _metrics(t, heading, tilt, normal, friction, contact_loss, steps, rhs, want) -> dict:
    """The numbers a run contributes: heading/tilt at the times ``want`` (None where the run did
    not reach them), minimum normal force, contact loss, maximum friction ratio, solver counts."""
    out = {"heading": [], "tilt": []}
    for tw in want:
        k = _grid_index(t, tw)
        out["heading"].append(None if k is None else _finite(heading[k]))
        out["tilt"].append(None if k is None else _finite(tilt[k]))
    k_min = int(np.argmin(normal))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN friction ratio
        fmax = float(np.nanmax(friction))
    out.update(min_normal=_finite(normal[k_min]), min_normal_time=float(t[k_min]), contact_loss=contact_loss,
               max_friction=_finite(fmax), steps=steps, rhs=rhs)
    return out


def point_metrics(scenario: Scenario, times) -> dict:
    """Run ``scenario`` and return its metrics at the output-grid times ``times`` (s).

    Equal, to the last bit, to the same numbers taken from ``simulate(scenario)``: the run is
    the same CVODES integration on the same output grid; only the four output columns needed
    are kept.  Runs whose normal force reaches zero or whose integration fails go through
    ``simulate()`` itself (contact-loss bisection, failure report).  Raises SimulationError.
    """
    from .model import load_model
    from .simulate import integrate_grid, output_matrix, simulate

    grid = scenario.output_times()
    try:
        x, stats = integrate_grid(scenario, grid)
    except RuntimeError:
        x = None
    if x is not None:
        out = output_matrix(x, grid, scenario)
        col = load_model().output_columns.index
        normal = out[col("normal_force")]
        if not np.any(normal <= 0):
            return _metrics(grid, np.degrees(out[col("heading")]), np.degrees(out[col("tilt")]), normal,
                            out[col("friction_ratio")], None, int(stats.get("nsteps", 0)),
                            int(stats.get("nfevals", 0)), times)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # on_contact_loss = "warn"
        tr = simulate(scenario)
    c = tr.columns
    return _metrics(c["t"], c["heading_deg"], c["tilt_deg"], c["normal_force"], c["friction_ratio"],
                    tr.contact_loss_time, tr.stats["steps"], tr.stats["rhs_evaluations"], times)


_BASES: dict = {}
_BASELINES: OrderedDict = OrderedDict()
_BASELINE_CACHE_SIZE = 4096
_RUN_LOCK = threading.Lock()  # one CasADi run at a time per process (Dask workers may have threads)


def _baseline_metrics(sc: Scenario, base: Scenario, times):
    """(metrics or SimulationError, ran) of the no-input baseline of ``sc``, cached per process.

    The baseline is ``sc`` with input.kind = "constant" and the input's amplitude, t0 and
    sharpness (which a constant b ignores) set to the base's, so points differing only in
    them share it; the Scenario is built only when the cache misses."""
    from .simulate import SimulationError

    d = sc.to_dict()
    u = base.input
    d["input"].update(kind="constant", amplitude=u.amplitude, t0=u.t0, sharpness=u.sharpness)
    key = (json.dumps({k: d[k] for k in SWEEPABLE_TABLES}, sort_keys=True), times)
    if key in _BASELINES:
        _BASELINES.move_to_end(key)
        return _BASELINES[key], False
    try:
        value = point_metrics(Scenario.from_dict(d), times)
    except SimulationError as exc:
        value = exc
    _BASELINES[key] = value
    if len(_BASELINES) > _BASELINE_CACHE_SIZE:
        _BASELINES.popitem(last=False)
    return value, True


def run_chunk(task: dict) -> dict:
    """Run one chunk (a plain dict, see ``_task``) in this process; returns its rows as columns
    plus ``_runs`` (CVODES runs done), ``_wall`` and ``_cpu`` (s).  Used by every executor."""
    from .simulate import SimulationError

    from .model import load_model

    mine = load_model().manifest.get("c_sha256")
    if mine != task["model"]:
        raise RuntimeError(f"this worker's generated model ({str(mine)[:12]}) is not the sweep's ({task['model'][:12]}): "
                           "install the same cobra-casadi and run `make derive` on every Dask worker")
    with _RUN_LOCK:
        t_chunk, cpu_chunk = time.perf_counter(), time.process_time()
        base = _BASES.get(task["fingerprint"])
        if base is None:
            base = _BASES[task["fingerprint"]] = Scenario.from_dict(task["base"])
        times = tuple(task["times"])
        rows, runs = [], 0
        for i, values in enumerate(task["points"]):
            t0 = time.perf_counter()
            row = {"point": task["first"] + i, **dict(zip(task["fields"], values))}
            try:
                sc = base.with_updates(dict(zip(task["fields"], values)))
            except ValueError as exc:
                rows.append({**row, "status": "infeasible", "reason": str(exc), "wall_time_s": time.perf_counter() - t0})
                continue
            want = (*times, float(sc.output_times()[-1]))
            try:
                m = point_metrics(sc, want)
                runs += 1
            except SimulationError as exc:
                runs += 1
                rows.append({**row, "status": "solver_failed", "reason": f"input run: {exc}",
                             "wall_time_s": time.perf_counter() - t0})
                continue
            bm, ran = _baseline_metrics(sc, base, want)
            runs += ran
            row.update(_row(m, bm, times))
            row["wall_time_s"] = time.perf_counter() - t0
            rows.append(row)
        cols = {name: [r.get(name) for r in rows] for name in _columns(task["fields"], times)}
        cols["_runs"], cols["_wall"] = runs, time.perf_counter() - t_chunk
        cols["_cpu"] = time.process_time() - cpu_chunk
        return cols


def _diff(a, b):
    return None if a is None or b is None else a - b


def _row(m: dict, bm, times) -> dict:
    from .simulate import SimulationError

    row = {"status": "ok", "reason": ""}
    reasons = []
    if m["contact_loss"] is not None:
        reasons.append(f"input run: normal force <= 0 at t = {m['contact_loss']:.6g} s")
    row.update(heading_deg=m["heading"][-1], min_normal_force_N=m["min_normal"],
               min_normal_force_time_s=m["min_normal_time"], contact_loss_time_s=m["contact_loss"],
               max_friction_ratio=m["max_friction"], steps=m["steps"], rhs_evaluations=m["rhs"])
    if isinstance(bm, SimulationError):
        row.update(status="solver_failed", reason=f"baseline: {bm}")
        return row
    if bm["contact_loss"] is not None:
        reasons.append(f"baseline: normal force <= 0 at t = {bm['contact_loss']:.6g} s")
    if reasons:
        row.update(status="contact_loss", reason="; ".join(reasons))
    suffixes = [_suffix(t) for t in times] + [""]
    for s, h, hb, tl, tlb in zip(suffixes, m["heading"], bm["heading"], m["tilt"], bm["tilt"]):
        row[f"heading_effect_deg{s}"] = _diff(h, hb)
        row[f"tilt_effect_deg{s}"] = _diff(tl, tlb)
    row.update(baseline_heading_deg=bm["heading"][-1], baseline_min_normal_force_N=bm["min_normal"],
               baseline_contact_loss_time_s=bm["contact_loss"], baseline_max_friction_ratio=bm["max_friction"])
    return row


def _suffix(t: float) -> str:
    return f"_t{t:g}"


def _columns(fields, times) -> list[str]:
    """The results table's columns, in order."""
    eff = [f"heading_effect_deg{s}" for s in ["", *map(_suffix, times)]]
    eff += [f"tilt_effect_deg{s}" for s in ["", *map(_suffix, times)]]
    return ["point", *fields, "status", "reason", *eff, "heading_deg", "baseline_heading_deg",
            "min_normal_force_N", "min_normal_force_time_s", "contact_loss_time_s",
            "baseline_min_normal_force_N", "baseline_contact_loss_time_s",
            "max_friction_ratio", "baseline_max_friction_ratio", "steps", "rhs_evaluations", "wall_time_s"]


def _schema(sweep: Sweep):
    import pyarrow as pa

    types = {"point": pa.int64(), "status": pa.string(), "reason": pa.string(), "steps": pa.int64(),
             "rhs_evaluations": pa.int64()}
    pytype = {float: pa.float64(), int: pa.int64(), str: pa.string(), bool: pa.bool_()}
    for f in sweep.fields:
        types[f] = pytype[_field_type(sweep.base, f)]
    return pa.schema([(c, types.get(c, pa.float64())) for c in _columns(sweep.fields, sweep.times)])


def _task(sweep: Sweep, k: int, fingerprint: str) -> dict:
    from .model import load_model

    return {"fingerprint": fingerprint, "model": load_model().manifest.get("c_sha256"),
            "base": sweep.base.to_dict(), "fields": list(sweep.fields),
            "times": list(sweep.times), "first": k * sweep.chunk_size, "points": sweep.chunk_points(k)}


# --- executors ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Execution:
    """How to run a sweep.

    workers: local processes, or LocalCluster workers for dask = "local" (None: every core).
    dask: None (local processes), "local" (start a dask.distributed LocalCluster) or the
      address of a running scheduler, e.g. "tcp://10.0.0.5:8786".
    resume: skip the chunks DIR already holds (DIR must hold the same sweep).
    yes: allow more points than the sweep's max_points.
    progress: show a tqdm bar (points, rate).
    figures: write the PNG figures after the table.
    """

    workers: int | None = None
    dask: str | None = None
    resume: bool = False
    yes: bool = False
    progress: bool = True
    figures: bool = True

    def __post_init__(self):
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(self.workers, int)
                                         or self.workers < 1):
            raise ValueError(f"--workers = {self.workers!r} must be an integer >= 1")
        if self.dask is not None and self.dask != "local" and "://" not in self.dask:
            raise ValueError(f"--dask = {self.dask!r}: give 'local' or a scheduler address such as tcp://host:8786")

    @property
    def n_workers(self) -> int:
        return self.workers or len(os.sched_getaffinity(0))


def _worker_init(parent: int) -> None:
    """Local workers die with their parent (Linux), even if the sweep is killed with SIGKILL:
    the sweep process (fork) or the fork server, which exits with the sweep process."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl
        os._exit(1)


def _forkserver_init() -> None:
    _worker_init(os.getppid())


@contextlib.contextmanager
def _local_executor(tasks, n_workers):
    """A process pool running ``tasks``; yields an iterator of chunk results as they finish.

    fork when this process has a single thread (the CLI: the pool starts before the progress
    bar's thread), else forkserver; measured in docs/sweep.md (forkserver: +0.5 s start-up)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from .model import load_model

    load_model()  # forked workers inherit the loaded model
    if threading.active_count() == 1:
        ctx, init = mp.get_context("fork"), dict(initializer=_worker_init, initargs=(os.getpid(),))
    else:
        ctx, init = mp.get_context("forkserver"), dict(initializer=_forkserver_init)
        ctx.set_forkserver_preload([__name__])
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx, **init)
    futures = []
    try:
        futures = [pool.submit(run_chunk, t) for t in tasks]
        yield (fut.result() for fut in as_completed(futures))
    finally:
        for fut in futures:
            fut.cancel()
        pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def _dask_executor(tasks, address, n_workers):
    """The same on a Dask cluster: an existing scheduler, or a LocalCluster for "local"."""
    from distributed import Client, LocalCluster, as_completed

    cluster = client = None
    try:
        if address == "local":
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            try:
                client = Client(address, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        futures = [client.submit(run_chunk, t, pure=False) for t in tasks]

        def results():
            for fut in as_completed(futures):
                yield fut.result()
                fut.release()

        yield results()
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


# --- the output folder --------------------------------------------------------------------------
def _write_atomic(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _chunk_path(out: Path, k: int) -> Path:
    return out / "chunks" / f"chunk-{k:06d}.parquet"


def _done_chunks(out: Path, n_chunks: int) -> set:
    done = set()
    for p in (out / "chunks").glob("chunk-*.parquet"):
        k = int(p.stem.split("-")[1])
        if k < n_chunks:
            done.add(k)
    return done


def _check_out(out: Path, sweep: Sweep, fingerprint: str, resume: bool) -> set | None:
    """Check DIR; return the chunks already done, or None if DIR holds no sweep yet."""
    manifest = out / "sweep.json"
    if manifest.exists():
        old = json.loads(manifest.read_text())
        n_old = len(_done_chunks(out, old.get("chunks", 0)))
        if not resume:
            raise ValueError(f"{out} already holds sweep {old.get('name')!r} ({n_old} of {old.get('chunks')} chunks done); "
                             "pass --resume to continue it, or choose another --out")
        if old.get("fingerprint") != fingerprint:
            why = ("the generated model changed since" if old.get("spec") == sweep.spec()
                   else "the sweep file (base, fields, values, times or chunk_size) differs from")
            raise ValueError(f"cannot --resume into {out}: {why} the run that wrote it; choose another --out")
        for stale in (out / "chunks").glob(".*.tmp-*"):
            stale.unlink()
        return _done_chunks(out, sweep.n_chunks)
    return None


def _create_out(out: Path, sweep: Sweep, fingerprint: str) -> None:
    """DIR/chunks and DIR/sweep.json, which records what is being run (for --resume)."""
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    spec = {"name": sweep.name, "fingerprint": fingerprint, "points": sweep.n_points, "chunks": sweep.n_chunks,
            "chunk_size": sweep.chunk_size, "fields": list(sweep.fields), "spec": sweep.spec()}
    _write_atomic(out / "sweep.json", lambda p: p.write_text(json.dumps(spec, indent=2) + "\n"))


def _chunk_table(res: dict, schema):
    import pyarrow as pa

    return pa.Table.from_pydict({f.name: res[f.name] for f in schema}, schema=schema)


@dataclass
class SweepResult:
    """What run_sweep did.

    table: the results (pyarrow.Table, one row per point, ordered by point).
    out: the output folder.  figures: the PNGs written.
    points_run / runs: points and CVODES runs computed by this call (resumed chunks excluded).
    wall_time_s: wall time (s) from the call to the last chunk written, executor start-up
      included (runs_per_minute uses it); total_time_s adds the table and the figures;
      cpu_time_s: CPU time the workers spent in the chunks (their share of shared cores).
    """

    table: object
    out: Path
    figures: list = field(default_factory=list)
    points_run: int = 0
    runs: int = 0
    wall_time_s: float = 0.0
    total_time_s: float = 0.0
    cpu_time_s: float = 0.0

    @property
    def runs_per_minute(self) -> float:
        return 60 * self.runs / self.wall_time_s if self.wall_time_s > 0 else 0.0


def run_sweep(sweep: Sweep, out, execution: Execution = Execution()) -> SweepResult:
    """Run ``sweep`` into the folder ``out`` and return the assembled results."""
    import pyarrow.parquet as pq
    from tqdm import tqdm

    if sweep.n_points > sweep.max_points and not execution.yes:
        raise ValueError(f"sweep {sweep.name!r} has {sweep.n_points} points, more than max_points = {sweep.max_points}; "
                         "pass --yes to run it anyway (or raise max_points in the sweep file)")
    t_start = time.perf_counter()
    out = Path(out)
    fingerprint = sweep.fingerprint()
    done = _check_out(out, sweep, fingerprint, execution.resume)
    fresh, done = done is None, done or set()
    todo = [k for k in range(sweep.n_chunks) if k not in done]
    schema = _schema(sweep)
    tasks = (_task(sweep, k, fingerprint) for k in todo)
    points_done = sum(min(sweep.chunk_size, sweep.n_points - k * sweep.chunk_size) for k in done)
    runs = points_run = 0
    cpu = 0.0
    if todo:
        executor = (_dask_executor(tasks, execution.dask, execution.n_workers) if execution.dask
                    else _local_executor(tasks, min(execution.n_workers, len(todo))))
        with executor as results:  # workers start (or the scheduler answers) before DIR and the bar's thread
            if fresh:
                _create_out(out, sweep, fingerprint)
            # (no tqdm object at all without a bar: a disabled one leaves its monitor thread running)
            bar = tqdm(total=sweep.n_points, initial=points_done, unit="pt", desc=sweep.name,
                       dynamic_ncols=True) if execution.progress else None
            try:
                for res in results:
                    k = res["point"][0] // sweep.chunk_size
                    table = _chunk_table(res, schema)
                    _write_atomic(_chunk_path(out, k), lambda p: pq.write_table(table, p))
                    runs += res["_runs"]
                    cpu += res["_cpu"]
                    points_run += table.num_rows
                    if bar is not None:
                        bar.update(table.num_rows)
                        bar.set_postfix_str(f"{60 * runs / (time.perf_counter() - t_start):.0f} runs/min",
                                            refresh=False)
            finally:
                if bar is not None:
                    bar.close()
    wall = time.perf_counter() - t_start
    table = _assemble(out, sweep, schema)
    figures = plot_sweep(sweep, table, out) if execution.figures else []
    return SweepResult(table=table, out=out, figures=figures, points_run=points_run, runs=runs,
                       wall_time_s=wall, total_time_s=time.perf_counter() - t_start, cpu_time_s=cpu)


def _assemble(out: Path, sweep: Sweep, schema):
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    parts = [pq.read_table(_chunk_path(out, k), schema=schema) for k in range(sweep.n_chunks)]
    table = pa.concat_tables(parts)
    if table.num_rows != sweep.n_points or table.column("point").to_pylist() != list(range(sweep.n_points)):
        raise RuntimeError(f"{out}/chunks holds {table.num_rows} rows for {sweep.n_points} points")
    _write_atomic(out / "results.parquet", lambda p: pq.write_table(table, p))
    _write_atomic(out / "results.csv", lambda p: pacsv.write_csv(table, p))
    return table


# --- figures ------------------------------------------------------------------------------------
LABELS = {
    "ring.perimeter": "perimeter P0 (m)", "ring.mass": "mass m (kg)", "ring.mass_model": "mass model",
    "slope.angle_deg": "slope angle (deg)", "initial.heading_deg": "initial heading (deg)",
    "initial.tilt_deg": "initial tilt (deg)", "initial.spin_rate": "spin rate (rad/s)",
    "initial.heading_rate": "initial heading rate (rad/s)", "initial.tilt_rate": "initial tilt rate (rad/s)",
    "input.kind": "input kind", "input.b0": "b0 (m)", "input.amplitude": "input amplitude b' (m)",
    "input.t0": "input time t0 (s)", "input.sharpness": "input sharpness (1/s)", "run.duration": "duration (s)",
    "run.output_dt": "output step (s)", "run.rtol": "rtol", "run.atol": "atol",
    "run.on_contact_loss": "on contact loss",
}


def _coords(values, log: bool):
    """Sorted unique values -> (positions, cell edges, tick labels or None)."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        pos = np.array(sorted(values), dtype=float)
        if pos.size == 1:
            w = abs(pos[0]) * 0.1 or 0.5
            return pos, (np.array([pos[0] / 1.5, pos[0] * 1.5]) if log else np.array([pos[0] - w, pos[0] + w])), None
        if log:
            mid = np.sqrt(pos[1:] * pos[:-1])
            edges = np.concatenate([[pos[0] ** 2 / mid[0]], mid, [pos[-1] ** 2 / mid[-1]]])
        else:
            mid = 0.5 * (pos[1:] + pos[:-1])
            edges = np.concatenate([[2 * pos[0] - mid[0]], mid, [2 * pos[-1] - mid[-1]]])
        return pos, edges, None
    labels = sorted(values, key=str)
    return np.arange(len(labels), dtype=float), np.arange(len(labels) + 1) - 0.5, labels


def _plain_log_ticks(axis) -> None:
    """Log axis ticks at 1, 2, 5 x 10^k, labelled as plain numbers."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _legend_handles():
    from matplotlib.patches import Patch

    return [Patch(facecolor="none", edgecolor="k", hatch="///", label="contact lost (N <= 0)"),
            Patch(facecolor="0.8", edgecolor="0.4", hatch="xx", label="infeasible shape"),
            Patch(facecolor="0.5", edgecolor="k", label="solver failed / no value")]


def _heatmap(sweep: Sweep, rows: dict, ax_x: Axis, ax_y: Axis, fixed: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.patches import Rectangle

    xs, xe, xl = _coords(ax_x.values, ax_x.log)
    ys, ye, yl = _coords(ax_y.values, ax_y.log)
    xkey = sorted(ax_x.values, key=(str if xl else float))
    ykey = sorted(ax_y.values, key=(str if yl else float))
    Z = np.full((len(ys), len(xs)), np.nan)
    status = np.full((len(ys), len(xs)), "", dtype=object)
    sel = [i for i in range(len(rows["point"])) if all(rows[f][i] == v for f, v in fixed.items())]
    for i in sel:
        c, r = xkey.index(rows[ax_x.field][i]), ykey.index(rows[ax_y.field][i])
        v = rows["heading_effect_deg"][i]
        Z[r, c] = np.nan if v is None else v
        status[r, c] = rows["status"][i]
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    ax.set_facecolor("0.5")
    vmax = np.nanmax(np.abs(Z)) if np.isfinite(Z).any() else 1.0
    vmax = vmax or 1.0
    mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(Z), cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -vmax, vmax))
    fig.colorbar(mesh, ax=ax, label="heading effect at the end (deg): with input - without")
    for r in range(len(ys)):
        for c in range(len(xs)):
            kw = None
            if status[r, c] == "contact_loss":
                kw = dict(fill=False, hatch="///", edgecolor="k", lw=0)
            elif status[r, c] == "infeasible":
                kw = dict(facecolor="0.8", hatch="xx", edgecolor="0.4", lw=0)
            if kw:
                ax.add_patch(Rectangle((xe[c], ye[r]), xe[c + 1] - xe[c], ye[r + 1] - ye[r], **kw))
    for axis, a, labels, setter in ((ax.xaxis, ax_x, xl, ax.set_xscale), (ax.yaxis, ax_y, yl, ax.set_yscale)):
        if a.log:
            setter("log")
            _plain_log_ticks(axis)
        if labels:
            axis.set_ticks(np.arange(len(labels)), labels)
    ax.set(xlabel=LABELS.get(ax_x.field, ax_x.field), ylabel=LABELS.get(ax_y.field, ax_y.field),
           xlim=(xe[0], xe[-1]), ylim=(ye[0], ye[-1]))
    title = f"{sweep.name}: heading effect of the input"
    if fixed:
        title += "\n" + ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in fixed.items())
    ax.set_title(title, fontsize=10)
    ax.legend(handles=_legend_handles(), fontsize=7, loc="upper left", bbox_to_anchor=(0, -0.12), ncol=3, frameon=False)
    fig.tight_layout()
    _write_atomic(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def _lineplot(sweep: Sweep, rows: dict, axis: Axis, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, edges, labels = _coords(axis.values, axis.log)
    key = sorted(axis.values, key=(str if labels else float))
    order = sorted(range(len(rows["point"])), key=lambda i: key.index(rows[axis.field][i]))
    x = xs[[key.index(rows[axis.field][i]) for i in order]]

    def col(name):
        return np.array([np.nan if rows[name][i] is None else rows[name][i] for i in order], dtype=float)

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    a1.plot(x, col("heading_effect_deg"), "o-", label=f"at the end (t = {sweep.base.run.duration:g} s)")
    for t in sweep.times:
        a1.plot(x, col(f"heading_effect_deg{_suffix(t)}"), ".--", lw=1, label=f"at t = {t:g} s")
    a1.axhline(0, color="k", lw=0.8)
    a1.set(ylabel="heading effect (deg)\nwith input - without", title=f"{sweep.name}: heading effect of the input")
    a2.plot(x, col("min_normal_force_N"), "o-", label="with input")
    a2.plot(x, col("baseline_min_normal_force_N"), ".--", lw=1, label="without input")
    a2.axhline(0, color="k", lw=0.8)
    a2.set(ylabel="minimum normal force (N)", xlabel=LABELS.get(axis.field, axis.field))
    hatched = {"contact_loss": dict(facecolor="none", hatch="///", edgecolor="k", lw=0),
               "infeasible": dict(facecolor="0.85", hatch="xx", edgecolor="0.4", lw=0)}
    for j, i in enumerate(order):
        kw = hatched.get(rows["status"][i])
        if kw:
            c = key.index(rows[axis.field][i])
            for a in (a1, a2):
                a.axvspan(edges[c], edges[c + 1], **kw)
    for a in (a1, a2):
        a.grid(alpha=0.3)
        if axis.log:
            a.set_xscale("log")
            _plain_log_ticks(a.xaxis)
    if labels:
        a2.set_xticks(np.arange(len(labels)), labels)
    a1.legend(fontsize=8)
    a2.legend(handles=a2.get_legend_handles_labels()[0] + _legend_handles()[:2], fontsize=7)
    fig.tight_layout()
    _write_atomic(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def _varying_axes(sweep: Sweep) -> list[Axis]:
    if sweep.axes is not None:
        return [a for a in sweep.axes if len(a.values) > 1]
    out = []
    for j, f in enumerate(sweep.fields):
        vals = tuple(dict.fromkeys(p[j] for p in sweep.explicit))
        if len(vals) > 1:
            out.append(Axis(f, vals))
    return out


def plot_sweep(sweep: Sweep, table, out) -> list[Path]:
    """PNG figures in ``out``: for a grid, a heat map of the heading effect for every pair of
    axes (the other axes at their middle value), hatched where contact was lost, or line plots
    when one axis varies; for explicit points, the line plot of a single varying field."""
    out = Path(out)
    rows = table.to_pydict()
    axes = _varying_axes(sweep)
    paths = []
    if len(axes) == 1:
        p = out / f"heading_effect_vs_{axes[0].field}.png"
        _lineplot(sweep, rows, axes[0], p)
        paths.append(p)
    elif sweep.axes is not None:
        for ax_x, ax_y in itertools.combinations(axes, 2):
            fixed = {a.field: a.values[(len(a.values) - 1) // 2] for a in axes if a not in (ax_x, ax_y)}
            p = out / f"heading_effect_{ax_y.field}_vs_{ax_x.field}.png"
            _heatmap(sweep, rows, ax_x, ax_y, fixed, p)
            paths.append(p)
    return paths


# --- the command --------------------------------------------------------------------------------
def main_sweep(args) -> int:
    """``cobra sweep SWEEP.toml --out DIR [--dask ADDR|local] [--workers N] [--resume] [--yes] [--quiet]``."""
    sweep = load_sweep(args.sweep)
    execution = Execution(workers=args.workers, dask=args.dask, resume=args.resume, yes=args.yes,
                          progress=not args.quiet)
    try:
        res = run_sweep(sweep, args.out, execution)
    except KeyboardInterrupt:
        done = len(_done_chunks(Path(args.out), sweep.n_chunks))
        print(f"\ninterrupted: {done} of {sweep.n_chunks} chunks are in {args.out}/chunks; "
              "run again with --resume to finish", flush=True)
        return 130
    status = res.table.column("status").to_pylist()
    counts = ", ".join(f"{status.count(s)} {s}" for s in STATUSES if status.count(s))
    print(f"{sweep.name}: {sweep.n_points} points ({counts}); this run: {res.points_run} points, {res.runs} CVODES runs "
          f"in {res.wall_time_s:.1f} s ({res.runs_per_minute:.0f} runs/min); table and figures {res.total_time_s - res.wall_time_s:.1f} s")
    print(f"wrote {Path(args.out) / 'results.parquet'}, results.csv and {len(res.figures)} figure(s)")
    return 0
