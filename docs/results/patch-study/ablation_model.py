"""The ablation of the generated patch model's terms against the twin (docs/guide/model.md's table).

Each row is the patch model of `cobra simulate --model patch` with some terms left out: the same
compiled pieces (torus_rhs, torus_contact_force, patch_rolling_resistance, patch_pivot, the
posture and the shape signal) assembled by `derivation.codegen` with
`derivation.patch.couple_function(terms=...)`, run through `cobra_casadi.simulate` (CVODES Adams,
functional iteration, the scenario's tolerances). The twin: 150 elements, its own tolerances.
Heading RMS over 4 s, speed and spin error at 4 s (model against the twin's last 10 ms mean).

`python docs/results/patch-study/ablation_model.py` (from the repository root, after `make
derive`) -> data/ablation_model.json and a markdown table."""
import importlib
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _snap  # noqa: F401
import casadi as ca
import numpy as np
from common import CASES, scenario

from cobra_casadi.model import load_model
from cobra_derivation import codegen, patch
from cobra_sim.run import simulate_discrete

# The package re-exports the function simulate under the module's name.
simulate_module = importlib.import_module("cobra_casadi.simulate")

ROWS = {
    "cascade": None,
    "torus": (),
    "torus + rolling resistance": ("rolling_resistance",),
    "torus + pivot": ("pivot",),
    "patch model": patch.COUPLE_TERMS,
}


def piece(name):
    """A compiled Function with finite differences, as simulate loads patch_ode (CVODES asks
    for a Jacobian when it builds the integrator, though functional iteration never uses it)."""
    return load_model().fd_function(name)


def patch_ode(terms, mass_model="angle"):
    names = ("torus_rhs", "torus_center_of_mass", "torus_energy")
    funcs = {name: (piece(name), "") for name in names}
    couple = patch.couple_function(
        piece("torus_contact_force"), {name: piece(name) for name in patch.COUPLE_PIECES}, terms
    )
    built = codegen._patch_model_functions(
        mass_model, piece(f"posture_{mass_model}"), piece("shape_signal"), couple, funcs, None
    )
    return built[f"patch_ode_{mass_model}"][0]


def run(sc, terms):
    if terms is None:
        return simulate_module.simulate(sc)
    simulate_module._INTEGRATORS.clear()
    original = simulate_module._patch_ode
    simulate_module._patch_ode = lambda mass_model: patch_ode(terms, mass_model)
    try:
        return simulate_module.simulate(sc, "patch")
    finally:
        simulate_module._patch_ode = original
        simulate_module._INTEGRATORS.clear()


def compare(res, twin):
    t = np.asarray(res["t"])
    ref = np.interp(t, twin["t"], twin["heading_deg"])
    rms = math.degrees(math.sqrt(np.mean(np.radians(np.asarray(res["heading_deg"]) - ref) ** 2)))
    keep = np.asarray(twin["t"]) >= twin["t"][-1] - 0.01
    end = {k: float(np.mean(np.asarray(twin[k])[keep])) for k in ("speed", "spin_rate")}
    return {
        "heading_rms_deg": rms,
        "speed_err_pct": 100 * (res["speed"][-1] / end["speed"] - 1),
        "spin_err_pct": 100 * (res["spin_rate"][-1] / end["spin_rate"] - 1),
    }


if __name__ == "__main__":
    path = os.path.join(_snap.OUT, "data", "ablation_model.json")
    out = {}
    for case in CASES:
        sc = scenario(case)
        twin = simulate_discrete(sc, progress=False)
        out[case] = {}
        for name, terms in ROWS.items():
            out[case][name] = compare(run(sc, terms), twin)
            print(case, name, {k: round(v, 3) for k, v in out[case][name].items()}, flush=True)
        with open(path, "w") as f:
            json.dump(out, f, indent=1)
    print("| model | " + " | ".join(CASES) + " |")
    print("|---|" + "---|" * len(CASES))
    for name in ROWS:
        cells = [out[c][name] for c in CASES]
        print(
            f"| {name} | "
            + " | ".join(
                f"{r['heading_rms_deg']:.2f}° / {r['speed_err_pct']:+.1f} % / "
                f"{r['spin_err_pct']:+.1f} %"
                for r in cells
            )
            + " |"
        )
