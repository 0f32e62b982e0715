"""Settings of the heading controller: the scenario's [mpc] table, and every tuning constant.

Public entry points: MPCSettings (the [mpc] table; ``check(scenario)``), goal_task(scenario)
(the goals' task), SOLVERS, POSTURES,
QP_MODES, and the named constants below, each with its reason.

Every field has a default chosen from measurement (docs/mpc.md); a TOML ``[mpc]`` table may set
any of them, unknown keys are rejected with the list of valid ones.  ``check(scenario)`` rejects
settings that cannot work for a given ring and slope (an empty b band, N_min at or above
m g cos α, ...) before anything runs.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

from cobra_build import MASS_MODELS

SOLVERS = ("rti", "ipopt", "fatrop")
POSTURES = ("fit", "exact")
PREDICTIONS = ("", "cascade", "ring", "patch")
#: the prediction models of the ring's contact patch: the fitted one and the derived one share
#: the ring_ settings (both predict the same patch-resisted ring)
PATCH_PREDICTIONS = ("ring", "patch")
QP_MODES = ("speed_abs", "speed", "balance", "robust")
SLOPE_STARTS = ("measured", "scenario")

#: HPIPM replaces infinite bounds by this; its default 1e8 left the interior point unconverged
#: after 100 iterations, 1e4 (far beyond any step of the scaled QP) converged in ~10.
QP_INF = 1e4
#: penalty on the path constraints' slack (per stage, scaled units): exact for multipliers below it
W_SLACK = 100.0
#: the cost weights, the RTI's weights on the states' steps (and its trial's) and the applied
#: input's jerk bound, set apart for the ring prediction model (``ring_`` + name)
RING_WEIGHTS = (
    "w_terminal",
    "w_db",
    "w_ddb",
    "w_tilt_rate",
    "rti_state_damping",
    "rti_trial_damping",
    "rti_spin_step_max",
    "rti_trial_skip",
    "jerk_max",
)
#: hard bound on |θ̇| and |ψ̇| in the OCP (rad/s): far beyond anything the ring does (|θ̇| stays
#: below ~3 rad/s, |ψ̇| below ~2 rad/s in every run measured), it keeps linearised plans sane
RATE_BOX = 10.0
#: and on |φ̇| (rad/s): the spin reaches ~30 rad/s at 6 s, a 5 s plan's end ~70; beyond this
#: box rollouts and QP steps of a plan gone astray produced 1e59 values and NaN QP data
SPIN_BOX = 200.0
#: a hard tilt box, min(HARD_TILT_MAX_DEG, tilt_max_deg + HARD_TILT_MARGIN_DEG), well beyond the
#: soft bound, keeps iterates away from the Euler singularity of the ring lying flat (θ = 0, π)
HARD_TILT_MAX_DEG, HARD_TILT_MARGIN_DEG = 80.0, 30.0
#: iteration limit of the initial (cold) IPOPT solve before the loop starts
INIT_MAX_ITER = 500
#: with the "patch" prediction: cold solves after the first, each on the couples linearised
#: along the previous one's plan (the couple's linearisation moves with the plan)
INIT_RELINEARISE = 2
#: b (m) or ḃ (m/s) beyond their bounds that the shape checks still count as inside (rounding)
SHAPE_TOL = 1e-9
#: candidate b̈ values (evenly spaced over ±ddb_max) the shape check tries when the plan's
#: fails: 0.005 m/s² apart at ddb_max = 5
SHAPE_GRID = 2001
#: candidate b̈ values the safety filter tries when the plan's fails its force check, and the
#: bisection steps from the best of them toward the plan's (to ~0.02 m/s²)
FORCE_GRID = 61
FORCE_BISECTIONS = 6
#: points over the b band of the actuators' end-load table behind SafetyFilter.shape_floor
ACTUATOR_GRID = 2001
#: IPOPT's options for the closed loop's NLP solves (ipopt solver, and the cold start of rti):
#: the warm start needs small bound and multiplier pushes and a small initial barrier (the
#: default mu_init 0.1 left good guesses for worse minima; docs/mpc.md); [mpc] ipopt_options
#: overrides or adds entries
#: IPOPT for the reachability OCPs (cold, open-loop solves of up to 80 intervals: 1000 iterations)
REACH_IPOPT_OPTIONS = {"print_level": 0, "sb": "yes", "max_iter": 1000, "tol": 1e-6}
#: the posture fit: the band padded by this fraction each side (the OCP keeps b inside the
#: band, its iterates may step a little out), checked at POSTURE_FIT_CHECKS points, with the
#: lowest even Chebyshev degree in POSTURE_FIT_DEGREES that reaches posture_fit_tol
POSTURE_FIT_PAD = 0.02
POSTURE_FIT_CHECKS = 401
POSTURE_FIT_DEGREES = range(8, 61, 2)
#: b̈ (m/s²) beyond which a failed plan's inputs are clipped before they are rolled out again
#: (the slack's upper bound is infinite)
FALLBACK_U_MAX = 1e3
#: the goals' heading-error window: RMS over t >= 2 s (issue 5's goals; rms_from_s is the setting)
GOAL_RMS_FROM_S = 2.0


def goal_task(scenario):
    """The scenario as the goals pose the task: the heading counts from GOAL_RMS_FROM_S on, in
    the controller's cost (``track_from_s``) as in the goals' RMS and the whole-run optimum."""
    return scenario.with_updates({"mpc.track_from_s": GOAL_RMS_FROM_S})


IPOPT_OPTIONS = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-6,
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-6,
    "warm_start_bound_frac": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "warm_start_slack_bound_push": 1e-6,
    "warm_start_slack_bound_frac": 1e-6,
    "mu_init": 1e-3,
}


@dataclass(frozen=True)
class MPCSettings:
    """Heading NMPC settings (SI units unless the name says otherwise).

    Timing
      control_dt: control interval (s); the input b̈ is held constant over it.
      horizon: prediction horizon (intervals); horizon·control_dt is the look-ahead (s).
      ring_horizon: the horizon with the ring prediction model (intervals): its patch correction
        is identified over 0.5 s and 2 s windows, and beyond ~3 s its plans are extrapolations
        (on the twin, step:-10 with an earlier fit, tracking from the start: N = 60 0.72°, no
        QP failure, solve median 3.8 ms; N = 80 0.69° with 22 failed QPs; N = 100 1.29° with
        38, NaN in the last nodes' data).
      rk_steps: explicit RK4 steps per control interval in the prediction model.
      path_checks: points per control interval (the node and every rk_steps/path_checks RK
        steps after it) where the OCP enforces N ≥ N_min; must divide rk_steps.  1 = the
        nodes only.
      force_checks: the input about to be applied is checked on the prediction model at
        force_checks + 1 evenly spaced points over its interval for N ≥ N_min and |F_t| ≤ μ N;
        if the plan's b̈ fails, the closest b̈ that passes is applied (a safety filter behind the
        OCP's rows, which hold at the path_checks points only).  0 = no check.
    Model
      mass_model: "" (the scenario's ring.mass_model on the cascade plant, "angle" on the discrete
        ring, which is built of equal lumps at equal hub angles), "arc" or "angle".
      posture: "fit" (Chebyshev fit of the generated posture Function over the b band: the same
        derivation output, about 4x fewer operations) or "exact" (the generated Function itself).
      posture_fit_tol: relative accuracy the fit must reach on the inertias over the band.
      prediction: "" ("cascade" on the cascade plant, "ring" on the discrete ring), "cascade"
        (the generated cascade model), "ring" (the cascade model plus the contact patch's
        correction identified from the twin, cobra_casadi.control.patch) or "patch" (the
        derived patch model on the scenario's [discrete] contact law, its couple linearised
        along the plan, cobra_casadi.control.couple; the ring_ settings apply to it too).
      patch_file: the identified patch model ("" = generated/ring_patch.json, `make identify`).
      patch_refresh: with prediction "patch", the stages whose couple is re-linearised per
        control step (0 = all; n: the first n // 2, the new last one and a window cycling
        through the rest, the others kept from the last step, shifted).  They are linearised in
        the preparation phase, after the input is out (two compiled calls per stage): all 60
        took ~8 ms of the 50 ms step in the twin's loops and leave the solve time as it is.
      patch_prepare_iterations: with prediction "patch" and the rti solver, the QPs of the
        preparation phase: each solves on the fresh couples from the plan's prediction of the
        next measurement, and the couples are re-linearised along its solution.  Without it a
        real-time iteration solves on the couples of the plan before, a step behind where the
        plan moves most.  1 (~20 ms of the step with every stage): twin hold 0.125° (0:
        0.150°), the robustness table's hold at heading rate -50 % 0.20° (0: 0.67°;
        docs/mpc.md).
    Constraints (at every node)
      b_min_frac, b_max_frac: b band as fractions of P/4: the realistic envelope, b in
        [0.10, 0.30] m on the paper's ring (the paper's input stays in [0.15, 0.25] m; below
        0.10 m the ring lies almost flat (contact curvature radius 1.4 m), above 0.30 m it stands
        on an end whose curvature radius falls from 14 cm to 4 cm at 0.36 m, where 150 elements
        form a coarse polygon and bounce).
      db_max: |ḃ| bound (m/s), 0.5: the paper's input peaks at 0.385 m/s.
      ddb_max: |b̈| bound (m/s²), the input, 5: the paper's input peaks at 5.0 m/s²; at
        10 m/s² the twin's 10 ms-mean normal force fell to 2 N on both steps (the first ring
        model, N = 100; docs/mpc.md).
      jerk_max: bound on the applied b̈'s change from one interval to the next, |Δb̈| ≤
        jerk_max · control_dt (m/s³; 0 = none), from b̈ = 0 before the first interval.  The
        safety filter clips the plan's b̈ to it before its own checks; where the clipped b̈
        fails them, the b̈ that passes may lie outside the bound.  The OCP does not see it.
      ring_jerk_max: jerk_max with the ring prediction model, 100 (5 m/s² per 50 ms, half the
        b̈ range).  Without it the plans' b̈ runs bang-bang (±5 m/s², ~5 Hz) near the band's top
        on step:+10, the ring model's N is optimistic after a jump of b̈ (by 17 N after jumps
        above 6 m/s²), and the twin's N fell to 7.6 N on the 20° slope (N_min 11.4 N).  With
        it (twin, goals' task, the robustness table, 2026-12-24): every row's N ≥ 13.4 N, the
        step:+10 rows up to 0.28° worse (9.07 → 9.35° on the 10° slope), the holds and
        step:−10 rows unchanged (the bound does not bind there); 80 gave N ≥ 16.1 N but step:+10
        up to 0.55° worse (docs/mpc.md).
      n_min_frac: normal force N ≥ n_min_frac · m g cos α (must be in [0, 1)).
      n_backoff_frac: the OCP enforces N ≥ (n_min_frac + n_backoff_frac) · m g cos α, so that
        the plant, between nodes and under model error, stays above N_min (constraint tightening).
      friction_mu: friction ratio |F_t| / N ≤ friction_mu (the discrete ring's μ is 5).
      actuator_force_frac: the safety filter keeps b at or above the flattest shape whose
        pointed ends an element's actuator can carry at the measured spin: the radial force
        there, m_e (a³/b²) φ̇² (m_e the element's mass), at most this fraction of [discrete]
        max_force (0 = no limit).  A flat ring rolling fast swings its ends round hard: on
        PyBullet's 20° ring, step:+10, b came down to 0.106 m at φ̇ = 55 rad/s, that force
        passed 500 N (the actuators' limit), they stopped tracking (error 0.2 mm → 19 mm in
        70 ms) and the ring bounced off (tilt 41°, contact lost); the twin, whose shape is
        kinematic, showed nothing.  0.8 leaves a margin for what the formula leaves out (the
        element's share of the contact force, gravity, b̈, the spin's rise over an interval).
      tilt_max_deg: |tilt| bound (degrees).
    Cost
      w_heading: weight on (heading − reference)² (1/rad²) at every node from track_from_s on;
      w_terminal: extra weight on the last node's heading error;
      w_db, w_ddb, w_tilt_rate: regularisation of ḃ², b̈², tilt rate².
      ring_w_db: w_db with the ring prediction model (s²/m²).  A weight against the identified
        model's error: on the twin (goals' task, RMS after 2 s, robustness-table style) 1e-4
        gives step:−10 0.74° and 2.38° on the 10° ring, 1e-3 0.52° and 0.67°, 1e-2 0.44° and
        0.58° but N down to 9.9 N on step:+10, below N_min (docs/mpc.md).  The ring's own
        optimum moves b slowly too (|ḃ| ≤ 0.05 m/s on the nominal step:−10).
      ring_w_terminal, ring_w_ddb: w_terminal and w_ddb with the ring prediction model (1/rad²,
        s⁴/m²).  On the twin (goals' task, step:−10, robustness-table style) 10 and 1e-5 leave
        half the initial heading rate at 1.69° (2.66 × the nominal 0.64°), 30 and 3e-5 give
        1.02° (nominal 0.59°; the worst robustness row 1.32°, from 1.69°), 100 and 1e-4 0.69°
        but the holds' nominal falls to 0.02° and 6 hold rows miss 2 × it (docs/mpc.md).
      ring_w_tilt_rate: w_tilt_rate with the ring prediction model (s²/rad²).  A weight on the
        ring's wobble: on the twin (same task) 1e-5 leaves 1.5 × the initial heading rate's
        step:−10 at 1.32° (1.5-2.5° past the reference at 2-3 s, the tilt rate swinging at
        ~4.5 Hz since the overshoot at 0.9 s); 3e-3 gives 0.31° and the worst step:−10 row
        0.98° (from 1.32°), but 1.5 × the heading rate's hold at 0.45° (from 0.34°, 2.6 × its
        nominal 0.17°), as every value from 1.5e-3 to 5e-3 leaves it at 0.41-0.46°
        (docs/mpc.md).
      track_from_s: the heading error counts in the cost at nodes from this time of the run (s)
        on, earlier nodes carry the regularisation only: a task that asks for the heading from a
        deadline on (the goals' RMS counts from GOAL_RMS_FROM_S = 2 s; the whole-run optimum of
        `make bench` is taken with the same window); 0 = from the start.
    Measurement
      noise_pose_deg, noise_rate: standard deviations of the white noise added to the measured
        tilt and heading (deg) and to the measured tilt, heading and spin rates (rad/s) before
        the controller sees them (a robot's hub IMU; 0 = exact measurements).
      noise_seed: seed of that noise.
      disturbance_tau_s: time constant (s) of the disturbance observer
        (cobra_casadi.control.estimator): the measured minus the predicted tilt, heading and
        spin accelerations of the last interval, low-pass filtered, are added to the prediction
        model as constants over the horizon (offset-free MPC); 0 = off.  Off by default: on
        the twin (goals' task, the previous fit) τ = 0.5 s took the hold at a 10° slope from
        2.02° to 0.40° but step:-10 from 0.52° to 2.12° (docs/mpc.md).
      slope_start: the prediction model's slope at the start: "measured" (the plant's slope as
        the hub's IMU reads it from the gravity vector before the run, with white noise
        noise_slope_deg) or "scenario" (the controller's own scenario's slope).  The first
        second decides a step: on a 20° slope from the 15° prior step:-10 ends at 6.1° RMS
        although the estimate finds the slope, from the measured slope at 1.2-1.7°
        (docs/mpc.md).
      slope_tau_s: time constant (s) of the slope estimator (same module): from slope_start on,
        the slope that explains the measured minus the predicted spin rate of the last
        interval, low-pass filtered, is the prediction model's (dynamics and contact rows).
        0 (the default) = the model keeps the slope it starts with.  Off by default because
        the spin's error is mostly not the slope's: on the twin (goals' task, the slope read
        before the run) τ = 0.5 s read 15.9° on the 15° ring's hold, which blended in 18 % of
        the 20° patch model, and met 20 of the 24 robustness rows, τ = 2 s 21, off 22
        (docs/mpc.md); on PyBullet's step:+10 τ = 0.5 s drifted to 12.7°.  From the 15° prior
        (slope_start = "scenario") τ = 0.5 s read 9.0° on a 10° ring and 19.9° on a 20° one
        (means after 1 s of hold).
      noise_slope_deg: standard deviation of that measurement's noise (deg; seeded by
        noise_seed).
    Reference
      ref_window_deg: the OCP tracks the reference clipped to the current heading ±
        ref_window_deg (a reference governor; 0 = none).  Against a reference far beyond reach
        (90° in 1 s) every plan rode the force constraints and the plant's normal force fell
        below N_min between the check points.  hold and step:−10 never reach the window,
        step:+10 touches it on 6 of 120 steps (summary.json: governed_steps).
    Solver
      solver: "rti" (one Gauss-Newton SQP iteration per step, QP by HPIPM, compiled model
        functions), "ipopt" (full NLP solve, exact Hessian, expand=True, warm start) or
        "fatrop" (full NLP solve exploiting the stage structure).
      max_iter: iteration limit of ipopt / fatrop; time_limit_s: wall-time limit of one solve
        (ipopt, fatrop; 0 = none); a solve beyond either counts as a failure.
      ipopt_options: IPOPT options passed through on top of IPOPT_OPTIONS (like do-mpc's
        nlpsol_opts), e.g. {"tol" = 1e-8, "linear_solver" = "ma27"}.
      qp_iter_max: HPIPM iteration limit (rti); qp_mode: HPIPM mode (speed_abs, speed, balance,
      robust).
      qp_tol: HPIPM's residual tolerances (stationarity, equality, inequality, complementarity;
        0 = HPIPM's own defaults).
      sqp_iterations: Gauss-Newton SQP iterations per control step (rti; 1 = real-time iteration).
      rti_damping: Levenberg-Marquardt weight on the b̈ step of each RTI QP (a trust region:
        the converged optimum is unchanged, one step per control step stays in the region
        where the linearisation holds).
      rti_state_damping: Levenberg-Marquardt weight on the steps of the tumbling states
        (θ, ψ, θ̇, ψ̇, φ̇) in each RTI QP (rad², rad²/s² units; 0 = none): a trust region against the
        large excursions a linearisation over a long horizon plans.
      ring_rti_state_damping: rti_state_damping with the ring prediction model.  It sets how
        fast the holds close their last fraction of a degree against half the heading rate's
        step:−10.  On the twin (goals' task, the robustness table, 2026-12-23): 3e-2 holds the
        nominal at 0.17° and 1.5 × the heading rate at 0.45° (2.6 ×, the table's one miss
        without the adaptive trust region);
        1e-3 0.21° and 0.19° but half the heading rate's step:−10 at 1.63° (3.2 ×, from
        0.76°); 1e-4 0.06° and 0.08°, every hold ≤ 0.18° but three beyond 2 × that nominal;
        0 the nominal step:+10's N at 9.6 N, below N_min.  The term on the spin is what slows
        the holds (docs/mpc.md).
      rti_spin_step_max, rti_trial_damping, rti_trial_skip: an adaptive trust region
        (rti_spin_step_max in rad/s, 0 = off, the cascade model's default; rti_trial_damping in
        rti_state_damping's units; rti_trial_skip in RTI solves: one per control step, two with
        the patch prediction's preparation QP).  Each solve first solves the QP with the lighter
        state damping rti_trial_damping and takes its step unless it moves some node's spin φ̇
        by more than rti_spin_step_max; otherwise it takes the QP with rti_state_damping, and
        the next rti_trial_skip solves take that QP alone.
      ring_rti_spin_step_max, ring_rti_trial_damping, ring_rti_trial_skip: the same with the
        ring model, on by default: 0.3, 5e-4, 4.  On the twin (goals' task, the robustness
        table, 2026-12-24, one-off) they meet all 24 rows within 2 × (1.5 × the heading rate's
        hold 0.11°, from 0.45° with the region off; worst ratio 1.58 ×, no N below N_min), and
        the nominal runs' solve medians are 4.0-4.2 ms (3.5-4.0 off).  Without the skip (0)
        the rejected trials of step:−10 cost a second QP on nearly every step: median 6.9 ms
        (docs/mpc.md).
      compile: compile the RTI functions with the C compiler (cached under cache_dir).
      cache_dir: folder of compiled solver functions ("" = $COBRA_CACHE_DIR, else the
        platform's cache folder, ~/.cache/cobra-casadi on Linux).
    Reporting
      rms_from_s: RMS heading error is taken over t ≥ rms_from_s (s); the goals use
        GOAL_RMS_FROM_S (summary.json reports both).
      settle_band_deg: settling time of a step: the error stays within this band afterwards.
      reach_tol_deg: a step is reported unreachable if the plan ends farther than this from it.
    """

    control_dt: float = 0.05
    horizon: int = 100
    ring_horizon: int = 60
    rk_steps: int = 4
    path_checks: int = 2
    force_checks: int = 20
    mass_model: str = ""
    posture: str = "fit"
    posture_fit_tol: float = 1e-7
    prediction: str = ""
    patch_file: str = ""
    patch_refresh: int = 0
    patch_prepare_iterations: int = 1
    b_min_frac: float = 0.25
    b_max_frac: float = 0.75
    db_max: float = 0.5
    ddb_max: float = 5.0
    jerk_max: float = 0.0
    ring_jerk_max: float = 100.0
    n_min_frac: float = 0.2
    n_backoff_frac: float = 0.05
    friction_mu: float = 5.0
    actuator_force_frac: float = 0.8
    tilt_max_deg: float = 45.0
    w_heading: float = 1.0
    w_terminal: float = 10.0
    w_db: float = 1e-4
    ring_w_db: float = 1e-3
    w_ddb: float = 1e-5
    ring_w_terminal: float = 30.0
    ring_w_ddb: float = 3e-5
    w_tilt_rate: float = 1e-5
    ring_w_tilt_rate: float = 3e-3
    track_from_s: float = 0.0
    noise_pose_deg: float = 0.0
    noise_rate: float = 0.0
    noise_seed: int = 0
    disturbance_tau_s: float = 0.0
    slope_tau_s: float = 0.0
    slope_start: str = "measured"
    noise_slope_deg: float = 0.0
    ref_window_deg: float = 20.0
    solver: str = "rti"
    max_iter: int = 100
    time_limit_s: float = 0.0
    ipopt_options: dict = field(default_factory=dict, hash=False)
    qp_iter_max: int = 50
    qp_mode: str = "speed"
    qp_tol: float = 1e-4
    rti_damping: float = 1e-2
    rti_state_damping: float = 3e-2
    ring_rti_state_damping: float = 3e-2
    rti_trial_damping: float = 5e-4
    ring_rti_trial_damping: float = 5e-4
    rti_spin_step_max: float = 0.0
    ring_rti_spin_step_max: float = 0.3
    rti_trial_skip: int = 0
    ring_rti_trial_skip: int = 4
    sqp_iterations: int = 1
    compile: bool = True
    cache_dir: str = ""
    rms_from_s: float = 1.0
    settle_band_deg: float = 1.0
    reach_tol_deg: float = 5.0

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Checks that need no scenario: names, signs, orders."""
        if self.solver not in SOLVERS:
            raise ValueError(f"mpc.solver = {self.solver!r}; valid: {', '.join(SOLVERS)}")
        if self.qp_mode not in QP_MODES:
            raise ValueError(f"mpc.qp_mode = {self.qp_mode!r}; valid: {', '.join(QP_MODES)}")
        if not isinstance(self.ipopt_options, dict):
            raise ValueError(
                f"mpc.ipopt_options = {self.ipopt_options!r} must be a table of IPOPT options"
            )
        if self.posture not in POSTURES:
            raise ValueError(f"mpc.posture = {self.posture!r}; valid: {', '.join(POSTURES)}")
        if self.prediction not in PREDICTIONS:
            raise ValueError(
                f"mpc.prediction = {self.prediction!r}; valid: '' (by plant), "
                + ", ".join(PREDICTIONS[1:])
            )
        if self.prediction == "patch" and (self.disturbance_tau_s > 0 or self.slope_tau_s > 0):
            raise ValueError(
                f"mpc.disturbance_tau_s = {self.disturbance_tau_s}, mpc.slope_tau_s = "
                f"{self.slope_tau_s}: the estimators are not available with prediction = "
                "'patch' (both must be 0)"
            )
        if self.slope_start not in SLOPE_STARTS:
            raise ValueError(
                f"mpc.slope_start = {self.slope_start!r}; valid: {', '.join(SLOPE_STARTS)}"
            )
        if self.mass_model not in ("", *MASS_MODELS):
            raise ValueError(
                f"mpc.mass_model = {self.mass_model!r}; valid: '' (the scenario's), arc, angle"
            )
        positive = (
            "control_dt",
            "db_max",
            "ddb_max",
            "tilt_max_deg",
            "w_heading",
            "posture_fit_tol",
            "settle_band_deg",
            "reach_tol_deg",
        )
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"mpc.{name} = {v} must be > 0")
        for name in (
            # every weight beside its ring_ twin
            *(n for weight in RING_WEIGHTS for n in (weight, f"ring_{weight}")),
            "rti_damping",
            "qp_tol",
            "ref_window_deg",
            "n_backoff_frac",
            "time_limit_s",
            "rms_from_s",
            "friction_mu",
            "actuator_force_frac",
            "noise_pose_deg",
            "noise_rate",
            "disturbance_tau_s",
            "slope_tau_s",
            "noise_slope_deg",
            "track_from_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"mpc.{name} = {v} must be >= 0")
        for name, lo in (
            ("horizon", 2),
            ("ring_horizon", 2),
            ("rk_steps", 1),
            ("force_checks", 0),
            ("max_iter", 1),
            ("qp_iter_max", 1),
            ("sqp_iterations", 1),
            ("rti_trial_skip", 0),
            ("patch_refresh", 0),
            ("patch_prepare_iterations", 0),
            ("ring_rti_trial_skip", 0),
        ):
            v = getattr(self, name)
            if not isinstance(v, numbers.Integral) or isinstance(v, bool):
                raise ValueError(f"mpc.{name} = {v!r} must be an integer")
            if v < lo:
                raise ValueError(f"mpc.{name} = {v} must be >= {lo}")
        if self.path_checks < 1 or self.rk_steps % self.path_checks:
            raise ValueError(
                f"mpc.path_checks = {self.path_checks} must be >= 1 and divide mpc.rk_steps = "
                f"{self.rk_steps}"
            )
        if self.friction_mu <= 0:
            raise ValueError(f"mpc.friction_mu = {self.friction_mu} must be > 0")
        if not 0 < self.b_min_frac < 1 or not 0 < self.b_max_frac < 1:
            raise ValueError(
                f"mpc.b_min_frac = {self.b_min_frac}, mpc.b_max_frac = {self.b_max_frac}: "
                "both must lie in (0, 1) (fractions of P/4)"
            )
        if self.b_min_frac >= self.b_max_frac:
            raise ValueError(
                f"empty b band: mpc.b_min_frac = {self.b_min_frac} >= mpc.b_max_frac = "
                f"{self.b_max_frac}"
            )
        if not 0 <= self.n_min_frac < 1:
            raise ValueError(
                f"mpc.n_min_frac = {self.n_min_frac}: N_min must lie in [0, 1) x m g cos(alpha); "
                "at or above m g cos(alpha) (the mean normal force) no motion keeps it"
            )
        if self.n_min_frac + self.n_backoff_frac >= 1:
            raise ValueError(
                f"mpc.n_min_frac + mpc.n_backoff_frac = {self.n_min_frac + self.n_backoff_frac:g}: "
                "the tightened N_min must stay below m g cos(alpha)"
            )
        if self.tilt_max_deg >= 90:
            raise ValueError(f"mpc.tilt_max_deg = {self.tilt_max_deg} must be < 90 degrees")

    def horizon_for(self, prediction: str) -> int:
        """The horizon (intervals) with the ``prediction`` model: ring_horizon for the models of
        the ring's patch ("ring", "patch")."""
        return self.ring_horizon if prediction in PATCH_PREDICTIONS else self.horizon

    def weight_for(self, name: str, prediction: str) -> float:
        """The weight ``name`` (one of RING_WEIGHTS) with the ``prediction`` model: its ring_
        twin for the models of the ring's patch ("ring", "patch")."""
        if name not in RING_WEIGHTS:
            raise ValueError(f"weight {name!r}; valid: {', '.join(RING_WEIGHTS)}")
        return getattr(self, f"ring_{name}" if prediction in PATCH_PREDICTIONS else name)

    def lookahead(self, prediction: str = "cascade") -> float:
        """The prediction horizon in seconds (with the ``prediction`` model)."""
        return self.horizon_for(prediction) * self.control_dt

    # --- what depends on the ring ---------------------------------------------------------------
    def band(self, perimeter: float) -> tuple[float, float]:
        """(b_min, b_max) in m for a ring of this perimeter."""
        return self.b_min_frac * perimeter / 4, self.b_max_frac * perimeter / 4

    def n_min(self, mass: float, gravity: float, slope_rad: float) -> float:
        """N_min (N) = n_min_frac · m g cos α."""
        return self.n_min_frac * mass * gravity * math.cos(slope_rad)

    def check(self, scenario) -> None:
        """Reject settings that cannot work for this scenario, naming the value and the bound."""
        from ..model import shape_band

        P = scenario.ring.perimeter
        lo, hi = self.band(P)
        flo, fhi = shape_band(P)
        if lo < flo or hi > fhi:
            raise ValueError(
                f"mpc b band [{lo:.4g}, {hi:.4g}] m leaves the model's feasible band "
                f"[{flo:.4g}, {fhi:.4g}] m for perimeter {P} m"
            )
        b0 = scenario.input.b0
        if not lo <= b0 <= hi:
            raise ValueError(
                f"input.b0 = {b0} m (the initial shape) is outside the mpc b band [{lo:.4g}, "
                f"{hi:.4g}] m"
            )
        m, g, alpha = scenario.params()[0], scenario.params()[2], scenario.params()[3]
        mg = m * g * math.cos(alpha)
        if self.n_min(m, g, alpha) >= mg:
            raise ValueError(
                f"N_min = {self.n_min(m, g, alpha):.4g} N is not below m g cos(alpha) = {mg:.4g} N"
            )
        if abs(scenario.initial.tilt_deg) > self.tilt_max_deg:
            raise ValueError(
                f"initial.tilt_deg = {scenario.initial.tilt_deg} is outside the mpc tilt bound "
                f"+-{self.tilt_max_deg} deg"
            )
