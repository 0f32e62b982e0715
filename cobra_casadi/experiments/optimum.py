"""The whole-run optimum on the twin itself: the best heading the converged ring allows.

The cascade plant's whole-run optimum (benchmarks.bench_mpc.whole_run_optimum) is IPOPT over the 6
s on the controller's own model. On the ring the model is not the plant, and the ring model's own
optimum says what that model allows, not what the ring does (its plan for the 10° ring's step:−10
predicts 0.29° for itself and gets 3.60° on the twin; docs/results/mpc-study.md). This optimises
the b̈ of every control interval through the twin itself: single shooting over the twin's CVODES
(``TwinRing.shooting``; gradients by CVODES's adjoint sensitivities), IPOPT with a limited-memory
Hessian, the cost the goals' metric: the mean square heading error (deg²) at the interval ends from
GOAL_RMS_FROM_S on.

Constraints: the controller's shape envelope, b in its band, |ḃ| ≤ db_max (linear in b̈: b and ḃ
integrate it) and |b̈| ≤ ddb_max.  Not the normal-force, friction and tilt bounds: each needs the
twin's sensitivities at every interval, and leaving them out can only lower the optimum, so an
optimum above a goal still shows the goal out of reach under the envelope.  The replay reports
them (min N, max |tilt|, lift-off).  Up to local optima: warm-started from a closed loop's b̈ the
optimum is no worse than that loop on the cost.

Public entry points
-------------------
RingOptimum                       the optimised b̈, its replay on the twin, IPOPT's record.
heading_problem(scenario, reference, settings, duration, track_from_s)
                                  the NLP: (U, cost, g, lbg, ubg), CasADi MX.
ring_optimum(scenario, reference, settings, duration, warm_u, max_iter, progress,
             track_from_s)        IPOPT on it -> RingOptimum.
replay(scenario, ddb, settings, reference)  b̈ applied open loop to the twin: (summary, columns).
intervals(duration, control_dt, what)
                                  a run's control intervals (ValueError unless a multiple).
main_optimum(args)                ``cobra optimum`` (its arguments in cobra_casadi.cli): a
                                  closed loop on the twin, the optimum warm-started from it,
                                  JSON and figures.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ..control.reference import Reference, parse_reference
from ..control.settings import GOAL_RMS_FROM_S, MPCSettings

#: IPOPT's options for the optimum: a limited-memory Hessian (an exact one would need the
#: twin's second-order sensitivities), a first step no longer than the gradient / 20 and a
#: small, monotone barrier parameter.  From a closed loop's b̈ on the 15° ring's step:−10 at half
#: the heading rate, IPOPT's defaults jumped from 3.7° to 9.0° on the first step, and the
#: adaptive barrier raised μ to 0.5 and pushed the iterates from 2.8° back to 4.1°
IPOPT_OPTIONS = {
    "hessian_approximation": "limited-memory",
    "limited_memory_max_history": 20,
    "limited_memory_initialization": "constant",
    "limited_memory_init_val": 20.0,
    "mu_strategy": "monotone",
    "mu_init": 1e-4,
    "bound_push": 1e-6,
    "bound_frac": 1e-6,
    "tol": 1e-6,
    "acceptable_tol": 1e-4,
    "print_level": 0,
    "sb": "yes",
}


@dataclass
class RingOptimum:
    """The whole-run optimum on the twin.

    ddb: the optimised b̈ of every control interval (m/s²).
    rms_heading_error_deg: the replay's RMS heading error from track_from_s on (deg; output_dt
      samples): at the default track_from_s the goals' metric, RMS after 2 s.
    rms_at_interval_ends_deg: the optimiser's own cost, √(mean square error) at the interval
      ends from track_from_s on (deg).
    warm_rms_at_interval_ends_deg: the same of the warm start.
    status, iterations, wall_s: IPOPT's return status, iteration count and wall time (s).
    history: the cost's RMS (deg) at every IPOPT iteration.
    summary: the replay's figures (``replay``); columns: its sampled time series.
    """

    ddb: np.ndarray
    rms_heading_error_deg: float
    rms_at_interval_ends_deg: float
    warm_rms_at_interval_ends_deg: float
    status: str
    iterations: int
    wall_s: float
    history: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    columns: dict = field(default_factory=dict)


def intervals(duration: float, control_dt: float, what: str = "duration") -> int:
    """The control intervals in ``duration`` s; ValueError naming ``what`` unless it is a
    positive multiple of ``control_dt``."""
    n = int(round(duration / control_dt)) if math.isfinite(duration) else 0
    if n < 1 or abs(n * control_dt - duration) > 1e-9:
        raise ValueError(
            f"{what} = {duration} s must be a positive multiple of control_dt = {control_dt} s"
        )
    return n


def replay(
    scenario, ddb, settings: MPCSettings, reference, track_from_s: float = GOAL_RMS_FROM_S
) -> tuple[dict, dict]:
    """``ddb`` (b̈ per control interval, m/s²) applied open loop to the scenario's twin:
    (summary, columns); summary has the RMS heading error from ``track_from_s`` on (deg; the
    goals' metric at the default), min normal force (N, its 10 ms mean) against N_min, max
    |tilt| (deg), the band b kept (m) and the first sustained lift-off (s or None)."""
    from .loop import _rms, run_open_loop

    ref = parse_reference(reference)
    sc = scenario.with_engine("twin")
    band = settings.band(sc.ring.perimeter)
    c, lift_off = run_open_loop(sc, "discrete", ddb, settings.control_dt, band)
    t = c["t"]
    err = c["heading_deg"] - ref(t)
    mass, _, gravity, slope = sc.params()
    return {
        "rms_heading_error_deg": _rms(err[t >= track_from_s]),
        "rms_from_s": track_from_s,
        "final_heading_deg": float(c["heading_deg"][-1]),
        "min_normal_force_N": float(np.nanmin(c["normal_force"])),
        "n_min_N": settings.n_min(mass, gravity, slope),
        "max_abs_tilt_deg": float(np.max(np.abs(c["tilt_deg"]))),
        "b_range_m": [float(c["b"].min()), float(c["b"].max())],
        "max_abs_db_m_s": float(np.max(np.abs(c["db"]))),
        "sustained_lift_off_s": lift_off,
    }, c


class _Record(ca.Callback):
    """IPOPT's iteration callback: the cost's RMS at every iteration, shown on a tqdm bar."""

    def __init__(self, n: int, m: int, bar):
        ca.Callback.__init__(self)
        self.n, self.m, self.bar, self.history = n, m, bar, []
        self.construct("ring_optimum_record", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.n)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.m)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        rms = math.sqrt(max(float(arg[1]), 0.0))
        self.history.append(rms)
        self.bar.update(1)
        self.bar.set_postfix_str(f"RMS {rms:.3f} deg", refresh=False)
        return [0]


def heading_problem(scenario, reference, settings: MPCSettings, duration: float, track_from_s):
    """The optimum's NLP on the scenario's twin: (U, cost, g, lbg, ubg) with U the b̈ of every
    control interval (MX), cost the mean square heading error (deg²) at the interval ends from
    ``track_from_s`` on, g = [b, ḃ] at every interval end (linear in U) within lbg, ubg."""
    from cobra_sim.twin import TwinRing

    ref = parse_reference(reference)
    dt = settings.control_dt
    n = intervals(duration, dt)
    if not 0 <= track_from_s < duration:
        raise ValueError(f"track_from_s = {track_from_s} s must be in [0, {duration}) s")
    sc = scenario.with_engine("twin")
    lo, hi = settings.band(sc.ring.perimeter)
    ring = TwinRing(sc, (lo, hi))
    x0 = ring.shooting_start()
    heading0 = ring.measure()["heading_deg"]
    U = ca.MX.sym("ddb", n)
    X = ring.shooting(dt, n)(x0, U)
    t_end = dt * np.arange(1, n + 1)
    tracked = np.flatnonzero(t_end >= track_from_s - 1e-9)
    # the twin's heading output is its ψ from where it started, plus the heading it started at
    heading = heading0 + (X[1, tracked] - x0[1]) * (180.0 / math.pi)
    err = heading.T - ca.DM(ref(t_end[tracked]))
    cost = ca.sumsqr(err) / len(tracked)
    b, db, g = float(x0[12]), float(x0[13]), []
    for k in range(n):  # b and ḃ integrate b̈ exactly: linear constraints, no twin needed
        b, db = b + db * dt + 0.5 * U[k] * dt**2, db + U[k] * dt
        g += [b, db]
    lbg = np.tile([lo, -settings.limits.db_max], n)
    ubg = np.tile([hi, settings.limits.db_max], n)
    return U, cost, ca.vertcat(*g), lbg, ubg


def ring_optimum(
    scenario,
    reference,
    settings: MPCSettings | None = None,
    duration: float = 6.0,
    warm_u=None,
    max_iter: int = 60,
    progress: bool = True,
    track_from_s: float = GOAL_RMS_FROM_S,
) -> RingOptimum:
    """IPOPT over the b̈ of every control interval of ``duration`` s on the scenario's twin
    (module docstring), from ``warm_u`` (b̈ per interval, m/s²; default 0), under the shape
    envelope of ``settings`` (default the scenario's [mpc]), the heading scored from
    ``track_from_s`` (s); the result replayed on the twin."""
    from tqdm import tqdm

    settings = settings if settings is not None else scenario.mpc
    ref = parse_reference(reference)
    U, cost, g, lbg, ubg = heading_problem(scenario, ref, settings, duration, track_from_s)
    n = U.shape[0]
    u0 = np.zeros(n) if warm_u is None else np.asarray(warm_u, dtype=float)[:n]
    if u0.shape != (n,):
        raise ValueError(f"warm_u has {u0.size} values; {n} intervals need {n}")
    rms_of = ca.Function("rms", [U], [ca.sqrt(cost)])
    warm_rms = float(rms_of(u0))
    bar = tqdm(  # IPOPT reports its start as iteration 0
        total=max_iter + 1,
        unit="it",
        desc="ring optimum (IPOPT on the twin)",
        disable=not progress,
    )
    record = _Record(n, 2 * n, bar)
    solver = ca.nlpsol(
        "ring_optimum",
        "ipopt",
        {"x": U, "f": cost, "g": g},
        {"iteration_callback": record, "ipopt": {**IPOPT_OPTIONS, "max_iter": max_iter}},
    )
    wall = time.perf_counter()
    try:
        sol = solver(
            x0=u0, lbx=-settings.limits.ddb_max, ubx=settings.limits.ddb_max, lbg=lbg, ubg=ubg
        )
    finally:
        bar.close()
    wall = time.perf_counter() - wall
    stats = solver.stats()
    ddb = np.array(sol["x"]).ravel()
    summary, columns = replay(scenario, ddb, settings, ref, track_from_s)
    return RingOptimum(
        ddb=ddb,
        rms_heading_error_deg=summary["rms_heading_error_deg"],
        rms_at_interval_ends_deg=float(rms_of(ddb)),
        warm_rms_at_interval_ends_deg=warm_rms,
        status=str(stats["return_status"]),
        iterations=int(stats["iter_count"]),
        wall_s=wall,
        history=record.history,
        summary=summary,
        columns=columns,
    )


def _figures(out: Path, closed_loop, optimum: RingOptimum, reference: Reference) -> None:
    from ..figures import finish_axes, plt, save_figure
    from ..figures.runs import plot_runs

    runs = [("closed loop (ring MPC)", closed_loop.columns), ("twin optimum", optimum.columns)]
    plot_runs(runs, out)
    fig, ax = plt.subplots(figsize=(7, 4))
    t = optimum.columns["t"]
    for label, c in runs:
        ax.plot(c["t"], c["heading_deg"] - reference(c["t"]), label=label)
    ax.axvspan(0, GOAL_RMS_FROM_S, color="0.9", label=f"before {GOAL_RMS_FROM_S:g} s (not scored)")
    ax.set(
        xlabel="time t (s)",
        ylabel="heading error (deg)",
        title=f"Heading error, {reference.text}: the ring controller and the twin's optimum",
        xlim=(0, t[-1]),
    )
    finish_axes(ax)
    save_figure(fig, out / "heading_error.png")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(
        np.arange(1, len(optimum.history) + 1), optimum.history, marker=".", label="IPOPT iterate"
    )
    ax.set(
        xlabel="IPOPT iteration",
        ylabel="RMS heading error at the interval ends (deg)",
        title="The twin optimum's convergence",
    )
    finish_axes(ax)
    save_figure(fig, out / "optimum_history.png")


def _number(text: str, item: str):
    """``--set``'s value: an int where it is one (discrete.elements), else a float."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    raise ValueError(f"--set {item!r}: {text!r} is not a number")


#: ``cobra optimum``'s one-line description
def main_optimum(args) -> int:
    """``cobra optimum``: the ring controller's closed loop on the twin, then the twin's
    whole-run optimum warm-started from it (exit status 2 on bad input)."""

    from ..control.settings import goal_task
    from ..output import atomic_output, write_csv, write_json
    from ..scenario import Scenario
    from .loop import run_closed_loop

    if args.max_iter < 1:
        print(f"error: --max-iter = {args.max_iter} must be >= 1", file=sys.stderr)
        return 2
    try:
        ref = parse_reference(args.reference)
        nominal = goal_task(Scenario.from_toml(args.scenario)).with_engine("twin")
        updates = {}
        for item in args.set:
            key, sep, value = item.partition("=")
            if not sep:
                raise ValueError(f"--set {item!r}: expected FIELD=VALUE")
            updates[key] = _number(value, item)
        plant = nominal.with_updates(updates) if updates else nominal
        settings = nominal.mpc.updated({"model.mass_model": "angle", "prediction": "ring"})
        dt = settings.control_dt
        intervals(args.duration, dt, "--duration")  # before the closed loop, not after it
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    # the controller knows the nominal ring, as in the robustness table; it reads the slope
    from ..control.controller import Controller
    from ..control.ocp import HeadingOCP

    loop = run_closed_loop(
        plant,
        ref,
        "discrete",
        settings=settings,
        duration=args.duration,
        progress=not args.quiet,
        controller=Controller(HeadingOCP(nominal, settings)),
        uncontrolled=False,
    )
    opt = ring_optimum(
        plant,
        ref,
        settings,
        args.duration,
        warm_u=loop.steps["u"],
        max_iter=args.max_iter,
        progress=not args.quiet,
    )
    ring = plant.discrete
    record = {
        "scenario": plant.name,
        "plant_updates": updates,
        "reference": ref.text,
        "duration_s": args.duration,
        "control_dt_s": dt,
        "twin": {"elements": ring.elements, "rtol": ring.rtol, "atol": ring.atol},
        "envelope": {
            "band_m": list(settings.band(plant.ring.perimeter)),
            "db_max_m_s": settings.limits.db_max,
            "ddb_max_m_s2": settings.limits.ddb_max,
            "not_constrained": "normal force, friction, tilt (reported by the replay)",
        },
        "closed_loop": {
            k: loop.summary[k]
            for k in (
                "rms_heading_error_after_2s_deg",
                "min_normal_force_N",
                "n_min_N",
                "max_abs_tilt_deg",
                "sustained_lift_off_s",
            )
        },
        "optimum": {
            "rms_heading_error_after_2s_deg": opt.rms_heading_error_deg,
            "rms_at_interval_ends_deg": opt.rms_at_interval_ends_deg,
            "warm_rms_at_interval_ends_deg": opt.warm_rms_at_interval_ends_deg,
            "ipopt_status": opt.status,
            "iterations": opt.iterations,
            "wall_s": opt.wall_s,
            "history_rms_deg": opt.history,
            "replay": opt.summary,
        },
    }
    with atomic_output(args.out) as tmp:
        write_json(tmp / "optimum.json", record)
        t = dt * np.arange(len(opt.ddb))
        write_csv(
            tmp / "ddb.csv",
            {"t": t, "ddb_optimum": opt.ddb, "ddb_closed_loop": loop.steps["u"][: len(t)]},
            ("t",),
        )
        _figures(tmp, loop, opt, ref)
    print(
        f"{ref.text}: closed loop {loop.summary['rms_heading_error_after_2s_deg']:.3f} deg, "
        f"twin optimum {opt.rms_heading_error_deg:.3f} deg (RMS after "
        f"{GOAL_RMS_FROM_S:g} s; IPOPT {opt.status}, {opt.iterations} iterations)"
    )
    print(f"wrote {args.out}")
    return 0
