"""REPORT.md of ``cobra validate``: the verdict, the tables and the comparison in words.

Public entry points: write_report(path, result, rows, marks, figures), FIGURES (file, caption),
fmt(value) (how the report and metrics.csv print a value).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..trajectory import Trajectory
from .metrics import FINAL_WINDOW, REFERENCE_MASS_MODEL, RING_LABELS, ring_tag, rings_of
from .runs import CONTINUUM_ELEMENTS, TALL_B


def fmt(v) -> str:
    """A metric value as report text: 4 significant digits, yes/no, or none."""
    if v is None:
        return "none"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


FIGURES = (
    (
        "snapshots.png",
        "Snapshots of both models during the input run (PyBullet TinyRenderer above, cascade "
        "model below)",
    ),
    ("animation.gif", "Both models side by side (input run)"),
    ("input.png", "The input: b(t) through the contact and a(t) = A(b)"),
    ("com_path.png", "CoM trajectories with and without input, both models"),
    ("heading.png", "Heading vs time"),
    ("tilt.png", "Tilt vs time"),
    ("speed.png", "CoM speed along the direction of travel"),
    ("normal_force.png", "Contact normal force"),
    ("engines.png", "The two rings on the paper's law: PyBullet and the engine-free twin"),
    ("patch.png", "The patch model and the cascade model against the rings (with input)"),
    (
        "convergence.png",
        "Convergence: PyBullet at its step and half of it, the twin at its tolerance and 1/100 of "
        "it",
    ),
    (
        "explain.png",
        "Why the rings and the cascade model part: the twin with point contacts and towards its "
        "continuum limit",
    ),
    ("contact.png", "The rings' patch: touching elements, pivot torque, actuator tracking"),
    ("box.png", "Box elements on the paper's law (their corners) against spheres"),
    ("tall.png", f"The tall shape (b held at {TALL_B} m, the pointed end down) on all models"),
)


def _table(L, header, rows):
    L += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    L += [
        "| " + " | ".join(fmt(v) if not isinstance(v, str) else v for v in row) + " |"
        for row in rows
    ]
    L.append("")


def _ring_line(traj: Trajectory) -> str:
    st = traj.stats
    if st.get("engine") == "twin":
        return (
            f"twin: {st['elements']} point masses, contact window {2 * st['window'] + 1} elements, "
            f"CVODES BDF rtol {st['rtol']:g}, atol {st['atol']:g}, {st['wall_per_sim_s']:.2f} s "
            "wall per simulated second"
        )
    return (
        f"PyBullet: {st['elements']} {st['collision_shape']} elements on {st['bodies']} welded "
        f"multibodies, step {st['time_step_s'] * 1e3:.3g} ms, {st['solver_iterations']} solver "
        f"iterations, contact '{st['contact']}', {st['wall_per_sim_s']:.2f} s wall per simulated "
        "second"
    )


def write_report(path, result: dict, rows: list[dict], marks, figures) -> None:
    """Write the validation report (Markdown): verdict, the threshold table ``rows``, the
    metrics of ``result`` and the ``figures``."""
    m = result["metrics"]
    pair, runs = result["pair"], result["runs"]
    rings = rings_of(runs)
    failed = [r for r in rows if not r["pass"]]
    L = [
        f"# Validation: the cascade model against the discrete ring ({pair['with_input'].name} / "
        f"{pair['without_input'].name})",
        "",
    ]
    L.append(
        "**All thresholds hold.**"
        if not failed
        else f"**{len(failed)} threshold(s) exceeded:** "
        + ", ".join(f"`{r['threshold']}`" for r in failed)
    )
    law = pair["with_input"].discrete
    L += [
        "",
        "Both rings run the paper's contact law (k = {:g} N/m, c = {:g} N s/m, w = {:g} m, mu = "
        "{:g}, v_c = {:g} m/s, contact spheres of {:g} m) from the same start.".format(
            *law.law[:2],
            law.transition_width,
            law.friction,
            law.critical_velocity,
            law.sphere_radius,
        ),
        "",
    ]
    L += [f"* {_ring_line(runs['with_input'][k])}" for k in rings]
    L += [
        "",
        "Thresholds compare the rings with the cascade model of the same mass distribution "
        f"(`{REFERENCE_MASS_MODEL}`), and the rings with each other; `arc` (the paper's ROM) is "
        "reported beside. How the rings are built: docs/guide/rings.md; what is measured and why "
        "each bound has its value: docs/guide/validation.md.",
        "",
    ]
    if marks:
        L += [
            "Contact loss (marked on every time plot): "
            + "; ".join(f"{label} at t = {t:.3f} s" for t, label in marks),
            "",
        ]
    L += ["## Thresholds (validation.toml)", ""]
    _table(
        L,
        ["threshold", "metric", "value", "bound", "pass", "why"],
        [
            (
                r["threshold"],
                f"`{r['metric']}`",
                r["value"],
                r["bound"],
                "not run" if r.get("not_run") else ("yes" if r["pass"] else "**NO**"),
                r["why"],
            )
            for r in rows
        ],
    )
    L += ["## What the rings and the cascade model agree on, and where they part", ""]
    L += [_explanation(m, rings), ""]
    L += [
        "## Agreement (ring minus the reduced-order model, common span before any contact loss)",
        "",
        "The cascade model in its two mass models, and the patch model (`cobra simulate --model "
        "patch`: the ring as a torus with its contact patch, on the rings' law, `angle` mass "
        "model; docs/guide/model.md).",
        "",
    ]
    table = []
    for role in ("with_input", "without_input"):
        for ring in rings:
            for mm in ("angle", "arc", "patch"):
                p = f"{role}.{ring_tag(ring, mm)}."
                table.append(
                    (
                        pair[role].name,
                        RING_LABELS[ring],
                        "patch" if mm == "patch" else f"cascade {mm}",
                        *(
                            m[p + k]
                            for k in (
                                "heading_rms_deg",
                                "heading_max_deg",
                                "heading_final_deg",
                                "tilt_rms_deg",
                                "com_deviation_final_rel",
                                "speed_final_rel",
                            )
                        ),
                    )
                )
    _table(
        L,
        [
            "run",
            "ring",
            "model",
            "heading RMS (deg)",
            "heading max (deg)",
            "heading at end (deg)",
            "tilt RMS (deg)",
            "CoM deviation at end / path",
            "speed at end (rel.)",
        ],
        table,
    )
    if len(rings) == 2:
        L += ["## The two engines (PyBullet minus twin)", ""]
        _table(
            L,
            [
                "run",
                "heading RMS (deg)",
                "heading max (deg)",
                "tilt RMS (deg)",
                "speed at end (rel.)",
            ],
            [
                (
                    pair[role].name,
                    *(
                        m[f"{role}.engines.{k}"]
                        for k in (
                            "heading_rms_deg",
                            "heading_max_deg",
                            "tilt_rms_deg",
                            "speed_final_rel",
                        )
                    ),
                )
                for role in ("with_input", "without_input")
            ],
        )
    L += ["## Convergence", ""]
    if "convergence.heading_max_deg" in m:
        L.append(
            f"* PyBullet at {m['convergence.time_step_s'] * 1e3:.3g} ms against half the step: "
            f"heading {m['convergence.heading_final_deg']:.3g} deg at the end, "
            f"{m['convergence.heading_max_deg']:.3g} deg at most; tilt "
            f"{m['convergence.tilt_max_deg']:.3g} deg at most; speed at the end "
            f"{100 * m['convergence.speed_final_rel']:.3g} %. The half step costs "
            f"{m['convergence.half_step_wall_per_sim_s']:.2f} s wall per simulated second."
        )
    if "twin_convergence.heading_max_deg" in m:
        L.append(
            f"* The twin at rtol {m['twin_convergence.rtol']:g} against 1/100 of it: heading "
            f"{m['twin_convergence.heading_max_deg']:.2g} deg at most, speed at the end "
            f"{100 * m['twin_convergence.speed_final_rel']:.2g} %."
        )
    L.append("")
    L += ["## The rings' patch and the normal force", ""]
    _table(
        L,
        [
            "run",
            "model",
            "min normal force (N)",
            "mean touching elements",
            "pivot torque RMS (N m)",
            "lift-off fraction",
            "worst tracking (mm)",
        ],
        [
            (
                pair[role].name,
                k,
                m[f"{role}.{k}.min_normal_force_N"],
                m.get(f"{role}.{k}.mean_contacts", "-"),
                m.get(f"{role}.{k}.pivot_torque_rms_Nm", "-"),
                m.get(f"{role}.{k}.lift_off_fraction", "-"),
                m.get(f"{role}.{k}.max_tracking_error_mm", "-"),
            )
            for role in ("with_input", "without_input")
            for k in ("arc", "angle", "patch", *rings)
        ],
    )
    L += [
        "## What the input changes (with input minus without; mean over the last "
        f"{FINAL_WINDOW:g} s and at the end)",
        "",
    ]
    _table(
        L,
        [
            "model",
            "heading, mean (deg)",
            "heading at end (deg)",
            "tilt, mean (deg)",
            "lateral CoM at end (m)",
        ],
        [
            (
                {
                    **RING_LABELS,
                    "patch": "patch model",
                    "twin_continuum": f"twin, continuum limit (N = {CONTINUUM_ELEMENTS})",
                }.get(k, f"cascade {k}"),
                *(
                    m[f"effect.{k}.{q}"]
                    for q in (
                        "heading_effect_mean_deg",
                        "heading_effect_final_deg",
                        "tilt_effect_mean_deg",
                        "lateral_effect_final_m",
                    )
                ),
            )
            for k in (
                "arc",
                "angle",
                "patch",
                *rings,
                *(
                    ["twin_continuum"]
                    if "effect.twin_continuum.heading_effect_mean_deg" in m
                    else []
                ),
            )
        ],
    )
    if "box.final_heading_deg" in m:
        L += [
            "## Box elements on the paper's law",
            "",
            "With the paper's bricks (2 cm x P/N x 1 cm, each of their 8 corners a contact point) "
            f"the PyBullet ring ends at {m['box.final_heading_deg']:+.2f} deg (spheres: "
            f"{runs['with_input']['discrete']['heading_deg'][-1]:+.2f} deg; cascade angle: "
            f"{runs['with_input']['angle']['heading_deg'][-1]:+.2f} deg); its heading spans "
            f"{m['box.heading_range_deg']:.2f} deg over the run and its tilt reaches "
            f"{m['box.max_abs_tilt_deg']:.1f} deg. "
            + (
                "The turn freezes: the 1 cm wide face resists leaning, so the gyroscopic turn "
                "never starts."
                if m["box.heading_range_deg"] < 3
                else "The turn does not freeze on the paper's law"
                + (
                    ": the ring falls. The corners' soft springs (k per corner) give the 1 cm face "
                    "little roll stiffness, so the ring tips onto the boxes' edges, whose many "
                    "sticking corners resist the turn that would right it (docs/guide/rings.md)."
                    if m["box.max_abs_tilt_deg"] > 45
                    else "."
                )
            ),
            "",
        ]
    if any(k.startswith("tall.") for k in m):
        L += [f"## The tall shape (b held at {TALL_B} m, the pointed end down)", ""]
        rows_t = [
            (
                "cascade angle",
                m["tall.cascade.min_normal_force_N"],
                "-",
                m.get("tall.cascade.contact_loss_time_s"),
                "-",
                "-",
            )
        ]
        for k in rings:
            rows_t.append(
                (
                    RING_LABELS[k],
                    m[f"tall.{k}.min_normal_force_N"],
                    m[f"tall.{k}.lift_off_fraction"],
                    m[f"tall.{k}.lift_off_time_s"],
                    m[f"tall.{k}.heading_rms_deg"],
                    m[f"tall.{k}.final_heading_deg"],
                )
            )
        _table(
            L,
            [
                "model",
                "min normal force (N; rings: 10 ms means)",
                "fraction of time without contact",
                "first loss of contact (s)",
                "heading RMS vs cascade (deg)",
                "heading at end (deg)",
            ],
            rows_t,
        )
        L += [
            "A ring that leaves the ground is physics, not an error: it is marked in tall.png.",
            "",
        ]
    L += ["## Figures", ""]
    for fname, caption in figures:
        L += [f"### {caption}", "", f"![{caption}]({fname})", ""]
    L += ["Numbers: metrics.csv / metrics.json; time series: <run>/trajectory.csv.", ""]
    Path(path).write_text("\n".join(L))


def _explanation(m: dict, rings) -> str:
    """The comparison in words, every number from this run."""
    out = []
    p = "with_input"
    if "twin" in rings:
        out.append(
            f"* **Heading.** The twin ends at {m[p + '.twin_angle.heading_final_deg'] + 0:+.2f} "
            f"deg from the cascade `angle` model (RMS {m[p + '.twin_angle.heading_rms_deg']:.2f} "
            f"deg). The rings' contact is a patch of {m[p + '.twin.mean_contacts']:.1f} loaded "
            "elements on average whose sticking friction resists the patch's rotation about the "
            f"normal (pivot torque RMS {m[p + '.twin.pivot_torque_rms_Nm']:.2f} N m); the cascade "
            "model's point contact has none."
        )
        if "explain.twin_point_contact.heading_rms_deg" in m:
            cascade_end = (
                m["explain.twin_continuum.final_heading_deg"]
                - m["explain.twin_continuum.heading_final_deg"]
            )
            out.append(
                "* With point contacts (r_s = 0, rolling on b like the cascade model) the twin's "
                "heading RMS from the cascade is "
                f"{m['explain.twin_point_contact.heading_rms_deg']:.2f} deg; towards its continuum "
                f"limit ({CONTINUUM_ELEMENTS} elements, k ∝ N³: a patch of one or two elements, no "
                f"pivot torque) it is {m['explain.twin_continuum.heading_rms_deg']:.2f} deg, and "
                f"it ends at {m['explain.twin_continuum.final_heading_deg']:+.2f} deg where the "
                f"cascade model ends at {cascade_end:+.2f} deg. So the cascade model is the rings' "
                "limit, and they part by the patch's pivot friction."
            )
        out.append(
            f"* **Speed.** The twin is {100 * m[p + '.twin_angle.speed_final_rel']:+.1f} % from "
            "the cascade at the end (point contacts: "
            f"{100 * m.get('explain.twin_point_contact.speed_final_rel', math.nan):+.1f} %, "
            "continuum limit: "
            f"{100 * m.get('explain.twin_continuum.speed_final_rel', math.nan):+.1f} %): the "
            "damped, several-element patch resists rolling; without spheres the ring is a polygon "
            "whose corners strike the damped contact, the spheres round it off."
        )
    if "discrete" in rings and "twin" in rings:
        out.append(
            "* **PyBullet against the twin** (same law, same start): heading RMS "
            f"{m[p + '.engines.heading_rms_deg']:.2f} deg, tilt RMS "
            f"{m[p + '.engines.tilt_rms_deg']:.2f} deg, speed at the end "
            f"{100 * m[p + '.engines.speed_final_rel']:+.1f} %. PyBullet's semi-implicit Euler "
            "loses the ellipse's spin at first order in the step even in free flight "
            "(docs/guide/rings.md), so its speed converges to the twin's only as the step goes to "
            "zero."
        )
    out.append(
        "* **The input's effect** on heading (mean over the last second) is "
        f"{m['effect.angle.heading_effect_mean_deg']:+.2f} deg in the cascade `angle` model"
        + "".join(
            f", {m[f'effect.{k}.heading_effect_mean_deg']:+.2f} deg on the "
            f"{'PyBullet ring' if k == 'discrete' else 'twin'}"
            for k in rings
        )
        + "; the lateral CoM shift at the end: "
        f"{m['effect.angle.lateral_effect_final_m']:+.3f} m (cascade)"
        + "".join(
            f", {m[f'effect.{k}.lateral_effect_final_m']:+.3f} m ({RING_LABELS[k]})" for k in rings
        )
        + "."
        + (
            " In the twin's continuum limit it is "
            f"{m['effect.twin_continuum.heading_effect_mean_deg']:+.2f} deg and "
            f"{m['effect.twin_continuum.lateral_effect_final_m']:+.3f} m: "
            + (
                "the cascade model's sign, so with the paper's patch the input's effect changes "
                "sign."
                if m["effect.sign_agree_twin_continuum_angle.lateral_effect_final_m"]
                else "the rings' sign."
            )
            if "effect.twin_continuum.heading_effect_mean_deg" in m
            else ""
        )
    )
    return "\n".join(out)
