"""The power the ground takes from the ring: the twin's element forces against the patch model.

Twin (150 elements, its tolerances), states every 1 ms: at each, every window slot's lowest
sphere point, its material velocity and its force (the generated `twin_power_w<W>`, through
cobra_sim.power). The ground's power on the ring is sum F_i . v_i;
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

from cobra_casadi.simulate import simulate
from cobra_sim.power import patch_ground_power, twin_ground_power


if __name__ == "__main__":
    cases = sys.argv[1:] or CASES
    out = {}
    for case in cases:
        sc = scenario(case)
        twin = twin_ground_power(sc)
        t, total, friction, rigid = (twin[k] for k in ("t", "material", "friction", "rigid"))
        patch = patch_ground_power(simulate(sc, "patch"))
        tp, ptotal, prr, flow = (patch[k] for k in ("t", "couple", "rolling_resistance", "flow"))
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
