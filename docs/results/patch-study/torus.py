"""The torus variant (derive_torus.py): the no-slip point at the sphere's lowest point, so the
ring rolls at radius b + r_s and the contact force acts r_s below the ring point (this contains
term (b) of candidates.py exactly).  Plus the couple terms rr (patch.py) and pivot (pivot.py),
F from the torus model's own contact force (three fixed-point passes).  Closed-loop ablation
against the twin: `python torus.py [case ...]` -> data/torus_ablation.json."""
import sys, os, json
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _snap  # noqa: F401
from common import *
from candidates import pivot_term
from patch import bed

_G = {}


def gen(name):
    if name not in _G:
        _G[name] = ca.Function.load(os.path.join(_snap.OUT, "gen", name + ".casadi"))
    return _G[name]


def make_moment(scn, terms):
    dsc = scn.discrete
    N, rs = dsc.elements, dsc.sphere_radius
    k, c, w = dsc.contact_stiffness, dsc.contact_damping, dsc.transition_width

    def moment(x, b, a, params, y, ddb, ctx):
        th, ps = x[0], x[1]
        st, ct = ca.sin(th), ca.cos(th)
        Gm = ca.vertcat(ca.horzcat(ca.cos(ps), -ca.sin(ps) * ct, ca.sin(ps) * st),
                        ca.horzcat(ca.sin(ps), ca.cos(ps) * ct, -ca.cos(ps) * st),
                        ca.horzcat(0, st, ct))
        ez = ca.vertcat(0, st, ct)
        M = ca.MX.zeros(3)
        for _ in range(3 if terms else 0):
            FC = gen("contact_force_torus")(x, y, ddb, M, params, rs)
            FG = ca.mtimes(Gm.T, FC)
            W = FC[2]
            Mn = ca.MX.zeros(3)
            if "rr" in terms:
                ds = 2 * np.pi * b / N
                R = a * a / b / st
                _, e, _ = bed()(ca.fmax(W, 1e-6), R, b * x[5], k / ds, c / ds, w)
                Mn += ca.cross(ca.vertcat(-e, 0, 0), W * ez)
            if "pivot" in terms:
                Mn += pivot_term(x, b, a, W, FG, ctx, scn)
            M = Mn
        return M
    return moment


def simulate_torus(case, terms=(), rs=None, rtol=1e-7, atol=1e-9):
    scn = scenario(case)
    rs = scn.discrete.sphere_radius if rs is None else rs
    times = scn.output_times()
    t, x = ca.MX.sym("t"), ca.MX.sym("x", 8)
    sig, params = ca.MX.sym("sig", 5), ca.MX.sym("params", 4)
    b, db, ddb = MODEL.sx("shape_signal")(t, sig)
    y, a, da = posture_y(b, db, params)
    ctx = dict(t=t, x=x, y=y, b=b, db=db, ddb=ddb, a=a, params=params)
    M = make_moment(scn, terms)(x, b, a, params, y, ddb, ctx) if terms else ca.MX.zeros(3)
    xdot = gen("tumbling_torus")(x, y, ddb, M, params, rs)
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 10**6, "disable_internal_warnings": True}
    I = ca.integrator("tor", "cvodes", {"t": t, "x": x, "p": ca.vertcat(sig, params), "ode": xdot},
                      float(times[0]), list(times[1:]), opts)
    x0 = scn.initial_state()
    pv = np.concatenate([scn.signal_vector(), scn.params()])
    xs = np.hstack([x0[:, None], np.array(I(x0=x0, p=pv)["xf"])])
    # speed along travel from the torus kinematics
    n = xs.shape[1]
    bb, dbb, _ = (np.array(v).ravel() for v in MODEL.mapped("shape_signal", n)(times[None, :], np.repeat(pv[:5, None], n, 1)))
    ys = []
    for kk in range(n):
        yk, _, _ = posture_y(bb[kk], dbb[kk], pv[5:])
        ys.append(np.array(ca.evalf(yk)).ravel())
    V = np.array(gen("com_velocity_torus").map(n)(xs, np.array(ys).T, pv[5:], rs))
    psi = xs[1]
    speed = -np.cos(psi) * V[0] - np.sin(psi) * V[1]
    return {"t": np.asarray(times), "x": xs, "speed": speed}


def compare_torus(case, res, twin):
    import common
    orig = common.cascade_speed
    common.cascade_speed = lambda case, r: r["speed"]
    try:
        return common.compare(case, res, twin)
    finally:
        common.cascade_speed = orig


ROWS = [(), ("rr",), ("pivot",), ("rr", "pivot")]

if __name__ == "__main__":
    cases = sys.argv[1:] or CASES
    path = os.path.join(DATA, "torus_ablation.json")
    out = json.load(open(path)) if os.path.exists(path) else {}
    for case in cases:
        tw = run_twin(case)
        out.setdefault(case, {})
        for terms in ROWS:
            name = "torus" + "".join("+" + t for t in terms)
            res = simulate_torus(case, terms)
            c = compare_torus(case, res, tw)
            out[case][name] = c
            print(case, name, {k: round(float(v), 3) for k, v in c.items()}, flush=True)
            json.dump(out, open(path, "w"), indent=1)
