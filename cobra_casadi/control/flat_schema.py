"""Where each key of the flat ``[mpc]`` table of earlier versions went in the nested schema.

Public entry points
-------------------
NEW_PLACE   {old key: its dotted new place}, and MOVED, the same as the error a file with an old
        key gets names it (``MPCSettings.MOVED``).
translate_flat(scenario)   a scenario table written with the flat [mpc] table (a record of
        earlier versions) in the nested schema.
"""

from __future__ import annotations

from ..settings import set_dotted

#: each key of the flat [mpc] table (before the nested schema): its dotted new place
#: (MPCSettings' dotted fields, or the scenario's sensor. and report. tables)
NEW_PLACE = {
    **{k: f"model.{k}" for k in ("mass_model", "posture", "posture_fit_tol", "rk_steps")},
    "patch_file": "model.identified_file",
    "patch_refresh": "model.couple_refresh",
    "patch_prepare_iterations": "solver.rti.prepare_iterations",
    **{
        f"{k}": f"cost.{k}"
        for k in (
            "w_heading",
            "w_terminal",
            "w_db",
            "w_ddb",
            "w_tilt_rate",
            "track_from_s",
            "ref_window_deg",
        )
    },
    **{
        k: f"limits.{k}"
        for k in (
            "b_min_frac",
            "b_max_frac",
            "db_max",
            "ddb_max",
            "jerk_max",
            "n_min_frac",
            "n_backoff_frac",
            "friction_mu",
            "actuator_force_frac",
            "tilt_max_deg",
            "path_checks",
            "force_checks",
        )
    },
    "solver": "solver.name",
    **{k: f"solver.{k}" for k in ("max_iter", "time_limit_s", "compile", "cache_dir")},
    "ipopt_options": "solver.ipopt",
    "qp_iter_max": "solver.hpipm.iter_max",
    "qp_mode": "solver.hpipm.mode",
    "qp_tol": "solver.hpipm.tol",
    "sqp_iterations": "solver.rti.iterations",
    **{
        f"rti_{k}": f"solver.rti.{k}"
        for k in ("damping", "state_damping", "trial_damping", "spin_step_max", "trial_skip")
    },
    **{k: f"estimation.{k}" for k in ("disturbance_tau_s", "slope_tau_s", "slope_start")},
    **{k: f"sensor.{k}" for k in ("noise_pose_deg", "noise_rate", "noise_slope_deg", "noise_seed")},
    **{k: f"report.{k}" for k in ("rms_from_s", "settle_band_deg", "reach_tol_deg")},
}
#: the ring_ twins: one field each now, whose default the prediction model brings
_RING_TWINS = (
    "w_terminal",
    "w_db",
    "w_ddb",
    "w_tilt_rate",
    "jerk_max",
    "rti_state_damping",
    "rti_trial_damping",
    "rti_spin_step_max",
    "rti_trial_skip",
)
#: the ring_ twins and the field each stood beside
_TWINS = {f"ring_{k}": k for k in (*_RING_TWINS, "horizon")}


def _place(dotted: str) -> str:
    """A dotted new place as the error names it: 'cost.w_db' -> '[mpc.cost] w_db',
    'sensor.noise_rate' -> '[sensor] noise_rate', 'solver.ipopt' -> 'the table
    [mpc.solver.ipopt]'."""
    if dotted == "solver.ipopt":
        return "the table [mpc.solver.ipopt]"
    table, _, key = dotted.rpartition(".")
    return f"[{table}] {key}" if table in ("sensor", "report") else f"[mpc.{table}] {key}"


#: where each key of the flat [mpc] table went, as the error a file with it gets names it
MOVED = {old: _place(dotted) for old, dotted in NEW_PLACE.items()}
for _old in _RING_TWINS:
    MOVED[f"ring_{_old}"] = (
        MOVED[_old] + " (one field for every prediction model; unset, it takes the model's "
        "default: cobra_casadi.control.predictions)"
    )
MOVED["ring_horizon"] = "[mpc] horizon (one field; unset, it takes the prediction model's)"


def translate_flat(scenario: dict) -> dict:
    """A scenario table written with the flat [mpc] table (a record of earlier versions, such
    as the base scenario in generated/ring_patch.json) in the nested schema: each key at its
    new place, the hub's noise in [sensor], the report windows in [report].  A field and its
    ring_ twin become one: the field left unset where the cascade model's value and the twin
    the ring model's default (what the record's defaults were), else an error naming both."""
    from .predictions import PREDICTION_MODELS

    flat = scenario.get("mpc")
    # (solver is a key of both schemas: a table in the nested one)
    if not isinstance(flat, dict) or not any(
        k in MOVED and not isinstance(v, dict) for k, v in flat.items()
    ):
        return scenario
    out = {k: v for k, v in scenario.items() if k != "mpc"}
    nested: dict = {}
    cascade, ring = PREDICTION_MODELS["cascade"], PREDICTION_MODELS["ring"]
    for key, value in flat.items():
        twin = _TWINS.get(key)
        dotted = NEW_PLACE.get(twin or key, twin or key)
        if twin is not None or dotted in cascade.defaults:
            default = (ring if twin is not None else cascade).value(dotted)
            if value != default:
                raise ValueError(
                    f"mpc.{key} = {value!r} is not the {'ring' if twin else 'cascade'} model's "
                    f"default {default!r}: set [{dotted.rpartition('.')[0] or 'mpc'}] "
                    f"{dotted.rpartition('.')[2]} for the prediction it was meant for"
                )
            continue
        set_dotted(out if dotted.split(".")[0] in ("sensor", "report") else nested, dotted, value)
    out["mpc"] = nested
    return out
