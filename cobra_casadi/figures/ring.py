"""Figures of the discrete ring beside the cascade model (cobra validate).

Public entry points
-------------------
draw_cascade(ax, columns, k)      the cascade ring in 3D at sample k: the ellipse fixed in G, eight
                                  material points spun through it, the contact and the CoM path.
snapshot_figure(path, cascade, frames), animation_gif(path, cascade, frames)
                                  PyBullet's TinyRenderer frames beside the cascade drawing.
steered_gif(path, steered, uncontrolled, title)
                                  a controlled run beside the uncontrolled one, both drawn from
                                  their sampled state (cobra mpc on the discrete ring).
comparison_figure(path, runs, title, quantities, marks)   one panel per quantity, one line a run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import ellipse_radius, gimbal
from . import finish_axes, plt, save_figure

SNAPSHOT_TIMES = (0.0, 1.0, 2.0, 2.5, 3.0, 4.0)
GIF_DT = 0.1  # s between GIF frames


def draw_cascade(ax, columns: dict, k: int, title: str = "") -> None:
    """Matplotlib 3D drawing of the cascade ring at sample k: the ellipse fixed in G, eight
    material points spun through it by φ, the contact point and the CoM path so far (plane frame
    C)."""
    theta, psi, phi = columns["theta"][k], columns["psi"][k], columns["phi"][k]
    a, b = columns["a"][k], columns["b"][k]
    G = gimbal(theta, psi)
    pc = np.array([columns["pc_x"][k], columns["pc_y"][k], 0.0])
    com = pc + b * G[:, 1]
    s = np.linspace(0, 2 * np.pi, 121)
    ring = com[:, None] + G[:, :1] * (a * np.cos(s)) + G[:, 1:2] * (b * np.sin(s))
    marks = 2 * np.pi * np.arange(8) / 8 + phi
    r = ellipse_radius(marks, a, b)[0]
    pts = com[:, None] + G[:, :1] * (r * np.cos(marks)) + G[:, 1:2] * (r * np.sin(marks))
    half = 0.45
    gx, gy = np.meshgrid(com[0] + np.array([-half, half]), com[1] + np.array([-half, half]))
    ax.plot_surface(gx, gy, np.zeros_like(gx), color=(0.82, 0.85, 0.8), alpha=0.5, shade=False)
    path = slice(0, k + 1)
    ax.plot(columns["com_x"][path], columns["com_y"][path], np.zeros(k + 1), color="0.4", lw=0.8)
    ax.plot(*ring, color=(0.15, 0.35, 0.8), lw=2.5)
    ax.scatter(*pts, color=(0.9, 0.5, 0.1), s=12, depthshade=False)
    ax.plot([com[0], pc[0]], [com[1], pc[1]], [com[2], 0.0], color="k", lw=0.8, ls="--")
    ax.scatter([pc[0]], [pc[1]], [0.0], color="red", s=10)
    ax.set_xlim(com[0] - half, com[0] + half)
    ax.set_ylim(com[1] - half, com[1] + half)
    ax.set_zlim(0, 2 * half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=22, azim=np.degrees(psi) + 35)  # behind-left of the direction of travel
    ax.set_xlabel("x (m)", fontsize=7, labelpad=-6)
    ax.set_ylabel("y (m)", fontsize=7, labelpad=-6)
    ax.set_zlabel("z (m)", fontsize=7, labelpad=-6)
    ax.tick_params(labelsize=5, pad=-2)
    if title:
        ax.set_title(title, fontsize=8)


def _index(columns: dict, t: float) -> int:
    return int(np.argmin(np.abs(columns["t"] - t)))


def snapshot_figure(path, cascade, frames: dict, times=SNAPSHOT_TIMES) -> Path:
    """Both models side by side at several times: TinyRenderer (top), cascade in 3D (bottom)."""
    times = [t for t in times if t <= cascade.t[-1] + 1e-9]
    fig = plt.figure(figsize=(2.6 * len(times), 5.4))
    for j, t in enumerate(times):
        ax = fig.add_subplot(2, len(times), j + 1)
        key = min(frames, key=lambda f: abs(f - t)) if frames else None
        if key is not None:
            ax.imshow(frames[key])
        ax.set_axis_off()
        ax.set_title(f"discrete ring, t = {t:.1f} s", fontsize=8)
        ax3 = fig.add_subplot(2, len(times), len(times) + j + 1, projection="3d")
        draw_cascade(
            ax3,
            cascade.columns,
            _index(cascade.columns, t),
            f"cascade ({cascade.scenario.ring.mass_model}), t = {t:.1f} s",
        )
    fig.suptitle(
        f"{cascade.scenario.name}: PyBullet discrete ring (top) and cascade model (bottom)",
        fontsize=10,
    )
    return save_figure(fig, path, dpi=100)


def animation_gif(path, cascade, frames: dict) -> Path:
    """Animated GIF: the discrete ring (TinyRenderer) beside the cascade model, every GIF_DT s."""
    import imageio.v2 as imageio

    images = []
    fig = plt.figure(figsize=(4.0, 3.0), dpi=100)
    for t in sorted(frames):
        if t > cascade.t[-1] + 1e-9:
            break
        fig.clf()
        ax = fig.add_subplot(projection="3d")
        draw_cascade(ax, cascade.columns, _index(cascade.columns, t), f"cascade, t = {t:.1f} s")
        fig.canvas.draw()
        right = np.asarray(fig.canvas.buffer_rgba())[:, :, :3]
        left = frames[t]
        h = min(left.shape[0], right.shape[0])
        images.append(np.concatenate([left[:h], right[:h]], axis=1))
    plt.close(fig)
    imageio.mimsave(path, images, duration=GIF_DT * 1000, loop=0)
    return Path(path)


QUANTITIES = {
    "heading_deg": "heading (deg)",
    "tilt_deg": "tilt (deg)",
    "speed": "CoM speed along travel (m/s)",
    "normal_force": "normal force N (N)",
    "contacts": "touching elements (mean)",
    "pivot_torque": "pivot torque of the patch (N m)",
    "tracking_error_mm": "worst radial error (mm)",
    "lift_off": "fraction of time without contact",
}


def comparison_figure(
    path, runs, title: str, quantities=("heading_deg", "tilt_deg", "speed"), marks=()
) -> Path:
    """One panel per quantity (QUANTITIES), one line per (label, Trajectory); contact loss
    marked."""
    fig, axes = plt.subplots(
        len(quantities), 1, figsize=(7, 2.3 * len(quantities) + 0.8), sharex=True
    )
    for ax, q in zip(np.atleast_1d(axes), quantities):
        for label, traj in runs:
            if q in traj.columns:
                ax.plot(traj.t, traj[q], label=label, lw=1.1)
        for t, label in marks:
            ax.axvline(t, color="red", ls=":", lw=1.2)
        ax.set(ylabel=QUANTITIES[q])
        finish_axes(ax)
    np.atleast_1d(axes)[0].set_title(title, fontsize=10)
    np.atleast_1d(axes)[-1].set(xlabel="time t (s)")
    return save_figure(fig, path)


def steered_gif(path, steered: dict, uncontrolled: dict, title: str = "") -> Path:
    """Animated GIF, every GIF_DT s: the steered ring (left) beside the uncontrolled one (b held,
    right), each drawn by draw_cascade from its own sampled columns (on the discrete ring: the
    hub's pose, the commanded shape and the measured contact point)."""
    import imageio.v2 as imageio

    images = []
    fig = plt.figure(figsize=(7.0, 3.4), dpi=90)
    end = min(steered["t"][-1], uncontrolled["t"][-1])
    for t in np.arange(0.0, end + 1e-9, GIF_DT):
        fig.clf()
        for j, (cols, name) in enumerate(((steered, "steered"), (uncontrolled, "uncontrolled"))):
            ax = fig.add_subplot(1, 2, j + 1, projection="3d")
            k = _index(cols, t)
            heading = cols["heading_deg"][k]
            draw_cascade(ax, cols, k, f"{name}, t = {t:.1f} s, heading {heading:+.1f}°")
        if title:
            fig.suptitle(title, fontsize=9)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy())
    plt.close(fig)
    imageio.mimsave(path, images, duration=GIF_DT * 1000, loop=0)
    return Path(path)
