"""``cobra validate``: run, check, write the folder, exit 0 or 1 (2: a usage error, in cli).

Public entry point: main_validate(args) -> int.
"""

from __future__ import annotations

import time

from cobra_build import package_version

from ..discrete_settings import ENGINES
from ..figures.ring import animation_gif, comparison_figure, snapshot_figure
from ..figures.runs import plot_runs
from ..output import atomic_output, write_json
from .metrics import REFERENCE_MASS_MODEL, RING_LABELS, rings_of
from .report import FIGURES, fmt, write_report
from .runs import CONTINUUM_ELEMENTS, TALL_B, run_validation
from .thresholds import check_thresholds, load_thresholds


def main_validate(args) -> int:
    """``cobra validate [SCENARIOS] --out DIR [--thresholds FILE] [--engine E] [--workers N]
    [--quiet]``."""
    import sys

    quiet = bool(getattr(args, "quiet", False))
    thresholds = load_thresholds(getattr(args, "thresholds", None))
    engine = getattr(args, "engine", None)
    engines = ENGINES if engine is None else (engine,)
    wall = time.perf_counter()
    result = run_validation(
        getattr(args, "scenarios", None),
        quiet=quiet,
        engines=engines,
        workers=getattr(args, "workers", None),
    )
    rows = check_thresholds(result["metrics"], thresholds, engines)
    runs, pair, extra = result["runs"], result["pair"], result["extra"]
    marks = []
    for role in ("with_input", "without_input"):
        for model, traj in runs[role].items():
            if traj.contact_loss_time is not None:
                kind = "lift-off" if model in RING_LABELS else "N < 0"
                marks.append((traj.contact_loss_time, f"{kind}: {pair[role].name} ({model})"))
    with atomic_output(args.out) as tmp:
        labelled = []
        for role in ("with_input", "without_input"):
            for model, traj in runs[role].items():
                tag = model if model in (*RING_LABELS, "patch") else f"cascade_{model}"
                traj.write(tmp / f"{pair[role].name}_{tag}")
                labelled.append((f"{pair[role].name}, {_label(model)}", traj.columns))
        for key, traj in extra.items():
            if key != "tall":
                traj.write(tmp / traj.scenario.name)
        for key, traj in extra["tall"].items():
            traj.write(tmp / f"{traj.scenario.name}_{key}")
        plot_runs(labelled, tmp, marks=marks)
        rings = rings_of(runs)
        w = runs["with_input"]
        if len(rings) == 2:
            comparison_figure(
                tmp / "engines.png",
                [(f"{pair[r].name}, {RING_LABELS[k]}", runs[r][k]) for r in runs for k in rings],
                "The same ring, law and start in PyBullet and in the twin",
                ("heading_deg", "tilt_deg", "speed", "normal_force"),
                marks,
            )
        comparison_figure(
            tmp / "patch.png",
            [(_label(k), w[k]) for k in ("angle", "patch", *rings)],
            f"{pair['with_input'].name}: the patch model and the cascade model against the rings",
            ("heading_deg", "tilt_deg", "speed", "normal_force"),
            marks,
        )
        conv = []
        if "half_step" in extra:
            conv += [
                (f"PyBullet, {w['discrete'].stats['time_step_s'] * 1e3:.3g} ms", w["discrete"]),
                (
                    f"PyBullet, {extra['half_step'].stats['time_step_s'] * 1e3:.3g} ms",
                    extra["half_step"],
                ),
            ]
        if "twin_tight" in extra:
            conv += [
                (f"twin, rtol {w['twin'].stats['rtol']:g}", w["twin"]),
                (f"twin, rtol {extra['twin_tight'].stats['rtol']:g}", extra["twin_tight"]),
            ]
        comparison_figure(
            tmp / "convergence.png",
            conv,
            f"{pair['with_input'].name}: convergence of the rings",
            marks=marks,
        )
        if "twin_continuum" in extra:
            comparison_figure(
                tmp / "explain.png",
                [
                    ("cascade angle", w["angle"]),
                    ("twin (paper's contact)", w["twin"]),
                    ("twin, point contacts (r_s = 0)", extra["twin_point_contact"]),
                    (
                        f"twin, continuum limit (N = {CONTINUUM_ELEMENTS}, k ∝ N³)",
                        extra["twin_continuum"],
                    ),
                ],
                f"{pair['with_input'].name}: from the rings to the cascade model",
                marks=marks,
            )
        comparison_figure(
            tmp / "contact.png",
            [(f"{pair[r].name}, {RING_LABELS[k]}", runs[r][k]) for r in runs for k in rings],
            "The rings' contact patch",
            ("contacts", "pivot_torque", "normal_force", "tracking_error_mm"),
            marks,
        )
        if "box" in extra:
            comparison_figure(
                tmp / "box.png",
                [
                    ("cascade angle", w["angle"]),
                    ("PyBullet, spheres", w["discrete"]),
                    ("PyBullet, boxes (corners)", extra["box"]),
                ],
                f"{pair['with_input'].name}: box elements on the paper's law",
                ("heading_deg", "tilt_deg"),
                marks,
            )
        tall = extra["tall"]
        tall_marks = [
            (t.contact_loss_time, f"contact loss ({k})")
            for k, t in tall.items()
            if t.contact_loss_time is not None
        ]
        comparison_figure(
            tmp / "tall.png",
            [("cascade angle" if k == "cascade" else RING_LABELS[k], t) for k, t in tall.items()],
            f"b held at {TALL_B} m (the pointed end down)",
            ("heading_deg", "normal_force", "lift_off"),
            tall_marks,
        )
        frames = result["frames"]["with_input"]
        if frames is not None and frames.frames:
            snapshot_figure(tmp / "snapshots.png", w[REFERENCE_MASS_MODEL], frames.frames)
            animation_gif(tmp / "animation.gif", w[REFERENCE_MASS_MODEL], frames.frames)
        figures = [f for f in FIGURES if (tmp / f[0]).exists()]
        metrics = result["metrics"]
        write_json(
            tmp / "metrics.json",
            {
                "package_version": package_version(),
                "metrics": metrics,
                "thresholds": rows,
                "engines": list(engines),
                "workers": result["workers"],
                "passed": all(r["pass"] for r in rows),
                "wall_time_s": time.perf_counter() - wall,
            },
        )
        by_metric = {r["metric"]: r for r in rows}
        with open(tmp / "metrics.csv", "w") as fh:
            fh.write("metric,value,bound,pass\n")
            for k, v in metrics.items():
                r = by_metric.get(k)
                fh.write(
                    f"{k},{fmt(v) if not isinstance(v, float) else repr(v)},"
                    f"{r['bound'] if r else ''},{(r['pass'] if r else '')}\n"
                )
        write_report(tmp / "REPORT.md", result, rows, marks, figures)
    failed = [r for r in rows if not r["pass"]]
    for r in failed:
        print(
            f"cobra validate: threshold {r['threshold']} exceeded: {r['metric']} = "
            f"{fmt(r['value'])}, bound {r['bound']}",
            file=sys.stderr,
        )
    print(
        f"wrote {args.out} "
        f"({'all thresholds hold' if not failed else f'{len(failed)} threshold(s) exceeded'}; "
        f"{time.perf_counter() - wall:.0f} s)"
    )
    return 1 if failed else 0


def _label(model: str) -> str:
    """A run's name in the figures: a ring's, "patch model", or "cascade <mass model>"."""
    if model in RING_LABELS:
        return RING_LABELS[model]
    return "patch model" if model == "patch" else f"cascade {model}"
