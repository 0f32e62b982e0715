"""(torus variant, derive_torus.py: the no-slip point and the force's point of action at the
sphere's lowest point, r_c = -b g2 - r_s e_z, e_z = (0, sin th, cos th) in G.)

Re-derivation of the tumbling subsystem (Newton-Euler about the CoM, G components) with an
external moment M_ext (3 components in G) acting on the ring, as a couple.

Patch wrench: force F applied at the cascade contact point r_c = -b g2 (from the CoM) plus a
couple M (a free vector).  Its moment about the CoM is r_c x F + M; the moment about the
contact point is M.  So the angular-momentum balance becomes
    dH/dt|_G + Omega x H = r_c x F + M_ext,
with F still eliminated by the linear-momentum balance F = m(a_cm - g) under the no-slip
constraint.  This is derive_tumbling() of cobra_derivation.tumbling with that one term added
(the code below is a copy of it, shortened to what the dynamics need).

Writes gen/tumbling_ext.casadi: Function tumbling_ext(x[8], y[8], M[3], params[4]) -> xdot[8]
and gen/contact_force_ext.casadi (x, y, ddb, M, params) -> F in C.
Run: cd /work/main && .venv/bin/python /work/proto36/derive_ext.py
"""
import os, sys, time
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _snap  # noqa: F401
import sympy as sp
import casadi as ca
from cobra_derivation.tumbling import rot_x, rot_z
from cobra_derivation.posture import radius_on_ellipse
from cobra_derivation.codegen import sx_of

HERE = os.path.dirname(os.path.abspath(__file__))


def derive():
    t = sp.symbols("t")
    th, ps, ph, b = (sp.Function(n)(t) for n in ("theta", "psi", "phi", "b"))
    I = [sp.Function(f"I{k}")(t) for k in (1, 2, 3)]
    m, g, alpha = sp.symbols("mass gravity slope", positive=True)
    Mx = sp.Matrix(sp.symbols("M1 M2 M3", real=True))  # external couple, G components
    e2, e3 = sp.eye(3).col(1), sp.eye(3).col(2)
    R = rot_z(ps) * rot_x(th)
    Omega = sp.Matrix([th.diff(t), ps.diff(t) * sp.sin(th), ps.diff(t) * sp.cos(th)])
    omega = Omega + ph.diff(t) * e3
    sig, a_s, b_s = sp.symbols("sigma a_s b_s", positive=True)
    r = radius_on_ellipse(sig, a_s, b_s)
    at_contact = {sig: -sp.pi / 2}
    assert tuple(sp.simplify(r.diff(v).subs(at_contact)) for v in (sig, a_s, b_s)) == (0, 0, 1)
    rs = sp.symbols("r_s", nonnegative=True)
    ez = sp.Matrix([0, sp.sin(th), sp.cos(th)])
    r_c = -b * e2 - rs * ez  # the sphere's lowest point: the ring is a torus of tube radius r_s
    v_rel = b.diff(t) * (-e2)
    v_cm_rolling = -(omega.cross(r_c)) - v_rel
    vcx, vcy = sp.symbols("vcx vcy")
    v_cm_kin = R.T * sp.Matrix([vcx, vcy, 0]) + b.diff(t) * e2 + b * Omega.cross(e2)  # + d(r_s e_z)/dt = 0
    gap = sp.simplify(R * (v_cm_kin - v_cm_rolling))
    sol = sp.solve([gap[0], gap[1]], [vcx, vcy], dict=True)[0]
    pc_rate = sp.Matrix([sp.simplify(sol[vcx]), sp.simplify(sol[vcy])])
    v_G = v_cm_rolling
    a_G = v_G.diff(t) + Omega.cross(v_G)
    g_G = R.T * sp.Matrix([g * sp.sin(alpha), 0, -g * sp.cos(alpha)])
    F_G = m * (a_G - g_G)
    H = sp.Matrix([I[k] * omega[k] for k in range(3)])
    balance = H.diff(t) + Omega.cross(H) - r_c.cross(F_G) - Mx  # <- the added couple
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

    def plain(e):
        e = e.subs(subs)
        return e.subs({th: x[0], ps: x[1], ph: x[2], b: y[6], I[0]: y[0], I[1]: y[1], I[2]: y[2]})

    balance = plain(balance).expand()
    M3 = balance.jacobian(qdd).applyfunc(sp.simplify)
    N3 = (-(balance - M3 * qdd)).expand().applyfunc(sp.simplify)
    # with r_s > 0 the sphere offset couples the rows: M3 is full; solved numerically in SX below
    # N3 is linear in M with unit coefficients (M3 qdd = N3_0 + M): check
    assert sp.simplify(N3.jacobian(Mx) - sp.eye(3)) == sp.zeros(3, 3)
    xdot = (M3, N3, plain(pc_rate), qdd)
    F_C = plain(R * F_G)
    v_C = plain(R * v_G)
    return x, y, ddb, Mx, (m, g, alpha, rs), xdot, F_C, M3, v_C


def build():
    t0 = time.time()
    x, y, ddb, Mx, (m, g, alpha, rs), xdot, F_C, M3, v_C = derive()
    X, Y, DDB, MM, P = ca.SX.sym("x", 8), ca.SX.sym("y", 8), ca.SX.sym("ddb"), ca.SX.sym("M", 3), ca.SX.sym("params", 4)
    RS = ca.SX.sym("rs")
    syms = [*x, *y, ddb, *Mx, m, g, alpha, rs]
    vals = [*[X[i] for i in range(8)], *[Y[i] for i in range(8)], DDB, *[MM[i] for i in range(3)], P[0], P[2], P[3], RS]
    M3, N3, pcr, qdd = xdot
    M3s = ca.reshape(ca.vertcat(*sx_of(list(M3.T), syms, vals)), 3, 3)
    N3s = ca.vertcat(*sx_of(list(N3), syms, vals))
    acc = ca.solve(M3s, N3s)
    xd = [X[3], X[4], X[5], acc[0], acc[1], acc[2], *sx_of(list(pcr), syms, vals)]
    fc0 = ca.vertcat(*sx_of(list(F_C), [*syms, *qdd], [*vals, acc[0], acc[1], acc[2]]))
    fc = [fc0[i] for i in range(3)]
    vc = sx_of(list(v_C), syms, vals)
    f = ca.Function("tumbling_torus", [X, Y, DDB, MM, P, RS], [ca.vertcat(*xd)], ["x", "y", "ddb", "M", "params", "rs"], ["xdot"])
    fF = ca.Function("contact_force_torus", [X, Y, DDB, MM, P, RS], [ca.vertcat(*fc)])
    fV = ca.Function("com_velocity_torus", [X, Y, P, RS], [ca.vertcat(*vc)])
    for fn in (f, fF, fV):
        fn.save(os.path.join(_snap.OUT, "gen", fn.name() + ".casadi"))
    print("M3 =", M3)
    print(f"derived in {time.time() - t0:.1f} s")


if __name__ == "__main__":
    build()
