"""The estimator: offset-free prediction and the slope, on the same CasADi Functions.

Public entry point
------------------
DisturbanceObserver(ocp)   .reset(slope), .update(z, u) -> d, .d: the estimate of the prediction
                           model's error in (θ̈, ψ̈, φ̈) (rad/s²) and in its slope (rad), which the
                           OCP holds constant over the horizon (its parameter p's last ND entries).

Over one control interval the model with the current estimate predicts the rates
r(z, u, d) = (θ̇, ψ̇, φ̇) at its end; the measured rates differ by e.  J = ∂r/∂d comes from the
OCP's own RK4 step (``step_d``).

- The slope's start (``slope_start`` = "measured", the default): the slope the hub's IMU reads
  before the run, minus the model's, is d₃ from the first solve on; with ``slope_tau_s`` = 0
  (the default) it stays there.
- The slope (``slope_tau_s`` > 0): the slope error that explains the spin rate's error is
  e_φ̇ / j_φ̇ with j the slope's column of J (a rolling ring's spin accelerates by about
  g cos α / 2R per radian of slope, 19 rad/s² on the paper's ring: one interval shows a 5°
  error as 0.08 rad/s of spin rate).  The spin row only: a least-squares step on all three
  rates absorbed the tilt and heading errors the ring model leaves (it read 10.5° on the 15°
  twin).  Low-pass filtered with time constant τ_α: d₃ ← d₃ + α e_φ̇ / j_φ̇, α = dt / (τ + dt),
  and clipped to ±SLOPE_MAX_DEG.  What it explains (j times the change) is taken off e.
- The accelerations (``disturbance_tau_s`` > 0): the d that would have explained the rest of e
  is d + J₃⁻¹ e (J₃: the three acceleration columns, ≈ dt·I plus the gyroscopic coupling of the
  spinning ring, which moves a heading error into the tilt within one interval), filtered the
  same way with τ: the steady-state observer of a slowly drifting (random-walk) disturbance
  when the state is measured, as the hub's IMU and the shape encoders measure it here.  It
  corrects what the model does not know (a mass, the patch's slow effect it under-predicts) for
  as long as the error is slow next to τ.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .model import ND, NU, NZ

#: |d| beyond this (rad/s², per row) is clipped: ten times the largest error of the ring model
#: measured on the twin's identification runs; a measurement glitch must not steer the plan
D_MAX = 20.0
#: the slope estimate stays within the scenario's ± this (deg): beyond the robustness table's
#: 10° and 20° by 3°, so that a glitch in the spin rate cannot carry the model to another hill
SLOPE_MAX_DEG = 8.0


def _clip_slope(error: float) -> float:
    """A slope error (rad) within ±SLOPE_MAX_DEG."""
    limit = math.radians(SLOPE_MAX_DEG)
    return float(np.clip(error, -limit, limit))


class DisturbanceObserver:
    """The model-error estimator of the module docstring: d stays where ``reset`` puts it (0, or
    the read slope's offset) unless ``ocp.settings.estimation.disturbance_tau_s`` or
    ``slope_tau_s`` > 0."""

    def __init__(self, ocp):
        self.ocp = ocp
        self.tau = ocp.settings.estimation.disturbance_tau_s
        self.tau_slope = ocp.settings.estimation.slope_tau_s
        if self.learning:
            z, u, d = ca.SX.sym("z", NZ), ca.SX.sym("u", NU), ca.SX.sym("d", ND)
            rates = ocp.step_d(z, u, d)[2:5]
            self.predict = ca.Function(
                "observer_predict", [z, u, d], [rates, ca.jacobian(rates, d)]
            )
        self.reset()

    @property
    def active(self) -> bool:
        """The OCP takes d (an estimator on, or the slope read before the run)."""
        return self.ocp.observed

    @property
    def learning(self) -> bool:
        """``update`` moves d (an estimator's τ > 0)."""
        return self.tau > 0 or self.tau_slope > 0

    def reset(self, slope: float | None = None) -> None:
        """Start over: d = 0, or with the model's slope in d (``slope_start`` = "measured" or
        the slope estimator on) and ``slope`` (rad) given (a measurement of the plant's slope),
        the slope's entry at ``slope`` minus the model's (clipped like the estimate)."""
        self.d = np.zeros(ND)
        self._last = None
        if slope is not None and self.ocp.slope_in_d:
            self.d[3] = _clip_slope(slope - self.ocp.params[3])

    def update(self, z, u_applied: float | None) -> np.ndarray:
        """Take the measured state z after the input ``u_applied`` (b̈, m/s²) was held over the
        last interval (None at the first step); return the new estimate d."""
        z = np.asarray(z, dtype=float)
        if self.learning and self._last is not None and u_applied is not None:
            dt = self.ocp.dt
            rates, jac = self.predict(self._last, [float(u_applied), 0.0], self.d)
            jac = np.array(jac)
            error = z[2:5] - np.array(rates).ravel()
            if self.tau_slope > 0:
                j = jac[:, 3]
                step = float(error[2] / j[2])
                if math.isfinite(step):
                    new = _clip_slope(self.d[3] + dt / (self.tau_slope + dt) * step)
                    error = error - j * (new - self.d[3])
                    self.d[3] = new
            if self.tau > 0:
                step = np.linalg.solve(jac[:, :3], error)
                if np.all(np.isfinite(step)):
                    alpha = dt / (self.tau + dt)
                    self.d[:3] = np.clip(self.d[:3] + alpha * step, -D_MAX, D_MAX)
        self._last = z.copy()
        return self.d
