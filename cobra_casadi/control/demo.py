"""``make mpc``: the three references on both plants, and REPORT.md with figures and a table.

    python -m cobra_casadi.control.demo --out out/mpc [--duration 6] [--plants cascade,discrete]
                                    [--references hold,step:+10,step:-10]
                                    [--unreachable step:+90@1,step:-90@1] [--no-reach] [--quiet]

Runs from the paper's initial state (scenarios/paper_no_input.toml, the ring's initial shape
b0 = 0.15 m), each into OUT/<plant>_<reference>/ (trajectory.csv, summary.json, figures), then
runs the unreachable references on the cascade plant (reported as such, every constraint kept?),
measures the reachable heading range (1, 2, 4 s) and writes OUT/REPORT.md and OUT/summary.json.
main(argv) runs it; report(...) writes the Markdown.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cobra_build import REPO

from ..output import atomic_output, write_json
from ..scenario import Scenario
from .loop import run_closed_loop
from .reach import reachable_headings
from .report import format_summary, write_outputs

GOALS = {"hold": 1.5, "step:+10": 4.0, "step:-10": 1.5}


def _folder(plant: str, ref: str) -> str:
    name = ref.replace(":", "").replace("+", "plus").replace("-", "minus").replace("@", "_at_")
    return f"{plant}_{name}"


def report(rows, reach, scenario, duration, unreachable=()) -> str:
    """The demo's Markdown report: settings, reach, one line per run and the unreachable cases."""
    s = scenario.mpc
    lines = [
        "# Closed-loop heading control (NMPC): demo report",
        "",
        f"Scenario `{scenario.name}` (paper initial state: upright, heading 0, spin 2π rad/s, "
        f"heading rate π/6 rad/s, 15° slope, b0 = {scenario.input.b0} m), {duration:g} s per run.",
        f"Controller: solver `{s.solver}`, horizon N = {s.horizon} intervals ({s.lookahead():g} s "
        f"look-ahead, control interval {s.control_dt} s), RK4 × {s.rk_steps} per interval, posture "
        f"`{s.posture}` of the `{s.mass_model or scenario.ring.mass_model}` mass model (`angle` on "
        f"the discrete ring unless set); |ḃ| ≤ {s.db_max} m/s, |b̈| ≤ {s.ddb_max} m/s², N ≥ "
        f"{s.n_min_frac}·m g cos α (OCP: +{s.n_backoff_frac}), friction ratio ≤ {s.friction_mu}, "
        f"|tilt| ≤ {s.tilt_max_deg}°.",
        "",
        "| plant | controller model | reference | RMS err after 2 s (deg) | goal | RMS after 1 s | "
        "final err | settling (s) | max abs tilt (deg) | min N (N) | N_min (N) | violating samples "
        "| solve median / p90 / max (ms) | failures |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for plant, ref, summ in rows:
        g = GOALS.get(ref)
        goal = f"≤ {g * (2 if plant == 'discrete' else 1):g}" if g else "-"
        sm = summ["solve_ms"]
        viol = sum(summ["constraint_violations"].values())
        settle = "-" if summ["settling_time_s"] is None else f"{summ['settling_time_s']:.2f}"
        lines.append(
            f"| {plant} | {summ['controller_mass_model']} | {ref} | "
            f"{summ['rms_heading_error_after_2s_deg']:.2f} | {goal} | "
            f"{summ['rms_heading_error_deg']:.2f} | {summ['final_heading_error_deg']:+.2f} | "
            f"{settle} | {summ['max_abs_tilt_deg']:.1f} | {summ['min_normal_force_N']:.2f} | "
            f"{summ['n_min_N']:.2f} | {viol} | {sm['median']:.2f} / {sm['p90']:.2f} / "
            f"{sm['max']:.2f} | {summ['solver_failures']} |"
        )
    lines += [
        "",
        "Violating samples: plant samples (100 Hz) below N_min, above the friction ratio, beyond "
        "the "
        "tilt bound, outside the b band or beyond |ḃ| (and lift-off samples on the discrete ring).",
        "",
    ]
    if unreachable:
        lines += [
            "## Unreachable references (cascade plant)",
            "",
            f"The OCP tracks the reference clipped to the heading ± {s.ref_window_deg:g}° "
            "(`ref_window_deg`); every applied b̈ passes the safety filter (b band, |ḃ|, and N ≥ "
            f"N_min, friction ratio ≤ μ at {s.force_checks + 1} points of its interval on the "
            "prediction model).",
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
    lines += ["## Figures", ""]
    for plant, ref, _ in [*rows, *(("cascade", r, u) for r, u in unreachable)]:
        f = _folder(plant, ref)
        lines += [
            f"### {plant}, {ref}",
            "",
            f"![heading]({f}/heading.png) ![tilt]({f}/tilt.png)",
            f"![shape]({f}/shape.png) ![normal force]({f}/normal_force.png)",
            f"![solve time]({f}/solve_time.png)",
            "",
        ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """Run the heading-control demo (``make mpc``); returns the exit status."""
    ap = argparse.ArgumentParser(
        prog="python -m cobra_casadi.control.demo", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--out", type=Path, default=Path("out/mpc"))
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "paper_no_input.toml")
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--plants", default="cascade,discrete")
    ap.add_argument("--references", default="hold,step:+10,step:-10")
    ap.add_argument(
        "--unreachable",
        default="step:+90@1,step:-90@1",
        help="references far beyond reach, run on the cascade plant ('' = none)",
    )
    ap.add_argument("--no-reach", action="store_true", help="skip the reachability measurement")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    try:
        scenario = Scenario.from_toml(args.scenario)
        scenario.mpc.check(scenario)
        plants = [p for p in args.plants.split(",") if p]
        refs = [r for r in args.references.split(",") if r]
        with atomic_output(args.out) as tmp:

            def run(plant, ref):
                res = run_closed_loop(
                    scenario,
                    ref,
                    plant=plant,
                    duration=args.duration,
                    progress=not args.quiet,
                    label=f"{plant} {ref}",
                )
                write_outputs(res, tmp / _folder(plant, ref))
                print(format_summary(res.summary), flush=True)
                return res.summary

            rows = [(plant, ref, run(plant, ref)) for plant in plants for ref in refs]
            unreachable = [(ref, run("cascade", ref)) for ref in args.unreachable.split(",") if ref]
            reach = (
                []
                if args.no_reach
                else reachable_headings(scenario, (1.0, 2.0, 4.0), progress=not args.quiet)
            )
            write_json(
                tmp / "summary.json",
                {
                    "runs": [{"plant": p, "reference": r, **s} for p, r, s in rows],
                    "unreachable": [
                        {"plant": "cascade", "reference": r, **s} for r, s in unreachable
                    ],
                    "reachability": reach,
                },
            )
            (tmp / "REPORT.md").write_text(
                report(rows, reach, scenario, args.duration, unreachable)
            )
    except ValueError as exc:
        print(f"cobra_casadi.control.demo: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out / 'REPORT.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
