"""The patch model against the twin over a ground map: contact stiffness 1e4–1e6 N/m x damping
1e2–1e3 N·s/m (the issue's grid, with the paper's point k 1e4, c 1e3 in a corner), plus
Simscape's default point (k 1e6, c 1e3, w 1e-4).  Paper impulse run, 4 s, mass model 'angle';
twin 150 elements at its default tolerances; both models at the scenario's.  Heading RMS over
the run, speed error at 4 s.  `python ground_map.py` -> data/ground_map.json and a table."""
import sys, os, json, math, time
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _snap  # noqa: F401
import numpy as np
from cobra_casadi.scenario import Scenario
from cobra_casadi.simulate import simulate
from cobra_sim.run import simulate_discrete

SC = os.path.join(_snap.SNAP, "scenarios", "paper_impulse.toml")
DATA = os.path.join(_snap.OUT, "data")
os.makedirs(DATA, exist_ok=True)


def rms_deg(a, b):
    return math.degrees(float(np.sqrt(np.mean((np.radians(a) - np.radians(b)) ** 2))))


def point(k, c, w=1e-3):
    sc = Scenario.from_toml(SC).with_updates({
        "ring.mass_model": "angle", "discrete.engine": "twin", "discrete.contact_stiffness": k,
        "discrete.contact_damping": c, "discrete.transition_width": w})
    t0 = time.time(); tw = simulate_discrete(sc, progress=False); t_twin = time.time() - t0
    t0 = time.time(); pa = simulate(sc, "patch"); t_patch = time.time() - t0
    ca_ = simulate(sc)
    t = pa["t"]
    ref = np.interp(t, tw["t"], tw["heading_deg"])
    keep = tw["t"] >= tw["t"][-1] - 0.01
    v_twin = float(np.mean(tw["speed"][keep]))
    out = {"k": k, "c": c, "w": w, "tau_ms": 1e3 * c / k,
           "patch_heading_rms_deg": rms_deg(pa["heading_deg"], ref),
           "cascade_heading_rms_deg": rms_deg(ca_["heading_deg"], np.interp(ca_["t"], tw["t"], tw["heading_deg"])),
           "patch_speed_err_pct": 100 * (pa["speed"][-1] / v_twin - 1),
           "cascade_speed_err_pct": 100 * (ca_["speed"][-1] / v_twin - 1),
           "twin_lift_off": float(np.mean(tw["lift_off"])) if "lift_off" in tw.columns else None,
           "wall_twin_s": t_twin, "wall_patch_s": t_patch}
    print({k_: (round(v, 3) if isinstance(v, float) else v) for k_, v in out.items()}, flush=True)
    return out


if __name__ == "__main__":
    path = os.path.join(DATA, "ground_map.json")
    rows = json.load(open(path)) if os.path.exists(path) else []
    done = {(r["k"], r["c"], r["w"]) for r in rows}
    grid = [(k, c, 1e-3) for k in (1e4, 3e4, 1e5, 3e5, 1e6) for c in (1e2, 3e2, 1e3)] + [(1e6, 1e3, 1e-4)]
    for k, c, w in grid:
        if (k, c, w) in done:
            continue
        rows.append(point(k, c, w))
        json.dump(rows, open(path, "w"), indent=1)
    ok = [r for r in rows if r["patch_heading_rms_deg"] <= 2.0]
    print(f"patch within 2 deg: {len(ok)} of {len(rows)}; cascade: "
          f"{sum(r['cascade_heading_rms_deg'] <= 2.0 for r in rows)} of {len(rows)}")
    print("| k (N/m) | c (N s/m) | w (m) | τ (ms) | patch heading RMS | cascade | patch speed | cascade speed |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['k']:.0e} | {r['c']:.0e} | {r['w']:.0e} | {r['tau_ms']:.1f} | {r['patch_heading_rms_deg']:.2f}° | "
              f"{r['cascade_heading_rms_deg']:.2f}° | {r['patch_speed_err_pct']:+.1f} % | {r['cascade_speed_err_pct']:+.1f} % |")
