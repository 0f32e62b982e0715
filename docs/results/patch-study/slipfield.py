"""Task 3c measurements on the twin (paper run unless given): the patch's slip field per element
and the friction in-plane lever, against the hypothesis that friction acts at the centre of
pressure (M_f = r_cop × F_t, r_cop the CoP relative to the cascade contact point), and against
the rotation about the normal ω_n."""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *

case = sys.argv[1] if len(sys.argv) > 1 else "paper_impulse"
tw = run_twin(case)
d = np.load(os.path.join(DATA, f"decomp_{case}.npz"))
P, V, F, C = d["P"], d["V"], d["F"], d["C"]
n = P.shape[0]
rs = scenario(case).discrete.sphere_radius
pred = np.zeros((3, n)); lat0 = np.zeros(n); grad = np.zeros(n); wn = np.zeros(n); lon0 = np.zeros(n)
xcop = np.zeros(n)
for k in range(n):
    th, ps = tw["X"][0, k], tw["X"][1, k]
    G = gimbal(th, ps); b = tw["b"][k]
    pc = C[k] - b * G[:, 1]
    fn = F[k, 2]; on = fn > 0
    if not on.any():
        continue
    g1h = np.array([np.cos(ps), np.sin(ps), 0.0]); nh = np.array([-np.sin(ps), np.cos(ps), 0.0])
    cop = (P[k][:, on] * fn[on]).sum(1) / fn[on].sum() + rs * np.array([0, 0, 1.0])  # at centre height
    Ft = np.array([F[k, 0].sum(), F[k, 1].sum(), 0.0])
    pred[:, k] = G.T @ np.cross(cop - pc, Ft)
    # slip field of loaded elements: lateral slip vs position along g1
    x = (P[k][:, on] - pc[:, None]).T @ g1h
    vl = V[k][:, on].T @ nh; vx = V[k][:, on].T @ g1h
    w_ = fn[on]
    xm = (w_ * x).sum() / w_.sum()
    lat0[k] = (w_ * vl).sum() / w_.sum(); lon0[k] = (w_ * vx).sum() / w_.sum()
    grad[k] = ((w_ * (x - xm) * (vl - lat0[k])).sum() / max((w_ * (x - xm) ** 2).sum(), 1e-12)) if on.sum() > 1 else 0
    wn[k] = tw["heading_rate"][k] + tw["spin_rate"][k] * np.cos(th)
    xcop[k] = (cop - pc) @ g1h
m = d["t"] > 0.2
meas = smooth(d["parts"][1], 0.01, DT_TWIN)
ps_ = smooth(pred, 0.01, DT_TWIN)
for c in (1, 2):
    print(f"friction in-plane lever g{c+1}: meas mean {meas[c][m].mean():+.3f} rms {np.sqrt((meas[c][m]**2).mean()):.3f}; "
          f"friction-at-CoP pred mean {ps_[c][m].mean():+.3f} rms {np.sqrt((ps_[c][m]**2).mean()):.3f}; corr {np.corrcoef(ps_[c][m], meas[c][m])[0,1]:+.2f}; "
          f"rms(meas - pred) {np.sqrt(((meas[c]-ps_[c])[m]**2).mean()):.3f}")
S = lambda v: smooth(v, 0.01, DT_TWIN)[0]
print(f"CoP along g1 from the ring point: mean {1e3*xcop[m].mean():+.1f} mm (forward = -g1)")
print(f"patch lateral slip (load-weighted): mean {1e3*lat0[m].mean():+.2f} mm/s, rms {1e3*np.sqrt((S(lat0)[m]**2).mean()):.2f} mm/s (10 ms smoothed); longitudinal {1e3*lon0[m].mean():+.2f} mm/s")
print(f"slip gradient d v_lat/dx: mean {grad[m].mean():+.3f} 1/s; omega_n mean {wn[m].mean():+.3f}; corr(grad, omega_n) {np.corrcoef(S(grad)[m], S(wn)[m])[0,1]:+.2f}; rms ω_n {np.sqrt((wn[m]**2).mean()):.3f}")
resid = meas[1] - ps_[1]
for nm, v in (("omega_n", S(wn)), ("tilt_rate", S(tw["tilt_rate"][:n])), ("heading_rate", S(tw["heading_rate"][:n])), ("lat slip", S(lat0)), ("F_lat (g3)", smooth(tw["F_G"][2][:n], .01, DT_TWIN)[0])):
    print(f"corr with {nm:12s}: meas g2 {np.corrcoef(v[m], meas[1][m])[0,1]:+.2f}, residual g2 {np.corrcoef(v[m], resid[m])[0,1]:+.2f}")
np.savez(os.path.join(DATA, f"slip_{case}.npz"), lat0=lat0, lon0=lon0, grad=grad, wn=wn, pred=pred, xcop=xcop)
