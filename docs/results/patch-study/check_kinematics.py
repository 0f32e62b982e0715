"""Step-by-step check of candidate (c) on the twin's discrete patch: (A) the twin's elements as
they are; (B) the twin's normal forces and positions, velocities = rigid-ellipse-flow field
relative to the lowest point + one translational slip solved from the twin's tangential force;
the lateral slip gradient against ψ̇ + (b²/a²) φ̇ cos θ and against ω_n."""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *
from scipy.optimize import fsolve

case = sys.argv[1] if len(sys.argv) > 1 else "paper_impulse"
tw = run_twin(case); d = np.load(os.path.join(DATA, f"decomp_{case}.npz"))
P, V, F, C = d["P"], d["V"], d["F"], d["C"]
dsc = scenario(case).discrete; mu, vc = dsc.friction, dsc.critical_velocity
idx = np.arange(0, P.shape[0], 4)
MA, MB, gr, pr_eff, pr_n = [], [], [], [], []
for k in idx:
    th, ps = tw["X"][0, k], tw["X"][1, k]; b = tw["b"][k]; a = tw["a"][k]
    fn = F[k, 2]; on = fn > 0
    g1 = np.array([np.cos(ps), np.sin(ps), 0]); nl = np.array([-np.sin(ps), np.cos(ps), 0])
    pc = C[k] - b * gimbal(th, ps)[:, 1]
    x = (P[k][:, on] - pc[:, None]).T @ g1
    v1 = V[k][:, on].T @ g1; vl = V[k][:, on].T @ nl
    f1 = F[k][:, on].T @ g1; fl = F[k][:, on].T @ nl
    MA.append((x * fl).sum())
    # B: field relative to the element nearest x = 0, uniform slip solved from the force
    j0 = np.argmin(np.abs(x))
    dv1, dvl = v1 - v1[j0], vl - vl[j0]
    def res(s):
        w1, wl = s[0] + dv1, s[1] + dvl
        sc = -mu * fn[on] / np.sqrt(np.maximum(w1 ** 2 + wl ** 2, vc ** 2))
        return [(sc * w1).sum() - f1.sum(), (sc * wl).sum() - fl.sum()]
    s = fsolve(res, [v1[j0], vl[j0]])
    w1, wl = s[0] + dv1, s[1] + dvl
    sc = -mu * fn[on] / np.sqrt(np.maximum(w1 ** 2 + wl ** 2, vc ** 2))
    MB.append((x * sc * wl).sum())
    if on.sum() > 1:
        gr.append(np.polyfit(x, vl, 1)[0])
    else:
        gr.append(np.nan)
    pr_eff.append(tw["heading_rate"][k] + (b / a) ** 2 * tw["spin_rate"][k] * np.cos(th))
    pr_n.append(tw["heading_rate"][k] + tw["spin_rate"][k] * np.cos(th))
MA, MB, gr, pr_eff, pr_n = map(np.array, (MA, MB, gr, pr_eff, pr_n))
t = tw["t"][idx]; m = (t > 0.2) & np.isfinite(gr)
print(f"(A) twin lateral-friction lever (raw, mean) {MA[m].mean():+.3f}; (B) uniform-slip model with twin f_n: {MB[m].mean():+.3f}, corr {np.corrcoef(MA[m], MB[m])[0,1]:+.3f}, rms err {np.sqrt(((MA-MB)[m]**2).mean()):.4f}")
print(f"lateral slip gradient: mean {gr[m].mean():+.3f} 1/s; psi' + (b/a)^2 phi' cos th: mean {pr_eff[m].mean():+.3f}, rms diff {np.sqrt(((gr-pr_eff)[m]**2).mean()):.3f}; omega_n mean {pr_n[m].mean():+.3f}, rms diff {np.sqrt(((gr-pr_n)[m]**2).mean()):.3f}")
