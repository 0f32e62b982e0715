"""``cobra validate``: the paper's comparison of the cascade model with the discrete ring, measured.

Public entry points
-------------------
main_validate(args) -> int          the CLI command (0: every threshold holds, 1: one is exceeded).
run_validation(scenarios, ...)      the runs and metrics without writing anything.
load_thresholds(path)               validation.toml as {name: Threshold}.
compare(discrete, cascade)          agreement metrics of two trajectories.

The pair is (with input, without input): by default scenarios/paper_impulse.toml and
scenarios/paper_no_input.toml; a single scenario gets its partner by holding b at b0.  Each runs
in the cascade model (mass models "arc" and "angle") and on the discrete ring; the input scenario
runs once more on the ring at half the step (time-step convergence).  The thresholds compare the
discrete ring with the cascade model of the same mass distribution ("angle": equal lumps at
equal hub angles, how the ring is built); the "arc" figures are reported beside them.
"""
from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .model import REPO
from .output import atomic_output, write_csv, write_json
from .plots import finish_axes, plot_runs, plt, save_figure
from .scenario import Scenario
from .simulate import CSV_COLUMNS, Trajectory, simulate

DEFAULT_SCENARIOS = (REPO / "scenarios" / "paper_impulse.toml", REPO / "scenarios" / "paper_no_input.toml")
DEFAULT_THRESHOLDS = REPO / "validation.toml"
REFERENCE_MASS_MODEL = "angle"
SNAPSHOT_TIMES = (0.0, 1.0, 2.0, 2.5, 3.0, 4.0)
GIF_DT = 0.1  # s between GIF frames
FINAL_WINDOW = 1.0  # s: input effects are wobble-averaged over the run's last second


@dataclass(frozen=True)
class Threshold:
    """``metric`` must satisfy value <= max, value >= min, or value == equals; ``why`` says why."""

    name: str
    metric: str
    max: float | None = None
    min: float | None = None
    equals: bool | None = None
    why: str = ""

    def bound_text(self) -> str:
        if self.equals is not None:
            return f"== {str(self.equals).lower()}"
        parts = []
        if self.min is not None:
            parts.append(f">= {self.min:g}")
        if self.max is not None:
            parts.append(f"<= {self.max:g}")
        return " and ".join(parts)

    def holds(self, value) -> bool:
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return False
        if self.equals is not None:
            return bool(value) == self.equals
        if self.max is not None and not value <= self.max:
            return False
        if self.min is not None and not value >= self.min:
            return False
        return True


def load_thresholds(path=None) -> dict:
    """Read validation.toml: one table per threshold with ``metric``, one of max/min/equals, ``why``."""
    path = Path(path) if path is not None else DEFAULT_THRESHOLDS
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read thresholds {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: malformed TOML: {exc}") from None
    table = data.get("thresholds")
    if not isinstance(table, dict) or not table:
        raise ValueError(f"{path}: needs a [thresholds.NAME] table per threshold")
    out = {}
    for name, spec in table.items():
        if not isinstance(spec, dict):
            raise ValueError(f"{path}: thresholds.{name} must be a table")
        unknown = sorted(set(spec) - {"metric", "max", "min", "equals", "why"})
        if unknown:
            raise ValueError(f"{path}: unknown key(s) {', '.join(unknown)} in thresholds.{name}; valid: equals, max, metric, min, why")
        if not isinstance(spec.get("metric"), str):
            raise ValueError(f"{path}: thresholds.{name}.metric must name a metric")
        bounds = [k for k in ("max", "min", "equals") if k in spec]
        if not bounds or ("equals" in spec and len(bounds) > 1):
            raise ValueError(f"{path}: thresholds.{name} needs max and/or min, or equals")
        for k in ("max", "min"):
            if k in spec and (isinstance(spec[k], bool) or not isinstance(spec[k], (int, float)) or not math.isfinite(spec[k])):
                raise ValueError(f"{path}: thresholds.{name}.{k} = {spec[k]!r} must be a finite number")
        if "equals" in spec and not isinstance(spec["equals"], bool):
            raise ValueError(f"{path}: thresholds.{name}.equals = {spec['equals']!r} must be true or false")
        out[name] = Threshold(name=name, metric=spec["metric"], max=spec.get("max"), min=spec.get("min"),
                              equals=spec.get("equals"), why=str(spec.get("why", "")))
    return out


# --- metrics ------------------------------------------------------------------------------------
def _common(discrete: Trajectory, cascade: Trajectory):
    """Index masks of the common time span, before either model leaves the ground."""
    t_end = min(discrete.t[-1], cascade.t[-1])
    for loss in (discrete.contact_loss_time, cascade.contact_loss_time):
        if loss is not None:
            t_end = min(t_end, loss)
    t = cascade.t[cascade.t <= t_end + 1e-9]
    return t


def _on(traj: Trajectory, name: str, t: np.ndarray) -> np.ndarray:
    return np.interp(t, traj.t, traj[name])


def compare(discrete: Trajectory, cascade: Trajectory) -> dict:
    """Agreement of the discrete ring with the cascade model over their common time span."""
    t = _common(discrete, cascade)
    dh = _on(discrete, "heading_deg", t) - _on(cascade, "heading_deg", t)
    dtilt = _on(discrete, "tilt_deg", t) - _on(cascade, "tilt_deg", t)
    dv = _on(discrete, "speed", t) - _on(cascade, "speed", t)
    dx = _on(discrete, "com_x", t) - _on(cascade, "com_x", t)
    dy = _on(discrete, "com_y", t) - _on(cascade, "com_y", t)
    rms = lambda v: float(np.sqrt(np.mean(v ** 2)))  # noqa: E731
    return {
        "compared_until_s": float(t[-1]),
        "heading_rms_deg": rms(dh), "heading_max_deg": float(np.max(np.abs(dh))), "heading_final_deg": float(dh[-1]),
        "tilt_rms_deg": rms(dtilt), "tilt_max_deg": float(np.max(np.abs(dtilt))),
        "com_deviation_final_m": float(math.hypot(dx[-1], dy[-1])),
        "com_deviation_final_rel": float(math.hypot(dx[-1], dy[-1]) / max(np.hypot(np.diff(_on(cascade, "com_x", t)), np.diff(_on(cascade, "com_y", t))).sum(), 1e-12)),
        "speed_rms_mps": rms(dv), "speed_final_rel": float(dv[-1] / _on(cascade, "speed", t)[-1]),
    }


def input_effect(with_input: Trajectory, without: Trajectory) -> dict:
    """What the input changes (with input minus without), at the end and averaged over the last second."""
    t_end = min(with_input.t[-1], without.t[-1])
    window = (with_input.t >= t_end - FINAL_WINDOW) & (with_input.t <= t_end + 1e-9)
    t = with_input.t[window]
    out = {"effect_time_s": float(t_end)}
    for name, col in (("heading", "heading_deg"), ("tilt", "tilt_deg")):
        d = _on(with_input, col, t) - _on(without, col, t)
        out[f"{name}_effect_final_deg"] = float(d[-1])
        out[f"{name}_effect_mean_deg"] = float(np.mean(d))
    out["lateral_effect_final_m"] = float(_on(with_input, "com_y", t)[-1] - _on(without, "com_y", t)[-1])
    return out


def flat_metrics(runs: dict, half_step: Trajectory) -> dict:
    """Every metric under a dotted name: with_input.angle.heading_rms_deg, effect.discrete.*, ..."""
    m = {}
    for role in ("with_input", "without_input"):
        d = runs[role]["discrete"]
        for mm in ("arc", "angle"):
            for k, v in compare(d, runs[role][mm]).items():
                m[f"{role}.{mm}.{k}"] = v
        for model in ("arc", "angle", "discrete"):
            m[f"{role}.{model}.min_normal_force_N"] = float(np.nanmin(runs[role][model]["normal_force"]))
        m[f"{role}.discrete.max_tracking_error_mm"] = float(d.stats["max_tracking_error_mm"])
        m[f"{role}.discrete.wall_per_sim_s"] = float(d.stats["wall_per_sim_s"])
        m[f"{role}.discrete.lift_off_time_s"] = d.contact_loss_time
        m[f"{role}.discrete.lifted_off"] = d.contact_loss_time is not None
        m[f"{role}.cascade.contact_loss_time_s"] = runs[role][REFERENCE_MASS_MODEL].contact_loss_time
    for model in ("arc", "angle", "discrete"):
        for k, v in input_effect(runs["with_input"][model], runs["without_input"][model]).items():
            m[f"effect.{model}.{k}"] = v
    for mm in ("arc", "angle"):
        for q in ("heading_effect_mean_deg", "tilt_effect_mean_deg", "lateral_effect_final_m"):
            m[f"effect.sign_agree_{mm}.{q}"] = bool(np.sign(m[f"effect.discrete.{q}"]) == np.sign(m[f"effect.{mm}.{q}"]))
    full = runs["with_input"]["discrete"]
    t = full.t[full.t <= half_step.t[-1] + 1e-9]
    dh = _on(full, "heading_deg", t) - _on(half_step, "heading_deg", t)
    m["convergence.time_step_s"] = float(full.stats["time_step_s"])
    m["convergence.heading_final_deg"] = float(abs(dh[-1]))
    m["convergence.heading_max_deg"] = float(np.max(np.abs(dh)))
    m["convergence.tilt_max_deg"] = float(np.max(np.abs(_on(full, "tilt_deg", t) - _on(half_step, "tilt_deg", t))))
    m["convergence.speed_final_rel"] = float(abs(_on(full, "speed", t)[-1] / _on(half_step, "speed", t)[-1] - 1))
    m["convergence.half_step_wall_per_sim_s"] = float(half_step.stats["wall_per_sim_s"])
    return m


# --- runs ---------------------------------------------------------------------------------------
def scenario_pair(paths) -> tuple[Scenario, Scenario]:
    """(with input, without input) from 0, 1 or 2 scenario files."""
    paths = list(paths or DEFAULT_SCENARIOS)
    if len(paths) > 2:
        raise ValueError(f"cobra validate takes a pair of scenarios (with input, without input), got {len(paths)}")
    with_input = Scenario.from_toml(paths[0])
    if len(paths) == 2:
        without = Scenario.from_toml(paths[1])
    else:
        without = with_input.with_updates({"input.kind": "constant", "name": f"{with_input.name}_no_input"})
    if with_input.input.kind == "constant":
        raise ValueError(f"{paths[0]}: the first scenario of the pair must have an input (input.kind = 'constant')")
    if without.input.kind != "constant":
        raise ValueError(f"{paths[-1]}: the second scenario of the pair must hold b constant (input.kind = {without.input.kind!r})")
    if with_input.name == without.name:
        raise ValueError(f"the two scenarios must have different names, both are {with_input.name!r}")
    return with_input, without


class FrameRecorder:
    """on_sample callback of simulate_discrete: TinyRenderer images every GIF_DT seconds."""

    def __init__(self, width=400, height=300):
        self.width, self.height = width, height
        self.frames = {}

    def __call__(self, ring):
        k = round(ring.t / GIF_DT)
        if abs(ring.t - k * GIF_DT) < 1e-6 * max(1.0, ring.t):
            self.frames[round(k * GIF_DT, 6)] = ring.render(self.width, self.height)


def run_validation(paths=None, quiet=False, frames=True) -> dict:
    """Run the pair in both cascade mass models and on the discrete ring (plus the half step)."""
    from cobra_sim.ring import simulate_discrete

    pair = dict(zip(("with_input", "without_input"), scenario_pair(paths)))
    runs, recorders = {}, {}
    for role, sc in pair.items():
        runs[role] = {mm: simulate(sc.with_updates({"ring.mass_model": mm})) for mm in ("arc", "angle")}
        recorders[role] = FrameRecorder() if frames and role == "with_input" else None
        runs[role]["discrete"] = simulate_discrete(sc, progress=not quiet, on_sample=recorders[role])
    sc = pair["with_input"]
    half = sc.with_updates({"discrete.time_step": sc.discrete.time_step / 2, "name": f"{sc.name}_half_step"})
    half_step = simulate_discrete(half, progress=not quiet)
    return {"pair": pair, "runs": runs, "half_step": half_step, "frames": recorders,
            "metrics": flat_metrics(runs, half_step)}


# --- figures ------------------------------------------------------------------------------------
def _gimbal(theta: float, psi: float) -> np.ndarray:
    cp, sp, ct, st = math.cos(psi), math.sin(psi), math.cos(theta), math.sin(theta)
    return np.array([[cp, -sp * ct, sp * st], [sp, cp * ct, -cp * st], [0.0, st, ct]])


def draw_cascade(ax, columns: dict, k: int, title: str = "") -> None:
    """Matplotlib 3D drawing of the cascade ring at sample k: the ellipse fixed in G, eight
    material points spun through it by φ, the contact point and the CoM path so far (plane frame C)."""
    theta, psi, phi = columns["theta"][k], columns["psi"][k], columns["phi"][k]
    a, b = columns["a"][k], columns["b"][k]
    G = _gimbal(theta, psi)
    pc = np.array([columns["pc_x"][k], columns["pc_y"][k], 0.0])
    com = pc + b * G[:, 1]
    s = np.linspace(0, 2 * np.pi, 121)
    ring = com[:, None] + G[:, :1] * (a * np.cos(s)) + G[:, 1:2] * (b * np.sin(s))
    marks = 2 * np.pi * np.arange(8) / 8 + phi
    r = a * b / np.sqrt(b ** 2 * np.cos(marks) ** 2 + a ** 2 * np.sin(marks) ** 2)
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


def snapshot_figure(path, cascade: Trajectory, frames: dict, times=SNAPSHOT_TIMES) -> Path:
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
        draw_cascade(ax3, cascade.columns, _index(cascade.columns, t), f"cascade ({cascade.scenario.ring.mass_model}), t = {t:.1f} s")
    fig.suptitle(f"{cascade.scenario.name}: PyBullet discrete ring (top) and cascade model (bottom)", fontsize=10)
    return save_figure(fig, path, dpi=100)


def animation_gif(path, cascade: Trajectory, frames: dict) -> Path:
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


def convergence_figure(path, full: Trajectory, half: Trajectory, marks=()) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for traj, label in ((full, f"dt = {full.stats['time_step_s'] * 1e3:.3g} ms"), (half, f"dt = {half.stats['time_step_s'] * 1e3:.3g} ms")):
        axes[0].plot(traj.t, traj["heading_deg"], label=label)
        axes[1].plot(traj.t, traj["tilt_deg"], label=label)
    for ax in axes:
        for t, label in marks:
            ax.axvline(t, color="red", ls=":", lw=1.2)
        finish_axes(ax)
    axes[0].set(ylabel="heading (deg)", title=f"{full.scenario.name}: discrete ring at the step and at half the step")
    axes[1].set(xlabel="time t (s)", ylabel="tilt (deg)")
    return save_figure(fig, path)


def contact_figure(path, runs: dict, marks=()) -> Path:
    """Discrete ring: touching elements and radial tracking error over time."""
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for role, r in runs.items():
        d = r["discrete"]
        axes[0].plot(d.t, d["contacts"], label=d.scenario.name)
        axes[1].plot(d.t, d["tracking_error_mm"], label=d.scenario.name)
    for ax in axes:
        for t, label in marks:
            ax.axvline(t, color="red", ls=":", lw=1.2)
        finish_axes(ax)
    axes[0].set(ylabel="touching elements (mean)", title="Discrete ring: contact and actuator tracking")
    axes[1].set(xlabel="time t (s)", ylabel="worst radial error (mm)")
    return save_figure(fig, path)


# --- report -------------------------------------------------------------------------------------
def check_thresholds(metrics: dict, thresholds: dict) -> list[dict]:
    rows = []
    for th in thresholds.values():
        if th.metric not in metrics:
            raise ValueError(f"threshold {th.name}: unknown metric {th.metric!r}; metrics: {', '.join(sorted(metrics))}")
        value = metrics[th.metric]
        rows.append({"threshold": th.name, "metric": th.metric, "value": value, "bound": th.bound_text(),
                     "pass": th.holds(value), "why": th.why})
    return rows


def _fmt(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


FIGURES = (
    ("snapshots.png", "Snapshots of both models during the input run (PyBullet TinyRenderer above, cascade model below)"),
    ("animation.gif", "Both models side by side (input run)"),
    ("input.png", "The input: b(t) through the contact and a(t) = A(b)"),
    ("com_path.png", "CoM trajectories with and without input, both models"),
    ("heading.png", "Heading vs time"),
    ("tilt.png", "Tilt vs time"),
    ("speed.png", "CoM speed along the direction of travel"),
    ("normal_force.png", "Contact normal force"),
    ("convergence.png", "Time-step convergence of the discrete ring"),
    ("contact.png", "Discrete ring: touching elements and actuator tracking error"),
)


def write_report(path, result: dict, rows: list[dict], marks) -> None:
    m = result["metrics"]
    pair = result["pair"]
    d = result["runs"]["with_input"]["discrete"]
    failed = [r for r in rows if not r["pass"]]
    L = [f"# Validation: cascade model vs the discrete ring ({pair['with_input'].name} / {pair['without_input'].name})", ""]
    L.append(("**All thresholds hold.**" if not failed else
              f"**{len(failed)} threshold(s) exceeded:** " + ", ".join(f"`{r['threshold']}`" for r in failed)) + "")
    L += ["", f"Discrete ring: {d.stats['elements']} {d.stats['collision_shape']} elements on {d.stats['bodies']} multibod"
          f"{'ies welded hub to hub' if d.stats['bodies'] > 1 else 'y'}, step {d.stats['time_step_s'] * 1e3:.3g} ms, {d.stats['solver_iterations']} solver iterations, "
          f"{d.stats['wall_per_sim_s']:.2f} s wall per simulated second. Thresholds compare it with the cascade model "
          f"of the same mass distribution (`{REFERENCE_MASS_MODEL}`); the `arc` model (the paper's ROM) is reported beside it. "
          "How the ring is built: docs/discrete.md; what is measured and why the thresholds have their values: docs/validation.md.", ""]
    if marks:
        L += ["Contact loss (marked on every time plot): " + "; ".join(f"{label} at t = {t:.3f} s" for t, label in marks), ""]
    L += ["## Thresholds (validation.toml)", "", "| threshold | metric | value | bound | pass | why |", "|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['threshold']} | `{r['metric']}` | {_fmt(r['value'])} | {r['bound']} | {'yes' if r['pass'] else '**NO**'} | {r['why']} |")
    L += ["", "## Agreement (discrete ring minus cascade model, common span before any contact loss)", "",
          "| run | cascade mass model | heading RMS (deg) | heading max (deg) | heading at end (deg) | tilt RMS (deg) | tilt max (deg) | CoM deviation at end (m) | (rel. to path) | speed RMS (m/s) | speed at end (rel.) |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for role in ("with_input", "without_input"):
        for mm in ("angle", "arc"):
            p = f"{role}.{mm}."
            L.append(f"| {pair[role].name} | {mm} | " + " | ".join(_fmt(m[p + k]) for k in (
                "heading_rms_deg", "heading_max_deg", "heading_final_deg", "tilt_rms_deg", "tilt_max_deg",
                "com_deviation_final_m", "com_deviation_final_rel", "speed_rms_mps", "speed_final_rel")) + " |")
    L += ["", "## Minimum normal force (N)", "", "| run | cascade arc | cascade angle | discrete |", "|---|---|---|---|"]
    for role in ("with_input", "without_input"):
        L.append(f"| {pair[role].name} | " + " | ".join(_fmt(m[f"{role}.{k}.min_normal_force_N"]) for k in ("arc", "angle", "discrete")) + " |")
    L += ["", f"## What the input changes (with input minus without; mean over the last {FINAL_WINDOW:g} s and at the end)", "",
          "| model | heading, mean (deg) | heading at end (deg) | tilt, mean (deg) | tilt at end (deg) | lateral CoM at end (m) |",
          "|---|---|---|---|---|---|"]
    for model in ("arc", "angle", "discrete"):
        p = f"effect.{model}."
        L.append(f"| {model if model == 'discrete' else 'cascade ' + model} | " + " | ".join(_fmt(m[p + k]) for k in (
            "heading_effect_mean_deg", "heading_effect_final_deg", "tilt_effect_mean_deg", "tilt_effect_final_deg", "lateral_effect_final_m")) + " |")
    for mm in ("angle", "arc"):
        p = f"effect.sign_agree_{mm}."
        L.append(f"\nSigns agree with cascade `{mm}`: heading {_fmt(m[p + 'heading_effect_mean_deg'])}, "
                 f"tilt {_fmt(m[p + 'tilt_effect_mean_deg'])}, lateral CoM {_fmt(m[p + 'lateral_effect_final_m'])}.")
    L += ["", "## Time-step convergence of the discrete ring", "",
          f"Input run at dt = {m['convergence.time_step_s'] * 1e3:.3g} ms against dt = {m['convergence.time_step_s'] * 500:.3g} ms: "
          f"heading differs by {m['convergence.heading_final_deg']:.3g} deg at the end and {m['convergence.heading_max_deg']:.3g} deg at most; "
          f"tilt by {m['convergence.tilt_max_deg']:.3g} deg at most; final speed by {100 * m['convergence.speed_final_rel']:.3g} %. "
          f"The half step costs {m['convergence.half_step_wall_per_sim_s']:.2f} s wall per simulated second.", "",
          f"Worst actuator tracking error: {max(m['with_input.discrete.max_tracking_error_mm'], m['without_input.discrete.max_tracking_error_mm']):.3g} mm.", ""]
    L += ["## Figures", ""]
    for fname, caption in FIGURES:
        L += [f"### {caption}", "", f"![{caption}]({fname})", ""]
    L += ["Numbers: metrics.csv / metrics.json; time series: <run>/trajectory.csv.", ""]
    Path(path).write_text("\n".join(L))


def main_validate(args) -> int:
    """``cobra validate [SCENARIOS] --out DIR [--thresholds FILE] [--quiet]``."""

    quiet = bool(getattr(args, "quiet", False))
    thresholds = load_thresholds(getattr(args, "thresholds", None))
    wall = time.perf_counter()
    result = run_validation(getattr(args, "scenarios", None), quiet=quiet)
    rows = check_thresholds(result["metrics"], thresholds)
    runs, pair = result["runs"], result["pair"]
    marks = []
    for role in ("with_input", "without_input"):
        for model, traj in runs[role].items():
            if traj.contact_loss_time is not None:
                kind = "lift-off" if model == "discrete" else "N < 0"
                marks.append((traj.contact_loss_time, f"{kind}: {pair[role].name} ({model})"))
    with atomic_output(args.out) as tmp:
        labelled = []
        for role in ("with_input", "without_input"):
            for model in ("angle", "arc", "discrete"):
                traj = runs[role][model]
                name = f"{pair[role].name}_{'discrete' if model == 'discrete' else 'cascade_' + model}"
                folder = tmp / name
                folder.mkdir()
                write_csv(folder / "trajectory.csv", traj.columns, list(CSV_COLUMNS) + ["contacts", "tracking_error_mm", "lift_off"])
                write_json(folder / "summary.json", traj.summary())
                labelled.append((f"{pair[role].name}, {'discrete' if model == 'discrete' else 'cascade ' + model}", traj.columns))
        plot_runs(labelled, tmp, marks=marks)
        half = result["half_step"]
        convergence_figure(tmp / "convergence.png", runs["with_input"]["discrete"], half, marks)
        contact_figure(tmp / "contact.png", runs, marks)
        frames = result["frames"]["with_input"].frames
        snapshot_figure(tmp / "snapshots.png", runs["with_input"][REFERENCE_MASS_MODEL], frames)
        animation_gif(tmp / "animation.gif", runs["with_input"][REFERENCE_MASS_MODEL], frames)
        metrics = result["metrics"]
        write_json(tmp / "metrics.json", {"metrics": metrics, "thresholds": rows,
                                          "passed": all(r["pass"] for r in rows), "wall_time_s": time.perf_counter() - wall})
        by_metric = {r["metric"]: r for r in rows}
        with open(tmp / "metrics.csv", "w") as fh:
            fh.write("metric,value,bound,pass\n")
            for k, v in metrics.items():
                r = by_metric.get(k)
                fh.write(f"{k},{_fmt(v) if not isinstance(v, float) else repr(v)},{r['bound'] if r else ''},{(r['pass'] if r else '')}\n")
        write_report(tmp / "REPORT.md", result, rows, marks)
    failed = [r for r in rows if not r["pass"]]
    for r in failed:
        import sys

        print(f"cobra validate: threshold {r['threshold']} exceeded: {r['metric']} = {_fmt(r['value'])}, bound {r['bound']}",
              file=sys.stderr)
    print(f"wrote {args.out} ({'all thresholds hold' if not failed else f'{len(failed)} threshold(s) exceeded'}; "
          f"{time.perf_counter() - wall:.0f} s)")
    return 1 if failed else 0
