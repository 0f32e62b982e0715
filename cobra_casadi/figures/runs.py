"""PNG figures of trajectories, labelled with units.

Public entry point: plot_runs(runs, out_dir, marks=()) where ``runs`` is a list of
(label, columns) pairs (columns: dict of arrays named as trajectory.csv) and ``marks`` a list of
(time, label) drawn as vertical lines (e.g. contact loss).  Returns the written paths.
"""

from __future__ import annotations

from pathlib import Path

from . import finish_axes, plt, save_figure

FIGURES = {
    "heading.png": (
        "t",
        "heading_deg",
        "time t (s)",
        "heading (deg)",
        "Heading (0 = straight down the slope)",
    ),
    "tilt.png": (
        "t",
        "tilt_deg",
        "time t (s)",
        "tilt (deg)",
        "Tilt (positive: CoM left of contact)",
    ),
    "speed.png": (
        "t",
        "speed",
        "time t (s)",
        "CoM speed along travel (m/s)",
        "CoM speed along the direction of travel",
    ),
    "normal_force.png": (
        "t",
        "normal_force",
        "time t (s)",
        "normal force N (N)",
        "Contact normal force",
    ),
}


def _marks(ax, marks):
    for t, label in marks:
        ax.axvline(t, color="red", ls=":", lw=1.2)
        ax.annotate(
            label,
            (t, 0.98),
            xycoords=("data", "axes fraction"),
            rotation=90,
            va="top",
            ha="right",
            fontsize=7,
            color="red",
        )


def plot_runs(runs, out_dir, marks=(), prefix: str = "") -> list[Path]:
    """Overlay the ``(label, columns)`` pairs ``runs`` on the standard trajectory figures.

    ``marks`` are vertical event lines; returns the written PNG paths in ``out_dir``."""
    out_dir = Path(out_dir)
    paths = []
    for fname, (xk, yk, xl, yl, title) in FIGURES.items():
        fig, ax = plt.subplots(figsize=(7, 4))
        for label, c in runs:
            if yk in c:
                ax.plot(c[xk], c[yk], label=label)
        if yk == "normal_force":
            ax.axhline(0, color="k", lw=0.8)
        _marks(ax, marks)
        ax.set(xlabel=xl, ylabel=yl, title=title)
        finish_axes(ax)
        paths.append(save_figure(fig, out_dir / f"{prefix}{fname}"))
    # CoM path in the plane: x down the slope, y across it.
    fig, ax = plt.subplots(figsize=(7, 5))
    for label, c in runs:
        ax.plot(c["com_x"], c["com_y"], label=label)
    ax.set(
        xlabel="x, down the slope (m)",
        ylabel="y, across the slope (m)",
        title="CoM path in the plane",
    )
    ax.set_aspect("equal", adjustable="datalim")
    finish_axes(ax)
    paths.append(save_figure(fig, out_dir / f"{prefix}com_path.png"))
    # The input: b(t) and a(t).
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, c in runs:
        ax.plot(c["t"], c["b"], label=f"b, {label}")
        ax.plot(c["t"], c["a"], ls="--", label=f"a, {label}")
    _marks(ax, marks)
    ax.set(
        xlabel="time t (s)",
        ylabel="semi-axis (m)",
        title="Shape input: b(t) through the contact, a(t) = A(b)",
    )
    finish_axes(ax)
    paths.append(save_figure(fig, out_dir / f"{prefix}input.png"))
    return paths
