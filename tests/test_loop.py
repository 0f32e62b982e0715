"""The closed loop (control/loop, plants): hold, solver failures, references, the discrete
plants, the uncontrolled run and the seeded sensor noise."""

import json
import math

import numpy as np
import pytest
from paper import FAST, SHORT

from cobra_build import REPO
from cobra_casadi.control import (
    Controller,
    HeadingOCP,
    MPCSettings,
    SolveResult,
    SolverStatus,
    parse_reference,
)
from cobra_casadi.experiments import run_closed_loop
from cobra_casadi.output import read_csv
from cobra_casadi.scenario import Scenario


@pytest.fixture(scope="module")
def hold_runs(scenario):
    s = MPCSettings().updated(FAST)
    controlled = run_closed_loop(scenario, "hold", settings=s, duration=2.0, progress=False)
    from cobra_casadi.simulate import simulate

    free = simulate(scenario.with_updates({"run.duration": 2.0}))
    return controlled, free


def test_hold_reduces_heading_error(hold_runs):
    controlled, free = hold_runs
    t, h = free.t, free["heading_deg"]
    rms_free = float(np.sqrt(np.mean(h[t >= 1.0] ** 2)))
    rms_ctrl = controlled.summary["rms_heading_error_deg"]
    # measured 6.94 against 8.76 deg (0.79): in the first 2 s the ring can barely turn left
    # (reachable at 1 s: [-15.4, -0.4] deg, test_reachability_...), so the controller buys
    # ~20 %; 0.85 leaves 7 % of margin and still fails a cost of the wrong sign (> 1)
    assert rms_ctrl < 0.85 * rms_free, (rms_ctrl, rms_free)
    assert controlled.summary["uncontrolled"]["rms_heading_error_deg"] == pytest.approx(
        rms_free, rel=1e-6
    )  # the uncontrolled run beside it is the no-input simulation
    c = controlled.columns
    for name in (
        "heading_ref_deg",
        "u",
        "solve_ms",
        "solver_status",
        "heading_deg",
        "normal_force",
        "b",
        "a",
    ):
        assert name in c and len(c[name]) == len(c["t"])
    assert np.all(np.abs(controlled.steps["u"]) <= controlled.settings.limits.ddb_max + 1e-9)
    assert controlled.summary["solve_ms"]["steps"] == 40


def test_solver_failure_is_survived(scenario):
    s = MPCSettings().updated(SHORT)
    ocp = HeadingOCP(scenario, s)
    ctrl = Controller(ocp)
    real = ctrl.solver.solve
    calls = {"n": 0}

    def flaky(w, p):
        calls["n"] += 1
        if calls["n"] in (5, 6):
            raise RuntimeError("injected solver failure")
        if calls["n"] == 9:
            return SolveResult(w, SolverStatus.FAILED, "injected:nan")
        return real(w, p)

    ctrl.solver.solve = flaky
    res = run_closed_loop(
        scenario, "hold", settings=s, duration=0.8, progress=False, controller=ctrl
    )
    st = res.summary
    # exactly the three injected: two raised, one returned failed; every real solve succeeds
    assert st["solver_failures"] == 3
    assert st["solver_status_counts"].get("error:RuntimeError") == 2
    assert st["solver_status_counts"].get("injected:nan") == 1
    assert len(res.steps["u"]) == 16 and np.all(np.isfinite(res.steps["u"]))
    assert np.any(res.steps["status"][9:] == "ok")  # recovered after the injected failures


def test_references(tmp_path):
    assert parse_reference("hold")(3.0) == 0.0
    r = parse_reference("step:+10")
    assert r(0.99) == 0.0 and r(1.0) == 10.0
    assert parse_reference("step:-10@2")(1.5) == 0.0
    f = tmp_path / "ref.csv"
    f.write_text("t,heading_deg\n0,0\n2,10\n")
    assert parse_reference(str(f))(1.0) == pytest.approx(5.0)
    for bad in ("step:ten", "circle", str(tmp_path / "missing.csv")):
        with pytest.raises(ValueError):
            parse_reference(bad)
    f.write_text("t,heading_deg\n1,0\n0,10\n")
    with pytest.raises(ValueError, match="increase"):
        parse_reference(str(f))


@pytest.mark.pybullet
@pytest.mark.slow
def test_discrete_plant_loop_steers_the_pybullet_ring(scenario):
    """The controller on a coarse PyBullet ring (24 elements, 1 ms): it steers, against the same
    ring uncontrolled beside it."""
    sc = scenario.with_updates({"discrete.elements": 24, "discrete.time_step": 1 / 1000})
    res = run_closed_loop(
        sc,
        "hold",
        plant="discrete",
        settings=MPCSettings().updated(SHORT),
        duration=1.0,
        progress=False,
    )
    c = res.columns
    assert c["t"][-1] == pytest.approx(1.0)
    assert "lift_off" in c and "contacts" in c
    assert np.all(np.isfinite(res.steps["u"]))
    assert res.summary["solve_ms"]["steps"] == 20 and res.summary["solver_failures"] == 0
    s = res.summary
    # measured 5.72 against 12.15 deg uncontrolled (0.47); 0.7 leaves a third of margin and
    # fails a controller that does not steer (1) or steers the wrong way (> 1)
    rms, free = s["rms_heading_error_deg"], s["uncontrolled"]["rms_heading_error_deg"]
    assert rms < 0.7 * free, (rms, free)
    assert s["plant"] == "discrete" and s["uncontrolled"]["final_heading_deg"] < -5.0


@pytest.mark.slow
def test_the_twin_is_a_discrete_plant_too(tmp_path):
    """`cobra mpc --plant discrete --engine twin`: the controller steers the engine-free twin."""
    from cobra_casadi.cli import main as cli_main

    toml = tmp_path / "s.toml"
    toml.write_text(
        (REPO / "scenarios" / "paper_impulse.toml").read_text()
        + "\n[mpc]\nhorizon = 40\n[mpc.solver]\ncompile = false\n"
    )
    out = tmp_path / "out"
    assert (
        cli_main(
            [
                "mpc",
                str(toml),
                "--plant",
                "discrete",
                "--engine",
                "twin",
                "--reference",
                "hold",
                "--duration",
                "0.5",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    cols = read_csv(out / "trajectory.csv")
    assert cols["t"][-1] == pytest.approx(0.5) and np.all(cols["contacts"] >= 1)
    assert np.all(cols["tracking_error_mm"] == 0)  # the twin's radii are exact
    # the uncontrolled ring beside it, in the summary and the animation: the twin's own run with
    # b held (the loop restarts CVODES every output, so they agree to its tolerance: measured
    # 6e-4 deg at rtol 1e-5)
    from cobra_sim.run import simulate_discrete

    summary = json.loads((out / "summary.json").read_text())
    held = Scenario.from_toml(toml).with_updates(
        {"discrete.engine": "twin", "run.duration": 0.5, "input.kind": "constant"}
    )
    free = simulate_discrete(held, progress=False)["heading_deg"][-1]
    assert summary["prediction"] == "ring"
    assert summary["uncontrolled"]["final_heading_deg"] == pytest.approx(free, abs=5e-3)
    # the controller already holds the heading nearer 0 than the free ring (measured -2.30
    # against -4.41 deg at 0.5 s: 0.52)
    assert summary["final_heading_deg"] == pytest.approx(cols["heading_deg"][-1], abs=1e-9)
    assert abs(summary["final_heading_deg"]) < 0.7 * abs(free)
    assert (out / "steered.gif").stat().st_size > 10_000


def test_uncontrolled_run_is_the_no_input_simulation(scenario):
    """run_uncontrolled on the cascade plant is the CVODES simulation with b held (the paper's
    no-input run), sampled the same way."""
    from cobra_casadi.experiments.loop import run_uncontrolled
    from cobra_casadi.simulate import simulate

    summary, cols = run_uncontrolled(scenario, "cascade", "hold", 1.0, 0.05)
    ref = simulate(scenario.with_updates({"run.duration": 1.0}))
    assert cols["t"][-1] == pytest.approx(1.0)
    assert cols["heading_deg"][-1] == pytest.approx(ref.columns["heading_deg"][-1], abs=1e-5)
    assert summary["final_heading_deg"] == cols["heading_deg"][-1]
    t = cols["t"]
    assert summary["rms_heading_error_deg"] == pytest.approx(
        math.sqrt(np.mean(cols["heading_deg"][t >= 1.0] ** 2))
    )


def test_measurement_noise_is_seeded(scenario):
    """Noise on the hub's pose and rates changes what the controller sees, reproducibly."""
    noisy = {"sensor.noise_pose_deg": 0.5, "sensor.noise_rate": 0.05}
    ocp = HeadingOCP(scenario, MPCSettings().updated(SHORT))  # the noise is the plant's sensor's
    runs = [
        run_closed_loop(
            scenario.with_updates({**noisy, "sensor.noise_seed": seed}),
            "hold",
            settings=MPCSettings().updated(SHORT),
            duration=0.2,
            progress=False,
            uncontrolled=False,
            controller=Controller(ocp),
        )
        for seed in (1, 1, 2)
    ]
    clean = run_closed_loop(
        scenario,
        "hold",
        settings=MPCSettings().updated(SHORT),
        duration=0.2,
        progress=False,
        uncontrolled=False,
        controller=Controller(ocp),
    )
    assert np.array_equal(runs[0].steps["u"], runs[1].steps["u"])
    assert not np.array_equal(runs[0].steps["u"], runs[2].steps["u"])
    assert not np.array_equal(runs[0].steps["u"], clean.steps["u"])
