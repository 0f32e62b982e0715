"""Figures of a sweep: heat maps of the input's heading effect (hatched where contact is lost)
and line plots for one swept parameter.

Public entry points
-------------------
plot_sweep(sweep, table, out) -> the written paths of an effect sweep (compare: figures.validity).
heat_grid, hatch_cells, set_axes, fixed_title, varying_axes, STATUS_PATCHES   the heat maps'
parts, shared with figures.validity.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from ..output import write_atomic
from ..sweep.spec import Axis, Sweep
from ..sweep.table import suffix
from . import plt

LABELS = {
    "ring.perimeter": "perimeter P0 (m)",
    "ring.mass": "mass m (kg)",
    "ring.mass_model": "mass model",
    "slope.angle_deg": "slope angle (deg)",
    "initial.heading_deg": "initial heading (deg)",
    "initial.tilt_deg": "initial tilt (deg)",
    "initial.spin_rate": "spin rate (rad/s)",
    "initial.heading_rate": "initial heading rate (rad/s)",
    "initial.tilt_rate": "initial tilt rate (rad/s)",
    "input.kind": "input kind",
    "input.b0": "b0 (m)",
    "input.amplitude": "input amplitude b' (m)",
    "input.t0": "input time t0 (s)",
    "input.sharpness": "input sharpness (1/s)",
    "run.duration": "duration (s)",
    "run.output_dt": "output step (s)",
    "run.rtol": "rtol",
    "run.atol": "atol",
    "run.on_contact_loss": "on contact loss",
}


def _coords(values, log: bool):
    """Sorted unique values -> (positions, cell edges, tick labels or None)."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        pos = np.array(sorted(values), dtype=float)
        if pos.size == 1:
            w = abs(pos[0]) * 0.1 or 0.5
            return (
                pos,
                (
                    np.array([pos[0] / 1.5, pos[0] * 1.5])
                    if log
                    else np.array([pos[0] - w, pos[0] + w])
                ),
                None,
            )
        if log:
            mid = np.sqrt(pos[1:] * pos[:-1])
            edges = np.concatenate([[pos[0] ** 2 / mid[0]], mid, [pos[-1] ** 2 / mid[-1]]])
        else:
            mid = 0.5 * (pos[1:] + pos[:-1])
            edges = np.concatenate([[2 * pos[0] - mid[0]], mid, [2 * pos[-1] - mid[-1]]])
        return pos, edges, None
    labels = sorted(values, key=str)
    return np.arange(len(labels), dtype=float), np.arange(len(labels) + 1) - 0.5, labels


def _plain_log_ticks(axis) -> None:
    """Log axis ticks at 1, 2, 5 x 10^k, labelled as plain numbers."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _legend_handles(sweep: Sweep, hatched_only: bool = False):
    from matplotlib.patches import Patch

    ring = sweep.model not in ("cascade", "patch")
    handles = [
        Patch(
            facecolor="none",
            edgecolor="k",
            hatch="///",
            label="ring lifted off" if ring else "contact lost (N <= 0)",
        ),
        Patch(facecolor="0.8", edgecolor="0.4", hatch="xx", label="infeasible shape"),
    ]
    if ring:
        handles.insert(
            1,
            Patch(facecolor="none", edgecolor="0.2", hatch="\\\\\\", label="ring left its window"),
        )
    if not hatched_only:
        handles.append(Patch(facecolor="0.5", edgecolor="k", label="solver failed / no value"))
    return handles


#: how a cell of each status is drawn over a heat map (None: drawn by its value)
STATUS_PATCHES = {
    "contact_loss": dict(fill=False, hatch="///", edgecolor="k", lw=0),
    "window_exceeded": dict(fill=False, hatch="\\\\\\", edgecolor="0.2", lw=0),
    "infeasible": dict(facecolor="0.8", hatch="xx", edgecolor="0.4", lw=0),
}


def heat_grid(rows: dict, ax_x: Axis, ax_y: Axis, fixed: dict, column: str):
    """The cells of a heat map of ``column`` over ``ax_x`` × ``ax_y`` (other axes at ``fixed``):
    (Z, status, (x edges, x labels), (y edges, y labels)); Z is NaN where there is no value."""
    xs, xe, xl = _coords(ax_x.values, ax_x.log)
    ys, ye, yl = _coords(ax_y.values, ax_y.log)
    xkey = sorted(ax_x.values, key=(str if xl else float))
    ykey = sorted(ax_y.values, key=(str if yl else float))
    Z = np.full((len(ys), len(xs)), np.nan)
    status = np.full((len(ys), len(xs)), "", dtype=object)
    sel = [i for i in range(len(rows["point"])) if all(rows[f][i] == v for f, v in fixed.items())]
    for i in sel:
        c, r = xkey.index(rows[ax_x.field][i]), ykey.index(rows[ax_y.field][i])
        v = rows[column][i]
        Z[r, c] = np.nan if v is None else float(v)
        status[r, c] = rows["status"][i]
    return Z, status, (xe, xl), (ye, yl)


def hatch_cells(ax, status, x, y) -> None:
    """Hatch the cells whose status has a STATUS_PATCHES entry."""
    from matplotlib.patches import Rectangle

    (xe, _), (ye, _) = x, y
    for r in range(status.shape[0]):
        for c in range(status.shape[1]):
            kw = STATUS_PATCHES.get(status[r, c])
            if kw:
                ax.add_patch(Rectangle((xe[c], ye[r]), xe[c + 1] - xe[c], ye[r + 1] - ye[r], **kw))


def set_axes(ax, ax_x: Axis, ax_y: Axis, x, y) -> None:
    """Scales, ticks, labels and limits of a heat map."""
    (xe, xl), (ye, yl) = x, y
    for axis, a, labels, setter in (
        (ax.xaxis, ax_x, xl, ax.set_xscale),
        (ax.yaxis, ax_y, yl, ax.set_yscale),
    ):
        if a.log:
            setter("log")
            _plain_log_ticks(axis)
        if labels:
            axis.set_ticks(np.arange(len(labels)), labels)
    ax.set(
        xlabel=LABELS.get(ax_x.field, ax_x.field),
        ylabel=LABELS.get(ax_y.field, ax_y.field),
        xlim=(xe[0], xe[-1]),
        ylim=(ye[0], ye[-1]),
    )


def fixed_title(fixed: dict) -> str:
    """ "field = value, ..." for the axes held fixed in a heat map."""
    return ", ".join(
        f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in fixed.items()
    )


def _heatmap(sweep: Sweep, rows: dict, ax_x: Axis, ax_y: Axis, fixed: dict, path: Path) -> None:
    from matplotlib.colors import TwoSlopeNorm

    Z, status, x, y = heat_grid(rows, ax_x, ax_y, fixed, "heading_effect_deg")
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    ax.set_facecolor("0.5")
    vmax = np.nanmax(np.abs(Z)) if np.isfinite(Z).any() else 1.0
    vmax = vmax or 1.0
    mesh = ax.pcolormesh(
        x[0], y[0], np.ma.masked_invalid(Z), cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -vmax, vmax)
    )
    fig.colorbar(mesh, ax=ax, label="heading effect at the end (deg): with input - without")
    hatch_cells(ax, status, x, y)
    set_axes(ax, ax_x, ax_y, x, y)
    title = f"{sweep.name}: heading effect of the input"
    if fixed:
        title += "\n" + fixed_title(fixed)
    ax.set_title(title, fontsize=10)
    ax.legend(
        handles=_legend_handles(sweep),
        fontsize=7,
        loc="upper left",
        bbox_to_anchor=(0, -0.12),
        ncol=3,
        frameon=False,
    )
    fig.tight_layout()
    write_atomic(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def _lineplot(sweep: Sweep, rows: dict, axis: Axis, path: Path) -> None:

    xs, edges, labels = _coords(axis.values, axis.log)
    key = sorted(axis.values, key=(str if labels else float))
    order = sorted(range(len(rows["point"])), key=lambda i: key.index(rows[axis.field][i]))
    x = xs[[key.index(rows[axis.field][i]) for i in order]]

    def col(name):
        return np.array(
            [np.nan if rows[name][i] is None else rows[name][i] for i in order], dtype=float
        )

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    a1.plot(
        x, col("heading_effect_deg"), "o-", label=f"at the end (t = {sweep.base.run.duration:g} s)"
    )
    for t in sweep.times:
        a1.plot(x, col(f"heading_effect_deg{suffix(t)}"), ".--", lw=1, label=f"at t = {t:g} s")
    a1.axhline(0, color="k", lw=0.8)
    a1.set(
        ylabel="heading effect (deg)\nwith input - without",
        title=f"{sweep.name}: heading effect of the input",
    )
    a2.plot(x, col("min_normal_force_N"), "o-", label="with input")
    a2.plot(x, col("baseline_min_normal_force_N"), ".--", lw=1, label="without input")
    a2.axhline(0, color="k", lw=0.8)
    a2.set(ylabel="minimum normal force (N)", xlabel=LABELS.get(axis.field, axis.field))
    for i in order:
        kw = STATUS_PATCHES.get(rows["status"][i])
        if kw:
            c = key.index(rows[axis.field][i])
            for a in (a1, a2):
                a.axvspan(edges[c], edges[c + 1], **kw)
    for a in (a1, a2):
        a.grid(alpha=0.3)
        if axis.log:
            a.set_xscale("log")
            _plain_log_ticks(a.xaxis)
    if labels:
        a2.set_xticks(np.arange(len(labels)), labels)
    a1.legend(fontsize=8)
    a2.legend(
        handles=a2.get_legend_handles_labels()[0] + _legend_handles(sweep, hatched_only=True),
        fontsize=7,
    )
    fig.tight_layout()
    write_atomic(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def varying_axes(sweep: Sweep) -> list[Axis]:
    """The sweep's axes (a grid's, or those of explicit points) with more than one value."""
    if sweep.axes is not None:
        return [a for a in sweep.axes if len(a.values) > 1]
    out = []
    for j, f in enumerate(sweep.fields):
        vals = tuple(dict.fromkeys(p[j] for p in sweep.explicit))
        if len(vals) > 1:
            out.append(Axis(f, vals))
    return out


def plot_sweep(sweep: Sweep, table, out) -> list[Path]:
    """PNG figures in ``out`` of an effect sweep (a compare sweep's: figures.validity's
    plot_compare): for a grid, a heat map of the heading effect for every pair of axes (the other
    axes at their middle value), hatched where contact was lost, or line plots when one axis
    varies; for explicit points, the line plot of a single varying field."""
    out = Path(out)
    rows = table.to_pydict()
    axes = varying_axes(sweep)
    paths = []
    if len(axes) == 1:
        p = out / f"heading_effect_vs_{axes[0].field}.png"
        _lineplot(sweep, rows, axes[0], p)
        paths.append(p)
    elif sweep.axes is not None:
        for ax_x, ax_y in itertools.combinations(axes, 2):
            fixed = {
                a.field: a.values[(len(a.values) - 1) // 2] for a in axes if a not in (ax_x, ax_y)
            }
            p = out / f"heading_effect_{ax_y.field}_vs_{ax_x.field}.png"
            _heatmap(sweep, rows, ax_x, ax_y, fixed, p)
            paths.append(p)
    return paths


# --- the command --------------------------------------------------------------------------------
