"""Shared pieces of the proto36 prototype: scenarios, the dense twin recorder (contact wrench
about the cascade contact point), and the cascade model with an external couple M (G comps).

Import from /work/main as the working directory (generated/ is found there).
"""
import os, math, time, sys
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _snap  # noqa: F401  (where the project and the outputs are)
import numpy as np
import casadi as ca
from cobra_casadi.model import load_model
from cobra_casadi.scenario import Scenario

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(_snap.OUT, "data")
os.makedirs(DATA, exist_ok=True)
MODEL = load_model()
DT_TWIN = 5e-4  # twin sample interval (s) for the wrench record


# ---------------------------------------------------------------- scenarios
def scenario(case: str) -> Scenario:
    base = {"ring.mass_model": "angle", "discrete.engine": "twin"}
    if case == "paper_impulse":
        s = Scenario.from_toml(os.path.join(_snap.SNAP, "scenarios/paper_impulse.toml"))
    elif case == "paper_no_input":
        s = Scenario.from_toml(os.path.join(_snap.SNAP, "scenarios/paper_no_input.toml"))
    elif case == "slope20_spin3pi":
        s = Scenario.from_toml(os.path.join(_snap.SNAP, "scenarios/paper_impulse.toml"))
        base.update({"slope.angle_deg": 20.0, "initial.spin_rate": 3 * math.pi})
    elif case == "stiff_x10":
        s = Scenario.from_toml(os.path.join(_snap.SNAP, "scenarios/paper_impulse.toml"))
        base.update({"discrete.contact_stiffness": 1e5})
    elif case == "mu1":
        s = Scenario.from_toml(os.path.join(_snap.SNAP, "scenarios/paper_impulse.toml"))
        base.update({"discrete.friction": 1.0})
    else:
        raise KeyError(case)
    s = s.with_updates(base)
    return s.with_updates({"name": case}) if hasattr(s, "name") else s


CASES = ["paper_impulse", "paper_no_input", "slope20_spin3pi", "stiff_x10", "mu1"]


def gimbal(theta, psi):
    cp, sp_, ct, st = np.cos(psi), np.sin(psi), np.cos(theta), np.sin(theta)
    return np.array([[cp, -sp_ * ct, sp_ * st], [sp_, cp * ct, -cp * st], [0 * cp, st, ct]])


def smooth(y, window_s, dt):
    """Centred boxcar of width window_s over the last axis (edges: shrinking window)."""
    n = max(1, int(round(window_s / dt)))
    k = np.ones(n) / n
    y = np.atleast_2d(y)
    out = np.empty_like(y)
    norm = np.convolve(np.ones(y.shape[-1]), k, mode="same")
    for i in range(y.shape[0]):
        out[i] = np.convolve(y[i], k, mode="same") / norm
    return out


# ---------------------------------------------------------------- the twin, recorded densely
def run_twin(case: str, force=False):
    """Dense twin record (every DT_TWIN): twin state, shape, the contact wrench and the outputs.

    Wrench: from the twin's own right-hand side at each sample, F = m(v̇ - g) (N, C) and
    tau = Ḣ = Σ (ρ_i - r_s e_z) × F_i (N m, about the CoM, C).  M about the cascade contact
    point r_c = -b g2 (from the CoM): M = tau - r_c × F; M_G = Gᵀ M.
    """
    path = os.path.join(DATA, f"twin_{case}.npz")
    if os.path.exists(path) and not force:
        return dict(np.load(path))
    from cobra_sim.twin import TwinRing, _integrator
    scn = scenario(case)
    ring = TwinRing(scn)
    T = scn.run.duration
    sig = np.array(scn.signal_vector())
    per = int(round(0.5 / DT_TWIN))
    F = _integrator("rec", ring.rhs, "signal", np.arange(1, per + 1) / per, ring.settings.rtol, ring.settings.atol)
    xs = [ring.x.copy()]
    t0, wall = 0.0, time.perf_counter()
    x = ring.x.copy()
    while t0 < T - 1e-9:
        p = np.concatenate([sig, ring.params, ring.discrete, [t0, 0.5]])
        out = np.array(F(x0=np.concatenate([x, np.zeros(3)]), p=p)["xf"])
        xs.append(out[:12].T)
        x = out[:12, -1].copy()
        t0 += 0.5
    wall = time.perf_counter() - wall
    X = np.vstack(xs).T  # 12 × n (xs[0] is the start, then every DT_TWIN)
    t = np.arange(X.shape[1]) * DT_TWIN
    n = t.size
    b, db, ddb = (np.array(v).ravel() for v in MODEL.mapped("shape_signal", n)(t[None, :], np.repeat(sig[:, None], n, 1)))
    shape = np.vstack([b, db])
    rhs = ring.rhs.map(n)
    xd = np.array(rhs(X, shape, ring.params, ring.discrete))
    g = ring.params[2] * np.array([math.sin(ring.params[3]), 0, -math.cos(ring.params[3])])
    Fc = ring.params[0] * (xd[6:9] - g[:, None])
    tau = xd[9:12]
    outs = ring._evaluate(X, shape)
    M_G = np.zeros((3, n)); F_G = np.zeros((3, n)); tau_G = np.zeros((3, n))
    for k in range(n):
        G = gimbal(X[0, k], X[1, k])
        rc = -b[k] * G[:, 1]
        Mc = tau[:, k] - np.cross(rc, Fc[:, k])
        M_G[:, k] = G.T @ Mc
        F_G[:, k] = G.T @ Fc[:, k]
        tau_G[:, k] = G.T @ tau[:, k]
    rec = dict(t=t, X=X, b=b, db=db, ddb=ddb, F=Fc, tau=tau, M_G=M_G, F_G=F_G, tau_G=tau_G,
               wall=wall, window=ring.window)
    for k in ("heading", "tilt", "spin_rate", "heading_rate", "tilt_rate", "speed", "lowest_x",
              "lowest_y", "patch_contacts", "patch_pivot_torque", "patch_force_z", "patch_cop_x",
              "patch_cop_y", "a"):
        rec[k] = np.asarray(outs[k]).ravel()
    np.savez(path, **rec)
    return rec


# ---------------------------------------------------------------- cascade + couple
_TUMB = None


def tumbling_ext():
    global _TUMB
    if _TUMB is None:
        _TUMB = ca.Function.load(os.path.join(_snap.OUT, "gen", "tumbling_ext.casadi"))
    return _TUMB


def posture_y(b, db, params):
    a, da, I, dI = MODEL.sx("posture_angle")(b, db, params[0], params[1])
    return ca.vertcat(I, dI, b, db), a, da


def cascade_ode(moment=None):
    """(t, x, p) -> xdot with p = [signal(5), params(4), extra...]; ``moment(t, x, b, db, a, p)``
    returns M_G (SX 3) or None for zero."""
    t, x = ca.MX.sym("t"), ca.MX.sym("x", 8)
    sig, params = ca.MX.sym("sig", 5), ca.MX.sym("params", 4)
    b, db, ddb = MODEL.sx("shape_signal")(t, sig)
    y, a, da = posture_y(b, db, params)
    ctx = dict(t=t, x=x, y=y, b=b, db=db, ddb=ddb, a=a, params=params)
    M = ca.MX.zeros(3) if moment is None else moment(t, x, b, db, a, params, ctx)
    return t, x, ca.vertcat(sig, params), tumbling_ext()(x, y, M, params)


def simulate_cascade(case, moment=None, times=None, rtol=1e-8, atol=1e-10, extra_p=None):
    """Integrate the cascade + couple model; returns dict of t, x (8×n), outputs."""
    scn = scenario(case)
    times = scn.output_times() if times is None else times
    t, x, p, xdot = cascade_ode(moment)
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 10**6, "disable_internal_warnings": True}
    I = ca.integrator("casc", "cvodes", {"t": t, "x": x, "p": p, "ode": xdot}, float(times[0]), list(times[1:]), opts)
    x0 = scn.initial_state()
    pv = np.concatenate([scn.signal_vector(), scn.params()])
    xs = np.hstack([x0[:, None], np.array(I(x0=x0, p=pv)["xf"])])
    return {"t": np.asarray(times), "x": xs}


def cascade_speed(case, res):
    """Speed of the CoM along travel from the project's outputs function (at zero couple this
    is exact; with a couple the kinematics are the same: v_cm follows from the constraint)."""
    from cobra_casadi.simulate import evaluate_outputs
    cols = evaluate_outputs(res["x"], res["t"], scenario(case))
    return cols["speed"]


def compare(case, res, twin):
    """Heading RMS (deg) over the run, speed and spin error (%) at the end against the twin."""
    tt = twin["t"]
    t = res["t"]
    head_m = res["x"][1] - math.pi
    head_t = np.interp(t, tt, twin["heading"])
    rms = math.degrees(float(np.sqrt(np.mean((head_m - head_t) ** 2))))
    sp_m = cascade_speed(case, res)
    sp_t = np.interp(t, tt, smooth(twin["speed"], 0.01, DT_TWIN)[0])
    spin_t = np.interp(t, tt, smooth(twin["spin_rate"], 0.01, DT_TWIN)[0])
    return {
        "heading_rms_deg": rms,
        "heading_end_model_deg": math.degrees(head_m[-1]),
        "heading_end_twin_deg": math.degrees(head_t[-1]),
        "speed_err_pct": 100 * (sp_m[-1] / sp_t[-1] - 1),
        "spin_err_pct": 100 * (res["x"][5, -1] / spin_t[-1] - 1),
    }
