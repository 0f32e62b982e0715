"""The discrete ring as CasADi SX: the paper's contact law, the engine-free twin, the contact step.

Public entry points
-------------------
contact_law(d, ddot, vx, vy, law)        the paper's (Simscape's) law: the one definition.
lattice_inertia(a, b, phi, n, mass)      inertia in G of n equal lumps at hub angles 2πi/n + φ.
build_functions(semi_axis)               {name: (Function, doc)} for codegen: contact_law,
                                         lattice_inertia, twin_rhs_w<W>, twin_outputs_w<W>,
                                         ring_contact_step_w<W> (the PyBullet windows) and
                                         ring_contact_step_box8_w<W> (box corners) for the second.

The twin (docs/guide/rings.md): N point masses (mass − hub)/N at hub angles β_i = 2πi/N whose radii
follow r_i = r(β_i + φ) on the ellipse fixed in the gimbal frame G, so the ring is one body
with a time- and state-dependent mass distribution.  State x = [θ, ψ, φ, p (3), v (3), H (3)]:
z-x-z Euler angles of the hub, CoM position and velocity in the plane frame C, angular
momentum about the CoM in C.  m v̇ = m g + Σ F_i, Ḣ = Σ (ρ_i − r_s e_z) × F_i, H = I(t) ω
(radial sliding carries no angular momentum).

Only elements near the lowest point can touch the plane, and the lowest point of the ellipse
is always at G-angle −π/2, whatever the tilt.  So the contact sum runs over a window of
2W + 1 slots centred on the element nearest to −π/2: slot j holds the element at G-angle
−π/2 + δ + jΔβ, Δβ = 2π/N, δ the lattice's offset in [−Δβ/2, Δβ/2].  When δ wraps, every
slot takes its neighbour's element; the sum is unchanged as long as the edge slots carry no
force, which the runtime checks (``edge_clearance``).  N is a parameter, not a constant.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import sympy as sp

from .posture import radius_on_ellipse
from .sx import sx_of

#: [contact_stiffness (N/m), contact_damping (N s/m), transition_width (m), friction (1),
#: critical_velocity (m/s)]
LAW_NAMES = (
    "contact_stiffness",
    "contact_damping",
    "transition_width",
    "friction",
    "critical_velocity",
)
#: The discrete parameter vector of the twin and the contact step.
DISCRETE_NAMES = ("elements", "sphere_radius", "hub_mass", *LAW_NAMES)
TWIN_STATE_NAMES = (
    "theta",
    "psi",
    "phi",
    "com_x",
    "com_y",
    "com_z",
    "vcom_x",
    "vcom_y",
    "vcom_z",
    "H_x",
    "H_y",
    "H_z",
)
#: Rows of the patch summary shared by the twin and the PyBullet ring.
PATCH_NAMES = (
    "force_x",
    "force_y",
    "force_z",
    "cop_x",
    "cop_y",
    "contacts",
    "pivot_torque",
    "edge_clearance",
)
#: Rows of twin_outputs_w<W> (SI units).
TWIN_OUTPUT_COLUMNS = (
    "heading",
    "tilt",
    "spin_rate",
    "heading_rate",
    "tilt_rate",
    "com_x",
    "com_y",
    "com_z",
    "speed",
    "a",
    "b",
    "da",
    "db",
    "I1",
    "I2",
    "I3",
    "omega_x",
    "omega_y",
    "omega_z",
    "lowest_x",
    "lowest_y",
    *(f"patch_{k}" for k in PATCH_NAMES),
)
_TINY = 1e-300  # keeps a zero transition width, or a zero base of a power, finite


def contact_law(d, ddot, vx, vy, law):
    """Force (fx, fy, fn) on the element from the plane, in C (N).

    Normal: f_n = s(d, w)(k d + c ḋ), s = 0 for d <= 0, 3(d/w)² − 2(d/w)³ for 0 < d < w, 1 for
    d >= w (w = 0: a step), f_n >= 0.  Friction, smooth stick-slip: f_t = −μ min(|v_t|/v_c, 1)
    f_n v_t/|v_t|, written as −μ f_n v_t / max(|v_t|, v_c) so it stays smooth at v_t = 0.
    d (m) is the penetration, ḋ (m/s) its rate, (vx, vy) the tangential velocity (m/s) of the
    element's material point in contact; law as LAW_NAMES.
    """
    k, c, w, mu, vc = (law[i] for i in range(5))
    x = ca.fmin(ca.fmax(d / ca.fmax(w, _TINY), 0), 1)
    fn = ca.fmax(x * x * (3 - 2 * x) * (k * d + c * ddot), 0)
    scale = -mu * fn / ca.sqrt(ca.fmax(vx * vx + vy * vy, vc * vc))
    return scale * vx, scale * vy, fn


def _signed_power(q, n):
    """q**n for a real q and an integer-valued n (both SX); finite derivatives at q = 0."""
    sign_q = ca.sign(q)
    parity = 0.5 * (1 + sign_q) + 0.5 * (1 - sign_q) * ca.cos(np.pi * n)
    return parity * ca.exp(n * ca.log(ca.fmax(ca.fabs(q), _TINY)))


def lattice_inertia(a, b, phi, n, mass):
    """(I_xx, I_yy, I_xy, I_zz) in G (kg m²) of n equal lumps (total ``mass``) at G-angles
    s_i = φ + 2πi/n on the ellipse r(s) = ab/√(b² cos² s + a² sin² s), n even.

    Exact for every n, by aliasing: r² = ab Σ_k q^|k| e^{2iks} with q = (a − b)/(a + b), and a
    sum over the lattice keeps only the frequencies that are multiples of n (docs/guide/rings.md).
    With z = q^M e^{inφ}, M = n/2:  Σ r² = n ab (1 − |z|²)/|1 − z|² and
    Σ r² e^{2is} = n ab [q + q^{M−1} e^{inφ}/(1 − z) + q^{M+1} e^{−inφ}/(1 − z̄)].
    As n → ∞ these tend to the 'angle' mass model: I_xx = m ab²/(a+b), I_yy = m a²b/(a+b).
    """
    half = n / 2
    q = (a - b) / (a + b)
    Q = _signed_power(q, half)
    q_lo, q_hi = _signed_power(q, half - 1), _signed_power(q, half + 1)
    cn, sn = ca.cos(n * phi), ca.sin(n * phi)
    den = 1 - 2 * Q * cn + Q * Q
    inv_re, inv_im = (1 - Q * cn) / den, Q * sn / den  # 1/(1 − z)
    rot_re, rot_im = cn * inv_re - sn * inv_im, cn * inv_im + sn * inv_re  # e^{inφ}/(1 − z)
    lump = mass / n
    sum_r2 = n * a * b * (1 - Q * Q) / den
    sum_cos2 = n * a * b * (q + (q_lo + q_hi) * rot_re)
    sum_sin2 = n * a * b * (q_lo - q_hi) * rot_im
    return (
        lump * 0.5 * (sum_r2 - sum_cos2),
        lump * 0.5 * (sum_r2 + sum_cos2),
        -lump * 0.5 * sum_sin2,
        lump * sum_r2,
    )


def _radius_functions():
    """r(s; a, b) and (∂r/∂s, ∂r/∂a, ∂r/∂b) from the SymPy ellipse, as one SX Function."""
    s_, a_, b_ = sp.symbols("s a b", real=True)
    s, a, b = ca.SX.sym("s"), ca.SX.sym("a"), ca.SX.sym("b")
    (r,) = sx_of([radius_on_ellipse(s_, a_, b_)], [s_, a_, b_], [s, a, b])
    grad = ca.jacobian(r, ca.vertcat(s, a, b))
    return ca.Function("radius", [s, a, b], [r, grad[0], grad[1], grad[2]])


def _gimbal(theta, psi):
    cp, sp_, ct, st = ca.cos(psi), ca.sin(psi), ca.cos(theta), ca.sin(theta)
    return ca.vertcat(
        ca.horzcat(cp, -sp_ * ct, sp_ * st),
        ca.horzcat(sp_, cp * ct, -cp * st),
        ca.horzcat(0, st, ct),
    )


class _Ring:
    """Kinematics of the twin at state x and shape (b, ḃ): everything but the contacts."""

    def __init__(self, x, b, db, params, disc, semi_axis, radius, omega_state=False):
        """x[9:12] is H, or ω (rad/s, in C) with ``omega_state``."""
        self.x, self.b, self.db = x, b, db
        mass, perimeter, gravity, slope = (params[i] for i in range(4))
        self.n, self.rs, hub = disc[0], disc[1], disc[2]
        self.law = disc[3:8]
        self.mass = mass
        self.radius = radius
        self.gravity = gravity * ca.vertcat(ca.sin(slope), 0, -ca.cos(slope))
        theta, psi, phi = x[0], x[1], x[2]
        self.p, self.v, H = x[3:6], x[6:9], x[9:12]
        self.a, dadb = semi_axis(b, perimeter)
        self.da = dadb * db
        G = self.G = _gimbal(theta, psi)
        Ixx, Iyy, Ixy, Izz = lattice_inertia(self.a, b, phi, self.n, mass - hub)
        self.inertia_G = ca.vertcat(
            ca.horzcat(Ixx, Ixy, 0), ca.horzcat(Ixy, Iyy, 0), ca.horzcat(0, 0, Izz)
        )
        if omega_state:
            wG = ca.mtimes(G.T, H)
        else:
            HG = ca.mtimes(G.T, H)
            det = Ixx * Iyy - Ixy * Ixy
            wG = ca.vertcat(
                (Iyy * HG[0] - Ixy * HG[1]) / det, (Ixx * HG[1] - Ixy * HG[0]) / det, HG[2] / Izz
            )
        self.omega = ca.mtimes(G, wG)
        # ω_G = (θ̇, ψ̇ sin θ, ψ̇ cos θ + φ̇) for R = Rz(ψ) Rx(θ) Rz(φ)
        self.dtheta = wG[0]
        self.dpsi = wG[1] / ca.sin(theta)
        self.dphi = wG[2] - self.dpsi * ca.cos(theta)
        self.dbeta = 2 * np.pi / self.n
        u = phi + np.pi / 2
        self.delta = u - self.dbeta * ca.floor(u / self.dbeta + 0.5)
        self.offset = ca.vertcat(0, 0, -self.rs)  # sphere centre to its lowest point

    def slot(self, j, with_offset=True):
        """(lowest point of the sphere, velocity of its material point) in slot j, in C; without
        the offset: the element's centre and its velocity."""
        s = -np.pi / 2 + self.delta + j * self.dbeta
        r, dr_ds, dr_da, dr_db = self.radius(s, self.a, self.b)
        e = self.G[:, 0] * ca.cos(s) + self.G[:, 1] * ca.sin(s)
        arm = r * e + self.offset if with_offset else r * e
        rdot = dr_ds * self.dphi + dr_da * self.da + dr_db * self.db
        return self.p + arm, self.v + ca.cross(self.omega, arm) + rdot * e

    def xdot(self, force, torque):
        return ca.vertcat(
            self.dtheta, self.dpsi, self.dphi, self.v, self.gravity + force / self.mass, torque
        )

    def lowest_point(self):
        return self.p - self.b * self.G[:, 1] + self.offset


def _element_force(point, velocity, law):
    fx, fy, fn = contact_law(-point[2], -velocity[2], velocity[0], velocity[1], law)
    return ca.vertcat(fx, fy, fn)


def _patch(points, forces, edge_points, fallback):
    """PATCH_NAMES: total force, centre of pressure (the fallback point when nothing touches),
    loaded elements, pivot (drilling) torque about the plane normal through the centre of
    pressure, and the clearance (m) of the window's edge slots above the plane."""
    total = sum(forces, ca.SX.zeros(3))
    fn = total[2]
    loaded = fn > 0
    weight = ca.if_else(loaded, fn, 1)
    cop_x = ca.if_else(
        loaded, sum(f[2] * p[0] for p, f in zip(points, forces)) / weight, fallback[0]
    )
    cop_y = ca.if_else(
        loaded, sum(f[2] * p[1] for p, f in zip(points, forces)) / weight, fallback[1]
    )
    contacts = sum(f[2] > 0 for f in forces)
    pivot = sum((p[0] - cop_x) * f[1] - (p[1] - cop_y) * f[0] for p, f in zip(points, forces))
    edge = ca.mmin(ca.vertcat(*[p[2] for p in edge_points]))
    return ca.vertcat(total, cop_x, cop_y, contacts, pivot, edge)


STATE_DOC = (
    "x = [theta, psi, phi (rad, z-x-z Euler angles of the hub), com (m, plane frame C), "
    "vcom (m/s), H (kg m^2/s, angular momentum about the CoM, in C)]"
)
PARAMS_DOC = "[mass (kg), perimeter (m), gravity (m/s^2), slope (rad)]"
DISCRETE_DOC = (
    "[elements N (even), sphere_radius (m), hub_mass (kg, a point at the CoM), contact_stiffness "
    "(N/m), contact_damping (N s/m), transition_width (m), friction (1), critical_velocity (m/s)]"
)


def build_functions(semi_axis, windows, pybullet_windows, fn):
    """{name: (Function, doc)}: contact_law, lattice_inertia and, for every window W,
    twin_rhs_w<W>, twin_outputs_w<W>, twin_power_w<W>; ring_contact_step_w<W> for the first
    ``pybullet_windows`` and ring_contact_step_box8_w<W> for the second.  ``fn`` is codegen's
    Function builder (named inputs and outputs, docstring with order and units)."""
    radius = _radius_functions()
    out = {}
    d, ddot, vt, law = ca.SX.sym("d"), ca.SX.sym("ddot"), ca.SX.sym("v_t", 2), ca.SX.sym("law", 5)
    out["contact_law"] = fn(
        "contact_law",
        [
            ("d", d, "penetration (m, > 0 into the plane)"),
            ("ddot", ddot, "its rate (m/s)"),
            ("v_t", vt, "tangential velocity of the material point in contact (m/s)"),
            ("law", law, "[" + ", ".join(LAW_NAMES) + "] (N/m, N s/m, m, 1, m/s)"),
        ],
        [
            (
                "force",
                ca.vertcat(*contact_law(d, ddot, vt[0], vt[1], law)),
                "[fx, fy (friction), fn] on the element (N)",
            )
        ],
        "The paper's contact law (Simscape Spatial Contact Force, smooth stick-slip friction).",
    )
    a, b, phi, n, m = (ca.SX.sym(k) for k in ("a", "b", "phi", "n", "mass"))
    out["lattice_inertia"] = fn(
        "lattice_inertia",
        [
            ("a", a, "semi-axis along G-x (m)"),
            ("b", b, "semi-axis along G-y (m)"),
            ("phi", phi, "spin angle of the lattice (rad)"),
            ("n", n, "number of lumps (even)"),
            ("mass", m, "their total mass (kg)"),
        ],
        [
            (
                "inertia",
                ca.vertcat(*lattice_inertia(a, b, phi, n, m)),
                "[Ixx, Iyy, Ixy, Izz] in G (kg m^2)",
            )
        ],
        "Inertia of n equal lumps at G-angles phi + 2 pi i / n on the ellipse (exact, any even n).",
    )
    x, shape, shape3 = ca.SX.sym("x", 12), ca.SX.sym("shape", 2), ca.SX.sym("shape", 3)
    params, disc = ca.SX.sym("params", 4), ca.SX.sym("discrete", 8)
    common = [
        ("x", x, STATE_DOC),
        ("shape", shape, "[b (m), db (m/s)]"),
        ("params", params, PARAMS_DOC),
        ("discrete", disc, DISCRETE_DOC),
    ]
    for W in windows:
        ring = _Ring(x, shape[0], shape[1], params, disc, semi_axis, radius)
        slots = [ring.slot(j) for j in range(-W, W + 1)]
        forces = [_element_force(p, v, ring.law) for p, v in slots]
        points = [p for p, _ in slots]
        total = sum(forces, ca.SX.zeros(3))
        torque = sum((ca.cross(p - ring.p, f) for p, f in zip(points, forces)), ca.SX.zeros(3))
        out[f"twin_rhs_w{W}"] = fn(
            f"twin_rhs_w{W}",
            common,
            [("xdot", ring.xdot(total, torque), "dx/dt")],
            f"Twin right-hand side: the ring as one body, contact law on the {2 * W + 1} elements "
            "nearest the lowest point.",
        )
        lowest = ring.lowest_point()
        patch = _patch(points, forces, [points[0], points[-1]], lowest)
        travel = ca.vertcat(-ca.cos(x[1]), -ca.sin(x[1]), 0)
        rows = ca.vertcat(
            x[1] - np.pi,
            x[0] - np.pi / 2,
            ring.dphi,
            ring.dpsi,
            ring.dtheta,
            ring.p,
            ca.dot(ring.v, travel),
            ring.a,
            shape[0],
            ring.da,
            shape[1],
            ring.inertia_G[0, 0],
            ring.inertia_G[1, 1],
            ring.inertia_G[2, 2],
            ring.omega,
            lowest[0],
            lowest[1],
            patch,
        )
        out[f"twin_outputs_w{W}"] = fn(
            f"twin_outputs_w{W}",
            common,
            [
                (
                    "outputs",
                    rows,
                    "["
                    + ", ".join(TWIN_OUTPUT_COLUMNS)
                    + "] (SI units: rad, rad/s, m, m/s, kg m^2, N, N m)",
                )
            ],
            "Twin outputs: angles and rates, CoM, shape, inertia in G, the lowest point of the "
            "spheres, the patch.",
        )
        material = sum((ca.dot(f, v) for f, (_, v) in zip(forces, slots)), 0)
        friction = sum((f[0] * v[0] + f[1] * v[1] for f, (_, v) in zip(forces, slots)), 0)
        rigid = sum(
            (ca.dot(f, ring.v + ca.cross(ring.omega, p - ring.p)) for f, p in zip(forces, points)),
            0,
        )
        out[f"twin_power_w{W}"] = fn(
            f"twin_power_w{W}",
            common,
            [
                ("material", material, "sum F_i . v_i on the elements' material points (W)"),
                ("friction", friction, "its tangential part, sum F_t . v_t (W)"),
                (
                    "rigid",
                    rigid,
                    "sum F_i . (v + omega x (r_i - p)): on the rigid-body motion alone (W)",
                ),
            ],
            "The ground's power on the twin: its element forces' on their material points, "
            "the friction's part of it, and theirs on the ring's rigid-body motion (the rest "
            "goes into the elements' radial flow, which the actuators absorb).",
        )
        if W in windows[:pybullet_windows]:
            out[f"ring_contact_step_w{W}"] = fn(
                *_contact_step(W, 1, x, shape3, params, disc, semi_axis, radius)
            )
    box = _contact_step(windows[1], 8, x, shape3, params, disc, semi_axis, radius)
    out[box[0]] = fn(*box)
    return out


def _contact_step(W, K, x, shape3, params, disc, semi_axis, radius):
    """The PyBullet ring's contact forces for one step of dt: the law, linearly implicit.

    PyBullet applies an external force as a constant over its semi-implicit Euler step.  The
    law's friction below v_c is a viscous damper of slope μ f_n / v_c: explicit, it needs a
    step below ~2 m_eff v_c / (μ N) ≈ 1e-5 s.  Here the force is the law at the predicted
    end-of-step velocity, linearised: f = f0 + J (v⁺ − v), v⁺ = v + dt (a_free + A f), with J the
    law's Jacobian in the measured velocity, a_free the material points' acceleration without
    contact forces and A = B M⁻¹ Bᵀ the rigid ring's mobility (B_i = [1, −[r_i]×], M = diag(m,
    I)), both from the twin's equations.  Solved with the Woodbury identity (one 6×6 system),
    then f_n >= 0 and |f_t| <= μ f_n.  As dt → 0 it is the law itself.

    K contact points per window element (1: its sphere's lowest point; 8: a box's corners),
    points ordered slot by slot; ``offsets`` are each point minus its element's centre (C).
    """
    S = 2 * W + 1
    P = S * K
    points, velocities = ca.SX.sym("points", 3, P), ca.SX.sym("velocities", 3, P)
    offsets = ca.SX.sym("offsets", 3, P)
    dt = ca.SX.sym("dt")
    ring = _Ring(x, shape3[0], shape3[1], params, disc, semi_axis, radius, omega_state=True)
    # free motion of the model (no contact force, Ḣ = 0) from the same state with H = I ω:
    # d/dt along (ẋ_free, ḃ, b̈) of the element centres and of ω; a point fixed in the element
    # adds ω̇ × o + ω × (ω × o)
    inertia = ca.mtimes([ring.G, ring.inertia_G, ring.G.T])
    xH = ca.SX.sym("xH", 12)
    model = _Ring(xH, shape3[0], shape3[1], params, disc, semi_axis, radius)
    z = ca.vertcat(xH, shape3[0], shape3[1])
    zdot = ca.vertcat(model.xdot(ca.SX.zeros(3), ca.SX.zeros(3)), shape3[1], shape3[2])
    free = [ca.jtimes(model.omega, z, zdot)]
    free += [ca.jtimes(model.slot(j, with_offset=False)[1], z, zdot) for j in range(-W, W + 1)]
    free = ca.substitute(free, [xH], [ca.vertcat(x[:9], ca.mtimes(inertia, x[9:12]))])
    omega_dot, centre_acc = free[0], free[1:]
    law = ring.law
    f0, J, a_free, arms = [], [], [], []
    for k in range(P):
        p, v, o = points[:, k], velocities[:, k], offsets[:, k]
        f = _element_force(p, v, law)
        f0.append(f)
        J.append(ca.jacobian(f, v))
        a_free.append(
            centre_acc[k // K]
            + ca.cross(omega_dot, o)
            + ca.cross(ring.omega, ca.cross(ring.omega, o))
        )
        arms.append(p - ring.p)
    M = ca.diagcat(ring.mass * ca.SX.eye(3), inertia)
    g = [f0[k] + dt * ca.mtimes(J[k], a_free[k]) for k in range(P)]
    BtJB = ca.SX.zeros(6, 6)
    for k in range(P):
        Bk = ca.horzcat(ca.SX.eye(3), -ca.skew(arms[k]))
        BtJB += ca.mtimes([Bk.T, J[k], Bk])
    wrench = ca.vertcat(
        sum(g, ca.SX.zeros(3)), sum((ca.cross(arms[k], g[k]) for k in range(P)), ca.SX.zeros(3))
    )
    y = ca.solve(M - dt * BtJB, wrench)
    forces = []
    mu = law[3]
    for k in range(P):
        f = g[k] + dt * ca.mtimes(J[k], y[:3] - ca.cross(arms[k], y[3:]))
        fn_ = ca.fmax(f[2], 0)
        ft = ca.sqrt(f[0] ** 2 + f[1] ** 2)
        cap = ca.if_else(ft > mu * fn_, mu * fn_ / ca.fmax(ft, _TINY), 1)
        forces.append(ca.vertcat(cap * f[0], cap * f[1], fn_))
    cols = [points[:, k] for k in range(P)]
    patch = _patch(cols, forces, cols[:K] + cols[-K:], ring.lowest_point())
    what = (
        "lowest points of the window spheres" if K == 1 else f"the {K} corners of each window box"
    )
    name = f"ring_contact_step_w{W}" if K == 1 else f"ring_contact_step_box{K}_w{W}"
    return (
        name,
        [
            (
                "x",
                x,
                "[theta, psi, phi (rad), com (m), vcom (m/s), omega (rad/s, in C)] of the "
                "PyBullet hub",
            ),
            ("shape", shape3, "[b (m), db (m/s), ddb (m/s^2)] commanded"),
            ("params", params, PARAMS_DOC),
            ("discrete", disc, DISCRETE_DOC),
            ("points", points, f"{what}, measured (m, C), {K} per slot, slot order"),
            ("velocities", velocities, "velocities of their material points, measured (m/s)"),
            ("offsets", offsets, "each point minus its element's centre (m, C)"),
            ("dt", dt, "the step (s)"),
        ],
        [
            ("forces", ca.horzcat(*forces), "force at each point (N)"),
            ("patch", patch, "[" + ", ".join(PATCH_NAMES) + "] of those forces (N, m, 1, N m, m)"),
        ],
        f"Contact forces of one PyBullet step over {S} elements: the paper's law, linearly "
        "implicit with the rigid ring's mobility.",
    )
