"""Closed-loop heading control of the tumbling ring by nonlinear MPC (issue 5).

The optimal control problem
---------------------------
State z = [θ, ψ, θ̇, ψ̇, φ̇, b, ḃ] (the tumbling state without φ, p_cx, p_cy, which no
right-hand side depends on, plus the shape state), input u = b̈ (m/s²), held constant over each
control interval, so b(t) is quadratic and the normal force (which needs b̈) is defined
everywhere.  Dynamics: the generated ``tumbling_rhs`` fed by the generated posture (``exact``)
or by a Chebyshev fit of it over the b band (``fit``, ~4x fewer operations, relative error
≤ posture_fit_tol, measured at build time), integrated by explicit RK4 (multiple shooting).
Path constraints at every node: b band, |ḃ|, |b̈|, |tilt| as bounds, and N ≥ N_min,
|F_t|² ≤ μ² N² from the generated ``contact_force``.  Cost: heading error (ψ − π − ref, which
cannot wrap) plus small regularisation of ḃ, b̈ and tilt rate.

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
from numpy.polynomial import chebyshev as cheb

from .model import load_model
from .mpc_settings import MPCSettings
from .scenario import Scenario

NZ, NU = 7, 1
Z_NAMES = ("theta", "psi", "dtheta", "dpsi", "dphi", "b", "db")
#: positions of z's tumbling part in the full state x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy]
X_OF_Z = (0, 1, 3, 4, 5)


def z_from_x(x, b: float, db: float) -> np.ndarray:
    x = np.asarray(x, dtype=float).ravel()
    return np.concatenate([x[list(X_OF_Z)], [b, db]])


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
        """y = [I1, I2, I3, dI1, dI2, dI3, b, ḃ] (SX/MX expressions)."""
        s = self._s(b)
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
        zdot = ca.vertcat(xdot[list(X_OF_Z)], z[6], u)
        self.rhs = ca.Function("rhs", [z, u], [zdot], ["z", "u"], ["zdot"])
        force = self.contact(_full_x(z), y, u, self.params)
        # outputs: heading (rad), tilt (rad), N (N), |F_t|² (N²)
        self.outputs = ca.Function("outputs", [z, u], [ca.vertcat(z[1] - math.pi, z[0] - math.pi / 2, force[2],
                                                                   force[0] ** 2 + force[1] ** 2)],
                                   ["z", "u"], ["out"])
        h = self.dt / s.rk_steps
        zk = z
        for _ in range(s.rk_steps):
            k1 = self.rhs(zk, u)
            k2 = self.rhs(zk + h / 2 * k1, u)
            k3 = self.rhs(zk + h / 2 * k2, u)
            k4 = self.rhs(zk + h * k3, u)
            zk = zk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.step = ca.Function("step", [z, u], [zk], ["z", "u"], ["z_next"])
        # path constraints, scaled to O(1): (N − N_min)/mg ≥ 0 and (μ² N² − |F_t|²)/mg² ≥ 0
        mg = mass * gravity
        self.path = ca.Function("path", [z, u], [ca.vertcat((force[2] - self.n_min) / mg,
                                                            (s.friction_mu ** 2 * force[2] ** 2
                                                             - force[0] ** 2 - force[1] ** 2) / mg ** 2)],
                                ["z", "u"], ["h"])
        self.n_path = 2
        # least-squares residual of one stage: r(z, u, ref)ᵀ r is the stage cost
        ref = ca.SX.sym("ref")
        self.residual = ca.Function("residual", [z, u, ref], [ca.vertcat(
            math.sqrt(s.w_heading) * (z[1] - math.pi - ref), math.sqrt(s.w_db) * z[6],
            math.sqrt(s.w_tilt_rate) * z[2], math.sqrt(s.w_ddb) * u)], ["z", "u", "ref"], ["r"])
        self.terminal = ca.Function("terminal", [z, ref], [math.sqrt(s.w_heading + s.w_terminal) * (z[1] - math.pi - ref)],
                                    ["z", "ref"], ["r"])
        b_lo, b_hi = self.band
        th = math.radians(s.tilt_max_deg)
        self.z_lb = np.array([math.pi / 2 - th, -np.inf, -np.inf, -np.inf, -np.inf, b_lo, -s.db_max])
        self.z_ub = np.array([math.pi / 2 + th, np.inf, np.inf, np.inf, np.inf, b_hi, s.db_max])
        self.u_lb, self.u_ub = np.array([-s.ddb_max]), np.array([s.ddb_max])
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

    def nlp(self):
        """The multiple-shooting NLP (SX): x = w, p = [z_init, ref_0..ref_N]; g ordered
        [z0 − z_init, then per stage: gap z_{k+1} − F(z_k, u_k), path h(z_k, u_k)]; with the
        equality flags and bounds lbg, ubg."""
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
            f += ca.dot(r, r)
            g += [Z[k + 1] - self.step(Z[k], U[k]), self.path(Z[k], U[k])]
            lbg += [0.0] * NZ + [0.0] * self.n_path
            ubg += [0.0] * NZ + [np.inf] * self.n_path
            eq += [True] * NZ + [False] * self.n_path
        rN = self.terminal(Z[N], ref[N])
        f += ca.dot(rN, rN)
        return {"x": w, "p": p, "f": f, "g": ca.vertcat(*g)}, np.array(lbg), np.array(ubg), eq

    def initial_guess(self, z0, u=None) -> np.ndarray:
        """A dynamically consistent guess: the model rolled out from z0 under u (default 0)."""
        U = np.zeros((self.N, NU)) if u is None else np.asarray(u, dtype=float).reshape(self.N, NU)
        Z = [np.asarray(z0, dtype=float)]
        for k in range(self.N):
            uk = U[k].copy()
            # keep the shape inside its bounds: brake ḃ toward 0 near the band edges
            Z.append(np.array(self.step(Z[-1], uk)).ravel())
        return self.join(np.array(Z), U)


# ---------------------------------------------------------------------------------------------
# Solvers: one interface, solve(w_guess, p) -> (w, status)
# ---------------------------------------------------------------------------------------------
def cache_dir(settings: MPCSettings) -> Path:
    d = Path(settings.cache_dir) if settings.cache_dir else Path.home() / ".cache" / "cobra-casadi"
    d.mkdir(parents=True, exist_ok=True)
    return d


def compile_function(f: ca.Function, folder: Path, flags=("-O1",)) -> ca.Function:
    """C code of ``f`` compiled into a shared library under ``folder``, cached by the hash of the
    source and flags, loaded with casadi.external.  Returns ``f`` itself if no compiler works."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
        cg.add(f)
        src = Path(cg.generate(tmp + os.sep))
        code = src.read_text()
    digest = hashlib.sha256((code + " ".join(flags) + ca.__version__).encode()).hexdigest()[:16]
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
        F = ocp.step(zs, us)
        r = ocp.residual(zs, us, rs)
        Jr = ca.jacobian(r, v)
        h = ocp.path(zs, us)
        stage = ca.Function("stage", [zs, us, zn, rs],
                            [zn - F, ca.jacobian(F, v), ca.mtimes(Jr.T, Jr), ca.mtimes(Jr.T, r), h, ca.jacobian(h, v)])
        rN = ocp.terminal(zs, rs)
        JN = ca.jacobian(rN, zs)
        term = ca.Function("term", [zs, rs], [ca.mtimes(JN.T, JN), ca.mtimes(JN.T, rN)])
        W, P = ca.MX.sym("w", ocp.nw), ca.MX.sym("p", NZ + N + 1)
        ZU = ca.reshape(W[: N * (NZ + NU)], NZ + NU, N)
        zN = W[N * (NZ + NU):]
        Zk, Uk = ZU[:NZ, :], ZU[NZ:, :]
        Zk1 = ca.horzcat(Zk[:, 1:], zN)
        ref = P[NZ:]
        defect, Jf, Hk, gk, hk, Jh = stage.map(N, "serial")(Zk, Uk, Zk1, ref[:N].T)
        HN, gN = term(zN, ref[N])
        nv = NZ + NU
        reg = 1e-9 * ca.DM.eye(nv)
        H = ca.diagcat(*[Hk[:, k * nv:(k + 1) * nv] + reg for k in range(N)], HN + 1e-9 * ca.DM.eye(NZ))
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
        # hpipm wants finite bounds
        qp_data = ca.Function("cobra_rti_qp", [W, P], [H, g, A, lba, uba, lbx, ubx],
                              ["w", "p"], ["h", "g", "a", "lba", "uba", "lbx", "ubx"])
        t0 = time.perf_counter()
        self.qp_data = compile_function(qp_data, cache_dir(s)) if s.compile else qp_data
        self.compiled = self.qp_data is not qp_data
        self.build_s = time.perf_counter() - t0
        opts = {"N": N, "nx": [NZ] * (N + 1), "nu": [NU] * N + [0], "ng": [ocp.n_path] * N + [0],
                "hpipm": {"iter_max": s.qp_iter_max, "mode": "speed"}, "error_on_fail": False,
                "print_problem": False}
        self.qp = ca.conic("cobra_rti_hpipm", "hpipm", {"h": H.sparsity(), "a": A.sparsity()}, opts)

    def solve(self, w, p):
        H, g, A, lba, uba, lbx, ubx = self.qp_data(w, p)
        sol = self.qp(h=H, g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        stats = self.qp.stats()
        dw = np.array(sol["x"]).ravel()
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(dw))
        status = "ok" if ok else f"qp:{stats.get('return_status', 'failed')}"
        return (np.asarray(w) + dw if ok else np.asarray(w)), status, {"qp_iter": stats.get("iter_count")}
