"""The ring's contact patch on the paper's contact law: the element lattice smeared into a bed.

Public entry points: ``bed_function()`` (the sink and the centre of pressure of a rolling
ring on a Kelvin–Voigt bed), ``rolling_resistance_function()`` (the couple that load offset
puts about the contact, gimbal-frame components), ``pivot_function()`` (the friction over the
patch and its pivot couple) and ``couple_function()`` (the three made consistent with the
torus's contact force).  ``build_functions(fn)`` returns the first three named for code
generation; codegen composes the patch model's ODE and outputs from them.

Derivation (docs/results/patch-study, sections 3 and 7):
- The elements sit at equal hub angles Δβ = 2π/N on the ellipse r(σ; a, b); at the contact
  r = b and r' = 0, so neighbours are Δs = b Δβ = 2π b/N apart there.  Each element's law is
  f = s(d, w)(k d + c ḋ) clipped at 0; smeared over Δs it is a bed of k' = k/Δs, c' = c/Δs per
  unit length.  The element-phase average of the element sum is this integral exactly
  (mean over ξ of Σ_j f((j + ξ)Δs) = (1/Δs) ∫ f dx).
- The sphere centres lie on the ellipse and each sphere touches with its lowest point, r_s below
  its centre, so the penetration follows the centre curve: d(x) = δ − x²/(2R) with R the
  curvature radius of that curve seen from the plane, R = (a²/b)/sin θ, and x forward (along
  −g₁ for a positive spin) from the lowest point.
- The material passes the lowest point at u = b φ̇ (the ellipse is fixed in G), so points ahead
  approach the plane: ḋ = u x/R.
- The sink δ solves ∫ p dx = W (W the normal force); Newton from above converges monotonically
  because W(δ) is increasing and convex.  The load's offset ahead, e = ∫ p x dx / W, gives the
  rolling-resistance couple about the contact (−e g₁) × W e_z = (0, e W cos θ, −e W sin θ).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

#: Quadrature points over the patch [−√(2Rδ), √(2Rδ)] (trapezoid) and Newton steps for δ:
#: 201 and 12 give δ and e to 1e-5 relative of 401 and 25 on the paper's ring.
PATCH_POINTS = 201
NEWTON_STEPS = 12

BED_INPUTS = (
    ("normal_force", "W, the normal load on the patch (N)"),
    ("curvature_radius", "R, the radius of the penetration profile d = delta - x^2/(2R) (m)"),
    ("speed", "u, the speed at which the material passes the lowest point (m/s)"),
    ("stiffness", "k', the bed's stiffness per unit length (N/m^2)"),
    ("damping", "c', the bed's damping per unit length (N s/m^2)"),
    ("transition_width", "w, the law's smoothing depth (m)"),
)


def _smoothing(d, w):
    """The law's s(d, w): 0 below 0, 3z² − 2z³ with z = d/w on [0, w], 1 above."""
    z = ca.fmin(ca.fmax(d / ca.fmax(w, 1e-12), 0), 1)
    return z * z * (3 - 2 * z)


def _load(delta, R, u, kp, cp, w):
    """(W, ∫p x dx) of the bed at sink δ by the trapezoid rule over the penetrated span."""
    half = ca.sqrt(2 * R * delta)
    xi = np.linspace(-1.0, 1.0, PATCH_POINTS)
    weights = np.full(PATCH_POINTS, xi[1] - xi[0])
    weights[[0, -1]] *= 0.5
    x = half * ca.DM(xi)
    d = delta - x * x / (2 * R)
    p = ca.fmax(_smoothing(d, w) * (kp * d + cp * u * x / R), 0)
    return half * ca.dot(ca.DM(weights), p), half * ca.dot(ca.DM(weights), p * x)


def bed_function() -> ca.Function:
    """patch_bed(W, R, u, k', c', w) -> (sink δ (m), cop_offset e (m), load check ∫p (N)).

    An MX Function that calls one SX Newton step NEWTON_STEPS times: inlined, the unrolled
    iteration made the generated C compile for minutes."""
    sx_args = [ca.SX.sym(name) for name, _ in BED_INPUTS]
    W, R, u, kp, cp, w = sx_args
    d_sym = ca.SX.sym("delta")
    load_sym, moment_sym = _load(d_sym, R, u, kp, cp, w)
    step = ca.Function(
        "patch_bed_newton_step",
        [d_sym, *sx_args],
        [ca.fmax(d_sym - (load_sym - W) / ca.jacobian(load_sym, d_sym), 1e-12)],
    )
    evaluate = ca.Function("patch_bed_load", [d_sym, *sx_args], [load_sym, moment_sym])
    args = [ca.MX.sym(name) for name, _ in BED_INPUTS]
    W, R, u, kp, cp, w = args
    # Start above the root: the spring-only sink of the law without smoothing, plus w.
    delta = (3 * W / (4 * kp * ca.sqrt(2 * R))) ** (2.0 / 3.0) + w
    for _ in range(NEWTON_STEPS):
        delta = step(delta, *args)
    load, moment = evaluate(delta, *args)
    return ca.Function(
        "patch_bed",
        args,
        [delta, moment / ca.fmax(load, 1e-12), load],
        [name for name, _ in BED_INPUTS],
        ["sink", "cop_offset", "load"],
    )


def rolling_resistance_function(bed: ca.Function) -> ca.Function:
    """patch_rolling_resistance(W, a, b, θ, φ̇, N, k, c, w) -> (couple in G, δ, e)."""
    W, a, b, theta, dphi, n, k, c, w = (
        ca.MX.sym(v) for v in ("W", "a", "b", "theta", "dphi", "n", "k", "c", "w")
    )
    spacing = 2 * np.pi * b / n
    R = a * a / b / ca.sin(theta)
    delta, e, _ = bed(ca.fmax(W, 1e-9), R, b * dphi, k / spacing, c / spacing, w)
    couple = ca.vertcat(0, e * W * ca.cos(theta), -e * W * ca.sin(theta))
    return ca.Function(
        "patch_rolling_resistance",
        [W, a, b, theta, dphi, n, k, c, w],
        [couple, delta, e],
        [
            "normal_force",
            "a",
            "b",
            "theta",
            "dphi",
            "elements",
            "stiffness",
            "damping",
            "transition_width",
        ],
        ["couple", "sink", "cop_offset"],
    )


def build_functions(fn) -> dict:
    """{name: (Function, docstring)} through codegen's ``fn(name, inputs, outputs, doc)``."""
    bed = bed_function()
    ins = [ca.MX.sym(name) for name, _ in BED_INPUTS]
    out = bed(*ins)
    funcs = {
        "patch_bed": fn(
            "patch_bed",
            [(name, v, doc) for (name, doc), v in zip(BED_INPUTS, ins)],
            [
                ("sink", out[0], "delta, the lowest point's penetration (m)"),
                ("cop_offset", out[1], "e, the centre of pressure's offset ahead (m)"),
                ("load", out[2], "the integral of p at delta (N): W where it converged"),
            ],
            "The ring's patch on a Kelvin-Voigt bed: p = max(s(d, w)(k' d + c' u x/R), 0) with "
            "d = delta - x^2/(2R), x forward; delta solves the integral of p = W.",
        )
    }
    rr = rolling_resistance_function(bed)
    names = [
        ("normal_force", "W (N)"),
        ("a", "semi-axis along the line of nodes (m)"),
        ("b", "semi-axis through the contact (m)"),
        ("theta", "nutation (rad, pi/2 upright)"),
        ("dphi", "spin rate (rad/s)"),
        ("elements", "number of elements N"),
        ("stiffness", "element contact stiffness k (N/m)"),
        ("damping", "element contact damping c (N s/m)"),
        ("transition_width", "the law's smoothing depth w (m)"),
    ]
    ins = [ca.MX.sym(name) for name, _ in names]
    out = rr(*ins)
    funcs["patch_rolling_resistance"] = fn(
        "patch_rolling_resistance",
        [(name, v, doc) for (name, doc), v in zip(names, ins)],
        [
            ("couple", out[0], "(-e g1) x W e_z about the contact, G components (N m)"),
            ("sink", out[1], "delta (m)"),
            ("cop_offset", out[2], "e ahead of the lowest point (m)"),
        ],
        "Rolling resistance of the element lattice smeared at the contact: k' = k/ds, "
        "c' = c/ds with ds = 2 pi b/N, R = (a^2/b)/sin(theta), u = b dphi.",
    )
    pivot = pivot_function()
    ins = [ca.MX.sym(name) for name, _ in PIVOT_INPUTS]
    out = pivot(*ins)
    funcs["patch_pivot"] = fn(
        "patch_pivot",
        [(name, v, doc) for (name, doc), v in zip(PIVOT_INPUTS, ins)],
        [
            ("couple", out[0], "the friction's moment about the lowest point, G components (N m)"),
            ("slip", out[1], "the patch's translational slip [along g1, lateral] (m/s)"),
            ("force", out[2], "the friction it sums to [along g1, lateral] (N)"),
        ],
        "Friction over the patch: the lattice's slip field plus one translational slip solved "
        "so that the law's friction sums to the demanded force; its moment is the pivot couple.",
    )
    return funcs


#: Quadrature points of the friction field and Newton steps of its translational slip.
FRICTION_POINTS = 101
SLIP_NEWTON_STEPS = 12

PIVOT_INPUTS = (
    ("theta", "nutation (rad, pi/2 upright)"),
    ("dtheta", "tilt rate (rad/s)"),
    ("dpsi", "heading rate (rad/s)"),
    ("dphi", "spin rate (rad/s)"),
    ("a", "semi-axis along the line of nodes (m)"),
    ("b", "semi-axis through the contact (m)"),
    ("da", "its rate (m/s)"),
    ("db", "its rate (m/s)"),
    ("friction_1", "tangential force the no-slip constraint demands, along g1 (N)"),
    ("friction_lateral", "the same across the travel, along e_z x g1 (N)"),
    ("sink", "delta, from patch_bed (m)"),
    ("curvature_radius", "R (m)"),
    ("speed", "u = b dphi (m/s)"),
    ("stiffness", "k' per unit length (N/m^2)"),
    ("damping", "c' per unit length (N s/m^2)"),
    ("transition_width", "w (m)"),
    ("friction", "mu (1)"),
    ("critical_velocity", "v_c (m/s)"),
)


def pivot_function() -> ca.Function:
    """patch_pivot(PIVOT_INPUTS) -> (couple in G (N m), slip [along g1, lateral] (m/s), the
    friction force it reproduces [along g1, lateral] (N)).

    The friction field over the patch.  Each point of the lattice slides relative to the
    lowest point by the exact kinematics of the elements, v(s) − v(−π/2) = ω × (ρ(s) − ρ(−π/2))
    + ṙ(s) e(s) − ḃ e(−π/2): the material flows along the ellipse fixed in G, so the lateral
    slip grows as x (ψ̇ + (b/a)² φ̇ cos θ), not with the rotation about the normal.  All points
    share one translational slip σ, solved by damped Newton so that the law's friction
    f = −μ p v/max(|v|, v_c) sums to the force the no-slip constraint demands; p is the bed's.
    The couple is the friction's moment about the lowest point, ∫ x f_lat dx e_z."""
    names = [n for n, _ in PIVOT_INPUTS]
    sx = [ca.SX.sym(n) for n in names]
    th, dth, dps, dph, a, b, da, db, ft1, ftl, delta, R, u, kp, cp, w, mu, vc = sx
    from .discrete import _radius_functions

    radius = _radius_functions()
    st, ct = ca.sin(th), ca.cos(th)
    omega = ca.vertcat(dth, dps * st, dps * ct + dph)
    lateral = ca.vertcat(0, ct, -st)  # e_z × g1 in G: horizontal, across the travel

    def point(s):
        r, r_s, r_a, r_b = radius(s, a, b)
        e = ca.vertcat(ca.cos(s), ca.sin(s), 0)
        return ca.cross(omega, r * e) + (r_s * dph + r_a * da + r_b * db) * e

    v0 = point(-np.pi / 2)
    half = ca.sqrt(2 * R * delta)
    xi = np.linspace(-1, 1, FRICTION_POINTS)
    weights = np.full(FRICTION_POINTS, xi[1] - xi[0])
    weights[[0, -1]] *= 0.5
    xs, dv1, dvl, load = [], [], [], []
    for k in range(FRICTION_POINTS):
        x = half * xi[k]
        dv = point(-np.pi / 2 + x / b) - v0
        dv1.append(dv[0])
        dvl.append(ca.dot(dv, lateral))
        d = delta - x * x / (2 * R)
        load.append(ca.fmax(_smoothing(d, w) * (kp * d + cp * u * (-x) / R), 0) * half * weights[k])
        xs.append(x)
    xs, dv1, dvl, load = (ca.vertcat(*q) for q in (xs, dv1, dvl, load))

    def forces(s1, sl):
        v1, vl = s1 + dv1, sl + dvl
        scale = -mu * load / ca.sqrt(ca.fmax(v1 * v1 + vl * vl, vc * vc))
        return ca.sum1(scale * v1), ca.sum1(scale * vl), ca.sum1(xs * scale * vl)

    total = ca.fmax(ca.sum1(load), 1e-9)
    # start from the viscous (below v_c) solution about the load-weighted field
    start = ca.Function(
        "patch_pivot_start",
        sx,
        [
            -ca.dot(load, dv1) / total - ft1 * vc / (mu * total),
            -ca.dot(load, dvl) / total - ftl * vc / (mu * total),
        ],
    )
    s1, sl = ca.SX.sym("s1"), ca.SX.sym("sl")
    g = ca.vertcat(*forces(s1, sl)[:2]) - ca.vertcat(ft1, ftl)
    newton = ca.solve(ca.jacobian(g, ca.vertcat(s1, sl)), g)
    limit = 5 * vc  # the force is flat far from the root: cap the step
    step = ca.Function(
        "patch_pivot_newton_step",
        [s1, sl, *sx],
        [
            s1 - ca.fmax(ca.fmin(newton[0], limit), -limit),
            sl - ca.fmax(ca.fmin(newton[1], limit), -limit),
        ],
    )
    f1, fl, mz = forces(s1, sl)
    final = ca.Function(
        "patch_pivot_couple", [s1, sl, *sx], [mz * ca.vertcat(0, st, ct), ca.vertcat(f1, fl)]
    )
    mx = [ca.MX.sym(n) for n in names]
    m1, ml = start(*mx)
    for _ in range(SLIP_NEWTON_STEPS):
        m1, ml = step(m1, ml, *mx)
    couple, check = final(m1, ml, *mx)
    return ca.Function(
        "patch_pivot", mx, [couple, ca.vertcat(m1, ml), check], names, ["couple", "slip", "force"]
    )


#: Columns of ``patch_outputs_*``: the cascade model's, then the patch's own.
PATCH_COLUMNS = (
    "sink",
    "cop_offset",
    "couple_tilt",
    "couple_pivot",
    "couple_rolling",
    "slip_1",
    "slip_lateral",
)
#: The discrete-ring settings vector the patch model reads (as the twin's ``discrete``).
DISCRETE_DOC = (
    "[elements N, sphere_radius (m), hub_mass (kg, unused), contact_stiffness (N/m), "
    "contact_damping (N s/m), transition_width (m), friction (1), critical_velocity (m/s)]"
)
#: Fixed-point passes couple -> contact force -> couple (the force is linear in the couple,
#: with a gain of order r_s/b: three passes change the couple by < 1e-6 relative).
COUPLE_PASSES = 3


#: The patch couple's terms; ``couple_function(terms=...)`` leaves some out for the ablation.
COUPLE_TERMS = ("rolling_resistance", "pivot")


def couple_function(torus_force, rolling_resistance, pivot, terms=COUPLE_TERMS) -> ca.Function:
    """patch_couple(x, y, ddb, a, da, params, discrete) -> (couple, force, sink, cop_offset,
    slip): the patch couple about the torus's contact, consistent with its contact force.
    ``terms`` (a subset of COUPLE_TERMS) is what the couple sums; the generated model has both,
    the ablation (docs/results/patch-study/ablation_model.py) leaves them out one at a time."""
    unknown = set(terms) - set(COUPLE_TERMS)
    if unknown:
        raise ValueError(f"unknown couple terms {sorted(unknown)}; valid: {COUPLE_TERMS}")
    x, y, params, disc = (
        ca.MX.sym(n, k) for n, k in (("x", 8), ("y", 8), ("params", 4), ("discrete", 8))
    )
    ddb, a, da = ca.MX.sym("ddb"), ca.MX.sym("a"), ca.MX.sym("da")
    th, psi = x[0], x[1]
    b, db = y[6], y[7]
    n, rs, k, c, w, mu, vc = disc[0], disc[1], disc[3], disc[4], disc[5], disc[6], disc[7]
    st, ct = ca.sin(th), ca.cos(th)
    cp_, sp_ = ca.cos(psi), ca.sin(psi)
    G = ca.vertcat(
        ca.horzcat(cp_, -sp_ * ct, sp_ * st),
        ca.horzcat(sp_, cp_ * ct, -cp_ * st),
        ca.horzcat(0, st, ct),
    )
    spacing = 2 * np.pi * b / n
    R = a * a / b / st
    couple = ca.MX.zeros(3)
    for _ in range(COUPLE_PASSES):
        force = torus_force(x, y, ddb, couple, params, rs)
        force_G = ca.mtimes(G.T, force)
        W = ca.fmax(force[2], 1e-9)
        rr, sink, offset = rolling_resistance(W, a, b, th, x[5], n, k, c, w)
        pv, slip, _ = pivot(
            th,
            x[3],
            x[4],
            x[5],
            a,
            b,
            da,
            db,
            force_G[0],
            ca.dot(force_G, ca.vertcat(0, ct, -st)),
            sink,
            R,
            b * x[5],
            k / spacing,
            c / spacing,
            w,
            mu,
            vc,
        )
        parts = [v for name, v in zip(COUPLE_TERMS, (rr, pv)) if name in terms]
        couple = sum(parts[1:], parts[0]) if parts else ca.MX.zeros(3)
    force = torus_force(x, y, ddb, couple, params, rs)
    return ca.Function(
        "patch_couple",
        [x, y, ddb, a, da, params, disc],
        [couple, force, sink, offset, slip],
        ["x", "y", "ddb", "a", "da", "params", "discrete"],
        ["couple", "force", "sink", "cop_offset", "slip"],
    )
