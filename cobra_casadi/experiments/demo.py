"""``make mpc``: the three references on the cascade plant and the converged discrete ring (the
twin and PyBullet, the paper's contact law), each beside the uncontrolled plant, and REPORT.md.

    cobra demo --out out/mpc [--duration 6]
                    [--plants cascade,twin,pybullet]
                    [--references hold,step:+10,step:-10]
                    [--unreachable step:+90@1,step:-90@1] [--no-reach]
                    [--robustness hold,step:+10,step:-10]
                    [--robustness-engine twin]
                    [--robustness-cases "nominal,mass +20 %"] [--quiet]

Runs from the paper's initial state (scenarios/paper_no_input.toml, the ring's initial shape
b0 = 0.15 m) on the goals' task (``goal_task``: the heading counts from 2 s on), each into
OUT/<plant>_<reference>/ (trajectory.csv, summary.json, figures; on the ring steered.gif, the
steered ring beside the uncontrolled one), then runs the unreachable references on the cascade
plant (reported as such, every constraint kept), the robustness table on the twin (or on
PyBullet: ~4 min per row), measures the reachable heading range (1, 2, 4 s) and writes
OUT/REPORT.md and OUT/summary.json.
main_demo(args) runs it (``cobra demo``, its arguments in cobra_casadi.cli); report(...) writes
the Markdown.
"""

from __future__ import annotations

import sys

from ..control.settings import goal_task
from ..output import atomic_output, write_json
from ..scenario import Scenario
from .loop import run_closed_loop
from .reach import reachable_headings
from .report import format_summary, write_outputs
from .robustness import CASES, robustness_table, run_robustness

#: the demo's plants: (plant, engine) of run_closed_loop
PLANTS = {
    "cascade": ("cascade", None),
    "discrete": ("discrete", None),
    "twin": ("discrete", "twin"),
    "pybullet": ("discrete", "pybullet"),
}
#: issue 15: the discrete ring's RMS within RING_GOAL_RATIO × the cascade plant's closed loop on
#: the same reference (the cascade plant's goal, 1.2 × the whole-run optimum, is in `make bench`)
RING_GOAL_RATIO = 1.5


def _folder(plant: str, ref: str) -> str:
    name = ref.replace(":", "").replace("+", "plus").replace("-", "minus").replace("@", "_at_")
    return f"{plant}_{name}"


def report(rows, reach, scenario, duration, unreachable=(), robust=(), robust_engine="twin") -> str:
    """The demo's Markdown report: settings, reach, one line per run and the unreachable cases."""
    s = scenario.mpc
    cascade, ring = s.resolved("cascade"), s.resolved("ring")
    lim = s.limits
    lo, hi = s.band(scenario.ring.perimeter)
    mass_model = s.model.mass_model or scenario.ring.mass_model
    lines = [
        "# Closed-loop heading control (NMPC): demo report",
        "",
        f"Scenario `{scenario.name}` (paper initial state: upright, heading 0, spin 2π rad/s, "
        f"heading rate π/6 rad/s, 15° slope, b0 = {scenario.input.b0} m), {duration:g} s per run.",
        f"Controller: solver `{s.solver.name}`, horizon N = {cascade.horizon} intervals "
        f"({cascade.lookahead():g} s look-ahead; {ring.horizon} intervals, {ring.lookahead():g} s, "
        f"with the ring model; control interval {s.control_dt} s), RK4 × {s.model.rk_steps} per "
        f"interval, posture `{s.model.posture}` of the `{mass_model}` mass model (`angle` on the "
        f"discrete ring unless set); |ḃ| ≤ {lim.db_max} m/s, |b̈| ≤ {lim.ddb_max} m/s², N ≥ "
        f"{lim.n_min_frac}·m g cos α (OCP: +{lim.n_backoff_frac}), friction ratio ≤ "
        f"{lim.friction_mu}, |tilt| ≤ {lim.tilt_max_deg}°, b in [{lo:.2f}, {hi:.2f}] m.",
        f"Task: the heading error counts from t = {s.cost.track_from_s:g} s on, in the "
        "controller's "
        "cost (`track_from_s`) as in the goals' RMS and the whole-run optimum; earlier nodes "
        "carry the regularisation only. Disturbance observer: "
        + (
            f"τ = {s.estimation.disturbance_tau_s:g} s."
            if s.estimation.disturbance_tau_s > 0
            else "off."
        )
        + " The model's slope: "
        + (
            f"the plant's, read before the run (noise {scenario.sensor.noise_slope_deg:g}°)"
            if s.estimation.slope_start == "measured"
            else f"the scenario's {scenario.slope.angle_deg:g}°"
        )
        + (
            f", then estimated from the measured spin (τ = {s.estimation.slope_tau_s:g} s)."
            if s.estimation.slope_tau_s > 0
            else ", held (slope estimator off)."
        ),
        "Prediction model: `cascade` on the cascade plant; on the discrete ring `ring` (the "
        "cascade model plus the contact patch's correction identified from the twin at three "
        "slopes and interpolated at the model's, generated/ring_patch.json) unless "
        "`[mpc] prediction` says otherwise. 'uncontrolled': the "
        "same plant with b held at b0. Goal on the ring: RMS within "
        f"{RING_GOAL_RATIO:g} × the cascade plant's closed loop on the same reference.",
        "",
    ]
    if rows:  # `make robustness-pybullet` runs the robustness table alone
        lines += [
            "| plant | prediction model | reference | RMS err after 2 s (deg) | uncontrolled | "
            "goal | RMS after 1 s | final err | settling (s) | max abs tilt (deg) | min N (N) | "
            "N_min (N) | violating samples | solve median / p90 / max (ms) | failures |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
    cascade = {ref: summ for plant, ref, summ in rows if plant == "cascade"}
    for plant, ref, summ in rows:
        base = cascade.get(ref)
        if plant == "cascade":
            goal = "1.2 × optimum (`make bench`)"
        elif base is not None:
            limit = RING_GOAL_RATIO * base["rms_heading_error_after_2s_deg"]
            met = summ["rms_heading_error_after_2s_deg"] <= limit
            goal = f"≤ {limit:.2f} ({'met' if met else 'not met'})"
        else:
            goal = "-"
        free = summ.get("uncontrolled", {}).get("rms_heading_error_after_2s_deg")
        free = "-" if free is None else f"{free:.2f}"
        sm = summ["solve_ms"]
        viol = sum(summ["constraint_violations"].values())
        settle = "-" if summ["settling_time_s"] is None else f"{summ['settling_time_s']:.2f}"
        lines.append(
            f"| {plant} | {summ['prediction']}, {summ['controller_mass_model']} | {ref} | "
            f"{summ['rms_heading_error_after_2s_deg']:.2f} | {free} | {goal} | "
            f"{summ['rms_heading_error_deg']:.2f} | {summ['final_heading_error_deg']:+.2f} | "
            f"{settle} | {summ['max_abs_tilt_deg']:.1f} | {summ['min_normal_force_N']:.2f} | "
            f"{summ['n_min_N']:.2f} | {viol} | {sm['median']:.2f} / {sm['p90']:.2f} / "
            f"{sm['max']:.2f} | {summ['solver_failures']} |"
        )
    if rows:
        lines += [
            "",
            "Violating samples: plant samples (100 Hz) below N_min, above the friction ratio, "
            "beyond the tilt bound, outside the b band or beyond |ḃ| (and lift-off samples on the "
            "discrete ring).",
            "",
        ]
    if unreachable:
        lines += [
            "## Unreachable references (cascade plant)",
            "",
            f"The OCP tracks the reference clipped to the heading ± {s.cost.ref_window_deg:g}° "
            "(`ref_window_deg`); every applied b̈ passes the safety filter (b band, |ḃ|, and N ≥ "
            f"N_min, friction ratio ≤ μ at {s.limits.force_checks + 1} points of its interval on "
            "the prediction model).",
            "",
            "| reference | reported unreachable | unreachable steps | governed steps | final "
            "heading (deg) | samples below N_min | friction | tilt | b band | ḃ | b̈ | min N (N) | "
            "max friction ratio | inputs adjusted | solve median / max (ms) | failures |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for ref, summ in unreachable:
            v, sm = summ["constraint_violations"], summ["solve_ms"]
            lines.append(
                f"| {ref} | {'yes' if summ['reference_unreachable'] else 'no'} | "
                f"{summ['unreachable_steps']} | {summ['governed_steps']} | "
                f"{summ['final_heading_deg']:+.1f} | {v['normal_force_below_n_min']} | "
                f"{v['friction_ratio_above_mu']} | {v['tilt_beyond_bound']} | "
                f"{v['b_outside_band']} | {v['db_beyond_bound']} | {v['ddb_beyond_bound']} | "
                f"{summ['min_normal_force_N']:.2f} | {summ['max_friction_ratio']:.2f} | "
                f"{summ['inputs_adjusted']} | {sm['median']:.2f} / {sm['max']:.2f} | "
                f"{summ['solver_failures']} |"
            )
        lines.append("")
    if robust:
        lines += [
            f"## Robustness on the {'twin' if robust_engine == 'twin' else 'PyBullet'} ring",
            "",
            "The plant perturbed, the controller built for the nominal scenario (its ring model "
            "identified on it); the noise is white, on the hub's measured pose and rates.",
            "",
            *robustness_table(list(robust)),
            "",
        ]
    if reach:
        lines += [
            "## Reachable heading from the paper's initial state",
            "",
            "Open-loop OCPs (IPOPT, perfect model, the controller's constraints, N ≥ N_min plus "
            "the back-off) maximising / minimising the heading at time T; local optima, so the "
            "true range is at least this wide.",
            "",
            "| T (s) | min heading (deg) | max heading (deg) |",
            "|---|---|---|",
        ]
        for r in reach:
            lines.append(f"| {r['time_s']:.1f} | {r['min_deg']:+.2f} | {r['max_deg']:+.2f} |")
        lines.append("")
    figured = [*rows, *(("cascade", r, u) for r, u in unreachable)]
    lines += ["## Figures", ""] if figured else []
    for plant, ref, _ in figured:
        f = _folder(plant, ref)
        lines += [
            f"### {plant}, {ref}",
            "",
            f"![heading]({f}/heading.png) ![tilt]({f}/tilt.png)",
            f"![shape]({f}/shape.png) ![normal force]({f}/normal_force.png)",
            f"![solve time]({f}/solve_time.png)",
            *([f"![steered beside uncontrolled]({f}/steered.gif)"] if plant != "cascade" else []),
            "",
        ]
    return "\n".join(lines) + "\n"


def main_demo(args) -> int:
    """``cobra demo`` (``make mpc``): the heading-control demo; returns the exit status."""
    try:
        # the goals' task: the heading counts from 2 s on, in the cost as in the goals' RMS
        scenario = goal_task(Scenario.from_toml(args.scenario))
        scenario.mpc.check(scenario)
        plants = [p for p in args.plants.split(",") if p]
        unknown = [p for p in plants if p not in PLANTS]
        if unknown:
            raise ValueError(f"--plants {','.join(unknown)}: valid: {', '.join(PLANTS)}")
        refs = [r for r in args.references.split(",") if r]
        by_name = {case[0]: case for case in CASES}
        chosen = args.robustness_cases
        names = list(by_name) if chosen is None else [c for c in chosen.split(",") if c]
        unknown = [c for c in names if c not in by_name]
        if unknown:
            raise ValueError(f"--robustness-cases {','.join(unknown)}: valid: {', '.join(by_name)}")
        cases = [by_name[c] for c in names]
        with atomic_output(args.out) as tmp:

            def run(name, ref):
                plant, engine = PLANTS[name]
                res = run_closed_loop(
                    scenario.with_engine(engine),
                    ref,
                    plant=plant,
                    duration=args.duration,
                    progress=not args.quiet,
                    label=f"{name} {ref}",
                )
                write_outputs(res, tmp / _folder(name, ref))
                print(format_summary(res.summary), flush=True)
                return res.summary

            rows = [(plant, ref, run(plant, ref)) for plant in plants for ref in refs]
            unreachable = [(ref, run("cascade", ref)) for ref in args.unreachable.split(",") if ref]
            reach = (
                []
                if args.no_reach
                else reachable_headings(scenario, (1.0, 2.0, 4.0), progress=not args.quiet)
            )
            robust_refs = [r for r in args.robustness.split(",") if r]
            robust = (
                run_robustness(
                    scenario,
                    robust_refs,
                    args.duration,
                    engine=args.robustness_engine,
                    progress=not args.quiet,
                    cases=cases,
                )
                if robust_refs
                else []
            )
            write_json(
                tmp / "summary.json",
                {
                    "robustness": robust,
                    "robustness_engine": args.robustness_engine,
                    "runs": [{"plant": p, "reference": r, **s} for p, r, s in rows],
                    "unreachable": [
                        {"plant": "cascade", "reference": r, **s} for r, s in unreachable
                    ],
                    "reachability": reach,
                },
            )
            (tmp / "REPORT.md").write_text(
                report(
                    rows,
                    reach,
                    scenario,
                    args.duration,
                    unreachable,
                    robust,
                    args.robustness_engine,
                )
            )
    except ValueError as exc:
        print(f"cobra demo: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out / 'REPORT.md'}")
    return 0
