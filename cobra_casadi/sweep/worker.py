"""One chunk of a sweep, in whatever process runs it: the points and their no-input baselines.

Public entry points
-------------------
run_chunk(task) -> columns    run one chunk (a plain dict: picklable for processes and Dask).
point_metrics(scenario, times)   the numbers one run contributes (equal to simulate()'s).
columns(fields, times)        the results table's columns, in order.
trajectory_metrics(t, heading, ...)   those numbers from arrays (the grid run or simulate()).
suffix(t)                     the column-name suffix of output time t (_t2, _t2.5).

Each point is the base scenario with the swept fields replaced; it runs twice: as given and as
its no-input baseline (the same scenario with ``input.kind = "constant"``; the baseline's
amplitude, t0 and sharpness, which a constant b ignores, are reset to the base's so that points
differing only in them share one baseline run, cached per process).
"""

from __future__ import annotations

import json
import math
import threading
import time
import warnings
from collections import OrderedDict

import numpy as np

from ..scenario import Scenario
from ..trajectory import SimulationError
from .spec import SWEEPABLE_TABLES, grid_index


class _LRU:
    """A least-recently-used cache of at most ``size`` entries."""

    def __init__(self, size: int):
        self.size, self.data = size, OrderedDict()

    def get(self, key):
        if key in self.data:
            self.data.move_to_end(key)
            return self.data[key]
        return None

    def put(self, key, value) -> None:
        self.data[key] = value
        if len(self.data) > self.size:
            self.data.popitem(last=False)


def _finite(v):
    return float(v) if v is not None and math.isfinite(v) else None


def trajectory_metrics(t, heading, tilt, normal, friction, contact_loss, steps, rhs, want) -> dict:
    """The numbers a run contributes: heading/tilt at the times ``want`` (None where the run did
    not reach them), minimum normal force, contact loss, maximum friction ratio, solver counts."""
    out = {"heading": [], "tilt": []}
    for tw in want:
        k = grid_index(t, tw)
        out["heading"].append(None if k is None else _finite(heading[k]))
        out["tilt"].append(None if k is None else _finite(tilt[k]))
    k_min = int(np.argmin(normal))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN friction ratio
        fmax = float(np.nanmax(friction))
    out.update(
        min_normal=_finite(normal[k_min]),
        min_normal_time=float(t[k_min]),
        contact_loss=contact_loss,
        max_friction=_finite(fmax),
        steps=steps,
        rhs=rhs,
    )
    return out


def point_metrics(scenario: Scenario, times) -> dict:
    """Run ``scenario`` and return its metrics at the output-grid times ``times`` (s).

    Equal, to the last bit, to the same numbers taken from ``simulate(scenario)``: the run is
    the same CVODES integration on the same output grid; only the four output columns needed
    are kept.  Runs whose normal force reaches zero or whose integration fails go through
    ``simulate()`` itself (contact-loss bisection, failure report).  Raises SimulationError.
    """
    from ..model import load_model
    from ..simulate import integrate_grid, output_matrix, simulate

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
            return trajectory_metrics(
                grid,
                np.degrees(out[col("heading")]),
                np.degrees(out[col("tilt")]),
                normal,
                out[col("friction_ratio")],
                None,
                int(stats.get("nsteps", 0)),
                int(stats.get("nfevals", 0)),
                times,
            )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # on_contact_loss = "warn"
        tr = simulate(scenario)
    c = tr.columns
    return trajectory_metrics(
        c["t"],
        c["heading_deg"],
        c["tilt_deg"],
        c["normal_force"],
        c["friction_ratio"],
        tr.contact_loss_time,
        tr.stats["steps"],
        tr.stats["rhs_evaluations"],
        times,
    )


#: per-process caches: the no-input baselines points share, and the base scenarios of the sweeps
#: this worker has seen (a Dask worker may serve many sweeps), both least-recently-used
_BASELINES = _LRU(4096)
_BASES = _LRU(16)
_RUN_LOCK = threading.Lock()  # one CasADi run at a time per process (Dask workers may have threads)


def _baseline_metrics(sc: Scenario, base: Scenario, times):
    """(metrics or SimulationError, ran) of the no-input baseline of ``sc``, cached per process.

    The baseline is ``sc`` with input.kind = "constant" and the input's amplitude, t0 and
    sharpness (which a constant b ignores) set to the base's, so points differing only in
    them share it; the Scenario is built only when the cache misses."""

    d = sc.to_dict()
    u = base.input
    d["input"].update(kind="constant", amplitude=u.amplitude, t0=u.t0, sharpness=u.sharpness)
    key = (json.dumps({k: d[k] for k in SWEEPABLE_TABLES}, sort_keys=True), times)
    value = _BASELINES.get(key)
    if value is not None:
        return value, False
    try:
        value = point_metrics(Scenario.from_dict(d), times)
    except SimulationError as exc:
        value = exc
    _BASELINES.put(key, value)
    return value, True


def run_chunk(task: dict) -> dict:
    """Run one chunk (a plain dict, see ``_task``) in this process; returns its rows as columns
    plus ``_runs`` (CVODES runs done), ``_wall`` and ``_cpu`` (s).  Used by every executor."""
    from ..model import load_model

    mine = load_model().manifest.get("c_sha256")
    if mine != task["model"]:
        raise RuntimeError(
            f"this worker's generated model ({str(mine)[:12]}) is not the sweep's "
            f"({task['model'][:12]}): "
            "install the same cobra-casadi and run `make derive` on every Dask worker"
        )
    with _RUN_LOCK:
        t_chunk, cpu_chunk = time.perf_counter(), time.process_time()
        base = _BASES.get(task["fingerprint"])
        if base is None:
            base = Scenario.from_dict(task["base"])
            _BASES.put(task["fingerprint"], base)
        times = tuple(task["times"])
        rows, runs = [], 0
        for i, values in enumerate(task["points"]):
            t0 = time.perf_counter()
            row = {"point": task["first"] + i, **dict(zip(task["fields"], values))}
            try:
                sc = base.with_updates(dict(zip(task["fields"], values)))
            except ValueError as exc:
                rows.append(
                    {
                        **row,
                        "status": "infeasible",
                        "reason": str(exc),
                        "wall_time_s": time.perf_counter() - t0,
                    }
                )
                continue
            want = (*times, float(sc.output_times()[-1]))
            try:
                m = point_metrics(sc, want)
                runs += 1
            except SimulationError as exc:
                runs += 1
                rows.append(
                    {
                        **row,
                        "status": "solver_failed",
                        "reason": f"input run: {exc}",
                        "wall_time_s": time.perf_counter() - t0,
                    }
                )
                continue
            bm, ran = _baseline_metrics(sc, base, want)
            runs += ran
            row.update(_row(m, bm, times))
            row["wall_time_s"] = time.perf_counter() - t0
            rows.append(row)
        cols = {name: [r.get(name) for r in rows] for name in columns(task["fields"], times)}
        cols["_runs"], cols["_wall"] = runs, time.perf_counter() - t_chunk
        cols["_cpu"] = time.process_time() - cpu_chunk
        return cols


def _diff(a, b):
    return None if a is None or b is None else a - b


def _row(m: dict, bm, times) -> dict:

    row = {"status": "ok", "reason": ""}
    reasons = []
    if m["contact_loss"] is not None:
        reasons.append(f"input run: normal force <= 0 at t = {m['contact_loss']:.6g} s")
    row.update(
        heading_deg=m["heading"][-1],
        min_normal_force_N=m["min_normal"],
        min_normal_force_time_s=m["min_normal_time"],
        contact_loss_time_s=m["contact_loss"],
        max_friction_ratio=m["max_friction"],
        steps=m["steps"],
        rhs_evaluations=m["rhs"],
    )
    if isinstance(bm, SimulationError):
        row.update(status="solver_failed", reason=f"baseline: {bm}")
        return row
    if bm["contact_loss"] is not None:
        reasons.append(f"baseline: normal force <= 0 at t = {bm['contact_loss']:.6g} s")
    if reasons:
        row.update(status="contact_loss", reason="; ".join(reasons))
    suffixes = [suffix(t) for t in times] + [""]
    for s, h, hb, tl, tlb in zip(suffixes, m["heading"], bm["heading"], m["tilt"], bm["tilt"]):
        row[f"heading_effect_deg{s}"] = _diff(h, hb)
        row[f"tilt_effect_deg{s}"] = _diff(tl, tlb)
    row.update(
        baseline_heading_deg=bm["heading"][-1],
        baseline_min_normal_force_N=bm["min_normal"],
        baseline_contact_loss_time_s=bm["contact_loss"],
        baseline_max_friction_ratio=bm["max_friction"],
    )
    return row


def suffix(t: float) -> str:
    """The column suffix of the fixed time t (s): _t2, _t2.5."""
    return f"_t{t:g}"


def columns(fields, times) -> list[str]:
    """The results table's columns, in order."""
    eff = [f"heading_effect_deg{s}" for s in ["", *map(suffix, times)]]
    eff += [f"tilt_effect_deg{s}" for s in ["", *map(suffix, times)]]
    return [
        "point",
        *fields,
        "status",
        "reason",
        *eff,
        "heading_deg",
        "baseline_heading_deg",
        "min_normal_force_N",
        "min_normal_force_time_s",
        "contact_loss_time_s",
        "baseline_min_normal_force_N",
        "baseline_contact_loss_time_s",
        "max_friction_ratio",
        "baseline_max_friction_ratio",
        "steps",
        "rhs_evaluations",
        "wall_time_s",
    ]
