"""The ``cobra`` command line (also ``python -m cobra_casadi``).

  cobra simulate SCENARIO.toml [MORE.toml ...] --out DIR [--model cascade|patch|discrete]
                 [--engine pybullet|twin]
  cobra validate [SCENARIOS ...] --out DIR [--engine pybullet|twin] [--workers N]
  cobra mpc SCENARIO.toml --plant cascade|discrete --reference REF --out DIR
            [--engine pybullet|twin] [--prediction cascade|ring|patch]
  cobra sweep SWEEP.toml --out DIR
  cobra demo --out DIR [...]            (make mpc: the demos and the robustness table)
  cobra optimum [SCENARIO] --out DIR [--reference REF] [--set FIELD=VALUE ...]
  cobra identify [SCENARIO] [--out FILE] (make identify: generated/ring_patch.json)
  cobra scenarios [NAME [--out FILE]]
  cobra reference [--write]              (the settings and command-line references, docs/reference/)
  cobra results [--runs DIR]             (make results: docs/results/ from the runs' reports)
  cobra --version

A scenario or a sweep is a TOML file, or a shipped one by name (``cobra simulate paper_impulse``:
``cobra scenarios`` lists them, ``cobra scenarios NAME --out FILE`` writes a copy to edit).

Errors print one line ``cobra: error: ...`` and exit with status 2, leaving no output files.

main(argv) runs it; build_parser() is its parser; CommandError is a bad-input error found after
parsing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_USAGE = 2


class CommandError(Exception):
    """A user-facing failure: printed as one line, exit status 2."""


def _simulate(args) -> int:
    from .figures.runs import plot_runs
    from .output import atomic_output
    from .scenario import Scenario
    from .simulate import simulate
    from .trajectory import SimulationError

    scenarios = [Scenario.from_toml(p, engine=args.engine) for p in args.scenarios]
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise CommandError(f"scenario names must differ to share --out, got {', '.join(names)}")
    runs = []
    for sc in scenarios:
        try:
            if args.model == "discrete":
                from cobra_sim.run import simulate_discrete

                traj = simulate_discrete(sc, progress=not args.quiet)
            else:
                traj = simulate(sc, args.model)
        except SimulationError as exc:
            raise CommandError(str(exc)) from None
        runs.append(traj)
        s = traj.summary()
        msg = (
            f"{sc.name} ({traj.model}, {sc.ring.mass_model}): heading "
            f"{s['final_heading_deg']:+.2f} deg, "
            f"tilt {s['final_tilt_deg']:+.2f} deg at t = {s['duration']:.3g} s; min normal force "
            f"{s['min_normal_force_N']:.2f} N at {s['min_normal_force_time_s']:.3g} s"
        )
        print(msg)
        if traj.contact_loss_time is not None:
            print(
                f"{sc.name}: contact lost (normal force <= 0) at t = {traj.contact_loss_time:.4f} s"
                + (
                    " - run stopped there"
                    if sc.run.on_contact_loss == "stop"
                    else " - continued (warn)"
                )
            )
    with atomic_output(args.out) as tmp:
        for traj in runs:
            traj.write(tmp if len(runs) == 1 else tmp / traj.scenario.name)
        marks = [
            (t.contact_loss_time, f"contact loss {t.scenario.name}")
            for t in runs
            if t.contact_loss_time is not None
        ]
        plot_runs([(f"{t.scenario.name} ({t.model})", t.columns) for t in runs], tmp, marks=marks)
    print(f"wrote {args.out}")
    return 0


def _add_engine(parser, what, default="the scenario's [discrete] engine"):
    from .discrete_settings import ENGINES

    parser.add_argument(
        "--engine", choices=ENGINES, default=None, help=f"{what} (default: {default})"
    )


def _validate(args) -> int:
    from .validation import main_validate

    return main_validate(args)


def _mpc(args) -> int:
    from .experiments import main_mpc

    return main_mpc(args)


def _demo(args) -> int:
    from .experiments.demo import main_demo

    return main_demo(args)


def _optimum(args) -> int:
    from .experiments.optimum import main_optimum

    return main_optimum(args)


def _identify(args) -> int:
    from .identification import main_identify

    return main_identify(args)


def _sweep(args) -> int:
    from .sweep import main_sweep

    return main_sweep(args)


def _scenarios(args) -> int:
    from .settings import shipped

    files = shipped("scenario")
    if args.name is None:
        for name, path in files.items():
            first = next((ln for ln in path.read_text().splitlines() if ln.startswith("#")), "#")
            print(f"{name:20s} {first.lstrip('# ').strip()}")
        print(f"(shipped sweeps: {', '.join(shipped('sweep'))})")
        return 0
    name = args.name.removesuffix(".toml")
    if name not in files:
        raise CommandError(f"no shipped scenario {args.name!r}; shipped: {', '.join(files)}")
    text = files[name].read_text()
    if args.out is None:
        print(text, end="")
        return 0
    if args.out.exists():
        raise CommandError(f"{args.out} exists: name a new file to write the copy to")
    from .output import write_atomic

    write_atomic(args.out, lambda tmp: tmp.write_text(text))
    print(f"wrote {args.out} (a copy of the shipped {name}: edit it, then run it by its path)")
    return 0


def _reference(args) -> int:
    from cobra_build import REPO

    from .output import write_atomic
    from .reference_page import pages

    texts = pages(build_parser())
    if not args.write:
        print("\n".join(texts.values()), end="")
        return 0
    for page, text in texts.items():
        path = REPO / page
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, lambda tmp, text=text: tmp.write_text(text))
        print(f"wrote {path}")
    return 0


def _results(args) -> int:
    from cobra_build import REPO

    from .results_page import collect

    for page in collect(args.runs, REPO / "docs" / "results", repo=REPO):
        print(f"wrote {page}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``cobra`` argument parser: one sub-command per verb, each bound to its handler."""
    from cobra_build import package_version

    ap = argparse.ArgumentParser(
        prog="cobra", description="COBRA tumbling-ring model: simulate, validate, control, sweep."
    )
    ap.add_argument("--version", action="version", version=f"cobra-casadi {package_version()}")
    sub = ap.add_subparsers(dest="command", required=True)
    sp = sub.add_parser(
        "simulate", help="integrate scenarios (cascade model with CVODES, or the discrete ring)"
    )
    sp.add_argument(
        "scenarios",
        nargs="+",
        type=Path,
        help="scenario TOML files or shipped scenarios by name (several: overlaid figures)",
    )
    sp.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    sp.add_argument(
        "--model",
        choices=("cascade", "patch", "discrete"),
        default="cascade",
        help="cascade: the paper's model; patch: the ring as a torus with its contact patch "
        "(the [discrete] table's contact law); discrete: the ring of elements (--engine)",
    )
    _add_engine(sp, "the discrete ring's engine: PyBullet or the engine-free twin")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=_simulate)

    vp = sub.add_parser(
        "validate", help="the paper's comparison: cascade model vs the discrete ring"
    )
    vp.add_argument(
        "scenarios", nargs="*", type=Path, help="scenario pair (default: the paper's two)"
    )
    vp.add_argument(
        "--out",
        required=True,
        type=Path,
        metavar="DIR",
        help="output folder: REPORT.md, metrics.json, metrics.csv, the figures, one folder per run",
    )
    vp.add_argument(
        "--thresholds",
        type=Path,
        default=None,
        help="thresholds file (default: the shipped cobra_casadi/validation/validation.toml)",
    )
    vp.add_argument(
        "--workers",
        type=int,
        default=None,
        help="runs at once, one process each (default: every core; 1: in this process)",
    )
    vp.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_engine(vp, "run only this engine's ring", default="both, PyBullet and the twin")
    vp.set_defaults(func=_validate)

    mp = sub.add_parser("mpc", help="closed-loop heading control")
    mp.add_argument(
        "scenario", type=Path, help="a scenario TOML file or a shipped scenario by name"
    )
    mp.add_argument(
        "--plant",
        choices=("cascade", "discrete"),
        default="cascade",
        help="what the controller steers: the cascade model or the discrete ring (--engine)",
    )
    mp.add_argument(
        "--reference", default="hold", help="hold | step:+10 | step:-10 | CSV of (t, heading_deg)"
    )
    mp.add_argument("--solver", default=None, help="override [mpc] solver")
    mp.add_argument(
        "--prediction",
        choices=("cascade", "ring", "patch"),
        default=None,
        help="override [mpc] prediction (patch: the derived patch model, nothing identified)",
    )
    mp.add_argument("--duration", type=float, default=None, help="override run.duration (s)")
    mp.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    mp.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_engine(mp, "the discrete plant's engine")
    mp.set_defaults(func=_mpc)

    wp = sub.add_parser("sweep", help="parameter sweeps of the input's heading effect")
    wp.add_argument("sweep", type=Path, help="a sweep TOML file or a shipped sweep by name")
    wp.add_argument(
        "--out",
        required=True,
        type=Path,
        metavar="DIR",
        help="output folder: sweep.json, chunks/, results.parquet, results.csv, the figures",
    )
    wp.add_argument(
        "--dask", default=None, help="tcp://host:port of a dask.distributed scheduler, or 'local'"
    )
    wp.add_argument(
        "--workers", type=int, default=None, help="local processes (default: every core)"
    )
    wp.add_argument("--resume", action="store_true", help="skip points already in DIR")
    wp.add_argument("--yes", action="store_true", help="allow more points than max_points")
    wp.add_argument("--quiet", action="store_true", help="no progress bar")
    wp.set_defaults(func=_sweep)

    dp = sub.add_parser(
        "demo", help="make mpc: the heading-control demos and robustness table, REPORT.md"
    )
    dp.add_argument(
        "--out", type=Path, default=Path("out/mpc"), metavar="DIR", help="output folder"
    )
    dp.add_argument(
        "--scenario",
        type=Path,
        default=Path("paper_no_input"),
        help="the scenario the closed loops start from (a file or a shipped name)",
    )
    dp.add_argument("--duration", type=float, default=6.0, help="each closed loop's duration (s)")
    dp.add_argument(
        "--plants",
        default="cascade,twin,pybullet",
        help="cascade, twin, pybullet (the converged discrete ring on that engine) or discrete "
        "(the scenario's engine)",
    )
    dp.add_argument(
        "--references",
        default="hold,step:+10,step:-10",
        help="the references run on every plant, comma-separated",
    )
    dp.add_argument(
        "--unreachable",
        default="step:+90@1,step:-90@1",
        help="references far beyond reach, run on the cascade plant ('' = none)",
    )
    dp.add_argument("--no-reach", action="store_true", help="skip the reachability measurement")
    dp.add_argument(
        "--robustness",
        default="hold,step:+10,step:-10",
        help="references of the robustness table ('' = none)",
    )
    dp.add_argument(
        "--robustness-engine",
        default="twin",
        choices=("twin", "pybullet"),
        help="the discrete ring the robustness table runs on (pybullet: ~4 min per row)",
    )
    dp.add_argument(
        "--robustness-cases",
        default=None,
        help="the robustness table's cases, by name, comma-separated (default: all)",
    )
    dp.add_argument("--quiet", action="store_true", help="no progress bars")
    dp.set_defaults(func=_demo)

    op = sub.add_parser(
        "optimum",
        help="the whole-run optimum of the heading on the twin ring (IPOPT through its CVODES), "
        "beside the ring controller's closed loop it starts from",
    )
    op.add_argument(
        "scenario", nargs="?", default="paper_no_input", help="a scenario file or a shipped name"
    )
    op.add_argument("--reference", default="step:-10", help="the heading reference (as for mpc)")
    op.add_argument("--duration", type=float, default=6.0, help="the run's duration (s)")
    op.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a numeric scenario field of the plant, e.g. slope.angle_deg=10 or "
        "discrete.elements=60 (repeatable)",
    )
    op.add_argument("--max-iter", type=int, default=60, help="IPOPT iterations (~1 min each)")
    op.add_argument("--out", default="out/optimum", metavar="DIR", help="output folder")
    op.add_argument("--quiet", action="store_true", help="no progress output")
    op.set_defaults(func=_optimum)

    ip = sub.add_parser(
        "identify", help="identify the ring prediction model's patch correction from twin runs"
    )
    ip.add_argument(
        "scenario",
        nargs="?",
        default="paper_no_input",
        help="the scenario the runs start from (a file or a shipped name)",
    )
    ip.add_argument(
        "--out",
        default=None,
        metavar="FILE",
        help="the model file (default: the shipped generated/ring_patch.json)",
    )
    ip.add_argument("--runs", type=int, default=60, help="randomised runs of 2.5 s")
    ip.add_argument(
        "--task-runs", type=int, default=24, help="runs of 6 s from the scenario's start"
    )
    ip.add_argument(
        "--closed-runs",
        type=int,
        default=16,
        help="closed loops of 6 s steered on the first fit, then fitted again on all (0: the "
        "first fit alone)",
    )
    ip.add_argument(
        "--slopes",
        type=float,
        nargs="+",
        default=None,
        metavar="DEG",
        help="one model per slope (deg; default: the scenario's and 5 deg either side)",
    )
    ip.add_argument("--quiet", action="store_true", help="no progress bars")
    ip.set_defaults(func=_identify)

    cp = sub.add_parser(
        "scenarios", help="list the shipped scenarios, print one, or write a copy to edit"
    )
    cp.add_argument("name", nargs="?", default=None, help="a shipped scenario (default: list)")
    cp.add_argument(
        "--out", type=Path, default=None, metavar="FILE", help="write a copy here (a new file)"
    )
    cp.set_defaults(func=_scenarios)

    rp = sub.add_parser(
        "reference",
        help="the reference pages: every [mpc], [sensor] and [report] field, every command",
    )
    rp.add_argument(
        "--write",
        action="store_true",
        help="write them to docs/reference/settings.md and docs/reference/cli.md",
    )
    rp.set_defaults(func=_reference)

    xp = sub.add_parser(
        "results",
        help="docs/results/{validate,mpc,bench}.md from the reports of make validate, make mpc "
        "and make bench",
    )
    xp.add_argument(
        "--runs",
        type=Path,
        default=Path("out"),
        metavar="DIR",
        help="the folder the three targets wrote into (their OUT): DIR/validate/REPORT.md, "
        "DIR/mpc/REPORT.md, DIR/bench/BENCH.txt",
    )
    xp.set_defaults(func=_results)
    return ap


def main(argv=None) -> int:
    """Run the ``cobra`` command line; bad input prints one error line and returns 2."""
    from .model import ModelOutOfDate

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, CommandError, ModelOutOfDate, FileNotFoundError) as exc:
        print(f"cobra: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
