"""The ring prediction model (issue 15): the cascade model plus the contact patch's correction
identified from the twin.  It must predict the twin's response to a shape move with the twin's
sign, where the cascade model predicts the opposite, and beat the cascade model on the twin."""

import dataclasses
import json
import math

import numpy as np
import pytest

from cobra_casadi.control import HeadingOCP, MPCSettings, run_closed_loop
from cobra_casadi.control.model import z_from_x
from cobra_casadi.control.patch import (
    FREE,
    PATCH_FEATURES,
    PatchModel,
    identify,
    main,
)
from cobra_casadi.control.plants import make_plant
from cobra_casadi.scenario import Scenario

SCENARIO = "scenarios/paper_no_input.toml"
RAISE = [5.0, 5.0, -5.0, -5.0]  # b̈ (m/s²) per 50 ms: b 0.15 -> 0.20 m in 0.2 s, then held


@pytest.fixture(scope="module")
def scenario():
    return Scenario.from_toml(SCENARIO)


def _twin(scenario, inputs, dt):
    plant = make_plant("discrete", scenario.with_engine("twin"), dt, b_range=(0.10, 0.30))
    try:
        zs = [z_from_x(*plant.estimated_state())]
        for k, u in enumerate(inputs):
            plant.step(u, (k + 1) * dt)
            zs.append(z_from_x(*plant.estimated_state()))
    finally:
        plant.close()
    return np.array(zs)


def _rollout(ocp, z0, inputs):
    zs = [np.asarray(z0, dtype=float)]
    for u in inputs:
        zs.append(np.array(ocp.step(zs[-1], [u, 0.0])).ravel())
    return np.array(zs)


def test_ring_model_predicts_the_patch_s_response(scenario):
    """Raise b by 5 cm in 0.2 s at the paper's start: after 1 s the twin turns several degrees
    left of the run with b held; the cascade model turns right; the ring model turns left and
    is closer to the twin with the input and without."""
    settings = MPCSettings(compile=False, horizon=20, ring_horizon=20, mass_model="angle")
    cascade = HeadingOCP(scenario, dataclasses.replace(settings, prediction="cascade"))
    ring = HeadingOCP(scenario, dataclasses.replace(settings, prediction="ring"))
    n = 20
    moved = RAISE + [0.0] * (n - len(RAISE))
    held = [0.0] * n
    twin_moved, twin_held = _twin(scenario, moved, 0.05), _twin(scenario, held, 0.05)
    z0 = twin_moved[0]

    def effect(zm, zh):
        return math.degrees(zm[-1, 1] - zh[-1, 1])

    twin_effect = effect(twin_moved, twin_held)
    runs = {
        name: (_rollout(o, z0, moved), _rollout(o, z0, held))
        for name, o in (("cascade", cascade), ("ring", ring))
    }
    effects = {name: effect(*r) for name, r in runs.items()}
    assert twin_effect > 2.0, twin_effect
    assert effects["cascade"] < 0, effects  # the reversal the ring model exists for
    # measured: twin +4.8°, cascade −6.9°, ring +1.1°
    assert effects["ring"] > 0.15 * twin_effect, (effects, twin_effect)
    for i, twin in enumerate((twin_moved, twin_held)):
        err = {name: abs(math.degrees(r[i][-1, 1] - twin[-1, 1])) for name, r in runs.items()}
        assert err["ring"] < err["cascade"], (i, err)


def test_shipped_patch_model_states_its_fit():
    """generated/ring_patch.json: the features of the code, and a held-out fit better than the
    cascade model's."""
    model = PatchModel.load()
    assert tuple(model.features) == PATCH_FEATURES and model.K.shape == (3, len(PATCH_FEATURES))
    # the mirror symmetry: θ̈, ψ̈ on the odd features only, φ̈ on the even ones
    assert np.all(model.K[~FREE] == 0.0) and np.all(model.K[FREE] != 0.0)
    for name in ("randomised", "task"):
        rms = model.fit[name]["rms_tilt_heading_deg_spin_rad_s"]
        # heading and spin rate both better than the cascade model's on held-out runs
        assert rms["ring_held_out"][1] < 0.7 * rms["cascade_held_out"][1], (name, rms)
        assert rms["ring_held_out"][2] < 0.7 * rms["cascade_held_out"][2], (name, rms)
    assert model.identified_on["slopes_deg"] == [15.0]
    assert model.identified_on["engine"] == "twin"
    assert model.identified_on["randomised"]["runs"] >= 50


def test_patch_model_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="make identify"):
        PatchModel.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"coefficients": [[0.0]], "features": ["x"]}))
    with pytest.raises(ValueError, match="features"):
        PatchModel.load(bad)
    with pytest.raises(ValueError, match="prediction"):
        MPCSettings(prediction="twin")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--runs", "5"], "--runs = 5 must be >= 10"),
        (["--task-runs", "2"], "--task-runs = 2 must be >= 5"),
        (["--slopes", "10", "95"], "--slopes 95.0 must be in (0, 90) deg"),
        (["--slopes", "0"], "--slopes 0.0 must be in (0, 90) deg"),
    ],
)
def test_identify_rejects_bad_input_before_any_run(tmp_path, capsys, args, message):
    """`make identify`'s entry point: exit status 2, the value and its bound named, no file."""
    out = tmp_path / "patch.json"
    assert main([SCENARIO, "--out", str(out), "--quiet", *args]) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_discrete_plant_defaults_to_the_ring_model(scenario):
    """The loop steers a discrete ring on the ring model unless told otherwise."""
    sc = scenario.with_engine("twin")
    res = run_closed_loop(
        sc,
        "hold",
        plant="discrete",
        settings=MPCSettings(compile=False, horizon=20, ring_horizon=20),
        duration=0.1,
        progress=False,
    )
    assert res.summary["prediction"] == "ring"
    res = run_closed_loop(
        scenario,
        "hold",
        settings=MPCSettings(compile=False, horizon=20, ring_horizon=20),
        duration=0.1,
        progress=False,
    )
    assert res.summary["prediction"] == "cascade"


@pytest.mark.slow
def test_identification_beats_the_cascade_model_on_held_out_runs(scenario, tmp_path):
    """A small identification (10 randomised twin runs of 1 s, 5 from the start of 2 s) already
    predicts held-out runs better than the cascade model, in heading and in spin rate."""
    model = identify(
        scenario,
        MPCSettings(),
        n_runs=10,
        duration=1.0,
        n_task_runs=5,
        task_duration=2.0,
        task_horizon_steps=20,
        progress=False,
    )
    for name in ("randomised", "task"):
        rms = model.fit[name]["rms_tilt_heading_deg_spin_rad_s"]
        assert rms["ring_train"][1] < rms["cascade_train"][1], (name, rms)
        assert rms["ring_held_out"][1] < rms["cascade_held_out"][1], (name, rms)
        # the spin rate too: the cascade model's spin runs ~20 % fast against the twin's
        assert rms["ring_held_out"][2] < 0.5 * rms["cascade_held_out"][2], (name, rms)
    model.save(tmp_path / "p.json")
    again = PatchModel.load(tmp_path / "p.json")
    assert np.array_equal(again.K, model.K)


@pytest.mark.slow
def test_robustness_perturbs_the_plant_only(scenario):
    """The robustness table's controller knows the nominal ring: its N_min (from the model's
    mass) is the nominal one in every row; noise and mass change the closed loop."""
    from cobra_casadi.control.robustness import CASES, robustness_table, run_robustness

    sc = scenario.with_updates({"mpc.ring_horizon": 20, "mpc.compile": False})
    cases = [c for c in CASES if c[0] in ("nominal", "mass +20 %", "noise 0.5° / 0.05 rad/s")]
    rows = run_robustness(sc, ("hold",), duration=2.2, progress=False, cases=cases)
    assert [r["case"] for r in rows] == [c[0] for c in cases]
    nominal_n_min = 0.2 * 6.0 * 9.81 * math.cos(math.radians(15.0))
    assert all(r["n_min_N"] == pytest.approx(nominal_n_min) for r in rows)
    rms = [r["rms_heading_error_after_2s_deg"] for r in rows]
    assert rows[0]["ratio_to_nominal"] == 1.0 and len(set(rms)) == 3
    assert all(not r["fell"] for r in rows)
    assert len(robustness_table(rows)) == 2 + len(rows)


@pytest.mark.slow
def test_the_ring_model_steers_the_twin_to_the_step_goal(scenario):
    """Issue 15's hardest nominal goal, on the goals' task (the heading counts from 2 s on):
    step:-10 on the twin, 6 s from the paper's start, RMS after 2 s within 1.5 x the cascade
    plant's closed loop, N >= N_min and no lost contact; the same controller tracking from the
    start does worse than the uncontrolled ring (measured 3.01 against 2.55 deg), which is
    what the task's window is for."""
    from cobra_casadi.control import goal_task

    task = goal_task(scenario).with_updates({"mpc.compile": False})
    ring = run_closed_loop(
        task.with_engine("twin"), "step:-10", "discrete", duration=6.0, progress=False
    )
    cascade = run_closed_loop(task, "step:-10", duration=6.0, progress=False, uncontrolled=False)
    r, c = ring.summary, cascade.summary
    # measured (compiled): ring 0.52 deg, uncontrolled 2.55 deg, cascade 0.86 deg
    assert r["rms_heading_error_after_2s_deg"] <= 1.5 * c["rms_heading_error_after_2s_deg"]
    assert (
        r["rms_heading_error_after_2s_deg"]
        < 0.5 * r["uncontrolled"]["rms_heading_error_after_2s_deg"]
    )
    assert r["min_normal_force_N"] >= r["n_min_N"] and r["sustained_lift_off_s"] is None
    assert r["track_from_s"] == 2.0 and r["solver_failures"] == 0
