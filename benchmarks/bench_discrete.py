"""Cost and time-step convergence of the PyBullet discrete ring (issue 4, ``make bench``).

run() prints
  * wall seconds per simulated second for N = 50, 100, 150, 300 elements (paper scenario, default
    [discrete] settings otherwise, a short run after a short warm-up), with the number of welded
    bodies (links_per_body elements each);
  * the baseline side by side: N = 150 on two bodies of 75 (the feasibility study's layout, the
    fewest PyBullet's 128-DoF limit allows) against the default layout;
  * the heading of the full-size ring (N = 150) over the whole paper scenario at the default step
    and at half the step, and at twice the solver iterations: the largest and the final
    difference, against the 0.5° target, and the wall time per simulated second (the 3 s target).
"""
from __future__ import annotations

import time

import numpy as np

from cobra_casadi.model import REPO
from cobra_casadi.scenario import Scenario

COST_ELEMENTS = (50, 100, 150, 300)
COST_DURATION = 0.5  # s simulated per cost point
TARGET_WALL_PER_SIM_S = 3.0
TARGET_HEADING_DEG = 0.5


def wall_per_sim_second(scenario: Scenario, duration: float) -> tuple[float, int]:
    from cobra_sim.ring import DiscreteRing, scenario_shape

    shape = scenario_shape(scenario)
    with DiscreteRing(scenario) as ring:
        ring.step_to(0.05, shape)  # warm-up: contacts established
        t0, wall0 = ring.t, time.perf_counter()
        ring.step_to(t0 + duration, shape)
        return (time.perf_counter() - wall0) / (ring.t - t0), ring.n_bodies


def run() -> None:
    from cobra_sim.ring import simulate_discrete

    base = Scenario.from_toml(REPO / "scenarios" / "paper_impulse.toml")
    cfg = base.discrete
    print(f"discrete ring: {cfg.collision_shape} elements, step {cfg.time_step * 1e3:.3g} ms, "
          f"{cfg.solver_iterations} solver iterations (paper scenario)")
    print(f"{'N':>5} {'bodies':>6} {'wall s / sim s':>15}")
    costs = {}
    for n in COST_ELEMENTS:
        cost, bodies = costs[n] = wall_per_sim_second(base.with_updates({"discrete.elements": n}), COST_DURATION)
        flag = "" if n != 150 else ("  (target <= 3 s: met)" if cost <= TARGET_WALL_PER_SIM_S else "  (target <= 3 s: NOT met)")
        print(f"{n:>5} {bodies:>6} {cost:>15.2f}{flag}")
    baseline, _ = wall_per_sim_second(base.with_updates({"discrete.elements": 150, "discrete.links_per_body": 75}), COST_DURATION)
    default, bodies = costs[150]
    print(f"N = 150, 2 bodies of 75 (baseline) {baseline:.2f} s vs {bodies} bodies of {cfg.links_per_body} "
          f"{default:.2f} s wall per simulated second: {baseline / default:.2f}x faster")
    full = simulate_discrete(base, progress=False)
    variants = {
        f"step {cfg.time_step * 500:.3g} ms": base.with_updates({"discrete.time_step": cfg.time_step / 2}),
        f"{2 * cfg.solver_iterations} iterations": base.with_updates({"discrete.solver_iterations": 2 * cfg.solver_iterations}),
    }
    print(f"heading convergence, N = 150, {base.run.duration:g} s, default step {cfg.time_step * 1e3:.3g} ms and "
          f"{cfg.solver_iterations} iterations: {full.stats['wall_per_sim_s']:.2f} s wall per simulated s, final heading "
          f"{full['heading_deg'][-1]:+.2f} deg, worst tracking {full.stats['max_tracking_error_mm']:.3f} mm, "
          f"weld {full.stats['max_weld_error_mm']:.4f} mm")
    for label, sc in variants.items():
        other = simulate_discrete(sc, progress=False)
        dh = np.abs(full["heading_deg"] - np.interp(full.t, other.t, other["heading_deg"]))
        verdict = "met" if dh.max() <= TARGET_HEADING_DEG else "NOT met"
        print(f"  vs {label}: max |heading difference| {dh.max():.2f} deg at t = {full.t[int(np.argmax(dh))]:.2f} s, "
              f"{dh[-1]:.2f} deg at the end (target <= {TARGET_HEADING_DEG} deg: {verdict}); "
              f"{other.stats['wall_per_sim_s']:.2f} s wall per simulated s, final speed "
              f"{other['speed'][-1]:.3f} vs {full['speed'][-1]:.3f} m/s")


if __name__ == "__main__":
    run()
