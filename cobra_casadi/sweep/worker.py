"""One chunk of a sweep, in whatever process runs it: the points and their no-input baselines.

Public entry points
-------------------
run_chunk(task) -> columns    run one chunk (a plain dict: picklable for processes and Dask).
point_metrics(scenario, times, model)   the numbers one run of a reduced-order model (cascade,
                              patch) contributes (equal to simulate()'s).
ring_point_metrics(scenario, times)   the same numbers from a run of the discrete ring.
trajectory_metrics(t, heading, ...)   those numbers from arrays (the grid run or simulate()).

Each point is the base scenario with the swept fields replaced; it runs twice: as given and as
its no-input baseline (the same scenario with ``input.kind = "constant"``; the baseline's
amplitude, t0 and sharpness, which a constant b ignores, are reset to the base's so that points
differing only in them share one baseline run, cached per process).  A compare sweep runs both
in the sweep's prediction (the cascade or the patch model) and on the ring (four runs, the two
baselines shared) and tabulates the ring minus the prediction (``cobra_casadi.validation.
metrics``' compare and input_effect, the numbers ``cobra validate`` reports for the paper's
pair).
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
from .table import columns, suffix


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


def point_metrics(scenario: Scenario, times, model: str = "cascade") -> dict:
    """Run ``scenario`` in ``model`` ("cascade" or "patch") and return its metrics at the
    output-grid times ``times`` (s).

    Equal, to the last bit, to the same numbers taken from ``simulate(scenario)``: the run is
    the same CVODES integration on the same output grid; only the four output columns needed
    are kept.  Runs whose normal force reaches zero or whose integration fails go through
    ``simulate()`` itself (contact-loss bisection, failure report).  Raises SimulationError.
    """
    from ..model import load_model
    from ..simulate import integrate_grid, output_matrix

    grid = scenario.output_times()
    try:
        x, stats = integrate_grid(scenario, grid, model)
    except RuntimeError:
        x = None
    if x is not None:
        out = output_matrix(x, grid, scenario, model=model)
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
    return _metrics_of(_reduced_run(scenario, model), times)


def ring_point_metrics(scenario: Scenario, times) -> dict:
    """Run ``scenario`` on its discrete ring ([discrete] engine) and return the metrics
    point_metrics returns for the cascade model; the contact loss is the ring's lift-off (no
    element touching for longer than discrete.lift_off_duration), the normal force the mean
    over each output interval.  Raises SimulationError, or WindowTooSmall (cobra_sim.contact)
    when the contact reaches the edge of the ring's contact window."""
    return _metrics_of(_ring_run(scenario), times)


def _ring_run(scenario: Scenario):
    from cobra_sim.run import simulate_discrete

    return simulate_discrete(scenario, progress=False)


def _metrics_of(tr, times) -> dict:
    """trajectory_metrics of a Trajectory (a ring's has no rhs_evaluations on PyBullet)."""
    c = tr.columns
    return trajectory_metrics(
        c["t"],
        c["heading_deg"],
        c["tilt_deg"],
        c["normal_force"],
        c["friction_ratio"],
        tr.contact_loss_time,
        tr.stats.get("steps"),
        tr.stats.get("rhs_evaluations"),
        times,
    )


def _reduced_run(scenario: Scenario, model: str = "cascade"):
    """simulate() of ``scenario`` in the reduced-order ``model`` (cascade or patch)."""
    from ..simulate import simulate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # on_contact_loss = "warn"
        return simulate(scenario, model)


def _pair_run(scenario: Scenario, prediction: str = "cascade"):
    """(prediction's trajectory, ring trajectory) of ``scenario``, for a compare sweep."""
    return _reduced_run(scenario, prediction), _ring_run(scenario)


#: per-process caches: the no-input baselines points share, and the base scenarios of the sweeps
#: this worker has seen (a Dask worker may serve many sweeps), both least-recently-used; a
#: compare baseline holds two trajectories (~0.2 MB), so fewer of them are kept
_BASELINES = _LRU(4096)
_PAIR_BASELINES = _LRU(64)
_BASES = _LRU(16)
_RUN_LOCK = threading.Lock()  # one CasADi run at a time per process (Dask workers may have threads)


def _baseline(sc: Scenario, base: Scenario, run, key, cache):
    """(run(baseline) or the exception it raised, ran) for the no-input baseline of ``sc``,
    cached per process under ``key`` (with the baseline's tables).

    The baseline is ``sc`` with input.kind = "constant" and the input's amplitude, t0 and
    sharpness (which a constant b ignores) set to the base's, so points differing only in
    them share it; the Scenario is built only when the cache misses."""
    from cobra_sim.contact import WindowTooSmall

    d = sc.to_dict()
    u = base.input
    d["input"].update(kind="constant", amplitude=u.amplitude, t0=u.t0, sharpness=u.sharpness)
    tables = (*SWEEPABLE_TABLES, "discrete")
    key = (json.dumps({k: d[k] for k in tables}, sort_keys=True), key)
    value = cache.get(key)
    if value is not None:
        return value, False
    try:
        value = run(Scenario.from_dict(d))
    except (SimulationError, WindowTooSmall) as exc:
        value = exc
    cache.put(key, value)
    return value, True


def _failure(exc, who: str) -> dict:
    """The status and reason of a run that raised ``exc``."""
    from cobra_sim.contact import WindowTooSmall

    status = "window_exceeded" if isinstance(exc, WindowTooSmall) else "solver_failed"
    return {"status": status, "reason": f"{who}: {exc}"}


def run_chunk(task: dict) -> dict:
    """Run one chunk (a plain dict, see ``_task``) in this process; returns its rows as columns
    plus ``_runs`` (runs done, of either model), ``_wall`` and ``_cpu`` (s).  Used by every
    executor."""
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
        point = _compare_point if task["compare"] else _effect_point
        for i, values in enumerate(task["points"]):
            t0 = time.perf_counter()
            row = {"point": task["first"] + i, **dict(zip(task["fields"], values))}
            try:
                sc = base.with_updates(dict(zip(task["fields"], values)))
            except ValueError as exc:
                row.update(status="infeasible", reason=str(exc))
            else:
                want = (*times, float(sc.output_times()[-1]))
                ran = point(row, sc, base, want, times, task)
                runs += ran
            row["wall_time_s"] = time.perf_counter() - t0
            rows.append(row)
        names = columns(task["fields"], times, task["compare"], task.get("prediction", "cascade"))
        cols = {name: [r.get(name) for r in rows] for name in names}
        cols["_runs"], cols["_wall"] = runs, time.perf_counter() - t_chunk
        cols["_cpu"] = time.process_time() - cpu_chunk
        return cols


def _effect_point(row: dict, sc: Scenario, base: Scenario, want, times, task: dict) -> int:
    """Fill ``row`` with the input's effect in the sweep's model at point ``sc``; returns the runs
    done."""
    from cobra_sim.contact import WindowTooSmall

    model = task["sweep_model"]
    reduced = model in ("cascade", "patch")

    def metrics(s, want):
        return point_metrics(s, want, model) if reduced else ring_point_metrics(s, want)

    try:
        m = metrics(sc, want)
    except (SimulationError, WindowTooSmall) as exc:
        row.update(_failure(exc, "input run"))
        return 1
    bm, ran = _baseline(sc, base, lambda s: metrics(s, want), (model, want), _BASELINES)
    row.update(_row(m, bm, times, "normal force <= 0" if reduced else "lift-off"))
    return 1 + ran


def _compare_point(row: dict, sc: Scenario, base: Scenario, want, times, task: dict) -> int:
    """Fill ``row`` with the ring minus the sweep's prediction at point ``sc``; returns the runs
    done (a prediction run and a ring run count one each)."""
    from cobra_sim.contact import WindowTooSmall

    prediction = task.get("prediction", "cascade")
    try:
        cascade = _reduced_run(sc, prediction)
    except SimulationError as exc:
        # the ring decides the class: where it lies down too (the patch model follows it down
        # to where its patch ends), the point is the ring's window_exceeded, not a solver failure
        try:
            _ring_run(sc)
        except WindowTooSmall as ring_exc:
            row.update(_failure(ring_exc, f"input run; the {prediction} model failed too ({exc})"))
        else:
            row.update(_failure(exc, "input run"))
        return 2
    try:
        ring = _ring_run(sc)
    except (SimulationError, WindowTooSmall) as exc:
        row.update(_failure(exc, "input run"))
        return 2
    pair, ran = _baseline(
        sc,
        base,
        lambda s: _pair_run(s, prediction),
        (task["sweep_model"], prediction, "pair"),
        _PAIR_BASELINES,
    )
    row.update(_compare_row(cascade, ring, pair, times, task["tolerance_deg"], prediction))
    return 2 + 2 * ran


def _compare_row(cascade, ring, baseline, times, tolerance, prediction="cascade") -> dict:
    """The compare row of a point; ``cascade`` is the prediction's trajectory (the cascade or the
    patch model), its columns named after ``prediction``."""
    row = _compare_values(cascade, ring, baseline, times, tolerance, prediction)
    if prediction == "cascade":
        return row
    return {k.replace("cascade", prediction, 1): v for k, v in row.items()}


def _compare_values(cascade, ring, baseline, times, tolerance, prediction) -> dict:
    from ..validation.metrics import agreement_time, compare, input_effect

    row = {"status": "ok", "reason": ""}
    d = compare(ring, cascade)
    row.update(
        agreement_time_s=agreement_time(ring, cascade, tolerance),
        compared_until_s=d["compared_until_s"],
        heading_diff_final_deg=d["heading_final_deg"],
        heading_diff_rms_deg=d["heading_rms_deg"],
        heading_diff_max_deg=d["heading_max_deg"],
        tilt_diff_rms_deg=d["tilt_rms_deg"],
        com_deviation_final_rel=d["com_deviation_final_rel"],
        speed_diff_final_rel=d["speed_final_rel"],
        cascade_heading_deg=float(cascade["heading_deg"][-1]),
        ring_heading_deg=float(ring["heading_deg"][-1]),
        cascade_min_normal_force_N=_finite(float(np.min(cascade["normal_force"]))),
        ring_min_normal_force_N=_finite(float(np.nanmin(ring["normal_force"]))),
        cascade_contact_loss_time_s=cascade.contact_loss_time,
        ring_lift_off_time_s=ring.contact_loss_time,
        ring_lift_off_fraction=_finite(float(np.nanmean(ring["lift_off"]))),
        ring_steps=ring.stats.get("steps"),
    )
    for t in times:  # the heading difference at the fixed times (None after a contact loss)
        k = grid_index(cascade.t, t)
        row[f"heading_diff_deg{suffix(t)}"] = (
            None
            if k is None or t > d["compared_until_s"] + 1e-9
            else float(np.interp(t, ring.t, ring["heading_deg"]) - cascade["heading_deg"][k])
        )
    reasons = [
        f"{who}: {what} at t = {tc:.6g} s"
        for who, tr, what in (
            (prediction, cascade, "normal force <= 0"),
            ("ring", ring, "lift-off"),
        )
        if (tc := tr.contact_loss_time) is not None
    ]
    if isinstance(baseline, Exception):
        row.update(_failure(baseline, "baseline"))
        return row
    base_cascade, base_ring = baseline
    reasons += [
        f"baseline {who}: {what} at t = {tc:.6g} s"
        for who, tr, what in (
            (prediction, base_cascade, "normal force <= 0"),
            ("ring", base_ring, "lift-off"),
        )
        if (tc := tr.contact_loss_time) is not None
    ]
    if reasons:
        row.update(status="contact_loss", reason="; ".join(reasons))
    b = compare(base_ring, base_cascade)
    row.update(
        baseline_heading_diff_final_deg=b["heading_final_deg"],
        baseline_heading_diff_rms_deg=b["heading_rms_deg"],
    )
    effects = {
        "cascade": input_effect(cascade, base_cascade),
        "ring": input_effect(ring, base_ring),
    }
    for who, e in effects.items():
        row[f"{who}_heading_effect_deg"] = e["heading_effect_mean_deg"]
        row[f"{who}_lateral_effect_m"] = e["lateral_effect_final_m"]
    for q in ("heading_effect_deg", "lateral_effect_m"):
        row[f"{q.rsplit('_', 1)[0]}_sign_agree"] = bool(
            np.sign(row[f"cascade_{q}"]) == np.sign(row[f"ring_{q}"])
        )
    return row


def _diff(a, b):
    return None if a is None or b is None else a - b


def _row(m: dict, bm, times, loss: str) -> dict:
    """An effect row from the input run's and the baseline's metrics; ``loss``: what a contact
    loss is in this model (the cascade's N <= 0, a ring's lift-off)."""
    row = {"status": "ok", "reason": ""}
    reasons = []
    if m["contact_loss"] is not None:
        reasons.append(f"input run: {loss} at t = {m['contact_loss']:.6g} s")
    row.update(
        heading_deg=m["heading"][-1],
        min_normal_force_N=m["min_normal"],
        min_normal_force_time_s=m["min_normal_time"],
        contact_loss_time_s=m["contact_loss"],
        max_friction_ratio=m["max_friction"],
        steps=m["steps"],
        rhs_evaluations=m["rhs"],
    )
    if isinstance(bm, Exception):
        row.update(_failure(bm, "baseline"))
        return row
    if bm["contact_loss"] is not None:
        reasons.append(f"baseline: {loss} at t = {bm['contact_loss']:.6g} s")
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
