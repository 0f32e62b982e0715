"""One conformance test per interface (issue 13): every plant and every solver the controller can
use, through the Plant and Solver protocols alone (cobra_casadi.control.plants, .solvers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cobra_build import REPO
from cobra_casadi.control import (
    HeadingOCP,
    MPCSettings,
    Plant,
    Solver,
    SolveResult,
    SolverStatus,
    make_plant,
    make_solver,
    z_from_x,
)
from cobra_casadi.scenario import Scenario
from cobra_casadi.trajectory import CSV_COLUMNS

DT = 0.05
PLANTS = {
    "cascade": ("cascade", {}),
    "pybullet ring": ("discrete", {"discrete.elements": 24}),
    "twin": ("discrete", {"discrete.engine": "twin"}),
}


def scenario(**updates) -> Scenario:
    return Scenario.from_toml(REPO / "scenarios" / "paper_no_input.toml").with_updates(updates)


@pytest.mark.parametrize(
    "label",
    [pytest.param(k, marks=pytest.mark.pybullet) if k == "pybullet ring" else k for k in PLANTS],
)
def test_every_plant_keeps_the_plant_protocol(label):
    name, updates = PLANTS[label]
    sc = scenario(**updates)
    plant = make_plant(name, sc, DT, b_range=(0.1, 0.3))
    try:
        assert isinstance(plant, Plant) and plant.name == name and plant.t == 0.0
        x, b, db = plant.estimated_state()
        x0 = sc.initial_state()
        assert x.shape == (8,) and np.all(np.isfinite(x)) and (b, db) == (sc.input.b0, 0.0)
        assert np.allclose(
            x[[0, 1, 3, 4, 5]], x0[[0, 1, 3, 4, 5]], atol=1e-9
        )  # the scenario's start
        cols = plant.step(2.0, DT)  # b̈ = 2 m/s² over one control interval
        n = round(DT / sc.run.output_dt)
        assert set(CSV_COLUMNS) <= set(cols) and all(len(cols[k]) == n for k in CSV_COLUMNS)
        assert (
            cols["t"][0] == 0.0 and np.all(np.diff(cols["t"]) > 0) and plant.t == pytest.approx(DT)
        )
        x1, b1, db1 = plant.estimated_state()
        assert b1 == pytest.approx(sc.input.b0 + 0.5 * 2.0 * DT**2) and db1 == pytest.approx(
            2.0 * DT
        )
        # the ring turns left at its initial heading rate, slowed as it falls into a right
        # lean (ψ̈ < 0 from t = 0 on) and, on the rings, by the patch's pivot torque; nothing
        # reverses it in 50 ms. Measured Δψ / (ψ̇₀ dt): cascade 0.95, twin 0.67, PyBullet 0.66
        turn = (x1[1] - x[1]) / (x[4] * DT)
        assert x[4] == pytest.approx(sc.initial.heading_rate, rel=1e-9)
        assert 0.5 < turn < 1.0, turn
        now = plant.measure()
        assert now["t"][0] == pytest.approx(DT) and now["b"][0] == pytest.approx(b1)
        with pytest.raises(ValueError, match="not one control interval"):
            plant.step(0.0, 3 * DT)
        plant.reset()
        assert plant.t == 0.0 and np.allclose(plant.estimated_state()[0], x, atol=1e-12)
    finally:
        plant.close()


@pytest.mark.parametrize("name", ["rti", "ipopt", "fatrop"])
def test_every_solver_keeps_the_solver_protocol(name):
    sc = scenario()
    ocp = HeadingOCP(
        sc, MPCSettings().updated({"solver.compile": False, "horizon": 20, "solver.name": name})
    )
    solver = make_solver(ocp)
    assert isinstance(solver, Solver) and solver.name == name and solver.compiled is False
    z0 = z_from_x(sc.initial_state(), sc.input.b0, 0.0)
    w0 = ocp.initial_guess(z0)
    p = ocp.params_vector(z0, np.zeros(ocp.N + 1))
    result = solver.solve(w0, p)
    assert isinstance(result, SolveResult) and isinstance(result.status, SolverStatus)
    assert result.ok and str(result) == "ok" and result.iterate.shape == (ocp.nw,)
    assert np.all(np.isfinite(result.iterate)) and not np.array_equal(result.iterate, w0)
    Z, U = ocp.split(result.iterate)
    assert np.allclose(Z[0], z0, atol=1e-6)  # the plan starts at the measured state
    assert np.all(np.abs(U[:, 0]) <= ocp.settings.limits.ddb_max + 1e-6)
    # the plan is the model's: IPOPT and fatrop close the shooting gaps to their tolerance
    # (measured 2e-7, 1e-10); one RTI step from the simulated guess leaves gaps second order
    # in its step (measured 7.5e-3)
    gaps = max(
        np.abs(np.asarray(ocp.step(Z[k], U[k])).ravel() - Z[k + 1]).max() for k in range(ocp.N)
    )
    assert gaps < (2e-2 if name == "rti" else 1e-5), gaps
    # and it turns toward the reference (hold 0°) from the uncontrolled guess's -4.91° at the
    # horizon's end: measured -4.46° (rti), -1.97° (ipopt, fatrop)
    guess_end = abs(math.degrees(ocp.split(w0)[0][-1, 1] - math.pi))
    plan_end = abs(math.degrees(Z[-1, 1] - math.pi))
    assert plan_end < guess_end - (0.2 if name == "rti" else 2.0), (plan_end, guess_end)
    solver.shift()  # the solver's own memory moves on with the plan
    solver.reset()  # and is forgotten when a run starts: the first solve again, to the bit
    assert np.array_equal(solver.solve(w0, p).iterate, result.iterate)
