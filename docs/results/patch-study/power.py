"""The power the ground takes from the ring: the twin's element forces against the patch model.

Twin (150 elements, its tolerances), states every 1 ms: at each, every window slot's lowest
sphere point, its material velocity and its force (the twin's own `_Ring.slot` and
`contact_law`, cobra_derivation.discrete). The ground's power on the ring is sum F_i . v_i;
its friction part sum F_t . v_t; the normal part sum f_n v_n (the springs' share averages out).
Patch model: the contact point does not slip, so the ground's power is the couple's, C . omega_G
with omega_G = (dtheta, dpsi sin theta, dpsi cos theta + dphi); its rolling-resistance part is
(0, e W cos theta, -e W sin theta) . omega_G, the rest is the pivot's.

`python docs/results/patch-study/power.py [case ...]` -> data/power.json and a table of the
means over 0.5-4 s (W)."""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _snap  # noqa: F401
import casadi as ca
import numpy as np
from common import CASES, scenario

from cobra_casadi.model import load_model
from cobra_casadi.simulate import simulate
from cobra_derivation import discrete
from cobra_sim.contact import discrete_vector
from cobra_sim.twin import TwinRing, _integrator

DT = 1e-3


def slot_power(window):
    x, shape = ca.SX.sym("x", 12), ca.SX.sym("shape", 2)
    params, disc = ca.SX.sym("params", 4), ca.SX.sym("discrete", 8)
    semi = load_model().sx("semi_axis_a")
    ring = discrete._Ring(
        x, shape[0], shape[1], params, disc, lambda b, p: semi(b, p), discrete._radius_functions()
    )
    total = friction = rigid = 0
    for j in range(-window, window + 1):
        point, velocity = ring.slot(j)
        force = discrete._element_force(point, velocity, ring.law)
        total += ca.dot(force, velocity)
        friction += force[0] * velocity[0] + force[1] * velocity[1]
        rigid += ca.dot(force, ring.v + ca.cross(ring.omega, point - ring.p))
    return ca.Function("slot_power", [x, shape, params, disc], [total, friction, rigid])


def twin_power(sc):
    ring = TwinRing(sc)
    sig = np.array(sc.signal_vector())
    per = int(round(0.5 / DT))
    F = _integrator("rec", ring.rhs, "signal", np.arange(1, per + 1) / per, 1e-5, 1e-7)
    xs, x, t0 = [ring.x.copy()[:, None]], ring.x.copy(), 0.0
    while t0 < sc.run.duration - 1e-9:
        p = np.concatenate([sig, ring.params, ring.discrete, [t0, 0.5]])
        out = np.array(F(x0=np.concatenate([x, np.zeros(3)]), p=p)["xf"])
        xs.append(out[:12])
        x, t0 = out[:12, -1].copy(), t0 + 0.5
    X = np.hstack(xs)
    t = np.arange(X.shape[1]) * DT
    n = t.size
    model = load_model()
    b, db, _ = (
        np.array(v).ravel()
        for v in model.mapped("shape_signal", n)(t[None, :], np.repeat(sig[:, None], n, 1))
    )
    f = slot_power(ring.window).map(n)
    total, friction, rigid = (
        np.array(v).ravel()
        for v in f(X, np.vstack([b, db]), np.array(sc.params()), np.array(discrete_vector(sc)))
    )
    return t, total, friction, rigid


def patch_power(sc):
    res = simulate(sc, "patch")
    th, dth, dps, dph = (np.asarray(res[k]) for k in ("theta", "dtheta", "dpsi", "dphi"))
    w = np.vstack([dth, dps * np.sin(th), dps * np.cos(th) + dph])
    C = np.vstack([np.asarray(res[f"couple_{k}"]) for k in ("tilt", "pivot", "rolling")])
    e, W = np.asarray(res["cop_offset"]), np.asarray(res["normal_force"])
    rr = np.vstack([0 * e, e * W * np.cos(th), -e * W * np.sin(th)])
    # The torus's contact point moves with the flow, v + omega x r_c = db e_2: F's power there.
    ps = np.asarray(res["psi"])
    e2 = np.vstack([-np.sin(ps) * np.cos(th), np.cos(ps) * np.cos(th), np.sin(th)])
    F = np.vstack([np.asarray(res[k]) for k in ("friction_x", "friction_y", "normal_force")])
    flow = np.sum(F * e2, 0) * np.asarray(res["db"])
    return np.asarray(res["t"]), np.sum(C * w, 0), np.sum(rr * w, 0), flow


if __name__ == "__main__":
    cases = sys.argv[1:] or CASES
    out = {}
    for case in cases:
        sc = scenario(case)
        t, total, friction, rigid = twin_power(sc)
        tp, ptotal, prr, flow = patch_power(sc)
        keep, pkeep = t >= 0.5, tp >= 0.5
        out[case] = {
            "twin_total_W": float(np.mean(total[keep])),
            "twin_friction_W": float(np.mean(friction[keep])),
            "twin_normal_W": float(np.mean((total - friction)[keep])),
            "twin_rigid_W": float(np.mean(rigid[keep])),
            "patch_total_W": float(np.mean(ptotal[pkeep])),
            "patch_rolling_resistance_W": float(np.mean(prr[pkeep])),
            "patch_pivot_W": float(np.mean((ptotal - prr)[pkeep])),
            "patch_flow_W": float(np.mean(flow[pkeep])),
        }
        print(case, {k: round(v, 3) for k, v in out[case].items()}, flush=True)
    with open(os.path.join(_snap.OUT, "data", "power.json"), "w") as f:
        json.dump(out, f, indent=1)
