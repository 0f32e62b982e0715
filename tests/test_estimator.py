"""The estimator (cobra_casadi.control.estimator) and the OCP's parameter d: the disturbance
estimate converges to a known error of the model, with its sign and size, the slope estimate to
the plant's slope, and the OCP's plans carry both."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from cobra_build import REPO
from cobra_casadi.control import HeadingOCP, MPCSettings, make_solver, z_from_x
from cobra_casadi.control.estimator import D_MAX, SLOPE_MAX_DEG, DisturbanceObserver
from cobra_casadi.control.model import ND
from cobra_casadi.scenario import Scenario

D_TRUE = np.array(
    [0.3, -0.5, 0.1, 0.0]
)  # rad/s² (and the slope's 0): the "plant" is the model plus this


def _ocp(slope_deg=None, settings=None):
    """The no-input scenario (on ``slope_deg``) and an OCP with the dotted ``settings``."""
    sc = Scenario.from_toml(REPO / "scenarios" / "paper_no_input.toml")
    if slope_deg is not None:
        sc = sc.with_updates({"slope.angle_deg": slope_deg})
    return sc, HeadingOCP(
        sc, MPCSettings().updated({"solver.compile": False, "horizon": 20, **(settings or {})})
    )


def test_the_observer_converges_to_the_models_acceleration_error():
    sc, ocp = _ocp(settings={"estimation.disturbance_tau_s": 0.1, "estimation.slope_tau_s": 0.0})
    obs = DisturbanceObserver(ocp)
    z = z_from_x(sc.initial_state(), sc.input.b0, 0.0)
    u = 0.0
    obs.update(z, None)
    assert np.array_equal(obs.d, np.zeros(ND))  # nothing to compare with at the first step
    alpha = ocp.dt / (0.1 + ocp.dt)
    for k in range(40):
        u = 2.0 * np.sin(k / 3)
        z = np.array(ocp.step_d(z, [u, 0.0], D_TRUE)).ravel()
        d = obs.update(z, u).copy()
        if k == 0:
            # one step of the low-pass filter from 0: α times the error (J⁻¹ inverts the
            # coupling to second order in the step)
            np.testing.assert_allclose(d[:3], alpha * D_TRUE[:3], rtol=3e-3)
            assert d[3] == 0.0  # the slope estimator is off
    # (1 - α)^40 ~ 1e-7 of the error is left
    np.testing.assert_allclose(obs.d, D_TRUE, rtol=1e-5, atol=1e-6)
    obs.reset()
    assert np.array_equal(obs.d, np.zeros(ND))


def test_the_observer_is_off_by_default_and_clips_glitches():
    assert (
        MPCSettings().estimation.disturbance_tau_s == 0.0
        and MPCSettings().estimation.slope_tau_s == 0.0
    )
    sc, ocp = _ocp(settings={"estimation.slope_start": "scenario"})
    obs = DisturbanceObserver(ocp)
    z = z_from_x(sc.initial_state(), sc.input.b0, 0.0)
    obs.update(z, None)
    far = z.copy()
    far[3] += 50.0  # a 50 rad/s jump of the heading rate
    assert not obs.active and np.array_equal(obs.update(far, 0.0), np.zeros(ND))
    # the defaults: the slope read before the run is the model's and stays where it starts
    sc, ocp = _ocp()
    obs = DisturbanceObserver(ocp)
    obs.reset(math.radians(12.0))
    obs.update(z, None)
    assert obs.active and obs.update(far, 0.0)[3] == math.radians(12.0) - ocp.params[3]
    assert np.array_equal(obs.d[:3], np.zeros(3))
    sc, ocp = _ocp(settings={"estimation.disturbance_tau_s": 0.01, "estimation.slope_tau_s": 0.0})
    obs = DisturbanceObserver(ocp)
    obs.update(z, None)
    assert obs.update(far, 0.0)[1] == D_MAX
    with pytest.raises(ValueError, match="disturbance_tau_s = -1"):
        MPCSettings().updated({"estimation.disturbance_tau_s": -1.0})
    with pytest.raises(ValueError, match="slope_tau_s = -1.0 must be >= 0"):
        MPCSettings().updated({"estimation.slope_tau_s": -1.0})


@pytest.mark.parametrize("name", ["rti", "ipopt"])
def test_the_ocp_plans_with_the_disturbance(name):
    """A plan of the OCP with d in its parameters is a trajectory of the model plus d (its gaps
    closed), and d = 0 leaves the plan as it was."""
    sc, ocp = _ocp(
        settings={
            "solver.name": name,
            "solver.rti.iterations": 3,
            "estimation.disturbance_tau_s": 0.5,
            "estimation.slope_tau_s": 0.0,
        }
    )
    z0 = z_from_x(sc.initial_state(), sc.input.b0, 0.0)
    refs = np.zeros(ocp.N + 1)
    plans = {}
    for label, d in (("zero", None), ("d", D_TRUE)):
        solver = make_solver(ocp)
        w = ocp.initial_guess(z0)
        for _ in range(1 if name == "ipopt" else 4):
            result = solver.solve(w, ocp.params_vector(z0, refs, disturbance=d))
            assert result.ok
            w = result.iterate
        plans[label] = ocp.split(w)
    Z, U = plans["d"]
    gap = {}
    for label, d in (("d", D_TRUE), ("zero", np.zeros(ND))):
        nxt = [np.array(ocp.step_d(Z[k], U[k], d)).ravel() for k in range(ocp.N)]
        gap[label] = np.max(np.abs(Z[1:] - np.array(nxt)))
    # the plan is a trajectory of the model plus d (up to the gaps a few damped Gauss-Newton
    # steps leave), not of the model without it
    assert gap["d"] < 2e-4 and gap["d"] < 0.01 * gap["zero"]
    # the disturbance moves the plan: ψ̈ offset -0.5 rad/s² over 1 s is ~14° of heading
    Z0 = plans["zero"][0]
    assert np.max(np.abs(Z[:, 1] - Z0[:, 1])) > np.radians(1.0)
    # the rollouts behind the guesses (shift, fallback) advance the same model
    u = [1.0, 0.0]
    np.testing.assert_array_equal(
        ocp.advance(z0, u, D_TRUE), np.array(ocp.step_d(z0, u, D_TRUE)).ravel()
    )
    # with the estimators off and the slope not read the OCP's steps are the plain ones: d is
    # ignored
    _, off = _ocp(settings={"solver.name": name, "estimation.slope_start": "scenario"})
    np.testing.assert_array_equal(off.advance(z0, u, D_TRUE), np.array(off.step(z0, u)).ravel())
    p = off.params_vector(z0, refs)
    a = make_solver(off).solve(off.initial_guess(z0), p).iterate
    b = make_solver(off).solve(off.initial_guess(z0), off.params_vector(z0, refs, None, D_TRUE))
    np.testing.assert_array_equal(a, b.iterate)


@pytest.mark.parametrize("name", ["rti", "ipopt"])
def test_heading_counts_only_from_track_from_s(name):
    """Nodes before track_from_s carry no heading term: with the whole horizon before it, the
    plan does not depend on the reference; with it at 0 the reference moves the plan; and
    counts(t) marks the nodes at or after it."""
    sc, ocp = _ocp(settings={"solver.name": name, "cost.track_from_s": 100.0})
    np.testing.assert_array_equal(ocp.counts(99.5 - 5 * ocp.dt), [0] * 15 + [1] * 6)
    z0 = z_from_x(sc.initial_state(), sc.input.b0, 0.0)

    def plan(ocp, t, ref):
        w = make_solver(ocp).solve(
            ocp.initial_guess(z0),
            ocp.params_vector(z0, np.full(ocp.N + 1, ref), ocp.counts(t)),
        )
        assert w.ok
        return w.iterate

    late = [plan(ocp, 0.0, ref) for ref in (0.0, 0.3)]
    np.testing.assert_allclose(late[0], late[1], rtol=0, atol=1e-9)
    _, ocp0 = _ocp(settings={"solver.name": name})
    early = [plan(ocp0, 0.0, ref) for ref in (0.0, 0.3)]
    assert np.max(np.abs(early[0] - early[1])) > 1e-3


def test_with_a_perfect_model_the_observer_sees_no_disturbance(tmp_path):
    """On the cascade plant (CVODES of the generated model) the prediction model is exact up to
    the posture fit and RK4, so the estimate stays near zero; against the plant at a 10° slope
    (the controller's model at 15°) it does not.  The run writes disturbance.png."""
    import json

    from cobra_casadi.control import Controller
    from cobra_casadi.experiments import run_closed_loop, write_outputs

    sc = Scenario.from_toml(REPO / "scenarios" / "paper_no_input.toml")
    # the slope not read: the model's 15° is the error the observer must see
    settings = MPCSettings().updated(
        {
            "solver.compile": False,
            "horizon": 40,
            "estimation.disturbance_tau_s": 0.2,
            "estimation.slope_start": "scenario",
        }
    )
    ocp = HeadingOCP(sc, settings)
    runs = {}
    for label, plant in (("same", sc), ("slope 10", sc.with_updates({"slope.angle_deg": 10.0}))):
        runs[label] = run_closed_loop(
            plant,
            "hold",
            settings=settings,
            duration=1.0,
            progress=False,
            controller=Controller(ocp),
            uncontrolled=False,
        )
    same = np.abs(runs["same"].steps["disturbance"]).max()
    other = np.abs(runs["slope 10"].steps["disturbance"]).max()
    # measured: 2.3e-4 rad/s² with the model's own slope, 1.32 rad/s² at 10°
    assert same < 0.01 and other > 0.5, (same, other)
    write_outputs(runs["slope 10"], tmp_path)
    assert (tmp_path / "disturbance.png").exists()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["disturbance_tau_s"] == 0.2 and len(summary["disturbance_final"]) == 3
    assert max(summary["disturbance_max_abs"]) == pytest.approx(other)


@pytest.mark.parametrize("prediction", ["cascade", "ring"])
def test_the_models_slope_is_the_scenarios_plus_the_estimate(prediction):
    """With the slope estimator on, the OCP's model at d = (0, 0, 0, Δα) is the model built for
    the slope α + Δα (dynamics, patch term and contact rows; N_min stays the scenario's), and at
    d = 0 the model of the scenario's slope."""
    sc, ocp = _ocp(
        settings={"prediction": prediction, "model.mass_model": "angle"}
    )  # the estimator on by default
    _, other = _ocp(
        11.0, {"prediction": prediction, "model.mass_model": "angle", "estimation.slope_tau_s": 0.0}
    )
    _, plain = _ocp(
        settings={
            "prediction": prediction,
            "model.mass_model": "angle",
            "estimation.slope_tau_s": 0.0,
        }
    )
    z = z_from_x(sc.initial_state(), 0.22, 0.1)
    u = [1.5, 0.0]
    delta = np.array([0.0, 0.0, 0.0, math.radians(11.0 - 15.0)])
    np.testing.assert_allclose(ocp.advance(z, u, delta), other.advance(z, u), rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        ocp.advance(z, u, np.zeros(ND)), plain.advance(z, u), rtol=0, atol=1e-12
    )
    _, h = ocp.step_path(z, u, delta)
    h_other = np.array(other.path(z, u)).ravel()
    mass, _, gravity, _ = sc.params()
    shift = (other.n_min_ocp - ocp.n_min_ocp) / (mass * gravity)
    n_rows = ocp.settings.limits.path_checks  # the normal-force rows come first
    expected = h_other + np.r_[np.full(n_rows, shift), np.zeros(len(h_other) - n_rows)]
    np.testing.assert_allclose(np.array(h).ravel(), expected, rtol=0, atol=1e-9)


def test_the_slope_estimate_converges_to_the_plants_slope():
    """The controller's model is built for 15°, the "plant" is the same model on 11° (and on
    30°, beyond the clip): the estimate converges to 11° with the other rows of d untouched, and
    stops at 15° + SLOPE_MAX_DEG for 30°."""
    for true_deg, expected in ((11.0, 11.0), (30.0, 15.0 + SLOPE_MAX_DEG)):
        sc, ocp = _ocp(settings={"estimation.slope_tau_s": 0.1})
        _, plant = _ocp(true_deg)
        obs = DisturbanceObserver(ocp)
        z = z_from_x(sc.initial_state(), sc.input.b0, 0.0)
        obs.update(z, None)
        for k in range(40):
            u = 2.0 * np.sin(k / 3)
            z = plant.advance(z, [u, 0.0])
            d = obs.update(z, u)
        assert 15.0 + math.degrees(d[3]) == pytest.approx(expected, abs=1e-3)
        assert np.array_equal(d[:3], np.zeros(3))


def test_the_slope_estimate_on_the_cascade_plant(tmp_path):
    """On the cascade plant at 10° (CVODES of the generated model) the controller's model, built
    for 15°, finds the plant's slope within 1.5 s; the run writes slope.png and the summary's
    slope fields."""
    import json

    from cobra_casadi.control import Controller
    from cobra_casadi.experiments import run_closed_loop, write_outputs

    sc = Scenario.from_toml(REPO / "scenarios" / "paper_no_input.toml")
    # from the controller's own 15°: the estimate must find the slope from the spin alone
    settings = MPCSettings().updated(
        {
            "solver.compile": False,
            "horizon": 40,
            "estimation.slope_tau_s": 0.3,
            "estimation.slope_start": "scenario",
        }
    )
    run = run_closed_loop(
        sc.with_updates({"slope.angle_deg": 10.0}),
        "hold",
        settings=settings,
        duration=1.5,
        progress=False,
        controller=Controller(HeadingOCP(sc, settings)),
        uncontrolled=False,
    )
    write_outputs(run, tmp_path)
    assert (tmp_path / "slope.png").exists() and not (tmp_path / "disturbance.png").exists()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["plant_slope_deg"] == 10.0 and summary["model_slope_deg"] == 15.0
    assert summary["slope_start"] == "scenario" and summary["slope_estimate_start_deg"] == 15.0
    # measured: 10.03° after 1.5 s (11.1° after 0.5 s)
    assert summary["slope_estimate_final_deg"] == pytest.approx(10.0, abs=0.2)
    assert np.array_equal(run.steps["disturbance"][:, :3], np.zeros((len(run.steps["t"]), 3)))


def test_the_slope_estimate_starts_at_the_measured_slope():
    """slope_start = "measured" (the default): the estimate starts at the plant's slope as the
    hub's IMU reads it (exactly without noise, seeded noise_slope_deg with it, clipped like the
    estimate), the first solve already plans on it, and the pose and rate noise is the same
    sequence as without it; "scenario" starts at the controller's own slope."""
    from cobra_casadi.control import Controller
    from cobra_casadi.experiments import run_closed_loop

    sc = Scenario.from_toml(REPO / "scenarios" / "paper_no_input.toml")
    base = MPCSettings().updated(
        {"solver.compile": False, "horizon": 20, "estimation.slope_tau_s": 0.3}
    )
    ocp = HeadingOCP(sc, base)

    def run(slope_deg, ocp_=ocp, duration=0.1, sensor=None, **changes):
        """The loop on a ``slope_deg`` plant read by ``sensor`` ({field: value} of [sensor]),
        under ``base`` with the dotted ``changes``."""
        settings = base.updated({k.replace("__", "."): v for k, v in changes.items()})
        plant = {
            "slope.angle_deg": slope_deg,
            **{f"sensor.{k}": v for k, v in (sensor or {}).items()},
        }
        return run_closed_loop(
            sc.with_updates(plant),
            "hold",
            settings=settings,
            duration=duration,
            progress=False,
            controller=Controller(ocp_),
            uncontrolled=False,
        )

    assert MPCSettings().estimation.slope_start == "measured"
    assert Scenario().sensor.noise_slope_deg == 0.0
    gentle = run(10.0)
    assert gentle.summary["slope_estimate_start_deg"] == pytest.approx(10.0, abs=1e-12)
    assert run(15.0).summary["slope_estimate_start_deg"] == 15.0  # the nominal: d = 0 exactly
    prior = run(10.0, estimation__slope_start="scenario")
    assert prior.summary["slope_estimate_start_deg"] == 15.0
    beyond = run(40.0).summary["slope_estimate_start_deg"]
    assert beyond == pytest.approx(15.0 + SLOPE_MAX_DEG)
    noisy = [
        run(10.0, sensor={"noise_slope_deg": 0.5, "noise_seed": seed}).summary[
            "slope_estimate_start_deg"
        ]
        for seed in (1, 1, 2)
    ]
    assert noisy[0] == noisy[1] != noisy[2] and all(abs(v - 10.0) < 2.5 for v in noisy)
    # the first plan is made on the measured slope: it differs from the one on the prior
    assert gentle.steps["u"][0] != prior.steps["u"][0]
    # the defaults (estimator off): the read slope is the model's and stays there
    held_ocp = HeadingOCP(sc, base.updated({"estimation.slope_tau_s": 0.0}))
    held = run(10.0, ocp_=held_ocp, estimation__slope_tau_s=0.0, duration=0.3)
    slopes = 15.0 + np.degrees(held.steps["disturbance"][:, 3])
    assert len(slopes) == 6 and np.all(slopes == slopes[0])
    assert slopes[0] == pytest.approx(10.0, abs=1e-12)
    assert held.summary["slope_estimate_final_deg"] == slopes[0]
    # the slope's draw has its own generator: on a controller that ignores the slope (estimator
    # off) a run that draws it sees the same pose and rate noise as one that does not
    blind = HeadingOCP(
        sc, base.updated({"estimation.slope_tau_s": 0.0, "estimation.slope_start": "scenario"})
    )
    pose = {"noise_pose_deg": 0.5, "noise_rate": 0.05, "noise_seed": 3}
    a = run(15.0, ocp_=blind, sensor={**pose, "noise_slope_deg": 0.5})
    b = run(15.0, estimation__slope_start="scenario", ocp_=blind, sensor=pose)
    assert a.summary["slope_start"] == "measured" and b.summary["slope_start"] == "scenario"
    assert np.array_equal(a.steps["u"], b.steps["u"])
    for bad, message in (
        (
            {"mpc.estimation.slope_start": "imu"},
            "mpc.estimation.slope_start = 'imu'; valid: measured, scenario",
        ),
        ({"sensor.noise_slope_deg": -1.0}, "sensor.noise_slope_deg = -1.0 must be >= 0"),
    ):
        with pytest.raises(ValueError, match=re.escape(message)):
            sc.with_updates(bad)


def test_a_step_without_an_observer_reports_every_entry_of_d():
    """A controller that fills StepInfo without an estimate (the whole-run optimum of `make
    bench`, a user's own) reports zeros for all ND entries of d, the slope's included: the loop
    reshapes them to (steps, ND), and three entries over ten steps could not be."""
    from cobra_casadi.control import StepInfo

    info = StepInfo("ok", 0.0, False, math.nan, math.nan)
    assert info.disturbance == (0.0,) * ND and ND == 4


def test_the_cold_start_rolls_out_on_the_read_slope():
    """Controller.reset with a measured slope: the first guess is the model rolled out on that
    slope (the OCP's d), not on the scenario's.  From a 15° rollout the patch prediction's cold
    solve of a 10° hold found a plan whose loop held 1.78° (0.39° from the read slope)."""
    from cobra_casadi.control import Controller

    sc, ocp = _ocp()
    z0 = z_from_x(sc.initial_state(), sc.input.b0, 0.0)
    ctl = Controller(ocp)
    ctl.reset(z0, slope=math.radians(10.0))
    d = np.zeros(ND)
    d[3] = math.radians(-5.0)
    np.testing.assert_allclose(ctl.observer.d, d, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(ctl.w, ocp.initial_guess(z0, disturbance=ctl.observer.d))
    nominal = ocp.initial_guess(z0)
    assert np.abs(ctl.w - nominal).max() > 1e-3  # the slope moves the rollout
    ctl.reset(z0, slope=math.radians(15.0))  # the nominal slope: the nominal rollout
    np.testing.assert_array_equal(ctl.w, nominal)
