"""The Ring interface (cobra_sim.interface): both engines, the PyBullet ring and the twin, run
through the same protocol and write the same row (measured_row) the same way."""

import math

import numpy as np
import pytest
from paper import paper

from cobra_casadi.trajectory import CSV_COLUMNS, EXTRA_COLUMNS
from cobra_sim.interface import Ring, measured_row
from cobra_sim.run import make_ring, scenario_shape

#: the row: trajectory.csv's columns and the discrete rings' own
COLUMNS = [*CSV_COLUMNS, *EXTRA_COLUMNS]
ENGINES = [pytest.param("pybullet", marks=pytest.mark.pybullet), "twin"]


@pytest.mark.parametrize("engine", ENGINES)
def test_each_engine_is_a_ring(engine):
    """Built by make_ring from the scenario's engine: the protocol's members, t advancing with
    step_to, an 8-state estimate, the row's columns (the same names in the same order on both
    engines), no lift-off on the paper's start; close() twice is harmless."""
    sc = paper(**{"discrete.engine": engine, "discrete.elements": 60})
    ring = make_ring(sc)
    try:
        assert isinstance(ring, Ring) and ring.engine == engine and ring.t == 0.0
        first = ring.measure()
        ring.step_to(0.02, scenario_shape(sc))
        assert ring.t == pytest.approx(0.02, abs=1e-9)
        x = ring.estimated_state()
        assert x.shape == (8,) and np.all(np.isfinite(x))
        row = ring.measure()
        assert list(row) == list(first) == COLUMNS
        assert all(isinstance(v, float) for v in row.values())
        assert row["t"] == ring.t and row["normal_force"] > 0 and ring.lift_off_time is None
        assert row["heading_deg"] == pytest.approx(math.degrees(x[1] - math.pi), abs=1e-9)
    finally:
        ring.close()
        ring.close()


def test_the_row_is_assembled_once():
    """measured_row's derived columns: degrees of heading and tilt, N and the friction ratio
    from the mean force (NaN without a normal force), the clearance in mm."""
    base = dict(
        t=0.5,
        euler=(1.6, 3.2, 0.3),
        rates=(0.1, 0.2, 6.0),
        heading=0.05,
        tilt=-0.02,
        com=(1.0, 2.0, 0.2),
        cop=(1.0, 2.1),
        speed=1.2,
        shape=(0.3, 0.15, 0.0, 0.1, 1.0),
        force=(3.0, 4.0, 50.0),
        lowest=(1.0, 2.05),
        inertia=(0.1, 0.2, 0.3),
        kinetic_energy=5.0,
        potential_energy=-2.0,
        contacts=4.5,
        tracking_error_mm=0.1,
        lift_off=0.0,
        pivot_torque=0.01,
        clearance=0.004,
    )
    row = measured_row(**base)
    assert list(row) == COLUMNS
    assert row["heading_deg"] == pytest.approx(math.degrees(0.05))
    assert row["tilt_deg"] == pytest.approx(math.degrees(-0.02))
    assert row["normal_force"] == 50.0 and row["friction_ratio"] == pytest.approx(0.1)
    assert row["window_clearance_mm"] == pytest.approx(4.0)
    assert row["spin_rate"] == row["dphi"] == 6.0 and row["psi"] == 3.2
    airborne = measured_row(**{**base, "force": (0.0, 0.0, 0.0), "clearance": math.nan})
    assert math.isnan(airborne["friction_ratio"]) and math.isnan(airborne["window_clearance_mm"])
