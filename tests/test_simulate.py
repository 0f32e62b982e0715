"""CVODES simulation of scenarios: physics checks on trajectories, contact loss, the Python API."""

import numpy as np
import pytest
from paper import R_CIRCLE, squeeze_lift_off_time

from cobra_build import REPO
from cobra_casadi import Scenario, SimulationError, simulate
from cobra_casadi.scenario import Input, Run, shape_signal

SCEN = REPO / "scenarios"


@pytest.fixture(scope="module")
def paper_pair():
    return simulate(Scenario.from_toml(SCEN / "paper_impulse.toml")), simulate(
        Scenario.from_toml(SCEN / "paper_no_input.toml")
    )


def test_defaults_are_the_paper_scenario():
    assert Scenario() == Scenario.from_toml(SCEN / "paper_impulse.toml")


def test_runs_agree_until_the_impulse_grows(paper_pair):
    imp, base = paper_pair
    t = imp.t
    for name in ("theta", "psi", "phi"):
        assert np.max(np.abs(imp[name] - base[name])[t <= 1.0]) < 1e-4
    # The rates answer to the inertia change at once: at t = 1 s, b - b0 = 1.8e-5 m already
    # changes I3 by ~6e-5 kg m^2 and the spin by ~dphi dI3/(I3 + m b^2) ~ 5e-4 rad/s; so the
    # rates meet 1e-4 up to 0.8 s (b - b0 < 3e-6 m) ...
    for name in ("dtheta", "dpsi", "dphi"):
        assert np.max(np.abs(imp[name] - base[name])[t <= 0.8]) < 1e-4
    # ... and up to 1 s the whole difference is the linear response to the input.
    half = simulate(
        Scenario.from_toml(SCEN / "paper_impulse.toml").with_updates({"input.amplitude": 0.05})
    )
    early = t <= 1.0
    for name in ("dtheta", "dpsi", "dphi"):
        d_full = np.abs(imp[name] - base[name])[early].max()
        d_half = np.abs(half[name] - base[name])[early].max()
        assert d_full / d_half == pytest.approx(2.0, rel=0.01)
    # ... and the impulse does change the heading afterwards.
    assert abs(imp["heading_deg"][-1] - base["heading_deg"][-1]) > 0.1


def test_contact_point_advances_at_b_times_spin(paper_pair):
    imp, _ = paper_pair
    t = imp.t
    vx, vy = np.gradient(imp["contact_x"], t), np.gradient(imp["contact_y"], t)
    h = np.radians(imp["heading_deg"])
    along = vx * np.cos(h) + vy * np.sin(h)
    across = -vx * np.sin(h) + vy * np.cos(h)
    inner = slice(5, -5)
    np.testing.assert_allclose(along[inner], (imp["b"] * imp["spin_rate"])[inner], rtol=2e-3)
    assert np.max(np.abs(across[inner])) < 2e-3 * np.max(np.abs(along))


def test_circle_trajectory_conserves_energy_and_a_stays_b():
    tr = simulate(
        Scenario.from_toml(SCEN / "circle.toml").with_updates(
            {"run.rtol": 1e-11, "run.atol": 1e-12}
        )
    )
    np.testing.assert_allclose(tr["a"], R_CIRCLE, rtol=1e-12)
    e = tr["kinetic_energy"] + tr["potential_energy"]
    assert np.max(np.abs(e - e[0])) / tr["kinetic_energy"][0] < 1e-8


def test_input_signal_derivatives_are_exact():
    sig = Scenario().signal_vector()
    t = np.linspace(0, 4, 81)
    b, db, ddb = shape_signal(t, sig)
    h = 1e-5
    bp, dbp, _ = shape_signal(t + h, sig)
    bm, dbm, _ = shape_signal(t - h, sig)
    np.testing.assert_allclose(db, (bp - bm) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(ddb, (dbp - dbm) / (2 * h), atol=1e-6)
    assert b.max() == pytest.approx(0.25, abs=1e-4)  # b0 + amplitude at t0


def losing_contact():
    """A hard, fast squeeze of b: b-ddot well below -g cos(alpha) pulls the ring off the plane."""
    return Scenario(
        name="lift",
        input=Input(kind="impulse", b0=0.12, amplitude=0.2, t0=1.0, sharpness=25.0),
        run=Run(duration=2.0),
    )


def test_contact_loss_stops_the_run_where_the_normal_force_crosses_zero():
    tr = simulate(losing_contact())
    # the closed form of an upright ring, N = m (g cos α + b̈), gives 0.9545 s (measured
    # 0.9544 s: the wobble's share of N is small); the squeeze peaks at t0 = 1.0 s
    expected = squeeze_lift_off_time(amplitude=0.2, sharpness=25.0, t0=1.0)
    assert tr.contact_loss_time == pytest.approx(expected, abs=5e-3)
    assert tr.t[-1] == pytest.approx(tr.contact_loss_time)
    assert np.all(tr["normal_force"][:-1] > 0)
    assert abs(tr["normal_force"][-1]) < 1e-3
    assert tr.summary()["contact_loss_time_s"] == tr.contact_loss_time


def test_contact_loss_warn_goes_on():
    sc = losing_contact().with_updates({"run.on_contact_loss": "warn"})
    with pytest.warns(RuntimeWarning, match="normal force crosses zero"):
        tr = simulate(sc)
    assert tr.t[-1] == pytest.approx(2.0) and tr["normal_force"].min() < 0


def test_cvodes_failure_names_the_time_reached_and_the_message():
    sc = Scenario(name="tight").with_updates({"run.rtol": 1e-17, "run.atol": 1e-20})
    with pytest.raises(
        SimulationError, match=r"CVODES failed after t = 0 s of 4.0 s: .*CV_TOO_MUCH_ACC"
    ) as err:
        simulate(sc)
    assert err.value.time_reached == 0.0


@pytest.mark.parametrize("mass_model", ["arc", "angle"])
def test_both_mass_models_run(mass_model):
    tr = simulate(Scenario().with_updates({"ring.mass_model": mass_model}))
    assert tr.t[-1] == pytest.approx(4.0) and tr.contact_loss_time is None
    assert tr.stats["compiled"] and tr.stats["rhs_evaluations"] > 100
