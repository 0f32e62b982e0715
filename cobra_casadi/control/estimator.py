"""The disturbance observer: offset-free prediction on the same CasADi Functions.

Public entry point
------------------
DisturbanceObserver(ocp)   .reset(), .update(z, u) -> d, .d: the estimate of the prediction
                           model's error in (θ̈, ψ̈, φ̈) (rad/s²), which the OCP adds to the model
                           as a constant over the horizon (its parameter p's last ND entries).

Over one control interval the model with the current estimate predicts the rates
r(z, u, d) = (θ̇, ψ̇, φ̇) at its end; the measured rates differ by e.  The d that would have
explained them is d + J⁻¹ e with J = ∂r/∂d (from the OCP's own RK4 step, ``step_d``; J ≈ dt·I
plus the gyroscopic coupling of the spinning ring, which moves a heading error into the tilt
within one interval).  d is that low-pass filtered with time constant ``disturbance_tau_s``:
d ← d + α J⁻¹ e, α = dt / (τ + dt), the steady-state observer of a slowly drifting (random-walk)
disturbance when the state is measured, as the hub's IMU and the shape encoders measure it
here.  It corrects what the model does not know (a slope, a mass,
the patch's slow effect it under-predicts) for as long as the error is slow next to τ.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .model import ND, NU, NZ

#: |d| beyond this (rad/s², per row) is clipped: ten times the largest error of the ring model
#: measured on the twin's identification runs; a measurement glitch must not steer the plan
D_MAX = 20.0


class DisturbanceObserver:
    """Low-pass observer of the model's acceleration error (module docstring); off (d = 0
    always) unless ``ocp.settings.disturbance_tau_s`` > 0."""

    def __init__(self, ocp):
        self.ocp = ocp
        self.tau = ocp.settings.disturbance_tau_s
        if self.active:
            z, u, d = ca.SX.sym("z", NZ), ca.SX.sym("u", NU), ca.SX.sym("d", ND)
            rates = ocp.step_d(z, u, d)[2:5]
            self.predict = ca.Function(
                "observer_predict", [z, u, d], [rates, ca.jacobian(rates, d)]
            )
        self.reset()

    @property
    def active(self) -> bool:
        return self.ocp.observed

    def reset(self) -> None:
        self.d = np.zeros(ND)
        self._last = None

    def update(self, z, u_applied: float | None) -> np.ndarray:
        """Take the measured state z after the input ``u_applied`` (b̈, m/s²) was held over the
        last interval (None at the first step); return the new estimate d."""
        z = np.asarray(z, dtype=float)
        if self.active and self._last is not None and u_applied is not None:
            dt = self.ocp.dt
            rates, jac = self.predict(self._last, [float(u_applied), 0.0], self.d)
            error = z[2:5] - np.array(rates).ravel()
            step = np.linalg.solve(np.array(jac), error)
            if np.all(np.isfinite(step)):
                alpha = dt / (self.tau + dt)
                self.d = np.clip(self.d + alpha * step, -D_MAX, D_MAX)
        self._last = z.copy()
        return self.d
