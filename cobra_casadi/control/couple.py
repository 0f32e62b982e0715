"""The derived patch couple for the "patch" prediction model, linearised along the plan.

The patch model (``cobra simulate --model patch``, docs/guide/model.md) is the ring as a torus plus
the couple its contact patch exerts: rolling resistance of the damped bed and the friction field's
pivot moment, each from nested Newton solves (the sink, the slip). One evaluation costs ~40 µs
compiled; its Jacobian through the unrolled solves is 340 k instructions, which gcc took over four
minutes to compile. An OCP that evaluated the couple at every RK stage of every interval would spend
~0.66 s per SQP step (60 intervals × 4 RK4 steps × 4 stages).

So the OCP sees the couple as affine in the stage's state and input,

    couple(ξ) ≈ c0_k + J_k ξ,   ξ = [θ, ψ, θ̇, ψ̇, φ̇, b, ḃ, b̈] = [z, b̈],

with (c0_k, J_k) parameters of stage k, taken at the plan being improved: the same point a
real-time iteration linearises the rest of the model at, so the QP's dynamics Jacobian is the
full patch model's at the guess.  What the affine form drops is the couple's curvature inside
one interval.  The heading is in ξ: on a slope, gravity's gimbal-frame components turn with
it, and so do the contact force's and the friction the patch must supply.

(c0, J) come from two compiled calls per stage, batched over the stages:
``patch_outputs_<mass_model>`` for the couple c and the sink and slip it converged to, then
``patch_couple_pass`` (one more pass P from there, and its Jacobian) for the implicit function
theorem at the fixed point, J = (I - P_c)^-1 P_ξ, with the posture's derivatives in b and ḃ
chained in: ~0.2 ms per stage, a third of differencing the nested solves.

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
from .model import X_OF_Z, full_x

XI_NAMES = ("theta", "psi", "dtheta", "dpsi", "dphi", "b", "db", "ddb")
NXI = len(XI_NAMES)
NL = 3 + 3 * NXI
COUPLE_COLUMNS = ("couple_tilt", "couple_pivot", "couple_rolling")
#: what patch_couple_pass starts from, after the couple
START_COLUMNS = ("sink", "slip_1", "slip_lateral")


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
        self.start_rows = [columns.index(c) for c in START_COLUMNS]
        self.name = f"patch_outputs_{mass_model}"
        self.discrete = np.asarray(discrete, dtype=float)
        self._one = self.model.function(self.name)
        self._stage = self._stage_function(mass_model)
        self._maps = {}

    def _stage_function(self, mass_model: str) -> ca.Function:
        """stage(ξ, params, discrete) -> l (NL): c0 and J (column-major) at one point."""
        outputs, step = self._one, self.model.function("patch_couple_pass")
        posture = self.model.sx(f"posture_{mass_model}")
        xi, par, disc = ca.MX.sym("xi", NXI), ca.MX.sym("params", 4), ca.MX.sym("discrete", 8)
        x = full_x(xi[:7])
        out = outputs(x, xi[5:8], par, disc)
        couple = out[self.rows]
        start = out[self.start_rows]
        # the posture's derivatives in (b, ḃ): small SX, differentiated here
        bs = ca.SX.sym("bdb", 2)
        ps = ca.SX.sym("p", 4)
        a, da, inertia, rate = posture(bs[0], bs[1], ps[0], ps[1])
        post = ca.vertcat(inertia, rate, a, da)
        post_fn = ca.Function("post", [bs, ps], [post, ca.jacobian(post, bs)])
        pv, pj = post_fn(xi[5:7], par)
        y = ca.vertcat(pv[0:6], xi[5], xi[6])
        jac = step(x, y, xi[7], pv[6], pv[7], par, disc, start[0], start[1:3], couple)[1]
        # columns: θ ψ θ̇ ψ̇ φ̇ | y (8) | b̈ a ȧ | couple (3)
        shape = jac[:, 5:11] @ pj[0:6, :] + jac[:, 11:13] + jac[:, 14:16] @ pj[6:8, :]
        p_xi = ca.horzcat(jac[:, 0:5], shape, jac[:, 13])
        J = ca.solve(ca.DM.eye(3) - jac[:, 16:19], p_xi)
        c0 = couple - J @ xi
        return ca.Function("patch_stage", [xi, par, disc], [ca.vertcat(c0, ca.vec(J))])

    def couple(self, z, u, params) -> np.ndarray:
        """The exact couple (N m) at z, u on [m, P, g, α]."""
        xi = xi_of(z, u)
        x = np.zeros(8)
        x[list(X_OF_Z)] = xi[:5]
        out = np.array(self._one(x, xi[5:8], np.asarray(params, float), self.discrete))
        return out[self.rows, 0]

    def linearise(self, Z, U, params) -> np.ndarray:
        """(n, NL): per stage k, c0_k and J_k (column-major) of the couple at (Z[k], U[k])."""
        Z, U = np.atleast_2d(np.asarray(Z, dtype=float)), np.atleast_2d(np.asarray(U, float))
        if len(Z) != len(U):
            raise ValueError(f"linearise: {len(Z)} states but {len(U)} inputs")
        n = len(Z)
        if n not in self._maps:
            self._maps[n] = self._stage.map(n)
        xi = np.vstack([Z.T, U[:, :1].T])  # 8 × n: ξ = [z, b̈]
        return np.array(self._maps[n](xi, np.asarray(params, float), self.discrete)).T
