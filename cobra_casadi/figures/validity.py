"""Figures of a compare sweep: where the cascade (or the patch) model agrees with the ring.

Public entry point: plot_compare(sweep, rows, out) -> the written paths; PANELS (the difference
maps drawn) and CLASS_COLOURS (a verdict's colour).

For every pair of axes (the others at their middle value): ``validity_<y>_vs_<x>.png``, the
verdict of each point (sweep.validity.classify), its largest heading difference and agreement
time written in the cell; ``compare_<y>_vs_<x>.png``, heat maps of the differences (heading at
the end, largest, RMS, the agreement time, tilt RMS, CoM deviation relative to the path, speed
at the end, the no-input heading difference); ``effects_<y>_vs_<x>.png``, the input's heading
effect in each model on one colour scale.  Contact loss (either model) is hatched on every map.
One varying axis: line plots.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from ..output import write_atomic
from ..sweep.spec import Axis, Sweep
from ..sweep.validity import CLASSES, classify
from . import plt
from .sweep import LABELS, fixed_title, hatch_cells, heat_grid, set_axes, varying_axes

#: the difference maps: column, colour-bar label, diverging (centred on 0), scale
PANELS = (
    ("heading_diff_final_deg", "heading at the end, ring − {who} (deg)", True, 1.0),
    ("heading_diff_max_deg", "largest |heading difference| (deg)", False, 1.0),
    ("heading_diff_rms_deg", "heading RMS difference (deg)", False, 1.0),
    ("agreement_time_s", "heading within tolerance until (s)", False, 1.0),
    ("tilt_diff_rms_deg", "tilt RMS difference (deg)", False, 1.0),
    ("com_deviation_final_rel", "CoM deviation at the end / path length (%)", False, 100.0),
    ("speed_diff_final_rel", "speed at the end, ring vs {who} (%)", True, 100.0),
    (
        "baseline_heading_diff_final_deg",
        "no input: heading at the end, ring − {who} (deg)",
        True,
        1.0,
    ),
)
CLASS_COLOURS = {
    "agrees": "#4daf4a",
    "heading": "#ff7f00",
    "sign": "#984ea3",
    "both": "#e41a1c",
    "contact_loss": "white",
    "window_exceeded": "0.75",
    "infeasible": "0.85",
    "solver_failed": "0.4",
}


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    write_atomic(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
    return path


def _map(fig, ax, rows, ax_x, ax_y, fixed, column, label, diverging, scale, vmax=None):
    from matplotlib.colors import Normalize, TwoSlopeNorm

    Z, status, x, y = heat_grid(rows, ax_x, ax_y, fixed, column)
    Z = Z * scale
    ax.set_facecolor("0.5")
    finite = np.isfinite(Z).any()
    if diverging:
        v = vmax if vmax is not None else (np.nanmax(np.abs(Z)) if finite else 1.0) or 1.0
        norm, cmap = TwoSlopeNorm(0.0, -v, v), "RdBu_r"
    else:
        top = (np.nanmax(Z) if finite else 1.0) or 1.0
        norm, cmap = Normalize(0.0, top), "viridis"
    mesh = ax.pcolormesh(x[0], y[0], np.ma.masked_invalid(Z), cmap=cmap, norm=norm)
    fig.colorbar(mesh, ax=ax, label=label)
    hatch_cells(ax, status, x, y)
    set_axes(ax, ax_x, ax_y, x, y)


def _validity_map(sweep, rows, ax_x, ax_y, fixed, path) -> Path:
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    n = len(rows["point"])
    verdict = [classify({k: rows[k][i] for k in rows}, sweep.tolerance_deg) for i in range(n)]
    keys = list(CLASSES)
    coded = {**rows, "_class": [keys.index(v) for v in verdict]}
    Z, status, x, y = heat_grid(coded, ax_x, ax_y, fixed, "_class")
    H, *_ = heat_grid(rows, ax_x, ax_y, fixed, "heading_diff_max_deg")
    T, *_ = heat_grid(rows, ax_x, ax_y, fixed, "agreement_time_s")
    fig, ax = plt.subplots(figsize=(8.0, 6.0))
    cmap = ListedColormap([CLASS_COLOURS[k] for k in keys])
    ax.pcolormesh(x[0], y[0], np.ma.masked_invalid(Z), cmap=cmap, vmin=-0.5, vmax=len(keys) - 0.5)
    hatch_cells(ax, status, x, y)
    xc, yc = 0.5 * (x[0][1:] + x[0][:-1]), 0.5 * (y[0][1:] + y[0][:-1])
    if ax_x.log:
        xc = np.sqrt(x[0][1:] * x[0][:-1])
    if ax_y.log:
        yc = np.sqrt(y[0][1:] * y[0][:-1])
    for r in range(H.shape[0]):
        for c in range(H.shape[1]):
            if np.isfinite(H[r, c]):
                text = f"{H[r, c]:.1f}°\n{T[r, c]:.2f} s"
                ax.text(xc[c], yc[r], text, ha="center", va="center", fontsize=6)
    set_axes(ax, ax_x, ax_y, x, y)
    title = (
        f"{sweep.name}: {sweep.prediction} model vs {sweep.model} ring, "
        f"tolerance {sweep.tolerance_deg:g}°"
        "\n(cell: largest |heading difference|; time the heading stays within the tolerance)"
    )
    if fixed:
        title += "\n" + fixed_title(fixed)
    ax.set_title(title, fontsize=10)
    present = [k for k in keys if k in verdict]
    handles = [
        Patch(
            facecolor=CLASS_COLOURS[k],
            edgecolor="k",
            hatch={"contact_loss": "///", "window_exceeded": "\\\\\\"}.get(k),
            label=CLASSES[k],
        )
        for k in present
    ]
    ax.legend(
        handles=handles,
        fontsize=7,
        loc="upper left",
        bbox_to_anchor=(0, -0.12),
        ncol=2,
        frameon=False,
    )
    return _save(fig, path)


def _compare_maps(sweep, rows, ax_x, ax_y, fixed, path) -> Path:
    fig, axs = plt.subplots(2, 4, figsize=(21, 9))
    for ax, (column, label, diverging, scale) in zip(axs.flat, PANELS):
        label = label.format(who=sweep.prediction)
        _map(fig, ax, rows, ax_x, ax_y, fixed, column, label, diverging, scale)
    title = (
        f"{sweep.name}: {sweep.model} ring minus {sweep.prediction} model (hatched: contact lost)"
    )
    if fixed:
        title += "; " + fixed_title(fixed)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def _effect_maps(sweep, rows, ax_x, ax_y, fixed, path) -> Path:
    fig, axs = plt.subplots(1, 2, figsize=(13, 5.2))
    model = f"{sweep.prediction}_heading_effect_deg"
    both = [v for c in (model, "ring_heading_effect_deg") for v in rows[c] if v is not None]
    vmax = (max(abs(v) for v in both) if both else 1.0) or 1.0
    for ax, who, column in zip(
        axs, (sweep.prediction, sweep.model), (model, "ring_heading_effect_deg")
    ):
        _map(
            fig,
            ax,
            rows,
            ax_x,
            ax_y,
            fixed,
            column,
            f"{who}: heading effect (deg), with input − without",
            True,
            1.0,
            vmax,
        )
        ax.set_title(f"{who}", fontsize=10)
    title = f"{sweep.name}: the input's heading effect (mean over the last second)"
    if fixed:
        title += "; " + fixed_title(fixed)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def _compare_lines(sweep, rows, axis: Axis, path) -> Path:
    order = sorted(range(len(rows["point"])), key=lambda i: rows[axis.field][i])
    x = [rows[axis.field][i] for i in order]

    def col(name, scale=1.0):
        return np.array([np.nan if rows[name][i] is None else scale * rows[name][i] for i in order])

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7.5, 9), sharex=True)
    a1.plot(x, col("heading_diff_max_deg"), "o-", label="largest |difference|")
    a1.plot(x, col("heading_diff_rms_deg"), "s--", label="RMS")
    a1.plot(x, col("heading_diff_final_deg"), ".:", label="at the end")
    a1.axhline(sweep.tolerance_deg, color="g", lw=1, label=f"tolerance {sweep.tolerance_deg:g}°")
    a1.set(
        ylabel=f"heading, ring − {sweep.prediction} (deg)",
        title=f"{sweep.name}: {sweep.model} ring vs {sweep.prediction} model",
    )
    a2.plot(x, col(f"{sweep.prediction}_heading_effect_deg"), "o-", label=sweep.prediction)
    a2.plot(x, col("ring_heading_effect_deg"), "s--", label=sweep.model)
    a2.axhline(0, color="k", lw=0.8)
    a2.set(ylabel="input's heading effect (deg)")
    a3.plot(x, col("speed_diff_final_rel", 100), "o-", label="speed at the end (%)")
    a3.plot(x, col("com_deviation_final_rel", 100), "s--", label="CoM deviation / path (%)")
    a3.set(ylabel="%", xlabel=LABELS.get(axis.field, axis.field))
    for i in order:
        if rows["status"][i] in ("contact_loss", "window_exceeded"):
            for a in (a1, a2, a3):
                a.axvline(rows[axis.field][i], color="k", lw=6, alpha=0.15)
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
        if axis.log:
            a.set_xscale("log")
    return _save(fig, path)


def plot_compare(sweep: Sweep, rows: dict, out) -> list[Path]:
    """The compare sweep's PNGs in ``out`` (module docstring); ``rows``: the table as columns."""
    out = Path(out)
    axes = varying_axes(sweep)
    if len(axes) == 1:
        return [_compare_lines(sweep, rows, axes[0], out / f"compare_vs_{axes[0].field}.png")]
    paths = []
    if sweep.axes is None:
        return paths
    for ax_x, ax_y in itertools.combinations(axes, 2):
        fixed = {a.field: a.values[(len(a.values) - 1) // 2] for a in axes if a not in (ax_x, ax_y)}
        tag = f"{ax_y.field}_vs_{ax_x.field}"
        paths.append(_validity_map(sweep, rows, ax_x, ax_y, fixed, out / f"validity_{tag}.png"))
        paths.append(_compare_maps(sweep, rows, ax_x, ax_y, fixed, out / f"compare_{tag}.png"))
        paths.append(_effect_maps(sweep, rows, ax_x, ax_y, fixed, out / f"effects_{tag}.png"))
    return paths
