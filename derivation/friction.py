"""Friction over the ring's contact patch: the lattice's slip field under the bed's pressure.

Public entry point: ``pivot_function()`` (the translational slip that makes the law's friction
sum to the force the no-slip constraint demands, and the friction's moment about the contact:
the pivot couple); derivation/patch.py composes it.

The friction turns sharply near the patch's points of least slip speed and kinks where
|v| = v_c: its nodes follow them (``_friction_nodes``) on a polynomial interpolant of the slip
field, and reproduce a 40001-point trapezoid rule of the exact kinematics to 0.11 % of the pivot
couple (tests/test_bed.py).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .bed import REFINE_STEPS, _gauss, _loaded_span, _pressure, _span

#: Gauss–Legendre points per piece of the friction field (8: within 0.11 % of a 40001-point
#: trapezoid rule of the pivot couple on hard cases, 6: 0.5 %; tests/test_bed.py), and Newton
#: steps of its slip from the viscous start (8 give the heading of 30 on six grounds to 1e-5°).
FRICTION_PIECE_POINTS = 8
SLIP_NEWTON_STEPS = 8
#: Gauss–Newton steps that place the point of least slip speed on the field's interpolant.
LEAST_SLIP_STEPS = 2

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


#: Degree of the slip field's interpolant over the loaded span (Chebyshev–Lobatto points).
FIELD_DEGREE = 4
#: Samples per side of the span that seed the search for the point of least slip speed.
LEAST_SLIP_SAMPLES = 4


def _slip_field(th, dth, dps, dph, a, b, da, db, lo, hi):
    """Coefficients C_k, k = 0 … FIELD_DEGREE, each [along g1, lateral] (m/s), of the lattice's
    slip relative to the lowest point on the span x = m + r ξ, ξ in [−1, 1], dv ≈ Σ C_k ξ^k: the
    interpolant at Chebyshev–Lobatto points of the exact element kinematics
    v(s) − v(−π/2) = ω × (ρ(s) − ρ(−π/2)) + ṙ(s) e(s) − ḃ e(−π/2), s = −π/2 + x/b."""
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
    nodes = np.cos(np.pi * np.arange(FIELD_DEGREE + 1) / FIELD_DEGREE)
    inverse = np.linalg.inv(np.vander(nodes, increasing=True))
    m, r = (lo + hi) / 2, (hi - lo) / 2
    values = []
    for xi in nodes:
        dv = point(-np.pi / 2 + (m + r * float(xi)) / b) - v0
        values.append(ca.horzcat(dv[0], ca.dot(dv, lateral)))
    return ca.mtimes(ca.DM(inverse), ca.vertcat(*values))  # (degree + 1) × 2


def _polyval(coef, xi):
    """Σ coef[k] ξ^k (rows of coef) and its ξ-derivative, Horner."""
    n = coef.shape[0]
    value, slope = coef[n - 1, :].T, ca.DM.zeros(2)
    for k in range(n - 2, -1, -1):
        slope = slope * xi + value
        value = value * xi + coef[k, :].T
    return value, slope


def _friction_nodes(slip, coef, r, vc):
    """Nodes and weights in ξ over [−1, 1] for the friction of v(ξ) = slip + Σ C_k ξ^k.

    The law's direction v/|v| turns within |v(ξ0)|/|v'(ξ0)| of a point ξ0 of least slip speed,
    a few mm of the patch, and its magnitude kinks where |v| = v_c.  The field is near a
    parabola, along which |v| has at most two local minima, one on either side of the vertex:
    the span is cut there, and on each side ξ0 is found (samples, then Gauss–Newton), the side
    cut at ξ0 ± Δ (the viscous core, |v| < v_c, where the law is polynomial) and graded
    towards it by ξ = ξ0 + ℓ sinh t (ℓ = max(|v(ξ0)|, v_c)/|v'(ξ0)|): for a linear field
    |v| = |v(ξ0)| cosh t, so dξ/|v| = dt/|v'| and the integrand is smooth in t."""

    def v(xi):
        val, sl = _polyval(coef, xi)
        return slip + val, sl

    c1, c2 = coef[1, :].T, coef[2, :].T
    vertex = -ca.dot(c1, c2) / ca.fmax(2 * ca.dot(c2, c2), 1e-18)
    vertex = ca.fmin(ca.fmax(vertex, -1), 1)
    xs, ws = [], []
    for lo, hi in ((-1, vertex), (vertex, 1)):
        best, best_f = None, None
        for j in range(LEAST_SLIP_SAMPLES):
            xi = lo + (hi - lo) * (j + 0.5) / LEAST_SLIP_SAMPLES
            val, _ = v(xi)
            f = ca.dot(val, val)
            if best is None:
                best, best_f = xi, f
            else:
                best = ca.if_else(f < best_f, xi, best)
                best_f = ca.fmin(f, best_f)
        x0 = best
        for _ in range(LEAST_SLIP_STEPS):
            val, g = v(x0)
            x0 = ca.fmin(ca.fmax(x0 - ca.dot(val, g) / ca.fmax(ca.dot(g, g), 1e-18), lo), hi)
        val, g = v(x0)
        g = ca.fmax(ca.norm_2(g), 1e-9 * r)
        least = ca.norm_2(val)
        core = ca.sqrt(ca.fmax(vc * vc - least * least, 0) + 1e-30) / g
        scale = ca.fmax(least, vc) / g
        a_, b_ = ca.fmin(ca.fmax(x0 - core, lo), hi), ca.fmin(ca.fmax(x0 + core, lo), hi)
        cx, cw = _gauss(a_, b_, FRICTION_PIECE_POINTS)
        xs += cx
        ws += cw
        for p_, q_ in ((lo, a_), (b_, hi)):
            ts, wt = _gauss(
                ca.asinh((p_ - x0) / scale), ca.asinh((q_ - x0) / scale), FRICTION_PIECE_POINTS
            )
            xs += [x0 + scale * ca.sinh(t) for t in ts]
            ws += [wi * scale * ca.cosh(t) for t, wi in zip(ts, wt)]
    return ca.vertcat(*xs), ca.vertcat(*ws)


def pivot_function(refine: bool = False) -> ca.Function:
    """patch_pivot(PIVOT_INPUTS) -> (couple in G (N m), slip [along g1, lateral] (m/s), the
    friction force it reproduces [along g1, lateral] (N)).

    The friction field over the patch.  Each point of the lattice slides relative to the
    lowest point by the element kinematics (``_slip_field``): the material flows along the
    ellipse fixed in G, so the lateral slip grows as x (ψ̇ + (b/a)² φ̇ cos θ), not with the
    rotation about the normal.  All points share one translational slip σ, solved by damped
    Newton so that the law's friction f = −μ p v/max(|v|, v_c) sums to the force the no-slip
    constraint demands; p is the bed's.  The couple is the friction's moment about the lowest
    point, ∫ x f_lat dx e_z, integrated on nodes that follow the field (``_friction_nodes``).
    With ``refine``, patch_pivot_refine(σ₀, PIVOT_INPUTS): REFINE_STEPS from a slip σ₀."""
    names = [n for n, _ in PIVOT_INPUTS]
    sx = [ca.SX.sym(n) for n in names]
    th, dth, dps, dph, a, b, da, db, ft1, ftl, delta, R, u, kp, cp, w, mu, vc = sx
    rear, front, _ = _span(delta, R, u, kp, cp, w)
    lo, hi = -front, -rear  # along g1: the front is at −x
    coef = _slip_field(th, dth, dps, dph, a, b, da, db, lo, hi)
    mid, rad = (lo + hi) / 2, (hi - lo) / 2
    bed_x, bed_w = _loaded_span(delta, R, u, kp, cp, w)
    bed_load = _pressure(bed_x, delta, R, u, kp, cp, w) * bed_w
    bed_xi = (-bed_x - mid) / ca.fmax(rad, 1e-12)
    mean_field = ca.DM.zeros(2)
    for k in range(bed_x.numel()):
        mean_field += bed_load[k] * _polyval(coef, bed_xi[k])[0]
    n_coef = FIELD_DEGREE + 1
    field = ca.Function(
        "patch_pivot_field",
        sx,
        [ca.vec(coef), mid, rad, ca.sum1(bed_load), mean_field],
    )
    coef_s, mid_s, rad_s = ca.SX.sym("coef", 2 * n_coef), ca.SX.sym("mid"), ca.SX.sym("rad")
    cmat = ca.reshape(coef_s, n_coef, 2)
    slip, demand = ca.SX.sym("slip", 2), ca.SX.sym("demand", 2)
    law = [delta, R, u, kp, cp, w, mu, vc]
    nodes = ca.Function(
        "patch_pivot_nodes",
        [slip, coef_s, rad_s, vc],
        list(_friction_nodes(slip, cmat, rad_s, vc)),
    )
    n_nodes = nodes.size1_out(0)
    xi_s, wi_s = ca.SX.sym("xi", n_nodes), ca.SX.sym("wi", n_nodes)
    v1, vl = [], []
    for k in range(n_nodes):
        val, _ = _polyval(cmat, xi_s[k])
        v1.append(slip[0] + val[0])
        vl.append(slip[1] + val[1])
    v1, vl = ca.vertcat(*v1), ca.vertcat(*vl)
    x_s = mid_s + rad_s * xi_s
    scale = -mu * rad_s * wi_s * _pressure(-x_s, delta, R, u, kp, cp, w)
    scale = scale / ca.sqrt(ca.fmax(v1 * v1 + vl * vl, vc * vc))
    force_sym = ca.vertcat(ca.sum1(scale * v1), ca.sum1(scale * vl))
    moment_sym = ca.sum1(x_s * scale * vl)
    forces = ca.Function(
        "patch_pivot_forces",
        [slip, xi_s, wi_s, coef_s, mid_s, rad_s, *law],
        [force_sym, moment_sym, ca.jacobian(force_sym, slip)],
    )
    limit = 5 * vc  # the force is flat far from the root: cap the step
    xi_n, wi_n = nodes(slip, coef_s, rad_s, vc)
    f_n, m_n, jac_n = forces(slip, xi_n, wi_n, coef_s, mid_s, rad_s, *law)
    newton = ca.solve(jac_n, f_n - demand)
    fin = [slip, coef_s, mid_s, rad_s, demand, *law]
    step = ca.Function(
        "patch_pivot_newton_step", fin, [slip - ca.fmax(ca.fmin(newton, limit), -limit)]
    )
    final = ca.Function("patch_pivot_couple", fin, [m_n, f_n])
    mx = [ca.MX.sym(n) for n in names]
    coef_m, mid_m, rad_m, total, mean_m = field(*mx)
    total = ca.fmax(total, 1e-9)
    demand_m = ca.vertcat(mx[8], mx[9])
    law_m = mx[10:18]
    mu_m, vc_m = mx[16], mx[17]
    if refine:
        guess = ca.MX.sym("slip_guess", 2)
        s, steps = guess, REFINE_STEPS
    else:
        # start from the viscous (below v_c) solution about the load-weighted field
        s, steps = -mean_m / total - demand_m * vc_m / (mu_m * total), SLIP_NEWTON_STEPS
    for _ in range(steps):
        s = step(s, coef_m, mid_m, rad_m, demand_m, *law_m)
    mz, check = final(s, coef_m, mid_m, rad_m, demand_m, *law_m)
    couple = mz * ca.vertcat(0, ca.sin(mx[0]), ca.cos(mx[0]))
    return ca.Function(
        "patch_pivot_refine" if refine else "patch_pivot",
        ([guess] if refine else []) + mx,
        [couple, s, check],
        (["slip_guess"] if refine else []) + names,
        ["couple", "slip", "force"],
    )
