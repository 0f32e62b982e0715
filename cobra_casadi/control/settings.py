"""Settings of the heading controller: the scenario's [mpc] tables, and every tuning constant.

Public entry points: MPCSettings (the [mpc] table; ``updated``, ``resolved``,
``check(scenario)``) and its sub-tables ModelSettings, CostSettings, LimitSettings,
SolverSettings, HPIPMSettings, RTISettings, EstimationSettings; MOVED (where each key of the
old flat [mpc] table went); goal_task(scenario) (the goals' task); SOLVERS, POSTURES,
QP_MODES, and the named constants below, each with its reason.

Every field has a docstring with its unit (docs/reference/settings.md is generated from them);
a field left unset (None) takes the prediction model's default
(cobra_casadi.control.predictions).  Unknown keys are rejected with the list of valid ones, a
key of the old flat table with its new place.  ``check(scenario)`` rejects settings that cannot
work for a given ring and slope (an empty b band, N_min at or above m g cos α, ...) before
anything runs.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import ClassVar

from cobra_build import MASS_MODELS

from ..settings import updated
from .flat_schema import MOVED

SOLVERS = ("rti", "ipopt", "fatrop")
POSTURES = ("fit", "exact")
PREDICTIONS = ("", "cascade", "ring", "patch")
QP_MODES = ("speed_abs", "speed", "balance", "robust")
SLOPE_STARTS = ("measured", "scenario")

#: HPIPM replaces infinite bounds by this; its default 1e8 left the interior point unconverged
#: after 100 iterations, 1e4 (far beyond any step of the scaled QP) converged in ~10.
QP_INF = 1e4
#: penalty on the path constraints' slack (per stage, scaled units): exact for multipliers below it
W_SLACK = 100.0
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
#: default mu_init 0.1 left good guesses for worse minima; docs/results/mpc-study.md);
#: [mpc.solver.ipopt] overrides or adds entries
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
    the controller's cost (``cost.track_from_s``) as in the goals' RMS and the whole-run optimum."""
    return scenario.with_updates({"mpc.cost.track_from_s": GOAL_RMS_FROM_S})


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
class ModelSettings:
    """[mpc.model]: how the prediction model is built."""

    mass_model: str = ""
    """"" (the scenario's ring.mass_model on the cascade plant, "angle" on the discrete ring,
    which is built of equal lumps at equal hub angles), "arc" or "angle"."""
    posture: str = "fit"
    """"fit" (a Chebyshev fit of the generated posture Function over the b band: the same
    derivation output, about 4x fewer operations) or "exact" (the generated Function)."""
    posture_fit_tol: float = 1e-7
    """Relative accuracy the fit must reach on the inertias over the band (1)."""
    rk_steps: int = 4
    """Explicit RK4 steps per control interval (1)."""
    identified_file: str = ""
    """The "ring" model's fitted patch file ("" = generated/ring_patch.json, `cobra
    identify`)."""
    couple_refresh: int = 0
    """With "patch": the stages whose couple is re-linearised per control step (0 = all; n:
    the first n // 2, the new last one and a window cycling through the rest).  They are
    linearised after the input is out; all 60 take ~8 ms of the 50 ms step."""


@dataclass(frozen=True)
class CostSettings:
    """[mpc.cost]: the OCP's objective.  Unset weights take the prediction model's."""

    w_heading: float = 1.0
    """Weight on (heading − reference)² at every node from track_from_s on (1/rad²)."""
    w_terminal: float | None = None
    """Extra weight on the last node's heading error (1/rad²)."""
    w_db: float | None = None
    """Regularisation of ḃ² (s²/m²)."""
    w_ddb: float | None = None
    """Regularisation of b̈² (s⁴/m²)."""
    w_tilt_rate: float | None = None
    """Regularisation of the tilt rate² (s²/rad²)."""
    track_from_s: float = 0.0
    """The heading error counts at nodes from this time of the run on (s; 0 = from the
    start): a task that asks for the heading from a deadline on (the goals count from
    GOAL_RMS_FROM_S = 2 s)."""
    ref_window_deg: float = 20.0
    """The OCP tracks the reference clipped to the heading ± this (deg; 0 = none): a
    reference governor.  Against a reference far beyond reach every plan rode the force
    constraints and the plant's N fell below N_min between the check points."""


@dataclass(frozen=True)
class LimitSettings:
    """[mpc.limits]: the bounds the OCP enforces and the safety filter checks."""

    b_min_frac: float = 0.25
    """Lower end of the b band (fraction of P/4): b ≥ 0.10 m on the paper's ring, below which
    it lies almost flat (contact curvature radius 1.4 m)."""
    b_max_frac: float = 0.75
    """Upper end (fraction of P/4): b ≤ 0.30 m, above which the ring stands on an end whose
    curvature radius falls to 4 cm at 0.36 m."""
    db_max: float = 0.5
    """|ḃ| bound (m/s); the paper's input peaks at 0.385 m/s."""
    ddb_max: float = 5.0
    """|b̈| bound, the input (m/s²); at 10 m/s² the twin's N fell to 2 N on both steps."""
    jerk_max: float | None = None
    """Bound on the applied b̈'s change per interval, |Δb̈| ≤ jerk_max · control_dt (m/s³; 0 =
    none), applied by the safety filter, not seen by the OCP."""
    n_min_frac: float = 0.2
    """N ≥ n_min_frac · m g cos α (1; in [0, 1))."""
    n_backoff_frac: float = 0.05
    """The OCP enforces N ≥ (n_min_frac + n_backoff_frac) · m g cos α, so that between nodes
    and under model error the plant stays above N_min (1)."""
    friction_mu: float = 5.0
    """|F_t| / N ≤ friction_mu (1; the discrete ring's μ is 5)."""
    actuator_force_frac: float = 0.8
    """b stays at or above the flattest shape whose pointed ends an actuator carries at the
    measured spin: m_e (a³/b²) φ̇² at most this fraction of [discrete] max_force (1; 0 = no
    limit).  On PyBullet's 20° ring a flat fast ring passed the actuators' 500 N and bounced
    off."""
    tilt_max_deg: float = 45.0
    """|tilt| bound (deg; < 90)."""
    path_checks: int = 2
    """Points per interval where the OCP enforces N ≥ N_min (1 = the nodes); divides
    model.rk_steps."""
    force_checks: int = 20
    """The input about to be applied is checked at force_checks + 1 points of its interval
    for N ≥ N_min and |F_t| ≤ μ N; a failing b̈ is replaced by the closest that passes (0 = no
    check)."""


@dataclass(frozen=True)
class HPIPMSettings:
    """[mpc.solver.hpipm]: the QP solver of the real-time iteration."""

    iter_max: int = 50
    """HPIPM's iteration limit (1)."""
    mode: str = "speed"
    """HPIPM's mode: speed_abs, speed, balance or robust."""
    tol: float = 1e-4
    """HPIPM's residual tolerances (stationarity, equality, inequality, complementarity; 0 =
    HPIPM's own)."""


@dataclass(frozen=True)
class RTISettings:
    """[mpc.solver.rti]: the real-time iteration.  Unset fields take the prediction model's."""

    iterations: int = 1
    """Gauss-Newton SQP iterations per control step (1 = real-time iteration)."""
    damping: float = 1e-2
    """Levenberg-Marquardt weight on the b̈ step of each QP (s⁴/m²): a trust region that
    leaves the converged optimum unchanged."""
    state_damping: float | None = None
    """Levenberg-Marquardt weight on the steps of θ, ψ, θ̇, ψ̇, φ̇ (rad², rad²/s²; 0 = none)."""
    trial_damping: float | None = None
    """An adaptive trust region: each solve first tries the QP with this lighter state
    damping and takes its step unless it moves some node's spin by more than spin_step_max."""
    spin_step_max: float | None = None
    """The trial's bound on a node's spin step (rad/s; 0 = no trial)."""
    trial_skip: int | None = None
    """After a rejected trial the next trial_skip solves take the heavy QP alone (1)."""
    prepare_iterations: int = 1
    """With "patch": QPs of the preparation phase, each from the plan's prediction of the next
    measurement on fresh couples, which are re-linearised along its solution (~20 ms of the
    step): twin hold 0.125° (0: 0.150°), hold at heading rate −50 % 0.20° (0: 0.67°)."""


@dataclass(frozen=True)
class SolverSettings:
    """[mpc.solver]: which solver and its options."""

    name: str = "rti"
    """"rti" (Gauss-Newton real-time iteration, QPs by HPIPM, compiled functions), "ipopt"
    (a full NLP solve per step, exact Hessian, warm start) or "fatrop" (a full NLP solve
    exploiting the stage structure)."""
    max_iter: int = 100
    """Iteration limit of ipopt and fatrop (1)."""
    time_limit_s: float = 0.0
    """Wall-time limit of one ipopt or fatrop solve (s; 0 = none); beyond it a failure."""
    compile: bool = True
    """Compile the solver functions with the C compiler (cached by hash in cache_dir)."""
    cache_dir: str = ""
    """Folder of compiled solver functions ("" = $COBRA_CACHE_DIR, else the platform's cache
    folder, ~/.cache/cobra-casadi on Linux)."""
    ipopt: dict = field(default_factory=dict, hash=False)
    """IPOPT options on top of IPOPT_OPTIONS ([mpc.solver.ipopt], as do-mpc's nlpsol_opts),
    e.g. tol = 1e-8, linear_solver = "ma27"."""
    hpipm: HPIPMSettings = field(default_factory=HPIPMSettings)
    """[mpc.solver.hpipm]."""
    rti: RTISettings = field(default_factory=RTISettings)
    """[mpc.solver.rti]."""


@dataclass(frozen=True)
class EstimationSettings:
    """[mpc.estimation]: what the controller estimates beside the measured state."""

    disturbance_tau_s: float = 0.0
    """Time constant of the disturbance observer (s; 0 = off): the measured minus predicted
    accelerations, low-pass filtered, added to the model over the horizon (offset-free MPC).
    Off by default: τ = 0.5 s took a 10° slope's hold from 2.02° to 0.40° but step:-10 from
    0.52° to 2.12°."""
    slope_tau_s: float = 0.0
    """Time constant of the slope estimator (s; 0 = the model keeps its starting slope).  Off
    by default: the spin's error is mostly not the slope's (τ = 0.5 s read 15.9° on a 15°
    ring)."""
    slope_start: str = "measured"
    """The model's slope at the start: "measured" (the hub's IMU before the run, with
    [sensor] noise_slope_deg) or "scenario" (the controller's scenario's slope)."""


@dataclass(frozen=True)
class MPCSettings:
    """[mpc]: the heading NMPC (SI units unless a name says otherwise).

    Its sub-tables: [mpc.model], [mpc.cost], [mpc.limits], [mpc.solver] (with
    [mpc.solver.ipopt], [mpc.solver.hpipm], [mpc.solver.rti]) and [mpc.estimation].  A field
    whose default is None is set by the prediction model (``resolved``,
    cobra_casadi.control.predictions).  The hub's sensor noise is the scenario's [sensor]
    table, the closed loop's report windows its [report] table.
    """

    MOVED: ClassVar[dict] = MOVED

    control_dt: float = 0.05
    """Control interval (s); the input b̈ is held constant over it."""
    horizon: int | None = None
    """Prediction horizon (intervals); horizon · control_dt is the look-ahead."""
    prediction: str = ""
    """"" ("cascade" on the cascade plant, "ring" on the discrete ring), "cascade" (the
    generated cascade model), "ring" (plus the contact patch's correction fitted to twin runs)
    or "patch" (the derived patch model on the scenario's [discrete] contact law, no
    identification)."""
    model: ModelSettings = field(default_factory=ModelSettings)
    """[mpc.model]."""
    cost: CostSettings = field(default_factory=CostSettings)
    """[mpc.cost]."""
    limits: LimitSettings = field(default_factory=LimitSettings)
    """[mpc.limits]."""
    solver: SolverSettings = field(default_factory=SolverSettings)
    """[mpc.solver]."""
    estimation: EstimationSettings = field(default_factory=EstimationSettings)
    """[mpc.estimation]."""

    def __post_init__(self):
        self.validate()

    def updated(self, updates: dict) -> "MPCSettings":
        """A copy with the dotted fields of ``updates`` replaced, e.g. ``{"cost.w_db": 1e-3,
        "solver.name": "ipopt"}`` (None unsets a field)."""
        return updated(self, updates, "mpc.")

    def resolved(self, default_prediction: str = "cascade") -> "MPCSettings":
        """The settings with the prediction model named (``default_prediction`` where
        ``prediction`` is "") and every unset field set to that model's default."""
        from .predictions import DEFAULTED_FIELDS, prediction_model

        name = self.prediction or default_prediction
        model = prediction_model(name)
        fill = {f: model.value(f) for f in DEFAULTED_FIELDS if self.get(f) is None}
        return self.updated({**fill, "prediction": name}) if fill or not self.prediction else self

    def get(self, dotted: str):
        """The value of the dotted field (``"cost.w_db"``)."""
        value = self
        for part in dotted.split("."):
            value = getattr(value, part)
        return value

    def validate(self) -> None:
        """Checks that need no scenario: names, signs, orders (unset fields pass)."""
        so, lim, est, mo = self.solver, self.limits, self.estimation, self.model
        for where, value, valid in (
            ("mpc.solver.name", so.name, SOLVERS),
            ("mpc.solver.hpipm.mode", so.hpipm.mode, QP_MODES),
            ("mpc.model.posture", mo.posture, POSTURES),
            ("mpc.estimation.slope_start", est.slope_start, SLOPE_STARTS),
        ):
            if value not in valid:
                raise ValueError(f"{where} = {value!r}; valid: {', '.join(valid)}")
        if not isinstance(so.ipopt, dict):
            raise ValueError(f"mpc.solver.ipopt = {so.ipopt!r} must be a table of IPOPT options")
        if self.prediction not in PREDICTIONS:
            raise ValueError(
                f"mpc.prediction = {self.prediction!r}; valid: '' (by plant), "
                + ", ".join(PREDICTIONS[1:])
            )
        if self.prediction == "patch" and (est.disturbance_tau_s > 0 or est.slope_tau_s > 0):
            raise ValueError(
                f"mpc.estimation.disturbance_tau_s = {est.disturbance_tau_s}, "
                f"mpc.estimation.slope_tau_s = {est.slope_tau_s}: the estimators are not "
                "available with prediction = 'patch' (both must be 0)"
            )
        if mo.mass_model not in ("", *MASS_MODELS):
            raise ValueError(
                f"mpc.model.mass_model = {mo.mass_model!r}; valid: '' (the scenario's), arc, angle"
            )
        for name in (
            "control_dt",
            "limits.db_max",
            "limits.ddb_max",
            "limits.tilt_max_deg",
            "limits.friction_mu",
            "cost.w_heading",
            "model.posture_fit_tol",
        ):
            v = self.get(name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"mpc.{name} = {v} must be > 0")
        for name in (
            "cost.w_terminal",
            "cost.w_db",
            "cost.w_ddb",
            "cost.w_tilt_rate",
            "cost.track_from_s",
            "cost.ref_window_deg",
            "limits.jerk_max",
            "limits.n_backoff_frac",
            "limits.actuator_force_frac",
            "solver.time_limit_s",
            "solver.hpipm.tol",
            "solver.rti.damping",
            "solver.rti.state_damping",
            "solver.rti.trial_damping",
            "solver.rti.spin_step_max",
            "estimation.disturbance_tau_s",
            "estimation.slope_tau_s",
        ):
            v = self.get(name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"mpc.{name} = {v} must be >= 0")
        for name, lo in (
            ("horizon", 2),
            ("model.rk_steps", 1),
            ("model.couple_refresh", 0),
            ("limits.path_checks", 1),
            ("limits.force_checks", 0),
            ("solver.max_iter", 1),
            ("solver.hpipm.iter_max", 1),
            ("solver.rti.iterations", 1),
            ("solver.rti.trial_skip", 0),
            ("solver.rti.prepare_iterations", 0),
        ):
            v = self.get(name)
            if v is None:
                continue
            if not isinstance(v, numbers.Integral) or isinstance(v, bool):
                raise ValueError(f"mpc.{name} = {v!r} must be an integer")
            if v < lo:
                raise ValueError(f"mpc.{name} = {v} must be >= {lo}")
        if mo.rk_steps % lim.path_checks:
            raise ValueError(
                f"mpc.limits.path_checks = {lim.path_checks} must divide mpc.model.rk_steps = "
                f"{mo.rk_steps}"
            )
        if not 0 < lim.b_min_frac < 1 or not 0 < lim.b_max_frac < 1:
            raise ValueError(
                f"mpc.limits.b_min_frac = {lim.b_min_frac}, mpc.limits.b_max_frac = "
                f"{lim.b_max_frac}: both must lie in (0, 1) (fractions of P/4)"
            )
        if lim.b_min_frac >= lim.b_max_frac:
            raise ValueError(
                f"empty b band: mpc.limits.b_min_frac = {lim.b_min_frac} >= "
                f"mpc.limits.b_max_frac = {lim.b_max_frac}"
            )
        if not 0 <= lim.n_min_frac < 1:
            raise ValueError(
                f"mpc.limits.n_min_frac = {lim.n_min_frac}: N_min must lie in [0, 1) x m g "
                "cos(alpha); at or above m g cos(alpha) (the mean normal force) no motion keeps it"
            )
        if lim.n_min_frac + lim.n_backoff_frac >= 1:
            raise ValueError(
                f"mpc.limits.n_min_frac + mpc.limits.n_backoff_frac = "
                f"{lim.n_min_frac + lim.n_backoff_frac:g}: the tightened N_min must stay below "
                "m g cos(alpha)"
            )
        if lim.tilt_max_deg >= 90:
            raise ValueError(f"mpc.limits.tilt_max_deg = {lim.tilt_max_deg} must be < 90 degrees")

    def lookahead(self) -> float:
        """The prediction horizon in seconds (resolved settings)."""
        return self.horizon * self.control_dt

    # --- what depends on the ring ---------------------------------------------------------------
    def band(self, perimeter: float) -> tuple[float, float]:
        """(b_min, b_max) in m for a ring of this perimeter."""
        return self.limits.b_min_frac * perimeter / 4, self.limits.b_max_frac * perimeter / 4

    def n_min(self, mass: float, gravity: float, slope_rad: float) -> float:
        """N_min (N) = limits.n_min_frac · m g cos α."""
        return self.limits.n_min_frac * mass * gravity * math.cos(slope_rad)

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
        if abs(scenario.initial.tilt_deg) > self.limits.tilt_max_deg:
            raise ValueError(
                f"initial.tilt_deg = {scenario.initial.tilt_deg} is outside the mpc tilt bound "
                f"+-{self.limits.tilt_max_deg} deg"
            )
