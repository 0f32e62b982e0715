"""Settings of the discrete ring: the scenario's [discrete] table (no PyBullet, no CasADi).

Public entry point: DiscreteSettings (validated on construction), ENGINES, CONTACTS,
COLLISION_SHAPES, SOLVER_DEFAULTS.  Both rings (cobra_sim.ring, cobra_sim.twin) read it.

One table for both engines, so both rings share one set of defaults: the paper's Simscape ring
(150 elements, contact spring 1e4 N/m, damper 1e3 N·s/m, transition width 1 mm, friction 5,
Simscape's critical velocity 1e-3 m/s, 1 cm contact spheres), at the step and tolerances
measured in docs/guide/rings.md.  Unknown keys are rejected (the message lists the valid ones);
out-of-range values raise ValueError naming the value and its bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cobra_build import SETTINGS

ENGINES = ("pybullet", "twin")
CONTACTS = ("paper", "pybullet")
COLLISION_SHAPES = ("sphere", "box")
#: PyBullet multiplies the friction of the two bodies in contact and caps the product at 10.
MAX_PYBULLET_FRICTION = 10.0
#: most links of one multibody whose motors PyBullet still honours (128 DoF minus the base's 7,
#: minus a margin)
MAX_LINKS_PER_BODY = 120
MAX_PYBULLET_ELEMENTS = 1200
MAX_TWIN_ELEMENTS = 100_000
#: the contact law's fields, in the order of the generated Functions' ``discrete`` vector
LAW_FIELDS = (
    "contact_stiffness",
    "contact_damping",
    "transition_width",
    "friction",
    "critical_velocity",
)
#: the paper's law sums over a window of 2W + 1 distinct elements around the lowest point
MIN_LAW_ELEMENTS = 2 * SETTINGS["contact_windows"][0] + 2
#: box corners use the second window (cobra_derivation.discrete)
MIN_BOX_ELEMENTS = 2 * SETTINGS["contact_windows"][1] + 2
#: (time_step, solver_iterations, links_per_body) of each contact where the table leaves them
#: unset (measured in docs/guide/rings.md): the paper's law on 6 welded bodies of 25 at 0.0625 ms
#: and 15 iterations. At 0.125 ms PyBullet converges on the paper's run (0.13 deg heading RMS
#: from the twin) but not with b held near a circle: a tilt wobble the twin damps in 1 s keeps
#: going, 0.5-0.9 deg RMS at b = 0.20-0.25 m with 30 or 60 iterations (2.3 deg at 0.23 m with
#: 15); 0.0625 ms gives 0.008-0.12 deg. PyBullet's own contact: 1 ms, 60 iterations, 10 of 15.
SOLVER_DEFAULTS = {"paper": (6.25e-5, 15, 25), "pybullet": (1.0e-3, 60, 15)}


@dataclass(frozen=True)
class DiscreteSettings:
    """The [discrete] table.

    Both engines
    ------------
    engine: "pybullet" (150 rigid links on prismatic motors, hosted by PyBullet) or "twin" (the
        engine-free twin: the same elements as point masses on prescribed radii, one body,
        integrated by CVODES; docs/guide/rings.md).
    elements: number of elements N (even, so every element has a diametrically opposite twin at
        the same radius): up to 1200 on PyBullet, 100000 on the twin; at least 18 with the
        paper's law (4 with PyBullet's contact).
    contact: "paper" (the paper's contact law computed by cobra on every element: the default)
        or "pybullet" (PyBullet's own solver contact with k and c turned into ERP/CFM: today's
        ring, kept for comparison; PyBullet engine only).
    sphere_radius: radius r_s (m) of each element's contact sphere, centred on its mass point
        at r_i, in [0, 0.05]; > 0 for contact = "pybullet".
    contact_stiffness (N/m, > 0), contact_damping (N·s/m, >= 0): the normal spring–damper per
        contact point, f_n = s(d, w)(k d + c ḋ).
    transition_width: w (m), in [0, 0.1]: the law's smoothing of the force onset over the
        first w of penetration (0: a step).
    friction: μ, in (0, 100] (<= 10 for contact = "pybullet").
    critical_velocity: v_c (m/s), in (0, 10]: below it friction is viscous, μ f_n |v_t|/v_c
        (Simscape's smooth stick-slip; 1e-3 m/s is Simscape's default, the paper gives none).
    hub_mass (kg, > 0): the light central hub (a point at the CoM on the twin); the elements
        carry the rest of the scenario's mass.
    drop_height: initial clearance (m, >= 0) of the lowest element above the plane; 0 starts
        in contact, rolling without slip, at the height where the springs carry the weight.
    lift_off_duration: how long (s, >= 0) no element may touch the plane before the run counts
        as having lost contact (shorter gaps are bounces off single elements).

    PyBullet engine
    ---------------
    time_step: physics step (s), in (0, 0.01]; unset: 0.0625 ms for contact = "paper", 1 ms
        for contact = "pybullet".
    solver_iterations: constraint-solver iterations per step (1..1000); the motors and the welds
        between sub-hubs go through the solver (too few, and the welds let each sub-body answer
        a contact force alone).  Unset: 15 (paper), 60 (pybullet).
    links_per_body: most elements on one multibody (1..120); the elements are dealt
        round-robin onto ceil(N / links_per_body) multibodies whose light hubs are welded
        together.  Unset: 25 (paper: 6 bodies), 15 (pybullet: 10 bodies).
    friction_anchor: PyBullet's friction anchors (contact = "pybullet" only).
    collision_shape: "sphere" (default) or "box" (the paper's 2 cm × P/N × 1 cm brick; with the
        paper's law each of its 8 corners is a contact point).
    position_gain, velocity_gain: actuator gains of POSITION_CONTROL, in (0, 1].
    max_force: actuator force limit (N), > 0.
    hub_inertia (kg·m², > 0): of the hub.

    Twin engine
    -----------
    rtol, atol: CVODES (BDF) tolerances, in (0, 1e-2]: the defaults 1e-5 and 1e-7 are 0.007 deg
        of heading from rtol 1e-9 over the paper's 4 s (1e-6: 0.0002 deg).
    """

    engine: str = "pybullet"
    elements: int = 150
    contact: str = "paper"
    sphere_radius: float = 0.01
    contact_stiffness: float = 1.0e4
    contact_damping: float = 1.0e3
    transition_width: float = 1.0e-3
    friction: float = 5.0
    critical_velocity: float = 1.0e-3
    hub_mass: float = 0.01
    drop_height: float = 0.0
    lift_off_duration: float = 0.005
    time_step: float | None = None
    solver_iterations: int | None = None
    links_per_body: int | None = None
    friction_anchor: bool = True
    collision_shape: str = "sphere"
    position_gain: float = 1.0
    velocity_gain: float = 1.0
    max_force: float = 500.0
    hub_inertia: float = 1.0e-5
    rtol: float = 1.0e-5
    atol: float = 1.0e-7

    @property
    def step(self) -> float:
        """The PyBullet step (s): time_step, or the contact's default."""
        return self.time_step if self.time_step is not None else SOLVER_DEFAULTS[self.contact][0]

    @property
    def iterations(self) -> int:
        """PyBullet's solver iterations: solver_iterations, or the contact's default."""
        return (
            self.solver_iterations
            if self.solver_iterations is not None
            else SOLVER_DEFAULTS[self.contact][1]
        )

    @property
    def body_size(self) -> int:
        """Elements per multibody: links_per_body, or the contact's default."""
        return (
            self.links_per_body
            if self.links_per_body is not None
            else SOLVER_DEFAULTS[self.contact][2]
        )

    def element_mass(self, ring_mass: float) -> float:
        """m_e (kg): one element's share of the ring's mass (kg) without the hub."""
        return (ring_mass - self.hub_mass) / self.elements

    @property
    def vector(self) -> list[float]:
        """[elements, sphere_radius, hub_mass, *law]: the generated Functions' ``discrete``
        argument (the twin's and the patch model's)."""
        return [float(self.elements), self.sphere_radius, self.hub_mass, *self.law]

    @property
    def law(self) -> list[float]:
        """The LAW_FIELDS' values, in that order."""
        return [getattr(self, name) for name in LAW_FIELDS]

    def __post_init__(self):
        def need(ok: bool, what: str, bound: str):
            if not ok:
                raise ValueError(f"discrete.{what} = {getattr(self, what)!r} {bound}")

        need(self.engine in ENGINES, "engine", f"must be one of {', '.join(ENGINES)}")
        need(self.contact in CONTACTS, "contact", f"must be one of {', '.join(CONTACTS)}")
        top = MAX_TWIN_ELEMENTS if self.engine == "twin" else MAX_PYBULLET_ELEMENTS
        need(
            isinstance(self.elements, int) and 4 <= self.elements <= top,
            "elements",
            f"must be an integer in [4, {top}] on the {self.engine} engine",
        )
        need(self.elements % 2 == 0, "elements", "must be even (opposite elements are mirrored)")
        need(
            self.contact != "paper" or self.elements >= MIN_LAW_ELEMENTS,
            "elements",
            f"must be >= {MIN_LAW_ELEMENTS} with contact = 'paper' (its window holds "
            f"{MIN_LAW_ELEMENTS - 1} elements)",
        )
        for name in (
            "sphere_radius",
            *LAW_FIELDS,
            "hub_mass",
            "drop_height",
            "lift_off_duration",
            "max_force",
            "hub_inertia",
            "rtol",
            "atol",
        ):
            need(
                isinstance(getattr(self, name), (int, float))
                and math.isfinite(getattr(self, name)),
                name,
                "must be a finite number",
            )
        need(0 <= self.sphere_radius <= 0.05, "sphere_radius", "m must lie in [0, 0.05]")
        need(self.contact_stiffness > 0, "contact_stiffness", "N/m must be > 0")
        need(self.contact_damping >= 0, "contact_damping", "N s/m must be >= 0")
        need(0 <= self.transition_width <= 0.1, "transition_width", "m must lie in [0, 0.1]")
        need(0 < self.friction <= 100, "friction", "must lie in (0, 100]")
        need(0 < self.critical_velocity <= 10, "critical_velocity", "m/s must lie in (0, 10]")
        need(self.hub_mass > 0, "hub_mass", "kg must be > 0")
        need(0 <= self.drop_height <= 100, "drop_height", "m must lie in [0, 100]")
        need(0 <= self.lift_off_duration <= 10, "lift_off_duration", "s must lie in [0, 10]")
        need(
            self.time_step is None
            or (isinstance(self.time_step, (int, float)) and 0 < self.time_step <= 0.01),
            "time_step",
            "s must lie in (0, 0.01]",
        )
        need(
            self.solver_iterations is None
            or (isinstance(self.solver_iterations, int) and 1 <= self.solver_iterations <= 1000),
            "solver_iterations",
            "must lie in [1, 1000]",
        )
        need(
            self.links_per_body is None
            or (
                isinstance(self.links_per_body, int)
                and 1 <= self.links_per_body <= MAX_LINKS_PER_BODY
            ),
            "links_per_body",
            f"must be an integer in [1, {MAX_LINKS_PER_BODY}] (PyBullet ignores motors on links "
            "beyond)",
        )
        need(isinstance(self.friction_anchor, bool), "friction_anchor", "must be true or false")
        need(
            self.collision_shape in COLLISION_SHAPES,
            "collision_shape",
            f"must be one of {', '.join(COLLISION_SHAPES)}",
        )
        need(0 < self.position_gain <= 1, "position_gain", "must lie in (0, 1]")
        need(0 < self.velocity_gain <= 1, "velocity_gain", "must lie in (0, 1]")
        need(self.max_force > 0, "max_force", "N must be > 0")
        need(self.hub_inertia > 0, "hub_inertia", "kg m^2 must be > 0")
        need(0 < self.rtol <= 1e-2, "rtol", "must lie in (0, 0.01]")
        need(0 < self.atol <= 1e-2, "atol", "must lie in (0, 0.01]")
        if self.engine == "twin":
            need(
                self.contact == "paper",
                "contact",
                "must be 'paper' on the twin engine (it has no solver contact)",
            )
            need(
                self.collision_shape == "sphere",
                "collision_shape",
                "must be 'sphere' on the twin engine",
            )
        if self.contact == "paper" and self.collision_shape == "box":
            need(
                self.elements >= MIN_BOX_ELEMENTS,
                "elements",
                f"must be >= {MIN_BOX_ELEMENTS} for box elements on the paper's law (their "
                "corners' window)",
            )
        if self.contact == "pybullet":
            need(
                0 < self.friction <= MAX_PYBULLET_FRICTION,
                "friction",
                f"must lie in (0, {MAX_PYBULLET_FRICTION:g}] with contact = 'pybullet' (PyBullet "
                "caps friction at 10)",
            )
            need(
                self.sphere_radius > 0,
                "sphere_radius",
                "m must be > 0 with contact = 'pybullet' (a PyBullet sphere)",
            )
