"""``cobra validate``: the paper's comparison of the cascade model with the discrete ring, measured.

Public entry points
-------------------
main_validate(args) -> int          the CLI command (0: every threshold holds, 1: one is exceeded).
run_validation(scenarios, ...)      the runs and metrics without writing anything.
load_thresholds(path)               validation.toml as {name: Threshold}.
compare(discrete, cascade)          agreement metrics of two trajectories.

The pair is (with input, without input): by default scenarios/paper_impulse.toml and
scenarios/paper_no_input.toml; a single scenario gets its partner by holding b at b0.  Each runs
in the cascade model (mass models "arc" and "angle") and on both discrete rings on the paper's
contact law: the PyBullet ring ("discrete", as the outputs have always called it) and its
engine-free twin ("twin").  The input scenario runs once more on PyBullet at half the step and on
the twin at tighter tolerances (convergence), on the twin with point contacts (r_s = 0) and in
the twin's continuum limit (why the rings and the cascade model part), and on PyBullet with box
elements; a taller shape (b held at TALL_B, the pointed end down) runs on all three models.
The thresholds compare the rings with the cascade model of the same mass distribution
("angle": equal lumps at equal hub angles, how the rings are built), and the rings with each
other; the "arc" figures are reported beside them.
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobra_build import REPO

from .figures.ring import GIF_DT, animation_gif, comparison_figure, snapshot_figure
from .figures.runs import plot_runs
from .output import atomic_output, write_csv, write_json
from .scenario import Scenario
from .simulate import simulate
from .trajectory import CSV_COLUMNS, Trajectory

DEFAULT_SCENARIOS = (
    REPO / "scenarios" / "paper_impulse.toml",
    REPO / "scenarios" / "paper_no_input.toml",
)
DEFAULT_THRESHOLDS = REPO / "validation.toml"
REFERENCE_MASS_MODEL = "angle"
FINAL_WINDOW = 1.0  # s: input effects are wobble-averaged over the run's last second
ENGINES = ("pybullet", "twin")
#: the model keys of the two rings in runs[role] and in the metric names
RING_KEYS = {"pybullet": "discrete", "twin": "twin"}
TALL_B = 0.32  # m: b held here stands the ring on its pointed end (curvature radius 4 cm)
#: the twin's continuum limit in the report: N up with k ∝ N³, c ∝ N^1.5, w ∝ N⁻³ (docs/twin.md)
CONTINUUM_ELEMENTS = 1200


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
    """Read validation.toml: one table per threshold with ``metric``, one of max/min/equals,
    ``why``."""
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
            raise ValueError(
                f"{path}: unknown key(s) {', '.join(unknown)} in thresholds.{name}; valid: "
                "equals, max, metric, min, why"
            )
        if not isinstance(spec.get("metric"), str):
            raise ValueError(f"{path}: thresholds.{name}.metric must name a metric")
        bounds = [k for k in ("max", "min", "equals") if k in spec]
        if not bounds or ("equals" in spec and len(bounds) > 1):
            raise ValueError(f"{path}: thresholds.{name} needs max and/or min, or equals")
        for k in ("max", "min"):
            if k in spec and (
                isinstance(spec[k], bool)
                or not isinstance(spec[k], (int, float))
                or not math.isfinite(spec[k])
            ):
                raise ValueError(
                    f"{path}: thresholds.{name}.{k} = {spec[k]!r} must be a finite number"
                )
        if "equals" in spec and not isinstance(spec["equals"], bool):
            raise ValueError(
                f"{path}: thresholds.{name}.equals = {spec['equals']!r} must be true or false"
            )
        out[name] = Threshold(
            name=name,
            metric=spec["metric"],
            max=spec.get("max"),
            min=spec.get("min"),
            equals=spec.get("equals"),
            why=str(spec.get("why", "")),
        )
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
    rms = lambda v: float(np.sqrt(np.mean(v**2)))  # noqa: E731
    return {
        "compared_until_s": float(t[-1]),
        "heading_rms_deg": rms(dh),
        "heading_max_deg": float(np.max(np.abs(dh))),
        "heading_final_deg": float(dh[-1]),
        "tilt_rms_deg": rms(dtilt),
        "tilt_max_deg": float(np.max(np.abs(dtilt))),
        "com_deviation_final_m": float(math.hypot(dx[-1], dy[-1])),
        "com_deviation_final_rel": float(
            math.hypot(dx[-1], dy[-1])
            / max(
                np.hypot(
                    np.diff(_on(cascade, "com_x", t)), np.diff(_on(cascade, "com_y", t))
                ).sum(),
                1e-12,
            )
        ),
        "speed_rms_mps": rms(dv),
        "speed_final_rel": float(dv[-1] / _on(cascade, "speed", t)[-1]),
    }


def input_effect(with_input: Trajectory, without: Trajectory) -> dict:
    """What the input changes (with input minus without), at the end and averaged over the last
    second."""
    t_end = min(with_input.t[-1], without.t[-1])
    window = (with_input.t >= t_end - FINAL_WINDOW) & (with_input.t <= t_end + 1e-9)
    t = with_input.t[window]
    out = {"effect_time_s": float(t_end)}
    for name, col in (("heading", "heading_deg"), ("tilt", "tilt_deg")):
        d = _on(with_input, col, t) - _on(without, col, t)
        out[f"{name}_effect_final_deg"] = float(d[-1])
        out[f"{name}_effect_mean_deg"] = float(np.mean(d))
    out["lateral_effect_final_m"] = float(
        _on(with_input, "com_y", t)[-1] - _on(without, "com_y", t)[-1]
    )
    return out


def _difference(a: Trajectory, b: Trajectory) -> dict:
    """Largest and final |difference| of heading, tilt and the relative speed at the end (a vs
    b)."""
    t = a.t[a.t <= b.t[-1] + 1e-9]
    dh = _on(a, "heading_deg", t) - _on(b, "heading_deg", t)
    dtilt = _on(a, "tilt_deg", t) - _on(b, "tilt_deg", t)
    return {
        "heading_final_deg": float(abs(dh[-1])),
        "heading_max_deg": float(np.max(np.abs(dh))),
        "heading_rms_deg": float(np.sqrt(np.mean(dh**2))),
        "tilt_max_deg": float(np.max(np.abs(dtilt))),
        "tilt_rms_deg": float(np.sqrt(np.mean(dtilt**2))),
        "speed_final_rel": float(abs(_on(a, "speed", t)[-1] / _on(b, "speed", t)[-1] - 1)),
    }


def _ring_metrics(prefix: str, traj: Trajectory) -> dict:
    return {
        f"{prefix}.max_tracking_error_mm": float(traj.stats["max_tracking_error_mm"]),
        f"{prefix}.wall_per_sim_s": float(traj.stats["wall_per_sim_s"]),
        f"{prefix}.lift_off_time_s": traj.contact_loss_time,
        f"{prefix}.lifted_off": traj.contact_loss_time is not None,
        f"{prefix}.lift_off_fraction": float(np.nanmean(traj["lift_off"])),
        f"{prefix}.mean_contacts": float(np.nanmean(traj["contacts"])),
        f"{prefix}.pivot_torque_rms_Nm": float(np.sqrt(np.nanmean(traj["pivot_torque"] ** 2))),
    }


def flat_metrics(result: dict) -> dict:
    """Every metric under a dotted name: with_input.angle.heading_rms_deg (PyBullet ring vs
    cascade), with_input.twin_angle.* (twin vs cascade), with_input.engines.* (PyBullet vs twin),
    effect.MODEL.*, convergence.* (PyBullet step vs half step), twin_convergence.*, explain.*,
    box.*, tall.*."""
    runs = result["runs"]
    m = {}
    rings = [k for k in ("discrete", "twin") if k in runs["with_input"]]
    for role in ("with_input", "without_input"):
        for ring in rings:
            for mm in ("arc", "angle"):
                tag = mm if ring == "discrete" else f"twin_{mm}"
                for k, v in compare(runs[role][ring], runs[role][mm]).items():
                    m[f"{role}.{tag}.{k}"] = v
            m.update(_ring_metrics(f"{role}.{ring}", runs[role][ring]))
        if len(rings) == 2:
            for k, v in compare(runs[role]["discrete"], runs[role]["twin"]).items():
                m[f"{role}.engines.{k}"] = v
        for model in ("arc", "angle", *rings):
            m[f"{role}.{model}.min_normal_force_N"] = float(
                np.nanmin(runs[role][model]["normal_force"])
            )
        m[f"{role}.cascade.contact_loss_time_s"] = runs[role][
            REFERENCE_MASS_MODEL
        ].contact_loss_time
    for model in ("arc", "angle", *rings):
        for k, v in input_effect(runs["with_input"][model], runs["without_input"][model]).items():
            m[f"effect.{model}.{k}"] = v
    for ring in rings:
        for mm in ("arc", "angle"):
            tag = mm if ring == "discrete" else f"twin_{mm}"
            for q in ("heading_effect_mean_deg", "tilt_effect_mean_deg", "lateral_effect_final_m"):
                m[f"effect.sign_agree_{tag}.{q}"] = bool(
                    np.sign(m[f"effect.{ring}.{q}"]) == np.sign(m[f"effect.{mm}.{q}"])
                )
    extra = result["extra"]
    if "half_step" in extra:
        full = runs["with_input"]["discrete"]
        for k, v in _difference(full, extra["half_step"]).items():
            m[f"convergence.{k}"] = v
        m["convergence.time_step_s"] = float(full.stats["time_step_s"])
        m["convergence.half_step_wall_per_sim_s"] = float(
            extra["half_step"].stats["wall_per_sim_s"]
        )
    if "twin_tight" in extra:
        for k, v in _difference(runs["with_input"]["twin"], extra["twin_tight"]).items():
            m[f"twin_convergence.{k}"] = v
        m["twin_convergence.rtol"] = float(runs["with_input"]["twin"].stats["rtol"])
    cascade = runs["with_input"][REFERENCE_MASS_MODEL]
    for name in ("twin_point_contact", "twin_continuum"):
        if name in extra:
            for k, v in compare(extra[name], cascade).items():
                m[f"explain.{name}.{k}"] = v
            m[f"explain.{name}.final_heading_deg"] = float(extra[name]["heading_deg"][-1])
    if "twin_continuum_no_input" in extra:
        for k, v in input_effect(extra["twin_continuum"], extra["twin_continuum_no_input"]).items():
            m[f"effect.twin_continuum.{k}"] = v
        for q in ("heading_effect_mean_deg", "tilt_effect_mean_deg", "lateral_effect_final_m"):
            m[f"effect.sign_agree_twin_continuum_angle.{q}"] = bool(
                np.sign(m[f"effect.twin_continuum.{q}"]) == np.sign(m[f"effect.angle.{q}"])
            )
    if "box" in extra:
        box = extra["box"]
        m["box.final_heading_deg"] = float(box["heading_deg"][-1])
        m["box.heading_range_deg"] = float(np.ptp(box["heading_deg"]))
        m["box.tilt_rms_deg"] = float(np.sqrt(np.mean(box["tilt_deg"] ** 2)))
        m["box.max_abs_tilt_deg"] = float(np.max(np.abs(box["tilt_deg"])))
        m["box.lifted_off"] = box.contact_loss_time is not None
        m["box.wall_per_sim_s"] = float(box.stats["wall_per_sim_s"])
        for k, v in compare(box, runs["with_input"]["discrete"]).items():
            m[f"box.vs_sphere_{k}"] = v
    for key, traj in extra.get("tall", {}).items():
        m[f"tall.{key}.min_normal_force_N"] = float(np.nanmin(traj["normal_force"]))
        if key == "cascade":
            m["tall.cascade.contact_loss_time_s"] = traj.contact_loss_time
            continue
        m[f"tall.{key}.lift_off_fraction"] = float(np.nanmean(traj["lift_off"]))
        m[f"tall.{key}.lift_off_time_s"] = traj.contact_loss_time
        m[f"tall.{key}.final_heading_deg"] = float(traj["heading_deg"][-1])
        # over the whole run: a ring that bounces off its pointed end goes on rolling
        for k, v in _difference(traj, extra["tall"]["cascade"]).items():
            m[f"tall.{key}.{k}"] = v
    return m


# --- runs ---------------------------------------------------------------------------------------
def scenario_pair(paths) -> tuple[Scenario, Scenario]:
    """(with input, without input) from 0, 1 or 2 scenario files."""
    paths = list(paths or DEFAULT_SCENARIOS)
    if len(paths) > 2:
        raise ValueError(
            "cobra validate takes a pair of scenarios (with input, without input), got "
            f"{len(paths)}"
        )
    with_input = Scenario.from_toml(paths[0])
    if len(paths) == 2:
        without = Scenario.from_toml(paths[1])
    else:
        without = with_input.with_updates(
            {"input.kind": "constant", "name": f"{with_input.name}_no_input"}
        )
    if with_input.input.kind == "constant":
        raise ValueError(
            f"{paths[0]}: the first scenario of the pair must have an input (input.kind = "
            "'constant')"
        )
    if without.input.kind != "constant":
        raise ValueError(
            f"{paths[-1]}: the second scenario of the pair must hold b constant (input.kind = "
            f"{without.input.kind!r})"
        )
    if with_input.name == without.name:
        raise ValueError(
            f"the two scenarios must have different names, both are {with_input.name!r}"
        )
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


def continuum_scenario(scenario: Scenario, elements: int = CONTINUUM_ELEMENTS) -> Scenario:
    """The twin towards its continuum limit: N elements, k ∝ N³, c ∝ N^1.5, w ∝ N⁻³, point
    contacts (r_s = 0), v_c = 1e-4 m/s and no hub: the patch shrinks faster than the spacing,
    so its pivot torque and its rolling resistance vanish (docs/twin.md)."""
    f = elements / 150
    cfg = scenario.discrete
    return scenario.with_updates(
        {
            "discrete.engine": "twin",
            "discrete.elements": elements,
            "discrete.sphere_radius": 0.0,
            "discrete.contact_stiffness": cfg.contact_stiffness * f**3,
            "discrete.contact_damping": cfg.contact_damping * f**1.5,
            "discrete.transition_width": cfg.transition_width / f**3,
            "discrete.critical_velocity": 1e-4,
            "discrete.hub_mass": 1e-6,
            "name": f"{scenario.name}_twin_continuum",
        }
    )


def run_validation(paths=None, quiet=False, frames=True, engines=ENGINES) -> dict:
    """Run the pair in both cascade mass models and on the rings of ``engines``, plus the
    convergence, explanation, box and tall-shape runs of the input scenario."""
    from cobra_sim.ring import simulate_discrete

    pair = dict(zip(("with_input", "without_input"), scenario_pair(paths)))
    runs, recorders, extra = {}, {}, {}
    for role, sc in pair.items():
        runs[role] = {
            mm: simulate(sc.with_updates({"ring.mass_model": mm})) for mm in ("arc", "angle")
        }
        recorders[role] = (
            FrameRecorder() if frames and role == "with_input" and "pybullet" in engines else None
        )
        for engine in engines:
            ring_sc = sc.with_updates({"discrete.engine": engine})
            runs[role][RING_KEYS[engine]] = simulate_discrete(
                ring_sc,
                progress=not quiet,
                on_sample=recorders[role] if engine == "pybullet" else None,
            )
    sc = pair["with_input"]
    if "pybullet" in engines:
        cfg = sc.discrete
        extra["half_step"] = simulate_discrete(
            sc.with_updates(
                {
                    "discrete.engine": "pybullet",
                    "discrete.time_step": cfg.step / 2,
                    "name": f"{sc.name}_half_step",
                }
            ),
            progress=not quiet,
        )
        extra["box"] = simulate_discrete(
            sc.with_updates(
                {
                    "discrete.engine": "pybullet",
                    "discrete.collision_shape": "box",
                    "name": f"{sc.name}_box",
                }
            ),
            progress=not quiet,
        )
    if "twin" in engines:
        twin = sc.with_updates({"discrete.engine": "twin"})
        extra["twin_tight"] = simulate_discrete(
            twin.with_updates(
                {
                    "discrete.rtol": twin.discrete.rtol / 100,
                    "discrete.atol": twin.discrete.atol / 100,
                    "name": f"{sc.name}_twin_tight",
                }
            ),
            progress=not quiet,
        )
        extra["twin_point_contact"] = simulate_discrete(
            twin.with_updates(
                {"discrete.sphere_radius": 0.0, "name": f"{sc.name}_twin_point_contact"}
            ),
            progress=not quiet,
        )
        extra["twin_continuum"] = simulate_discrete(continuum_scenario(twin), progress=not quiet)
        extra["twin_continuum_no_input"] = simulate_discrete(
            continuum_scenario(pair["without_input"].with_updates({"discrete.engine": "twin"})),
            progress=not quiet,
        )
    tall = pair["without_input"].with_updates(
        {
            "input.b0": TALL_B,
            "name": f"{pair['without_input'].name}_tall",
            "run.on_contact_loss": "warn",
        }
    )
    extra["tall"] = {
        "cascade": _quiet_cascade(tall.with_updates({"ring.mass_model": REFERENCE_MASS_MODEL}))
    }
    for engine in engines:
        extra["tall"][RING_KEYS[engine]] = simulate_discrete(
            tall.with_updates({"discrete.engine": engine}), progress=not quiet
        )
    result = {
        "pair": pair,
        "runs": runs,
        "extra": extra,
        "frames": recorders,
        "engines": tuple(engines),
    }
    result["metrics"] = flat_metrics(result)
    return result


def _quiet_cascade(scenario: Scenario) -> Trajectory:
    """A cascade run whose contact loss is expected (reported, not warned about)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return simulate(scenario)


# --- report -------------------------------------------------------------------------------------
def check_thresholds(metrics: dict, thresholds: dict, all_engines: bool = True) -> list[dict]:
    """One row per threshold; a metric of a ring that did not run (``all_engines`` False) is
    reported as not run and passes, any other missing metric is an error."""
    rows = []
    for th in thresholds.values():
        if th.metric not in metrics:
            if all_engines:
                raise ValueError(
                    f"threshold {th.name}: unknown metric {th.metric!r}; metrics: "
                    f"{', '.join(sorted(metrics))}"
                )
            rows.append(
                {
                    "threshold": th.name,
                    "metric": th.metric,
                    "value": None,
                    "bound": th.bound_text(),
                    "pass": True,
                    "not_run": True,
                    "why": th.why,
                }
            )
            continue
        value = metrics[th.metric]
        rows.append(
            {
                "threshold": th.name,
                "metric": th.metric,
                "value": value,
                "bound": th.bound_text(),
                "pass": th.holds(value),
                "why": th.why,
            }
        )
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
        "| " + " | ".join(_fmt(v) if not isinstance(v, str) else v for v in row) + " |"
        for row in rows
    ]
    L.append("")


def _ring_line(traj: Trajectory) -> str:
    st = traj.stats
    if st.get("engine") == "twin":
        return (
            f"twin: {st['elements']} point masses, contact window {2 * st['window'] + 1} "
            "elements, CVODES BDF rtol "
            f"{st['rtol']:g}, atol {st['atol']:g}, {st['wall_per_sim_s']:.2f} s wall per "
            "simulated second"
        )
    return (
        f"PyBullet: {st['elements']} {st['collision_shape']} elements on {st['bodies']} welded "
        "multibodies, "
        f"step {st['time_step_s'] * 1e3:.3g} ms, {st['solver_iterations']} solver iterations, "
        "contact "
        f"'{st['contact']}', {st['wall_per_sim_s']:.2f} s wall per simulated second"
    )


def write_report(path, result: dict, rows: list[dict], marks, figures) -> None:
    m = result["metrics"]
    pair, runs = result["pair"], result["runs"]
    rings = [k for k in ("discrete", "twin") if k in runs["with_input"]]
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
        "{:g}, v_c = {:g} m/s, "
        "contact spheres of {:g} m) from the same start.".format(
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
        f"Thresholds compare the rings with the cascade model of the same mass distribution "
        f"(`{REFERENCE_MASS_MODEL}`), and the rings with each other; `arc` (the paper's ROM) is "
        "reported beside. "
        "How the rings are built: docs/discrete.md and docs/twin.md; what is measured and why "
        "each bound has its value: "
        "docs/validation.md.",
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
    L += ["## Agreement (ring minus cascade model, common span before any contact loss)", ""]
    table = []
    for role in ("with_input", "without_input"):
        for ring in rings:
            for mm in ("angle", "arc"):
                p = f"{role}.{mm if ring == 'discrete' else 'twin_' + mm}."
                table.append(
                    (
                        pair[role].name,
                        "PyBullet" if ring == "discrete" else "twin",
                        mm,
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
            "cascade",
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
            "heading "
            f"{m['convergence.heading_final_deg']:.3g} deg at the end, "
            f"{m['convergence.heading_max_deg']:.3g} deg at most; "
            f"tilt {m['convergence.tilt_max_deg']:.3g} deg at most; speed at the end "
            f"{100 * m['convergence.speed_final_rel']:.3g} %. "
            f"The half step costs {m['convergence.half_step_wall_per_sim_s']:.2f} s wall per "
            "simulated second."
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
            for k in ("arc", "angle", *rings)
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
                    "discrete": "PyBullet",
                    "twin": "twin",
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
            "With the paper's bricks (2 cm x P/N x 1 cm, each of their 8 corners a contact "
            "point) the PyBullet ring ends at "
            f"{m['box.final_heading_deg']:+.2f} deg (spheres: "
            f"{runs['with_input']['discrete']['heading_deg'][-1]:+.2f} deg; "
            f"cascade angle: {runs['with_input']['angle']['heading_deg'][-1]:+.2f} deg); its "
            "heading spans "
            f"{m['box.heading_range_deg']:.2f} deg over the run and its tilt reaches "
            f"{m['box.max_abs_tilt_deg']:.1f} deg. "
            + (
                "The turn freezes: the 1 cm wide face resists leaning, so the gyroscopic turn "
                "never starts."
                if m["box.heading_range_deg"] < 3
                else "The turn does not freeze on the paper's law"
                + (
                    ": the ring falls. The corners' soft springs (k per corner) give the 1 cm "
                    "face little roll "
                    "stiffness, so the ring tips onto the boxes' edges, whose many sticking "
                    "corners resist the turn "
                    "that would right it (docs/discrete.md)."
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
                    "PyBullet" if k == "discrete" else "twin",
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
            "deg from the cascade `angle` model "
            f"(RMS {m[p + '.twin_angle.heading_rms_deg']:.2f} deg). The rings' contact is a patch "
            "of "
            f"{m[p + '.twin.mean_contacts']:.1f} loaded elements on average whose sticking "
            "friction resists the patch's "
            "rotation about the normal (pivot torque RMS "
            f"{m[p + '.twin.pivot_torque_rms_Nm']:.2f} N m); the cascade "
            "model's point contact has none."
        )
        if "explain.twin_point_contact.heading_rms_deg" in m:
            cascade_end = (
                m["explain.twin_continuum.final_heading_deg"]
                - m["explain.twin_continuum.heading_final_deg"]
            )
            out.append(
                "* With point contacts (r_s = 0, rolling on b like the cascade model) the twin's "
                "heading RMS from the cascade "
                f"is {m['explain.twin_point_contact.heading_rms_deg']:.2f} deg; towards its "
                "continuum limit "
                f"({CONTINUUM_ELEMENTS} elements, k ∝ N³: a patch of one or two elements, no "
                "pivot torque) it is "
                f"{m['explain.twin_continuum.heading_rms_deg']:.2f} deg, and it ends at "
                f"{m['explain.twin_continuum.final_heading_deg']:+.2f} deg where the cascade "
                "model ends at "
                f"{cascade_end:+.2f} deg. "
                "So the cascade model is the rings' limit, and they part by the patch's pivot "
                "friction."
            )
        out.append(
            f"* **Speed.** The twin is {100 * m[p + '.twin_angle.speed_final_rel']:+.1f} % from "
            "the cascade at the end "
            "(point contacts: "
            f"{100 * m.get('explain.twin_point_contact.speed_final_rel', math.nan):+.1f} %, "
            "continuum limit: "
            f"{100 * m.get('explain.twin_continuum.speed_final_rel', math.nan):+.1f} %): the "
            "damped, several-element patch "
            "resists rolling; without spheres the ring is a polygon whose corners strike the "
            "damped contact, the spheres "
            "round it off."
        )
    if "discrete" in rings and "twin" in rings:
        out.append(
            "* **PyBullet against the twin** (same law, same start): heading RMS "
            f"{m[p + '.engines.heading_rms_deg']:.2f} deg, "
            f"tilt RMS {m[p + '.engines.tilt_rms_deg']:.2f} deg, speed at the end "
            f"{100 * m[p + '.engines.speed_final_rel']:+.1f} %. "
            "PyBullet's semi-implicit Euler loses the ellipse's spin at first order in the step "
            "even in free flight "
            "(docs/discrete.md), so its speed converges to the twin's only as the step goes to "
            "zero."
        )
    out.append(
        "* **The input's effect** on heading (mean over the last second) is "
        f"{m['effect.angle.heading_effect_mean_deg']:+.2f} deg "
        f"in the cascade `angle` model"
        + "".join(
            f", {m[f'effect.{k}.heading_effect_mean_deg']:+.2f} deg on the "
            f"{'PyBullet ring' if k == 'discrete' else 'twin'}"
            for k in rings
        )
        + "; the lateral CoM shift at the end: "
        f"{m['effect.angle.lateral_effect_final_m']:+.3f} m (cascade)"
        + "".join(
            f", {m[f'effect.{k}.lateral_effect_final_m']:+.3f} m "
            f"({'PyBullet' if k == 'discrete' else 'twin'})"
            for k in rings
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


def _write_run(folder: Path, traj: Trajectory) -> None:
    from cobra_sim.contact import EXTRA_COLUMNS

    folder.mkdir(parents=True, exist_ok=True)
    write_csv(folder / "trajectory.csv", traj.columns, list(CSV_COLUMNS) + list(EXTRA_COLUMNS))
    write_json(folder / "summary.json", traj.summary())


def main_validate(args) -> int:
    """``cobra validate [SCENARIOS] --out DIR [--thresholds FILE] [--engine E] [--quiet]``."""
    import sys

    quiet = bool(getattr(args, "quiet", False))
    thresholds = load_thresholds(getattr(args, "thresholds", None))
    engine = getattr(args, "engine", None)
    engines = ENGINES if engine is None else (engine,)
    wall = time.perf_counter()
    result = run_validation(getattr(args, "scenarios", None), quiet=quiet, engines=engines)
    rows = check_thresholds(result["metrics"], thresholds, all_engines=engine is None)
    runs, pair, extra = result["runs"], result["pair"], result["extra"]
    names = {"discrete": "PyBullet", "twin": "twin"}
    marks = []
    for role in ("with_input", "without_input"):
        for model, traj in runs[role].items():
            if traj.contact_loss_time is not None:
                kind = "N < 0" if model in ("arc", "angle") else "lift-off"
                marks.append((traj.contact_loss_time, f"{kind}: {pair[role].name} ({model})"))
    with atomic_output(args.out) as tmp:
        labelled = []
        for role in ("with_input", "without_input"):
            for model, traj in runs[role].items():
                ring = model in names
                _write_run(tmp / f"{pair[role].name}_{model if ring else 'cascade_' + model}", traj)
                labelled.append(
                    (
                        f"{pair[role].name}, {names[model] if ring else 'cascade ' + model}",
                        traj.columns,
                    )
                )
        for key, traj in extra.items():
            if key != "tall":
                _write_run(tmp / traj.scenario.name, traj)
        for key, traj in extra["tall"].items():
            _write_run(tmp / f"{traj.scenario.name}_{key}", traj)
        plot_runs(labelled, tmp, marks=marks)
        rings = [k for k in ("discrete", "twin") if k in runs["with_input"]]
        figures = [
            f
            for f in FIGURES
            if f[0]
            not in (
                "snapshots.png",
                "animation.gif",
                "engines.png",
                "convergence.png",
                "explain.png",
                "contact.png",
                "box.png",
                "tall.png",
            )
        ]
        w = runs["with_input"]
        if len(rings) == 2:
            comparison_figure(
                tmp / "engines.png",
                [(f"{pair[r].name}, {names[k]}", runs[r][k]) for r in runs for k in rings],
                "The same ring, law and start in PyBullet and in the twin",
                ("heading_deg", "tilt_deg", "speed", "normal_force"),
                marks,
            )
        conv = []
        if "half_step" in extra:
            conv += [
                (f"PyBullet, {w['discrete'].stats['time_step_s'] * 1e3:.3g} ms", w["discrete"]),
                (
                    f"PyBullet, {extra['half_step'].stats['time_step_s'] * 1e3:.3g} ms",
                    extra["half_step"],
                ),
            ]
        if "twin_tight" in extra:
            conv += [
                (f"twin, rtol {w['twin'].stats['rtol']:g}", w["twin"]),
                (f"twin, rtol {extra['twin_tight'].stats['rtol']:g}", extra["twin_tight"]),
            ]
        comparison_figure(
            tmp / "convergence.png",
            conv,
            f"{pair['with_input'].name}: convergence of the rings",
            marks=marks,
        )
        if "twin_continuum" in extra:
            comparison_figure(
                tmp / "explain.png",
                [
                    ("cascade angle", w["angle"]),
                    ("twin (paper's contact)", w["twin"]),
                    ("twin, point contacts (r_s = 0)", extra["twin_point_contact"]),
                    (
                        f"twin, continuum limit (N = {CONTINUUM_ELEMENTS}, k ∝ N³)",
                        extra["twin_continuum"],
                    ),
                ],
                f"{pair['with_input'].name}: from the rings to the cascade model",
                marks=marks,
            )
        comparison_figure(
            tmp / "contact.png",
            [(f"{pair[r].name}, {names[k]}", runs[r][k]) for r in runs for k in rings],
            "The rings' contact patch",
            ("contacts", "pivot_torque", "normal_force", "tracking_error_mm"),
            marks,
        )
        if "box" in extra:
            comparison_figure(
                tmp / "box.png",
                [
                    ("cascade angle", w["angle"]),
                    ("PyBullet, spheres", w["discrete"]),
                    ("PyBullet, boxes (corners)", extra["box"]),
                ],
                f"{pair['with_input'].name}: box elements on the paper's law",
                ("heading_deg", "tilt_deg"),
                marks,
            )
        tall = extra["tall"]
        tall_marks = [
            (t.contact_loss_time, f"contact loss ({k})")
            for k, t in tall.items()
            if t.contact_loss_time is not None
        ]
        comparison_figure(
            tmp / "tall.png",
            [("cascade angle" if k == "cascade" else names[k], t) for k, t in tall.items()],
            f"b held at {TALL_B} m (the pointed end down)",
            ("heading_deg", "normal_force", "lift_off"),
            tall_marks,
        )
        frames = result["frames"]["with_input"]
        if frames is not None and frames.frames:
            snapshot_figure(tmp / "snapshots.png", w[REFERENCE_MASS_MODEL], frames.frames)
            animation_gif(tmp / "animation.gif", w[REFERENCE_MASS_MODEL], frames.frames)
        figures = [f for f in FIGURES if (tmp / f[0]).exists()]
        metrics = result["metrics"]
        write_json(
            tmp / "metrics.json",
            {
                "metrics": metrics,
                "thresholds": rows,
                "engines": list(engines),
                "passed": all(r["pass"] for r in rows),
                "wall_time_s": time.perf_counter() - wall,
            },
        )
        by_metric = {r["metric"]: r for r in rows}
        with open(tmp / "metrics.csv", "w") as fh:
            fh.write("metric,value,bound,pass\n")
            for k, v in metrics.items():
                r = by_metric.get(k)
                fh.write(
                    f"{k},{_fmt(v) if not isinstance(v, float) else repr(v)},"
                    f"{r['bound'] if r else ''},{(r['pass'] if r else '')}\n"
                )
        write_report(tmp / "REPORT.md", result, rows, marks, figures)
    failed = [r for r in rows if not r["pass"]]
    for r in failed:
        print(
            f"cobra validate: threshold {r['threshold']} exceeded: {r['metric']} = "
            f"{_fmt(r['value'])}, bound {r['bound']}",
            file=sys.stderr,
        )
    print(
        f"wrote {args.out} "
        f"({'all thresholds hold' if not failed else f'{len(failed)} threshold(s) exceeded'}; "
        f"{time.perf_counter() - wall:.0f} s)"
    )
    return 1 if failed else 0
