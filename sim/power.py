"""The ground's power on the twin and on the patch model (docs/guide/model.md, "Power").

Public entry points
-------------------
twin_ground_power(scenario, dt)   the twin's run, and the power of its element forces every dt:
                                  {"t", "material", "friction", "rigid"} (W; generated
                                  twin_power_w<W>).
patch_ground_power(trajectory)    the same for a patch-model run: {"t", "couple",
                                  "rolling_resistance", "flow", "total"} (W).

The torus's contact point does not slip, so the ground's power on the patch model is its
couple's, C·ω_G with ω_G = (θ̇, ψ̇ sin θ, ψ̇ cos θ + φ̇), plus the contact force's at a point that
moves with the shape change (v + ω × r_c = ḃ e₂).  The twin's counterpart is "rigid": its
element forces' power on the ring's rigid-body motion; their power on the elements' radial flow
goes to the actuators.
"""

from __future__ import annotations

import numpy as np

from cobra_casadi.model import load_model

from .twin import TwinRing, _integrator


def twin_ground_power(scenario, dt: float = 1e-3) -> dict:
    """The twin's run of ``scenario`` (its [discrete] tolerances) every ``dt`` (s) and the
    ground's power on it (W): on the elements' material points, its friction part, and on the
    rigid-body motion."""
    ring = TwinRing(scenario)
    n = int(round(scenario.run.duration / dt))
    signal = np.array(scenario.signal_vector())
    run = _integrator(
        "power",
        ring.rhs,
        "signal",
        np.arange(1, n + 1) / n,
        scenario.discrete.rtol,
        scenario.discrete.atol,
    )
    p = np.concatenate([signal, ring.params, ring.discrete, [0.0, scenario.run.duration]])
    states = np.array(run(x0=np.concatenate([ring.x, np.zeros(3)]), p=p)["xf"])[:12]
    t = np.arange(1, n + 1) * dt
    model = load_model()
    b, db, _ = (
        np.array(v).ravel()
        for v in model.mapped("shape_signal", n)(t[None, :], np.repeat(signal[:, None], n, 1))
    )
    power = model.mapped(f"twin_power_w{ring.window}", n)
    material, friction, rigid = (
        np.array(v).ravel() for v in power(states, np.vstack([b, db]), ring.params, ring.discrete)
    )
    return {"t": t, "material": material, "friction": friction, "rigid": rigid}


def patch_ground_power(trajectory) -> dict:
    """The ground's power (W) on a patch-model run (``simulate(scenario, "patch")``): its
    couple's, the rolling-resistance part of it, and the contact force's on the shape change."""
    theta, psi = np.asarray(trajectory["theta"]), np.asarray(trajectory["psi"])
    omega = np.vstack(
        [
            trajectory["dtheta"],
            trajectory["dpsi"] * np.sin(theta),
            trajectory["dpsi"] * np.cos(theta) + trajectory["dphi"],
        ]
    )
    couple = np.vstack([trajectory[f"couple_{k}"] for k in ("tilt", "pivot", "rolling")])
    offset, normal = np.asarray(trajectory["cop_offset"]), np.asarray(trajectory["normal_force"])
    rolling = np.vstack(
        [0 * offset, offset * normal * np.cos(theta), -offset * normal * np.sin(theta)]
    )
    force = np.vstack([trajectory[k] for k in ("friction_x", "friction_y", "normal_force")])
    e_2 = np.vstack([-np.sin(psi) * np.cos(theta), np.cos(psi) * np.cos(theta), np.sin(theta)])
    flow = np.sum(force * e_2, axis=0) * np.asarray(trajectory["db"])
    couple_power = np.sum(couple * omega, axis=0)
    return {
        "t": np.asarray(trajectory["t"]),
        "couple": couple_power,
        "rolling_resistance": np.sum(rolling * omega, axis=0),
        "flow": flow,
        "total": couple_power + flow,
    }
