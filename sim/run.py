"""Whole runs on the discrete ring, on the engine the scenario names.

Public entry points
-------------------
simulate_discrete(scenario, progress=True, on_sample=None) -> Trajectory   a whole run on the
                     scenario's engine ([discrete] engine: the PyBullet ring or the twin).
make_ring(scenario, b_range=None)   the ring object of the scenario's engine (the Ring
                     interface, cobra_sim.interface).
scenario_shape(scenario)   shape(t) of the scenario's input, for a ring's step_to.
"""

from __future__ import annotations

import time

import numpy as np

from cobra_casadi.scenario import Scenario
from cobra_casadi.trajectory import Trajectory

from .contact import INTERVAL_COLUMNS, ring_columns, simulated_time_bar
from .ring import DiscreteRing


def scenario_shape(scenario: Scenario):
    """shape(t) -> (b, ḃ, b̈) of the scenario's input at a time or an array of times, for step_to."""
    from cobra_casadi.scenario import shape_signal

    signal = scenario.signal_vector()

    def shape(t):
        b, db, ddb = shape_signal(t, signal)
        return (b, db, ddb) if np.ndim(t) else (float(b[0]), float(db[0]), float(ddb[0]))

    return shape


def make_ring(scenario: Scenario, b_range=None):
    """The discrete ring of the scenario's engine: DiscreteRing (PyBullet) or TwinRing."""
    if scenario.discrete.engine == "twin":
        from .twin import TwinRing

        return TwinRing(scenario, b_range)
    return DiscreteRing(scenario, b_range)


def simulate_discrete(scenario: Scenario, progress: bool = True, on_sample=None) -> Trajectory:
    """Run ``scenario`` on the discrete ring of its engine; outputs on the scenario's output grid.

    ``on_sample(ring)`` (optional, PyBullet only) is called at every output time (e.g. to render
    frames).  The contact columns of the t = 0 row repeat the first interval's (nothing touches
    before a step).  ``contact_loss_time`` is the start of the first time span of at least
    [discrete] lift_off_duration with no element touching the plane (ballistic flight).
    """
    if scenario.discrete.engine == "twin":
        from .twin import simulate_twin

        return simulate_twin(scenario, progress=progress)
    times = scenario.output_times()
    shape = scenario_shape(scenario)
    rows = []
    wall0 = time.perf_counter()
    bar = simulated_time_bar(scenario, "discrete", progress)
    with DiscreteRing(scenario) as ring:
        for k, t in enumerate(times):
            ring.step_to(t, shape)
            rows.append(ring.measure())
            if on_sample is not None:
                on_sample(ring)
            if k:
                wall = time.perf_counter() - wall0
                bar.update(float(t - times[k - 1]))
                bar.set_postfix_str(f"real-time factor {ring.t / wall:.3f}", refresh=False)
        bar.close()
        wall = time.perf_counter() - wall0
        # the clearance, too, is a minimum over the steps of the interval
        columns = ring_columns(rows, (*INTERVAL_COLUMNS, "window_clearance_mm"))
        cfg = ring.settings
        stats = {
            "engine": "pybullet",
            "contact": cfg.contact,
            "window": getattr(ring, "window", None),
            "critical_velocity": cfg.critical_velocity,
            "elements": ring.n,
            "bodies": ring.n_bodies,
            "time_step_s": ring.dt,
            "solver_iterations": cfg.iterations,
            "collision_shape": cfg.collision_shape,
            "steps": ring._step_count,
            "wall_time_s": wall,
            "wall_per_sim_s": wall / max(ring.t, 1e-12),
            "max_tracking_error_mm": 1000.0 * ring.max_tracking_error,
            "max_weld_error_mm": 1000.0 * ring.max_weld_error,
            "links_per_body": ring.settings.body_size,
            "friction_anchor": ring.settings.friction_anchor,
        }
        lift = ring.lift_off_time
    return Trajectory(
        scenario=scenario, columns=columns, model="discrete", contact_loss_time=lift, stats=stats
    )
