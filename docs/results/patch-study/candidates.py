"""The couple M(state) from the contact law, term by term (G components), and the closed-loop
runs.  Every constant comes from the scenario's law and geometry:
  rr    (a) Kelvin–Voigt bed (patch.py): M = (−e g1) × W e_z, W the cascade's normal force,
          e the CoP offset along −g1 (forward for φ̇ > 0) from k' = k/Δs, c' = c/Δs, w,
          Δs = 2π b/N, R = (a²/b)/sin θ, u = b φ̇.
  rs    (b) the sphere offset: the contact force acts at the sphere's lowest point, r_s below the
          ring point: M = (−r_s e_z) × F (only the tangential part has a lever).
  pivot (c) friction over the patch (pivot.py).
The cascade's contact force F depends on M (through the accelerations); F is found by three
fixed-point passes F(M) -> M(F), starting from M = 0 (contraction factor ~ r_s/b)."""
import sys, os, json
import _snap  # noqa: F401
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *
from patch import bed

_FEXT = None


def fext():
    global _FEXT
    if _FEXT is None:
        _FEXT = ca.Function.load(os.path.join(_snap.OUT, "gen", "contact_force_ext.casadi"))
    return _FEXT


def make_moment(case, terms, pivot_fn=None):
    scn = scenario(case); dsc = scn.discrete
    N, rs = dsc.elements, dsc.sphere_radius
    k, c, w = dsc.contact_stiffness, dsc.contact_damping, dsc.transition_width

    def moment(t, x, b, db, a, params, ctx):
        th, ps = x[0], x[1]
        st, ct = ca.sin(th), ca.cos(th)
        Gm = ca.vertcat(ca.horzcat(ca.cos(ps), -ca.sin(ps) * ct, ca.sin(ps) * st),
                        ca.horzcat(ca.sin(ps), ca.cos(ps) * ct, -ca.cos(ps) * st),
                        ca.horzcat(0, st, ct))
        ez = ca.vertcat(0, st, ct)  # plane normal in G
        y, ddb = ctx["y"], ctx["ddb"]
        M = ca.MX.zeros(3)
        for _ in range(3 if terms else 0):
            FC = fext()(x, y, ddb, M, params)
            FG = ca.mtimes(Gm.T, FC)
            W = FC[2]
            Mn = ca.MX.zeros(3)
            if "rr" in terms:
                ds = 2 * np.pi * b / N
                R = a * a / b / st
                delta, e, _ = bed()(ca.fmax(W, 1e-6), R, b * x[5], k / ds, c / ds, w)
                Mn += ca.cross(ca.vertcat(-e, 0, 0), W * ez)
            if "rs" in terms:
                Mn += ca.cross(-rs * ez, FG)
            if "pivot" in terms:
                Mn += pivot_fn(x, b, a, W, FG, ctx, scn)
            M = Mn
        return M
    return moment


def run_case(case, terms, pivot_fn=None):
    tw = run_twin(case)
    res = simulate_cascade(case, make_moment(case, terms, pivot_fn) if terms else None, rtol=1e-7, atol=1e-9)
    return compare(case, res, tw), res


if __name__ == "__main__":
    cases = sys.argv[1:] or ["paper_impulse"]
    for case in cases:
        for terms in ((), ("rr",), ("rs",), ("rr", "rs")):
            c, _ = run_case(case, terms)
            print(case, "+".join(terms) or "cascade", {k: round(float(v), 3) for k, v in c.items()}, flush=True)


def pivot_term(x, b, a, W, FG, ctx, scn):
    """(c) via pivot.py, inputs from the cascade state and its constraint force."""
    from pivot import friction
    from patch import bed
    dsc = scn.discrete
    th = x[0]
    st, ct = ca.sin(th), ca.cos(th)
    nlat = ca.vertcat(0, ct, -st)
    Ft1, Ftl = FG[0], ca.dot(FG, nlat)
    ds = 2 * np.pi * b / dsc.elements
    R = a * a / b / st
    u = b * x[5]
    kp, cp = dsc.contact_stiffness / ds, dsc.contact_damping / ds
    Wp = ca.fmax(W, 1e-6)
    delta, e, _ = bed()(Wp, R, u, kp, cp, dsc.transition_width)
    dadb = MODEL.sx("semi_axis_a")(b, scn.ring.perimeter)[1]
    M, _, _ = friction()(th, x[3], x[4], x[5], a, b, dadb * ctx["db"], ctx["db"], Wp, Ft1, Ftl, delta, u,
                         kp, cp, dsc.transition_width, dsc.friction, dsc.critical_velocity, R)
    return M
