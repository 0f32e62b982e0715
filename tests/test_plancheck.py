"""The plan check (issue 15): a copy of the twin must be the twin, a replay must start where the
closed loop is, and the ring model must predict its own plans over the window it was fitted on."""

import numpy as np
import pytest

from cobra_casadi.control.plants import make_plant
from cobra_casadi.control.settings import goal_task
from cobra_casadi.experiments.plancheck import LEADS_S, plan_check
from cobra_casadi.scenario import Scenario

SCENARIO = "scenarios/paper_no_input.toml"
DT = 0.05


@pytest.fixture(scope="module")
def scenario():
    return goal_task(Scenario.from_toml(SCENARIO)).with_engine("twin")


@pytest.fixture(scope="module")
def settings(scenario):
    return scenario.mpc.updated({"model.mass_model": "angle", "prediction": "ring"})


def test_a_copy_of_the_twin_steps_as_the_twin_bit_for_bit(scenario, settings):
    """A plant copied mid-run and the plant itself, stepped by the same b̈, agree in every state
    and output bit for bit; stepping the copy leaves the original where it was."""
    band = settings.band(scenario.ring.perimeter)
    plant = make_plant("discrete", scenario, DT, b_range=band)
    u = np.random.default_rng(5).uniform(-4.0, 4.0, 6)
    for k in range(3):
        plant.step(float(u[k]), (k + 1) * DT)
    copy = plant.clone()
    x_before = plant.ring.x.copy()
    other = copy.step(float(u[3]), 4 * DT)
    np.testing.assert_array_equal(plant.ring.x, x_before)
    assert plant.t == pytest.approx(3 * DT, abs=0) and copy.t == pytest.approx(4 * DT, abs=0)
    for k in range(3, 6):
        cols = plant.step(float(u[k]), (k + 1) * DT)
        if k > 3:
            other = copy.step(float(u[k]), (k + 1) * DT)
        for name in cols:  # the copy's first interval too, stepped before the plant's
            np.testing.assert_array_equal(other[name], cols[name], err_msg=f"{name}, step {k}")
    np.testing.assert_array_equal(copy.ring.x, plant.ring.x)
    assert (copy.b, copy.db) == (plant.b, plant.db)
    plant.close()


#: the check times of the ring model's nominal step:−10 (tests/test_patch.py runs it once, for
#: its goal and for these replays)
PLAN_CHECK_AT_S = (1.0, 1.5)


def assert_plans_follow_the_twin(check) -> None:
    """The ring model's plans on its nominal step:−10 (``check``: ``plan_check`` at
    PLAN_CHECK_AT_S): each replay starts at the closed loop's heading at its time exactly; the
    plan's first interval is the model's one-step prediction (within 0.1°); and 0.5 s ahead,
    the window the model was fitted on (held-out RMS 0.42°), the twin under the plan is within
    0.5° of it.  The summary's look-aheads are the nodes at LEADS_S."""
    columns = check.result.columns
    assert [row["t_s"] for row in check.rows] == list(PLAN_CHECK_AT_S)
    for row in check.rows:
        k = int(np.argmin(np.abs(columns["t"] - row["t_s"])))
        assert columns["t"][k] == pytest.approx(row["t_s"], abs=1e-9)
        heading = columns["heading_deg"][k]
        start = row["twin_heading_deg"][0]
        assert start - 360 * round((start - heading) / 360) == pytest.approx(heading, abs=1e-9)
        assert abs(row["error_deg"][0]) < 0.1
        assert abs(row["error_at_deg"][0.5]) < 0.5
        assert sorted(row["error_at_deg"]) == list(LEADS_S)
        assert len(row["twin_heading_deg"]) == len(row["plan_heading_deg"]) == 61
        j = int(round(1.0 / DT))
        assert row["error_at_deg"][1.0] == pytest.approx(row["error_deg"][j], abs=0)


def test_bad_check_times_and_another_engine_are_errors_naming_the_value(scenario, settings):
    """Before any run: a time outside the run, one between control steps, the PyBullet ring."""
    with pytest.raises(ValueError, match=r"at_s: 2.0 s must lie inside \(0, duration = 2.0 s\)"):
        plan_check(scenario, "hold", (2.0,), settings, duration=2.0, progress=False)
    with pytest.raises(ValueError, match=r"at_s = 1.02 s must be a positive multiple"):
        plan_check(scenario, "hold", (1.02,), settings, duration=2.0, progress=False)
    with pytest.raises(ValueError, match="discrete.engine = 'pybullet'"):
        plan_check(
            scenario.with_engine("pybullet"),
            "hold",
            (1.0,),
            settings,
            duration=2.0,
            progress=False,
        )
