"""The ring's contact patch on the paper's contact law: the element lattice smeared into a bed.

Public entry points: ``bed_function()`` (the sink and the centre of pressure of a rolling
ring on a Kelvin–Voigt bed) and ``rolling_resistance_function()`` (the couple that load offset
puts about the contact, gimbal-frame components).  ``build_functions(fn)`` returns them named for
code generation.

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
    return funcs
