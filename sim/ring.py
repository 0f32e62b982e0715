"""The high-fidelity discrete ring in PyBullet: N rigid elements on radial actuators.

Public entry points
-------------------
DiscreteRing(scenario)                 the ring, stepped by hand (the MPC plant):
    .t                                 simulated time (s)
    .step_to(t_end, shape)             step until t_end; shape(t) -> (b, ḃ, b̈) in m, m/s, m/s²
    .estimated_state()                 x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy] from the hub and the lowest point
    .measure()                         the trajectory.csv columns now (contact quantities averaged
                                       over the steps since the last measure(); NaN before the first step)
    .lift_off_time, .max_tracking_error  first sustained loss of contact (s or None), worst radial error (m)
    .max_weld_error                    worst distance of a sub-hub from the first hub at the measure() times (m)
    .render(width, height)             an RGB image (TinyRenderer)
    .close()                           (also a context manager)
scenario_shape(scenario)               shape(t) of the scenario's input, for step_to.
simulate_discrete(scenario, progress=True, on_sample=None) -> Trajectory   a whole run.

How it is built (docs/discrete.md): element i sits at hub angle β_i = 2πi/N on a radial prismatic
joint from a light hub.  A PyBullet multibody holds at most 128 degrees of freedom, so the
elements are dealt round-robin onto ⌈N/links_per_body⌉ bodies whose hubs are welded together.  The plane
frame C of the cascade model is PyBullet's world frame: the plane is flat (z = 0) and gravity is
tilted, g = 9.81 (sin α, 0, −cos α).  The hub frame is the body frame B of the cascade model
(ring in its x-y plane), so the z-x-z Euler angles of the hub are θ, ψ, φ directly and element i
sits at the gimbal-frame angle s_i = β_i + φ, where it must be at r(s_i) = ab/√(b²cos²s_i + a²sin²s_i).
"""
from __future__ import annotations

import math
import time

import numpy as np

from cobra_casadi.model import check_shape, load_model
from cobra_casadi.scenario import GRAVITY, Scenario
from cobra_casadi.simulate import CSV_COLUMNS, Trajectory

#: the paper's element: 2 cm radial × P/N tangential × 1 cm thick; the sphere has the same outer reach
ELEMENT_RADIAL = 0.02
ELEMENT_THICKNESS = 0.01
SPHERE_RADIUS = ELEMENT_RADIAL / 2
#: the contact sits on the element's outer face, this far outside the centre line
CONTACT_OFFSET = ELEMENT_RADIAL / 2
INITIAL_PENETRATION = 1.0e-4  # m
WELD_MAX_FORCE = 1.0e6
WELD_ERP = 0.8
EXTRA_COLUMNS = ("contacts", "tracking_error_mm", "lift_off")


def _pybullet():
    import pybullet

    return pybullet


# --- geometry -----------------------------------------------------------------------------------
def ellipse_radius(s, a, b):
    """r(s) = ab/√(b²cos²s + a²sin²s) and its partials ∂r/∂s, ∂r/∂a, ∂r/∂b."""
    c, sn = np.cos(s), np.sin(s)
    d = b * b * c * c + a * a * sn * sn
    d32 = d * np.sqrt(d)
    r = a * b / np.sqrt(d)
    dr_ds = -a * b * (a * a - b * b) * sn * c / d32
    dr_da = b ** 3 * c * c / d32
    dr_db = a ** 3 * sn * sn / d32
    return r, dr_ds, dr_da, dr_db


def _rz(q):
    c, s = math.cos(q), math.sin(q)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(q):
    c, s = math.cos(q), math.sin(q)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def euler_zxz(R):
    """(ψ, θ, φ) of R = Rz(ψ) Rx(θ) Rz(φ), θ in [0, π], angles in (−π, π]."""
    theta = math.acos(max(-1.0, min(1.0, R[2, 2])))
    psi = math.atan2(R[0, 2], -R[1, 2])
    phi = math.atan2(R[2, 0], R[2, 1])
    return psi, theta, phi


def euler_rates(omega, psi, theta):
    """(ψ̇, θ̇, φ̇) from the world angular velocity: ω = ψ̇ e_z + θ̇ n + φ̇ G_z."""
    n = np.array([math.cos(psi), math.sin(psi), 0.0])
    gz = np.array([math.sin(psi) * math.sin(theta), -math.cos(psi) * math.sin(theta), math.cos(theta)])
    s2 = math.sin(theta) ** 2
    wz, wg = omega[2], float(omega @ gz)
    return (wz - math.cos(theta) * wg) / s2, float(omega @ n), (wg - math.cos(theta) * wz) / s2


def _quat_from_matrix(R):
    """PyBullet quaternion (x, y, z, w) of a rotation matrix."""
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (R[j, i] + R[i, j]) / s
    q[k] = (R[k, i] + R[i, k]) / s
    q[3] = (R[k, j] - R[j, k]) / s
    return tuple(q)


def _unwrap(angle: float, previous: float) -> float:
    """angle + 2πk closest to previous."""
    return angle + 2 * math.pi * round((previous - angle) / (2 * math.pi))


class DiscreteRing:
    """The discrete ring of ``scenario`` (its [discrete] table), at t = 0 in the scenario's
    initial state, rolling without slip on its lowest point."""

    def __init__(self, scenario: Scenario):
        if not isinstance(scenario, Scenario):
            raise TypeError(f"DiscreteRing() takes a Scenario, got {type(scenario).__name__}")
        p = _pybullet()
        self.p = p
        self.scenario = scenario
        self.settings = cfg = scenario.discrete
        self.model = load_model()
        ring = scenario.ring
        if not cfg.hub_mass < ring.mass:
            raise ValueError(f"discrete.hub_mass = {cfg.hub_mass} kg must be below ring.mass = {ring.mass} kg")
        self.mass = ring.mass
        self.perimeter = ring.perimeter
        self.n = cfg.elements
        self.dt = cfg.time_step
        self.alpha = math.radians(scenario.slope.angle_deg)
        self.gravity = GRAVITY * np.array([math.sin(self.alpha), 0.0, -math.cos(self.alpha)])
        self.element_mass = (ring.mass - cfg.hub_mass) / self.n
        self.beta = 2 * math.pi * np.arange(self.n) / self.n
        self.n_bodies = -(-self.n // cfg.links_per_body)
        # element i goes to body i % n_bodies, as link i // n_bodies
        self.groups = [np.arange(k, self.n, self.n_bodies) for k in range(self.n_bodies)]
        self.cid = p.connect(p.DIRECT)
        self._closed = False
        try:
            self._build()
            self._set_initial_state()
        except Exception:
            self.close()
            raise

    # --- construction ---------------------------------------------------------------------------
    def _build(self):
        p, cfg, cid = self.p, self.settings, self.cid
        p.setGravity(*self.gravity, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSolverIterations=cfg.solver_iterations,
                                    numSubSteps=0, enableConeFriction=1, deterministicOverlappingPairs=1,
                                    physicsClientId=cid)
        plane_col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        plane_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[500, 500, 0.001], rgbaColor=[0.82, 0.85, 0.8, 1],
                                        visualFramePosition=[0, 0, -0.001], physicsClientId=cid)
        self.plane = p.createMultiBody(0, plane_col, plane_vis, physicsClientId=cid)
        # friction multiplies across the pair: the plane carries 1, the elements the coefficient;
        # stiffness and damping on the elements only (they would combine in series / add).
        p.changeDynamics(self.plane, -1, lateralFriction=1.0, restitution=0.0, physicsClientId=cid)
        p.setCollisionFilterGroupMask(self.plane, -1, 1, 2, physicsClientId=cid)

        tangential = self.perimeter / self.n
        if cfg.collision_shape == "box":
            half = [ELEMENT_RADIAL / 2, tangential / 2, ELEMENT_THICKNESS / 2]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.15, 0.35, 0.8, 1], physicsClientId=cid)
        else:
            col = p.createCollisionShape(p.GEOM_SPHERE, radius=SPHERE_RADIUS, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_SPHERE, radius=SPHERE_RADIUS, rgbaColor=[0.15, 0.35, 0.8, 1], physicsClientId=cid)
        mark = p.createVisualShape(p.GEOM_SPHERE, radius=SPHERE_RADIUS, rgbaColor=[0.9, 0.5, 0.1, 1], physicsClientId=cid)
        hub_vis = p.createVisualShape(p.GEOM_SPHERE, radius=0.02, rgbaColor=[0.3, 0.3, 0.3, 1], physicsClientId=cid)
        # the same brick inertia for both collision shapes: only the contact geometry differs
        me = self.element_mass
        lx, ly, lz = ELEMENT_RADIAL, tangential, ELEMENT_THICKNESS
        self.element_inertia = np.array([me / 12 * (ly ** 2 + lz ** 2), me / 12 * (lx ** 2 + lz ** 2), me / 12 * (lx ** 2 + ly ** 2)])
        hub_mass = cfg.hub_mass / self.n_bodies
        self.bodies = []
        for k, idx in enumerate(self.groups):
            m = len(idx)
            body = p.createMultiBody(
                baseMass=hub_mass, baseCollisionShapeIndex=-1, baseVisualShapeIndex=hub_vis if k == 0 else -1,
                basePosition=[0, 0, 1.0],
                linkMasses=[me] * m, linkCollisionShapeIndices=[col] * m,
                linkVisualShapeIndices=[mark if i % max(1, self.n // 8) == 0 else vis for i in idx],
                linkPositions=[[0, 0, 0]] * m,
                linkOrientations=[p.getQuaternionFromEuler([0, 0, float(self.beta[i])]) for i in idx],
                linkInertialFramePositions=[[0, 0, 0]] * m, linkInertialFrameOrientations=[[0, 0, 0, 1]] * m,
                linkParentIndices=[0] * m, linkJointTypes=[p.JOINT_PRISMATIC] * m, linkJointAxis=[[1, 0, 0]] * m,
                physicsClientId=cid)
            if p.getNumJoints(body, physicsClientId=cid) != m:
                raise RuntimeError(f"PyBullet kept {p.getNumJoints(body, physicsClientId=cid)} of {m} links")
            p.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0,
                             localInertiaDiagonal=[cfg.hub_inertia / self.n_bodies] * 3, physicsClientId=cid)
            p.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=cid)
            for j in range(m):
                p.changeDynamics(body, j, lateralFriction=cfg.friction, restitution=0.0,
                                 contactStiffness=cfg.contact_stiffness, contactDamping=cfg.contact_damping,
                                 jointDamping=0.0, linearDamping=0.0, angularDamping=0.0,
                                 localInertiaDiagonal=list(self.element_inertia),
                                 frictionAnchor=int(cfg.friction_anchor), physicsClientId=cid)
                p.setCollisionFilterGroupMask(body, j, 2, 1, physicsClientId=cid)
                # no joint motor until the first step commands one
                p.setJointMotorControl2(body, j, p.VELOCITY_CONTROL, force=0, physicsClientId=cid)
            self.bodies.append(body)
        for body in self.bodies[1:]:
            weld = p.createConstraint(self.bodies[0], -1, body, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [0, 0, 0],
                                      physicsClientId=cid)
            p.changeConstraint(weld, maxForce=WELD_MAX_FORCE, erp=WELD_ERP, physicsClientId=cid)
        self.joint_indices = [list(range(len(idx))) for idx in self.groups]

    def _shape_at(self, b, db):
        check_shape(b, self.perimeter, what="commanded b")
        a, dadb = self.model.function("semi_axis_a")(b, self.perimeter)
        return float(a), float(dadb) * db

    def _set_initial_state(self):
        p, cid, sc = self.p, self.cid, self.scenario
        x0 = sc.initial_state()
        theta, psi, phi, dtheta, dpsi, dphi = x0[:6]
        from cobra_casadi.scenario import shape_signal

        b, db, ddb = (float(v[0]) for v in shape_signal([0.0], sc.signal_vector()))
        a, da = self._shape_at(b, db)
        self._shape = (a, b, da, db, ddb)
        G = _rz(psi) @ _rx(theta)
        R = G @ _rz(phi)
        gx, gy, gz = G[:, 0], G[:, 1], G[:, 2]
        omega = dpsi * np.array([0.0, 0.0, 1.0]) + dtheta * gx + dphi * gz
        # the lowest element starts INITIAL_PENETRATION into the plane, so the first step already
        # has a contact (rolling, the contact rides at well under 1 mm penetration)
        lever = (b + CONTACT_OFFSET) * gy
        lift = self.settings.drop_height if self.settings.drop_height > 0 else -INITIAL_PENETRATION
        com = np.array([x0[6], x0[7], lift]) + lever
        # rolling without slip: the material point at the contact moves only radially, at ḃ
        v = np.cross(omega, lever) + db * gy
        quat = _quat_from_matrix(R)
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
        self._first_lift_off = None
        self._airborne_since = None
        # a lift-off lasts at least lift_off_duration (minus half a step for rounding)
        self._lift_off_span = max(0.0, self.settings.lift_off_duration - 1.5 * self.dt)
        self.max_tracking_error = 0.0
        self.max_weld_error = 0.0

    # --- state ----------------------------------------------------------------------------------
    def _read_hub(self):
        """Hub pose and Euler angles (unwrapped) and rates, cached for this step."""
        p, cid, body = self.p, self.cid, self.bodies[0]
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        v, w = p.getBaseVelocity(body, physicsClientId=cid)
        R = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        psi, theta, phi = euler_zxz(R)
        psi, phi = _unwrap(psi, self._psi_prev), _unwrap(phi, self._phi_prev)
        self._psi_prev, self._phi_prev = psi, phi
        w = np.array(w)
        dpsi, dtheta, dphi = euler_rates(w, psi, theta)
        self.hub = {"pos": np.array(pos), "vel": np.array(v), "omega": w, "R": R,
                    "euler": (theta, psi, phi), "rates": (dtheta, dpsi, dphi)}

    def estimated_state(self) -> np.ndarray:
        """x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy] in the cascade convention, from the hub's pose and
        velocities; p_c is the lowest point of the commanded ellipse's outer face."""
        theta, psi, phi = self.hub["euler"]
        dtheta, dpsi, dphi = self.hub["rates"]
        pc = self._lowest_point()
        return np.array([theta, psi, phi, dtheta, dpsi, dphi, pc[0], pc[1]])

    def _lowest_point(self):
        b = self._shape[1]
        gy = self.hub["R"] @ _rz(-self.hub["euler"][2])[:, 1]  # G-y = R Rz(−φ) e_y
        return self.hub["pos"] - (b + CONTACT_OFFSET) * gy

    # --- stepping -------------------------------------------------------------------------------
    def step_to(self, t_end: float, shape) -> None:
        """Step until ``t_end`` (s, rounded to whole steps), commanding b(t), ḃ, b̈ = shape(t)."""
        if not math.isfinite(t_end):
            raise ValueError(f"t_end = {t_end!r} is not finite")
        n_steps = round((t_end - self.t) / self.dt)
        if n_steps < 0:
            raise ValueError(f"t_end = {t_end} s lies before the ring's time t = {self.t} s")
        for _ in range(n_steps):
            self._step(shape)

    def _step(self, shape):
        p, cid, cfg, dt = self.p, self.cid, self.settings, self.dt
        t_next = (self._step_count + 1) * dt
        b, db, ddb = (float(v) for v in shape(t_next))
        a, da = self._shape_at(b, db)
        # where the hub's spin will have carried every element at the end of the step
        phi_next = self.hub["euler"][2] + self.hub["rates"][2] * dt
        dphi = self.hub["rates"][2]
        r, dr_ds, dr_da, dr_db = ellipse_radius(self.beta + phi_next, a, b)
        rdot = dr_ds * dphi + dr_da * da + dr_db * db
        # POSITION_CONTROL ends the step at target + target_velocity·dt (gains 1): command r(t+dt) − ṙ dt
        target = r - rdot * dt
        for body, idx, joints in zip(self.bodies, self.groups, self.joint_indices):
            m = len(idx)
            p.setJointMotorControlArray(body, joints, p.POSITION_CONTROL, targetPositions=target[idx].tolist(),
                                        targetVelocities=rdot[idx].tolist(), forces=[cfg.max_force] * m,
                                        positionGains=[cfg.position_gain] * m, velocityGains=[cfg.velocity_gain] * m,
                                        physicsClientId=cid)
        p.stepSimulation(physicsClientId=cid)
        self._step_count += 1
        self.t = self._step_count * dt
        self._shape = (a, b, da, db, ddb)
        self._read_hub()
        self._accumulate_contacts()
        self._accumulate_tracking(a, b)

    def _accumulate_contacts(self):
        p, cid = self.p, self.cid
        force = np.zeros(3)
        moment = np.zeros(3)
        total_n = 0.0
        touching = 0
        for body in self.bodies:
            for c in p.getContactPoints(bodyA=body, bodyB=self.plane, physicsClientId=cid):
                fn = c[9]
                if fn <= 0.0:
                    continue
                touching += 1
                f = fn * np.array(c[7]) + c[10] * np.array(c[11]) + c[12] * np.array(c[13])
                force += f
                moment += fn * np.array(c[6])
                total_n += fn
        acc = self._acc
        acc["steps"] += 1
        acc["force"] += force
        acc["contacts"] += touching
        if touching == 0:
            acc["airborne"] += 1
            if self._airborne_since is None:
                self._airborne_since = self.t
            if self._first_lift_off is None and self.t - self._airborne_since >= self._lift_off_span:
                self._first_lift_off = self._airborne_since
        else:
            self._airborne_since = None
            acc["cop"] += moment
            acc["cop_weight"] += total_n

    def _accumulate_tracking(self, a, b):
        p, cid = self.p, self.cid
        r = ellipse_radius(self.beta + self.hub["euler"][2], a, b)[0]
        worst = 0.0
        for body, idx, joints in zip(self.bodies, self.groups, self.joint_indices):
            q = np.array([s[0] for s in p.getJointStates(body, joints, physicsClientId=cid)])
            worst = max(worst, float(np.max(np.abs(q - r[idx]))))
        self._acc["tracking"] = max(self._acc["tracking"], worst)
        self.max_tracking_error = max(self.max_tracking_error, worst)

    def _reset_accumulators(self):
        self._acc = {"steps": 0, "force": np.zeros(3), "contacts": 0, "airborne": 0, "cop": np.zeros(3),
                     "cop_weight": 0.0, "tracking": 0.0}

    @property
    def lift_off_time(self):
        """Start (s) of the first interval of at least lift_off_duration with no element touching
        the plane, or None."""
        return self._first_lift_off

    # --- measurement ----------------------------------------------------------------------------
    def _check_welds(self):
        """Worst distance (m) of a sub-hub from the first hub so far: how rigid the welds are."""
        p, cid = self.p, self.cid
        for body in self.bodies[1:]:
            pos = np.array(p.getBasePositionAndOrientation(body, physicsClientId=cid)[0])
            self.max_weld_error = max(self.max_weld_error, float(np.linalg.norm(pos - self.hub["pos"])))

    def _links(self):
        """Positions, velocities (world) and angular velocities of every element, in element order."""
        p, cid = self.p, self.cid
        pos = np.zeros((self.n, 3))
        vel = np.zeros((self.n, 3))
        omg = np.zeros((self.n, 3))
        for body, idx, joints in zip(self.bodies, self.groups, self.joint_indices):
            states = p.getLinkStates(body, joints, computeLinkVelocity=1, computeForwardKinematics=1, physicsClientId=cid)
            pos[idx] = [s[0] for s in states]
            vel[idx] = [s[6] for s in states]
            omg[idx] = [s[7] for s in states]
        return pos, vel, omg

    def measure(self) -> dict:
        """The trajectory.csv columns (plus contacts, tracking_error_mm, lift_off) now.

        Contact force, contact point, contacts, tracking error and lift-off describe the steps
        since the previous measure() (mean force, mean number of touching elements, worst
        radial error, fraction of steps with no element touching); shape columns are the
        commanded ellipse.  Calling measure() starts a new averaging interval.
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
        G = _rz(psi) @ _rx(theta)
        local = (pos - com) @ G  # element positions in G
        I1 = me * float(np.sum(local[:, 1] ** 2 + local[:, 2] ** 2))
        I2 = me * float(np.sum(local[:, 0] ** 2 + local[:, 2] ** 2))
        I3 = me * float(np.sum(local[:, 0] ** 2 + local[:, 1] ** 2))
        kinetic = 0.5 * me * float(np.sum(vel ** 2)) + 0.5 * mh * float(self.hub["vel"] @ self.hub["vel"])
        kinetic += 0.5 * float(np.sum(omg ** 2 * self.element_inertia.mean()))  # own spin of the small elements
        acc = self._acc
        if acc["steps"]:
            force = acc["force"] / acc["steps"]
            contacts = acc["contacts"] / acc["steps"]
            lift = acc["airborne"] / acc["steps"]
        else:  # no step since the last measure (t = 0): the last step's values, none before the first
            force, contacts, lift = np.full(3, np.nan), np.nan, np.nan
        if acc["cop_weight"] > 0:
            cop = acc["cop"] / acc["cop_weight"]
        else:
            cop = self._lowest_point()
        pc = self._lowest_point()
        normal = float(force[2])
        friction = math.hypot(force[0], force[1])
        out = {
            "t": self.t,
            "heading_deg": math.degrees(psi - math.pi), "tilt_deg": math.degrees(theta - math.pi / 2),
            "spin_rate": dphi, "heading_rate": dpsi, "tilt_rate": dtheta,
            "com_x": com[0], "com_y": com[1], "com_z": com[2],
            "contact_x": cop[0], "contact_y": cop[1], "speed": float(vcom @ travel),
            "a": a, "b": b, "normal_force": normal, "friction_x": force[0], "friction_y": force[1],
            "friction_ratio": friction / normal if normal > 0 else np.nan,
            "theta": theta, "psi": psi, "phi": phi, "dtheta": dtheta, "dpsi": dpsi, "dphi": dphi,
            "pc_x": pc[0], "pc_y": pc[1], "da": da, "db": db, "ddb": ddb, "I1": I1, "I2": I2, "I3": I3,
            "kinetic_energy": kinetic, "potential_energy": -self.mass * float(self.gravity @ com),
            "contacts": contacts, "tracking_error_mm": 1000.0 * acc["tracking"], "lift_off": lift,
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
        img = p.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER, shadow=0,
                               physicsClientId=cid)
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
    """shape(t) -> (b, ḃ, b̈) of the scenario's input, for DiscreteRing.step_to."""
    f = load_model().function("shape_signal")
    signal = scenario.signal_vector()

    def shape(t):
        b, db, ddb = f(t, signal)
        return float(b), float(db), float(ddb)

    return shape


def simulate_discrete(scenario: Scenario, progress: bool = True, on_sample=None) -> Trajectory:
    """Run ``scenario`` on the discrete ring; outputs on the scenario's output grid.

    ``on_sample(ring)`` (optional) is called at every output time (e.g. to render frames).
    The contact columns of the t = 0 row repeat the first interval's (nothing touches before a
    step).  ``contact_loss_time`` is the start of the first time span of at least
    [discrete] lift_off_duration with no element touching the plane (ballistic flight).
    """
    from tqdm import tqdm

    times = scenario.output_times()
    shape = scenario_shape(scenario)
    rows = []
    wall0 = time.perf_counter()
    bar = tqdm(total=float(times[-1]), unit="s", disable=not progress, leave=False,
               desc=f"{scenario.name} (discrete)",
               bar_format="{desc}: {n:.2f}/{total:.2f} s simulated |{bar}| {elapsed} wall{postfix}")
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
        for key in ("normal_force", "friction_x", "friction_y", "friction_ratio", "contacts", "lift_off"):
            if len(rows) > 1:
                rows[0][key] = rows[1][key]
        columns = {name: np.array([r[name] for r in rows]) for name in (*CSV_COLUMNS, *EXTRA_COLUMNS)}
        stats = {
            "engine": "pybullet", "elements": ring.n, "bodies": ring.n_bodies, "time_step_s": ring.dt,
            "solver_iterations": ring.settings.solver_iterations, "collision_shape": ring.settings.collision_shape,
            "steps": ring._step_count, "wall_time_s": wall, "wall_per_sim_s": wall / max(ring.t, 1e-12),
            "max_tracking_error_mm": 1000.0 * ring.max_tracking_error,
            "max_weld_error_mm": 1000.0 * ring.max_weld_error,
            "links_per_body": ring.settings.links_per_body, "friction_anchor": ring.settings.friction_anchor,
        }
        lift = ring.lift_off_time
    return Trajectory(scenario=scenario, columns=columns, model="discrete", contact_loss_time=lift, stats=stats)
