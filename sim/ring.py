"""The high-fidelity discrete ring in PyBullet: N rigid elements on radial actuators.

Public entry points
-------------------
DiscreteRing(scenario)                 the ring, stepped by hand (the MPC plant; the Ring
                                       interface, cobra_sim.interface):
    .t                                 simulated time (s)
    .step_to(t_end, shape)             step until t_end; shape(t) -> (b, ḃ, b̈) in m, m/s, m/s²
    .estimated_state()                 x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy] from the hub and the
                                       lowest point
    .measure()                         the trajectory.csv columns now (contact quantities averaged
                                       over the steps since the last measure(); NaN before the
                                       first step)
    .lift_off_time                     first sustained loss of contact (s or None)
    .max_tracking_error                worst radial error of the actuators (m)
    .max_weld_error                    worst distance of a sub-hub from the first hub at the
                                       measure() times (m)
    .close()                           (also a context manager)
Its bodies are built by cobra_sim.bodies, its pictures drawn by cobra_sim.render, whole runs
and the engine's choice are cobra_sim.run.

How it is built (docs/guide/rings.md): element i sits at hub angle β_i = 2πi/N on a radial prismatic
joint from a light hub.  A PyBullet multibody holds at most 128 degrees of freedom, so the
elements are dealt round-robin onto ⌈N/links_per_body⌉ bodies whose hubs are welded together.
The plane frame C of the cascade model is PyBullet's world frame: the plane is flat (z = 0) and
gravity is tilted, g = 9.81 (sin α, 0, −cos α).  The hub frame is the body frame B of the cascade
model (ring in its x-y plane), so the z-x-z Euler angles of the hub are θ, ψ, φ directly and
element i sits at the gimbal-frame angle s_i = β_i + φ, where it must be at
r(s_i) = ab/√(b²cos²s_i + a²sin²s_i).

Contact (``[discrete] contact``): "paper" turns the ring–plane collisions off and applies, every
step, the paper's law to the elements of the contact window (cobra_sim.contact), computed by the
generated ``ring_contact_step_w<W>`` from the link states (linearly implicit in the friction,
see its docstring); "pybullet" is PyBullet's own solver contact (k, c as ERP/CFM).
"""

from __future__ import annotations

import math

import numpy as np

from cobra_casadi.geometry import (
    ellipse_radius,
    euler_rates,
    euler_zxz,
    gimbal,
    quat_from_matrix,
    spin,
    unwrap,
)
from cobra_casadi.model import check_shape, load_model
from cobra_casadi.scenario import GRAVITY, Scenario

from .bodies import build_bodies
from .contact import (
    PYBULLET_WINDOWS,
    WINDOWS,
    LiftOff,
    contact_window,
    discrete_vector,
    ring_start,
)
from .interface import measured_row
from .ring_contact import apply_contact_law, contact_buffers, solver_contacts

#: PyBullet's own contact starts the lowest sphere this far in, so the first step has a contact
INITIAL_PENETRATION = 1.0e-4  # m


def _pybullet():
    import pybullet

    return pybullet


class DiscreteRing:
    """The PyBullet ring of ``scenario`` (its [discrete] table), at t = 0 in the common start
    (cobra_sim.contact.RingStart).  ``b_range`` (m): the span of b the run will command, which
    sets the contact window (default: the scenario's input)."""

    engine = "pybullet"

    def __init__(self, scenario: Scenario, b_range=None):
        if not isinstance(scenario, Scenario):
            raise TypeError(f"DiscreteRing() takes a Scenario, got {type(scenario).__name__}")
        if scenario.discrete.engine != "pybullet":
            scenario = scenario.with_updates({"discrete.engine": "pybullet"})
        p = _pybullet()
        self.p = p
        self.scenario = scenario
        self.settings = cfg = scenario.discrete
        self.model = load_model()
        ring = scenario.ring
        if not cfg.hub_mass < ring.mass:
            raise ValueError(
                f"discrete.hub_mass = {cfg.hub_mass} kg must be below ring.mass = {ring.mass} kg"
            )
        self.mass = ring.mass
        self.perimeter = ring.perimeter
        self.n = cfg.elements
        self.dt = cfg.step
        self.paper = cfg.contact == "paper"
        self.params = np.array(scenario.params())
        self.discrete = np.array(discrete_vector(scenario))
        if self.paper:
            # the box's corners: one generated window; spheres: the smallest that covers the patch
            self.window = (
                WINDOWS[1]
                if cfg.collision_shape == "box"
                else contact_window(scenario, b_range, windows=PYBULLET_WINDOWS)
            )
            kind = "box8_" if cfg.collision_shape == "box" else ""
            self._contact_step = self.model.function(f"ring_contact_step_{kind}w{self.window}")
        self.alpha = math.radians(scenario.slope.angle_deg)
        self.gravity = GRAVITY * np.array([math.sin(self.alpha), 0.0, -math.cos(self.alpha)])
        self.element_mass = cfg.element_mass(ring.mass)
        self.beta = 2 * math.pi * np.arange(self.n) / self.n
        self.n_bodies = -(-self.n // cfg.body_size)
        # element i goes to body i % n_bodies, as link i // n_bodies
        self.groups = [np.arange(k, self.n, self.n_bodies) for k in range(self.n_bodies)]
        self.cid = p.connect(p.DIRECT)
        self._closed = False
        try:
            build_bodies(self)
            if self.paper:
                contact_buffers(self)
            self._set_initial_state()
        except Exception:
            self.close()
            raise

    # --- construction: cobra_sim.bodies ---------------------------------------------------------
    def _set_initial_state(self):
        p, cid, sc = self.p, self.cid, self.scenario
        start = ring_start(sc)
        theta, psi, phi = start.theta, start.psi, start.phi
        a, b, da, db = start.a, start.b, start.da, start.db
        self._shape = (a, b, da, db, start.ddb)
        com, v, omega = start.com, start.velocity, start.omega
        if not self.paper and self.settings.drop_height == 0:
            # PyBullet's contact: the lowest sphere INITIAL_PENETRATION in, not at the law's sink
            com = com + np.array([0.0, 0.0, start.sink - INITIAL_PENETRATION])
        G = gimbal(theta, psi)
        quat = quat_from_matrix(G @ spin(phi))
        dphi = sc.initial_state()[5]
        r, dr_ds, dr_da, dr_db = ellipse_radius(self.beta + phi, a, b)
        rdot = dr_ds * dphi + dr_da * da + dr_db * db
        for body, idx in zip(self.bodies, self.groups):
            p.resetBasePositionAndOrientation(body, com.tolist(), quat, physicsClientId=cid)
            p.resetBaseVelocity(body, v.tolist(), omega.tolist(), physicsClientId=cid)
            for j, i in enumerate(idx):
                p.resetJointState(body, j, float(r[i]), float(rdot[i]), physicsClientId=cid)
        self.t = 0.0
        self._step_count = 0
        self._psi_prev, self._phi_prev = float(psi), float(phi)
        self._read_hub()
        self._reset_accumulators()
        self._lift_off = LiftOff(self.settings.lift_off_duration, self.dt)
        self.max_tracking_error = 0.0
        self.max_weld_error = 0.0

    # --- state ----------------------------------------------------------------------------------
    def _read_hub(self):
        """Hub pose and Euler angles (unwrapped) and rates, cached for this step."""
        p, cid, body = self.p, self.cid, self.bodies[0]
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        v, w = p.getBaseVelocity(body, physicsClientId=cid)
        R = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        theta, psi, phi = euler_zxz(R)
        psi, phi = unwrap(psi, self._psi_prev), unwrap(phi, self._phi_prev)
        self._psi_prev, self._phi_prev = psi, phi
        w = np.array(w)
        dtheta, dpsi, dphi = euler_rates(w, theta, psi)
        self.hub = {
            "pos": np.array(pos),
            "vel": np.array(v),
            "omega": w,
            "R": R,
            "euler": (theta, psi, phi),
            "rates": (dtheta, dpsi, dphi),
        }

    def estimated_state(self) -> np.ndarray:
        """x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy] in the cascade convention, from the hub's pose and
        velocities; p_c is the lowest point of the spheres on the commanded ellipse."""
        theta, psi, phi = self.hub["euler"]
        dtheta, dpsi, dphi = self.hub["rates"]
        pc = self._lowest_point()
        return np.array([theta, psi, phi, dtheta, dpsi, dphi, pc[0], pc[1]])

    def _lowest_point(self):
        b = self._shape[1]
        gy = self.hub["R"] @ spin(-self.hub["euler"][2])[:, 1]  # G-y = R Rz(−φ) e_y
        return self.hub["pos"] - b * gy - np.array([0.0, 0.0, self.settings.sphere_radius])

    # --- stepping -------------------------------------------------------------------------------
    def step_to(self, t_end: float, shape) -> None:
        """Step until ``t_end`` (s, rounded to whole steps), commanding b(t), ḃ, b̈ = shape(t).

        ``shape`` is called once, with the array of the steps' end times (a callback for
        scalars only is called per step)."""
        if not math.isfinite(t_end):
            raise ValueError(f"t_end = {t_end!r} is not finite")
        n_steps = round((t_end - self.t) / self.dt)
        if n_steps < 0:
            raise ValueError(f"t_end = {t_end} s lies before the ring's time t = {self.t} s")
        if n_steps == 0:
            return
        times = (self._step_count + 1 + np.arange(n_steps)) * self.dt
        try:
            b, db, ddb = (
                np.broadcast_to(np.asarray(v, dtype=float), times.shape) for v in shape(times)
            )
        except TypeError:
            b, db, ddb = np.array([[float(v) for v in shape(float(t))] for t in times]).T
        check_shape(b, self.perimeter, what="commanded b")
        a, dadb = (
            np.array(v).ravel()
            for v in self.model.mapped("semi_axis_a", n_steps)(
                b[None, :], np.full((1, n_steps), self.perimeter)
            )
        )
        for k in range(n_steps):
            self._step(
                float(a[k]), float(b[k]), float(dadb[k] * db[k]), float(db[k]), float(ddb[k])
            )

    def _step(self, a, b, da, db, ddb):
        """One step to the shape (a, b, ȧ, ḃ, b̈) at its end."""
        p, cid, cfg, dt = self.p, self.cid, self.settings, self.dt
        if self.paper:
            apply_contact_law(self)
        # where the hub's spin will have carried every element at the end of the step
        phi_next = self.hub["euler"][2] + self.hub["rates"][2] * dt
        dphi = self.hub["rates"][2]
        r, dr_ds, dr_da, dr_db = ellipse_radius(self.beta + phi_next, a, b)
        rdot = dr_ds * dphi + dr_da * da + dr_db * db
        # POSITION_CONTROL ends the step at target + target_velocity·dt (gains 1): so command
        # r(t + dt) − ṙ dt
        target = r - rdot * dt
        for body, idx, joints in zip(self.bodies, self.groups, self.joint_indices):
            m = len(idx)
            p.setJointMotorControlArray(
                body,
                joints,
                p.POSITION_CONTROL,
                targetPositions=target[idx].tolist(),
                targetVelocities=rdot[idx].tolist(),
                forces=[cfg.max_force] * m,
                positionGains=[cfg.position_gain] * m,
                velocityGains=[cfg.velocity_gain] * m,
                physicsClientId=cid,
            )
        p.stepSimulation(physicsClientId=cid)
        self._step_count += 1
        self.t = self._step_count * dt
        self._shape = (a, b, da, db, ddb)
        self._read_hub()
        if not self.paper:
            self._accumulate(*solver_contacts(self))

    def _accumulate(self, force, cop, touching, pivot, clearance):
        """One step's contact into the interval's means (the force of the coming step, for the
        law)."""
        acc = self._acc
        acc["steps"] += 1
        acc["force"] += force
        acc["contacts"] += touching
        acc["pivot"] += pivot
        if math.isfinite(clearance):
            acc["clearance"] = min(acc["clearance"], clearance)
        self._lift_off.update(self.t, touching)
        if touching == 0:
            acc["airborne"] += 1
        else:
            acc["cop"] += force[2] * np.asarray(cop)
            acc["cop_weight"] += force[2]

    def _tracking_error(self):
        """Worst |q_i − r_i| (m) of the actuators now (at every measure(): querying all joints
        every step would cost more than the contact law)."""
        p, cid = self.p, self.cid
        a, b = self._shape[:2]
        r = ellipse_radius(self.beta + self.hub["euler"][2], a, b)[0]
        worst = 0.0
        for body, idx, joints in zip(self.bodies, self.groups, self.joint_indices):
            q = np.array([s[0] for s in p.getJointStates(body, joints, physicsClientId=cid)])
            worst = max(worst, float(np.max(np.abs(q - r[idx]))))
        self.max_tracking_error = max(self.max_tracking_error, worst)
        return worst

    def _reset_accumulators(self):
        self._acc = {
            "steps": 0,
            "force": np.zeros(3),
            "contacts": 0,
            "airborne": 0,
            "cop": np.zeros(2),
            "cop_weight": 0.0,
            "pivot": 0.0,
            "clearance": math.inf,
        }

    @property
    def lift_off_time(self):
        """Start (s) of the first interval of at least lift_off_duration with no element touching
        the plane, or None."""
        return self._lift_off.time

    # --- measurement ----------------------------------------------------------------------------
    def _check_welds(self):
        """Worst distance (m) of a sub-hub from the first hub so far: how rigid the welds are."""
        p, cid = self.p, self.cid
        for body in self.bodies[1:]:
            pos = np.array(p.getBasePositionAndOrientation(body, physicsClientId=cid)[0])
            self.max_weld_error = max(
                self.max_weld_error, float(np.linalg.norm(pos - self.hub["pos"]))
            )

    def _links(self):
        """Positions, velocities (world) and angular velocities of every element, in element
        order."""
        p, cid = self.p, self.cid
        pos = np.zeros((self.n, 3))
        vel = np.zeros((self.n, 3))
        omg = np.zeros((self.n, 3))
        for body, idx, joints in zip(self.bodies, self.groups, self.joint_indices):
            states = p.getLinkStates(
                body, joints, computeLinkVelocity=1, computeForwardKinematics=1, physicsClientId=cid
            )
            pos[idx] = [s[0] for s in states]
            vel[idx] = [s[6] for s in states]
            omg[idx] = [s[7] for s in states]
        return pos, vel, omg

    def measure(self) -> dict:
        """The trajectory.csv columns (plus EXTRA_COLUMNS) now.

        Contact force, contact point, contacts, pivot torque, window clearance and lift-off
        describe the steps since the previous measure() (mean force, mean number of touching
        elements, mean pivot torque, smallest clearance of the window's edge elements, fraction
        of steps with no element touching); the tracking error is the worst actuator's now;
        shape columns are the commanded ellipse.  Calling measure() starts a new interval.
        """
        theta, psi, phi = self.hub["euler"]
        dtheta, dpsi, dphi = self.hub["rates"]
        a, b, da, db, ddb = self._shape
        pos, vel, omg = self._links()
        self._check_welds()
        me, mh = self.element_mass, self.settings.hub_mass
        com = (me * pos.sum(axis=0) + mh * self.hub["pos"]) / self.mass
        vcom = (me * vel.sum(axis=0) + mh * self.hub["vel"]) / self.mass
        travel = -np.array([math.cos(psi), math.sin(psi), 0.0])
        local = (pos - com) @ gimbal(theta, psi)  # element positions in G
        I1 = me * float(np.sum(local[:, 1] ** 2 + local[:, 2] ** 2))
        I2 = me * float(np.sum(local[:, 0] ** 2 + local[:, 2] ** 2))
        I3 = me * float(np.sum(local[:, 0] ** 2 + local[:, 1] ** 2))
        kinetic = 0.5 * me * float(np.sum(vel**2)) + 0.5 * mh * float(
            self.hub["vel"] @ self.hub["vel"]
        )
        # the small elements' own spin
        kinetic += 0.5 * float(np.sum(omg**2 * self.element_inertia.mean()))
        acc = self._acc
        if acc["steps"]:
            force = acc["force"] / acc["steps"]
            contacts = acc["contacts"] / acc["steps"]
            lift = acc["airborne"] / acc["steps"]
            pivot = acc["pivot"] / acc["steps"]
        else:  # no step since the last measure (t = 0): nothing to average yet
            force, contacts, lift, pivot = np.full(3, np.nan), np.nan, np.nan, np.nan
        pc = self._lowest_point()
        cop = acc["cop"] / acc["cop_weight"] if acc["cop_weight"] > 0 else pc
        clearance = acc["clearance"] if math.isfinite(acc["clearance"]) else np.nan
        row = measured_row(
            t=self.t,
            euler=(theta, psi, phi),
            rates=(dtheta, dpsi, dphi),
            heading=psi - math.pi,
            tilt=theta - math.pi / 2,
            com=com,
            cop=cop,
            speed=float(vcom @ travel),
            shape=(a, b, da, db, ddb),
            force=force,
            lowest=pc,
            inertia=(I1, I2, I3),
            kinetic_energy=kinetic,
            potential_energy=-self.mass * float(self.gravity @ com),
            contacts=contacts,
            tracking_error_mm=1000.0 * self._tracking_error(),
            lift_off=lift,
            pivot_torque=pivot,
            clearance=clearance,
        )
        self._reset_accumulators()
        return row

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self.p.disconnect(physicsClientId=self.cid)
            except Exception:  # already gone
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
