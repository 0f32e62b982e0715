"""Integrate the cascade model with CVODES and turn states into user-facing outputs.

Public entry points
-------------------
simulate(scenario) -> Trajectory     the CVODES run of one scenario (compiled model).
integrate_grid(scenario)             the bare CVODES states on the output grid (sweeps).
output_matrix(x, t, scenario)        cascade_outputs of states x (8×n) at times t, as a matrix.
evaluate_outputs(x, t, scenario)     the same as CSV-named columns (shared with MPC/discrete).
integrator(mass_model, times, rtol, atol)   the cached CVODES integrator these build.
"""

from __future__ import annotations

import time
import warnings

import casadi as ca
import numpy as np

from .model import load_model
from .scenario import Scenario
from .trajectory import CSV_COLUMNS, STATE_NAMES, SimulationError, Trajectory


def _params(scenario: Scenario):
    return np.array(scenario.params())


def output_matrix(x: np.ndarray, t: np.ndarray, scenario: Scenario, shape=None) -> np.ndarray:
    """``cascade_outputs`` (rows: the manifest's output_columns) of states x (8×n) at times t.

    ``shape`` (3×n: b, ḃ, b̈) defaults to the scenario's input signal at ``t``.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n = x.shape[1]
    if shape is None:
        sig = np.tile(np.array(scenario.signal_vector())[:, None], n)
        shape = np.vstack(
            [
                np.array(v)
                for v in load_model().mapped("shape_signal", n)(
                    np.asarray(t, dtype=float)[None, :], sig
                )
            ]
        )
    out = load_model().mapped(f"cascade_outputs_{scenario.ring.mass_model}", n)(
        x, shape, np.tile(_params(scenario)[:, None], n)
    )
    return np.vstack([np.array(out), np.asarray(shape)[2:3]])  # the last row is b-ddot


def evaluate_outputs(x: np.ndarray, t: np.ndarray, scenario: Scenario, shape=None) -> dict:
    """All CSV columns for states ``x`` (8×n) at times ``t`` (see output_matrix)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    out = output_matrix(x, t, scenario, shape)
    cols = dict(zip(load_model().output_columns + ["ddb"], out))
    cols["heading_deg"] = np.degrees(cols["heading"])
    cols["tilt_deg"] = np.degrees(cols["tilt"])
    cols.update(zip(STATE_NAMES, x))
    cols["t"] = np.asarray(t, dtype=float)
    return {name: cols[name] for name in CSV_COLUMNS}


_INTEGRATORS: dict = {}


def _dae(mass_model: str, scaled: bool):
    ode = load_model().function(f"cascade_ode_{mass_model}")
    t, x = ca.MX.sym("t"), ca.MX.sym("x", 8)
    if not scaled:
        p = ca.MX.sym("p", 9)
        return {"t": t, "x": x, "p": p, "ode": ode(t, x, p[:5], p[5:])}
    # Time s in [0, 1] maps to t_start + s h: one integrator serves any interval.
    p = ca.MX.sym("p", 11)
    return {"t": t, "x": x, "p": p, "ode": p[10] * ode(p[9] + t * p[10], x, p[:5], p[5:9])}


def integrator(mass_model: str, times: tuple | None, rtol: float, atol: float) -> ca.Function:
    """A cached CVODES integrator of ``cascade_ode_<mass_model>`` with outputs at ``times``;
    ``times=None`` gives the interval integrator (p = [signal, params, t_start, h], s in [0, 1]).

    Adams (non-stiff) with Newton iterations and the compiled Jacobian: measured fastest on the
    paper scenario (BDF took twice the right-hand-side evaluations).
    """
    key = (mass_model, times, rtol, atol)
    if key not in _INTEGRATORS:
        opts = {
            "abstol": atol,
            "reltol": rtol,
            "linear_multistep_method": "adams",
            "max_num_steps": 200000,
            "disable_internal_warnings": True,
        }
        t0, tout = (0.0, [1.0]) if times is None else (times[0], list(times[1:]))
        _INTEGRATORS[key] = ca.integrator(
            f"cobra_{mass_model}", "cvodes", _dae(mass_model, times is None), t0, tout, opts
        )
    return _INTEGRATORS[key]


def integrate_grid(scenario: Scenario, times: np.ndarray | None = None):
    """States (8×n) on ``times`` (default: the output grid) and CVODES statistics.

    Raises RuntimeError (CasADi's) when CVODES fails.
    """
    times = scenario.output_times() if times is None else times
    run = scenario.run
    x0 = scenario.initial_state()
    F = integrator(scenario.ring.mass_model, tuple(float(v) for v in times), run.rtol, run.atol)
    res = F(x0=x0, p=np.concatenate([scenario.signal_vector(), _params(scenario)]))
    return np.hstack([x0[:, None], np.array(res["xf"])]), F.stats()


def _advance(scenario: Scenario, t_start: float, t_end: float, x: np.ndarray) -> np.ndarray:
    """The state at t_end from x at t_start (the interval integrator)."""
    run = scenario.run
    F = integrator(scenario.ring.mass_model, None, run.rtol, run.atol)
    p = np.concatenate([scenario.signal_vector(), _params(scenario), [t_start, t_end - t_start]])
    return np.array(F(x0=x, p=p)["xf"]).ravel()


def _failure_point(scenario: Scenario, times: np.ndarray):
    """Re-integrate output step by step to find where CVODES fails; returns (states, time,
    message)."""
    xs = [scenario.initial_state()]
    for k in range(1, len(times)):
        try:
            xs.append(_advance(scenario, times[k - 1], times[k], xs[-1]))
        except RuntimeError as exc:
            return np.array(xs).T, float(times[k - 1]), str(exc).strip().splitlines()[-1]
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
    x_lo, x_hi = x[:, k - 1], x[:, k]
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        xm = _advance(scenario, lo, mid, x_lo)
        if evaluate_outputs(xm[:, None], np.array([mid]), scenario)["normal_force"][0] > 0:
            lo, x_lo = mid, xm
        else:
            hi, x_hi = mid, xm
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
    t_wall = time.perf_counter()
    failure = None
    try:
        x, stats = integrate_grid(scenario, times)
    except RuntimeError:
        x, t_reached, message = _failure_point(scenario, times)
        failure = (t_reached, message)
        times = times[: x.shape[1]]
        stats = {}
    wall = time.perf_counter() - t_wall
    cols = evaluate_outputs(x, times, scenario)
    loss_time, x_loss = _contact_loss(scenario, x, times, cols["normal_force"])
    if loss_time is not None and scenario.run.on_contact_loss == "stop":
        keep = times < loss_time
        at_loss = evaluate_outputs(x_loss, np.array([loss_time]), scenario)
        cols = {k: np.append(v[keep], at_loss[k]) for k, v in cols.items()}
        failure = None  # whatever CVODES did after contact was lost is outside the model
    elif loss_time is not None:
        warnings.warn(
            f"{scenario.name}: normal force crosses zero at t = {loss_time:.4f} s; "
            "the cascade model is not valid after it",
            RuntimeWarning,
            stacklevel=2,
        )
    if failure is not None:
        raise SimulationError(
            f"{scenario.name}: CVODES failed after t = {failure[0]:.6g} s of "
            f"{scenario.run.duration} s: {failure[1]}",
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
