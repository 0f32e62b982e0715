"""What a closed-loop run writes and prints, and the ``cobra mpc`` command.

Public entry points
-------------------
write_outputs(result, out_dir)   trajectory.csv, summary.json and the figures (figures.control);
                                 on the discrete ring also steered.gif (beside the uncontrolled).
format_summary(summary)          the lines ``cobra mpc`` prints.
main_mpc(args)                   ``cobra mpc SCENARIO --plant P --reference R --out DIR ...``.
MPC_COLUMNS                      the columns a closed loop adds to trajectory.csv.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..control.reference import parse_reference
from ..scenario import Scenario
from .loop import MPCResult, run_closed_loop

MPC_COLUMNS = ("heading_ref_deg", "u", "solve_ms", "solver_status", "mpc_step")


def write_outputs(result: MPCResult, out_dir) -> None:
    """trajectory.csv, summary.json and the figures into the (existing) folder out_dir."""
    from ..figures.control import plot_result
    from ..output import write_csv, write_summary
    from ..trajectory import CSV_COLUMNS

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "trajectory.csv", result.columns, list(CSV_COLUMNS) + list(MPC_COLUMNS))
    write_summary(out_dir / "summary.json", result.summary)
    plot_result(result, out_dir)
    if result.plant == "discrete" and result.uncontrolled is not None:
        from ..figures.ring import steered_gif

        steered_gif(
            out_dir / "steered.gif",
            result.columns,
            result.uncontrolled,
            f"{result.reference.text} on the discrete ring: NMPC (left), b held (right)",
        )


def format_summary(s: dict) -> str:
    """One paragraph on a closed-loop run from its summary dict: tracking, solve times, limits."""
    sm = s["solve_ms"]
    settle = "-" if s["settling_time_s"] is None else f"{s['settling_time_s']:.2f} s"
    rms2 = s["rms_heading_error_after_2s_deg"]  # NaN (null in summary.json) for runs under 2 s
    viol = sum(v for v in s["constraint_violations"].values())
    lines = [
        f"{s['reference']} on {s['plant']} ({s['solver']}, N = {s['horizon']}, dt = "
        f"{s['control_dt_s']} s): "
        f"RMS heading error {s['rms_heading_error_deg']:.2f} deg after {s['rms_from_s']:g} s, "
        + (
            f"{rms2:.2f} deg after 2 s; "
            if rms2 is not None and math.isfinite(rms2)
            else "(the run ends before 2 s); "
        )
        + f"final error {s['final_heading_error_deg']:+.2f} deg; "
        f"settling {settle}",
        f"  max |tilt| {s['max_abs_tilt_deg']:.1f} deg, min normal force "
        f"{s['min_normal_force_N']:.2f} N (N_min {s['n_min_N']:.2f} N), constraint-violating "
        f"samples {viol}, solver failures {s['solver_failures']}",
        f"  solve time median {sm['median']:.2f} ms, p90 {sm['p90']:.2f} ms, max {sm['max']:.2f} "
        f"ms over {sm['steps']} steps",
    ]
    if "sustained_lift_off_s" in s:
        when = s["sustained_lift_off_s"]
        lines.append(
            "  contact lost for at least [discrete] lift_off_duration: "
            + ("never" if when is None else f"from {when:.3f} s")
        )
    free = s.get("uncontrolled")
    if free:
        rms_free, final_free = free["rms_heading_error_after_2s_deg"], free["final_heading_deg"]
        lines.append(
            f"  uncontrolled (b held): RMS heading error {rms_free:.2f} deg after 2 s, final "
            f"heading {final_free:+.2f} deg, min normal force {free['min_normal_force_N']:.2f} N"
        )
    if s.get("reference_unreachable"):
        lines.append(
            "  reference unreachable: every plan of the last second ends farther than "
            f"{s['reach_tol_deg']:g} deg from it (final error {s['final_heading_error_deg']:+.2f} "
            "deg); see reachable_headings()"
        )
    if s.get("plant_failure"):
        lines.append(
            f"  plant failed at t = {s['plant_failure']['time_s']:.2f} s: "
            f"{s['plant_failure']['message']}"
        )
    return "\n".join(lines)


def main_mpc(args) -> int:
    """``cobra mpc SCENARIO --plant cascade|discrete --reference REF --out DIR [--solver S]
    [--prediction P] [--duration T]``."""
    from ..output import atomic_output

    scenario = Scenario.from_toml(args.scenario, engine=getattr(args, "engine", None))
    settings = scenario.mpc
    if getattr(args, "solver", None):
        settings = settings.updated({"solver.name": args.solver})
    if getattr(args, "prediction", None):
        settings = settings.updated({"prediction": args.prediction})
    settings.check(scenario)
    ref = parse_reference(args.reference)
    duration = (
        args.duration if getattr(args, "duration", None) is not None else scenario.run.duration
    )
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"--duration = {duration} s must be > 0")
    result = run_closed_loop(
        scenario,
        ref,
        plant=args.plant,
        settings=settings,
        duration=duration,
        progress=not getattr(args, "quiet", False),
    )
    with atomic_output(args.out) as tmp:
        write_outputs(result, tmp)
    print(format_summary(result.summary))
    print(f"wrote {args.out}")
    return 0
