"""Integrate the cascade model (or the patch model) with CVODES and turn states into
user-facing outputs.

Public entry points
-------------------
simulate(scenario, model) -> Trajectory   the CVODES run of one scenario (compiled model):
                                     model "cascade" (the paper's) or "patch" (the ring as a
                                     torus with its contact patch, reading the [discrete] law).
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

#: The prediction models simulate() integrates.
MODELS = ("cascade", "patch")
#: |tilt| (deg) beyond which a patch-model failure is reported as the ring lying down (the
#: twin's contact window is exceeded near 80 deg on the same runs)
LYING_TILT_DEG = 75.0
#: CVODES steps the patch model may take per output interval: ~4 per 10 ms on the paper run at
#: rtol 1e-8; functional iteration grinds in tiny steps as a falling ring lies down, and this
#: makes it fail there in seconds instead of minutes
PATCH_MAX_STEPS = 5000


def _params(scenario: Scenario, model: str = "cascade"):
    if model == "patch":
        return np.concatenate([scenario.params(), scenario.discrete.vector])
    return np.array(scenario.params())


def _check_model(model: str) -> None:
    if model not in MODELS:
        raise ValueError(f"model must be one of {', '.join(MODELS)}, got {model!r}")


def output_matrix(
    x: np.ndarray, t: np.ndarray, scenario: Scenario, shape=None, model: str = "cascade"
) -> np.ndarray:
    """``cascade_outputs`` (rows: the manifest's output_columns) of states x (8×n) at times t;
    with model "patch", ``patch_outputs`` (those rows, then PATCH_COLUMNS).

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
    if model == "patch":
        par = _params(scenario, model)
        out = load_model().mapped(f"patch_outputs_{scenario.ring.mass_model}", n)(
            x, shape, np.tile(par[:4, None], n), np.tile(par[4:, None], n)
        )
    else:
        out = load_model().mapped(f"cascade_outputs_{scenario.ring.mass_model}", n)(
            x, shape, np.tile(_params(scenario)[:, None], n)
        )
    return np.vstack([np.array(out), np.asarray(shape)[2:3]])  # the last row is b-ddot


def evaluate_outputs(
    x: np.ndarray, t: np.ndarray, scenario: Scenario, shape=None, model: str = "cascade"
) -> dict:
    """All CSV columns for states ``x`` (8×n) at times ``t`` (see output_matrix); the patch
    model adds its PATCH_COLUMNS."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    out = output_matrix(x, t, scenario, shape, model)
    extra = list(load_model().manifest.get("patch_columns", ())) if model == "patch" else []
    cols = dict(zip(load_model().output_columns + extra + ["ddb"], out))
    cols["heading_deg"] = np.degrees(cols["heading"])
    cols["tilt_deg"] = np.degrees(cols["tilt"])
    cols.update(zip(STATE_NAMES, x))
    cols["t"] = np.asarray(t, dtype=float)
    return {name: cols[name] for name in [*CSV_COLUMNS, *extra]}


_INTEGRATORS: dict = {}


def _dae(mass_model: str, scaled: bool, model: str = "cascade"):
    t, x = ca.MX.sym("t"), ca.MX.sym("x", 8)
    if model == "patch":
        ode = _patch_ode(mass_model)
        n = 17  # signal (5), params (4), discrete (8)

        def rhs(time, p):
            return ode(time, x, p[:5], p[5:9], p[9:17])
    else:
        ode = load_model().function(f"cascade_ode_{mass_model}")
        n = 9

        def rhs(time, p):
            return ode(time, x, p[:5], p[5:9])

    if not scaled:
        p = ca.MX.sym("p", n)
        return {"t": t, "x": x, "p": p, "ode": rhs(t, p)}
    # Time s in [0, 1] maps to t_start + s h: one integrator serves any interval.
    p = ca.MX.sym("p", n + 2)
    return {"t": t, "x": x, "p": p, "ode": p[n + 1] * rhs(p[n] + t * p[n + 1], p)}


def _patch_ode(mass_model: str) -> ca.Function:
    """The compiled patch_ode with finite-difference derivatives for CVODES' Newton iterations:
    its compiled Jacobian (the nested Newton solves of the patch, differentiated) took over six
    minutes to compile."""
    return load_model().fd_function(f"patch_ode_{mass_model}")


def integrator(
    mass_model: str, times: tuple | None, rtol: float, atol: float, model: str = "cascade"
) -> ca.Function:
    """A cached CVODES integrator of ``cascade_ode_<mass_model>`` (or ``patch_ode_``) with
    outputs at ``times``; ``times=None`` gives the interval integrator (p = [signal, params,
    (discrete,) t_start, h], s in [0, 1]).

    Adams (non-stiff) with Newton iterations for the cascade model with its compiled Jacobian:
    measured fastest on the paper scenario (BDF took twice the right-hand-side evaluations).  The
    patch model is not stiff either, and has no compiled Jacobian: Adams with functional
    (fixed-point) iteration needs none, and took 91 ms against Newton's 436 ms on the paper run
    at rtol 1e-8 (its finite-difference Jacobian costs 16 evaluations of the right-hand side),
    98 ms against 525 ms on the ground k 1e5, c 1e2, with the same heading at 4 s to 1e-6 deg
    (docs/guide/model.md).
    """
    key = (model, mass_model, times, rtol, atol)
    if key not in _INTEGRATORS:
        opts = {
            "abstol": atol,
            "reltol": rtol,
            "linear_multistep_method": "adams",
            "nonlinear_solver_iteration": "functional" if model == "patch" else "newton",
            "max_num_steps": PATCH_MAX_STEPS if model == "patch" else 200000,
            "disable_internal_warnings": True,
        }
        t0, tout = (0.0, [1.0]) if times is None else (times[0], list(times[1:]))
        _INTEGRATORS[key] = ca.integrator(
            f"cobra_{model}_{mass_model}",
            "cvodes",
            _dae(mass_model, times is None, model),
            t0,
            tout,
            opts,
        )
    return _INTEGRATORS[key]


def integrate_grid(scenario: Scenario, times: np.ndarray | None = None, model: str = "cascade"):
    """States (8×n) on ``times`` (default: the output grid) and CVODES statistics.

    Raises RuntimeError (CasADi's) when CVODES fails.
    """
    times = scenario.output_times() if times is None else times
    run = scenario.run
    x0 = scenario.initial_state()
    F = integrator(
        scenario.ring.mass_model, tuple(float(v) for v in times), run.rtol, run.atol, model
    )
    res = F(x0=x0, p=np.concatenate([scenario.signal_vector(), _params(scenario, model)]))
    return np.hstack([x0[:, None], np.array(res["xf"])]), F.stats()


def _advance(
    scenario: Scenario, t_start: float, t_end: float, x: np.ndarray, model: str = "cascade"
) -> np.ndarray:
    """The state at t_end from x at t_start (the interval integrator)."""
    run = scenario.run
    F = integrator(scenario.ring.mass_model, None, run.rtol, run.atol, model)
    p = np.concatenate(
        [scenario.signal_vector(), _params(scenario, model), [t_start, t_end - t_start]]
    )
    return np.array(F(x0=x, p=p)["xf"]).ravel()


def _failure_point(scenario: Scenario, times: np.ndarray, model: str = "cascade"):
    """Re-integrate output step by step to find where CVODES fails; returns (states, time,
    message)."""
    xs = [scenario.initial_state()]
    for k in range(1, len(times)):
        try:
            xs.append(_advance(scenario, times[k - 1], times[k], xs[-1], model))
        except RuntimeError as exc:
            return np.array(xs).T, float(times[k - 1]), str(exc).strip().splitlines()[-1]
    return np.array(xs).T, float(times[-1]), ""


def _contact_loss(
    scenario: Scenario, x: np.ndarray, t: np.ndarray, normal: np.ndarray, model: str = "cascade"
):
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
        xm = _advance(scenario, lo, mid, x_lo, model)
        at_mid = evaluate_outputs(xm[:, None], np.array([mid]), scenario, model=model)
        if at_mid["normal_force"][0] > 0:
            lo, x_lo = mid, xm
        else:
            hi, x_hi = mid, xm
    return hi, x_hi[:, None]


def simulate(scenario: Scenario, model: str = "cascade") -> Trajectory:
    """Integrate ``scenario`` with CVODES on the compiled cascade model, or with ``model =
    "patch"`` on the patch model (the contact law from the scenario's [discrete] table).

    Outputs on the scenario's output_dt grid.  If the normal force crosses zero the run ends
    there (on_contact_loss = "stop", the default) or goes on with a warning ("warn"); the time
    is in ``Trajectory.contact_loss_time``.  Raises SimulationError if CVODES fails.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"simulate() takes a Scenario, got {type(scenario).__name__}")
    _check_model(model)
    times = scenario.output_times()
    t_wall = time.perf_counter()
    failure = None
    try:
        x, stats = integrate_grid(scenario, times, model)
    except RuntimeError:
        x, t_reached, message = _failure_point(scenario, times, model)
        failure = (t_reached, message)
        times = times[: x.shape[1]]
        stats = {}
    wall = time.perf_counter() - t_wall
    cols = evaluate_outputs(x, times, scenario, model=model)
    loss_time, x_loss = _contact_loss(scenario, x, times, cols["normal_force"], model)
    if loss_time is not None and scenario.run.on_contact_loss == "stop":
        keep = times < loss_time
        at_loss = evaluate_outputs(x_loss, np.array([loss_time]), scenario, model=model)
        cols = {k: np.append(v[keep], at_loss[k]) for k, v in cols.items()}
        failure = None  # whatever CVODES did after contact was lost is outside the model
    elif loss_time is not None:
        warnings.warn(
            f"{scenario.name}: normal force crosses zero at t = {loss_time:.4f} s; "
            f"the {model} model is not valid after it",
            RuntimeWarning,
            stacklevel=2,
        )
    if failure is not None:
        lying = ""
        if model == "patch" and abs(cols["tilt_deg"][-1]) > LYING_TILT_DEG:
            lying = (
                f" (tilt {cols['tilt_deg'][-1]:.1f} deg: the ring lies down, where the patch's "
                "curvature radius a^2/(b sin theta) diverges and the model ends)"
            )
        raise SimulationError(
            f"{scenario.name}: CVODES failed after t = {failure[0]:.6g} s of "
            f"{scenario.run.duration} s{lying}: {failure[1]}",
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
    return Trajectory(
        scenario=scenario, columns=cols, model=model, contact_loss_time=loss_time, stats=solver
    )
