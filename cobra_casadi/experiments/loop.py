"""The closed loop: a controller against a plant, and the run's summary.

Public entry points
-------------------
run_closed_loop(scenario, reference, plant, settings, duration, ...) -> MPCResult
MPCResult     scenario, reference, plant, settings, columns (plant outputs plus heading_ref_deg,
              u, solve_ms, solver_status, mpc_step), steps (per control step), summary.
summarize(result, ocp, controller)   tracking errors, constraint violations, solve times.
run_uncontrolled(scenario, plant, reference, duration, control_dt)   the plant with b held.
run_open_loop(scenario, plant, ddb, control_dt, b_range)   the plant driven by given b̈.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from ..control.controller import Controller
from ..control.model import ND, z_from_x
from ..control.ocp import HeadingOCP
from ..control.plants import make_plant
from ..control.reference import Reference, parse_reference
from ..control.settings import GOAL_RMS_FROM_S, MPCSettings
from ..geometry import unwrap
from ..scenario import Scenario
from ..settings import to_table


@dataclass
class MPCResult:
    """One closed-loop run: its inputs, the sampled ``columns`` (plant time series), the
    per-step controller record ``steps``, the ``summary`` from :func:`summarize` and the
    ``uncontrolled`` plant's columns (b held at b0; None if not run)."""

    scenario: Scenario
    reference: Reference
    plant: str
    settings: MPCSettings
    columns: dict
    steps: dict
    summary: dict = field(default_factory=dict)
    uncontrolled: dict | None = None
    #: where the loop's slope estimate started ([mpc.estimation] slope_start of the loop's
    #: settings: the loop reads the slope, a passed-in controller's OCP does not)
    slope_start: str = "measured"


def _join(pieces: list[dict]) -> dict:
    """The plant's sampled pieces joined into columns (the keys every piece has)."""
    keys = [k for k in pieces[0] if all(k in p for p in pieces)]
    return {k: np.concatenate([np.asarray(p[k], dtype=float) for p in pieces]) for k in keys}


def run_open_loop(scenario, plant: str, ddb, control_dt: float, b_range=None):
    """The plant driven by ``ddb`` (b̈ per control interval, m/s²), open loop: (columns, the
    first sustained loss of contact in s or None; None on the cascade plant)."""
    sim = make_plant(plant, scenario, control_dt, b_range=b_range)
    try:
        pieces = [sim.step(float(u), (k + 1) * control_dt) for k, u in enumerate(ddb)]
        pieces.append(sim.measure())  # the sample at the end
        lift_off = getattr(sim, "lift_off_time", None)
    finally:
        sim.close()
    return _join(pieces), lift_off


def run_uncontrolled(scenario, plant: str, reference, duration: float, control_dt: float):
    """The plant with b held at b0 (b̈ = 0) for ``duration`` s: (summary, columns); summary has
    the RMS heading error against ``reference`` after 1 s and after 2 s (deg), the final heading
    (deg) and the smallest normal force (N; on the discrete ring its 10 ms mean)."""
    ref = parse_reference(reference)
    n = int(math.ceil(duration / control_dt - 1e-9))
    columns, _ = run_open_loop(scenario, plant, np.zeros(n), control_dt)
    t = columns["t"]
    err = columns["heading_deg"] - ref(t)
    return {
        "rms_heading_error_deg": _rms(err[t >= 1.0]),
        "rms_heading_error_after_2s_deg": _rms(err[t >= GOAL_RMS_FROM_S]),
        "final_heading_deg": float(columns["heading_deg"][-1]),
        "min_normal_force_N": float(np.nanmin(columns["normal_force"])),
    }, columns


def run_closed_loop(
    scenario: Scenario,
    reference,
    plant: str = "cascade",
    settings: MPCSettings | None = None,
    duration: float | None = None,
    progress: bool = True,
    controller: Controller | None = None,
    label: str = "",
    uncontrolled: bool = True,
    on_step=None,
) -> MPCResult:
    """Run the heading controller against ``plant`` ("cascade" or "discrete") for ``duration``
    (default run.duration) seconds from the scenario's initial state and initial shape b0;
    ``uncontrolled``: run the plant with b held beside it (summary["uncontrolled"]).
    ``on_step(k, plant, controller)``: called after control step k's interval, the plant at
    (k + 1) control_dt and the controller holding its shifted plan (control.plancheck)."""
    from tqdm import tqdm

    settings = settings if settings is not None else scenario.mpc
    if plant == "discrete" and not settings.model.mass_model:
        # the discrete ring is built of equal lumps at equal hub angles: the "angle" mass model
        settings = settings.updated({"model.mass_model": "angle"})
    if plant == "discrete" and not settings.prediction:
        # the cascade model predicts the input's effect on the ring with the wrong sign (the
        # contact patch, docs/guide/sweeps.md): steer the ring on the identified patch model
        settings = settings.updated({"prediction": "ring"})
    ref = parse_reference(reference)
    duration = float(scenario.run.duration if duration is None else duration)
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration = {duration} s must be > 0")
    if controller is None:
        ocp = HeadingOCP(scenario, settings)  # checks the settings against the scenario first
        controller = Controller(ocp)
    ocp = controller.ocp
    dt = ocp.dt
    n_steps = int(math.ceil(duration / dt - 1e-9))
    sim = make_plant(plant, scenario, dt, b_range=ocp.band)
    pieces, steps = (
        [],
        {
            k: []
            for k in (
                "t",
                "u",
                "planned_u",
                "solve_ms",
                "prepare_ms",
                "status",
                "fallback",
                "predicted_end_deg",
                "ref_end_deg",
                "governed",
                "disturbance",
            )
        },
    )
    bar = tqdm(
        total=n_steps * dt,
        unit="s",
        disable=not progress,
        leave=False,
        desc=label or f"mpc {ref.text} ({plant}, {settings.solver.name})",
        bar_format="{desc}: {n:.2f}/{total:.2f} s sim |{bar}| {postfix}",
    )
    psi_prev = None
    u = 0.0
    plant_failure = None
    sensor = scenario.sensor
    noise = np.random.default_rng(sensor.noise_seed)
    sigma = np.radians([sensor.noise_pose_deg] * 2)

    def measured():
        # what the controller sees: the hub's pose and rates with the settings' white noise
        x, b, db = sim.estimated_state()
        x = np.array(x, dtype=float)
        if sensor.noise_pose_deg > 0 or sensor.noise_rate > 0:
            x[:2] += sigma * noise.standard_normal(2)
            x[3:6] += sensor.noise_rate * noise.standard_normal(3)
        return x, b, db

    x, b, db = measured()
    slope = None
    # the loop reads the slope (the hub's IMU), not the OCP: its settings' slope_start counts
    if settings.estimation.slope_start == "measured":
        # the hub's IMU reads the gravity vector before the run: the plant's slope, with noise
        # of its own (a generator of its own: the pose and rate noise stay as they were)
        draw = np.random.default_rng([sensor.noise_seed, 1]).standard_normal()
        slope = math.radians(scenario.slope.angle_deg + sensor.noise_slope_deg * draw)
    # one BLAS thread: OpenBLAS's idle worker threads spin against the control loop's own thread
    # on this 2-core machine (step:+10 solve median 5.15-5.35 ms in 2 of 3 runs, 3.73-3.93 ms in
    # 3 of 3 with one thread; none of the loop's linear algebra is large enough to gain from more)
    blas = threadpool_limits(limits=1)
    try:
        controller.reset(z_from_x(x, b, db), 0.0, ref, slope)
        for k in range(n_steps):
            t = k * dt
            x, b, db = measured()
            if psi_prev is not None:  # the heading never wraps for the controller
                x[1] = unwrap(x[1], psi_prev)
            psi_prev = x[1]
            u, info = controller(z_from_x(x, b, db), t, ref)
            try:
                cols = sim.step(u, (k + 1) * dt)
            except RuntimeError as exc:  # the plant itself failed (e.g. CVODES): end the run here
                plant_failure = {"time_s": t, "message": str(exc).strip().splitlines()[-1][:300]}
                break
            n = len(cols["t"])
            cols.update(
                {
                    "heading_ref_deg": ref(cols["t"]),
                    "u": np.full(n, u),
                    "solve_ms": np.full(n, info.solve_ms),
                    "solver_status": np.full(n, 0.0 if not info.fallback else 1.0),
                    "mpc_step": np.full(n, float(k)),
                }
            )
            pieces.append(cols)
            if on_step is not None:
                on_step(k, sim, controller)
            for key, val in (
                ("t", t),
                ("u", u),
                ("planned_u", info.planned_u),
                ("solve_ms", info.solve_ms),
                ("prepare_ms", info.prepare_ms),
                ("status", info.status),
                ("fallback", info.fallback),
                ("predicted_end_deg", info.predicted_end_deg),
                ("ref_end_deg", info.ref_end_deg),
                ("governed", info.governed),
                ("disturbance", info.disturbance),
            ):
                steps[key].append(val)
            bar.update(
                (k + 1) * dt - bar.n
            )  # no float drift past the total (tqdm would warn and clamp)
            bar.set_postfix_str(
                f"solve {info.solve_ms:.1f} ms, failures {controller.failures}", refresh=False
            )
        last = sim.measure() if plant_failure is None else None
        if last is None:
            pieces.append({k: v[:0] for k, v in pieces[-1].items()} if pieces else {})
        else:
            n = len(last["t"])
            last.update(
                {
                    "heading_ref_deg": ref(last["t"]),
                    "u": np.full(n, u),
                    "solve_ms": np.full(n, np.nan),
                    "solver_status": np.full(n, 0.0),
                    "mpc_step": np.full(n, float(n_steps)),
                }
            )
            pieces.append(last)
        lift_off_time = getattr(sim, "lift_off_time", None)
    finally:
        blas.restore_original_limits()
        bar.close()
        sim.close()
    columns = _join(pieces)
    steps = {k: np.array(v) for k, v in steps.items()}
    steps["disturbance"] = steps["disturbance"].reshape(-1, ND)
    result = MPCResult(
        scenario,
        ref,
        plant,
        ocp.settings,
        columns,
        steps,
        slope_start=settings.estimation.slope_start,
    )
    result.summary = summarize(result, ocp, controller)
    result.summary["plant_failure"] = plant_failure
    if plant == "discrete":
        # the ring's first loss of contact lasting [discrete] lift_off_duration (None: none)
        result.summary["sustained_lift_off_s"] = lift_off_time
    if uncontrolled:
        result.summary["uncontrolled"], result.uncontrolled = run_uncontrolled(
            scenario, plant, ref, duration, dt
        )
    return result


def _rms(v):
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else float("nan")


def summarize(result: MPCResult, ocp: HeadingOCP, controller: Controller) -> dict:
    """The closed-loop figures of merit: RMS heading error (deg), settling time (s), solve-time
    percentiles (ms), constraint violations, fallbacks and governor activity."""
    c, s, st = result.columns, ocp.settings, result.steps
    report = result.scenario.report
    t = c["t"]
    err = c["heading_deg"] - c["heading_ref_deg"]
    ref = result.reference
    settle = None
    if ref.step_time is not None:
        band = max(report.settle_band_deg, 0.0)
        after = t >= ref.step_time
        outside = np.nonzero(after & (np.abs(err) > band))[0]
        if outside.size == 0:
            settle = 0.0
        elif outside[-1] < len(t) - 1:
            settle = float(t[outside[-1] + 1] - ref.step_time)
    tol = 1e-6
    n_min = ocp.n_min
    b_lo, b_hi = ocp.band
    viol = {
        "normal_force_below_n_min": int(np.sum(c["normal_force"] < n_min - tol)),
        "friction_ratio_above_mu": int(
            np.sum(np.nan_to_num(c["friction_ratio"]) > s.limits.friction_mu + tol)
        ),
        "tilt_beyond_bound": int(np.sum(np.abs(c["tilt_deg"]) > s.limits.tilt_max_deg + tol)),
        "b_outside_band": int(np.sum((c["b"] < b_lo - tol) | (c["b"] > b_hi + tol))),
        "db_beyond_bound": int(np.sum(np.abs(c["db"]) > s.limits.db_max + tol)),
        "ddb_beyond_bound": int(np.sum(np.abs(st["u"]) > s.limits.ddb_max + tol)),
    }
    if "lift_off" in c:
        viol["lift_off_samples"] = int(np.sum(np.nan_to_num(c["lift_off"]) > 0))
    solve = st["solve_ms"]
    dist = st["disturbance"]  # (steps, ND)
    adjusted = ~st["fallback"].astype(bool) & (np.abs(st["u"] - st["planned_u"]) > 1e-9)
    statuses, counts = np.unique(st["status"], return_counts=True)
    miss = np.abs(st["predicted_end_deg"] - st["ref_end_deg"]) > report.reach_tol_deg
    final_err = float(err[-1])
    last_s = st["t"] >= st["t"][-1] - 1.0
    unreachable = bool(np.all(miss[last_s]) and abs(final_err) > report.reach_tol_deg)
    out = {
        "scenario": result.scenario.name,
        "plant": result.plant,
        "plant_mass_model": result.scenario.ring.mass_model,
        "controller_mass_model": ocp.mass_model,
        "prediction": ocp.prediction,
        # the "patch" prediction's settings: stages re-linearised per step, preparation QPs
        "patch_refresh": s.model.couple_refresh if ocp.nl else None,
        "patch_prepare_iterations": s.solver.rti.prepare_iterations if ocp.nl else None,
        "posture": s.model.posture,
        "posture_fit": ocp.fit.error if ocp.fit is not None else None,
        "reference": ref.text,
        "solver": controller.solver_name,
        "compiled": controller.compiled,
        "control_dt_s": ocp.dt,
        "horizon": ocp.N,
        "lookahead_s": ocp.N * ocp.dt,
        "duration_s": float(t[-1]),
        "rms_heading_error_deg": _rms(err[t >= report.rms_from_s]),
        "rms_from_s": report.rms_from_s,
        "rms_heading_error_after_2s_deg": _rms(err[t >= GOAL_RMS_FROM_S]),
        "final_heading_error_deg": final_err,
        "final_heading_deg": float(c["heading_deg"][-1]),
        "settling_time_s": settle,
        "settle_band_deg": report.settle_band_deg if ref.step_time is not None else None,
        "max_abs_tilt_deg": float(np.max(np.abs(c["tilt_deg"]))),
        "min_normal_force_N": float(np.nanmin(c["normal_force"])),
        "n_min_N": n_min,
        "max_friction_ratio": float(np.nanmax(c["friction_ratio"])),
        "b_range_m": [float(np.min(c["b"])), float(np.max(c["b"]))],
        "max_abs_db_m_s": float(np.max(np.abs(c["db"]))),
        "constraint_violations": viol,
        "solve_ms": {
            "median": float(np.median(solve)),
            "p90": float(np.percentile(solve, 90)),
            "p99": float(np.percentile(solve, 99)),
            "max": float(np.max(solve)),
            "steps": int(len(solve)),
        },
        # the real-time iteration's preparation phase, after the input is out (the patch
        # prediction's re-linearisations and QPs; next to nothing otherwise)
        "prepare_ms": {
            "median": float(np.median(st["prepare_ms"])),
            "p99": float(np.percentile(st["prepare_ms"], 99)),
        },
        "solver_failures": int(np.sum(st["fallback"])),
        # steps whose plan's b̈ the safety filter changed (fallbacks excluded), and by how much
        "inputs_adjusted": int(np.sum(adjusted)),
        "max_input_adjustment_m_s2": float(
            np.max(np.abs(st["u"] - st["planned_u"])[adjusted], initial=0.0)
        ),
        "initial_solve": controller.init,
        "solver_status_counts": {str(k): int(v) for k, v in zip(statuses, counts)},
        "unreachable_steps": int(np.sum(miss)),
        # steps whose horizon reference the governor clipped to heading ± ref_window_deg
        "governed_steps": int(np.sum(st["governed"])),
        "ref_window_deg": s.cost.ref_window_deg,
        "reference_unreachable": unreachable,
        "reach_tol_deg": report.reach_tol_deg,
        "track_from_s": s.cost.track_from_s,
        "disturbance_tau_s": s.estimation.disturbance_tau_s,
        # the observer's estimate of the model's (θ̈, ψ̈, φ̈) error (rad/s²): largest and last
        "disturbance_max_abs": [float(v) for v in np.max(np.abs(dist[:, :3]), 0, initial=0)],
        "disturbance_final": [float(v) for v in dist[-1, :3]] if len(solve) else None,
        # the slope the controller's model ran on (deg): the plant's, the model's own, and
        # the estimator's last (the read slope, or the model's own, when slope_tau_s = 0)
        "slope_tau_s": s.estimation.slope_tau_s,
        "slope_start": result.slope_start,
        "slope_estimate_start_deg": controller.init.get("slope_start_deg"),
        "plant_slope_deg": result.scenario.slope.angle_deg,
        "model_slope_deg": ocp.scenario.slope.angle_deg,
        "slope_estimate_final_deg": (
            ocp.scenario.slope.angle_deg + math.degrees(dist[-1, 3]) if len(solve) else None
        ),
    }
    if "lift_off" in c:
        out["lift_off"] = bool(viol["lift_off_samples"] > 0)
    # the controller's settings as they ran: every field, the prediction model's defaults filled
    # in (a passed-in controller's, which may differ from the loop's ``settings``)
    out["settings"] = to_table(s)
    return out
