"""The ring prediction model (issue 15): the cascade model plus the contact patch's correction
identified from the twin.  It must predict the twin's response to a shape move with the twin's
sign, where the cascade model predicts the opposite, and beat the cascade model on the twin."""

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from test_plancheck import PLAN_CHECK_AT_S, assert_plans_follow_the_twin

from cobra_build import generated_dir
from cobra_casadi.cli import main as cli_main
from cobra_casadi.control import HeadingOCP, MPCSettings
from cobra_casadi.control.model import z_from_x
from cobra_casadi.control.patch import (
    FREE,
    PATCH_FEATURES,
    SLOPE_OFFSETS_DEG,
    RingPatch,
    patch_correction,
)
from cobra_casadi.control.plants import make_plant
from cobra_casadi.experiments import run_closed_loop
from cobra_casadi.identification import identify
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


def test_each_prediction_model_weighs_its_cost_by_its_defaults_unless_set(scenario):
    """ḃ's residual is √w ḃ with w = cost.w_db, b̈'s with cost.w_ddb, the tilt rate's with
    cost.w_tilt_rate, the last node's heading error with w_heading + cost.w_terminal, the safety
    filter's jerk bound limits.jerk_max: unset, each prediction model's own default (the
    cascade model's and the ring model's differ), set, the value set, whichever model
    predicts."""
    from cobra_casadi.control.predictions import PREDICTION_MODELS

    base = MPCSettings().updated(
        {"solver.compile": False, "horizon": 20, "model.mass_model": "angle"}
    )
    chosen = {
        "cost.w_db": 4e-3,
        "cost.w_ddb": 3e-4,
        "cost.w_terminal": 70.0,
        "cost.w_tilt_rate": 5e-3,
        "limits.jerk_max": 60.0,
    }
    z = np.array([math.pi / 2, math.pi, 0.3, 0.0, 6.0, 0.2, 0.5])
    cascade, ring = PREDICTION_MODELS["cascade"], PREDICTION_MODELS["ring"]
    assert all(cascade.value(k) != ring.value(k) for k in chosen)
    for prediction in ("cascade", "ring"):
        for settings, weights in (
            (base, {k: PREDICTION_MODELS[prediction].value(k) for k in chosen}),
            (base.updated(chosen), chosen),
        ):
            ocp = HeadingOCP(scenario, settings.updated({"prediction": prediction}))
            w = {k.split(".")[1]: v for k, v in weights.items()}
            r = np.array(ocp.residual(z, [2.0, 0.0], 0.0, 1.0)).ravel()
            assert r[1] == pytest.approx(math.sqrt(w["w_db"]) * 0.5, rel=1e-12)
            assert r[2] == pytest.approx(math.sqrt(w["w_tilt_rate"]) * 0.3, rel=1e-12)
            assert r[3] == pytest.approx(math.sqrt(w["w_ddb"]) * 2.0, rel=1e-12)
            assert r[0] == pytest.approx(0.0, abs=1e-12)  # on the reference: the heading's row
            r_end = float(ocp.terminal(z, -0.1, 1.0))
            assert r_end == pytest.approx(math.sqrt(1.0 + w["w_terminal"]) * 0.1, rel=1e-12)
            assert ocp.safety.jerk_step == pytest.approx(w["jerk_max"] * ocp.dt, rel=1e-12)
            assert ocp.settings.prediction == prediction
    with pytest.raises(ValueError, match="mpc.cost.w_db = -1.0 must be >= 0"):
        base.updated({"cost.w_db": -1.0})


def test_ring_model_predicts_the_patch_s_response(scenario):
    """Raise b by 5 cm in 0.2 s at the paper's start: after 1 s the twin turns several degrees
    left of the run with b held; the cascade model turns right; the ring model turns left and
    is closer to the twin with the input and without."""
    settings = MPCSettings().updated(
        {"solver.compile": False, "horizon": 20, "model.mass_model": "angle"}
    )
    cascade = HeadingOCP(scenario, settings.updated({"prediction": "cascade"}))
    ring = HeadingOCP(scenario, settings.updated({"prediction": "ring"}))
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
    # measured: twin +4.78°, cascade −6.9°, ring +4.97°: the ring model has the twin's sign and
    # size; 30 % is the patch model's goal for the input's effect (issue 36)
    assert effects["ring"] == pytest.approx(twin_effect, rel=0.3), (effects, twin_effect)
    for i, twin in enumerate((twin_moved, twin_held)):
        err = {name: abs(math.degrees(r[i][-1, 1] - twin[-1, 1])) for name, r in runs.items()}
        assert err["ring"] < err["cascade"], (i, err)


def test_shipped_patch_model_states_its_fit(scenario):
    """generated/ring_patch.json: one model per slope (the scenario's and 5° either side), the
    features of the code, and held-out fits better than the cascade model's, on the closed
    loops better than the first fit that steered them."""
    patch = RingPatch.load()
    nominal = scenario.slope.angle_deg
    assert patch.slopes_deg == [nominal + v for v in SLOPE_OFFSETS_DEG] == [10.0, 15.0, 20.0]
    for model in patch.models:
        assert tuple(model.features) == PATCH_FEATURES
        assert model.K.shape == (3, len(PATCH_FEATURES))
        # the mirror symmetry: θ̈, ψ̈ on the odd features only, φ̈ on the even ones
        assert np.all(model.K[~FREE] == 0.0) and np.all(model.K[FREE] != 0.0)
        # tilt, heading and spin rate better than the cascade model's on held-out runs, on
        # every slope (ring / cascade, worst of the three slopes and two sets: tilt 0.47,
        # heading 0.74 (10°, randomised: the slower ring's patch is harder to fit), spin 0.38)
        for name in ("randomised", "task"):
            rms = model.fit[name]["rms_tilt_heading_deg_spin_rad_s"]
            ratio = np.array(rms["ring_held_out"]) / np.array(rms["cascade_held_out"])
            assert np.all(ratio < [0.55, 0.8, 0.45]), (model.slope_deg, name, ratio)
        # over 3 s of the controller's own closed loops the first fit (the open-loop sets alone)
        # predicts the heading no better than the cascade model (measured at 15°: 3.04 against
        # 3.00°); the refit on all three sets by more than half
        rms = model.fit["closed"]["rms_tilt_heading_deg_spin_rad_s"]
        assert rms["ring_held_out"][1] < 0.5 * rms["first_fit_held_out"][1], rms
        assert rms["ring_held_out"][1] < 0.5 * rms["cascade_held_out"][1], rms
        assert model.identified_on["closed"]["runs"] >= 16
        assert model.identified_on["scenario"]["slope"]["angle_deg"] == model.slope_deg
        assert model.identified_on["engine"] == "twin"
        assert model.identified_on["randomised"]["runs"] >= 50
    # the same runs' seeds on every slope
    assert len({json.dumps(m.identified_on["randomised"]) for m in patch.models}) == 1


def test_the_shipped_patch_file_is_stamped_with_what_it_was_fitted_from(tmp_path, monkeypatch):
    """generated/ring_patch.json carries the stamp of the twin's sources, the contact law's
    defaults, the generated model and the identification's constants it was fitted from: the
    shipped file's is today's (load() refuses any other, naming `make identify`), its runs are
    `make identify`'s on today's scenario, and the stamp moves with each of its inputs."""
    import cobra_sim.twin
    from cobra_casadi.control import patch as patch_module

    path = generated_dir() / "ring_patch.json"
    data = json.loads(path.read_text())
    now = patch_module.identification_stamp()
    assert data["stamp"] == now, "generated/ring_patch.json is stale: run `make identify`"
    # the runs: make identify's defaults on the scenario it starts from, at each slope.  The
    # controller that steered the closed set is recorded but not compared: it chooses where
    # the data lie, not what the twin does there (its later defaults added fields only)
    default = Scenario.from_toml(SCENARIO)
    for m in RingPatch.load().models:
        on = m.identified_on
        want = default.with_updates({"slope.angle_deg": m.slope_deg}).to_dict()
        # (nor the hub's sensor noise and the report windows, tables added after the fit)
        skip = ("mpc", "sensor", "report")
        assert {k: v for k, v in on["scenario"].items() if k not in skip} == {
            k: v for k, v in want.items() if k not in skip
        }
        assert (on["randomised"]["runs"], on["task"]["runs"], on["closed"]["runs"]) == (60, 24, 16)
    # a file with another stamp is an error that names the remedy
    stale = tmp_path / "ring_patch.json"
    stale.write_text(json.dumps({**data, "stamp": "0" * 64}))
    with pytest.raises(ValueError, match=r"is stale.*run `make identify`"):
        RingPatch.load(stale)
    stale.write_text(json.dumps({"models": data["models"]}))  # no stamp at all
    with pytest.raises(ValueError, match="is stale"):
        RingPatch.load(stale)
    # the stamp moves with the twin's source and with an identification constant
    twin = tmp_path / "twin.py"
    twin.write_text(Path(cobra_sim.twin.__file__).read_text() + "\n# edited\n")
    monkeypatch.setattr(cobra_sim.twin, "__file__", str(twin))
    assert patch_module.identification_stamp() != now
    monkeypatch.undo()
    monkeypatch.setattr(patch_module, "SLOPE_OFFSETS_DEG", (-4.0, 0.0, 5.0))
    assert patch_module.identification_stamp() != now
    # and save() writes today's stamp
    monkeypatch.undo()
    RingPatch.load().save(tmp_path / "saved.json")
    assert json.loads((tmp_path / "saved.json").read_text())["stamp"] == now


def test_the_stamp_hashes_identify_s_own_defaults():
    """The stamp reads identify's defaults from control.patch (the controller never imports the
    identification): they are identify's signature's, so that a changed default moves it."""
    import inspect

    from cobra_casadi.control.patch import IDENTIFY_DEFAULTS

    signature = inspect.signature(identify).parameters.items()
    defaults = {
        name: p.default
        for name, p in signature
        if p.default is not inspect.Parameter.empty and name not in ("progress", "saved_runs")
    }
    assert defaults == IDENTIFY_DEFAULTS


@pytest.mark.slow
@pytest.mark.compiler
def test_the_shipped_fit_is_what_its_coefficients_give():
    """The scenario's slope's model: its 12 held-out randomised runs made again on the twin
    from their seeds and rolled out with the file's K and with K = 0 give the held-out RMS the
    file states (measured: the same to the bit), so neither a coefficient nor the twin nor the
    cascade model can change without this test failing."""
    from cobra_casadi.identification import held_out_rms

    model = next(m for m in RingPatch.load().models if m.slope_deg == 15.0)
    from cobra_casadi.control.flat_schema import translate_flat

    # (the record holds the flat [mpc] table of its time)
    scenario = Scenario.from_dict(translate_flat(model.identified_on["scenario"]))
    got = held_out_rms(scenario, model, "randomised")
    stated = model.fit["randomised"]["rms_tilt_heading_deg_spin_rad_s"]
    for key, value in got.items():
        # a little room for another CPU's libm; a coefficient changed by 1 % moves them more
        np.testing.assert_allclose(value, stated[key], rtol=1e-6, err_msg=key)


def test_the_patch_interpolates_in_the_slope(scenario):
    """At a model's own slope the correction is that model's K exactly, halfway between two it
    is their mean, beyond the ends the nearest model's; the slope estimator's symbolic slope
    gives the same numbers as the numeric one."""
    patch = RingPatch.load()
    ocp = HeadingOCP(
        scenario,
        MPCSettings().updated(
            {"solver.compile": False, "prediction": "ring", "model.mass_model": "angle"}
        ),
    )
    z = np.array([math.pi / 2 + 0.05, math.pi + 0.1, -0.2, 0.4, 8.0, 0.22, 0.3])
    u = np.array([2.0, 0.0])
    params = ocp.params
    zs, us, a = ca.SX.sym("z", 7), ca.SX.sym("u", 2), ca.SX.sym("a")

    def at(slope_deg, symbolic=False):
        p = ca.vertcat(*params[:3], a) if symbolic else [*params[:3], math.radians(slope_deg)]
        f = ca.Function("c", [zs, us, a], [patch.correction(ocp, zs, us, p)])
        return np.array(f(z, u, math.radians(slope_deg))).ravel()

    def one(model, slope_deg):
        p = [*params[:3], math.radians(slope_deg)]
        f = ca.Function("c", [zs, us], [patch_correction(ocp, zs, us, model.K, p)])
        return np.array(f(z, u)).ravel()

    m10, m15, m20 = patch.models
    assert np.array_equal(at(15.0), one(m15, 15.0))  # exactly: the shipped fit's K
    assert np.allclose(at(12.5), 0.5 * (one(m10, 12.5) + one(m15, 12.5)), rtol=1e-12, atol=1e-12)
    assert np.allclose(at(17.0), 0.6 * one(m15, 17.0) + 0.4 * one(m20, 17.0), atol=1e-12)
    assert np.array_equal(at(6.0), one(m10, 6.0)) and np.array_equal(at(25.0), one(m20, 25.0))
    for slope in (6.0, 10.0, 12.5, 15.0, 17.0, 25.0):
        assert np.allclose(at(slope, symbolic=True), at(slope), rtol=1e-12, atol=1e-12)
    w = patch.weights(math.radians(13.0))
    assert sum(w) == pytest.approx(1.0) and w[2] == 0.0
    # the slope estimator's Jacobian: between two models the weights move by ±1/h per radian,
    # at a model's own slope (where the read slope starts) by the mean of the two sides, and
    # their derivatives always sum to 0
    dw = ca.Function("dw", [a], [ca.jacobian(ca.vertcat(*patch.weights(a)), a)])
    h = math.radians(5.0)
    for slope, expected in (
        (12.5, [-1, 1, 0]),
        (17.0, [0, -1, 1]),
        (10.0, [-0.5, 0.5, 0]),
        (15.0, [-0.5, 0, 0.5]),
        (20.0, [0, -0.5, 0.5]),
        (6.0, [0, 0, 0]),
    ):
        got = np.array(dw(math.radians(slope))).ravel() * h
        assert np.allclose(got, expected, atol=1e-9), (slope, got)
    # the models differ where the slope matters: the rolling resistance (φ̈ row) at 10° and 15°
    assert abs(one(m10, 15.0)[4] - one(m15, 15.0)[4]) > 0.05


def test_the_slope_s_own_model_predicts_a_gentler_slope_better(scenario):
    """On a 10° slope, from the paper's start with random shape moves (seeds the fit never saw),
    over 2 s windows: the 10° model predicts the twin's tilt, heading and spin rate better than
    the 15° one would (these two runs of 4 s: heading 2.56 against 3.93°, spin 0.27 against
    0.43 rad/s; the cascade model 7.53°, 2.10 rad/s; the first fits alone 2.04 against 4.54°)."""
    from cobra_casadi.control import patch as P
    from cobra_casadi.identification import fit, runs

    gentle = scenario.with_updates({"slope.angle_deg": 10.0})
    settings = MPCSettings().updated(
        {
            "solver.compile": False,
            "prediction": "cascade",
            "model.mass_model": "angle",
            "limits.b_min_frac": P.IDENT_BAND_FRAC[0],
            "limits.b_max_frac": P.IDENT_BAND_FRAC[1],
            "limits.db_max": P.IDENT_DB_MAX,
            "limits.ddb_max": P.IDENT_DDB_MAX,
        }
    )
    ocp = HeadingOCP(gentle, settings)
    made = runs.twin_runs(gentle, settings, 2, 4.0, 8000, False, False, (0.2, 0.8), 4)
    residual, _, _ = fit._residual_function(ocp, made, 40, 10)
    S = fit._free_to_K()
    patch = RingPatch.load()
    rms = {}
    for model in patch.models:
        k = np.linalg.lstsq(S, model.K.T.ravel(), rcond=None)[0]  # K's free entries
        rms[model.slope_deg] = fit._rms(residual(k))
    rms["cascade"] = fit._rms(residual(np.zeros(S.shape[1])))
    assert all(a < b for a, b in zip(rms[10.0], rms[15.0])), rms
    assert rms[15.0][1] < rms["cascade"][1], rms


def test_patch_model_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="make identify"):
        RingPatch.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    model = {"coefficients": [[0.0]], "features": ["x"], "identified_on": {"slope_deg": 15.0}}
    bad.write_text(json.dumps({"models": [model]}))
    with pytest.raises(ValueError, match="features"):
        RingPatch.load(bad)
    bad.write_text(json.dumps({"coefficients": [[0.0]], "features": ["x"]}))
    with pytest.raises(ValueError, match="'models'"):
        RingPatch.load(bad)
    shipped = json.loads((generated_dir() / "ring_patch.json").read_text())
    bad.write_text(json.dumps({"models": shipped["models"][::-1]}))
    with pytest.raises(ValueError, match="must increase"):
        RingPatch.load(bad)
    with pytest.raises(ValueError, match="prediction"):
        MPCSettings().updated({"prediction": "twin"})


@pytest.mark.parametrize(
    "args, message",
    [
        (["--runs", "5"], "--runs = 5 must be >= 10"),
        (["--task-runs", "2"], "--task-runs = 2 must be >= 5"),
        (["--closed-runs", "3"], "--closed-runs = 3 must be 0 or >= 5"),
        (["--slopes", "10", "95"], "--slopes 95.0 must be in (0, 90) deg"),
        (["--slopes", "0"], "--slopes 0.0 must be in (0, 90) deg"),
    ],
)
def test_identify_rejects_bad_input_before_any_run(tmp_path, capsys, args, message):
    """`cobra identify` (make identify): exit status 2, the value and its bound named, no file."""
    out = tmp_path / "patch.json"
    assert cli_main(["identify", SCENARIO, "--out", str(out), "--quiet", *args]) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_identify_names_a_default_slope_out_of_range(tmp_path, capsys):
    """On a 3° scenario the default slopes (3° and 5° either side) include -2°: exit status 2,
    naming where the value came from, no file."""
    from pathlib import Path

    toml = tmp_path / "gentle.toml"
    toml.write_text(Path(SCENARIO).read_text().replace("angle_deg = 15.0", "angle_deg = 3.0"))
    out = tmp_path / "patch.json"
    assert cli_main(["identify", str(toml), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "the default slopes (the scenario's 3 deg" in err and "-2.0 must be in (0, 90)" in err
    assert not out.exists()


def test_discrete_plant_defaults_to_the_ring_model(scenario):
    """The loop steers a discrete ring on the ring model unless told otherwise."""
    sc = scenario.with_engine("twin")
    res = run_closed_loop(
        sc,
        "hold",
        plant="discrete",
        settings=MPCSettings().updated({"solver.compile": False, "horizon": 20}),
        duration=0.1,
        progress=False,
    )
    assert res.summary["prediction"] == "ring"
    res = run_closed_loop(
        scenario,
        "hold",
        settings=MPCSettings().updated({"solver.compile": False, "horizon": 20}),
        duration=0.1,
        progress=False,
    )
    assert res.summary["prediction"] == "cascade"


@pytest.mark.slow
def test_identification_beats_the_cascade_model_on_held_out_runs(scenario, tmp_path):
    """A small identification (6 randomised twin runs of 1 s, 3 from the start of 2 s, then 3
    closed loops of 2 s steered on that first fit; one run of each set held out) already
    predicts held-out runs better than the cascade model, in heading and in spin rate; on the
    closed loops' held-out windows the refit predicts the heading better than the first fit
    that steered them (the closed loops' controller uncompiled: no compiler run for a K fitted
    moments before)."""
    model = identify(
        scenario,
        MPCSettings().updated({"solver.compile": False}),
        n_runs=6,
        duration=1.0,
        n_task_runs=3,
        task_duration=2.0,
        task_horizon_steps=20,
        n_closed_runs=3,
        closed_horizon_steps=20,
        progress=False,
    )
    closed = model.fit["closed"]["rms_tilt_heading_deg_spin_rad_s"]
    assert closed["ring_held_out"][1] < closed["first_fit_held_out"][1], closed
    assert model.identified_on["closed"]["runs"] == 3
    for name in ("randomised", "task", "closed"):
        rms = model.fit[name]["rms_tilt_heading_deg_spin_rad_s"]
        assert rms["ring_train"][1] < rms["cascade_train"][1], (name, rms)
        assert rms["ring_held_out"][1] < rms["cascade_held_out"][1], (name, rms)
        # the spin rate too: the cascade model's spin runs ~20 % fast against the twin's
        assert rms["ring_held_out"][2] < 0.5 * rms["cascade_held_out"][2], (name, rms)
    assert model.slope_deg == 15.0
    RingPatch([model]).save(tmp_path / "p.json")
    again = RingPatch.load(tmp_path / "p.json")
    assert again.slopes_deg == [15.0] and np.array_equal(again.models[0].K, model.K)


@pytest.mark.slow
def test_robustness_perturbs_the_plant_only(scenario):
    """The robustness table's controller knows the nominal ring: its N_min (from the model's
    mass) is the nominal one in every row; noise and mass change the closed loop."""
    from cobra_casadi.experiments.robustness import CASES, robustness_table, run_robustness

    sc = scenario.with_updates({"mpc.horizon": 20, "mpc.solver.compile": False})
    cases = [c for c in CASES if c[0] in ("nominal", "mass +20 %", "noise 0.5° / 0.05 rad/s")]
    rows = run_robustness(sc, ("hold",), duration=2.2, progress=False, cases=cases)
    assert [r["case"] for r in rows] == [c[0] for c in cases]
    nominal_n_min = 0.2 * 6.0 * 9.81 * math.cos(math.radians(15.0))
    assert all(r["n_min_N"] == pytest.approx(nominal_n_min) for r in rows)
    nominal, heavy, noisy = rows
    assert nominal["ratio_to_nominal"] == 1.0 and all(not r["fell"] for r in rows)
    assert all(r["ratio_to_nominal"] <= 2.0 for r in rows)  # the robustness goal
    # the heavier plant: the same motion presses 20 % harder (measured 28.15 against 23.39 N,
    # 1.204: the ground's k and c are not scaled with the mass)
    assert heavy["min_normal_force_N"] == pytest.approx(
        1.2 * nominal["min_normal_force_N"], rel=0.03
    )
    assert heavy["rms_heading_error_after_2s_deg"] != nominal["rms_heading_error_after_2s_deg"]
    # the noisy run: the same plant (N within 2 %: measured 23.56 N), but the slope the
    # controller reads is off by the noise (measured 15.05°; σ = 0.5°)
    assert noisy["min_normal_force_N"] == pytest.approx(nominal["min_normal_force_N"], rel=0.02)
    assert nominal["slope_estimate_final_deg"] == 15.0
    assert 0.0 < abs(noisy["slope_estimate_final_deg"] - 15.0) < 0.5
    assert len(robustness_table(rows)) == 2 + len(rows)


@pytest.mark.slow
def test_the_ring_model_steers_the_twin_to_the_step_goal_and_bounds_its_jerk(scenario):
    """Issue 15's hardest nominal goal, on the goals' task (the heading counts from 2 s on):
    step:-10 on the twin, 6 s from the paper's start, RMS after 2 s within 1.5 x the cascade
    plant's closed loop, N >= N_min and no lost contact; the same controller tracking from the
    start does worse than the uncontrolled ring (measured 3.01 against 2.55 deg), which is
    what the task's window is for.

    Then, on the same OCP (its NLP is built once), the robustness row whose plans drove the
    twin's N lowest: step:+10 on a 20° slope under the nominal controller.  Without the jerk
    bound (limits.jerk_max 0) its b̈ ran bang-bang near the band's top from 1 to 3 s and the
    10 ms-mean N fell to 7.6 N at 2.6 s (N_min 11.4 N; 6 s, compiled, 2026-12-24); with the
    default bound every applied b̈ is within 5 m/s² of the last and N stays above N_min (13.4 N
    at 2.9 s)."""
    from cobra_casadi.control import Controller, goal_task
    from cobra_casadi.experiments.plancheck import plan_check
    from cobra_casadi.experiments.robustness import _plant_scenario

    task = goal_task(scenario).with_updates({"mpc.solver.compile": False})
    nominal = task.with_engine("twin")
    # the OCP run_closed_loop builds for the discrete plant by default
    settings = nominal.mpc.updated({"model.mass_model": "angle", "prediction": "ring"})
    assert settings.resolved().limits.jerk_max == 100.0
    ocp = HeadingOCP(nominal, settings)
    # the closed loop once, with the plan check's replays at 1.0 and 1.5 s on copies of the twin
    # (tests/test_plancheck.py checks them: the same run)
    check = plan_check(
        nominal,
        "step:-10",
        PLAN_CHECK_AT_S,
        settings,
        duration=6.0,
        controller=Controller(ocp),
        progress=False,
        uncontrolled=True,
    )
    ring = check.result
    assert_plans_follow_the_twin(check)
    cascade = run_closed_loop(task, "step:-10", duration=6.0, progress=False, uncontrolled=False)
    r, c = ring.summary, cascade.summary
    # measured (bench_ring, compiled, 2026-12-24): ring 0.70, uncontrolled 2.55, cascade 0.86 deg
    assert r["rms_heading_error_after_2s_deg"] <= 1.5 * c["rms_heading_error_after_2s_deg"]
    assert (
        r["rms_heading_error_after_2s_deg"]
        < 0.5 * r["uncontrolled"]["rms_heading_error_after_2s_deg"]
    )
    assert r["min_normal_force_N"] >= r["n_min_N"] and r["sustained_lift_off_s"] is None
    assert r["track_from_s"] == 2.0 and r["solver_failures"] == 0

    res = run_closed_loop(
        _plant_scenario(nominal, {"slope.angle_deg": 20.0}),
        "step:+10",
        "discrete",
        settings=settings,
        duration=3.2,
        progress=False,
        controller=Controller(ocp),
        uncontrolled=False,
    )
    u = np.asarray(res.steps["u"])
    assert np.abs(np.diff(u)).max() <= 5.0 + 1e-12 and np.abs(u).max() > 4.0
    s = res.summary
    assert s["min_normal_force_N"] >= s["n_min_N"] and s["sustained_lift_off_s"] is None
