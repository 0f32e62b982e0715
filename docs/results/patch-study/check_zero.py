"""Task 1 check: cascade + couple at M = 0 against cobra_casadi.simulate (angle mass model)."""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _snap  # noqa: F401
import numpy as np
from cobra_casadi.simulate import simulate
from cobra_casadi.scenario import Scenario
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import simulate_cascade

for case, toml in (("paper_impulse", os.path.join(_snap.SNAP, "scenarios/paper_impulse.toml")), ("paper_no_input", os.path.join(_snap.SNAP, "scenarios/paper_no_input.toml"))):
    ref = simulate(Scenario.from_toml(toml).with_updates({"ring.mass_model": "angle"}))
    res = simulate_cascade(case, rtol=1e-12, atol=1e-13)
    names = ["theta", "psi", "phi", "dtheta", "dpsi", "dphi", "pc_x", "pc_y"]
    err = {n: float(np.max(np.abs(res["x"][i] - np.asarray(ref.columns[n])))) for i, n in enumerate(names)}
    print(case, "max |diff| over 4 s:", {k: f"{v:.2e}" for k, v in err.items()})
    ref2 = simulate(Scenario.from_toml(toml).with_updates({"ring.mass_model": "angle", "run.rtol": 1e-12, "run.atol": 1e-13}))
    err2 = {n: float(np.max(np.abs(res["x"][i] - np.asarray(ref2.columns[n])))) for i, n in enumerate(names)}
    print(case, "both at rtol 1e-12:", {k: f"{v:.2e}" for k, v in err2.items()})
