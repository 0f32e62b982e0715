"""The plants the controller steers, behind one interface (the Plant protocol).

Public entry points
-------------------
Plant                 protocol: .name, .t, .reset(), .estimated_state() -> (x, b, ḃ),
                      .step(b̈, t_end) -> output columns of the interval, .measure() -> the
                      columns now, .close().
CascadePlant          the cascade model integrated by CVODES.
DiscretePlant         the discrete ring of the scenario's engine (PyBullet or the twin);
                      .clone() on the twin: a copy at the same state.
make_plant(name, scenario, control_dt, b_range)
"""

from __future__ import annotations

import copy
from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np

from ..model import load_model
from ..scenario import Scenario


@runtime_checkable
class Plant(Protocol):
    """What the closed loop needs of a plant: b̈ in, the ring's outputs and state out."""

    name: str
    t: float

    def reset(self) -> None:
        """Back to t = 0, the scenario's initial state and shape b0."""

    def estimated_state(self) -> tuple[np.ndarray, float, float]:
        """(x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy], b (m), ḃ (m/s)) as the controller sees it."""

    def step(self, u: float, t_end: float) -> dict:
        """Advance one control interval to ``t_end`` (s) under b̈ = u (m/s²); the output columns
        (trajectory.csv's) at the start of every output sub-interval."""

    def measure(self) -> dict:
        """The output columns now (one sample)."""

    def close(self) -> None:
        """Release the plant's resources."""


def _check_interval(plant, t_end: float) -> None:
    if abs((t_end - plant.t) - plant.control_dt) > 1e-9 * max(1.0, t_end):
        raise ValueError(
            f"{plant.name} plant: a step from t = {plant.t} s to {t_end} s is not one control "
            f"interval of {plant.control_dt} s"
        )


class CascadePlant:
    """The cascade model integrated by CVODES (compiled ``cascade_rhs_<mass_model>``), with the
    shape state (b, ḃ) and b̈ held over each control interval.  One integrator, built once."""

    name = "cascade"

    def __init__(self, scenario: Scenario, control_dt: float, n_sub: int):
        self.scenario, self.control_dt = scenario, control_dt
        mm = scenario.ring.mass_model
        rhs = load_model().function(f"cascade_rhs_{mm}")
        X, u = ca.MX.sym("X", 10), ca.MX.sym("u")
        ode = ca.vertcat(rhs(X[:8], X[8:], ca.DM(scenario.params())), X[9], u)
        grid = list(control_dt * np.arange(1, n_sub + 1) / n_sub)
        opts = {
            "abstol": scenario.run.atol,
            "reltol": scenario.run.rtol,
            "linear_multistep_method": "adams",
            "max_num_steps": 200000,
            "disable_internal_warnings": True,
        }
        self.F = ca.integrator(
            "cobra_mpc_plant", "cvodes", {"x": X, "p": u, "ode": ode}, 0.0, grid, opts
        )
        self.reset()

    def reset(self) -> None:
        self.t, self.u = 0.0, 0.0
        self.X = np.concatenate([self.scenario.initial_state(), [self.scenario.input.b0, 0.0]])

    def estimated_state(self):
        """(x (8), b, ḃ): the plant state, read directly (the model's own state)."""
        return self.X[:8].copy(), float(self.X[8]), float(self.X[9])

    def step(self, u: float, t_end: float) -> dict:
        _check_interval(self, t_end)
        xs = np.array(self.F(x0=self.X, p=u)["xf"])
        traj = np.hstack([self.X[:, None], xs])
        n = traj.shape[1] - 1
        times = self.t + (t_end - self.t) * np.arange(n + 1) / n
        self.X, self.t, self.u = traj[:, -1].copy(), t_end, u
        return self._outputs(traj[:, :-1], times[:-1], u)

    def _outputs(self, traj, times, u):
        from ..simulate import evaluate_outputs

        shape = np.vstack([traj[8], traj[9], np.full(traj.shape[1], u)])
        return evaluate_outputs(traj[:8], np.asarray(times), self.scenario, shape=shape)

    def measure(self) -> dict:
        return self._outputs(self.X[:, None], np.array([self.t]), self.u)

    def close(self) -> None:
        pass


class DiscretePlant:
    """The discrete ring of the scenario's engine (PyBullet's DiscreteRing or the TwinRing): the
    controller reads the hub's pose and rates through ``estimated_state()`` and its own
    commanded shape (b, ḃ).  ``b_range``: the band the controller may command (m)."""

    name = "discrete"

    def __init__(self, scenario: Scenario, control_dt: float, n_sub: int, b_range=None):
        self.scenario, self.control_dt, self.n_sub, self.b_range = (
            scenario,
            control_dt,
            n_sub,
            b_range,
        )
        self.ring = None
        self.reset()

    def reset(self) -> None:
        from cobra_sim.run import make_ring

        if self.ring is not None:
            self.ring.close()
        self.ring = make_ring(self.scenario, self.b_range)
        self.t = 0.0
        self.b, self.db = float(self.scenario.input.b0), 0.0
        self._first = self.ring.measure()

    def estimated_state(self):
        return np.asarray(self.ring.estimated_state(), dtype=float), self.b, self.db

    def step(self, u: float, t_end: float) -> dict:
        _check_interval(self, t_end)
        t0, b0, db0 = self.t, self.b, self.db

        def shape(t):
            s = t - t0
            return b0 + db0 * s + 0.5 * u * s * s, db0 + u * s, u

        rows = [self._first]  # the sample at t0, measured at the end of the previous interval
        for j in range(1, self.n_sub + 1):
            self.ring.step_to(t0 + (t_end - t0) * j / self.n_sub, shape)
            rows.append(self.ring.measure())
        self._first = rows.pop()  # the end sample starts the next interval
        self.t = t_end
        self.b, self.db = shape(t_end)[:2]
        cols = {k: np.array([r[k] for r in rows]) for k in rows[0]}
        cols["ddb"] = np.full(len(rows), u)
        return cols

    def measure(self) -> dict:
        return {k: np.array([v]) for k, v in self._first.items()}

    def clone(self) -> "DiscretePlant":
        """This plant at its state now, on a copy of its ring: its future under another input.
        The twin only (a PyBullet world is not copied): ValueError on another engine."""
        if not hasattr(self.ring, "clone"):
            raise ValueError(
                f"discrete.engine = {self.ring.engine!r}: only the twin's state can be copied"
            )
        plant = copy.copy(self)
        plant.ring = self.ring.clone()
        plant._first = dict(self._first)
        return plant

    @property
    def lift_off_time(self):
        """Start (s) of the first loss of contact of at least [discrete] lift_off_duration (5 ms
        by default), or None."""
        return self.ring.lift_off_time

    def close(self) -> None:
        self.ring.close()


def make_plant(name: str, scenario: Scenario, control_dt: float, b_range=None) -> Plant:
    """The plant ``name`` ("cascade" or "discrete"), sampled every run.output_dt."""
    n_sub = max(1, int(round(control_dt / scenario.run.output_dt)))
    if name == "cascade":
        return CascadePlant(scenario, control_dt, n_sub)
    if name == "discrete":
        return DiscretePlant(scenario, control_dt, n_sub, b_range)
    raise ValueError(f"plant = {name!r}; valid: cascade, discrete")
