"""The discrete ring on the paper's contact law: convergence, agreement and cost (``make bench``).

run() prints, on the paper pair (impulse / no input, 4 s):
  * the twin's cost (goal <= 0.2 s wall per simulated second) and its tolerance convergence;
  * the PyBullet ring at its defaults against the twin (goals: heading <= 0.3 deg RMS and
    <= 0.5 deg max, tilt <= 0.5 deg RMS, speed at 4 s within 1 %), its step against half its
    step (goals: heading <= 0.1 deg at 4 s, speed <= 0.5 %) and its cost (goal <= 5 s wall per
    simulated second), beside the baseline: PyBullet's own solver contact (today's ring);
  * PyBullet's convergence in the step (twice, once and half the default against the twin), b
    held near a circle (0.25 m) at the default step and twice it, and the cause of the first-order
    error, measured in free flight (no contact): the ellipse's spin decays;
  * the twin's sensitivity table (v_c, w, r_s, N, c, k): heading, tilt, speed at 4 s, mean
    loaded elements, pivot torque of the patch;
  * the continuum sequence: N = 150 ... 4800 with k ∝ N³ (r_s = 0, v_c = 1e-4) against the
    cascade 'angle' model.
"""

from __future__ import annotations

import numpy as np

from cobra_build import REPO
from cobra_casadi.scenario import Scenario
from cobra_casadi.simulate import simulate

TWIN_GOAL_S = 0.2
PYBULLET_GOAL_S = 5.0


def _paper() -> Scenario:
    return Scenario.from_toml(REPO / "scenarios" / "paper_impulse.toml")


def _run(sc: Scenario, **updates):
    from cobra_sim.run import simulate_discrete

    return simulate_discrete(sc.with_updates(updates), progress=False)


def _diff(a, b) -> dict:
    dh = a["heading_deg"] - np.interp(a.t, b.t, b["heading_deg"])
    dt = a["tilt_deg"] - np.interp(a.t, b.t, b["tilt_deg"])
    return {
        "rms": float(np.sqrt(np.mean(dh**2))),
        "max": float(np.max(np.abs(dh))),
        "end": float(dh[-1]),
        "tilt": float(np.sqrt(np.mean(dt**2))),
        "speed": float(a["speed"][-1] / b["speed"][-1] - 1),
    }


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def _engines(pair, twins) -> None:
    print("PyBullet ring (paper's law, defaults) against the twin, and against half its step:")
    print(
        f"{'run':<16} {'heading RMS':>11} {'max':>7} {'at 4 s':>8} {'tilt RMS':>9} {'speed':>8}   "
        "cost s/sim s"
    )
    for name, sc in pair.items():
        twin, pb = twins[name], _run(sc)
        d = _diff(pb, twin)
        goals = d["rms"] <= 0.3 and d["max"] <= 0.5 and d["tilt"] <= 0.5 and abs(d["speed"]) <= 0.01
        print(
            f"{name:<16} {d['rms']:>10.3f}° {d['max']:>6.3f}° {d['end']:>+7.3f}° "
            f"{d['tilt']:>8.3f}° {100 * d['speed']:>+7.2f}%   PyBullet "
            f"{pb.stats['wall_per_sim_s']:.2f} (goal <= {PYBULLET_GOAL_S:g}: "
            f"{_met(pb.stats['wall_per_sim_s'] <= PYBULLET_GOAL_S)}), twin "
            f"{twin.stats['wall_per_sim_s']:.3f} (goal <= {TWIN_GOAL_S:g}: "
            f"{_met(twin.stats['wall_per_sim_s'] <= TWIN_GOAL_S)}); agreement goals: {_met(goals)}"
        )
        if name == "impulse":
            step = pb.stats["time_step_s"]
            half = _run(sc, **{"discrete.time_step": step / 2})
            h = _diff(pb, half)
            print(
                f"  step {step * 1e3:.3g} ms vs {step * 500:.4g} ms: heading {abs(h['end']):.3f}° "
                f"at 4 s (goal <= 0.1: {_met(abs(h['end']) <= 0.1)}), {h['max']:.3f}° at most; "
                f"speed {100 * abs(h['speed']):.2f} % (goal <= 0.5: "
                f"{_met(abs(h['speed']) <= 0.005)}); half step costs "
                f"{half.stats['wall_per_sim_s']:.2f} s/sim s"
            )
            coarse = _run(sc, **{"discrete.time_step": 2 * step})
            print(
                "  PyBullet's convergence in the step (against the twin): "
                + "; ".join(
                    f"{r.stats['time_step_s'] * 1e3:.4g} ms: heading RMS "
                    f"{_diff(r, twin)['rms']:.3f}°, speed {100 * _diff(r, twin)['speed']:+.2f} %"
                    for r in (coarse, pb, half)
                )
            )
            base = _run(sc, **{"discrete.contact": "pybullet"})
            b = _diff(base, twin)
            print(
                "  baseline, PyBullet's own contact (1 ms, 60 iterations, anchors): "
                f"{base.stats['wall_per_sim_s']:.2f} s/sim s; against the twin heading RMS "
                f"{b['rms']:.2f}°, {b['end']:+.2f}° at 4 s, speed {100 * b['speed']:+.1f} % (the "
                "answer the converged ring replaces)"
            )


def _held_near_a_circle(sc: Scenario) -> None:
    """b held at 0.25 m, where a step too coarse keeps a tilt wobble going that the twin damps:
    PyBullet at its default step and at twice it, against the twin."""
    held = sc.with_updates({"input.b0": 0.25, "name": "held_0.25"})
    twin = _run(held, **{"discrete.engine": "twin"})
    step = held.discrete.step
    rows = []
    for factor in (2, 1):
        pb = _run(held, **{"discrete.time_step": factor * step})
        late = pb.t >= 1.0
        d = _diff(pb, twin)
        rows.append(
            f"{factor * step * 1e3:.4g} ms: heading RMS {d['rms']:.3f}°, max {d['max']:.3f}°, "
            f"tilt rate after 1 s {np.ptp(pb['tilt_rate'][late]):.3f} rad/s peak to peak"
        )
    late = twin.t >= 1.0
    print(
        f"  b held at 0.25 m (no input, {held.run.duration:g} s), PyBullet against the twin: "
        + "; ".join(rows)
        + f" (twin {np.ptp(twin['tilt_rate'][late]):.3f} rad/s)"
    )


def _free_flight() -> None:
    """The cause of PyBullet's first-order error, without any contact: spin of an ellipse in
    flight."""
    from cobra_sim.ring import DiscreteRing
    from cobra_sim.run import scenario_shape

    base = Scenario.from_toml(REPO / "scenarios" / "circle.toml").with_updates(
        {"input.b0": 0.15, "discrete.drop_height": 50.0, "run.duration": 0.5}
    )
    out = []
    for step in (2.5e-4, 1.25e-4):
        sc = base.with_updates({"discrete.time_step": step})
        shape = scenario_shape(sc)
        with DiscreteRing(sc) as ring:
            ring.step_to(0.01, shape)
            w0 = ring.measure()["spin_rate"]
            ring.step_to(0.51, shape)
            out.append(
                f"{step * 1e3:.3g} ms: {100 * (ring.measure()['spin_rate'] / w0 - 1) / 0.5:+.3f} "
                "%/s"
            )
    print(
        "  free flight (no contact), ellipse b = 0.15 m at 1 rev/s, spin change per second: "
        + "; ".join(out)
        + " (the twin conserves H: a circle's spin does not change in either engine)"
    )


def _twin_sensitivity(sc: Scenario, paper, casc) -> None:
    """``paper``: the twin's run of ``sc``; ``casc``: the cascade 'angle' model's."""
    print("Twin sensitivity (paper impulse run, 4 s; the paper's values first):")
    print(
        f"{'variant':<24} {'heading':>9} {'tilt':>8} {'speed':>7} {'loaded':>7} {'pivot RMS':>10} "
        f"{'wall':>7}"
    )
    cfg = sc.discrete
    rows = [("paper", {})]
    rows += [
        (f"v_c x{f:g}", {"discrete.critical_velocity": cfg.critical_velocity * f})
        for f in (0.1, 10)
    ]
    rows += [(f"w = {w:g}", {"discrete.transition_width": w}) for w in (0.0,)]
    rows += [(f"r_s = {r * 100:g} cm", {"discrete.sphere_radius": r}) for r in (0.0, 0.005)]
    rows += [(f"N = {n}", {"discrete.elements": n}) for n in (300, 600)]
    rows += [
        ("c = 1e2", {"discrete.contact_damping": 1e2}),
        ("k = 1e5", {"discrete.contact_stiffness": 1e5}),
    ]
    for label, upd in rows:
        r = _run(sc, **{"discrete.engine": "twin", **upd}) if upd else paper
        print(
            f"{label:<24} {r['heading_deg'][-1]:>+8.2f}° {r['tilt_deg'][-1]:>+7.2f}° "
            f"{r['speed'][-1]:>7.3f} {np.mean(r['contacts']):>7.2f} "
            f"{np.sqrt(np.mean(r['pivot_torque'] ** 2)):>9.3f} {r.stats['wall_per_sim_s']:>6.2f}s"
        )
    print(
        f"{'cascade angle':<24} {casc['heading_deg'][-1]:>+8.2f}° {casc['tilt_deg'][-1]:>+7.2f}° "
        f"{casc['speed'][-1]:>7.3f}"
    )


def _continuum(sc: Scenario, casc) -> None:
    """``casc``: the cascade 'angle' model's run of ``sc``."""
    from cobra_casadi.validation import continuum_scenario

    print(
        "Continuum sequence (k ∝ N³, c ∝ N^1.5, w ∝ N⁻³, r_s = 0, v_c = 1e-4, no hub) against the "
        "cascade 'angle' model:"
    )
    for n in (150, 300, 600, 1200, 2400, 4800):
        r = _run(continuum_scenario(sc, n))
        dh = r["heading_deg"] - np.interp(r.t, casc.t, casc["heading_deg"])
        print(
            f"  N = {n:>4}: heading at 4 s {r['heading_deg'][-1]:+.3f}° (cascade "
            f"{casc['heading_deg'][-1]:+.3f}°), RMS {np.sqrt(np.mean(dh**2)):.3f}°, max over the "
            f"first second {np.max(np.abs(dh[r.t <= 1.0])):.3f}°, {r.stats['wall_per_sim_s']:.2f} "
            "s/sim s"
        )


def run() -> None:
    sc = _paper()
    pair = {
        "impulse": sc,
        "no input": sc.with_updates({"input.kind": "constant", "name": "paper_no_input"}),
    }
    twins = {name: _run(p, **{"discrete.engine": "twin"}) for name, p in pair.items()}
    twin = twins["impulse"]
    tight = _run(sc, **{"discrete.engine": "twin", "discrete.rtol": 1e-8, "discrete.atol": 1e-10})
    d = _diff(twin, tight)
    print(
        f"twin (paper impulse, 4 s): {twin.stats['wall_per_sim_s']:.3f} s wall per simulated "
        f"second at rtol {twin.stats['rtol']:g} (goal <= {TWIN_GOAL_S:g}: "
        f"{_met(twin.stats['wall_per_sim_s'] <= TWIN_GOAL_S)}), "
        f"{tight.stats['wall_per_sim_s']:.3f} at rtol 1e-8; they differ by {d['max']:.4f}° in "
        f"heading, {100 * abs(d['speed']):.4f} % in speed; window {2 * twin.stats['window'] + 1} "
        f"elements, {twin.stats['steps']} CVODES steps"
    )
    _engines(pair, twins)
    _held_near_a_circle(pair["no input"])
    _free_flight()
    casc = simulate(sc.with_updates({"ring.mass_model": "angle"}))
    _twin_sensitivity(sc, twin, casc)
    _continuum(sc, casc)


if __name__ == "__main__":
    run()
