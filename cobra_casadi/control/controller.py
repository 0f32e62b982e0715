"""Receding-horizon control: solve, apply the first input through the safety filter, shift.

Public entry points
-------------------
Controller(ocp, solver)   .reset(z0, t0, reference) (the cold solve before the loop),
                          controller(z, t, reference) -> (b̈, StepInfo); .failures, .init,
                          .solver_name, .compiled, .observer (DisturbanceObserver).
StepInfo                  what one step did (status, solve time, fallback, plan ends, governor,
                          the observer's disturbance estimate).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .estimator import DisturbanceObserver
from .model import ND
from .ocp import HeadingOCP
from .settings import FALLBACK_U_MAX, INIT_MAX_ITER, INIT_RELINEARISE
from .solvers import NLPSolver, RTISolver, SolveResult, SolverStatus, make_solver


@dataclass
class StepInfo:
    """What one controller step did.

    ``status`` is the solver's status name, ``solve_ms`` its wall time (ms), ``fallback`` whether
    the previous plan was used instead, ``predicted_end_deg`` and ``ref_end_deg`` the plan's and
    the reference's heading at the end of the horizon (deg)."""

    status: str
    solve_ms: float
    fallback: bool
    predicted_end_deg: float
    ref_end_deg: float
    planned_u: float = float("nan")  # the plan's b̈ before the safety filter (m/s²)
    governed: bool = False  # the reference governor clipped this step's reference
    # the observer's estimate d: (θ̈, ψ̈, φ̈) errors (rad/s²) and the slope's (rad)
    disturbance: tuple = (0.0,) * ND
    # after the input is out: the stage couples re-linearised for the next step (ms)
    prepare_ms: float = 0.0


class Controller:
    """Receding-horizon heading control: solve, apply the first input, shift the plan.

    A solver failure, an exception, a NaN or a solve over settings.solver.time_limit_s never
    stops the loop: the controller applies the next input of the previous plan (shifted, so it
    is the input that plan had for this step), counts it in ``failures`` and tries again next
    step.
    """

    def __init__(self, ocp: HeadingOCP, solver=None):
        self.ocp = ocp
        self.solver = (
            solver
            if solver is not None and not isinstance(solver, str)
            else make_solver(ocp, solver)
        )
        self.w = None
        self.failures = 0
        self.init = {"solve_ms": 0.0, "iterations": 0, "status": "not started"}
        self.ref_end = math.nan
        self.governed = False
        self.observer = DisturbanceObserver(ocp)
        self.u_applied = None
        #: the stage couples of the last solve's p (N × NL; "patch" prediction only)
        self.couples = None
        self._cycle = 0
        #: whether the last preparation left the next step's couples (params() re-linearises none)
        self._prepared = False

    @property
    def solver_name(self) -> str:
        return self.solver.name

    @property
    def compiled(self) -> bool:
        return bool(self.solver.compiled)

    def params(self, z, t: float, reference) -> np.ndarray:
        """p of the OCP: z, the horizon's reference (rad) clipped to the current heading ±
        ref_window_deg (the reference governor; ``governed`` says whether it clipped), which of
        its nodes count (settings.cost.track_from_s), the observer's disturbance estimate d and,
        with the "patch" prediction, the stage couples (``couples``): those the last
        preparation left, or, where none ran (the first step, a plan re-initialised), the stale
        set linearised along the guess ``w`` with its first node at z."""
        refs, self.ref_end, self.governed = self._references(z, t, reference)
        if self.ocp.nl:
            Z, U = self.ocp.split(self.w)
            Z[0] = z
            d = self.observer.d
            if self.couples is None:
                self.couples = self.ocp.stage_couples_of(Z, U, d)
            elif not self._prepared:
                stages = self._stale_stages()
                self.couples[stages] = self.ocp.stage_couples_of(Z, U, d, stages)
            self._prepared = False
        return self.ocp.params_vector(z, refs, self.ocp.counts(t), self.observer.d, self.couples)

    def _references(self, z, t: float, reference):
        """(the horizon's references (rad), the last one unclipped, whether the governor
        clipped): reference(t + k dt) clipped to z's heading ± ref_window_deg."""
        refs = np.radians(reference(t + self.ocp.dt * np.arange(self.ocp.N + 1)))
        window = math.radians(self.ocp.settings.cost.ref_window_deg)
        if window <= 0:
            return refs, float(refs[-1]), False
        heading = float(z[1]) - math.pi
        clipped = np.clip(refs, heading - window, heading + window)
        return clipped, float(refs[-1]), bool(np.any(clipped != refs))

    def _stale_stages(self) -> np.ndarray:
        """The stages whose couple this step re-linearises.  With settings.model.couple_refresh
        = n > 0
        (all stages with 0) and couples kept from the last step (shifted by one stage): the
        first n // 2 stages (where the plan moves most from step to step), the new last stage
        and a window of the rest cycling through the horizon."""
        n, last = self.ocp.settings.model.couple_refresh, self.ocp.N - 1
        if n <= 0 or n > last:
            return np.arange(self.ocp.N)
        head = max(n // 2, 1)
        rest = np.arange(head, last)
        window = max(n - head - 1, 0)
        if len(rest) == 0 or window == 0:
            return np.r_[np.arange(head), last]
        start = self._cycle % len(rest)
        self._cycle += window
        cycled = np.take(rest, start + np.arange(window), mode="wrap")
        return np.unique(np.r_[np.arange(head), cycled, last])

    def reset(self, z0, t0: float = 0.0, reference=None, slope: float | None = None):
        """Start from a rollout of the model (b̈ = 0) and, given the reference, solve the OCP to
        convergence before the loop starts (a cold IPOPT solve; for rti too, whose full
        Gauss-Newton steps diverge from a rollout): a real
        controller does this while the robot waits.  ``slope``: the plant's slope as measured
        before the run (rad), where the slope estimate starts (None: the model's).  Sets
        ``init`` (time, iterations, status, the slope estimate's start in deg)."""
        self.solver.reset()
        self.observer.reset(slope)
        # the rollout on the slope read before the run: on the nominal one the cold solve of a
        # 10° run started from a 15° rollout and its hold was 1.78° (patch prediction; 0.39°
        # from the read slope; the ring model 0.16° -> 0.12°)
        self.w = self.ocp.initial_guess(z0, disturbance=self.observer.d)
        self.u_applied = None
        self.couples, self._cycle, self._prepared = None, 0, False
        self.failures = 0
        self.init = {
            "solve_ms": 0.0,
            "iterations": 0,
            "status": "rollout only",
            "slope_start_deg": self.ocp.scenario.slope.angle_deg + math.degrees(self.observer.d[3]),
        }
        if reference is None:
            return
        p = self.params(z0, t0, reference)
        t = time.perf_counter()
        if isinstance(self.solver, NLPSolver):
            init = self.solver
        else:  # full steps from a rollout diverge: converge with IPOPT once
            init = NLPSolver(self.ocp, "ipopt", max_iter=INIT_MAX_ITER)
        result = init.solve(self.w, p)
        # the patch prediction: the couples of the rollout, then of each solution in turn
        for _ in range(INIT_RELINEARISE if self.ocp.nl and result.ok else 0):
            self.w, self.couples = result.iterate, None
            result = init.solve(self.w, self.params(z0, t0, reference))
            if not result.ok:
                break
        self.init.update(
            solve_ms=(time.perf_counter() - t) * 1e3,
            iterations=result.info.get("iter"),
            status=str(result),
        )
        if result.ok:
            self.w = result.iterate

    def _shift(self, w):
        ocp = self.ocp
        Z, U = ocp.split(w)
        zN = Z[-1]
        # the appended input holds ḃ (b̈ = 0) unless that would take b out of its band
        u_last = np.array([ocp.safety.shape_safe(zN, 0.0), 0.0])
        z_new = ocp.advance(zN, u_last, self.observer.d)
        if not ocp.inside(z_new):
            z_new = zN.copy()
        U2 = np.vstack([U[1:], u_last])
        Z2 = np.vstack([Z[1:], z_new])
        if self.couples is not None:  # stage k + 1's couple is stage k's next step
            self.couples = np.vstack([self.couples[1:], self.couples[-1:]])
        w2 = ocp.join(Z2, U2)
        if not np.all(np.isfinite(w2)):
            return None  # reinitialise from a rollout next step
        return w2

    def __call__(self, z, t: float, reference) -> tuple[float, StepInfo]:
        ocp = self.ocp
        if self.w is None:
            self.w = ocp.initial_guess(z)
        t0 = time.perf_counter()  # the observer's update is on the path to the input too
        self.observer.update(z, self.u_applied)
        p = self.params(z, t, reference)
        guess = self.w
        try:
            result = self.solver.solve(guess, p)
        except Exception as exc:  # noqa: BLE001 - a failed solve must not end the loop
            result = SolveResult(guess, SolverStatus.ERROR, f"error:{type(exc).__name__}")
        limit = ocp.settings.solver.time_limit_s
        if result.ok and limit > 0 and time.perf_counter() - t0 > limit:
            result = SolveResult(result.iterate, SolverStatus.TIMEOUT, info=result.info)
        w, status = result.iterate, str(result)
        fallback = not result.ok
        plan = guess if fallback else w  # on failure: the shifted previous plan
        planned_u = float(ocp.split(plan)[1][0, 0])
        planned_u = planned_u if math.isfinite(planned_u) else 0.0
        # the jerk bound's last input: b̈ = 0 before the first interval (the shape starts at rest)
        last = 0.0 if self.u_applied is None else self.u_applied
        first = None if self.couples is None else self.couples[0]
        u = ocp.safety.safe_input(z, planned_u, last, first)
        self.u_applied = u
        # measurement to applied input: the solve and the safety filter (what follows prepares
        # the next step, after the input is out)
        solve_ms = (time.perf_counter() - t0) * 1e3
        if fallback:
            self.failures += 1
            # next step starts from a dynamically consistent plan: the shifted inputs rolled out
            # from the measured state (a failed QP often comes from a plan gone inconsistent)
            Ug = ocp.split(guess)[1]
            rolled = ocp.initial_guess(
                z, np.clip(Ug, ocp.u_lb, np.minimum(ocp.u_ub, FALLBACK_U_MAX)), self.observer.d
            )
            if np.all(np.isfinite(rolled)):
                plan = rolled
        Z = ocp.split(plan)[0]
        self.solver.shift()
        self.w = self._shift(w if result.status is SolverStatus.TIMEOUT else plan)
        info = StepInfo(
            status,
            solve_ms,
            fallback,
            math.degrees(Z[-1, 1] - math.pi),
            math.degrees(self.ref_end),
            planned_u,
            self.governed,
            tuple(float(v) for v in self.observer.d),
        )
        t1 = time.perf_counter()
        self._prepare(t + ocp.dt, reference)
        info.prepare_ms = (time.perf_counter() - t1) * 1e3
        return u, info

    def _prepare(self, t: float, reference):
        """The real-time iteration's preparation phase, after the input is out, for the step at
        ``t``: re-linearise the stale stage couples along the shifted plan, then
        settings.solver.rti.prepare_iterations times solve the QP on them from the plan's prediction
        of the next measurement and re-linearise along its solution.  The next measurement goes
        straight to the QP, which evaluates stage 0's affine couple at the measured state: what
        linearising it at the prediction drops is second order in the prediction's error.  A
        failed preparation QP keeps the shifted plan; with the NLP solvers there is none."""
        if not self.ocp.nl or self.w is None or self.couples is None:
            return
        ocp, d = self.ocp, self.observer.d
        stages = self._stale_stages()
        # the NLP solvers converge at the measurement: a preparation solve would only repeat it
        iterations = (
            ocp.settings.solver.rti.prepare_iterations if isinstance(self.solver, RTISolver) else 0
        )
        for i in range(iterations + 1):
            if i:
                Z = ocp.split(self.w)[0]
                refs = self._references(Z[0], t, reference)[0]
                p = ocp.params_vector(Z[0], refs, ocp.counts(t), d, self.couples)
                try:
                    result = self.solver.solve(self.w, p)
                except Exception:  # noqa: BLE001 - the feedback step does without it
                    break
                if not result.ok or not np.all(np.isfinite(result.iterate)):
                    break
                self.w = np.asarray(result.iterate)
            Z, U = ocp.split(self.w)
            self.couples[stages] = ocp.stage_couples_of(Z, U, d, stages)
        self._prepared = True
