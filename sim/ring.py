"""The high-fidelity discrete ring in PyBullet: N rigid elements on radial actuators.

Public entry points
-------------------
DiscreteRing(scenario)                 the ring, stepped by hand (the MPC plant):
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
    .render(width, height)             an RGB image (TinyRenderer)
    .close()                           (also a context manager)
scenario_shape(scenario)               shape(t) of the scenario's input, for step_to.
simulate_discrete(scenario, progress=True, on_sample=None) -> Trajectory   a whole run, on the
                                       scenario's engine ([discrete] engine: this ring or the twin).
make_ring(scenario, b_range=None)      the ring object of the scenario's engine.

How it is built (docs/discrete.md): element i sits at hub angle β_i = 2πi/N on a radial prismatic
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
import time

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
from cobra_casadi.trajectory import Trajectory

from .contact import (
    INTERVAL_COLUMNS,
    PYBULLET_WINDOWS,
    WINDOWS,
    LiftOff,
    WindowTooSmall,
    contact_window,
    discrete_vector,
    ring_columns,
    ring_start,
    simulated_time_bar,
)

#: the paper's element: 2 cm radial × P/N tangential × 1 cm thick (the box's inertia for both
#: shapes)
ELEMENT_RADIAL = 0.02
ELEMENT_THICKNESS = 0.01
#: PyBullet's own contact starts the lowest sphere this far in, so the first step has a contact
INITIAL_PENETRATION = 1.0e-4  # m
WELD_MAX_FORCE = 1.0e6
WELD_ERP = 0.8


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
            self._build()
            if self.paper:
                self._contact_buffers()
            self._set_initial_state()
        except Exception:
            self.close()
            raise

    # --- construction ---------------------------------------------------------------------------
    def _build(self):
        p, cfg, cid = self.p, self.settings, self.cid
        p.setGravity(*self.gravity, physicsClientId=cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.dt,
            numSolverIterations=cfg.iterations,
            numSubSteps=0,
            enableConeFriction=1,
            deterministicOverlappingPairs=1,
            physicsClientId=cid,
        )
        plane_col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        plane_vis = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=[500, 500, 0.001],
            rgbaColor=[0.82, 0.85, 0.8, 1],
            visualFramePosition=[0, 0, -0.001],
            physicsClientId=cid,
        )
        self.plane = p.createMultiBody(0, plane_col, plane_vis, physicsClientId=cid)
        # friction multiplies across the pair: the plane carries 1, the elements the coefficient;
        # stiffness and damping on the elements only (they would combine in series / add).
        p.changeDynamics(self.plane, -1, lateralFriction=1.0, restitution=0.0, physicsClientId=cid)
        p.setCollisionFilterGroupMask(self.plane, -1, 1, 2, physicsClientId=cid)

        tangential = self.perimeter / self.n
        half = np.array([ELEMENT_RADIAL / 2, tangential / 2, ELEMENT_THICKNESS / 2])
        # the box's corners in the element frame (x radial, y tangential, z along the ring normal)
        self.corners = half * np.array(
            [[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float
        )
        rs = max(cfg.sphere_radius, 1e-3)  # a visible marker also for r_s = 0
        if cfg.collision_shape == "box":
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=cid)
            vis = p.createVisualShape(
                p.GEOM_BOX,
                halfExtents=half.tolist(),
                rgbaColor=[0.15, 0.35, 0.8, 1],
                physicsClientId=cid,
            )
        else:
            col = p.createCollisionShape(p.GEOM_SPHERE, radius=rs, physicsClientId=cid)
            vis = p.createVisualShape(
                p.GEOM_SPHERE, radius=rs, rgbaColor=[0.15, 0.35, 0.8, 1], physicsClientId=cid
            )
        if self.paper:
            col = -1  # the law replaces PyBullet's contact: no collision shapes at all
        mark = p.createVisualShape(
            p.GEOM_SPHERE, radius=rs, rgbaColor=[0.9, 0.5, 0.1, 1], physicsClientId=cid
        )
        hub_vis = p.createVisualShape(
            p.GEOM_SPHERE, radius=0.02, rgbaColor=[0.3, 0.3, 0.3, 1], physicsClientId=cid
        )
        # the same brick inertia for both collision shapes: only the contact geometry differs
        me = self.element_mass
        lx, ly, lz = ELEMENT_RADIAL, tangential, ELEMENT_THICKNESS
        self.element_inertia = np.array(
            [me / 12 * (ly**2 + lz**2), me / 12 * (lx**2 + lz**2), me / 12 * (lx**2 + ly**2)]
        )
        hub_mass = cfg.hub_mass / self.n_bodies
        self.bodies = []
        for k, idx in enumerate(self.groups):
            m = len(idx)
            body = p.createMultiBody(
                baseMass=hub_mass,
                baseCollisionShapeIndex=-1,
                baseVisualShapeIndex=hub_vis if k == 0 else -1,
                basePosition=[0, 0, 1.0],
                linkMasses=[me] * m,
                linkCollisionShapeIndices=[col] * m,
                linkVisualShapeIndices=[mark if i % max(1, self.n // 8) == 0 else vis for i in idx],
                linkPositions=[[0, 0, 0]] * m,
                linkOrientations=[
                    p.getQuaternionFromEuler([0, 0, float(self.beta[i])]) for i in idx
                ],
                linkInertialFramePositions=[[0, 0, 0]] * m,
                linkInertialFrameOrientations=[[0, 0, 0, 1]] * m,
                linkParentIndices=[0] * m,
                linkJointTypes=[p.JOINT_PRISMATIC] * m,
                linkJointAxis=[[1, 0, 0]] * m,
                physicsClientId=cid,
            )
            if p.getNumJoints(body, physicsClientId=cid) != m:
                raise RuntimeError(
                    f"PyBullet kept {p.getNumJoints(body, physicsClientId=cid)} of {m} links"
                )
            p.changeDynamics(
                body,
                -1,
                linearDamping=0.0,
                angularDamping=0.0,
                localInertiaDiagonal=[cfg.hub_inertia / self.n_bodies] * 3,
                physicsClientId=cid,
            )
            p.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=cid)
            for j in range(m):
                if self.paper:
                    p.changeDynamics(
                        body,
                        j,
                        jointDamping=0.0,
                        linearDamping=0.0,
                        angularDamping=0.0,
                        localInertiaDiagonal=list(self.element_inertia),
                        physicsClientId=cid,
                    )
                else:
                    p.changeDynamics(
                        body,
                        j,
                        lateralFriction=cfg.friction,
                        restitution=0.0,
                        contactStiffness=cfg.contact_stiffness,
                        contactDamping=cfg.contact_damping,
                        jointDamping=0.0,
                        linearDamping=0.0,
                        angularDamping=0.0,
                        localInertiaDiagonal=list(self.element_inertia),
                        frictionAnchor=int(cfg.friction_anchor),
                        physicsClientId=cid,
                    )
                    p.setCollisionFilterGroupMask(body, j, 2, 1, physicsClientId=cid)
                # no joint motor until the first step commands one
                p.setJointMotorControl2(body, j, p.VELOCITY_CONTROL, force=0, physicsClientId=cid)
            self.bodies.append(body)
        for body in self.bodies[1:]:
            weld = p.createConstraint(
                self.bodies[0],
                -1,
                body,
                -1,
                p.JOINT_FIXED,
                [0, 0, 0],
                [0, 0, 0],
                [0, 0, 0],
                physicsClientId=cid,
            )
            p.changeConstraint(weld, maxForce=WELD_MAX_FORCE, erp=WELD_ERP, physicsClientId=cid)
        self.joint_indices = [list(range(len(idx))) for idx in self.groups]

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
            self._apply_contact_law()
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
            self._accumulate(*self._solver_contacts())

    def _window(self):
        """Element indices of the contact window's slots, as the generated step orders them:
        slot j holds the element at G-angle −π/2 + δ + jΔβ (cobra_derivation.discrete)."""
        step = 2 * math.pi / self.n
        shift = math.floor((self.hub["euler"][2] + math.pi / 2) / step + 0.5)
        return [(j - shift) % self.n for j in range(-self.window, self.window + 1)]

    def _contact_buffers(self):
        """The generated contact step with its arguments and results in numpy arrays (CasADi's
        buffer interface: no conversion per call).  Arrays are C-ordered point by point, which
        is CasADi's column-major 3 × P."""
        S, K = (
            2 * self.window + 1,
            len(self.corners) if self.settings.collision_shape == "box" else 1,
        )
        buf, evaluate = self._contact_step.buffer()
        arrays = {
            "x": np.zeros(12),
            "shape": np.zeros(3),
            "params": self.params.copy(),
            "discrete": self.discrete.copy(),
            "points": np.zeros((S * K, 3)),
            "velocities": np.zeros((S * K, 3)),
            "offsets": np.zeros((S * K, 3)),
            "dt": np.array([self.dt]),
        }
        results = {"forces": np.zeros((S * K, 3)), "patch": np.zeros(8)}
        for i, name in enumerate(arrays):
            buf.set_arg(i, memoryview(arrays[name]))
        for i, name in enumerate(results):
            buf.set_res(i, memoryview(results[name]))
        self._buffers = (buf, evaluate, arrays, results, S, K)

    def _apply_contact_law(self):
        """The law's forces on the window's elements for the coming step, from their link states."""
        p, cid, cfg = self.p, self.cid, self.settings
        _, evaluate, args, res, S, K = self._buffers
        idx = self._window()
        by_body = {}
        for slot, i in enumerate(idx):
            by_body.setdefault(i % self.n_bodies, []).append((slot, i // self.n_bodies))
        pos, vel, omg, rot = np.empty((S, 3)), np.empty((S, 3)), np.empty((S, 3)), np.empty((S, 4))
        for k, links in by_body.items():
            states = p.getLinkStates(
                self.bodies[k],
                [link for _, link in links],
                computeLinkVelocity=1,
                physicsClientId=cid,
            )
            for (slot, _), st in zip(links, states):
                pos[slot], rot[slot], vel[slot], omg[slot] = st[0], st[1], st[6], st[7]
        if K > 1:
            R = np.array([p.getMatrixFromQuaternion(q) for q in rot]).reshape(S, 3, 3)
            offsets = np.einsum("sij,kj->ski", R, self.corners)  # S × 8 × 3
        else:
            offsets = np.broadcast_to(np.array([0.0, 0.0, -cfg.sphere_radius]), (S, 1, 3))
        args["offsets"][:] = offsets.reshape(S * K, 3)
        args["points"][:] = (pos[:, None, :] + offsets).reshape(S * K, 3)
        args["velocities"][:] = (vel[:, None, :] + np.cross(omg[:, None, :], offsets)).reshape(
            S * K, 3
        )
        hub = self.hub
        args["x"][:3] = hub["euler"]
        args["x"][3:6], args["x"][6:9], args["x"][9:12] = hub["pos"], hub["vel"], hub["omega"]
        args["shape"][:] = self._shape[1], self._shape[3], self._shape[4]
        evaluate()
        forces, patch = res["forces"], res["patch"]
        if patch[7] <= 0:
            tilt = math.degrees(hub["euler"][0] - math.pi / 2)
            raise WindowTooSmall.at("discrete ring", S, self.t, tilt)
        points = args["points"]
        for k in np.nonzero(forces[:, 2] > 0)[0]:
            i = idx[k // K]
            p.applyExternalForce(
                self.bodies[i % self.n_bodies],
                i // self.n_bodies,
                forces[k].tolist(),
                points[k].tolist(),
                p.WORLD_FRAME,
                physicsClientId=cid,
            )
        self._accumulate(
            patch[:3].copy(), patch[3:5].copy(), int(patch[5]), float(patch[6]), float(patch[7])
        )

    def _solver_contacts(self):
        """PyBullet's own contact points with the plane: force, centre of pressure, count, pivot."""
        p, cid = self.p, self.cid
        points, forces = [], []
        for body in self.bodies:
            for c in p.getContactPoints(bodyA=body, bodyB=self.plane, physicsClientId=cid):
                if c[9] > 0.0:
                    points.append(c[6])
                    forces.append(
                        c[9] * np.array(c[7]) + c[10] * np.array(c[11]) + c[12] * np.array(c[13])
                    )
        if not forces:
            return np.zeros(3), self._lowest_point()[:2], 0, 0.0, math.nan
        points, forces = np.array(points), np.array(forces)
        total = forces.sum(axis=0)
        cop = (forces[:, 2] @ points[:, :2]) / total[2]
        arm = points[:, :2] - cop
        return (
            total,
            cop,
            len(forces),
            float(np.sum(arm[:, 0] * forces[:, 1] - arm[:, 1] * forces[:, 0])),
            math.nan,
        )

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
        normal = float(force[2])
        friction = math.hypot(force[0], force[1])
        out = {
            "t": self.t,
            "heading_deg": math.degrees(psi - math.pi),
            "tilt_deg": math.degrees(theta - math.pi / 2),
            "spin_rate": dphi,
            "heading_rate": dpsi,
            "tilt_rate": dtheta,
            "com_x": com[0],
            "com_y": com[1],
            "com_z": com[2],
            "contact_x": cop[0],
            "contact_y": cop[1],
            "speed": float(vcom @ travel),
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
            "pc_x": pc[0],
            "pc_y": pc[1],
            "da": da,
            "db": db,
            "ddb": ddb,
            "I1": I1,
            "I2": I2,
            "I3": I3,
            "kinetic_energy": kinetic,
            "potential_energy": -self.mass * float(self.gravity @ com),
            "contacts": contacts,
            "tracking_error_mm": 1000.0 * self._tracking_error(),
            "lift_off": lift,
            "pivot_torque": pivot,
            "window_clearance_mm": 1000.0 * acc["clearance"]
            if math.isfinite(acc["clearance"])
            else np.nan,
        }
        self._reset_accumulators()
        return {k: float(v) for k, v in out.items()}

    # --- rendering ------------------------------------------------------------------------------
    def render(self, width: int = 480, height: int = 360, distance: float = 1.1) -> np.ndarray:
        """RGB image (height × width × 3, uint8) from PyBullet's TinyRenderer, looking at the hub
        from behind-left with the true vertical (against gravity) up, so the slope shows."""
        p, cid = self.p, self.cid
        target = self.hub["pos"]
        up = -self.gravity / GRAVITY
        psi = self.hub["euler"][1]
        travel = -np.array([math.cos(psi), math.sin(psi), 0.0])
        side = np.cross(up, travel)
        eye = target - 0.9 * distance * travel + 0.45 * distance * side + 0.35 * distance * up
        view = p.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist(), physicsClientId=cid)
        proj = p.computeProjectionMatrixFOV(50, width / height, 0.05, 50, physicsClientId=cid)
        img = p.getCameraImage(
            width, height, view, proj, renderer=p.ER_TINY_RENDERER, shadow=0, physicsClientId=cid
        )
        rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))
        return rgba[:, :, :3].copy()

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


def scenario_shape(scenario: Scenario):
    """shape(t) -> (b, ḃ, b̈) of the scenario's input at a time or an array of times, for step_to."""
    from cobra_casadi.scenario import shape_signal

    signal = scenario.signal_vector()

    def shape(t):
        b, db, ddb = shape_signal(t, signal)
        return (b, db, ddb) if np.ndim(t) else (float(b[0]), float(db[0]), float(ddb[0]))

    return shape


def make_ring(scenario: Scenario, b_range=None):
    """The discrete ring of the scenario's engine: DiscreteRing (PyBullet) or TwinRing."""
    if scenario.discrete.engine == "twin":
        from .twin import TwinRing

        return TwinRing(scenario, b_range)
    return DiscreteRing(scenario, b_range)


def simulate_discrete(scenario: Scenario, progress: bool = True, on_sample=None) -> Trajectory:
    """Run ``scenario`` on the discrete ring of its engine; outputs on the scenario's output grid.

    ``on_sample(ring)`` (optional, PyBullet only) is called at every output time (e.g. to render
    frames).  The contact columns of the t = 0 row repeat the first interval's (nothing touches
    before a step).  ``contact_loss_time`` is the start of the first time span of at least
    [discrete] lift_off_duration with no element touching the plane (ballistic flight).
    """
    if scenario.discrete.engine == "twin":
        from .twin import simulate_twin

        return simulate_twin(scenario, progress=progress)
    times = scenario.output_times()
    shape = scenario_shape(scenario)
    rows = []
    wall0 = time.perf_counter()
    bar = simulated_time_bar(scenario, "discrete", progress)
    with DiscreteRing(scenario) as ring:
        for k, t in enumerate(times):
            ring.step_to(t, shape)
            rows.append(ring.measure())
            if on_sample is not None:
                on_sample(ring)
            if k:
                wall = time.perf_counter() - wall0
                bar.update(float(t - times[k - 1]))
                bar.set_postfix_str(f"real-time factor {ring.t / wall:.3f}", refresh=False)
        bar.close()
        wall = time.perf_counter() - wall0
        # the clearance, too, is a minimum over the steps of the interval
        columns = ring_columns(rows, (*INTERVAL_COLUMNS, "window_clearance_mm"))
        cfg = ring.settings
        stats = {
            "engine": "pybullet",
            "contact": cfg.contact,
            "window": getattr(ring, "window", None),
            "critical_velocity": cfg.critical_velocity,
            "elements": ring.n,
            "bodies": ring.n_bodies,
            "time_step_s": ring.dt,
            "solver_iterations": cfg.iterations,
            "collision_shape": cfg.collision_shape,
            "steps": ring._step_count,
            "wall_time_s": wall,
            "wall_per_sim_s": wall / max(ring.t, 1e-12),
            "max_tracking_error_mm": 1000.0 * ring.max_tracking_error,
            "max_weld_error_mm": 1000.0 * ring.max_weld_error,
            "links_per_body": ring.settings.body_size,
            "friction_anchor": ring.settings.friction_anchor,
        }
        lift = ring.lift_off_time
    return Trajectory(
        scenario=scenario, columns=columns, model="discrete", contact_loss_time=lift, stats=stats
    )
