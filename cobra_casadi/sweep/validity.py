"""Where a reduced-order model holds: the verdict of each point of a compare sweep, VALIDITY.md.

Public entry points
-------------------
classify(row, tolerance_deg) -> str   a compare point's class (CLASSES).
classes(table, tolerance_deg)         every point's class, in point order.
write_validity(sweep, table, out, figures) -> Path   the sweep's one-page VALIDITY.md.
CLASSES, TOLERANCES_DEG

A point's *agreement time* is how long the ring's heading stays within the tolerance of the
prediction's (the cascade or the patch model: agreement_time_s).  A point *agrees* when that
is the whole run (until either model loses contact: there is none at an agreeing point) and the
input's heading effect (with minus without input, wobble-averaged over the last second) has the
same sign in both models.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..output import write_atomic
from .spec import Sweep

#: a compare point's verdict, in the order of the figures' legend
CLASSES = {
    "agrees": "agrees (heading within tolerance, effect of the same sign)",
    "heading": "heading differs by more than the tolerance",
    "sign": "the input's heading effect has the opposite sign",
    "both": "heading differs and the effect's sign is opposite",
    "contact_loss": "contact lost (the model's N <= 0 or ring lift-off)",
    "window_exceeded": "ring left its contact window (lies down)",
    "infeasible": "infeasible shape",
    "solver_failed": "solver failed",
}
#: the tolerances (deg) of VALIDITY.md's table
TOLERANCES_DEG = (1.0, 2.0, 5.0, 10.0)


def classify(row: dict, tolerance_deg: float) -> str:
    """The class (a CLASSES key) of one compare row (a dict of the table's columns)."""
    if row["status"] != "ok":
        return row["status"]
    heading_ok = row["heading_diff_max_deg"] <= tolerance_deg
    sign_ok = bool(row["heading_effect_sign_agree"])
    if heading_ok:
        return "agrees" if sign_ok else "sign"
    return "heading" if sign_ok else "both"


def classes(table, tolerance_deg: float) -> list[str]:
    """The class of every point of a compare table (pyarrow.Table), in point order."""
    rows = table.to_pylist()
    return [classify(r, tolerance_deg) for r in rows]


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _runs(values: list, keep: list[bool]) -> str:
    """The kept values as runs of neighbours: "5–12.5, 20" (values in axis order)."""
    parts, start, prev = [], None, None
    for v, k in zip(values, keep):
        if k and start is None:
            start = v
        if k:
            prev = v
        if not k and start is not None:
            parts.append(_fmt(start) if start == prev else f"{_fmt(start)}–{_fmt(prev)}")
            start = None
    if start is not None:
        parts.append(_fmt(start) if start == prev else f"{_fmt(start)}–{_fmt(prev)}")
    return ", ".join(parts) or "none"


def _point(sweep: Sweep, row: dict) -> str:
    return ", ".join(f"{f} = {_fmt(row[f])}" for f in sweep.fields)


def _ring_settings(sweep: Sweep) -> str:
    """The ring's engine and contact law (the base's; a swept [discrete] field is named)."""
    d = sweep.base.discrete
    common = (
        f"N = {d.elements} elements, k = {d.contact_stiffness:g} N/m, c = "
        f"{d.contact_damping:g} N·s/m, w = {d.transition_width:g} m, μ = {d.friction:g}, "
        f"v_c = {d.critical_velocity:g} m/s, r_s = {d.sphere_radius:g} m"
    )
    swept = [f for f in sweep.fields if f.startswith("discrete.")]
    if swept:
        common += f" (the base's; swept: {', '.join(swept)})"
    if sweep.model == "twin":
        return f"the engine-free twin (CVODES BDF, rtol {d.rtol:g}, atol {d.atol:g}); {common}"
    return f"the PyBullet ring (step {d.step:g} s, {d.iterations} iterations); {common}"


def write_validity(sweep: Sweep, table, out, figures=()) -> Path:
    """Write ``out``/VALIDITY.md: the region of agreement in numbers, for a compare sweep."""
    out = Path(out)
    tol = sweep.tolerance_deg
    rows = table.to_pylist()
    verdict = [classify(r, tol) for r in rows]
    n = len(rows)
    ok = [r for r, c in zip(rows, verdict) if c in ("agrees", "heading", "sign", "both")]
    agree = verdict.count("agrees")
    who = sweep.prediction
    lines = [
        f"# Where the {who} model holds: {sweep.name}",
        "",
        f"The {who} model (`{sweep.base.ring.mass_model}` mass model) against "
        f"{_ring_settings(sweep)}. Base scenario: slope {sweep.base.slope.angle_deg:g}°, spin "
        f"{sweep.base.initial.spin_rate:g} rad/s, input `{sweep.base.input.kind}` (b0 "
        f"{sweep.base.input.b0:g} m, amplitude {sweep.base.input.amplitude:g} m, t0 "
        f"{sweep.base.input.t0:g} s), {sweep.base.run.duration:g} s from the rings' common start.",
        "",
        f"**Agreement** at a point: the ring's heading within **{tol:g}°** of the {who} "
        "model's at every output time, and the input's heading effect (with minus without "
        "input, averaged over the last second) of the same sign in both.",
        "",
        "## Result",
        "",
        f"**{agree} of {n} points agree** ({100 * agree / max(n, 1):.0f} %).",
    ]
    grid2 = sweep.axes is not None and len(sweep.axes) == 2
    if grid2:
        a0, a1 = sweep.axes
        cell = {(r[a0.field], r[a1.field]): (r, c) for r, c in zip(rows, verdict)}
    if grid2 and ok:
        lines += [
            "",
            f"How long the heading stays within {tol:g}° (s), {a1.field} across, {a0.field} "
            "down (–: contact lost or no value):",
            "",
            f"| {a0.field} \\ {a1.field} | " + " | ".join(_fmt(v) for v in a1.values) + " |",
            "|---|" + "---|" * len(a1.values),
        ]
        for v0 in a0.values:
            vals = []
            for v1 in a1.values:
                r, c = cell[(v0, v1)]
                kept = c in ("agrees", "heading", "sign", "both")
                vals.append(f"{r['agreement_time_s']:.2f}" if kept else "–")
            lines.append(f"| {_fmt(v0)} | " + " | ".join(vals) + " |")
    if grid2 and agree:
        lines += ["", f"Region of agreement, {a1.field} at each {a0.field}:", ""]
        lines += [f"| {a0.field} | {a1.field} where the models agree |", "|---|---|"]
        for v0 in a0.values:
            keep = [cell[(v0, v1)][1] == "agrees" for v1 in a1.values]
            lines.append(f"| {_fmt(v0)} | {_runs(list(a1.values), keep)} |")
    elif agree:
        lines += ["", "Points that agree:", ""]
        lines += [f"- {_point(sweep, r)}" for r, c in zip(rows, verdict) if c == "agrees"]
    counts = ", ".join(f"{verdict.count(k)} {k}" for k in CLASSES if verdict.count(k))
    lines += ["", f"Verdicts: {counts}."]
    if ok:
        hmax = np.array([r["heading_diff_max_deg"] for r in ok])
        best, worst = ok[int(np.argmin(hmax))], ok[int(np.argmax(hmax))]
        sign = sum(bool(r["heading_effect_sign_agree"]) for r in ok)
        lateral = sum(bool(r["lateral_effect_sign_agree"]) for r in ok)
        speed = np.array([r["speed_diff_final_rel"] for r in ok])
        horizon = np.array([r["agreement_time_s"] for r in ok])
        longest = ok[int(np.argmax(horizon))]
        lines += [
            "",
            f"Over the {len(ok)} points where both models keep contact:",
            "",
            f"- largest heading difference |ring − {who}|: median {np.median(hmax):.2f}°, "
            f"smallest {hmax.min():.2f}° ({_point(sweep, best)}), largest {hmax.max():.2f}° "
            f"({_point(sweep, worst)});",
            f"- the ring's heading stays within {tol:g}° of the {who} model's for "
            f"{horizon.min():.2f} s at least, {np.median(horizon):.2f} s at the median, "
            f"{horizon.max():.2f} s at most ({_point(sweep, longest)});",
            f"- heading difference at the end: {min(r['heading_diff_final_deg'] for r in ok):+.2f}"
            f" to {max(r['heading_diff_final_deg'] for r in ok):+.2f}°; RMS median "
            f"{np.median([r['heading_diff_rms_deg'] for r in ok]):.2f}°;",
            f"- speed at the end, ring vs {who}: {100 * speed.min():+.1f} to "
            f"{100 * speed.max():+.1f} % (median {100 * np.median(speed):+.1f} %);",
            f"- the input's heading effect has the same sign at {sign} of {len(ok)} points, its "
            f"lateral effect (CoM y, with minus without) at {lateral}.",
        ]
    lines += [
        "",
        "## Heading tolerance",
        "",
        "| tolerance (deg) | heading within it | and the effect's sign agrees |",
        "|---|---|---|",
    ]
    for t in sorted({*TOLERANCES_DEG, tol}):
        within = [r for r in ok if r["heading_diff_max_deg"] <= t]
        both = sum(bool(r["heading_effect_sign_agree"]) for r in within)
        lines.append(f"| {t:g} | {len(within)} of {n} | {both} of {n} |")
    lost = [r for r, c in zip(rows, verdict) if c in ("contact_loss", "window_exceeded")]
    if lost:
        lines += ["", "## Where a model leaves the ground or its contact window", ""]
        lines += [f"- {_point(sweep, r)}: {r['reason']}" for r in lost]
    if figures:
        lines += ["", "## Figures", ""] + [f"- `{Path(p).name}`" for p in figures]
    lines += [
        "",
        "Columns of `results.csv`: docs/guide/sweeps.md (compare sweeps). Convergence of the "
        "ring's numbers: docs/guide/rings.md and docs/guide/validation.md.",
        "",
    ]
    path = out / "VALIDITY.md"
    write_atomic(path, lambda p: p.write_text("\n".join(lines)))
    return path
