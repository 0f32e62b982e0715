"""Integrate the cascade model with CVODES and turn states into user-facing outputs.

Public entry points
-------------------
simulate(scenario) -> Trajectory     the CVODES run of one scenario (compiled model).
Trajectory                           arrays named as trajectory.csv's columns, plus summary().
CSV_COLUMNS                          the column order of trajectory.csv.
evaluate_outputs(x, t, scenario)     outputs of states x (8×n) at times t (shared with MPC/discrete).
SimulationError                      CVODES failed: carries the time reached and the message.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .model import load_model
from .scenario import Scenario

#: trajectory.csv: the required columns first, then the raw state, then extras.
CSV_COLUMNS = (
    "t", "heading_deg", "tilt_deg", "spin_rate", "heading_rate", "tilt_rate",
    "com_x", "com_y", "com_z", "contact_x", "contact_y", "speed", "a", "b",
    "normal_force", "friction_x", "friction_y", "friction_ratio",
    "theta", "psi", "phi", "dtheta", "dpsi", "dphi", "pc_x", "pc_y",
    "da", "db", "ddb", "I1", "I2", "I3", "kinetic_energy", "potential_energy",
)
UNITS = {
    "t": "s", "heading_deg": "deg", "tilt_deg": "deg", "spin_rate": "rad/s", "heading_rate": "rad/s",
    "tilt_rate": "rad/s", "com_x": "m", "com_y": "m", "com_z": "m", "contact_x": "m", "contact_y": "m",
    "speed": "m/s", "a": "m", "b": "m", "normal_force": "N", "friction_x": "N", "friction_y": "N",
    "friction_ratio": "1", "da": "m/s", "db": "m/s", "ddb": "m/s^2", "I1": "kg m^2", "I2": "kg m^2",
    "I3": "kg m^2", "kinetic_energy": "J", "potential_energy": "J",
}
STATE_NAMES = ("theta", "psi", "phi", "dtheta", "dpsi", "dphi", "pc_x", "pc_y")


class SimulationError(RuntimeError):
    """CVODES failed; ``time_reached`` (s) is the last output time it got to."""

    def __init__(self, message: str, time_reached: float):
        super().__init__(message)
        self.time_reached = time_reached


@dataclass
class Trajectory:
    """A run: ``columns`` maps every CSV column name to an array over the output times."""

    scenario: Scenario
    columns: dict
    model: str = "cascade"
    contact_loss_time: float | None = None
    stats: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    def __len__(self) -> int:
        return len(self.t)

    def summary(self) -> dict:
        c = self.columns
        k_min = int(np.argmin(c["normal_force"]))
        path = np.hypot(np.diff(c["com_x"]), np.diff(c["com_y"])).sum()
        out = {
            "scenario": self.scenario.name,
            "model": self.model,
            "mass_model": self.scenario.ring.mass_model,
            "duration": float(c["t"][-1]),
            "final_heading_deg": float(c["heading_deg"][-1]),
            "final_tilt_deg": float(c["tilt_deg"][-1]),
            "heading_change_deg": float(c["heading_deg"][-1] - c["heading_deg"][0]),
            "distance_travelled_m": float(path),
            "min_normal_force_N": float(c["normal_force"][k_min]),
            "min_normal_force_time_s": float(c["t"][k_min]),
            "max_friction_ratio": float(np.nanmax(c["friction_ratio"])),
            "contact_loss_time_s": self.contact_loss_time,
            "solver": self.stats,
        }
        return out


def _params(scenario: Scenario):
    return np.array(scenario.params())


def evaluate_outputs(x: np.ndarray, t: np.ndarray, scenario: Scenario, shape=None) -> dict:
    """All CSV columns for states ``x`` (8×n) at times ``t``.

    ``shape`` (3×n: b, ḃ, b̈) defaults to the scenario's input signal at ``t``.
    """
    model = load_model()
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n = x.shape[1]
    if shape is None:
        b, db, ddb = model.function("shape_signal").map(n)(t[None, :], np.tile(np.array(scenario.signal_vector())[:, None], n))
        shape = np.vstack([np.array(b), np.array(db), np.array(ddb)])
    f = model.function(f"cascade_outputs_{scenario.ring.mass_model}").map(n)
    out = np.array(f(x, shape, np.tile(_params(scenario)[:, None], n)))
    cols = dict(zip(model.output_columns, out))
    result = {"t": np.asarray(t, dtype=float)}
    for name in CSV_COLUMNS[1:]:
        if name == "heading_deg":
            result[name] = np.degrees(cols["heading"])
        elif name == "tilt_deg":
            result[name] = np.degrees(cols["tilt"])
        elif name in STATE_NAMES:
            result[name] = x[STATE_NAMES.index(name)]
        elif name == "ddb":
            result[name] = np.asarray(shape[2]).ravel()
        else:
            result[name] = cols[name]
    return result


_INTEGRATORS: dict = {}


def integrator(mass_model: str, times: tuple, rtol: float, atol: float) -> ca.Function:
    """A cached CVODES integrator of ``cascade_ode_<mass_model>`` with outputs at ``times``.

    Adams (non-stiff) with Newton iterations and the compiled Jacobian: measured fastest on the
    paper scenario (BDF took twice the right-hand-side evaluations).
    """
    key = (mass_model, times, rtol, atol)
    if key not in _INTEGRATORS:
        ode = load_model().function(f"cascade_ode_{mass_model}")
        t, x, p = ca.MX.sym("t"), ca.MX.sym("x", 8), ca.MX.sym("p", 9)
        dae = {"t": t, "x": x, "p": p, "ode": ode(t, x, p[:5], p[5:])}
        opts = {"abstol": atol, "reltol": rtol, "linear_multistep_method": "adams",
                "max_num_steps": 200000, "disable_internal_warnings": True}
        _INTEGRATORS[key] = ca.integrator(f"cobra_{mass_model}", "cvodes", dae, times[0], list(times[1:]), opts)
    return _INTEGRATORS[key]


def _integrate(scenario: Scenario, times: np.ndarray, x0: np.ndarray):
    run = scenario.run
    F = integrator(scenario.ring.mass_model, tuple(float(v) for v in times), run.rtol, run.atol)
    p = np.concatenate([scenario.signal_vector(), _params(scenario)])
    res = F(x0=x0, p=p)
    return np.hstack([x0[:, None], np.array(res["xf"])]), F.stats()


def _failure_point(scenario: Scenario, times: np.ndarray, x0: np.ndarray):
    """Re-integrate output step by step to find where CVODES fails; returns (states, time, message)."""
    xs = [x0]
    for k in range(1, len(times)):
        try:
            x_next, _ = _integrate(scenario, times[k - 1:k + 1], xs[-1])
        except RuntimeError as exc:
            return np.array(xs).T, float(times[k - 1]), str(exc).strip().splitlines()[-1]
        xs.append(x_next[:, -1])
    return np.array(xs).T, float(times[-1]), ""


def _contact_loss(scenario: Scenario, x: np.ndarray, t: np.ndarray, normal: np.ndarray):
    """First time the normal force crosses zero, refined by bisection on the integrator."""
    bad = np.nonzero(normal <= 0)[0]
    if bad.size == 0:
        return None, None
    k = int(bad[0])
    if k == 0:
        return 0.0, x[:, :1]
    lo, hi = float(t[k - 1]), float(t[k])
    x_lo = x[:, k - 1]
    x_hi = x[:, k]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        xm, _ = _integrate(scenario, np.array([lo, mid]), x_lo)
        nm = evaluate_outputs(xm[:, -1:], np.array([mid]), scenario)["normal_force"][0]
        if nm > 0:
            lo, x_lo = mid, xm[:, -1]
        else:
            hi, x_hi = mid, xm[:, -1]
        if hi - lo < 1e-9:
            break
    return hi, x_hi[:, None]


def simulate(scenario: Scenario) -> Trajectory:
    """Integrate ``scenario`` with CVODES on the compiled cascade model.

    Outputs on the scenario's output_dt grid.  If the normal force crosses zero the run ends
    there (on_contact_loss = "stop", the default) or goes on with a warning ("warn"); the time
    is in ``Trajectory.contact_loss_time``.  Raises SimulationError if CVODES fails.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"simulate() takes a Scenario, got {type(scenario).__name__}")
    times = scenario.output_times()
    x0 = scenario.initial_state()
    t_wall = time.perf_counter()
    failure = None
    try:
        x, stats = _integrate(scenario, times, x0)
    except RuntimeError:
        x, t_reached, message = _failure_point(scenario, times, x0)
        failure = (t_reached, message)
        times = times[: x.shape[1]]
        stats = {}
    wall = time.perf_counter() - t_wall
    cols = evaluate_outputs(x, times, scenario)
    loss_time, x_loss = _contact_loss(scenario, x, times, cols["normal_force"])
    if loss_time is not None and scenario.run.on_contact_loss == "stop":
        keep = times < loss_time
        x = np.hstack([x[:, keep], x_loss])
        times = np.append(times[keep], loss_time)
        cols = evaluate_outputs(x, times, scenario)
        failure = None  # whatever CVODES did after contact was lost is outside the model
    elif loss_time is not None:
        warnings.warn(f"{scenario.name}: normal force crosses zero at t = {loss_time:.4f} s; "
                      "the cascade model is not valid after it", RuntimeWarning, stacklevel=2)
    if failure is not None:
        raise SimulationError(
            f"{scenario.name}: CVODES failed after t = {failure[0]:.6g} s of {scenario.run.duration} s: {failure[1]}",
            failure[0],
        )
    solver = {
        "integrator": "cvodes (adams)",
        "steps": int(stats.get("nsteps", 0)),
        "rhs_evaluations": int(stats.get("nfevals", 0)),
        "jacobian_evaluations": int(stats.get("nlinsetups", 0)),
        "wall_time_s": wall,
        "compiled": load_model().compiled,
    }
    return Trajectory(scenario=scenario, columns=cols, contact_loss_time=loss_time, stats=solver)
