"""The patch model's couple against the twin's measured one, on the paper run (moments.png).

Twin: the dense record of common.run_twin (150 elements, its tolerances, every 0.5 ms): its
contact wrench's moment about the torus's contact point r_c - r_s e_z, M + r_s e_z x F, in
gimbal components (g1 tilt, g2 pivot, g3 rolling), a 10 ms boxcar. Patch model: its couple
columns (the same point and components), with heading and speed beside.

`python docs/results/patch-study/moments.py [case]` -> moments_<case>.png (in this folder) and
the means over 0.5-4 s."""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _snap  # noqa: F401
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from common import DT_TWIN, gimbal, run_twin, scenario, smooth

from cobra_casadi.simulate import simulate

HERE = os.path.dirname(os.path.abspath(__file__))
NAMES = ("tilt", "pivot", "rolling")

if __name__ == "__main__":
    case = sys.argv[1] if len(sys.argv) > 1 else "paper_impulse"
    sc = scenario(case)
    rs = sc.discrete.sphere_radius
    tw = run_twin(case)
    n = tw["t"].size
    moment = np.empty((3, n))
    for k in range(n):
        G = gimbal(tw["X"][0, k], tw["X"][1, k])
        moment[:, k] = tw["M_G"][:, k] + rs * G.T @ np.cross([0.0, 0.0, 1.0], tw["F"][:, k])
    moment = smooth(moment, 0.01, DT_TWIN)
    patch = simulate(sc, "patch")
    tp = np.asarray(patch["t"])
    fig, axes = plt.subplots(5, 1, figsize=(8, 11), sharex=True)
    for i, name in enumerate(NAMES):
        ax = axes[i]
        ax.plot(tw["t"], moment[i], lw=0.8, label="twin (150 elements), 10 ms mean")
        ax.plot(tp, patch[f"couple_{name}"], lw=1.2, label="patch model")
        ax.set_ylabel(f"{name} couple (N m)")
        twin_mean = float(np.mean(moment[i][tw["t"] >= 0.5]))
        patch_mean = float(np.mean(np.asarray(patch[f"couple_{name}"])[tp >= 0.5]))
        print(f"{name}: mean over 0.5-4 s twin {twin_mean:+.3f} N m, patch {patch_mean:+.3f} N m")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[3].plot(tw["t"], np.degrees(tw["heading"]), lw=0.8, label="twin")
    axes[3].plot(tp, patch["heading_deg"], lw=1.2, label="patch model")
    axes[3].set_ylabel("heading (deg)")
    axes[4].plot(tw["t"], smooth(tw["speed"], 0.01, DT_TWIN)[0], lw=0.8, label="twin")
    axes[4].plot(tp, patch["speed"], lw=1.2, label="patch model")
    axes[4].set_ylabel("CoM speed (m/s)")
    axes[4].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"{case}: the patch's couple about the torus contact, gimbal components")
    fig.tight_layout()
    path = os.path.join(HERE, f"moments_{case}.png")
    fig.savefig(path, dpi=110)
    print("wrote", path)
