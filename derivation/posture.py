"""Posture subsystem Σ_pos: shape (a, b) -> inertia, derived with SymPy.

Public entry points
-------------------
posture_matrices()      E(ξ), B(ξ) of the six-state model E ξ̇ = B u, derived from the definitions.
radius_on_ellipse()     r(σ; a, b), the radius of the ellipse at polar angle σ.
perimeter_expression()  P(a, b) as a closed expression (Gauss–Kummer / AGM, fixed iterations).
inertia_expressions()   I₁, I₂, I₃ for the mass models ``arc`` and ``angle``.
check_arc_identity()    the integration-by-parts identity behind the ``arc`` closed form.

Every length is in m, mass in kg, inertia in kg·m².  The ellipse lies in the gimbal frame G:
semi-axis ``a`` along G-x (the line of nodes), ``b`` along G-y (towards the contact point,
which sits at G-(0, −b, 0)).
"""

from __future__ import annotations

import sympy as sp

from cobra_build import SETTINGS

#: Iterations of the arithmetic–geometric mean in P(a, b); each one squares the error.
AGM_ITERATIONS = SETTINGS["agm_iterations"]

a, b = sp.symbols("a b", positive=True)
mass = sp.symbols("m", positive=True)


def posture_matrices():
    """Derive E(ξ) and B(ξ) of E(ξ) ξ̇ = B(ξ) u, ξ = [ξ₁, …, ξ₆] = [x, y, r, σ, a, b], u = [ȧ, ḃ].

    Rows come from: ξ₁ = r cos σ and ξ₂ = r sin σ (polar change of variables), the ellipse
    equation ξ₁²/a² + ξ₂²/b² = 1, radial shape change (the lump keeps its polar angle: the
    velocity component across the ray, r σ̇, is zero; scaled by γ/r to the paper's form
    γ(ξ) σ̇ = 0), and ȧ = u₁, ḃ = u₂.  Returns (E, B, xi, u).
    """
    t = sp.symbols("t")
    fns = [sp.Function(f"xi{i}")(t) for i in range(1, 7)]
    x1, x2, x3, x4, x5, x6 = fns
    u = sp.symbols("u1 u2")
    xi = sp.symbols("xi1:7")
    xid = sp.symbols("xid1:7")
    defs = [
        x1 - x3 * sp.cos(x4),
        x2 - x3 * sp.sin(x4),
        (x1**2 / x5**2 + x2**2 / x6**2 - 1) / 2,
    ]
    # Velocity across the ray through the lump, in polar variables: d/dt(r e_r) · e_σ = r σ̇.
    e_sigma = sp.Matrix([-sp.sin(x4), sp.cos(x4)])
    pos_polar = sp.Matrix([x3 * sp.cos(x4), x3 * sp.sin(x4)])
    across = sp.simplify(pos_polar.diff(t).dot(e_sigma))
    gamma = sp.sqrt(x5**2 * sp.cos(x4) ** 2 + x6**2 * sp.sin(x4) ** 2)
    rows = [d.diff(t) for d in defs] + [across * gamma / x3, x5.diff(t) - u[0], x6.diff(t) - u[1]]
    # Shape rates are inputs: ȧ = u₁, ḃ = u₂ wherever they appear.
    rate_subs = {x5.diff(t): u[0], x6.diff(t): u[1]}
    E = sp.zeros(6, 6)
    B = sp.zeros(6, 2)
    dsubs = {f.diff(t): d for f, d in zip(fns, xid)}
    for i, row in enumerate(rows):
        if i < 4:
            row = row.subs(rate_subs)
        row = sp.expand(row.subs(dsubs).subs(dict(zip(fns, xi))))
        for j in range(6):
            E[i, j] = sp.simplify(row.coeff(xid[j]))
        rest = sp.expand(row - sum(E[i, j] * xid[j] for j in range(6)))
        for k in range(2):
            B[i, k] = sp.simplify(-rest.coeff(u[k]))
        assert sp.simplify(rest + sum(B[i, k] * u[k] for k in range(2))) == 0, f"row {i} affine"
    return E, B, sp.Matrix(xi), sp.Matrix(u)


def radius_on_ellipse(sigma, a_=a, b_=b):
    """r(σ) = a b / √(b² cos²σ + a² sin²σ): the ellipse solved for the radius at polar angle σ."""
    return a_ * b_ / sp.sqrt(b_**2 * sp.cos(sigma) ** 2 + a_**2 * sp.sin(sigma) ** 2)


def perimeter_expression(a_=a, b_=b, iterations=AGM_ITERATIONS):
    """P(a, b) = ∫₀^{2π} √(a² sin²s + b² cos²s) ds in closed form.

    Gauss–Kummer: P = 2π (a² − Σₙ 2ⁿ⁻¹ cₙ²) / AGM(a, b), c₀² = a² − b², c_{n+1} = (aₙ − bₙ)/2.
    It has no square root of a difference, so it is smooth at the circle a = b.
    """
    an, bn = a_, b_
    correction = (a_**2 - b_**2) / 2
    weight = sp.Rational(1, 2)
    for _ in range(iterations):
        c = (an - bn) / 2
        an, bn = (an + bn) / 2, sp.sqrt(an * bn)
        weight *= 2
        correction += weight * c**2
    return 2 * sp.pi * (a_**2 - correction) / an


def check_arc_identity():
    """Verify with SymPy: sin²s Δ − (Δ + a ∂Δ/∂a)/3 = −⅓ d/ds[sin s cos s Δ],
    Δ = √(a²sin²s + b²cos²s).

    Integrated over a period, the right side vanishes, so
    ∫ sin²s Δ ds = (P + a ∂P/∂a)/3 and ∫ cos²s Δ ds = (P + b ∂P/∂b)/3.
    """
    s = sp.symbols("s", real=True)
    delta = sp.sqrt(a**2 * sp.sin(s) ** 2 + b**2 * sp.cos(s) ** 2)
    lhs = sp.sin(s) ** 2 * delta - (delta + a * delta.diff(a)) / 3
    rhs = -sp.Rational(1, 3) * sp.diff(sp.sin(s) * sp.cos(s) * delta, s)
    if sp.simplify(sp.expand((lhs - rhs) * delta)) != 0:
        raise AssertionError("arc-model inertia identity failed")
    return True


def _angle_model_integrals():
    """∫₀^{2π} r² sin²σ dσ and ∫₀^{2π} r² cos²σ dσ, by SymPy, through t = tan σ (twice the half
    turn)."""
    t = sp.symbols("t", real=True)
    sigma = sp.atan(t)
    r2_dsig = a**2 * b**2 / (b**2 + a**2 * t**2)  # r(σ)² dσ/dt
    assert sp.simplify(radius_on_ellipse(sigma) ** 2 * sigma.diff(t) - r2_dsig) == 0
    sin2, cos2 = t**2 / (1 + t**2), 1 / (1 + t**2)
    s2 = 2 * sp.integrate(
        a**2 * b**2 * t**2 / ((b**2 + a**2 * t**2) * (1 + t**2)), (t, -sp.oo, sp.oo)
    )
    c2 = 2 * sp.integrate(a**2 * b**2 / ((b**2 + a**2 * t**2) * (1 + t**2)), (t, -sp.oo, sp.oo))
    assert (
        sp.simplify(r2_dsig * sin2 - a**2 * b**2 * t**2 / ((b**2 + a**2 * t**2) * (1 + t**2))) == 0
    )
    assert sp.simplify(r2_dsig * cos2 - a**2 * b**2 / ((b**2 + a**2 * t**2) * (1 + t**2))) == 0
    return sp.simplify(s2), sp.simplify(c2)


def inertia_expressions(mass_model, P, P_a, P_b, a_=a, b_=b, m_=mass):
    """I₁ (about the line of nodes, G-x), I₂ (G-y), I₃ (ring normal, G-z) of the ellipse.

    Perpendicular distances: to G-x it is |y|, to G-y it is |x|, to G-z it is r.
    ``arc``: dm = (m/P) Δ ds on the parametric angle s (uniform per arc length); with the
    identity of check_arc_identity(): I₁ = m b² (P + a P_a)/(3P), I₂ = m a² (P + b P_b)/(3P).
    ``angle``: dm = m/(2π) dσ on the polar angle σ (equal lumps at equal hub angles).
    P, P_a, P_b are the perimeter and its partial derivatives (expressions or symbols).
    """
    if mass_model == "arc":
        check_arc_identity()
        I1 = m_ * b_**2 * (P + a_ * P_a) / (3 * P)
        I2 = m_ * a_**2 * (P + b_ * P_b) / (3 * P)
    elif mass_model == "angle":
        s2, c2 = _angle_model_integrals()
        I1 = m_ / (2 * sp.pi) * s2.subs({a: a_, b: b_})
        I2 = m_ / (2 * sp.pi) * c2.subs({a: a_, b: b_})
    else:
        raise ValueError(f"mass_model must be 'arc' or 'angle', got {mass_model!r}")
    return sp.simplify(I1), sp.simplify(I2), sp.simplify(I1 + I2)
