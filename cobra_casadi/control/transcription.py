"""The heading OCP's transcription: multiple shooting over the control intervals.

Public entry points
-------------------
MultipleShooting   what HeadingOCP inherits beside its problem (the prediction model, path
                   rows, cost and bounds, cobra_casadi.control.ocp): the variable layout
                   w = [z0, u0, ..., z_{N-1}, u_{N-1}, z_N] (.nw, .iz, .iu, .lbw, .ubw,
                   .split(w), .join(Z, U)), the parameter vector p (.n_params, .counts(t),
                   .params_vector, .split_params, .stage_couples), the NLP (.nlp()) and the
                   initial guess (.initial_guess(z0, u, d)).

The problem is stated once, in ocp.py; this says how it becomes the one NLP both solvers
(the real-time iteration's QPs and IPOPT / fatrop) take.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .model import ND, NU, NZ


class MultipleShooting:
    """The transcription of a HeadingOCP (N, the problem's Functions and bounds come from it)."""

    # --- variable layout w = [z0, u0, z1, u1, ..., z_{N-1}, u_{N-1}, z_N] ------------------------
    def _layout(self):
        N = self.N
        self.nw = N * (NZ + NU) + NZ
        self.iz = np.array([k * (NZ + NU) + np.arange(NZ) for k in range(N + 1)])
        self.iu = np.array([k * (NZ + NU) + NZ + np.arange(NU) for k in range(N)])
        lbw, ubw = np.empty(self.nw), np.empty(self.nw)
        for k in range(N + 1):
            lbw[self.iz[k]], ubw[self.iz[k]] = self.z_lb, self.z_ub
        for k in range(N):
            lbw[self.iu[k]], ubw[self.iu[k]] = self.u_lb, self.u_ub
        self.lbw, self.ubw = lbw, ubw

    def split(self, w):
        w = np.asarray(w, dtype=float).ravel()
        return w[self.iz], w[self.iu]

    def join(self, Z, U):
        w = np.empty(self.nw)
        w[self.iz.ravel()] = np.asarray(Z).ravel()
        w[self.iu.ravel()] = np.asarray(U).ravel()
        return w

    @property
    def n_params(self) -> int:
        """Length of the parameter vector p = [z_init, ref_0..ref_N, c_0..c_N, d, l_0..l_{N-1}]
        (the stage couples l with the "patch" prediction only)."""
        return NZ + 2 * (self.N + 1) + ND + self.N * self.nl

    def counts(self, t: float) -> np.ndarray:
        """c_k: 1 where node k (at t + k dt) is at or after settings.cost.track_from_s, else 0."""
        times = t + self.dt * np.arange(self.N + 1)
        return (times >= self.settings.cost.track_from_s - 1e-9).astype(float)

    def params_vector(self, z0, refs, counts=None, disturbance=None, couples=None) -> np.ndarray:
        """p = [z_init, ref_0..ref_N (rad), c_0..c_N (1 = the node's heading error counts; all 1
        by default), d (rad/s², zero by default; ignored unless
        settings.estimation.disturbance_tau_s > 0),
        then with the "patch" prediction the stage couples ``couples`` (N × NL,
        cobra_casadi.control.couple; required)]."""
        c = np.ones(self.N + 1) if counts is None else np.asarray(counts, dtype=float)
        d = np.zeros(ND) if disturbance is None else np.asarray(disturbance, dtype=float)
        parts = [np.asarray(z0, dtype=float), np.asarray(refs, dtype=float), c, d]
        if self.nl:
            if couples is None:
                raise ValueError("the patch prediction needs the stage couples (couples=...)")
            parts.append(np.asarray(couples, dtype=float).reshape(self.N * self.nl))
        return np.concatenate(parts)

    def split_params(self, p):
        """(z_init, refs, counts, d) of a parameter vector (numbers or CasADi symbols)."""
        n = self.N + 1
        return p[:NZ], p[NZ : NZ + n], p[NZ + n : NZ + 2 * n], p[NZ + 2 * n : NZ + 2 * n + ND]

    def stage_couples(self, p):
        """The stage couples l of p as an NL × N matrix (columns: stages), or None."""
        if not self.nl:
            return None
        start = NZ + 2 * (self.N + 1) + ND
        return ca.reshape(p[start : start + self.N * self.nl], self.nl, self.N)

    def nlp(self, objective: str = "track"):
        """The multiple-shooting NLP (SX): x = w, p = [z_init, ref_0..ref_N, c_0..c_N, d]; g
        ordered [z0 − z_init, then per stage: gap z_{k+1} − F(z_k, u_k, d), path h(z_k, u_k, d)];
        with the equality flags and bounds lbg, ubg.  objective "max"/"min": the final heading
        instead of tracking (plus the regularisation), for the reachability measurement."""
        N = self.N
        w = ca.SX.sym("w", self.nw)
        p = ca.SX.sym("p", self.n_params)
        z0, ref, count, d = self.split_params(p)
        L = self.stage_couples(p)
        if objective != "track":  # every heading term in, then subtracted below
            count = ca.DM.ones(N + 1)
        Z = [w[self.iz[k]] for k in range(N + 1)]
        U = [w[self.iu[k]] for k in range(N)]
        f = 0
        g, lbg, ubg, eq = [Z[0] - z0], [0.0] * NZ, [0.0] * NZ, [True] * NZ
        for k in range(N):
            r = self.residual(Z[k], U[k], ref[k], count[k])
            f += ca.dot(r, r) + ca.dot(self.cost_linear, U[k])
            zn, hk = self.step_path(Z[k], U[k], d, *([] if L is None else [L[:, k]]))
            g += [Z[k + 1] - zn, hk]
            lbg += [0.0] * NZ + [0.0] * self.n_path
            ubg += [0.0] * NZ + [np.inf] * self.n_path
            eq += [True] * NZ + [False] * self.n_path
        if objective == "track":
            rN = self.terminal(Z[N], ref[N], count[N])
            f += ca.dot(rN, rN)
        else:  # drop the tracking terms, keep the regularisation and the slack penalty
            f -= sum(
                self.settings.cost.w_heading * (Z[k][1] - math.pi - ref[k]) ** 2 for k in range(N)
            )
            f += (-1.0 if objective == "max" else 1.0) * (Z[N][1] - math.pi)
        return {"x": w, "p": p, "f": f, "g": ca.vertcat(*g)}, np.array(lbg), np.array(ubg), eq

    def initial_guess(self, z0, u=None, disturbance=None) -> np.ndarray:
        """A dynamically consistent guess: the model (with ``disturbance``, see ``advance``)
        rolled out from z0 under u (default 0).  Where the rollout leaves the state boxes (a
        plan's inputs can tip the open-loop model over), the rest of the guess holds the last
        state inside them: a gap the next QP closes, instead of a tail of 1e59 values that poison
        its data."""
        U = np.zeros((self.N, NU)) if u is None else np.asarray(u, dtype=float).reshape(self.N, NU)
        Z = [np.asarray(z0, dtype=float)]
        inside = True
        for k in range(self.N):
            U[k, 0] = self.safety.shape_safe(Z[-1], U[k, 0])
            U[k, 1] = 0.0
            if inside:
                z_next = self.advance(Z[-1], U[k], disturbance)
                inside = self.inside(z_next)
            Z.append(z_next if inside else Z[-1].copy())
        return self.join(np.array(Z), U)
