"""Task 2: the oracle.  The twin's contact couple about the cascade contact point, M = τ − r_c × F
(r_c = −b g2 from the CoM, G components), smoothed over 10 ms, fed back as M(t) to the cascade
model (no-slip kept).  Component subsets as in the notes' table.  Also probes: no smoothing,
M about other points (the CoM, the twin's lowest sphere point), frame mistakes."""
import sys, os, math, json
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *

SUBSETS = {"none": (0, 0, 0), "g3": (0, 0, 1), "g2": (0, 1, 0), "g3+g2": (0, 1, 1), "all": (1, 1, 1)}


def time_moment(t_grid, M_G, mask=(1, 1, 1)):
    lut = [ca.interpolant(f"M{i}", "linear", [t_grid], M_G[i] * mask[i]) for i in range(3)]
    return lambda t, x, b, db, a, p, ctx=None: ca.vertcat(*[f(t) for f in lut])


def run(cases, smooth_s=0.01, extra=True):
    out = {}
    for case in cases:
        tw = run_twin(case)
        Ms = smooth(tw["M_G"], smooth_s, DT_TWIN) if smooth_s > 0 else tw["M_G"]
        row = {}
        for name, mask in SUBSETS.items():
            res = simulate_cascade(case, None if name == "none" else time_moment(tw["t"], Ms, mask), rtol=1e-7, atol=1e-9)
            row[name] = compare(case, res, tw)
            print(case, name, {k: round(v, 3) for k, v in row[name].items()}, flush=True)
        out[case] = row
    return out


if __name__ == "__main__":
    cases = sys.argv[1:] or ["paper_impulse", "paper_no_input"]
    res = run(cases)
    json.dump(res, open(os.path.join(DATA, "oracle_" + "_".join(cases) + ".json"), "w"), indent=1)
