"""Figures of a closed-loop run (cobra mpc): heading against its reference, tilt, shape, normal
force, solve time.

Public entry point: plot_result(result, out_dir, prefix="") -> the written paths (with the
uncontrolled plant's heading beside the controlled one where the run has it).
"""

from __future__ import annotations

import math
from pathlib import Path

from . import finish_axes, plt, save_figure


def plot_result(result, out_dir, prefix: str = "") -> list[Path]:
    """PNG figures with units: heading vs reference, tilt, b and a, normal force, solve time."""
    out_dir = Path(out_dir)
    c, st, s = result.columns, result.steps, result.settings
    summ = result.summary
    title = (
        f"{result.reference.text} on the {result.plant} plant ({summ.get('solver', s.solver.name)})"
    )
    paths = []

    def save(fig, ax, name, which="major"):
        finish_axes(ax, which)
        paths.append(save_figure(fig, out_dir / f"{prefix}{name}"))

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(c["t"], c["heading_deg"], label="heading")
    if result.uncontrolled is not None:
        free = result.uncontrolled
        ax.plot(free["t"], free["heading_deg"], color="0.55", lw=1, label="uncontrolled (b held)")
    ax.plot(c["t"], c["heading_ref_deg"], "k--", lw=1, label="reference")
    track_from = summ.get("track_from_s", 0.0)
    if track_from > 0:
        ax.axvspan(
            0.0, track_from, color="0.92", label=f"error not in the cost (t < {track_from:g} s)"
        )
    ax.set(xlabel="time t (s)", ylabel="heading (deg)", title=f"Heading: {title}")
    save(fig, ax, "heading.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(c["t"], c["tilt_deg"], label="tilt")
    for sign in (1, -1):
        ax.axhline(
            sign * s.limits.tilt_max_deg,
            color="r",
            ls=":",
            lw=1,
            label="bound" if sign > 0 else None,
        )
    ax.set(xlabel="time t (s)", ylabel="tilt (deg)", title="Tilt (positive: CoM left of contact)")
    save(fig, ax, "tilt.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(c["t"], c["b"], label="b (through the contact)")
    ax.plot(c["t"], c["a"], label="a = A(b) (along travel)")
    lo, hi = s.band(result.scenario.ring.perimeter)
    ax.axhline(lo, color="r", ls=":", lw=1, label="b band")
    ax.axhline(hi, color="r", ls=":", lw=1)
    ax.set(xlabel="time t (s)", ylabel="semi-axis (m)", title="Shape: semi-axes b(t) and a(t)")
    save(fig, ax, "shape.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(c["t"], c["normal_force"], label="normal force N")
    ax.axhline(summ["n_min_N"], color="r", ls=":", label=f"N_min = {summ['n_min_N']:.2f} N")
    ax.axhline(0, color="k", lw=0.8)
    ax.set(xlabel="time t (s)", ylabel="normal force (N)", title="Contact normal force")
    save(fig, ax, "normal_force.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ok = ~st["fallback"].astype(bool)
    ax.semilogy(st["t"][ok], st["solve_ms"][ok], ".", ms=3, label="solve")
    if (~ok).any():
        ax.semilogy(st["t"][~ok], st["solve_ms"][~ok], "rx", label="failed (previous plan applied)")
    ax.axhline(1e3 * result.settings.control_dt, color="k", ls="--", lw=1, label="control interval")
    ax.axhline(5.0, color="g", ls=":", lw=1, label="5 ms goal (median)")
    ax.set(
        xlabel="time t (s)", ylabel="solve time per step (ms)", title="Solver time per control step"
    )
    save(fig, ax, "solve_time.png", which="both")

    tau = summ.get("disturbance_tau_s", 0.0)
    if tau > 0:
        fig, ax = plt.subplots(figsize=(7, 4))
        d = st["disturbance"]
        for i, name in enumerate(("tilt θ̈", "heading ψ̈", "spin φ̈")):
            ax.plot(st["t"], d[:, i], label=name)
        ax.set(
            xlabel="time t (s)",
            ylabel="estimated model error (rad/s²)",
            title=f"Disturbance observer (τ = {tau:g} s)",
        )
        save(fig, ax, "disturbance.png")
    tau_slope = summ.get("slope_tau_s", 0.0)
    if tau_slope > 0:
        fig, ax = plt.subplots(figsize=(7, 4))
        model = summ["model_slope_deg"]
        ax.plot(st["t"], model + st["disturbance"][:, 3] * (180 / math.pi), label="estimate")
        ax.axhline(summ["plant_slope_deg"], color="k", ls="--", lw=1, label="plant's slope")
        ax.axhline(model, color="0.5", ls=":", lw=1, label="scenario's slope (the prior)")
        ax.set(
            xlabel="time t (s)",
            ylabel="slope α (deg)",
            title=f"Slope estimate of the controller's model (τ = {tau_slope:g} s)",
        )
        save(fig, ax, "slope.png")
    return paths
