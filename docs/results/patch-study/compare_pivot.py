"""Candidate (c) open loop on the twin record: from the twin's own state, load, and tangential
force, predict the friction in-plane lever and compare with the measured one (decompose.py)."""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *
from patch import bed
from pivot import friction

case = sys.argv[1] if len(sys.argv) > 1 else "paper_impulse"
tw = run_twin(case); dec = np.load(os.path.join(DATA, f"decomp_{case}.npz"))
scn = scenario(case); dsc = scn.discrete
stride = 4
idx = np.arange(0, tw["t"].size, stride)
n = idx.size
th = tw["X"][0, idx]; ps = tw["X"][1, idx]
b, db, a = tw["b"][idx], tw["db"][idx], tw["a"][idx]
from cobra_casadi.model import load_model
dadb = np.array([float(load_model().function("semi_axis_a")(bb, scn.ring.perimeter)[1]) for bb in b])
Fs = smooth(tw["F"], 0.01, DT_TWIN)[:, idx]
W = Fs[2]
g1 = np.vstack([np.cos(ps), np.sin(ps)]); nl = np.vstack([-np.sin(ps), np.cos(ps)])
Ft1 = (Fs[:2] * g1).sum(0); Ftl = (Fs[:2] * nl).sum(0)
S = lambda k: smooth(tw[k], 0.01, DT_TWIN)[0][idx]
ds = 2 * np.pi * b / dsc.elements
R = a ** 2 / b / np.sin(th)
u = b * S("spin_rate")
kp, cp = dsc.contact_stiffness / ds, dsc.contact_damping / ds
delta, e, _ = (np.array(v).ravel() for v in bed().map(n)(W, R, u, kp, cp, dsc.transition_width))
f = friction().map(n)
M, slip, Fc = (np.array(v) for v in f(th, S("tilt_rate"), S("heading_rate"), S("spin_rate"), a, b, dadb * db, db, W, Ft1, Ftl, delta, u,
                                      kp, cp, dsc.transition_width, dsc.friction, dsc.critical_velocity, R))
meas = smooth(dec["parts"][1], 0.01, DT_TWIN)[:, idx]
m = tw["t"][idx] > 0.2
print("force check max err (N):", np.abs(Fc - np.vstack([Ft1, Ftl]))[:, m].max())
for c in (1, 2):
    print(f"g{c+1}: pred mean {M[c][m].mean():+.3f} rms {np.sqrt((M[c][m]**2).mean()):.3f} | meas mean {meas[c][m].mean():+.3f} rms {np.sqrt((meas[c][m]**2).mean()):.3f} | corr {np.corrcoef(M[c][m], meas[c][m])[0,1]:+.2f} rms err {np.sqrt(((M[c]-meas[c])[m]**2).mean()):.3f}")
sl = np.load(os.path.join(DATA, f"slip_{case}.npz"))
print(f"solved slip: lon mean {1e3*slip[0][m].mean():+.2f} mm/s, lat mean {1e3*slip[1][m].mean():+.2f} mm/s")
np.savez(os.path.join(DATA, f"pivot_open_{case}.npz"), t=tw["t"][idx], M=M, meas=meas, slip=slip)
