"""The derived patch couple for the "patch" prediction model, linearised along the plan.

The patch model (``cobra simulate --model patch``, docs/model.md) is the ring as a torus plus the
couple its contact patch exerts: rolling resistance of the damped bed and the friction field's
pivot moment, each from nested Newton solves (the sink, the slip).  One evaluation costs ~40 µs
compiled; its Jacobian through the unrolled solves is 340 k instructions, which gcc took over
four minutes to compile.  An OCP that evaluated the couple at every RK stage of every interval
would spend ~0.66 s per SQP step (60 intervals × 4 RK4 steps × 4 stages).

So the OCP sees the couple as affine in the stage's state and input,

    couple(ξ) ≈ c0_k + J_k ξ,   ξ = [θ, ψ, θ̇, ψ̇, φ̇, b, ḃ, b̈] = [z, b̈],

with (c0_k, J_k) parameters of stage k, taken at the plan being improved: the same point a
real-time iteration linearises the rest of the model at, so the QP's dynamics Jacobian is the
full patch model's at the guess.  What the affine form drops is the couple's curvature inside
one interval.  The heading is in ξ: on a slope, gravity's gimbal-frame components turn with it,
and so do the contact force's and the friction the patch must supply.  (c0, J) come from the
generated, compiled ``patch_outputs_<mass_model>`` by forward differences (9 evaluations per
stage, batched in one mapped call): no new code to compile.

Public entry points
-------------------
NL                       parameters per stage: c0 (3), then J (3 × 8, column-major).
XI_NAMES                 ξ's entries.
xi_of(z, u)              ξ of the controller's state z and input u (SX or numbers).
affine_couple(l, z, u)   c0 + J ξ (SX).
PatchCouple(mass_model, discrete)
                         .linearise(Z, U, params) -> (n, NL) for n stages (one batched call);
                         .couple(z, u, params) -> the exact couple (3,) at one point.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model import load_model
from .model import X_OF_Z

XI_NAMES = ("theta", "psi", "dtheta", "dpsi", "dphi", "b", "db", "ddb")
NXI = len(XI_NAMES)
NL = 3 + 3 * NXI
#: forward-difference steps per entry of ξ (rad, rad/s, m, m/s, m/s²): the couple's nested
#: solves run a fixed number of Newton steps to ~1e-12, so the quotient's rounding error is
#: ~1e-12 / h ≈ 1e-6 of its size while the truncation error is h × the curvature
FD_STEPS = np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-5, 1e-7, 1e-6, 1e-5])
COUPLE_COLUMNS = ("couple_tilt", "couple_pivot", "couple_rolling")


def xi_of(z, u):
    """ξ = [θ, ψ, θ̇, ψ̇, φ̇, b, ḃ, b̈] of z = [θ, ψ, θ̇, ψ̇, φ̇, b, ḃ] and u = [b̈, ...]."""
    if isinstance(z, (ca.SX, ca.MX, ca.DM)):
        return ca.vertcat(z, u[0])
    return np.append(np.asarray(z, dtype=float), float(np.asarray(u).ravel()[0]))


def affine_couple(l, z, u):
    """The couple c0 + J ξ(z, u) (N m, gimbal-frame [tilt, pivot, rolling]) of stage data l."""
    return l[:3] + ca.mtimes(ca.reshape(l[3:NL], 3, NXI), xi_of(z, u))


class PatchCouple:
    """The patch couple of one contact law (the scenario's [discrete] vector) and mass model."""

    def __init__(self, mass_model: str, discrete):
        self.model = load_model()
        manifest = self.model.manifest
        columns = list(manifest["output_columns"]) + list(manifest["patch_columns"])
        self.rows = [columns.index(c) for c in COUPLE_COLUMNS]
        self.name = f"patch_outputs_{mass_model}"
        self.discrete = np.asarray(discrete, dtype=float)
        self._one = self.model.function(self.name)

    @staticmethod
    def _inputs(xi):
        """(x (8 × m), shape (3 × m)) of ξ columns (8 × m): φ and p_c enter no output used."""
        m = xi.shape[1]
        x = np.zeros((8, m))
        x[list(X_OF_Z)] = xi[:5]
        return x, xi[5:8]

    def couple(self, z, u, params) -> np.ndarray:
        """The exact couple (N m) at z, u on [m, P, g, α]."""
        x, shape = self._inputs(xi_of(z, u)[:, None])
        out = np.array(self._one(x, shape, np.asarray(params, float), self.discrete))
        return out[self.rows, 0]

    def linearise(self, Z, U, params) -> np.ndarray:
        """(n, NL): per stage k, c0_k and J_k (column-major) of the couple at (Z[k], U[k])."""
        Z, U = np.atleast_2d(np.asarray(Z, dtype=float)), np.atleast_2d(np.asarray(U, float))
        if len(Z) != len(U):
            raise ValueError(f"linearise: {len(Z)} states but {len(U)} inputs")
        n = len(Z)
        xi = np.vstack([Z.T, U[:, :1].T])  # 8 × n: ξ = [z, b̈]
        cols = np.repeat(xi[:, None, :], NXI + 1, axis=1)  # [entry, column set, stage]
        cols[np.arange(NXI), np.arange(1, NXI + 1), :] += FD_STEPS[:, None]
        x, shape = self._inputs(cols.reshape(NXI, -1))
        batch = self.model.mapped(self.name, n * (NXI + 1))
        out = np.array(batch(x, shape, np.asarray(params, float), self.discrete))
        c = out[self.rows].reshape(3, NXI + 1, n)
        J = (c[:, 1:, :] - c[:, :1, :]) / FD_STEPS[None, :, None]  # 3 × 8 × n
        c0 = c[:, 0, :] - np.einsum("ijk,jk->ik", J, xi)
        return np.vstack([c0, J.transpose(1, 0, 2).reshape(3 * NXI, n)]).T
