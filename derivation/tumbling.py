"""Tumbling subsystem Σ_tbl by Newton–Euler about the centre of mass, derived with SymPy.

Public entry point: ``derive_tumbling()`` returns a ``TumblingModel`` of SymPy expressions;
``rot_x(q)`` and ``rot_z(q)`` are the elementary rotations it composes.

Method (see docs/guide/model.md): vectors are written in components of the gimbal frame
G = R_z(ψ) R_x(θ) (heading and tilt, no spin), in which the inertia is diagonal, I = diag(I₁, I₂,
I₃).
1. Kinematics: ω = Ω_G + φ̇ e₃ with Ω_G = (θ̇, ψ̇ sin θ, ψ̇ cos θ); CoM p = p_c + b e₂.
2. Rolling: the material point at the contact, r_c = −b e₂, moves radially at ḃ relative to
   the body (∂r/∂σ = ∂r/∂a = 0 there, ∂r/∂b = 1), and has zero velocity (no slip).  Solving
   that for ṗ_c gives the two nonholonomic constraints; the normal component vanishes
   identically, which is the holonomic one (the contact stays on the plane).
3. Linear momentum: F = m (a_cm − g) eliminates the contact force F.
4. Angular momentum about the CoM with H = I(t) ω (radial shape change carries none):
   dH/dt|_G + Ω_G × H = r_c × F.  Linear in (θ̈, ψ̈, φ̈): M₃ q̈ = N₃.

``derive_tumbling(tube=True)`` is the same derivation for the ring of the discrete model, whose
lumps touch the plane with spheres of radius r_s: a torus of tube radius r_s.  The contact (the
no-slip point and the point where F acts) is the sphere's lowest point, r_c = −b e₂ − r_s e_z
with e_z = (0, sin θ, cos θ) the plane normal in G; the sphere turns with its lump, so that
point's velocity is v + ω × r_c + ḃ(−e₂).  The contact patch adds a couple C (G components) to
the balance of step 4: dH/dt|_G + Ω_G × H = r_c × F + C.  With r_s > 0, M₃ is full and N₃
depends on b̈ (the CoM's acceleration along e₂ has the lever r_s cos θ about the contact).
Newton–Euler rather than Kane's method because the model's one non-standard ingredient,
H = I(t) ω with a time-varying inertia and a contact point that moves through the material,
is a direct statement of the momentum balance; with Kane's method it would have to be
re-expressed as generalised inertia forces, and the contact force (an output here) would be
a non-contributing force that needs a second pass to recover.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .posture import radius_on_ellipse

#: State x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy] (rad, rad/s, m): nutation (π/2 upright), precession,
#: spin, their rates, and the contact point in the plane frame C.
STATE_NAMES = ("theta", "psi", "phi", "dtheta", "dpsi", "dphi", "pc_x", "pc_y")
#: y = [I₁, I₂, I₃ (kg·m²), İ₁, İ₂, İ₃ (kg·m²/s), b (m), ḃ (m/s)] from the posture subsystem.
POSTURE_OUTPUT_NAMES = ("I1", "I2", "I3", "dI1", "dI2", "dI3", "b", "db")
#: Physical parameters [m (kg), g (m/s²), α (rad)].
PARAMETER_NAMES = ("mass", "gravity", "slope")
#: With ``tube=True``: the sphere radius r_s (m) and the patch couple C about the contact (N·m,
#: G components: tilt, pivot, rolling).
TUBE_NAMES = ("sphere_radius",)
COUPLE_NAMES = ("couple_1", "couple_2", "couple_3")


@dataclass
class TumblingModel:
    """SymPy expressions of the tumbling model (all in the plane frame C unless said)."""

    x: sp.Matrix  # state symbols (8)
    y: sp.Matrix  # posture outputs (8)
    ddb: sp.Symbol  # b̈ (m/s²)
    params: sp.Matrix  # [m, g, α], with tube=True [m, g, α, r_s]
    qdd: sp.Matrix  # symbols of (θ̈, ψ̈, φ̈)
    mass_matrix: sp.Matrix  # M (8×8) of M ẋ = N
    forcing: sp.Matrix  # N (8); with tube=True it depends on b̈ and the couple too
    # (θ̈, ψ̈, φ̈) = M₃⁻¹ N₃ (M₃ is triangular: solved exactly); None with tube=True (M₃ is
    # full: solved numerically by the generated code)
    accelerations: sp.Matrix | None
    contact_force: sp.Matrix  # F on the ring in C (3), in terms of x, y, b̈ and qdd
    com_position: sp.Matrix  # CoM in C (3)
    com_velocity: sp.Matrix  # CoM velocity in C (3)
    kinetic_energy: sp.Expr  # ½ m|v|² + ½ ωᵀ I ω
    potential_energy: sp.Expr  # −m g·p_cm, zero at the plane's origin
    couple: sp.Matrix | None = None  # with tube=True: the couple's symbols (3, G components)


def rot_x(q):
    """The rotation by q about x, as a SymPy matrix."""
    c, s = sp.cos(q), sp.sin(q)
    return sp.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(q):
    """The rotation by q about z, as a SymPy matrix."""
    c, s = sp.cos(q), sp.sin(q)
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def derive_tumbling(tube: bool = False) -> TumblingModel:
    """Derive Σ_tbl (steps 1–4 above): M ẋ = N, the accelerations and the contact force; with
    ``tube``, for the torus of tube radius r_s with a patch couple (see the module's docstring)."""
    t = sp.symbols("t")
    th, ps, ph, b = (sp.Function(n)(t) for n in ("theta", "psi", "phi", "b"))
    I = [sp.Function(f"I{k}")(t) for k in (1, 2, 3)]
    m, g, alpha = sp.symbols("mass gravity slope", positive=True)
    e2, e3 = sp.eye(3).col(1), sp.eye(3).col(2)

    R = rot_z(ps) * rot_x(th)  # G -> C
    Omega = sp.Matrix([th.diff(t), ps.diff(t) * sp.sin(th), ps.diff(t) * sp.cos(th)])
    omega = Omega + ph.diff(t) * e3

    # Rolling without slip.  The lump at the contact sits at polar angle −π/2 of the ellipse
    # that is fixed in G; its radial rate relative to the body follows from r(σ; a, b).
    sig, a_s, b_s = sp.symbols("sigma a_s b_s", positive=True)
    r = radius_on_ellipse(sig, a_s, b_s)
    at_contact = {sig: -sp.pi / 2}
    dr_dsig, dr_da, dr_db = (sp.simplify(r.diff(v).subs(at_contact)) for v in (sig, a_s, b_s))
    assert (dr_dsig, dr_da, dr_db) == (0, 0, 1), (dr_dsig, dr_da, dr_db)
    r_c = -b * e2
    if tube:
        r_s = sp.symbols("sphere_radius", nonnegative=True)
        couple = sp.Matrix(sp.symbols(" ".join(COUPLE_NAMES), real=True))
        r_c = r_c - r_s * sp.Matrix([0, sp.sin(th), sp.cos(th)])
    v_rel = b.diff(t) * (-e2)  # outward along the contact ray at ḃ
    v_cm_rolling = -(omega.cross(r_c)) - v_rel  # G components, from zero contact velocity
    vcx, vcy = sp.symbols("vcx vcy")
    v_contact_C = sp.Matrix([vcx, vcy, 0])
    # p = p_c + b e₂ (+ r_s e_z with the tube, a constant in C)
    v_cm_kinematic = R.T * v_contact_C + b.diff(t) * e2 + b * Omega.cross(e2)
    gap = sp.simplify(R * (v_cm_kinematic - v_cm_rolling))
    sol = sp.solve([gap[0], gap[1]], [vcx, vcy], dict=True)[0]
    assert sp.simplify(gap[2].subs(sol)) == 0, "holonomic constraint inconsistent"
    pc_rate = sp.Matrix([sp.simplify(sol[vcx]), sp.simplify(sol[vcy])])

    # Linear momentum (G components): a = dv/dt|_G + Ω × v; gravity g (sin α, 0, −cos α) in C.
    v_G = v_cm_rolling
    a_G = v_G.diff(t) + Omega.cross(v_G)
    g_G = R.T * sp.Matrix([g * sp.sin(alpha), 0, -g * sp.cos(alpha)])
    F_G = m * (a_G - g_G)

    # Angular momentum about the CoM.
    H = sp.Matrix([I[k] * omega[k] for k in range(3)])
    balance = H.diff(t) + Omega.cross(H) - r_c.cross(F_G)
    if tube:
        balance = balance - couple

    # Replace functions of time by plain symbols.
    x = sp.Matrix(sp.symbols("theta psi phi dtheta dpsi dphi pc_x pc_y", real=True))
    y = sp.Matrix(sp.symbols("I1 I2 I3 dI1 dI2 dI3 b db", real=True))
    ddb = sp.symbols("ddb", real=True)
    qdd = sp.Matrix(sp.symbols("ddtheta ddpsi ddphi", real=True))
    subs = {}
    for q, qd, qa in ((th, x[3], qdd[0]), (ps, x[4], qdd[1]), (ph, x[5], qdd[2])):
        subs[q.diff(t, 2)] = qa
        subs[q.diff(t)] = qd
    for k in range(3):
        subs[I[k].diff(t)] = y[3 + k]
    subs[b.diff(t, 2)] = ddb
    subs[b.diff(t)] = y[7]

    def plain(expr):
        expr = expr.subs(subs)
        return expr.subs(
            {th: x[0], ps: x[1], ph: x[2], b: y[6], I[0]: y[0], I[1]: y[1], I[2]: y[2]}
        )

    balance = plain(balance).expand()
    M3 = balance.jacobian(qdd).applyfunc(sp.simplify)
    N3 = (-(balance - M3 * qdd)).expand().applyfunc(sp.simplify)
    assert all(sp.simplify(sp.diff(N3[i], q)) == 0 for i in range(3) for q in qdd)

    if tube:
        accelerations = None
    else:
        # M₃ is lower triangular (only the ψ̈ column couples rows), so the solve stays small.
        assert all(M3[i, j] == 0 for i in range(3) for j in range(i + 1, 3)), M3
        accelerations = M3.LUsolve(N3).applyfunc(sp.simplify)
    M = sp.eye(8)
    M[3:6, 3:6] = M3
    N = sp.Matrix([x[3], x[4], x[5], *N3, *plain(pc_rate)])

    F_C = R * F_G
    F_C = plain(F_C)
    p_cm = sp.Matrix([sp.Symbol("pc_x", real=True), sp.Symbol("pc_y", real=True), 0]) + plain(
        b * R * e2
    )
    if tube:
        p_cm = p_cm + sp.Matrix([0, 0, r_s])
    v_cm = plain(R * v_G)
    omega_plain = plain(omega)
    kinetic = sp.Rational(1, 2) * m * (v_cm.T * v_cm)[0] + sp.Rational(1, 2) * sum(
        y[k] * omega_plain[k] ** 2 for k in range(3)
    )
    g_C = sp.Matrix([g * sp.sin(alpha), 0, -g * sp.cos(alpha)])
    potential = -m * (g_C.T * p_cm)[0]
    return TumblingModel(
        x=x,
        y=y,
        ddb=ddb,
        params=sp.Matrix([m, g, alpha, r_s] if tube else [m, g, alpha]),
        qdd=qdd,
        mass_matrix=M,
        forcing=N,
        accelerations=accelerations,
        contact_force=F_C,
        com_position=p_cm,
        com_velocity=v_cm,
        kinetic_energy=kinetic,
        potential_energy=potential,
        couple=couple if tube else None,
    )
