"""A worked example, top to bottom, from the Python API only: the paper's tumbling ring from the
generated model to a validity map.

    python examples/worked_example.py [--out out/example] [--short]

1. Load the generated model (nothing is derived here: ``make derive`` wrote generated/) and
   evaluate the tumbling dynamics M(x, y) ẋ = N(x, y) and the contact force at the paper's start.
2. Simulate the paper's pair in the cascade model (CVODES): the impulse of b at t0 = 2 s and the
   same ring with b held, and read the input's heading effect.
3. Run the same pair on the engine-free twin of the paper's discrete ring (150 elements, the
   paper's contact law) and compare it with the cascade model, as ``cobra validate`` does.
4. Draw the paper's figures (heading, tilt, speed, normal force, CoM path, input) for all four.
5. Run a small compare sweep (slope × spin) and draw its validity map.

``--short`` runs 1 s instead of 4 s (the impulse at 0.5 s) and a 2 × 2 map: what CI runs.
Numbers of the full run: docs/guide/sweeps.md.
"""

from __future__ import annotations

import argparse
import math
import shutil
from pathlib import Path

import numpy as np

from cobra_build import REPO
from cobra_casadi import Scenario, load_model, simulate
from cobra_casadi.figures.runs import plot_runs
from cobra_casadi.sweep import Execution, Sweep, run_sweep
from cobra_casadi.sweep.validity import classes
from cobra_casadi.validation.metrics import compare, input_effect
from cobra_sim.run import simulate_discrete


def dynamics_at_start(scenario: Scenario) -> None:
    """Step 1: M, N and the contact force of the generated model at the scenario's start."""
    model = load_model()
    print(model.doc("tumbling_mass_matrix").splitlines()[0])  # the docstring states the order
    x0, params = scenario.initial_state(), scenario.params()
    b, db = scenario.input.b0, 0.0
    posture = model.posture(b, db, scenario.ring.mass, scenario.ring.perimeter, "arc")
    y0 = [*posture["inertia"], *posture["inertia_rate"], b, db]
    M, N = (np.array(v) for v in model.function("tumbling_mass_matrix")(x0, y0, params))
    xdot = np.linalg.solve(M, N).ravel()
    force = np.array(model.function("contact_force")(x0, y0, 0.0, params)).ravel()
    weight = scenario.ring.mass * 9.81 * math.cos(math.radians(scenario.slope.angle_deg))
    print(f"  semi-axes a = {posture['a']:.4f} m, b = {b} m; inertia {posture['inertia']} kg m²")
    print(f"  spin acceleration {xdot[5]:+.3f} rad/s², heading acceleration {xdot[4]:+.3f}")
    print(f"  contact force {force} N; the normal part against m g cos(slope) = {weight:.2f} N")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "example")
    parser.add_argument("--short", action="store_true", help="1 s runs and a 2 x 2 map (CI)")
    args = parser.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)

    # 1. the generated model
    with_input = Scenario.from_toml(REPO / "scenarios" / "paper_impulse.toml")
    if args.short:
        with_input = with_input.with_updates({"run.duration": 1.0, "input.t0": 0.5})
    without = with_input.with_updates({"input.kind": "constant", "name": "paper_no_input"})
    print("1. the generated model")
    dynamics_at_start(with_input)

    # 2. the cascade model
    cascade = {"impulse": simulate(with_input), "no input": simulate(without)}
    effect = input_effect(cascade["impulse"], cascade["no input"])
    print("2. cascade model (CVODES, rtol", with_input.run.rtol, ")")
    print(
        f"  heading at {with_input.run.duration:g} s: "
        f"{cascade['impulse']['heading_deg'][-1]:+.2f}° with the impulse, "
        f"{cascade['no input']['heading_deg'][-1]:+.2f}° without; effect "
        f"{effect['heading_effect_final_deg']:+.3f}°"
    )

    # 3. the twin of the discrete ring, against the cascade model
    twin = {
        name: simulate_discrete(sc.with_engine("twin"), progress=False)
        for name, sc in (("impulse", with_input), ("no input", without))
    }
    d = compare(twin["impulse"], cascade["impulse"])
    stats = twin["impulse"].stats
    print(
        f"3. twin ({stats['elements']} elements, rtol {stats['rtol']:g}, "
        f"{stats['wall_per_sim_s']:.2f} s wall per simulated s)"
    )
    print(
        f"  heading, twin − cascade: {d['heading_final_deg']:+.2f}° at the end, RMS "
        f"{d['heading_rms_deg']:.2f}°; speed {100 * d['speed_final_rel']:+.1f} %"
    )

    # 4. the paper's figures
    runs = [
        (f"{model}, {name}", traj.columns)
        for model, group in (("cascade", cascade), ("twin", twin))
        for name, traj in group.items()
    ]
    figures = plot_runs(runs, out)
    print(f"4. {len(figures)} figures in {out}")

    # 5. a validity map: where the cascade model agrees with the twin
    spins = [2 * math.pi, 4 * math.pi] if args.short else [2 * math.pi, 3 * math.pi, 4 * math.pi]
    slopes = [10.0, 20.0] if args.short else [10.0, 15.0, 20.0]
    sweep = Sweep.from_dict(
        {
            "name": "example_validity",
            "base": with_input.to_dict() | {"name": "example_base"},
            "model": "twin",
            "compare": True,
            "times": [with_input.run.duration / 2],
            "grid": {"slope.angle_deg": slopes, "initial.spin_rate": spins},
        }
    )
    shutil.rmtree(out / "validity", ignore_errors=True)  # this example's own map, from scratch
    result = run_sweep(sweep, out / "validity", Execution(progress=False))
    verdicts = classes(result.table, sweep.tolerance_deg)
    horizon = result.table.column("agreement_time_s").to_numpy(zero_copy_only=False)
    print(
        f"5. validity map: the models agree at {verdicts.count('agrees')} of {sweep.n_points} "
        f"points (heading within {sweep.tolerance_deg:g}°: for {np.nanmin(horizon):.2f} to "
        f"{np.nanmax(horizon):.2f} s); {out / 'validity' / 'VALIDITY.md'}"
    )
    for path in result.figures:
        print(f"  {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
