"""Closed-loop heading control of the tumbling ring by nonlinear MPC (issue 5).

The optimal control problem
---------------------------
State z = [θ, ψ, θ̇, ψ̇, φ̇, b, ḃ] (the tumbling state without φ, p_cx, p_cy, which no
right-hand side depends on, plus the shape state), input u = b̈ (m/s²), held constant over each
control interval, so b(t) is quadratic and the normal force (which needs b̈) is defined
everywhere.  Dynamics: the generated ``tumbling_rhs`` fed by the generated posture (``exact``)
or by a Chebyshev fit of it over the b band (``fit``, ~4x fewer operations, relative error
≤ posture_fit_tol, measured at build time), integrated by explicit RK4 (multiple shooting).
Path constraints at every node: b band, |ḃ|, |b̈|, |tilt| as bounds, and (soft rows) N ≥ N_min
at path_checks points per interval, |F_t|² ≤ μ² N² from the generated ``contact_force``, b in
its band over the interval and its braking reach.  Cost: heading error (ψ − π − ref, which
cannot wrap) plus small regularisation of ḃ, b̈ and tilt rate.

Around the OCP: a reference governor (the reference clipped to the heading ± ref_window_deg)
and a safety filter on the applied input (HeadingOCP.safe_input: b band, |ḃ|, and N ≥ N_min,
|F_t| ≤ μ N at force_checks + 1 points of the interval on the prediction model).

Public entry points
-------------------
HeadingOCP(scenario, settings)        the OCP: .step (z, u) -> z⁺, .outputs, .nlp(), .solver(name).
Controller(ocp)                       receding-horizon solver: .solve(z, t, ref) -> u, with warm start
                                      and the previous-plan fallback on failure.
parse_reference(text)                 "hold", "step:+10", "step:-10[@t]" or a CSV of (t, heading_deg).
CascadePlant / DiscretePlant          the CVODES cascade model and the PyBullet ring behind one interface.
run_closed_loop(scenario, ref, ...)   one closed-loop run -> MPCResult (columns, summary).
reachable_headings(scenario, ...)     the range of headings reachable at given times (open-loop OCPs).
write_outputs(result, out_dir)        trajectory.csv, summary.json and the PNG figures.
main_mpc(args)                        what ``cobra mpc`` runs.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
from threadpoolctl import threadpool_limits
from numpy.polynomial import chebyshev as cheb

from .model import load_model
from .mpc_settings import MPCSettings
from .scenario import Scenario

NZ, NU = 7, 2  # u = [b̈, slack of the path constraints]
#: HPIPM replaces infinite bounds by this; its default 1e8 left the interior point unconverged
#: after 100 iterations, 1e4 (far beyond any step of the scaled QP) converged in ~10.
QP_INF = 1e4
#: penalty on the path constraints' slack (per stage, scaled units): exact for multipliers below it
W_SLACK = 100.0
#: hard bound on |θ̇| and |ψ̇| in the OCP (rad/s)
RATE_BOX = 10.0
#: and on |φ̇| (rad/s): the spin reaches ~30 rad/s at 6 s, a 5 s plan's end ~70; beyond this
#: box rollouts and QP steps of a plan gone astray produced 1e59 values and NaN QP data
SPIN_BOX = 200.0
#: iteration limit of the initial (cold) IPOPT solve before the loop starts
INIT_MAX_ITER = 500
#: b (m) or ḃ (m/s) beyond their bounds that the shape checks still count as inside (rounding)
SHAPE_TOL = 1e-9
#: candidate b̈ values (evenly spaced over ±ddb_max) the safety filter tries when the plan's fails
FORCE_GRID = 61
Z_NAMES = ("theta", "psi", "dtheta", "dpsi", "dphi", "b", "db")
#: positions of z's tumbling part in the full state x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy]
X_OF_Z = (0, 1, 3, 4, 5)


def z_from_x(x, b: float, db: float) -> np.ndarray:
    x = np.asarray(x, dtype=float).ravel()
    return np.concatenate([x[list(X_OF_Z)], [b, db]])


def _rk4(rhs: ca.Function, z, u, h: float):
    """One classical RK4 step of length h under the input u held constant."""
    k1 = rhs(z, u)
    k2 = rhs(z + h / 2 * k1, u)
    k3 = rhs(z + h / 2 * k2, u)
    k4 = rhs(z + h * k3, u)
    return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _full_x(z):
    """x(8) from z (SX/MX): φ, p_c do not enter any right-hand side; set to 0."""
    zero = ca.DM.zeros(1)
    return ca.vertcat(z[0], z[1], zero, z[2], z[3], z[4], zero, zero)


# ---------------------------------------------------------------------------------------------
# The prediction model
# ---------------------------------------------------------------------------------------------
class PostureFit:
    """Chebyshev fit of the generated posture over [lo, hi]: I1(b), I2(b) (I3 = I1 + I2, exact
    in the derivation) and their b-derivatives (inertia rates = I'(b) ḃ, as derived)."""

    def __init__(self, mass_model: str, mass: float, perimeter: float, lo: float, hi: float, tol: float):
        f = load_model().function(f"posture_{mass_model}")
        self.lo, self.hi = lo, hi
        check_b = np.linspace(lo, hi, 401)
        ref = np.array([np.array(f(b, 1.0, mass, perimeter)[2]).ravel() for b in check_b])
        dref = np.array([np.array(f(b, 1.0, mass, perimeter)[3]).ravel() for b in check_b])
        scale, dscale = np.abs(ref).max(), np.abs(dref).max()
        s_check = self._s(check_b)
        for deg in range(8, 61, 2):
            nodes = np.cos(np.pi * (np.arange(deg + 1) + 0.5) / (deg + 1))
            vals = np.array([np.array(f(b, 0.0, mass, perimeter)[2]).ravel()[:2] for b in self._b(nodes)])
            coef = cheb.chebfit(nodes, vals, deg)  # (deg+1) x 2
            dcoef = cheb.chebder(coef) * 2 / (hi - lo)
            err = np.abs(cheb.chebval(s_check, coef).T - ref[:, :2]).max() / scale
            derr = np.abs(cheb.chebval(s_check, dcoef).T - dref[:, :2]).max() / dscale
            if err <= tol:
                break
        self.degree, self.coef, self.dcoef = deg, coef, dcoef
        self.error = {"inertia_rel": float(err), "inertia_rate_rel": float(derr), "degree": deg,
                      "band_m": [lo, hi]}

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


class HeadingOCP:
    """The heading OCP of one scenario (fixed ring, slope) under ``settings``."""

    def __init__(self, scenario: Scenario, settings: MPCSettings | None = None):
        self.scenario = scenario
        self.settings = s = settings if settings is not None else scenario.mpc
        s.check(scenario)
        self.params = [float(v) for v in scenario.params()]
        mass, perimeter, gravity, slope = self.params
        self.mass_model = s.mass_model or scenario.ring.mass_model
        self.band = s.band(perimeter)
        self.n_min = s.n_min(mass, gravity, slope)
        self.dt, self.N = s.control_dt, s.horizon
        model = load_model()
        self.tumbling = model.sx("tumbling_rhs")
        self.contact = model.sx("contact_force")
        if s.posture == "fit":
            lo, hi = self.band
            pad = 0.02 * (hi - lo)
            self.fit = PostureFit(self.mass_model, mass, perimeter, lo - pad, hi + pad, s.posture_fit_tol)
            post = self.fit.y
        else:
            self.fit = None
            post_f = model.sx(f"posture_{self.mass_model}")

            def post(b, db):
                _, _, inertia, rate = post_f(b, db, mass, perimeter)
                return ca.vertcat(inertia, rate, b, db)
        z, u = ca.SX.sym("z", NZ), ca.SX.sym("u", NU)
        y = post(z[5], z[6])
        xdot = self.tumbling(_full_x(z), y, self.params)
        zdot = ca.vertcat(xdot[list(X_OF_Z)], z[6], u[0])
        self.rhs = ca.Function("rhs", [z, u], [zdot], ["z", "u"], ["zdot"])
        ddb, slack = u[0], u[1]
        force = self.contact(_full_x(z), y, ddb, self.params)
        # outputs: heading (rad), tilt (rad), N (N), |F_t|² (N²)
        self.outputs = ca.Function("outputs", [z, u], [ca.vertcat(z[1] - math.pi, z[0] - math.pi / 2, force[2],
                                                                   force[0] ** 2 + force[1] ** 2)],
                                   ["z", "u"], ["out"])
        h = self.dt / s.rk_steps
        zk, inner = z, []
        for _ in range(s.rk_steps):
            inner.append(zk)
            zk = _rk4(self.rhs, zk, u, h)
        self.step = ca.Function("step", [z, u], [zk], ["z", "u"], ["z_next"])
        # the safety filter's model (safe_input): RK4 substeps of dt/force_checks and the forces
        zf, uf = ca.SX.sym("z", NZ), ca.SX.sym("u")
        self.rk4 = ca.Function("rk4_check", [zf, uf], [_rk4(self.rhs, zf, ca.vertcat(uf, 0), self.dt / max(s.force_checks, 1))])
        fc = self.contact(_full_x(zf), post(zf[5], zf[6]), uf, self.params)
        self.forces = ca.Function("forces", [zf, uf], [fc[2], ca.sqrt(fc[0] ** 2 + fc[1] ** 2)])
        # built here, not on first use inside the loop (code generation to hash, dlopen: ~15 ms)
        self._force_functions = {n: self._force_function(n) for n in (1, FORCE_GRID + 1)} if s.force_checks else {}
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
        th = math.radians(s.tilt_max_deg)
        tilt = z[0] - math.pi / 2
        self.n_min_ocp = (s.n_min_frac + s.n_backoff_frac) * mass * gravity * math.cos(slope)
        every = s.rk_steps // s.path_checks
        normal = [force[2]] + [self.contact(_full_x(zj), post(zj[5], zj[6]), ddb, self.params)[2]
                               for zj in inner[every::every]]
        b_lo, b_hi = self.band
        b, db = z[5], z[6]
        b_end, db_end = b + db * self.dt + 0.5 * ddb * self.dt ** 2, db + ddb * self.dt
        shape = ca.vertcat(b + db * self.dt / 2, b_end + db_end * ca.fabs(db_end) / (2 * s.ddb_max))
        width = b_hi - b_lo
        rows = ca.vertcat(*[(nj - self.n_min_ocp) / mg for nj in normal],
                          (s.friction_mu ** 2 * force[2] ** 2 - force[0] ** 2 - force[1] ** 2) / mg ** 2,
                          1 - tilt / th, 1 + tilt / th, (shape - b_lo) / width, (b_hi - shape) / width) + slack
        self.path = ca.Function("path", [z, u], [rows], ["z", "u"], ["h"])
        # one Function for both, so that the RK stages are built once in the QP data and the NLP
        self.step_path = ca.Function("step_path", [z, u], [zk, rows], ["z", "u"], ["z_next", "h"])
        self.n_path = rows.shape[0]
        self.w_slack = W_SLACK
        # least-squares residual of one stage: r(z, u, ref)ᵀ r is the stage cost
        ref = ca.SX.sym("ref")
        self.residual = ca.Function("residual", [z, u, ref], [ca.vertcat(
            math.sqrt(s.w_heading) * (z[1] - math.pi - ref), math.sqrt(s.w_db) * z[6],
            math.sqrt(s.w_tilt_rate) * z[2], math.sqrt(s.w_ddb) * u[0], math.sqrt(W_SLACK) * u[1])],
            ["z", "u", "ref"], ["r"])
        self.cost_linear = np.array([0.0, W_SLACK])  # the exact-penalty part, linear in the slack
        self.terminal = ca.Function("terminal", [z, ref], [math.sqrt(s.w_heading + s.w_terminal) * (z[1] - math.pi - ref)],
                                    ["z", "ref"], ["r"])
        b_lo, b_hi = self.band
        # a hard tilt box well beyond the soft bound keeps iterates away from the Euler
        # singularity of the ring lying flat (θ = 0, π)
        hard = math.radians(min(80.0, s.tilt_max_deg + 30.0))
        # and boxes on the tilt and heading rates far beyond anything the ring does (|θ̇| stays
        # below ~3 rad/s, |ψ̇| below ~2 rad/s in every run measured) keep linearised plans sane
        self.z_lb = np.array([math.pi / 2 - hard, -np.inf, -RATE_BOX, -RATE_BOX, -SPIN_BOX, b_lo, -s.db_max])
        self.z_ub = np.array([math.pi / 2 + hard, np.inf, RATE_BOX, RATE_BOX, SPIN_BOX, b_hi, s.db_max])
        self.u_lb, self.u_ub = np.array([-s.ddb_max, 0.0]), np.array([s.ddb_max, np.inf])
        self._layout()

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

    def nlp(self, objective: str = "track", track_from_s: float = 0.0):
        """The multiple-shooting NLP (SX): x = w, p = [z_init, ref_0..ref_N]; g ordered
        [z0 − z_init, then per stage: gap z_{k+1} − F(z_k, u_k), path h(z_k, u_k)]; with the
        equality flags and bounds lbg, ubg.  objective "max"/"min": the final heading instead of
        tracking (plus the regularisation), for the reachability measurement.  track_from_s:
        the heading error counts only at nodes from this time on (the benchmark's bound on the
        "RMS after 2 s" metric; the controller tracks from the start)."""
        N = self.N
        w = ca.SX.sym("w", self.nw)
        p = ca.SX.sym("p", NZ + N + 1)
        z0, ref = p[:NZ], p[NZ:]
        Z = [w[self.iz[k]] for k in range(N + 1)]
        U = [w[self.iu[k]] for k in range(N)]
        f = 0
        g, lbg, ubg, eq = [Z[0] - z0], [0.0] * NZ, [0.0] * NZ, [True] * NZ
        for k in range(N):
            r = self.residual(Z[k], U[k], ref[k])
            f += ca.dot(r, r) + ca.dot(self.cost_linear, U[k])
            zn, hk = self.step_path(Z[k], U[k])
            g += [Z[k + 1] - zn, hk]
            lbg += [0.0] * NZ + [0.0] * self.n_path
            ubg += [0.0] * NZ + [np.inf] * self.n_path
            eq += [True] * NZ + [False] * self.n_path
        if objective == "track":
            rN = self.terminal(Z[N], ref[N])
            f += ca.dot(rN, rN)
            f -= sum(self.settings.w_heading * (Z[k][1] - math.pi - ref[k]) ** 2
                     for k in range(N) if k * self.dt < track_from_s - 1e-9)
        else:  # drop the tracking terms, keep the regularisation and the slack penalty
            f -= sum(self.settings.w_heading * (Z[k][1] - math.pi - ref[k]) ** 2 for k in range(N))
            f += (-1.0 if objective == "max" else 1.0) * (Z[N][1] - math.pi)
        return {"x": w, "p": p, "f": f, "g": ca.vertcat(*g)}, np.array(lbg), np.array(ubg), eq

    def initial_guess(self, z0, u=None) -> np.ndarray:
        """A dynamically consistent guess: the model rolled out from z0 under u (default 0).
        Where the rollout leaves the state boxes (a plan's inputs can tip the open-loop model
        over), the rest of the guess holds the last state inside them: a gap the next QP closes,
        instead of a tail of 1e59 values that poison its data."""
        U = np.zeros((self.N, NU)) if u is None else np.asarray(u, dtype=float).reshape(self.N, NU)
        Z = [np.asarray(z0, dtype=float)]
        inside = True
        for k in range(self.N):
            U[k, 0] = self.shape_safe(Z[-1], U[k, 0])
            U[k, 1] = 0.0
            if inside:
                z_next = np.array(self.step(Z[-1], U[k])).ravel()
                inside = bool(np.all(np.isfinite(z_next)) and np.all(z_next >= self.z_lb) and np.all(z_next <= self.z_ub))
            Z.append(z_next if inside else Z[-1].copy())
        return self.join(np.array(Z), U)

    def shape_safe(self, z, ddb: float) -> float:
        """The b̈ closest to ``ddb`` (to 0.03 m/s²) with |b̈| ≤ ddb_max that keeps b inside its
        band over the whole interval (the exact extremum of the quadratic b(t)), |ḃ| ≤ db_max and
        the braking reach b + ḃ|ḃ|/(2 b̈_max) and the next interval's Bézier middle point inside
        the band at its end, so that full braking can always keep the band; ``ddb`` itself when
        it passes.  If none passes, the one that
        violates least.  The OCP's rows (the Bézier middle point, which implies the band over the
        interval, the reach, |ḃ| at the nodes) are stricter, so a converged plan passes unchanged."""
        amax = self.settings.ddb_max
        if abs(ddb) <= amax and self.shape_excess(z, [ddb])[0] <= SHAPE_TOL:
            return float(ddb)
        cand = np.concatenate([[ddb], np.linspace(-amax, amax, 2001)])
        cand = cand[np.abs(cand) <= amax] if abs(ddb) > amax else cand
        excess = self.shape_excess(z, cand)
        ok = excess <= SHAPE_TOL
        if ok.any():
            c = cand[ok]
            return float(c[np.argmin(np.abs(c - ddb))])
        return float(cand[np.argmin(excess)])

    def shape_excess(self, z, cand) -> np.ndarray:
        """How far (m or m/s) each b̈ in ``cand`` takes b out of its band over the interval, the
        braking reach out of it at the end or |ḃ| beyond db_max; 0 where all hold."""
        s, dt = self.settings, self.dt
        b, db = float(z[5]), float(z[6])
        lo, hi = self.band
        cand = np.asarray(cand, dtype=float)
        b_end, db_end = b + db * dt + 0.5 * cand * dt ** 2, db + cand * dt
        with np.errstate(divide="ignore", invalid="ignore"):
            t_ext = np.where(cand != 0, -db / cand, -1.0)
        inside = (t_ext > 0) & (t_ext < dt)
        b_ext = np.where(inside, b + db * t_ext + 0.5 * cand * t_ext ** 2, b_end)
        reach = b_end + db_end * np.abs(db_end) / (2 * s.ddb_max)
        middle = b_end + db_end * dt / 2  # the next interval's Bézier middle point (an OCP row)
        b_max = np.maximum.reduce([np.full_like(cand, b), b_end, b_ext, reach, middle])
        b_min = np.minimum.reduce([np.full_like(cand, b), b_end, b_ext, reach, middle])
        return np.maximum.reduce([np.maximum(b_max - hi, 0), np.maximum(lo - b_min, 0),
                                  np.maximum(np.abs(db_end) - s.db_max, 0)])

    def force_margin(self, z, cand) -> np.ndarray:
        """For each b̈ in ``cand`` held over the interval from z: the minimum over force_checks + 1
        evenly spaced points (node to interval end) of N − N_min and of μ N − |F_t|, in N
        (one row per candidate)."""
        cand = np.atleast_1d(np.asarray(cand, dtype=float))
        n = len(cand)
        if n not in self._force_functions:
            self._force_functions[n] = self._force_function(n)
        return np.array(self._force_functions[n](np.asarray(z, dtype=float), cand[None, :])).T

    def _force_function(self, n: int) -> ca.Function:
        """(z (7), b̈ (1×n)) -> 2×n: the force margins of n candidates, compiled when
        settings.compile."""
        s = self.settings
        z, u = ca.MX.sym("z", NZ), ca.MX.sym("u")
        zk, n_margin, f_margin = z, [], []
        for j in range(s.force_checks + 1):
            if j:
                zk = self.rk4(zk, u)
            normal, tangential = self.forces(zk, u)
            n_margin.append(normal - self.n_min)
            f_margin.append(s.friction_mu * normal - tangential)
        one = ca.Function("one", [z, u], [ca.vertcat(ca.mmin(ca.vertcat(*n_margin)), ca.mmin(ca.vertcat(*f_margin)))])
        zs, us = ca.MX.sym("z", NZ), ca.MX.sym("u", 1, n)
        f = ca.Function(f"cobra_force_check_{n}", [zs, us], [one.map(n, "serial")(ca.repmat(zs, 1, n), us)])
        return compile_function(f, cache_dir(s)) if s.compile else f

    def _filter_checks(self, z, cand):
        """(passes, shape passes, shape excess, min force margin) per candidate b̈."""
        excess = self.shape_excess(z, cand)
        margin = self.force_margin(z, cand).min(axis=1)
        shape_ok = excess <= SHAPE_TOL
        return shape_ok & (margin >= 0), shape_ok, excess, margin

    def safe_input(self, z, ddb: float) -> float:
        """The input actually applied: the b̈ closest to ``ddb`` (to ~0.02 m/s²) that passes
        shape_safe's checks and keeps, on the prediction model over the whole interval
        (force_checks + 1 points), N ≥ N_min and |F_t| ≤ μ N: a safety filter behind the OCP,
        whose rows hold at path_checks points per interval only.  ``ddb`` itself when it
        passes.  If no b̈ passes: the shape-safe one with the largest force margin."""
        u = self.shape_safe(z, ddb)
        if self.settings.force_checks == 0 or self.force_margin(z, [u]).min() >= 0:
            return u
        amax = self.settings.ddb_max
        grid = np.concatenate([[u], np.linspace(-amax, amax, FORCE_GRID)])
        ok, shape_ok, excess, margin = self._filter_checks(z, grid)
        if not ok.any():
            pool = shape_ok if shape_ok.any() else excess == excess.min()
            return float(grid[pool][np.argmax(margin[pool])])
        good = float(grid[ok][np.argmin(np.abs(grid[ok] - u))])
        bad = good + math.copysign(min(2 * amax / (FORCE_GRID - 1), abs(u - good)), u - good)
        for _ in range(6):  # bisection toward the plan's b̈, from the grid point next to it
            mid = 0.5 * (good + bad)
            if self._filter_checks(z, [mid])[0][0]:
                good = mid
            else:
                bad = mid
        return good


# ---------------------------------------------------------------------------------------------
# Solvers: one interface, solve(w_guess, p) -> (w, status)
# ---------------------------------------------------------------------------------------------
def cache_dir(settings: MPCSettings) -> Path:
    d = Path(settings.cache_dir) if settings.cache_dir else Path.home() / ".cache" / "cobra-casadi"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _cpu_identity() -> str:
    """What -march=native compiles for: the CPU model and feature flags (a library cached on a
    shared home folder must not be loaded on another CPU)."""
    import platform

    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        keys = ("model name", "flags", "Features", "CPU part")
        return "|".join(sorted({ln for ln in lines if ln.split(":")[0].strip() in keys}))
    except OSError:
        return platform.machine() + platform.processor()


#: -O3 -march=native: the QP data evaluate in 1.10 ms instead of 1.48-1.56 ms (-O1, -O2, -O3
#: alone measured the same), at 37 s of compilation instead of 16 s; -ffast-math would save
#: another 0.1 ms but lets NaN through unnoticed, which the fallback logic relies on seeing
COMPILE_FLAGS = ("-O3", "-march=native")


def compile_function(f: ca.Function, folder: Path, flags=COMPILE_FLAGS) -> ca.Function:
    """C code of ``f`` compiled into a shared library under ``folder``, cached by the hash of the
    source, flags and CPU, loaded with casadi.external.  Returns ``f`` itself if no compiler works."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
        cg.add(f)
        src = Path(cg.generate(tmp + os.sep))
        code = src.read_text()
    digest = hashlib.sha256((code + " ".join(flags) + ca.__version__ + _cpu_identity()).encode()).hexdigest()[:16]
    lib = folder / f"{f.name()}_{digest}.so"
    if not lib.exists():
        part = folder / f".{lib.name}.{os.getpid()}.c"
        part.write_text(code)
        tmp_lib = folder / f".{lib.name}.{os.getpid()}.so"
        cc = os.environ.get("CC", "gcc")
        try:
            subprocess.run([cc, *flags, "-fPIC", "-shared", str(part), "-o", str(tmp_lib), "-lm"],
                           check=True, capture_output=True, text=True)
            os.replace(tmp_lib, lib)
        except (OSError, subprocess.CalledProcessError):
            return f
        finally:
            part.unlink(missing_ok=True)
            tmp_lib.unlink(missing_ok=True)
    return ca.external(f.name(), str(lib))


class RTISolver:
    """Real-time iteration: one Gauss-Newton SQP step per control step, the QP solved by HPIPM.

    The QP data (Jacobians of the RK4 steps and constraints, Gauss-Newton Hessian JᵀJ of the
    least-squares cost, bounds) come from one casadi Function, code-generated and compiled.
    """

    name = "rti"

    def __init__(self, ocp: HeadingOCP):
        self.ocp = ocp
        s, N = ocp.settings, ocp.N
        zs, us, zn, rs = ca.SX.sym("z", NZ), ca.SX.sym("u", NU), ca.SX.sym("zn", NZ), ca.SX.sym("r")
        v = ca.vertcat(zs, us)
        F, h = ocp.step_path(zs, us)
        r = ocp.residual(zs, us, rs)
        Jr = ca.jacobian(r, v)
        stage = ca.Function("stage", [zs, us, zn, rs],
                            [zn - F, ca.jacobian(F, v), ca.mtimes(Jr.T, Jr),
                             ca.mtimes(Jr.T, r) + ca.vertcat(ca.DM.zeros(NZ), ocp.cost_linear), h,
                             ca.jacobian(h, v)])
        rN = ocp.terminal(zs, rs)
        JN = ca.jacobian(rN, zs)
        term = ca.Function("term", [zs, rs], [ca.mtimes(JN.T, JN), ca.mtimes(JN.T, rN)])
        W, P = ca.MX.sym("w", ocp.nw), ca.MX.sym("p", NZ + N + 1)
        D, DS = ca.MX.sym("damping"), ca.MX.sym("state_damping")
        ZU = ca.reshape(W[: N * (NZ + NU)], NZ + NU, N)
        zN = W[N * (NZ + NU):]
        Zk, Uk = ZU[:NZ, :], ZU[NZ:, :]
        Zk1 = ca.horzcat(Zk[:, 1:], zN)
        ref = P[NZ:]
        defect, Jf, Hk, gk, hk, Jh = stage.map(N, "serial")(Zk, Uk, Zk1, ref[:N].T)
        HN, gN = term(zN, ref[N])
        nv = NZ + NU
        # Levenberg-Marquardt damping of the input step (b̈): a trust region for the one
        # Gauss-Newton step per control step, without changing the OCP's optimum
        # and (state_damping) of the tumbling states' steps θ, ψ, θ̇, ψ̇, φ̇: a trust region in the
        # state space against the large linearised excursions a long horizon plans
        ds = ca.vertcat(1e-9 + DS * ca.DM.ones(5), ca.DM([1e-9] * 2))
        reg = ca.diag(ca.vertcat(ds, D, ca.DM([1e-9] * (NU - 1))))
        H = ca.diagcat(*[Hk[:, k * nv:(k + 1) * nv] + reg for k in range(N)], HN + ca.diag(ds))
        blocks = [ca.vertcat(Jf[:, k * nv:(k + 1) * nv], Jh[:, k * nv:(k + 1) * nv]) for k in range(N)]
        nc = NZ + ocp.n_path
        shift = ca.DM(nc * N, ocp.nw)
        for k in range(N):
            for i in range(NZ):
                shift[k * nc + i, (k + 1) * nv + i] = -1.0
        A = ca.horzcat(ca.diagcat(*blocks), ca.MX(nc * N, NZ)) + ca.sparsify(shift)
        g = ca.vertcat(ca.reshape(gk, -1, 1), gN)
        lba = ca.vertcat(*[ca.vertcat(defect[:, k], -hk[:, k]) for k in range(N)])
        uba = ca.vertcat(*[ca.vertcat(defect[:, k], ca.DM.inf(ocp.n_path)) for k in range(N)])
        lbw, ubw = ca.DM(ocp.lbw), ca.DM(ocp.ubw)
        dz0 = P[:NZ] - W[:NZ]
        lbx = ca.vertcat(dz0, lbw[NZ:] - W[NZ:])
        ubx = ca.vertcat(dz0, ubw[NZ:] - W[NZ:])
        qp_data = ca.Function("cobra_rti_qp", [W, P, D, DS], [H, g, A, lba, uba, lbx, ubx],
                              ["w", "p", "damping", "state_damping"], ["h", "g", "a", "lba", "uba", "lbx", "ubx"])
        t0 = time.perf_counter()
        self.qp_data = compile_function(qp_data, cache_dir(s)) if s.compile else qp_data
        self.compiled = self.qp_data is not qp_data
        self.build_s = time.perf_counter() - t0
        # HPIPM's own residual tolerances (~1e-8) made 29 of 120 QPs of a step:+10 run stop at the
        # iteration limit (87-200 iterations needed); at 1e-4 they converge in 13-21 to the same cost
        tol = {} if s.qp_tol <= 0 else {k: s.qp_tol for k in ("res_g_max", "res_b_max", "res_d_max", "res_m_max")}
        opts = {"N": N, "nx": [NZ] * (N + 1), "nu": [NU] * N + [0], "ng": [ocp.n_path] * N + [0],
                "inf": QP_INF, "hpipm": {"iter_max": s.qp_iter_max, "mode": s.qp_mode, **tol}, "error_on_fail": False,
                "print_problem": False}
        self.qp = ca.conic("cobra_rti_hpipm", "hpipm", {"h": H.sparsity(), "a": A.sparsity()}, opts)
        # the same QP in HPIPM's robust mode, tried once when the fast mode fails: late in a run
        # (spin 50-70 rad/s at the horizon's end) its sensitivities are large and the speed
        # mode can return NaN where the robust one converges
        if s.qp_mode != "robust":
            opts_robust = {**opts, "hpipm": {**opts["hpipm"], "mode": "robust"}}
            self.qps = [self.qp, ca.conic("cobra_rti_hpipm_robust", "hpipm", {"h": H.sparsity(), "a": A.sparsity()}, opts_robust)]
        else:
            self.qps = [self.qp]

    def iterate(self, w, p, damping=None):
        """One Gauss-Newton SQP step from w: (w + dw, status, |dw|∞)."""
        s = self.ocp.settings
        damping = s.rti_damping if damping is None else damping
        H, g, A, lba, uba, lbx, ubx = self.qp_data(w, p, damping, s.rti_state_damping)
        for qp in self.qps:
            sol = qp(h=H, g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
            stats = qp.stats()
            dw = np.array(sol["x"]).ravel()
            ok = bool(stats.get("success", False)) and np.all(np.isfinite(dw))
            if ok:
                break
        status = "ok" if ok else f"qp:{HPIPM_STATUS.get(stats.get('return_status'), stats.get('return_status'))}"
        return (np.asarray(w) + dw if ok else np.asarray(w)), status, float(np.max(np.abs(dw))) if ok else np.inf

    def solve(self, w, p):
        """sqp_iterations Gauss-Newton steps from w; a failed QP after a successful one ends the
        iterations and keeps the last successful iterate (status ok)."""
        s = self.ocp.settings
        done = 0
        for _ in range(s.sqp_iterations):
            w_new, status, _ = self.iterate(w, p)
            if status != "ok":
                break
            w, done = w_new, done + 1
        return w, ("ok" if done else status), {"iter": done}


HPIPM_STATUS = {0: "success", 1: "max_iter", 2: "min_step", 3: "nan", 4: "inconsistent"}


class NLPSolver:
    """A full NLP solve per control step: IPOPT (exact Hessian, warm-started from the shifted
    previous primal and dual solution) or fatrop (structure-exploiting interior point)."""

    def __init__(self, ocp: HeadingOCP, name: str, max_iter: int | None = None, track_from_s: float = 0.0):
        self.ocp, self.name = ocp, name
        s = ocp.settings
        max_iter = max_iter or s.max_iter
        nlp, self.lbg, self.ubg, eq = ocp.nlp(track_from_s=track_from_s)
        if name == "ipopt":
            ip = {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": 1e-6,
                  "warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
                  "warm_start_bound_frac": 1e-6, "warm_start_mult_bound_push": 1e-6,
                  "warm_start_slack_bound_push": 1e-6, "warm_start_slack_bound_frac": 1e-6,
                  "mu_init": 1e-3}
            if s.time_limit_s > 0:
                ip["max_wall_time"] = s.time_limit_s
            opts = {"expand": True, "print_time": False, "ipopt": ip}
        elif name == "fatrop":
            opts = {"expand": True, "print_time": False, "structure_detection": "auto", "equality": eq,
                    "fatrop": {"print_level": 0, "max_iter": max_iter, "tolerance": 1e-6}}
        else:
            raise ValueError(f"solver = {name!r}; valid: rti, ipopt, fatrop")
        t0 = time.perf_counter()
        self.solver = ca.nlpsol(f"cobra_{name}", name, nlp, opts)
        self.build_s = time.perf_counter() - t0
        self.lam_g = self.lam_x = None
        self.compiled = False

    def shift_duals(self):
        """Shift the multipliers one stage, like the primal guess."""
        ocp = self.ocp
        nc, nv = NZ + ocp.n_path, NZ + NU
        if self.lam_g is not None:
            lg = self.lam_g.copy()
            lg[NZ:-nc] = self.lam_g[NZ + nc:]
            self.lam_g = lg
            lx = self.lam_x.copy()
            lx[:-nv] = self.lam_x[nv:]
            self.lam_x = lx

    def solve(self, w, p):
        args = {"x0": w, "p": p, "lbx": self.ocp.lbw, "ubx": self.ocp.ubw, "lbg": self.lbg, "ubg": self.ubg}
        if self.lam_g is not None and self.name == "ipopt":
            args["lam_g0"], args["lam_x0"] = self.lam_g, self.lam_x
        sol = self.solver(**args)
        st = self.solver.stats()
        w_new = np.array(sol["x"]).ravel()
        ok = bool(st.get("success", False)) and np.all(np.isfinite(w_new))
        if ok:
            self.lam_g, self.lam_x = np.array(sol["lam_g"]).ravel(), np.array(sol["lam_x"]).ravel()
        status = "ok" if ok else f"{self.name}:{st.get('return_status', 'failed')}"
        return (w_new if ok else np.asarray(w)), status, {"iter": st.get("iter_count")}


def make_solver(ocp: HeadingOCP, name: str | None = None):
    name = name or ocp.settings.solver
    return RTISolver(ocp) if name == "rti" else NLPSolver(ocp, name)


# ---------------------------------------------------------------------------------------------
# Receding horizon
# ---------------------------------------------------------------------------------------------
@dataclass
class StepInfo:
    status: str
    solve_ms: float
    fallback: bool
    predicted_end_deg: float
    ref_end_deg: float
    planned_u: float = float("nan")  # the plan's b̈ before the safety filter (m/s²)
    governed: bool = False  # the reference governor clipped this step's reference


class Controller:
    """Receding-horizon heading control: solve, apply the first input, shift the plan.

    A solver failure, an exception, a NaN or a solve over settings.time_limit_s never stops the
    loop: the controller applies the next input of the previous plan (shifted, so it is the
    input that plan had for this step), counts it in ``failures`` and tries again next step.
    """

    def __init__(self, ocp: HeadingOCP, solver=None):
        self.ocp = ocp
        self.solver = solver if solver is not None and not isinstance(solver, str) else make_solver(ocp, solver)
        self.w = None
        self.failures = 0

    def params(self, z, t: float, reference) -> np.ndarray:
        """[z, the horizon's reference (rad)], the reference clipped to the current heading
        ± ref_window_deg (the reference governor; ``governed`` says whether it clipped)."""
        refs = np.radians(reference(t + self.ocp.dt * np.arange(self.ocp.N + 1)))
        self.ref_end = float(refs[-1])
        window = math.radians(self.ocp.settings.ref_window_deg)
        if window > 0:
            heading = float(z[1]) - math.pi
            clipped = np.clip(refs, heading - window, heading + window)
            self.governed = bool(np.any(clipped != refs))
            refs = clipped
        else:
            self.governed = False
        return np.concatenate([np.asarray(z, dtype=float), refs])

    def reset(self, z0, t0: float = 0.0, reference=None):
        """Start from a rollout of the model (b̈ = 0) and, given the reference, solve the OCP to
        convergence before the loop starts (a cold IPOPT solve; for rti too, whose full
        Gauss-Newton steps diverge from a rollout): a real
        controller does this while the robot waits.  Sets ``init`` (time, iterations, status)."""
        self.w = self.ocp.initial_guess(z0)
        self.failures = 0
        self.init = {"solve_ms": 0.0, "iterations": 0, "status": "rollout only"}
        if reference is None:
            return
        p = self.params(z0, t0, reference)
        t = time.perf_counter()
        if isinstance(self.solver, NLPSolver):
            init = self.solver
        else:  # full steps from a rollout diverge: converge with IPOPT once
            init = NLPSolver(self.ocp, "ipopt", max_iter=INIT_MAX_ITER)
        w, status, info = init.solve(self.w, p)
        it = info.get("iter")
        self.init = {"solve_ms": (time.perf_counter() - t) * 1e3, "iterations": it, "status": status}
        if status == "ok":
            self.w = w

    def _shift(self, w):
        ocp = self.ocp
        Z, U = ocp.split(w)
        zN = Z[-1]
        # the appended input holds ḃ (b̈ = 0) unless that would take b out of its band
        u_last = np.array([ocp.shape_safe(zN, 0.0), 0.0])
        z_new = np.array(ocp.step(zN, u_last)).ravel()
        if not (np.all(np.isfinite(z_new)) and np.all(z_new >= ocp.z_lb) and np.all(z_new <= ocp.z_ub)):
            z_new = zN.copy()
        U2 = np.vstack([U[1:], u_last])
        Z2 = np.vstack([Z[1:], z_new])
        w2 = ocp.join(Z2, U2)
        if not np.all(np.isfinite(w2)):
            return None  # reinitialise from a rollout next step
        return w2

    def safe_input(self, z, u):
        """The input actually applied: HeadingOCP.safe_input (b band, |ḃ|, |b̈|, N and friction)."""
        return self.ocp.safe_input(z, u)

    def __call__(self, z, t: float, reference) -> tuple[float, StepInfo]:
        ocp = self.ocp
        if self.w is None:
            self.w = ocp.initial_guess(z)
        p = self.params(z, t, reference)
        guess = self.w
        t0 = time.perf_counter()
        try:
            w, status, _ = self.solver.solve(guess, p)
        except Exception as exc:  # noqa: BLE001 - a failed solve must not end the loop
            w, status = guess, f"error:{type(exc).__name__}"
        limit = ocp.settings.time_limit_s
        if status == "ok" and limit > 0 and time.perf_counter() - t0 > limit:
            status = "timeout"
        fallback = status != "ok"
        plan = guess if fallback else w  # on failure: the shifted previous plan
        planned_u = float(ocp.split(plan)[1][0, 0])
        planned_u = planned_u if math.isfinite(planned_u) else 0.0
        u = self.safe_input(z, planned_u)
        # measurement to applied input: the solve and the safety filter (what follows prepares
        # the next step, after the input is out)
        solve_ms = (time.perf_counter() - t0) * 1e3
        if fallback:
            self.failures += 1
            # next step starts from a dynamically consistent plan: the shifted inputs rolled out
            # from the measured state (a failed QP often comes from a plan gone inconsistent)
            Ug = ocp.split(guess)[1]
            rolled = ocp.initial_guess(z, np.clip(Ug, ocp.u_lb, np.minimum(ocp.u_ub, 1e3)))
            if np.all(np.isfinite(rolled)):
                plan = rolled
        Z = ocp.split(plan)[0]
        if hasattr(self.solver, "shift_duals"):
            self.solver.shift_duals()
        self.w = self._shift(w if status == "timeout" else plan)
        info = StepInfo(status, solve_ms, fallback, math.degrees(Z[-1, 1] - math.pi), math.degrees(self.ref_end),
                        planned_u, self.governed)
        return u, info


# ---------------------------------------------------------------------------------------------
# References
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Reference:
    """Heading reference (degrees) as a function of time (s); ``step_time``/``step_deg`` for steps."""

    text: str
    times: np.ndarray
    values: np.ndarray
    step_time: float | None = None
    step_deg: float | None = None

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        if self.step_time is not None:
            return np.where(t >= self.step_time, self.step_deg, 0.0)
        return np.interp(t, self.times, self.values)


def parse_reference(text: str) -> Reference:
    """``hold`` (0 deg), ``step:+10`` / ``step:-10`` (a step at t = 1 s; ``step:+10@2`` at 2 s),
    or the path of a CSV file of (t s, heading_deg) rows (header optional; linear in between,
    held beyond the ends)."""
    text = str(text).strip()
    if text == "hold":
        return Reference(text, np.array([0.0]), np.array([0.0]))
    if text.startswith("step:"):
        body = text[5:]
        amp, _, at = body.partition("@")
        try:
            amp_v = float(amp)
            t_v = float(at) if at else 1.0
        except ValueError:
            raise ValueError(f"reference {text!r}: expected step:<degrees>[@<seconds>], e.g. step:+10") from None
        if not (math.isfinite(amp_v) and math.isfinite(t_v)) or t_v < 0:
            raise ValueError(f"reference {text!r}: step size and time must be finite, time >= 0")
        return Reference(text, np.array([0.0]), np.array([0.0]), step_time=t_v, step_deg=amp_v)
    path = Path(text)
    if path.suffix.lower() != ".csv":
        raise ValueError(f"reference {text!r}: use hold, step:+10, step:-10 or a .csv file of (t, heading_deg)")
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    except OSError as exc:
        raise ValueError(f"cannot read reference {path}: {exc.strerror or exc}") from None
    rows = []
    for i, ln in enumerate(lines):
        parts = [q.strip() for q in ln.split(",")]
        try:
            rows.append([float(parts[0]), float(parts[1])])
        except (ValueError, IndexError):
            if i == 0:
                continue  # header
            raise ValueError(f"reference {path}: line {i + 1} {ln!r} is not 't, heading_deg'") from None
    data = np.array(rows, dtype=float).reshape(-1, 2)
    if len(data) == 0:
        raise ValueError(f"reference {path}: no (t, heading_deg) rows")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"reference {path}: non-finite values")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"reference {path}: times must increase strictly")
    return Reference(text, data[:, 0], data[:, 1])


# ---------------------------------------------------------------------------------------------
# Plants
# ---------------------------------------------------------------------------------------------
class CascadePlant:
    """The cascade model integrated by CVODES (compiled ``cascade_rhs_<mass_model>``), with the
    shape state (b, ḃ) and b̈ held over each control interval.  One integrator, built once."""

    name = "cascade"

    def __init__(self, scenario: Scenario, control_dt: float, n_sub: int):
        self.scenario = scenario
        mm = scenario.ring.mass_model
        rhs = load_model().function(f"cascade_rhs_{mm}")
        X, u = ca.MX.sym("X", 10), ca.MX.sym("u")
        ode = ca.vertcat(rhs(X[:8], X[8:], ca.DM(scenario.params())), X[9], u)
        grid = list(control_dt * np.arange(1, n_sub + 1) / n_sub)
        opts = {"abstol": scenario.run.atol, "reltol": scenario.run.rtol, "linear_multistep_method": "adams",
                "max_num_steps": 200000, "disable_internal_warnings": True}
        self.F = ca.integrator("cobra_mpc_plant", "cvodes", {"x": X, "p": u, "ode": ode}, 0.0, grid, opts)
        self.t = 0.0
        self.X = np.concatenate([scenario.initial_state(), [scenario.input.b0, 0.0]])

    def state(self):
        """(x (8), b, ḃ): the plant state, read directly (the model's own state)."""
        return self.X[:8].copy(), float(self.X[8]), float(self.X[9])

    def advance(self, u: float, t_end: float):
        """Integrate to t_end under b̈ = u; returns the output samples at the start of every
        sub-interval (columns dict of arrays)."""
        xs = np.array(self.F(x0=self.X, p=u)["xf"])
        traj = np.hstack([self.X[:, None], xs])
        n = traj.shape[1] - 1
        times = self.t + (t_end - self.t) * np.arange(n + 1) / n
        self.X, self.t = traj[:, -1].copy(), t_end
        return self.outputs(traj[:, :-1], times[:-1], u)

    def outputs(self, traj, times, u):
        from .simulate import evaluate_outputs

        shape = np.vstack([traj[8], traj[9], np.full(traj.shape[1], u)])
        return evaluate_outputs(traj[:8], np.asarray(times), self.scenario, shape=shape)

    def final_sample(self, u: float):
        return self.outputs(self.X[:, None], np.array([self.t]), u)

    def close(self):
        pass


class DiscretePlant:
    """The discrete ring of the scenario's engine (PyBullet's DiscreteRing or the TwinRing): the
    controller reads the hub's pose and rates through ``estimated_state()`` and its own
    commanded shape (b, ḃ).  ``b_range``: the band the controller may command (m)."""

    name = "discrete"

    def __init__(self, scenario: Scenario, control_dt: float, n_sub: int, b_range=None):
        from cobra_sim.ring import make_ring

        self.ring = make_ring(scenario, b_range)
        self.n_sub, self.t = n_sub, 0.0
        self.b, self.db = float(scenario.input.b0), 0.0
        self._first = self.ring.measure()

    def state(self):
        return np.asarray(self.ring.estimated_state(), dtype=float), self.b, self.db

    def advance(self, u: float, t_end: float):
        t0, b0, db0 = self.t, self.b, self.db

        def shape(t):
            s = t - t0
            return b0 + db0 * s + 0.5 * u * s * s, db0 + u * s, u

        rows = [self._first]  # the sample at t0, measured at the end of the previous interval
        for j in range(1, self.n_sub + 1):
            self.ring.step_to(t0 + (t_end - t0) * j / self.n_sub, shape)
            rows.append(self.ring.measure())
        self._first = rows.pop()  # the end sample starts the next interval
        self.t = t_end
        self.b, self.db = shape(t_end)[:2]
        cols = {k: np.array([r[k] for r in rows]) for k in rows[0]}
        cols["ddb"] = np.full(len(rows), u)
        return cols

    def final_sample(self, u: float):
        return {k: np.array([v]) for k, v in self._first.items()}

    def close(self):
        self.ring.close()


def make_plant(name: str, scenario: Scenario, control_dt: float, b_range=None):
    n_sub = max(1, int(round(control_dt / scenario.run.output_dt)))
    if name == "cascade":
        return CascadePlant(scenario, control_dt, n_sub)
    if name == "discrete":
        return DiscretePlant(scenario, control_dt, n_sub, b_range)
    raise ValueError(f"plant = {name!r}; valid: cascade, discrete")


# ---------------------------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------------------------
@dataclass
class MPCResult:
    scenario: Scenario
    reference: Reference
    plant: str
    settings: MPCSettings
    columns: dict
    steps: dict
    summary: dict = field(default_factory=dict)


def run_closed_loop(scenario: Scenario, reference, plant: str = "cascade", settings: MPCSettings | None = None,
                    duration: float | None = None, progress: bool = True, controller: Controller | None = None,
                    label: str = "") -> MPCResult:
    """Run the heading controller against ``plant`` ("cascade" or "discrete") for ``duration``
    (default run.duration) seconds from the scenario's initial state and initial shape b0."""
    from tqdm import tqdm

    settings = settings if settings is not None else scenario.mpc
    if plant == "discrete" and not settings.mass_model:
        # the discrete ring is built of equal lumps at equal hub angles: the "angle" mass model
        settings = dataclasses.replace(settings, mass_model="angle")
    ref = reference if isinstance(reference, Reference) else parse_reference(reference)
    duration = float(scenario.run.duration if duration is None else duration)
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration = {duration} s must be > 0")
    if controller is None:
        ocp = HeadingOCP(scenario, settings)  # checks the settings against the scenario first
        controller = Controller(ocp)
    ocp = controller.ocp
    dt = ocp.dt
    n_steps = int(math.ceil(duration / dt - 1e-9))
    sim = make_plant(plant, scenario, dt, b_range=ocp.settings.band(scenario.ring.perimeter))
    pieces, steps = [], {k: [] for k in ("t", "u", "planned_u", "solve_ms", "status", "fallback",
                                        "predicted_end_deg", "ref_end_deg", "governed")}
    bar = tqdm(total=n_steps * dt, unit="s", disable=not progress, leave=False,
               desc=label or f"mpc {ref.text} ({plant}, {settings.solver})",
               bar_format="{desc}: {n:.2f}/{total:.2f} s sim |{bar}| {postfix}")
    psi_prev = None
    u = 0.0
    plant_failure = None
    x, b, db = sim.state()
    # one BLAS thread: OpenBLAS's idle worker threads spin against the control loop's own thread
    # on this 2-core machine (step:+10 solve median 5.15-5.35 ms in 2 of 3 runs, 3.73-3.93 ms in
    # 3 of 3 with one thread; none of the loop's linear algebra is large enough to gain from more)
    blas = threadpool_limits(limits=1)
    try:
        controller.reset(z_from_x(x, b, db), 0.0, ref)
        for k in range(n_steps):
            t = k * dt
            x, b, db = sim.state()
            if psi_prev is not None:  # the heading never wraps for the controller
                x[1] += 2 * math.pi * round((psi_prev - x[1]) / (2 * math.pi))
            psi_prev = x[1]
            u, info = controller(z_from_x(x, b, db), t, ref)
            try:
                cols = sim.advance(u, (k + 1) * dt)
            except RuntimeError as exc:  # the plant itself failed (e.g. CVODES): end the run here
                plant_failure = {"time_s": t, "message": str(exc).strip().splitlines()[-1][:300]}
                break
            n = len(cols["t"])
            cols.update({"heading_ref_deg": ref(cols["t"]), "u": np.full(n, u), "solve_ms": np.full(n, info.solve_ms),
                         "solver_status": np.full(n, 0.0 if not info.fallback else 1.0),
                         "mpc_step": np.full(n, float(k))})
            pieces.append(cols)
            for key, val in (("t", t), ("u", u), ("planned_u", info.planned_u), ("solve_ms", info.solve_ms), ("status", info.status),
                             ("fallback", info.fallback), ("predicted_end_deg", info.predicted_end_deg),
                             ("ref_end_deg", info.ref_end_deg), ("governed", info.governed)):
                steps[key].append(val)
            bar.update((k + 1) * dt - bar.n)  # no float drift past the total (tqdm would warn and clamp)
            bar.set_postfix_str(f"solve {info.solve_ms:.1f} ms, failures {controller.failures}", refresh=False)
        last = sim.final_sample(u) if plant_failure is None else None
        if last is None:
            pieces.append({k: v[:0] for k, v in pieces[-1].items()} if pieces else {})
        else:
            n = len(last["t"])
            last.update({"heading_ref_deg": ref(last["t"]), "u": np.full(n, u), "solve_ms": np.full(n, np.nan),
                         "solver_status": np.full(n, 0.0), "mpc_step": np.full(n, float(n_steps))})
            pieces.append(last)
    finally:
        blas.restore_original_limits()
        bar.close()
        sim.close()
    keys = [k for k in pieces[0] if all(k in p for p in pieces)]
    columns = {k: np.concatenate([np.asarray(p[k], dtype=float) for p in pieces]) for k in keys}
    steps = {k: np.array(v) for k, v in steps.items()}
    result = MPCResult(scenario, ref, plant, settings, columns, steps)
    result.summary = summarize(result, ocp, controller)
    result.summary["plant_failure"] = plant_failure
    return result


def _rms(v):
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else float("nan")


def summarize(result: MPCResult, ocp: HeadingOCP, controller: Controller) -> dict:
    c, s, st = result.columns, result.settings, result.steps
    t = c["t"]
    err = c["heading_deg"] - c["heading_ref_deg"]
    ref = result.reference
    settle = None
    if ref.step_time is not None:
        band = max(s.settle_band_deg, 0.0)
        after = t >= ref.step_time
        outside = np.nonzero(after & (np.abs(err) > band))[0]
        if outside.size == 0:
            settle = 0.0
        elif outside[-1] < len(t) - 1:
            settle = float(t[outside[-1] + 1] - ref.step_time)
    tol = 1e-6
    n_min = ocp.n_min
    b_lo, b_hi = ocp.band
    viol = {
        "normal_force_below_n_min": int(np.sum(c["normal_force"] < n_min - tol)),
        "friction_ratio_above_mu": int(np.sum(np.nan_to_num(c["friction_ratio"]) > s.friction_mu + tol)),
        "tilt_beyond_bound": int(np.sum(np.abs(c["tilt_deg"]) > s.tilt_max_deg + tol)),
        "b_outside_band": int(np.sum((c["b"] < b_lo - tol) | (c["b"] > b_hi + tol))),
        "db_beyond_bound": int(np.sum(np.abs(c["db"]) > s.db_max + tol)),
        "ddb_beyond_bound": int(np.sum(np.abs(st["u"]) > s.ddb_max + tol)),
    }
    if "lift_off" in c:
        viol["lift_off_samples"] = int(np.sum(np.nan_to_num(c["lift_off"]) > 0))
    solve = st["solve_ms"]
    adjusted = ~st["fallback"].astype(bool) & (np.abs(st["u"] - st["planned_u"]) > 1e-9)
    statuses, counts = np.unique(st["status"], return_counts=True)
    miss = np.abs(st["predicted_end_deg"] - st["ref_end_deg"]) > s.reach_tol_deg
    final_err = float(err[-1])
    last_s = st["t"] >= st["t"][-1] - 1.0
    unreachable = bool(np.all(miss[last_s]) and abs(final_err) > s.reach_tol_deg)
    out = {
        "scenario": result.scenario.name,
        "plant": result.plant,
        "plant_mass_model": result.scenario.ring.mass_model,
        "controller_mass_model": ocp.mass_model,
        "posture": s.posture,
        "posture_fit": ocp.fit.error if ocp.fit is not None else None,
        "reference": ref.text,
        "solver": controller.solver.name,
        "compiled": bool(getattr(controller.solver, "compiled", False)),
        "control_dt_s": ocp.dt,
        "horizon": ocp.N,
        "lookahead_s": ocp.settings.lookahead(),
        "duration_s": float(t[-1]),
        "rms_heading_error_deg": _rms(err[t >= s.rms_from_s]),
        "rms_from_s": s.rms_from_s,
        "rms_heading_error_after_2s_deg": _rms(err[t >= 2.0]),
        "final_heading_error_deg": final_err,
        "final_heading_deg": float(c["heading_deg"][-1]),
        "settling_time_s": settle,
        "settle_band_deg": s.settle_band_deg if ref.step_time is not None else None,
        "max_abs_tilt_deg": float(np.max(np.abs(c["tilt_deg"]))),
        "min_normal_force_N": float(np.nanmin(c["normal_force"])),
        "n_min_N": n_min,
        "max_friction_ratio": float(np.nanmax(c["friction_ratio"])),
        "b_range_m": [float(np.min(c["b"])), float(np.max(c["b"]))],
        "max_abs_db_m_s": float(np.max(np.abs(c["db"]))),
        "constraint_violations": viol,
        "solve_ms": {"median": float(np.median(solve)), "p90": float(np.percentile(solve, 90)),
                     "max": float(np.max(solve)), "steps": int(len(solve))},
        "solver_failures": int(np.sum(st["fallback"])),
        # steps whose plan's b̈ the safety filter changed (fallbacks excluded), and by how much
        "inputs_adjusted": int(np.sum(adjusted)),
        "max_input_adjustment_m_s2": float(np.max(np.abs(st["u"] - st["planned_u"])[adjusted], initial=0.0)),
        "initial_solve": getattr(controller, "init", None),
        "solver_status_counts": {str(k): int(v) for k, v in zip(statuses, counts)},
        "unreachable_steps": int(np.sum(miss)),
        # steps whose horizon reference the governor clipped to heading ± ref_window_deg
        "governed_steps": int(np.sum(st["governed"])),
        "ref_window_deg": s.ref_window_deg,
        "reference_unreachable": unreachable,
        "reach_tol_deg": s.reach_tol_deg,
    }
    if "lift_off" in c:
        out["lift_off"] = bool(viol["lift_off_samples"] > 0)
    return out


# ---------------------------------------------------------------------------------------------
# Outputs
# ---------------------------------------------------------------------------------------------
MPC_COLUMNS = ("heading_ref_deg", "u", "solve_ms", "solver_status", "mpc_step")


def plot_result(result: MPCResult, out_dir, prefix: str = "") -> list[Path]:
    """PNG figures with units: heading vs reference, tilt, b and a, normal force, solve time."""
    from .plots import finish_axes, plt, save_figure

    out_dir = Path(out_dir)
    c, st, s = result.columns, result.steps, result.settings
    summ = result.summary
    title = f"{result.reference.text} on the {result.plant} plant ({summ.get('solver', s.solver)})"
    paths = []

    def save(fig, ax, name, which="major"):
        finish_axes(ax, which)
        paths.append(save_figure(fig, out_dir / f"{prefix}{name}"))

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(c["t"], c["heading_deg"], label="heading")
    ax.plot(c["t"], c["heading_ref_deg"], "k--", lw=1, label="reference")
    ax.set(xlabel="time t (s)", ylabel="heading (deg)", title=f"Heading: {title}")
    save(fig, ax, "heading.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(c["t"], c["tilt_deg"], label="tilt")
    for sign in (1, -1):
        ax.axhline(sign * s.tilt_max_deg, color="r", ls=":", lw=1, label="bound" if sign > 0 else None)
    ax.set(xlabel="time t (s)", ylabel="tilt (deg)", title="Tilt (positive: CoM left of contact)")
    save(fig, ax, "tilt.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(c["t"], c["b"], label="b (through the contact)")
    ax.plot(c["t"], c["a"], label="a = A(b) (along travel)")
    lo, hi = s.band(result.scenario.ring.perimeter)
    ax.axhline(lo, color="r", ls=":", lw=1, label="b band")
    ax.axhline(hi, color="r", ls=":", lw=1)
    ax.set(xlabel="time t (s)", ylabel="semi-axis (m)", title="Shape: semi-axes b(t) and a(t)")
    save(fig, ax, "shape.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(c["t"], c["normal_force"], label="normal force N")
    ax.axhline(summ["n_min_N"], color="r", ls=":", label=f"N_min = {summ['n_min_N']:.2f} N")
    ax.axhline(0, color="k", lw=0.8)
    ax.set(xlabel="time t (s)", ylabel="normal force (N)", title="Contact normal force")
    save(fig, ax, "normal_force.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ok = ~st["fallback"].astype(bool)
    ax.semilogy(st["t"][ok], st["solve_ms"][ok], ".", ms=3, label="solve")
    if (~ok).any():
        ax.semilogy(st["t"][~ok], st["solve_ms"][~ok], "rx", label="failed (previous plan applied)")
    ax.axhline(1e3 * result.settings.control_dt, color="k", ls="--", lw=1, label="control interval")
    ax.axhline(5.0, color="g", ls=":", lw=1, label="5 ms goal (median)")
    ax.set(xlabel="time t (s)", ylabel="solve time per step (ms)", title="Solver time per control step")
    save(fig, ax, "solve_time.png", which="both")
    return paths


def write_outputs(result: MPCResult, out_dir) -> None:
    """trajectory.csv, summary.json and the figures into the (existing) folder out_dir."""
    from .output import write_csv, write_json
    from .simulate import CSV_COLUMNS

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "trajectory.csv", result.columns, list(CSV_COLUMNS) + list(MPC_COLUMNS))
    write_json(out_dir / "summary.json", result.summary)
    plot_result(result, out_dir)


def format_summary(s: dict) -> str:
    sm = s["solve_ms"]
    settle = "-" if s["settling_time_s"] is None else f"{s['settling_time_s']:.2f} s"
    rms2 = s["rms_heading_error_after_2s_deg"]  # NaN (null in summary.json) for runs under 2 s
    viol = sum(v for v in s["constraint_violations"].values())
    lines = [
        f"{s['reference']} on {s['plant']} ({s['solver']}, N = {s['horizon']}, dt = {s['control_dt_s']} s): "
        f"RMS heading error {s['rms_heading_error_deg']:.2f} deg after {s['rms_from_s']:g} s, "
        + (f"{rms2:.2f} deg after 2 s; " if rms2 is not None and math.isfinite(rms2) else "(the run ends before 2 s); ")
        + f"final error {s['final_heading_error_deg']:+.2f} deg; "
        f"settling {settle}",
        f"  max |tilt| {s['max_abs_tilt_deg']:.1f} deg, min normal force {s['min_normal_force_N']:.2f} N "
        f"(N_min {s['n_min_N']:.2f} N), constraint-violating samples {viol}, solver failures {s['solver_failures']}",
        f"  solve time median {sm['median']:.2f} ms, p90 {sm['p90']:.2f} ms, max {sm['max']:.2f} ms over {sm['steps']} steps",
    ]
    if s.get("reference_unreachable"):
        lines.append(f"  reference unreachable: every plan of the last second ends farther than {s['reach_tol_deg']:g} deg "
                     f"from it (final error {s['final_heading_error_deg']:+.2f} deg); see reachable_headings()")
    if s.get("plant_failure"):
        lines.append(f"  plant failed at t = {s['plant_failure']['time_s']:.2f} s: {s['plant_failure']['message']}")
    return "\n".join(lines)


def main_mpc(args) -> int:
    """``cobra mpc SCENARIO --plant cascade|discrete --reference REF --out DIR [--solver S] [--duration T]``."""
    from .output import atomic_output

    scenario = Scenario.from_toml(args.scenario)
    if getattr(args, "engine", None):
        scenario = scenario.with_updates({"discrete.engine": args.engine})
    settings = scenario.mpc
    if getattr(args, "solver", None):
        settings = dataclasses.replace(settings, solver=args.solver)
    settings.check(scenario)
    ref = parse_reference(args.reference)
    duration = args.duration if getattr(args, "duration", None) is not None else scenario.run.duration
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"--duration = {duration} s must be > 0")
    result = run_closed_loop(scenario, ref, plant=args.plant, settings=settings, duration=duration,
                             progress=not getattr(args, "quiet", False))
    with atomic_output(args.out) as tmp:
        write_outputs(result, tmp)
    print(format_summary(result.summary))
    print(f"wrote {args.out}")
    return 0


# ---------------------------------------------------------------------------------------------
# Reachability
# ---------------------------------------------------------------------------------------------
def reachable_headings(scenario: Scenario, times=(1.0, 2.0, 4.0), settings: MPCSettings | None = None,
                       progress: bool = False) -> list[dict]:
    """Smallest and largest heading (deg) reachable at each time from the scenario's initial
    state and shape, under the controller's constraints (open-loop OCPs, IPOPT, perfect model).
    Local optima: each value is a heading the ring does reach (a lower bound of the true range's
    extent), with the IPOPT status."""
    settings = settings if settings is not None else scenario.mpc
    out = []
    z0 = None
    for T in times:
        N = max(2, int(round(T / settings.control_dt)))
        ocp = HeadingOCP(scenario, dataclasses.replace(settings, horizon=N))
        if z0 is None:
            z0 = z_from_x(scenario.initial_state(), scenario.input.b0, 0.0)
        row = {"time_s": N * ocp.dt}
        for sense in ("min", "max"):
            nlp, lbg, ubg, _ = ocp.nlp(objective=sense)
            t0 = time.perf_counter()
            solver = ca.nlpsol("reach", "ipopt", nlp, {"print_time": False, "ipopt": {
                "print_level": 0, "sb": "yes", "max_iter": 1000, "tol": 1e-6}})
            sol = solver(x0=ocp.initial_guess(z0), p=np.concatenate([z0, np.zeros(N + 1)]),
                         lbx=ocp.lbw, ubx=ocp.ubw, lbg=lbg, ubg=ubg)
            Z, U = ocp.split(np.array(sol["x"]).ravel())
            st = solver.stats()
            row[f"{sense}_deg"] = math.degrees(Z[-1, 1] - math.pi)
            row[f"{sense}_status"] = st["return_status"]
            row[f"{sense}_max_slack"] = float(np.max(U[:, 1]))
            row[f"{sense}_wall_s"] = time.perf_counter() - t0
            if progress:
                print(f"  reachable at {row['time_s']:.2f} s: {sense} {row[f'{sense}_deg']:+.2f} deg "
                      f"({st['return_status']}, {row[f'{sense}_wall_s']:.1f} s)", flush=True)
        out.append(row)
    return out
