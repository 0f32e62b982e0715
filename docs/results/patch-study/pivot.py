"""Candidate (c): friction over the patch, with the translational slip solved from the force the
no-slip constraint demands.

Slip field of the sphere's lowest points along the patch (exact twin kinematics of the element
lattice, G components): element at G-angle s = −π/2 + x/b (x along g1 from the lowest point),
  v(s) − v(−π/2) = ω × (ρ(s) − ρ(−π/2)) + ṙ(s) e(s) − ḃ e(−π/2),
  ρ = r(s)(cos s, sin s, 0), ω = (θ̇, ψ̇ sin θ, ψ̇ cos θ + φ̇), ṙ = r_s φ̇ + r_a ȧ + r_b ḃ.
(Near the bottom its lateral part is x (ψ̇ + (b²/a²) φ̇ cos θ): the material flows along the
ellipse fixed in G, so the twist rate is not ω_n = ψ̇ + φ̇ cos θ unless a = b; its longitudinal
part grows like φ̇ (1 − 3b²/2a²) x²/b.)  Plus a translational slip σ = (σ_1, σ_lat), the same at
every point.  Per unit length f = −μ p v/max(|v|, v_c) (the law), p from the bed (patch.py).
σ is solved (Newton) so that ∫ f dx equals the tangential contact force F_t that the cascade's
constraint demands; the couple is then M = ∫ x g1 × f dx (ground-plane lever), and the r_s
lever of the same F_t is term (b)."""
import casadi as ca
import numpy as np
from cobra_derivation import discrete as D

NQ = 101
NEWTON = 12


def friction_function():
    th, dth, dps, dph, a, b, da, db, W, Ft1, Ftl, delta, u = (ca.SX.sym(n) for n in (
        "th", "dth", "dps", "dph", "a", "b", "da", "db", "W", "Ft1", "Ftl", "delta", "u"))
    kp, cp, w, mu, vc, R = (ca.SX.sym(n) for n in ("kp", "cp", "w", "mu", "vc", "R"))
    radius = D._radius_functions()
    st, ct = ca.sin(th), ca.cos(th)
    om = ca.vertcat(dth, dps * st, dps * ct + dph)
    nlat = ca.vertcat(0, ct, -st)  # e_z × g1, horizontal lateral
    ez = ca.vertcat(0, st, ct)

    def point(s):
        r, rs_, ra, rb = radius(s, a, b)
        e = ca.vertcat(ca.cos(s), ca.sin(s), 0)
        rho = r * e
        v = ca.cross(om, rho) + (rs_ * dph + ra * da + rb * db) * e
        return rho, v

    rho0, v0 = point(-np.pi / 2)
    X = ca.sqrt(2 * R * delta)
    xi = np.linspace(-1, 1, NQ)
    wq = np.full(NQ, xi[1] - xi[0]); wq[0] *= 0.5; wq[-1] *= 0.5
    xs, dv1, dvl, pz = [], [], [], []
    for k in range(NQ):
        x = X * xi[k]
        rho, v = point(-np.pi / 2 + x / b)
        dv = v - v0
        dv1.append(dv[0]); dvl.append(ca.dot(dv, nlat))
        d = delta - x * x / (2 * R)
        z = ca.fmin(ca.fmax(d / w, 0), 1)
        # As run, and wrong: the rate is u(-x)/R (x along g1, travel along -g1; README, top).
        pz.append(ca.fmax(z * z * (3 - 2 * z) * (kp * d + cp * u * x / R), 0) * X * wq[k])
        xs.append(x)
    xs, dv1, dvl, pz = (ca.vertcat(*q) for q in (xs, dv1, dvl, pz))

    def forces(s1, sl):
        v1, vl = s1 + dv1, sl + dvl
        scale = -mu * pz / ca.sqrt(ca.fmax(v1 * v1 + vl * vl, vc * vc))
        f1, fl = scale * v1, scale * vl
        return ca.sum1(f1), ca.sum1(fl), ca.sum1(xs * fl)

    # Newton on σ from the viscous guess about the load-weighted field
    Wq = ca.fmax(ca.sum1(pz), 1e-9)
    s1 = -ca.dot(pz, dv1) / Wq - Ft1 * vc / (mu * Wq)
    sl = -ca.dot(pz, dvl) / Wq - Ftl * vc / (mu * Wq)
    S1, SL = ca.SX.sym("S1"), ca.SX.sym("SL")
    g = ca.vertcat(*forces(S1, SL)[:2]) - ca.vertcat(Ft1, Ftl)
    J = ca.jacobian(g, ca.vertcat(S1, SL))
    step = ca.Function("step", [S1, SL, th, dth, dps, dph, a, b, da, db, Ft1, Ftl, delta, u, kp, cp, w, mu, vc, R],
                       [ca.solve(J, g)])
    args = [th, dth, dps, dph, a, b, da, db, Ft1, Ftl, delta, u, kp, cp, w, mu, vc, R]
    for _ in range(NEWTON):
        dlt = step(s1, sl, *args)
        # damp: a step at most 5 v_c (the force is flat far out)
        lim = 5 * vc
        s1 = s1 - ca.fmax(ca.fmin(dlt[0], lim), -lim)
        sl = sl - ca.fmax(ca.fmin(dlt[1], lim), -lim)
    F1, FL, Mz = forces(s1, sl)
    # ground-plane lever: M = ∫ (x g1) × f dx; f = f1 g1 + fl nlat -> x fl (g1 × nlat) = x fl e_z
    M = Mz * ez
    inputs = [th, dth, dps, dph, a, b, da, db, W, Ft1, Ftl, delta, u, kp, cp, w, mu, vc, R]
    names = ["th", "dth", "dps", "dph", "a", "b", "da", "db", "W", "Ft1", "Ftl", "delta", "u", "kp", "cp", "w", "mu", "vc", "R"]
    return ca.Function("patch_friction", inputs, [M, ca.vertcat(s1, sl), ca.vertcat(F1, FL)], names, ["M", "slip", "F_check"])


_F = None


def friction():
    global _F
    if _F is None:
        _F = friction_function()
    return _F
