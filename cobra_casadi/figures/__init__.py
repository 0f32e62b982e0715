"""Every figure of the project: PNGs with labelled axes and units, one module per kind.

Public entry points
-------------------
finish_axes(ax), save_figure(fig, path), plt   the grid, legend and file settings all share.
figures.runs        plot_runs(runs, out_dir, marks): heading, tilt, speed, normal force, CoM
                    path, input, for trajectories.
figures.ring        the discrete ring beside the cascade model: draw_cascade, snapshot_figure,
                    animation_gif, comparison_figure (cobra validate).
figures.control     plot_result(result, out_dir): a closed-loop run (cobra mpc).
figures.sweep       plot_sweep(sweep, table, out): an effect sweep's heat maps and line plots.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["finish_axes", "plt", "save_figure"]


def finish_axes(ax, which: str = "major") -> None:
    """Light grid (on ``which`` ticks) and a small legend."""
    ax.grid(alpha=0.3, which=which)
    ax.legend(fontsize=8)


def save_figure(fig, path, dpi: int = 110) -> Path:
    """Lay out, write as PNG and close ``fig``."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)
