"""The ring's contact patch as a Kelvin–Voigt bed: the element lattice smeared at the contact.

Public entry points: ``bed_function()`` (the sink and the centre of pressure of a rolling ring
on the bed) and ``rolling_resistance_function()`` (the couple that load offset puts about the
contact, gimbal-frame components); derivation/patch.py composes them.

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
- The pressure is piecewise polynomial in x between the span's ends (d = 0, p = 0) and the cut
  d = w, so Gauss–Legendre points per piece integrate it exactly.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

#: Gauss–Legendre points per piece of the loaded span.  Between the roots of d = 0, d = w and
#: p = 0 the pressure is a polynomial in x (s(d) cubic in d, d quadratic in x, times the linear
#: law): degree 8, its moment 9, so five points per piece integrate both exactly.
PIECE_POINTS = 5
#: Newton steps for δ from above (W(δ) is increasing and convex): 12 converge to 1e-12
#: relative from the start above on every ground of the validity maps.
NEWTON_STEPS = 12
#: Newton steps of the sink and of the slip in the patch couple's later passes, from the
#: previous pass's: after a 2 % move of the demand, 3 leave at most 4e-5 N of the friction
#: (quadratic convergence; tests/test_bed.py), and the passes move it by less.
REFINE_STEPS = 3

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


def _gauss(lo, hi, points):
    """Gauss–Legendre nodes and weights of ``points`` points on [lo, hi]."""
    xi, wi = np.polynomial.legendre.leggauss(points)
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    return [mid + half * float(v) for v in xi], [half * float(v) for v in wi]


def _pressure(x, delta, R, u, kp, cp, w):
    """p(x) = max(s(d, w)(k' d + c' u x/R), 0), d = δ − x²/(2R), x forward."""
    d = delta - x * x / (2 * R)
    return ca.fmax(_smoothing(d, w) * (kp * d + cp * u * x / R), 0)


def _span(delta, R, u, kp, cp, w):
    """(rear, front, x_w): the loaded span's ends (forward, m) and where s(d) reaches 1.

    The law's root k'(δ − x²/2R) + c'u x/R = 0 is x = q ± √(q² + h²) with q = c'u/k' and
    h = √(2Rδ); one root lies in [−h, h], behind the lowest point for u > 0 (the damper pulls
    the rear off the plane), ahead of it for u < 0.  Each is taken in its cancellation-free form."""
    h2 = 2 * R * delta
    h = ca.sqrt(h2)
    q = cp * u / kp
    root = ca.sqrt(q * q + h2)
    rear = ca.if_else(q >= 0, -h2 / (root + q), -h)
    front = ca.if_else(q >= 0, h, h2 / (root - q))
    # s = 1 for |x| < x_w; the floor keeps d x_w/dδ finite (0 times it) while δ < w
    x_w = ca.sqrt(ca.fmax(2 * R * (delta - w), 0) + 1e-20)
    return rear, front, x_w


def _loaded_span(delta, R, u, kp, cp, w):
    """Nodes x (forward, m) and weights (m) of the loaded span (``_span``), cut where d = w:
    PIECE_POINTS Gauss–Legendre points per piece, exact for ∫p dx and ∫p x dx."""
    rear, front, x_w = _span(delta, R, u, kp, cp, w)
    cuts = [rear, ca.fmin(ca.fmax(-x_w, rear), front), ca.fmin(ca.fmax(x_w, rear), front), front]
    xs, ws = [], []
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        x, wt = _gauss(lo, hi, PIECE_POINTS)
        xs += x
        ws += wt
    return ca.vertcat(*xs), ca.vertcat(*ws)


def _load(delta, R, u, kp, cp, w):
    """(W, ∫p x dx) of the bed at sink δ."""
    x, wt = _loaded_span(delta, R, u, kp, cp, w)
    p = _pressure(x, delta, R, u, kp, cp, w)
    return ca.dot(wt, p), ca.dot(wt, p * x)


def bed_function(refine: bool = False) -> ca.Function:
    """patch_bed(W, R, u, k', c', w) -> (sink δ (m), cop_offset e (m), load check ∫p (N)).

    With ``refine``, patch_bed_refine(δ₀, W, R, u, k', c', w): REFINE_STEPS Newton steps from a
    sink δ₀ near the root (the patch couple's later passes, whose load has barely moved).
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
    if refine:
        guess = ca.MX.sym("sink_guess")
        delta, steps = guess, REFINE_STEPS
    else:
        # Start above the root: the spring-only sink of the law without smoothing, plus w.
        delta, steps = (3 * W / (4 * kp * ca.sqrt(2 * R))) ** (2.0 / 3.0) + w, NEWTON_STEPS
    for _ in range(steps):
        delta = step(delta, *args)
    load, moment = evaluate(delta, *args)
    return ca.Function(
        "patch_bed_refine" if refine else "patch_bed",
        ([guess] if refine else []) + args,
        [delta, moment / ca.fmax(load, 1e-12), load],
        (["sink_guess"] if refine else []) + [name for name, _ in BED_INPUTS],
        ["sink", "cop_offset", "load"],
    )


RR_INPUTS = (
    ("normal_force", "W (N)"),
    ("a", "semi-axis along the line of nodes (m)"),
    ("b", "semi-axis through the contact (m)"),
    ("theta", "nutation (rad, pi/2 upright)"),
    ("dphi", "spin rate (rad/s)"),
    ("elements", "number of elements N"),
    ("stiffness", "element contact stiffness k (N/m)"),
    ("damping", "element contact damping c (N s/m)"),
    ("transition_width", "the law's smoothing depth w (m)"),
)


def rolling_resistance_function(bed: ca.Function) -> ca.Function:
    """patch_rolling_resistance(W, a, b, θ, φ̇, N, k, c, w) -> (couple in G, δ, e); from
    patch_bed_refine, patch_rolling_resistance_refine(δ₀, W, ...)."""
    refine = bed.name() == "patch_bed_refine"
    guess = [ca.MX.sym("sink_guess")] if refine else []
    args = [ca.MX.sym(name) for name, _ in RR_INPUTS]
    W, a, b, theta, dphi, n, k, c, w = args
    spacing = 2 * np.pi * b / n
    R = a * a / b / ca.sin(theta)
    delta, e, _ = bed(*guess, ca.fmax(W, 1e-9), R, b * dphi, k / spacing, c / spacing, w)
    couple = ca.vertcat(0, e * W * ca.cos(theta), -e * W * ca.sin(theta))
    return ca.Function(
        "patch_rolling_resistance" + ("_refine" if refine else ""),
        guess + args,
        [couple, delta, e],
        (["sink_guess"] if refine else []) + [name for name, _ in RR_INPUTS],
        ["couple", "sink", "cop_offset"],
    )
