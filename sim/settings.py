"""Settings of the PyBullet discrete ring: the scenario's [discrete] table (no PyBullet import).

Every key is optional; the defaults below are the paper's Simscape ring (150 elements, contact
spring 1e4 N/m, damper 1e3 N·s/m, friction 5) at the step and solver settings measured in
docs/discrete.md.  Unknown keys are rejected (the message lists the valid ones); out-of-range
values raise ValueError naming the value and its bound.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

COLLISION_SHAPES = ("sphere", "box")
#: PyBullet multiplies the friction of the two bodies in contact and caps the product at 10.
MAX_FRICTION = 10.0
#: most links of one multibody whose motors PyBullet still honours (128 DoF minus the base's 7, minus a margin)
MAX_LINKS_PER_BODY = 120


@dataclass(frozen=True)
class DiscreteSettings:
    """The [discrete] table.

    elements: number of rigid elements N (even, so every element has a diametrically opposite
        twin at the same radius; 4..1200).
    time_step: physics step (s), in (0, 0.01].
    solver_iterations: PyBullet constraint-solver iterations per step (1..1000).
    links_per_body: most elements on one multibody (1..120).  The elements are dealt round-robin
        onto ceil(N / links_per_body) multibodies whose light hubs are welded together (a
        multibody holds at most 128 degrees of freedom).  The solver's cost per step grows with
        (constraint rows x links) of each body, so small bodies are faster: 150 elements cost
        3.7 / 2.9 / 2.2 / 1.7 / 1.6 / 1.9 s wall per simulated second with 2 / 3 / 5 / 10 / 15 /
        25 bodies; with 50 or more bodies the welds go soft (tracking error > 1 mm).
    friction_anchor: PyBullet's friction anchors on the elements (True, default): a sticking
        element's contact point is held in place at the position level, so the slip that the
        iterative solver leaves at the velocity level does not accumulate.  Without them the
        heading depends on the step and the iteration count by several degrees (docs/discrete.md).
    collision_shape: "sphere" (radius 1 cm, one contact point per element: the thin-ring
        assumption of the cascade model; default) or "box" (the paper's 2 cm × P/N × 1 cm brick).
    position_gain, velocity_gain: actuator gains of PyBullet's POSITION_CONTROL, in (0, 1];
        1, 1 makes each actuator reach its commanded radius at the end of every step.
    max_force: actuator force limit (N), > 0.
    contact_stiffness (N/m, > 0), contact_damping (N·s/m, >= 0): the paper's normal
        spring–damper, per contact point (PyBullet maps them to ERP/CFM each step).
    friction: Coulomb coefficient of the element–plane contact, in (0, 10].
    hub_mass (kg, > 0), hub_inertia (kg·m², > 0): the light central hub (total over the welded
        sub-hubs); the elements carry the rest of the scenario's mass.
    drop_height: initial clearance (m, >= 0) of the lowest element above the plane; 0 starts
        in contact, rolling without slip (a positive value drops the ring: lift-off tests).
    lift_off_duration: how long (s, >= 0) no element may touch the plane before the run counts
        as having lost contact (shorter gaps are bounces off single elements; lift_off in
        trajectory.csv shows them as the fraction of steps without contact).
    """

    elements: int = 150
    time_step: float = 1.0 / 1000.0
    solver_iterations: int = 60
    links_per_body: int = 15
    friction_anchor: bool = True
    collision_shape: str = "sphere"
    position_gain: float = 1.0
    velocity_gain: float = 1.0
    max_force: float = 500.0
    contact_stiffness: float = 1.0e4
    contact_damping: float = 1.0e3
    friction: float = 5.0
    hub_mass: float = 0.01
    hub_inertia: float = 1.0e-5
    drop_height: float = 0.0
    lift_off_duration: float = 0.005

    def __post_init__(self):
        def need(ok: bool, what: str, bound: str):
            if not ok:
                raise ValueError(f"discrete.{what} = {getattr(self, what)!r} {bound}")

        need(isinstance(self.elements, int) and 4 <= self.elements <= 1200, "elements", "must be an integer in [4, 1200]")
        need(self.elements % 2 == 0, "elements", "must be even (opposite elements are mirrored)")
        need(0 < self.time_step <= 0.01, "time_step", "s must lie in (0, 0.01]")
        need(1 <= self.solver_iterations <= 1000, "solver_iterations", "must lie in [1, 1000]")
        need(isinstance(self.links_per_body, int) and 1 <= self.links_per_body <= MAX_LINKS_PER_BODY, "links_per_body",
             f"must be an integer in [1, {MAX_LINKS_PER_BODY}] (PyBullet ignores motors on links beyond)")
        need(isinstance(self.friction_anchor, bool), "friction_anchor", "must be true or false")
        need(self.collision_shape in COLLISION_SHAPES, "collision_shape", f"must be one of {', '.join(COLLISION_SHAPES)}")
        need(0 < self.position_gain <= 1, "position_gain", "must lie in (0, 1]")
        need(0 < self.velocity_gain <= 1, "velocity_gain", "must lie in (0, 1]")
        need(self.max_force > 0, "max_force", "N must be > 0")
        need(self.contact_stiffness > 0, "contact_stiffness", "N/m must be > 0")
        need(self.contact_damping >= 0, "contact_damping", "N s/m must be >= 0")
        need(0 < self.friction <= MAX_FRICTION, "friction", f"must lie in (0, {MAX_FRICTION:g}] (PyBullet caps friction at 10)")
        need(self.hub_mass > 0, "hub_mass", "kg must be > 0")
        need(self.hub_inertia > 0, "hub_inertia", "kg m^2 must be > 0")
        need(0 <= self.drop_height <= 100, "drop_height", "m must lie in [0, 100]")
        need(0 <= self.lift_off_duration <= 10, "lift_off_duration", "s must lie in [0, 10]")
        for name in ("time_step", "drop_height", "lift_off_duration", "max_force", "contact_stiffness", "contact_damping", "friction", "hub_mass", "hub_inertia"):
            need(math.isfinite(getattr(self, name)), name, "must be finite")
