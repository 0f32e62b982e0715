"""The multi-step fit of the ring model's K (cobra_casadi.control.patch's docstring) to the
identification's runs, held out every 5th.

identify(scenario, settings, ...)     -> PatchModel: twin runs on the scenario, the fit.
identify_slopes(scenario, ...)        -> RingPatch: one identify per slope.
held_out_rms(scenario, model)         a model's held-out fit recomputed from its coefficients.
identification_settings(settings)     the settings of the identification's runs and fit.
"""

from __future__ import annotations

import math
import sys

import casadi as ca
import numpy as np

from ..control.model import NZ
from ..control.patch import (
    CLOSED_HEADING_RATE,
    CLOSED_SEED_OFFSET,
    CLOSED_STEP_DEG,
    FREE,
    IDENT_BAND_FRAC,
    IDENT_DB_MAX,
    IDENT_DDB_MAX,
    PATCH_FEATURES,
    RANDOMISED,
    TARGET,
    TARGET_SCALE,
    PatchModel,
    RingPatch,
    patch_correction,
)
from .runs import closed_runs, twin_runs


def _step_with(ocp, K):
    """One control interval of the corrected model with K symbolic (SX 3 × nf)."""
    from ..control.model import rk4

    z, u = ca.SX.sym("z", NZ), ca.SX.sym("u", 1)
    uu = ca.vertcat(u, 0)
    zdot = ocp.rhs_cascade(z, uu) + patch_correction(ocp, z, uu, K)
    f = ca.Function("f", [z, u, K], [zdot])
    zk, h = z, ocp.dt / ocp.settings.model.rk_steps
    for _ in range(ocp.settings.model.rk_steps):
        zk = rk4(lambda zz, uu_: f(zz, uu_, K), zk, u, h)
    return ca.Function("step_k", [z, u, K], [zk])


def _windows(runs, horizon: int, every: int):
    Z0, U, target = [], [], []
    for Z, Uk in runs:
        for i in range(0, len(Uk) - horizon + 1, every):
            Z0.append(Z[i])
            U.append(Uk[i : i + horizon])
            target.append(Z[i + 1 : i + horizon + 1][:, TARGET])
    return np.array(Z0), np.array(U), np.array(target)


def _free_to_K():
    """S with vec(K) = S k for the free entries k of K (FREE, casadi's column-major vec)."""
    idx = np.flatnonzero(FREE.T.ravel())
    S = np.zeros((FREE.size, len(idx)))
    S[idx, np.arange(len(idx))] = 1.0
    return S


def _residual_function(ocp, runs, horizon: int, every: int):
    """r(k): tilt and heading errors (deg) and spin-rate errors (SPIN_WEIGHT per rad/s) over
    every window, as functions of K's free entries k; J(k), its Jacobian (a function of its own:
    it costs tens of r's, and the fit asks for r alone at its trial steps); the window count."""
    nf = len(PATCH_FEATURES)
    K = ca.SX.sym("K", 3, nf)
    step = _step_with(ocp, K)
    S = ca.DM(_free_to_K())
    kv = ca.MX.sym("k", S.shape[1])
    Km = ca.reshape(ca.mtimes(S, kv), 3, nf)
    z0, uw = ca.MX.sym("z0", NZ), ca.MX.sym("u", horizon)
    zz, rows = z0, []
    for i in range(horizon):
        zz = step(zz, uw[i], Km)
        rows.append(zz[TARGET] * ca.DM(TARGET_SCALE))
    window = ca.Function("window", [z0, uw, kv], [ca.horzcat(*rows)])
    Z0, U, target = _windows(runs, horizon, every)
    W = len(Z0)
    out = window.map(W)(ca.DM(Z0.T), ca.DM(U.T), ca.repmat(kv, 1, W))
    err = ca.vec(out) - ca.DM((target * TARGET_SCALE).reshape(W * horizon * len(TARGET)))
    return ca.Function("r", [kv], [err]), ca.Function("J", [kv], [ca.jacobian(err, kv)]), W


def _rms(r) -> list:
    """RMS of the tilt (deg), heading (deg) and spin-rate (rad/s) errors of r."""
    e = np.asarray(r).reshape(-1, len(TARGET)) / TARGET_SCALE  # rad, rad, rad/s
    e[:, :2] = np.degrees(e[:, :2])
    return [float(v) for v in np.sqrt((e**2).mean(0))]


def _fit(ocp, sets: dict, regularisation: float):
    """K's free entries by multi-step prediction error over ``sets`` ({name: (runs, horizon,
    window every, weight)}, every 5th run of each held out): the least-squares solution and,
    per set, (r on the training runs, its Jacobian, r on the held-out runs, the set's scale,
    training windows, held-out windows)."""
    from scipy.optimize import least_squares

    parts = {}
    for name, (runs, horizon, every, weight) in sets.items():
        train = [r for i, r in enumerate(runs) if i % 5 != 1]
        test = [r for i, r in enumerate(runs) if i % 5 == 1]
        r_train, j_train, w_train = _residual_function(ocp, train, horizon, every)
        r_test, _, w_test = _residual_function(ocp, test, horizon, every)
        scale = weight / math.sqrt(w_train * horizon)
        parts[name] = (r_train, j_train, r_test, scale, w_train, w_test)
    n = int(FREE.sum())

    def fun(k):
        r = [np.array(p[0](k)).ravel() * p[3] for p in parts.values()]
        return np.concatenate([*r, regularisation * k])

    def jac(k):
        j = [np.array(p[1](k)) * p[3] for p in parts.values()]
        return np.vstack([*j, regularisation * np.eye(n)])

    return least_squares(fun, np.zeros(n), jac=jac, method="lm", max_nfev=100), parts


def _K(k) -> np.ndarray:
    """K (3 × len(PATCH_FEATURES)) of its free entries k (casadi's column-major vec)."""
    return (_free_to_K() @ k).reshape(len(PATCH_FEATURES), 3).T


def identification_settings(settings):
    """The settings the identification's open-loop runs and its fit use: ``settings`` with the
    cascade prediction, the angle mass model and the identification's wider shape envelope
    (IDENT_BAND_FRAC, IDENT_DB_MAX, IDENT_DDB_MAX)."""
    return settings.updated(
        {
            "prediction": "cascade",
            "model.mass_model": "angle",
            "limits.b_min_frac": IDENT_BAND_FRAC[0],
            "limits.b_max_frac": IDENT_BAND_FRAC[1],
            "limits.db_max": IDENT_DB_MAX,
            "limits.ddb_max": max(settings.limits.ddb_max, IDENT_DDB_MAX),
        }
    )


def held_out_rms(scenario, model, name: str = "randomised", progress: bool = False) -> dict:
    """The held-out fit of ``model`` (a PatchModel) recomputed from its coefficients: the
    held-out runs of its set ``name`` ("randomised" or "task") made again on the twin from
    ``model.identified_on`` (seeds, durations) on ``scenario`` (the one it was identified on),
    rolled out over the set's windows with K and with K = 0 (the cascade model).  Returns
    {"ring_held_out": [tilt, heading (deg), spin rate (rad/s)], "cascade_held_out": [...]},
    which ``model.fit[name]`` states: a changed coefficient, twin or cascade model shows as a
    difference."""
    from ..control.ocp import HeadingOCP

    settings = identification_settings(scenario.mpc)
    rec, fit = model.identified_on[name], model.fit[name]
    held = [i for i in range(rec["runs"]) if i % 5 == 1]
    # the task set starts from the scenario's own state, as identify makes it
    task = {}
    if name != "randomised":
        task = {"randomise": False, "hold": tuple(rec["hold_s"]), "held_every": rec["b_held_every"]}
    runs = twin_runs(
        scenario,
        settings,
        rec["runs"],
        rec["duration_s"],
        rec["seed"],
        progress,
        indices=held,
        **task,
    )
    ocp = HeadingOCP(scenario, settings)
    r, _, _ = _residual_function(ocp, runs, fit["horizon_steps"], fit["window_every"])
    k = model.K.T.ravel()[FREE.T.ravel()]  # _K's inverse: the free entries, column-major
    return {"ring_held_out": _rms(r(k)), "cascade_held_out": _rms(r(np.zeros_like(k)))}


def identify(
    scenario,
    settings,
    n_runs: int = 60,
    duration: float = 2.5,
    n_task_runs: int = 24,
    task_duration: float = 6.0,
    seed: int = 1000,
    horizon_steps: int = 10,
    task_horizon_steps: int = 40,
    task_weight: float = 3.0,
    task_hold_s=(0.2, 0.8),
    task_held_every: int = 4,
    n_closed_runs: int = 16,
    closed_horizon_steps: int = 60,
    closed_weight: float = 3.0,
    regularisation: float = 0.01,
    progress: bool = True,
    saved_runs=None,
) -> PatchModel:
    """Identify K (module docstring) from two sets of twin runs, every 5th run of each held out:
    ``n_runs`` of ``duration`` s from randomised starts, fitted over windows of
    ``horizon_steps`` intervals (the patch's fast response), and ``n_task_runs`` of
    ``task_duration`` s from the scenario's own start, fitted over windows of
    ``task_horizon_steps`` (the slow drift of the heading a controller must hold, which 0.5 s
    windows leave to the noise), weighted ``task_weight``; all on the scenario's slope
    (``identify_slopes`` for several).  With ``n_closed_runs`` > 0, a third set: that many
    closed loops of ``task_duration`` s steered by the controller on the first fit's model
    (``closed_runs``), over windows of ``closed_horizon_steps`` (the controller's horizon),
    weighted ``closed_weight``, and K fitted again on all three.  ``saved_runs``: {"randomised":
    ..., "task": ..., "closed": ...}, sets of runs made with the same arguments before (a refit
    without simulating)."""
    from ..control.ocp import HeadingOCP

    control_settings = settings
    settings = identification_settings(settings)
    ocp = HeadingOCP(scenario, settings)
    saved_runs = saved_runs or {}
    sets = {
        "randomised": (
            saved_runs.get("randomised")
            or twin_runs(scenario, settings, n_runs, duration, seed, progress),
            horizon_steps,
            5,
            1.0,
        ),
        "task": (
            saved_runs.get("task")
            or twin_runs(
                scenario,
                settings,
                n_task_runs,
                task_duration,
                seed + n_runs,
                progress,
                False,
                task_hold_s,
                task_held_every,
            ),
            task_horizon_steps,
            10,
            task_weight,
        ),
    }
    sol, parts = _fit(ocp, sets, regularisation)
    identified_on = {
        "engine": "twin",
        "held_out": "every 5th run of each set (i % 5 == 1)",
        "b_held": "every 4th run of each set (i % 4 == 0)",
        "randomised": {
            "runs": n_runs,
            "duration_s": duration,
            "seed": seed,
            "ranges": {key: [lo, hi] for key, lo, hi in RANDOMISED},
        },
        "task": {
            "runs": n_task_runs,
            "duration_s": task_duration,
            "seed": seed + n_runs,
            "hold_s": list(task_hold_s),
            "b_held_every": task_held_every,
        },
        "slope_deg": float(scenario.slope.angle_deg),
        "band_m": list(settings.band(scenario.ring.perimeter)),
        "db_max": IDENT_DB_MAX,
        "ddb_max": IDENT_DDB_MAX,
        "scenario": scenario.to_dict(),
    }
    first = None
    if n_closed_runs > 0:
        first = sol.x
        closed_seed = seed + CLOSED_SEED_OFFSET
        sets["closed"] = (
            saved_runs.get("closed")
            or closed_runs(
                scenario,
                control_settings,
                PatchModel(_K(first).tolist(), identified_on=identified_on),
                n_closed_runs,
                task_duration,
                closed_seed,
                progress,
            ),
            closed_horizon_steps,
            10,
            closed_weight,
        )
        identified_on["closed"] = {
            "runs": n_closed_runs,
            "duration_s": task_duration,
            "seed": closed_seed,
            "heading_rate_factor": list(CLOSED_HEADING_RATE),
            "step_deg": [-CLOSED_STEP_DEG, CLOSED_STEP_DEG],
            "hold_every": 4,
            "steered_by": "the first fit (randomised and task sets)",
        }
        sol, parts = _fit(ocp, sets, regularisation)
    k0 = np.zeros(int(FREE.sum()))
    fit = {
        "regularisation": regularisation,
        "least_squares": {"status": int(sol.status), "evaluations": int(sol.nfev)},
    }
    for name, (runs, horizon, every, weight) in sets.items():
        r_train, _, r_test, _, w_train, w_test = parts[name]
        rms = {
            "cascade_train": _rms(r_train(k0)),
            "cascade_held_out": _rms(r_test(k0)),
            "ring_train": _rms(r_train(sol.x)),
            "ring_held_out": _rms(r_test(sol.x)),
        }
        if first is not None:
            rms["first_fit_held_out"] = _rms(r_test(first))
        fit[name] = {
            "horizon_steps": horizon,
            "window_every": every,
            "weight": weight,
            "windows": {"train": w_train, "held_out": w_test},
            "rms_tilt_heading_deg_spin_rad_s": rms,
        }
    return PatchModel(_K(sol.x).tolist(), identified_on=identified_on, fit=fit)


def identify_slopes(scenario, settings, slopes_deg, progress: bool = True, **kwargs) -> RingPatch:
    """One ``identify`` per slope (deg; each on the scenario with that slope, the same runs'
    seeds and settings, ``kwargs``): the RingPatch of them, by increasing slope."""
    if "saved_runs" in kwargs:
        raise ValueError("identify_slopes: saved_runs are one slope's; refit with identify")
    models = []
    for slope in sorted(set(float(v) for v in slopes_deg)):
        if progress:
            print(f"slope {slope:g} deg", file=sys.stderr)
        sc = scenario.with_updates({"slope.angle_deg": slope})
        models.append(identify(sc, settings, progress=progress, **kwargs))
    return RingPatch(models)
