"""The heading OCP's problem: the prediction model, constraints, cost and bounds.

Public entry point
------------------
HeadingOCP(scenario, settings)   .rhs, .step, .step_d, .step_path, .outputs, .path, .residual,
                                 .terminal (CasADi Functions of the prediction model, its rows
                                 and its cost), .z_lb / .z_ub / .u_lb / .u_ub, .advance(z, u, d),
                                 .inside(z), .linearise / .stage_couples_of (the "patch"
                                 couples), and .safety (the SafetyFilter behind it,
                                 cobra_casadi.control.safety).  Its transcription (the layout,
                                 p, .nlp(), .initial_guess) is inherited from
                                 cobra_casadi.control.transcription.MultipleShooting.

State z = [θ, ψ, θ̇, ψ̇, φ̇, b, ḃ] (the tumbling state without φ, p_cx, p_cy, which no
right-hand side depends on, plus the shape state), input u = [b̈, slack] (b̈ in m/s², held
constant over each control interval, so b(t) is quadratic and the normal force, which needs b̈,
is defined everywhere).  Dynamics: the generated ``tumbling_rhs`` fed by the generated posture
(``exact``) or by a Chebyshev fit of it over the b band (``fit``), integrated by explicit RK4
(multiple shooting).  Path constraints at every node: b band, |ḃ|, |b̈|, |tilt| as bounds, and
(soft rows) N ≥ N_min at path_checks points per interval, |F_t|² ≤ μ² N² from the generated
``contact_force``, b in its band over the interval and its braking reach.  Cost: heading error
(ψ − π − ref, which cannot wrap) plus small regularisation of ḃ, b̈ and tilt rate.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..model import load_model
from ..scenario import Scenario
from .couple import NL, PatchCouple, affine_couple
from .model import ND, NU, NZ, X_OF_Z, PostureFit, full_x, rk4
from .safety import SafetyFilter
from .settings import (
    HARD_TILT_MARGIN_DEG,
    HARD_TILT_MAX_DEG,
    POSTURE_FIT_PAD,
    RATE_BOX,
    SPIN_BOX,
    W_SLACK,
    MPCSettings,
)
from .transcription import MultipleShooting


class HeadingOCP(MultipleShooting):
    """The heading OCP of one scenario (fixed ring, slope) under ``settings`` (the scenario's
    [mpc] by default), resolved: its unset fields take the prediction model's defaults
    ("cascade" where the prediction is unset; ``self.settings`` holds what runs).  ``patch``:
    the ring model's RingPatch instead of the one in ``settings.model.identified_file`` (the
    identification's closed loops steer with the model of its first fit)."""

    def __init__(self, scenario: Scenario, settings: MPCSettings | None = None, patch=None):
        self.scenario = scenario
        s = (settings if settings is not None else scenario.mpc).resolved()
        self.settings = s
        s.check(scenario)
        self.params = [float(v) for v in scenario.params()]
        mass, perimeter, gravity, slope = self.params
        self.mass_model = s.model.mass_model or scenario.ring.mass_model
        self.band = s.band(perimeter)
        self.n_min = s.n_min(mass, gravity, slope)
        self.prediction = s.prediction
        self.dt = s.control_dt
        self.N = s.horizon
        model = load_model()
        self.tumbling = model.sx("tumbling_rhs")
        self.contact = model.sx("contact_force")
        self._z, self._u = ca.SX.sym("z", NZ), ca.SX.sym("u", NU)
        self._build_posture(model)
        self._build_prediction(model, patch)
        self._build_steps()
        self._build_path()
        self._build_cost()
        self._build_bounds()
        self._layout()
        self.safety = SafetyFilter(self)

    def _build_posture(self, model):
        """self.posture(b, ḃ) -> y: the generated posture, or its Chebyshev fit over the band."""
        s, (mass, perimeter, _, _) = self.settings, self.params
        if s.model.posture == "fit":
            lo, hi = self.band
            pad = POSTURE_FIT_PAD * (hi - lo)
            self.fit = PostureFit(
                self.mass_model,
                mass,
                perimeter,
                lo - pad,
                hi + pad,
                s.model.posture_fit_tol,
            )
            self.posture = self.fit.y
            return
        self.fit = None
        post_f = model.sx(f"posture_{self.mass_model}")

        def post(b, db):
            _, _, inertia, rate = post_f(b, db, mass, perimeter)
            return ca.vertcat(inertia, rate, b, db)

        self.posture = post

    def _build_prediction(self, model, patch):
        """The prediction model's right-hand sides (rhs_cascade, rhs, the estimator's rhs_d),
        its contact force and outputs; the patch model's stage couple l and the ring model's
        fitted patch term."""
        s, z, u = self.settings, self._z, self._u
        mass, perimeter, gravity, slope = self.params
        self._y = self.posture(z[5], z[6])
        self.patch = None
        if self.prediction == "ring":
            from .patch import RingPatch

            self.patch = (
                patch if patch is not None else RingPatch.load(s.model.identified_file or None)
            )
        # the patch model's couple enters as stage parameters l (cobra_casadi.control.couple):
        # c0 + J ξ, linearised along the plan by the controller before each solve
        self.nl = NL if self.prediction == "patch" else 0
        self._l = ca.SX.sym("l", self.nl)
        self._extra, self._extra_names = ([self._l], ["l"]) if self.nl else ([], [])
        self.couple = None
        if self.nl:
            self.couple = PatchCouple(self.mass_model, self.scenario.discrete.vector)
            self._torus = model.sx("torus_rhs")
            self._torus_force = model.sx("torus_contact_force")
        extra, names = self._extra, self._extra_names
        zdot = self._cascade_zdot(self.params)
        self.rhs_cascade = ca.Function(
            "rhs_cascade", [z, u, *extra], [zdot], ["z", "u", *names], ["zdot"]
        )
        zdot = self._model_zdot(zdot)
        self.rhs = ca.Function("rhs", [z, u, *extra], [zdot], ["z", "u", *names], ["zdot"])
        # the estimator's d (cobra_casadi.control.estimator), parameters held constant over the
        # horizon: the model's errors in (θ̈, ψ̈, φ̈) (rad/s², zero unless
        # settings.estimation.disturbance_tau_s > 0) and in its slope (rad: with the slope read
        # before the run or estimated, the model's slope is the scenario's plus d[3])
        self._d = d = ca.SX.sym("d", ND)
        self.slope_in_d = s.estimation.slope_start == "measured" or s.estimation.slope_tau_s > 0
        self._params_d = self.params
        zdot_d = zdot
        if self.slope_in_d:
            self._params_d = ca.vertcat(mass, perimeter, gravity, slope + d[3])
            zdot_d = self._model_zdot(self._cascade_zdot(self._params_d), self._params_d)
        self._rhs_d = ca.Function(
            "rhs_d",
            [z, u, d, *extra],
            [zdot_d + ca.vertcat(0, 0, d[:3], 0, 0)],
            ["z", "u", "d", *names],
            ["zdot"],
        )
        self._force = force = self._contact_at(z, self._y, self.params)
        # [Fx, Fy, N] on the scenario's slope: what the safety filter checks
        self.contact_force = ca.Function(
            "contact_force", [z, u, *extra], [force], ["z", "u", *names], ["force"]
        )
        # outputs: heading (rad), tilt (rad), N (N), |F_t|² (N²), on the scenario's slope
        self.outputs = ca.Function(
            "outputs",
            [z, u, *extra],
            [
                ca.vertcat(
                    z[1] - math.pi,
                    z[0] - math.pi / 2,
                    force[2],
                    force[0] ** 2 + force[1] ** 2,
                )
            ],
            ["z", "u", *names],
            ["out"],
        )

    def _contact_at(self, zz, yy, params):
        """The contact force [Fx, Fy, N] (N) at zz under b̈ = u[0] on [m, P, g, α] (with
        "patch": on the stage couple l)."""
        u = self._u
        if self.nl:
            sphere = self.scenario.discrete.sphere_radius
            return self._torus_force(
                full_x(zz), yy, u[0], affine_couple(self._l, zz, u), params, sphere
            )
        return self.contact(full_x(zz), yy, u[0], params)

    def _cascade_zdot(self, params):
        """ż of the cascade model on [m, P, g, α] (with "patch": of the torus with the stage's
        couple): the generated tumbling right-hand side and the shape's double integrator."""
        z, u, y = self._z, self._u, self._y
        if self.nl:
            sphere = self.scenario.discrete.sphere_radius
            xdot = self._torus(full_x(z), y, u[0], affine_couple(self._l, z, u), params, sphere)
        else:
            xdot = self.tumbling(full_x(z), y, params)
        return ca.vertcat(xdot[list(X_OF_Z)], z[6], u[0])

    def _model_zdot(self, zdot_cascade, params=None):
        """The prediction model's ż: the cascade model's plus the patch term (ring) at the
        slope of ``params`` (default the scenario's)."""
        if self.patch is None:
            return zdot_cascade
        return zdot_cascade + self.patch.correction(self, self._z, self._u, params)

    def _build_steps(self):
        """step and step_d: RK4 over one control interval (without and with d); the OCP's
        steps and the RK stages its path rows check."""
        s, z, u, d = self.settings, self._z, self._u, self._d
        extra, names = self._extra, self._extra_names
        h = self.dt / s.model.rk_steps

        def interval(rhs):
            """RK4 over one control interval: the end state and the RK steps' start states."""
            zj, starts = z, []
            for _ in range(s.model.rk_steps):
                starts.append(zj)
                zj = rk4(rhs, zj, u, h)
            return zj, starts

        zk, inner_k = interval(lambda zz, uu: self.rhs(zz, uu, *extra))
        zd, inner_d = interval(lambda zz, uu: self._rhs_d(zz, uu, d, *extra))
        self.step = ca.Function("step", [z, u, *extra], [zk], ["z", "u", *names], ["z_next"])
        self.step_d = ca.Function(
            "step_d", [z, u, d, *extra], [zd], ["z", "u", "d", *names], ["z_next"]
        )
        # without d (no estimator, the slope not read) the OCP's steps are the plain ones (d an
        # unused input): the same expression graph, so the same rounding, as before d existed
        self.observed = s.estimation.disturbance_tau_s > 0 or self.slope_in_d
        self._z_next, self._inner = (zd, inner_d) if self.observed else (zk, inner_k)

    def _build_path(self):
        """The path rows h(z, u) + slack ≥ 0 (path, and step_path with the step)."""
        s, z, u, d, y = self.settings, self._z, self._u, self._d, self._y
        extra, names = self._extra, self._extra_names
        mass, _, gravity, slope = self.params
        ddb, slack = u[0], u[1]
        force, params_d, inner = self._force, self._params_d, self._inner
        z_next, observed, post = self._z_next, self.observed, self.posture
        # path constraints h(z, u) + slack ≥ 0, scaled to O(1).  The slack (≥ 0, an extra input
        # per stage, penalised by w_slack·s + w_slack·s²) keeps every QP feasible; it is 0 unless
        # the constraints cannot all hold.  Rows:
        # - (N − N_min)/mg at path_checks points per interval (N swings with the wobble, ~1.7 ×
        #   spin: between 50 ms nodes the plant fell 4 N below a node-only bound);
        # - (μ² N² − |F_t|²)/mg² and 1 ∓ tilt/tilt_max at the node;
        # - b inside its band over the whole interval: b(t) is quadratic under a constant b̈, so
        #   it lies within the hull of its Bézier points b, b + ḃ dt/2, b(dt): with the nodes in
        #   the band (bounds), the middle point's row b + ḃ dt/2 in the band suffices (linear; a
        #   row at dt/2 instead missed the extremum near the start of an interval, where the
        #   safety filter then braked hard and the normal force went negative); and the braking
        #   reach b + ḃ|ḃ|/(2 b̈_max) at the interval's end (a plan may not arrive where braking
        #   leaves the band).  As fractions of the band.  Soft like the rest: as hard rows the
        #   linearised reach made late QPs infeasible (HPIPM NaN from t = 4 s on step:+10).
        mg = mass * gravity
        th = math.radians(s.limits.tilt_max_deg)
        tilt = z[0] - math.pi / 2
        self.n_min_ocp = (
            (s.limits.n_min_frac + s.limits.n_backoff_frac) * mass * gravity * math.cos(slope)
        )
        every = s.model.rk_steps // s.limits.path_checks
        # the path rows on the model's slope (the read or estimated one when it is in d)
        if self.slope_in_d:
            force = self._contact_at(z, y, params_d)
        normal = [force[2]] + [
            self._contact_at(zj, post(zj[5], zj[6]), params_d)[2] for zj in inner[every::every]
        ]
        b_lo, b_hi = self.band
        b, db = z[5], z[6]
        b_end, db_end = b + db * self.dt + 0.5 * ddb * self.dt**2, db + ddb * self.dt
        shape = ca.vertcat(
            b + db * self.dt / 2, b_end + db_end * ca.fabs(db_end) / (2 * s.limits.ddb_max)
        )
        width = b_hi - b_lo
        rows = (
            ca.vertcat(
                *[(nj - self.n_min_ocp) / mg for nj in normal],
                (s.limits.friction_mu**2 * force[2] ** 2 - force[0] ** 2 - force[1] ** 2) / mg**2,
                1 - tilt / th,
                1 + tilt / th,
                (shape - b_lo) / width,
                (b_hi - shape) / width,
            )
            + slack
        )
        rows_0 = ca.substitute(rows, d, ca.DM.zeros(ND)) if observed else rows
        self.path = ca.Function("path", [z, u, *extra], [rows_0], ["z", "u", *names], ["h"])
        # one Function for both, so that the RK stages are built once in the QP data and the NLP
        self.step_path = ca.Function(
            "step_path",
            [z, u, d, *extra],
            [z_next, rows],
            ["z", "u", "d", *names],
            ["z_next", "h"],
        )
        self.n_path = rows.shape[0]

    def _build_cost(self):
        """The least-squares stage residual and the terminal residual: with the settings'
        weights (residual, terminal: the NLP solvers'), and with the weights' square roots as an
        input (residual_weighted, terminal_weighted: the compiled QP's, so that retuning a weight
        compiles nothing; cost_sqrt_weights holds the settings' values for them)."""
        s, z, u = self.settings, self._z, self._u
        # least-squares residual of one stage: r(z, u, ref, c)ᵀ r is the stage cost, c (0 or 1)
        # says whether the node's heading error counts (settings.cost.track_from_s; with it at 0
        # every node counts and c is unused: the expression graph, so the rounding, of before it)
        ref, count_in = ca.SX.sym("ref"), ca.SX.sym("count")
        count = count_in if s.cost.track_from_s > 0 else 1.0
        #: √ of [w_heading, w_db, w_tilt_rate, w_ddb, W_SLACK, w_heading + w_terminal]
        self.cost_sqrt_weights = np.sqrt(
            [
                s.cost.w_heading,
                s.cost.w_db,
                s.cost.w_tilt_rate,
                s.cost.w_ddb,
                W_SLACK,
                s.cost.w_heading + s.cost.w_terminal,
            ]
        )

        def stage(sw):
            return ca.vertcat(
                sw[0] * count * (z[1] - math.pi - ref),
                sw[1] * z[6],
                sw[2] * z[2],
                sw[3] * u[0],
                sw[4] * u[1],
            )

        def terminal(sw):
            return sw[5] * count * (z[1] - math.pi - ref)

        sw = ca.SX.sym("sqrt_weights", len(self.cost_sqrt_weights))
        values = [float(v) for v in self.cost_sqrt_weights]
        names = ["z", "u", "ref", "count"]
        self.residual = ca.Function(
            "residual", [z, u, ref, count_in], [stage(values)], names, ["r"]
        )
        self.residual_weighted = ca.Function(
            "residual_weighted", [z, u, ref, count_in, sw], [stage(sw)], [*names, "sw"], ["r"]
        )
        self.cost_linear = np.array([0.0, W_SLACK])  # the exact-penalty part, linear in the slack
        names = ["z", "ref", "count"]
        self.terminal = ca.Function(
            "terminal", [z, ref, count_in], [terminal(values)], names, ["r"]
        )
        self.terminal_weighted = ca.Function(
            "terminal_weighted", [z, ref, count_in, sw], [terminal(sw)], [*names, "sw"], ["r"]
        )

    def _build_bounds(self):
        """The state and input boxes z_lb, z_ub, u_lb, u_ub."""
        s = self.settings
        b_lo, b_hi = self.band
        # a hard tilt box well beyond the soft bound keeps iterates away from the Euler
        # singularity of the ring lying flat (θ = 0, π)
        hard = math.radians(min(HARD_TILT_MAX_DEG, s.limits.tilt_max_deg + HARD_TILT_MARGIN_DEG))
        # and boxes on the tilt and heading rates far beyond anything the ring does (|θ̇| stays
        # below ~3 rad/s, |ψ̇| below ~2 rad/s in every run measured) keep linearised plans sane
        self.z_lb = np.array(
            [math.pi / 2 - hard, -np.inf, -RATE_BOX, -RATE_BOX, -SPIN_BOX, b_lo, -s.limits.db_max]
        )
        self.z_ub = np.array(
            [math.pi / 2 + hard, np.inf, RATE_BOX, RATE_BOX, SPIN_BOX, b_hi, s.limits.db_max]
        )
        self.u_lb, self.u_ub = (
            np.array([-s.limits.ddb_max, 0.0]),
            np.array([s.limits.ddb_max, np.inf]),
        )

    def stage_couples_of(self, Z, U, disturbance=None, stages=None) -> np.ndarray:
        """The stage couples (len(stages) × NL; all N stages by default) of the plan Z (N + 1
        nodes), U (N inputs): each linearised at its interval's midpoint, (z_k + z_{k+1}) / 2
        under u_k.  The couple of the interval's start would drop its change along the
        interval: over 1 s under b̈ = sin, the heading 2.8x farther from RK4 on the exact
        couple (tests/test_couple.py)."""
        Z, U = np.asarray(Z, dtype=float), np.asarray(U, dtype=float)
        k = np.arange(self.N) if stages is None else np.asarray(stages)
        return self.linearise((Z[k] + Z[k + 1]) / 2, U[k], disturbance)

    def linearise(self, Z, U, disturbance=None) -> np.ndarray | None:
        """The couples (n × NL) linearised at the states Z and inputs U (n of each) on the
        model's slope (with d's slope entry when the OCP takes it); None unless "patch"."""
        if not self.nl:
            return None
        params = list(self.params)
        if self.slope_in_d and disturbance is not None:
            params[3] += float(disturbance[3])
        return self.couple.linearise(Z, U, params)

    def inside(self, z) -> bool:
        """z is finite and inside the state box [z_lb, z_ub]."""
        return bool(np.all(np.isfinite(z)) and np.all(z >= self.z_lb) and np.all(z <= self.z_ub))

    def advance(self, z, u, disturbance=None, couple=None) -> np.ndarray:
        """One control interval of the OCP's model from z under u = [b̈, slack]: with the
        observer's estimate d when the observer is on (settings.estimation.disturbance_tau_s >
        0); with
        the "patch" prediction on the stage couple ``couple`` (NL; default: linearised at the
        interval's midpoint, which a first pass on the couple at z finds)."""
        extra = []
        if self.nl:
            if couple is None:
                first = self.advance(z, u, disturbance, self.linearise([z], [u], disturbance)[0])
                couple = self.linearise([(np.asarray(z) + first) / 2], [u], disturbance)[0]
            extra = [couple]
        if disturbance is None or not self.observed:
            return np.array(self.step(z, u, *extra)).ravel()
        return np.array(self.step_d(z, u, disturbance, *extra)).ravel()
