"""The controller's state and the pieces of its prediction model.

Public entry points
-------------------
NZ, NU, Z_NAMES, X_OF_Z        z = [θ, ψ, θ̇, ψ̇, φ̇, b, ḃ], u = [b̈, slack]; where z's tumbling part
                               sits in the full state x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy].
z_from_x(x, b, ḃ)              z of a measured state.
rk4(rhs, z, u, h), full_x(z)   one RK4 step; x (SX/MX) with φ, p_c set to 0 (no right-hand side
                               depends on them).
PostureFit                     Chebyshev fit of the generated posture over the b band.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.polynomial import chebyshev as cheb

from ..model import load_model
from .settings import POSTURE_FIT_CHECKS, POSTURE_FIT_DEGREES

NZ, NU = 7, 2  # u = [b̈, slack of the path constraints]
#: the estimator's parameters d: errors of the model's θ̈, ψ̈, φ̈ (rad/s²) and of its slope (rad)
ND = 4
Z_NAMES = ("theta", "psi", "dtheta", "dpsi", "dphi", "b", "db")
#: positions of z's tumbling part in the full state x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy]
X_OF_Z = (0, 1, 3, 4, 5)


def z_from_x(x, b: float, db: float) -> np.ndarray:
    """z from the full state x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy] and the shape (b, ḃ)."""
    x = np.asarray(x, dtype=float).ravel()
    return np.concatenate([x[list(X_OF_Z)], [b, db]])


def rk4(rhs: ca.Function, z, u, h: float):
    """One classical RK4 step of length h under the input u held constant."""
    k1 = rhs(z, u)
    k2 = rhs(z + h / 2 * k1, u)
    k3 = rhs(z + h / 2 * k2, u)
    k4 = rhs(z + h * k3, u)
    return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def full_x(z):
    """x(8) from z (SX/MX): φ, p_c do not enter any right-hand side; set to 0."""
    zero = ca.DM.zeros(1)
    return ca.vertcat(z[0], z[1], zero, z[2], z[3], z[4], zero, zero)


class PostureFit:
    """Chebyshev fit of the generated posture over [lo, hi]: I1(b), I2(b) (I3 = I1 + I2, exact
    in the derivation) and their b-derivatives (inertia rates = I'(b) ḃ, as derived)."""

    def __init__(
        self, mass_model: str, mass: float, perimeter: float, lo: float, hi: float, tol: float
    ):
        f = load_model().function(f"posture_{mass_model}")
        self.lo, self.hi = lo, hi
        check_b = np.linspace(lo, hi, POSTURE_FIT_CHECKS)
        outputs = [f(b, 1.0, mass, perimeter) for b in check_b]
        ref = np.array([np.array(o[2]).ravel() for o in outputs])
        dref = np.array([np.array(o[3]).ravel() for o in outputs])
        scale, dscale = np.abs(ref).max(), np.abs(dref).max()
        s_check = self._s(check_b)
        for deg in POSTURE_FIT_DEGREES:
            nodes = np.cos(np.pi * (np.arange(deg + 1) + 0.5) / (deg + 1))
            vals = np.array(
                [np.array(f(b, 0.0, mass, perimeter)[2]).ravel()[:2] for b in self._b(nodes)]
            )
            coef = cheb.chebfit(nodes, vals, deg)  # (deg+1) x 2
            dcoef = cheb.chebder(coef) * 2 / (hi - lo)
            err = np.abs(cheb.chebval(s_check, coef).T - ref[:, :2]).max() / scale
            derr = np.abs(cheb.chebval(s_check, dcoef).T - dref[:, :2]).max() / dscale
            if err <= tol:
                break
        self.degree, self.coef, self.dcoef = deg, coef, dcoef
        self.error = {
            "inertia_rel": float(err),
            "inertia_rate_rel": float(derr),
            "degree": deg,
            "band_m": [lo, hi],
        }

    def _s(self, b):
        return 2 * (b - self.lo) / (self.hi - self.lo) - 1

    def _b(self, s):
        return self.lo + (self.hi - self.lo) * (s + 1) / 2

    @staticmethod
    def _clenshaw(s, c):
        b1, b2 = 0, 0
        for ck in c[:0:-1]:
            b1, b2 = 2 * s * b1 - b2 + ck, b1
        return s * b1 - b2 + c[0]

    def y(self, b, db):
        """y = [I1, I2, I3, dI1, dI2, dI3, b, ḃ] (SX/MX expressions).  Outside the fitted band
        the fit is held at its ends (a safety net: the OCP keeps b inside the band)."""
        s = ca.fmin(ca.fmax(self._s(b), -1), 1)
        i1, i2 = (self._clenshaw(s, self.coef[:, j]) for j in range(2))
        d1, d2 = (self._clenshaw(s, self.dcoef[:, j]) * db for j in range(2))
        return ca.vertcat(i1, i2, i1 + i2, d1, d2, d1 + d2, b, db)
