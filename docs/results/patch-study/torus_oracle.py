"""The oracle on the torus model: the twin's measured couple about the sphere's lowest point,
M_t = M_G − (−r_s e_z) × F_G (M_G about the ring point, from common.run_twin), 10 ms smoothed,
fed to the torus model (derive_torus.py) as M(t).  If this follows the twin, the torus plus a
couple is the structure, and the work left is the couple.  `python torus_oracle.py [case ...]`."""
import sys, os, json
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _snap  # noqa: F401
from common import *
import torus

if __name__ == "__main__":
    out = {}
    for case in sys.argv[1:] or CASES:
        tw = run_twin(case)
        rs = scenario(case).discrete.sphere_radius
        th = tw["X"][0]
        ez = np.vstack([0 * th, np.sin(th), np.cos(th)])
        Mt = tw["M_G"] - np.cross(-rs * ez.T, tw["F_G"].T).T
        Ms = smooth(Mt, 0.01, DT_TWIN)
        luts = [ca.interpolant(f"M{i}", "linear", [tw["t"]], Ms[i]) for i in range(3)]
        orig = torus.make_moment
        torus.make_moment = lambda scn, terms: (lambda x, b, a, p, y, ddb, ctx: ca.vertcat(*[f(ctx["t"]) for f in luts]))
        res = torus.simulate_torus(case, ("oracle",))
        torus.make_moment = orig
        out[case] = torus.compare_torus(case, res, tw)
        print(case, "torus + measured couple", {k: round(float(v), 3) for k, v in out[case].items()}, flush=True)
    json.dump(out, open(os.path.join(DATA, "torus_oracle.json"), "w"), indent=1)
