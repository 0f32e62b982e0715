"""Candidate (c) refinement probe: continuum patch vs element-phase average of the discrete
patch (elements at x_j = (j + ξ)Δs, same bed law with the same sink δ, uniform slip solved per ξ
from the force), inputs the twin's instantaneous state, on samples of the paper run.  Slip field
from the expansions checked against the twin: lateral ω_eff x, ω_eff = ψ̇ + (b/a)² φ̇ cos θ;
longitudinal κ x², κ = φ̇ (1 − 3b²/2a²)/b (fit against the twin's elements printed)."""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *
from scipy.optimize import fsolve
from patch import bed

case = sys.argv[1] if len(sys.argv) > 1 else "paper_impulse"
tw = run_twin(case); d = np.load(os.path.join(DATA, f"decomp_{case}.npz"))
P, V, F, C = d["P"], d["V"], d["F"], d["C"]
dsc = scenario(case).discrete; mu, vc, k, c, w = dsc.friction, dsc.critical_velocity, dsc.contact_stiffness, dsc.contact_damping, dsc.transition_width
N = dsc.elements
idx = np.arange(400, P.shape[0], 40)
kap_fit, kap_th = [], []
res = {"meas": [], "cont": [], "phase": []}
Fs = smooth(tw["F"], 0.01, DT_TWIN)


def patch_moment(x, fn, om_eff, kap, Ft1, Ftl):
    dv1, dvl = kap * x ** 2, om_eff * x
    def r(s):
        w1, wl = s[0] + dv1, s[1] + dvl
        sc = -mu * fn / np.sqrt(np.maximum(w1 ** 2 + wl ** 2, vc ** 2))
        return [(sc * w1).sum() - Ft1, (sc * wl).sum() - Ftl]
    W = fn.sum()
    s = fsolve(r, [-(fn * dv1).sum() / W - Ft1 * vc / (mu * W), -(fn * dvl).sum() / W - Ftl * vc / (mu * W)])
    w1, wl = s[0] + dv1, s[1] + dvl
    sc = -mu * fn / np.sqrt(np.maximum(w1 ** 2 + wl ** 2, vc ** 2))
    return (x * sc * wl).sum()


for kk in idx:
    th, ps = tw["X"][0, kk], tw["X"][1, kk]; b, a = tw["b"][kk], tw["a"][kk]
    G = gimbal(th, ps); pc = C[kk] - b * G[:, 1]
    g1 = np.array([np.cos(ps), np.sin(ps), 0]); nl = np.array([-np.sin(ps), np.cos(ps), 0])
    fn = F[kk, 2]; on = fn > 0
    x = (P[kk][:, on] - pc[:, None]).T @ g1
    v1 = V[kk][:, on].T @ g1; fl = F[kk][:, on].T @ nl
    dph = tw["spin_rate"][kk]; q = (b / a) ** 2
    if on.sum() >= 3:
        kap_fit.append(np.polyfit(x, v1, 2)[0]); kap_th.append(dph * (1 - 1.5 * q) / b)
    om_eff = tw["heading_rate"][kk] + q * dph * np.cos(th)
    kap = dph * (1 - 1.5 * q) / b
    Ft1 = Fs[:2, kk] @ g1[:2]; Ftl = Fs[:2, kk] @ nl[:2]; W = Fs[2, kk]
    R = a * a / b / np.sin(th); u = b * dph; ds = 2 * np.pi * b / N
    delta, e, _ = (float(v) for v in bed()(W, R, u, k / ds, c / ds, w))
    res["meas"].append((x * fl).sum())
    X = np.sqrt(2 * R * delta); xq = np.linspace(-X, X, 201)
    dq = delta - xq ** 2 / (2 * R); z = np.clip(dq / w, 0, 1)
    pq = np.maximum(z * z * (3 - 2 * z) * (k / ds * dq + c / ds * u * xq / R), 0) * (xq[1] - xq[0])
    res["cont"].append(patch_moment(xq, pq, om_eff, kap, Ft1, Ftl))
    ms = []
    for xi in np.linspace(0, 1, 16, endpoint=False):
        xj = (np.arange(-8, 9) + xi) * ds
        dj = delta - xj ** 2 / (2 * R); z = np.clip(dj / w, 0, 1)
        fj = np.maximum(z * z * (3 - 2 * z) * (k * dj + c * u * xj / R), 0)
        Wj = fj.sum()
        ms.append(patch_moment(xj[fj > 0], fj[fj > 0] * W / Wj, om_eff, kap, Ft1, Ftl))
    res["phase"].append(np.mean(ms))
kap_fit, kap_th = np.array(kap_fit), np.array(kap_th)
print(f"longitudinal curvature of the slip field: twin fit mean {kap_fit.mean():.1f} 1/(m s), expansion {kap_th.mean():.1f}")
for kk_ in ("cont", "phase"):
    a_, m_ = np.array(res[kk_]), np.array(res["meas"])
    print(f"{kk_:6s}: mean {a_.mean():+.3f} vs twin instantaneous {m_.mean():+.3f}; corr {np.corrcoef(a_, m_)[0,1]:+.2f}")
