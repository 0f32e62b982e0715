"""What a discrete ring is to the rest of the project, whichever engine runs it.

Public entry points
-------------------
Ring            the protocol both engines implement (cobra_sim.ring.DiscreteRing on PyBullet,
                cobra_sim.twin.TwinRing engine-free): the MPC plant's and the whole run's view.
measured_row(...)   one trajectory.csv row (plus EXTRA_COLUMNS) from what an engine measured,
                assembled in one place (the PyBullet ring's; the twin's sources are part of
                the fitted ring model's stamp, so its measure() keeps its own assembly until
                that file is fitted again, and tests/test_rings.py checks the two rows' columns
                agree).

tests/test_rings.py runs both engines through the protocol.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Ring(Protocol):
    """A discrete ring stepped by hand, at t = 0 in the common start (cobra_sim.contact)."""

    engine: str
    t: float

    def step_to(self, t_end: float, shape) -> None:
        """Step until ``t_end`` (s) under ``shape(t) -> (b, ḃ, b̈)`` (m, m/s, m/s²)."""

    def estimated_state(self) -> np.ndarray:
        """x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy] (rad, rad/s, m) as the hub sees it."""

    def measure(self) -> dict:
        """The trajectory.csv columns now (measured_row); contact quantities describe the
        interval since the previous measure()."""

    @property
    def lift_off_time(self):
        """The first sustained loss of contact (s), or None."""

    def close(self) -> None:
        """Release the engine's resources."""


def measured_row(
    *,
    t,
    euler,
    rates,
    heading,
    tilt,
    com,
    cop,
    speed,
    shape,
    force,
    lowest,
    inertia,
    kinetic_energy,
    potential_energy,
    contacts,
    tracking_error_mm,
    lift_off,
    pivot_torque,
    clearance,
) -> dict:
    """The row of one measure(): ``euler`` (θ, ψ, φ) and ``rates`` (θ̇, ψ̇, φ̇) in rad, rad/s;
    ``heading``, ``tilt`` (rad, as the engine computes them); ``com`` (3, m), ``cop`` (the
    centre of pressure, 2, m), ``speed`` (m/s along the travel); ``shape`` (a, b, ȧ, ḃ, b̈);
    ``force`` (the mean contact force, 3, N); ``lowest`` (the lowest point, 2, m); ``inertia``
    (I₁, I₂, I₃, kg m²); the energies (J); the mean number of touching elements, the tracking
    error (mm), the fraction of steps airborne, the mean pivot torque (N m) and the window's
    clearance (m; NaN where the engine has none).  All values float."""
    theta, psi, phi = euler
    dtheta, dpsi, dphi = rates
    a, b, da, db, ddb = shape
    normal = float(force[2])
    friction = math.hypot(force[0], force[1])
    out = {
        "t": t,
        "heading_deg": math.degrees(heading),
        "tilt_deg": math.degrees(tilt),
        "spin_rate": dphi,
        "heading_rate": dpsi,
        "tilt_rate": dtheta,
        "com_x": com[0],
        "com_y": com[1],
        "com_z": com[2],
        "contact_x": cop[0],
        "contact_y": cop[1],
        "speed": speed,
        "a": a,
        "b": b,
        "normal_force": normal,
        "friction_x": force[0],
        "friction_y": force[1],
        "friction_ratio": friction / normal if normal > 0 else np.nan,
        "theta": theta,
        "psi": psi,
        "phi": phi,
        "dtheta": dtheta,
        "dpsi": dpsi,
        "dphi": dphi,
        "pc_x": lowest[0],
        "pc_y": lowest[1],
        "da": da,
        "db": db,
        "ddb": ddb,
        "I1": inertia[0],
        "I2": inertia[1],
        "I3": inertia[2],
        "kinetic_energy": kinetic_energy,
        "potential_energy": potential_energy,
        "contacts": contacts,
        "tracking_error_mm": tracking_error_mm,
        "lift_off": lift_off,
        "pivot_torque": pivot_torque,
        "window_clearance_mm": 1000.0 * clearance,
    }
    return {k: float(v) for k, v in out.items()}
