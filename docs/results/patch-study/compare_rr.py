"""Candidate (a) against the twin: the normal-force lever (g3 rolling, g2 from the tilted normal)
predicted by the bed (patch.py) from the twin's own load, speed, shape and tilt, against the
measured normal-lever part of the couple (decompose.py)."""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *
from patch import bed

case = sys.argv[1] if len(sys.argv) > 1 else "paper_impulse"
tw = run_twin(case)
dec = np.load(os.path.join(DATA, f"decomp_{case}.npz"))
scn = scenario(case); dsc = scn.discrete
N = dsc.elements
f = bed().map(tw["t"].size)
th = tw["X"][0]
Wn = smooth(tw["F"][2], 0.01, DT_TWIN)[0]
R = tw["a"] ** 2 / tw["b"] / np.sin(th)
u = tw["b"] * np.abs(tw["spin_rate"])
for label, ds in (("ds = 2 pi b / N", 2 * np.pi * tw["b"] / N), ("ds = P/N (notes)", np.full_like(th, scn.ring.perimeter / N))):
    delta, e, Wc = (np.array(v).ravel() for v in f(Wn, R, u, dsc.contact_stiffness / ds, dsc.contact_damping / ds, dsc.transition_width))
    s = np.sign(tw["spin_rate"])
    M3 = -s * e * Wn * np.sin(th); M2 = s * e * Wn * np.cos(th)
    meas = smooth(dec["parts"][0], 0.01, DT_TWIN)
    m = tw["t"] > 0.2
    for c, pred in ((2, M3), (1, M2)):
        r = np.corrcoef(pred[m], meas[c][m])[0, 1]
        print(f"{label}: g{c+1} pred mean {pred[m].mean():+.3f} meas mean {meas[c][m].mean():+.3f} corr {r:+.2f} rms err {np.sqrt(((pred-meas[c])[m]**2).mean()):.3f}")
    print(f"   e mean {1e3*e[m].mean():.1f} mm, sink {1e3*delta[m].mean():.2f} mm, W check {np.abs(Wc-Wn)[m].max():.1e}")
# measured e from the twin's CoP relative to the cascade contact point along travel
