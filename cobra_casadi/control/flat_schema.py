"""Where each key of the flat ``[mpc]`` table of earlier versions went in the nested schema.

Public entry points
-------------------
MOVED   {old key: its new place}, which ``MPCSettings`` (its ``MOVED``) names in the error a
        file with an old key gets.
"""

from __future__ import annotations

#: where each key of the flat [mpc] table (before the nested schema) went
MOVED = {
    **{k: f"[mpc.model] {k}" for k in ("mass_model", "posture", "posture_fit_tol", "rk_steps")},
    "patch_file": "[mpc.model] identified_file",
    "patch_refresh": "[mpc.model] couple_refresh",
    "patch_prepare_iterations": "[mpc.solver.rti] prepare_iterations",
    **{
        k: f"[mpc.cost] {k}"
        for k in ("w_heading", "w_terminal", "w_db", "w_ddb", "w_tilt_rate", "track_from_s")
    },
    "ref_window_deg": "[mpc.cost] ref_window_deg",
    **{
        k: f"[mpc.limits] {k}"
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
    "solver": "[mpc.solver] name",
    **{k: f"[mpc.solver] {k}" for k in ("max_iter", "time_limit_s", "compile", "cache_dir")},
    "ipopt_options": "the table [mpc.solver.ipopt]",
    "qp_iter_max": "[mpc.solver.hpipm] iter_max",
    "qp_mode": "[mpc.solver.hpipm] mode",
    "qp_tol": "[mpc.solver.hpipm] tol",
    "sqp_iterations": "[mpc.solver.rti] iterations",
    **{
        f"rti_{k}": f"[mpc.solver.rti] {k}"
        for k in ("damping", "state_damping", "trial_damping", "spin_step_max", "trial_skip")
    },
    **{k: f"[mpc.estimation] {k}" for k in ("disturbance_tau_s", "slope_tau_s", "slope_start")},
    **{
        k: f"[sensor] {k}"
        for k in ("noise_pose_deg", "noise_rate", "noise_slope_deg", "noise_seed")
    },
    **{k: f"[report] {k}" for k in ("rms_from_s", "settle_band_deg", "reach_tol_deg")},
}
# the ring_ twins: one field each now, whose default the prediction model brings
for _old in (
    "w_terminal",
    "w_db",
    "w_ddb",
    "w_tilt_rate",
    "jerk_max",
    "rti_state_damping",
    "rti_trial_damping",
    "rti_spin_step_max",
    "rti_trial_skip",
):
    MOVED[f"ring_{_old}"] = (
        MOVED[_old] + " (one field for every prediction model; unset, it takes the model's "
        "default: cobra_casadi.control.predictions)"
    )
MOVED["ring_horizon"] = "[mpc] horizon (one field; unset, it takes the prediction model's)"
