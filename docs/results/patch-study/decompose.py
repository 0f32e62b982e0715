"""Decompose the twin's measured couple about the cascade contact point (G components) into
 (i) normal forces' lever, (ii) friction forces' lever in the ground plane, (iii) friction at the
 sphere-radius offset (−r_s e_z) x F_t, and check the sum against the Ḣ-based M_G."""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from elements import *

case = sys.argv[1] if len(sys.argv) > 1 else "paper_impulse"
tw = run_twin(case)
rs = scenario(case).discrete.sphere_radius
idx, P, V, F, C = element_record(case, stride=1)
n = idx.size
parts = np.zeros((4, 3, n))
for m, k in enumerate(idx):
    G = gimbal(tw["X"][0, k], tw["X"][1, k]); b = tw["b"][k]
    pc = C[m] - b * G[:, 1]  # cascade contact point (ring point), C
    ez = np.array([0, 0, 1.0])
    for j in range(P.shape[2]):
        f = F[m, :, j]
        if f[2] <= 0:
            continue
        centre = P[m, :, j] + rs * ez  # sphere centre
        arm_c = centre - pc
        fn = np.array([0, 0, f[2]]); ft = np.array([f[0], f[1], 0])
        parts[0, :, m] += G.T @ np.cross(arm_c, fn)
        parts[1, :, m] += G.T @ np.cross(arm_c, ft)
        parts[2, :, m] += G.T @ np.cross(-rs * ez, ft)
parts[3] = parts[0] + parts[1] + parts[2]
msk = tw["t"][idx] > 0.2
print("check sum vs M_G: max |diff|", np.abs(parts[3] - tw["M_G"][:, idx]).max())
names = ["normal lever", "friction in-plane lever", "r_s x friction", "sum"]
for i, nm in enumerate(names):
    s = smooth(parts[i], 0.01, DT_TWIN)
    print(f"{nm:24s}", "  ".join(f"g{c+1}: mean {s[c][msk].mean():+.3f} rms {np.sqrt((s[c][msk]**2).mean()):.3f}" for c in range(3)))
np.savez(os.path.join(DATA, f"decomp_{case}.npz"), t=tw["t"][idx], parts=parts, P=P, V=V, F=F, C=C)
