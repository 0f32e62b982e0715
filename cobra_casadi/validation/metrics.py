"""The metrics of ``cobra validate``: the rings against the cascade model, and against each other.

Public entry points
-------------------
compare(ring, cascade)              heading, tilt, CoM and speed differences over the common span.
agreement_time(ring, cascade, tolerance_deg)   how long the headings stay within a tolerance.
input_effect(with_input, without)   what the input changes, at the end and over the last second.
flat_metrics(result)                every metric under a dotted name (docs/guide/validation.md).
REFERENCE_MASS_MODEL, REDUCED_MODELS, FINAL_WINDOW
RING_LABELS, rings_of(runs), ring_tag(ring, mass_model)   which rings ran, and their names.
"""

from __future__ import annotations

import math

import numpy as np

from ..trajectory import Trajectory

REFERENCE_MASS_MODEL = "angle"
#: the reduced-order runs in runs[role]: the cascade model in its two mass models and the patch
#: model (in the reference mass model, on the rings' contact law); the rings are compared with each
REDUCED_MODELS = ("arc", "angle", "patch")
FINAL_WINDOW = 1.0  # s: input effects are wobble-averaged over the run's last second
#: the rings' keys in runs[role] and in the metric names ("discrete": the PyBullet ring), in
#: engine order, and their names in the report and the figures
RING_LABELS = {"discrete": "PyBullet", "twin": "twin"}
#: the input effects whose sign the models must share
SIGNED_EFFECTS = ("heading_effect_mean_deg", "tilt_effect_mean_deg", "lateral_effect_final_m")


def rings_of(runs: dict) -> list[str]:
    """The keys of the rings in ``runs`` (run_validation's), in RING_LABELS order."""
    return [k for k in RING_LABELS if k in runs["with_input"]]


def ring_tag(ring: str, mass_model: str) -> str:
    """The metric-name part of ``ring`` against the reduced-order run ``mass_model`` (a cascade
    mass model, or "patch"): the name itself for the PyBullet ring (the names it had before the
    twin), twin_<name> for the twin."""
    return mass_model if ring == "discrete" else f"twin_{mass_model}"


def _sign_agree(m: dict, model: str, reference: str, tag: str) -> None:
    for q in SIGNED_EFFECTS:
        m[f"effect.sign_agree_{tag}.{q}"] = bool(
            np.sign(m[f"effect.{model}.{q}"]) == np.sign(m[f"effect.{reference}.{q}"])
        )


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


def agreement_time(discrete: Trajectory, cascade: Trajectory, tolerance_deg: float) -> float:
    """How long (s) the ring's heading stays within ``tolerance_deg`` of the cascade model's over
    their common span: the last output time before |ring − cascade| first exceeds it (the end of
    the span, compare()'s compared_until_s, if it never does)."""
    t = _common(discrete, cascade)
    dh = _on(discrete, "heading_deg", t) - _on(cascade, "heading_deg", t)
    over = np.flatnonzero(np.abs(dh) > tolerance_deg)
    return float(t[-1] if over.size == 0 else t[max(over[0] - 1, 0)])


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
    rings = rings_of(runs)
    reduced = [mm for mm in REDUCED_MODELS if mm in runs["with_input"]]
    for role in ("with_input", "without_input"):
        for ring in rings:
            for mm in reduced:
                for k, v in compare(runs[role][ring], runs[role][mm]).items():
                    m[f"{role}.{ring_tag(ring, mm)}.{k}"] = v
            m.update(_ring_metrics(f"{role}.{ring}", runs[role][ring]))
        if len(rings) == 2:
            for k, v in compare(runs[role]["discrete"], runs[role]["twin"]).items():
                m[f"{role}.engines.{k}"] = v
        for model in (*reduced, *rings):
            m[f"{role}.{model}.min_normal_force_N"] = float(
                np.nanmin(runs[role][model]["normal_force"])
            )
        m[f"{role}.cascade.contact_loss_time_s"] = runs[role][
            REFERENCE_MASS_MODEL
        ].contact_loss_time
    for model in (*reduced, *rings):
        for k, v in input_effect(runs["with_input"][model], runs["without_input"][model]).items():
            m[f"effect.{model}.{k}"] = v
    for ring in rings:
        for mm in reduced:
            _sign_agree(m, ring, mm, ring_tag(ring, mm))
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
        _sign_agree(m, "twin_continuum", "angle", "twin_continuum_angle")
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
