"""Robustness of the ring controller: the plant perturbed, the controller's model not.

Public entry points
-------------------
CASES                       (name, plant scenario updates, controller settings updates).
run_robustness(scenario, references, duration, engine, progress, cases, prediction) -> rows
    per case and reference: the closed loop on the perturbed discrete ring, steered by the
    controller built for the nominal scenario (the ring prediction model identified on it, or
    the patch model on its contact law), its RMS heading error after 2 s against the nominal
    run's, falls and contact.
robustness_table(rows)      its Markdown table.
fell(summary)               the ring fell (|tilt| ≥ FALL_TILT_DEG or the plant failed).
"""

from __future__ import annotations

import math

from ..control.controller import Controller
from ..control.ocp import HeadingOCP

#: issue 15's table: mass ±20 %, slope 10° and 20°, initial heading rate ±50 %, and hub-pose /
#: rate noise 0.5° / 0.05 rad/s (the slope read before the run, from the same IMU, with 0.5° too);
#: every entry changes the plant only (the noise changes what the controller measures)
CASES = (
    ("nominal", {}, {}),
    ("mass -20 %", {"ring.mass": 0.8}, {}),
    ("mass +20 %", {"ring.mass": 1.2}, {}),
    ("slope 10°", {"slope.angle_deg": 10.0}, {}),
    ("slope 20°", {"slope.angle_deg": 20.0}, {}),
    ("heading rate -50 %", {"initial.heading_rate": 0.5}, {}),
    ("heading rate +50 %", {"initial.heading_rate": 1.5}, {}),
    (
        "noise 0.5° / 0.05 rad/s",
        {"sensor.noise_pose_deg": 0.5, "sensor.noise_rate": 0.05, "sensor.noise_slope_deg": 0.5},
        {},
    ),
)
#: the fields of CASES whose value is a factor on the nominal one
RELATIVE = ("ring.mass", "initial.heading_rate")
FALL_TILT_DEG = 45.0


def fell(summary: dict) -> bool:
    """A closed loop's summary says the ring fell: |tilt| reached FALL_TILT_DEG or the plant
    itself failed."""
    return summary["max_abs_tilt_deg"] >= FALL_TILT_DEG or summary["plant_failure"] is not None


RMS_RATIO_GOAL = 2.0


def _plant_scenario(scenario, updates: dict):
    values = {}
    for key, value in updates.items():
        table, leaf = key.split(".")
        nominal = getattr(getattr(scenario, table), leaf)
        values[key] = nominal * value if key in RELATIVE else value
    return scenario.with_updates(values) if values else scenario


def run_robustness(
    scenario,
    references=("hold",),
    duration: float = 6.0,
    engine: str = "twin",
    progress=True,
    cases=CASES,
    prediction: str = "ring",
) -> list[dict]:
    """The closed loops of CASES for each reference on the discrete ring (``engine``), the
    controller predicting with ``prediction`` ("ring" or "patch"): rows of
    case, reference, RMS after 2 s (deg), its ratio to the nominal case's, max |tilt| (deg),
    min normal force (N) against N_min, sustained lift-off (s or None), the controller's model
    slope at the end (deg: the read slope under slope_start = "measured"), fell, within the
    goal."""
    from .loop import run_closed_loop

    nominal = scenario.with_engine(engine)
    base = nominal.mpc.updated({"model.mass_model": "angle", "prediction": prediction})
    rows, nominal_rms, ocps = [], {}, {}
    for name, plant_updates, settings_updates in cases:
        plant = _plant_scenario(nominal, plant_updates)
        settings = base.updated(settings_updates)
        # the controller knows the nominal ring and slope: one OCP per distinct settings, not
        # per case, so its warm-start NLP (10-30 s to build) is built once for all of them
        key = tuple(sorted(settings_updates.items()))
        if key not in ocps:
            ocps[key] = HeadingOCP(nominal, settings)
        ocp = ocps[key]
        for reference in references:
            controller = Controller(ocp)
            res = run_closed_loop(
                plant,
                reference,
                "discrete",
                settings=settings,
                duration=duration,
                progress=progress,
                controller=controller,
                label=f"{name} {reference}",
                uncontrolled=False,
            )
            s = res.summary
            rms = s["rms_heading_error_after_2s_deg"]
            if name == "nominal":
                nominal_rms[reference] = rms
            ratio = rms / nominal_rms[reference] if nominal_rms.get(reference) else math.nan
            down = fell(s)
            rows.append(
                {
                    "case": name,
                    "reference": reference,
                    "rms_heading_error_after_2s_deg": rms,
                    "ratio_to_nominal": ratio,
                    "max_abs_tilt_deg": s["max_abs_tilt_deg"],
                    "min_normal_force_N": s["min_normal_force_N"],
                    "n_min_N": s["n_min_N"],
                    "sustained_lift_off_s": s["sustained_lift_off_s"],
                    "slope_estimate_final_deg": s["slope_estimate_final_deg"],
                    "fell": down,
                    "goal_met": (not down) and ratio <= RMS_RATIO_GOAL,
                }
            )
    return rows


def robustness_table(rows: list[dict]) -> list[str]:
    """Markdown lines of the rows."""
    lines = [
        "| case | reference | RMS after 2 s (deg) | ratio to nominal | max abs tilt (deg) | "
        "min N (N) | contact lost ≥ 5 ms | model's slope at the end (deg) | fell | "
        "goal (no fall, ratio ≤ 2) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lost = (
            "never" if r["sustained_lift_off_s"] is None else f"{r['sustained_lift_off_s']:.2f} s"
        )
        lines.append(
            f"| {r['case']} | {r['reference']} | {r['rms_heading_error_after_2s_deg']:.2f} | "
            f"{r['ratio_to_nominal']:.2f} | {r['max_abs_tilt_deg']:.1f} | "
            f"{r['min_normal_force_N']:.1f} | {lost} | {r['slope_estimate_final_deg']:.1f} | "
            f"{'yes' if r['fell'] else 'no'} | "
            f"{'met' if r['goal_met'] else 'not met'} |"
        )
    return lines
