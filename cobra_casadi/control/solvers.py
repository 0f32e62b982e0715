"""The OCP's solvers behind one interface (the Solver protocol).

Public entry points
-------------------
Solver                  protocol: .name, .compiled, .solve(w, p) -> SolveResult, .shift(),
                        .reset().
SolveResult, SolverStatus   the iterate, a status (OK, FAILED, TIMEOUT, ERROR) and its detail,
                        and solver information (iterations).
RTISolver(ocp)          real-time iteration: Gauss-Newton SQP steps, QPs by HPIPM (compiled data).
NLPSolver(ocp, name)    a full NLP solve per step: IPOPT (warm-started) or fatrop.
make_solver(ocp, name)  the solver of that name (settings.solver.name by default).
"""

from __future__ import annotations

import enum
import weakref
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from .compile import cache_dir, compile_function
from .model import ND, NU, NZ
from .settings import IPOPT_OPTIONS, QP_INF

if TYPE_CHECKING:
    from .ocp import HeadingOCP


class SolverStatus(enum.Enum):
    """How a solve ended; the detail (the QP's or the NLP solver's own status) is beside it."""

    OK = "ok"
    FAILED = "failed"
    TIMEOUT = "timeout"
    ERROR = "error"


@dataclass
class SolveResult:
    """The iterate (the guess itself unless the status is OK), the status and solver info."""

    iterate: np.ndarray
    status: SolverStatus
    detail: str = ""
    info: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is SolverStatus.OK

    def __str__(self) -> str:
        """The status as the outputs write it: ok, timeout, qp:max_iter, ipopt:..., error:Name."""
        if self.status is SolverStatus.OK or not self.detail:
            return self.status.value
        return self.detail


@runtime_checkable
class Solver(Protocol):
    """What the Controller needs of a solver of the OCP."""

    name: str
    compiled: bool

    def solve(self, w: np.ndarray, p: np.ndarray) -> SolveResult:
        """Solve from the guess w for parameters p (HeadingOCP.params_vector)."""

    def shift(self) -> None:
        """Shift the solver's own memory (multipliers) one stage, like the primal guess."""

    def reset(self) -> None:
        """Forget the earlier solves (a run starts): the next solve from a guess is a new
        solver's."""


class RTISolver:
    """Real-time iteration: one Gauss-Newton SQP step per control step, the QP solved by HPIPM.

    The QP data (Jacobians of the RK4 steps and constraints, Gauss-Newton Hessian JᵀJ of the
    least-squares cost, bounds) come from one casadi Function, code-generated and compiled.
    """

    name = "rti"

    def __init__(self, ocp: HeadingOCP):
        self.ocp = ocp
        #: control steps left that skip the trial QP (rti_trial_skip after a rejected one, set
        #: even if the heavy QP then fails), and whether the last iterate's trial was rejected
        #: (with sqp_iterations > 1: of the step's last iteration)
        self.trial_skip_left, self.trial_rejected = 0, False
        s, N = ocp.settings, ocp.N
        zs, us, zn, rs = ca.SX.sym("z", NZ), ca.SX.sym("u", NU), ca.SX.sym("zn", NZ), ca.SX.sym("r")
        cs, ds_ = ca.SX.sym("c"), ca.SX.sym("d", ND)
        # the cost's √weights are an input of the compiled data, not constants in its C: a
        # retuned weight reuses the library (its hash is the C's)
        sws = ca.SX.sym("sw", len(ocp.cost_sqrt_weights))
        # the stage's couple with the "patch" prediction (none otherwise)
        ls = [ca.SX.sym("l", ocp.nl)] if ocp.nl else []
        v = ca.vertcat(zs, us)
        F, h = ocp.step_path(zs, us, ds_, *ls)
        r = ocp.residual_weighted(zs, us, rs, cs, sws)
        Jr = ca.jacobian(r, v)
        stage_out = [
            zn - F,
            ca.jacobian(F, v),
            ca.mtimes(Jr.T, Jr),
            ca.mtimes(Jr.T, r) + ca.vertcat(ca.DM.zeros(NZ), ocp.cost_linear),
            h,
            ca.jacobian(h, v),
        ]
        # the RK4 stages, the path rows at the nodes and their Jacobians rebuild the same
        # subexpressions separately: merged, the stage is 73 k instead of 131 k instructions with
        # the ring model (the compiled QP data 1.8 -> 1.2 ms), the same bits in casadi's virtual
        # machine and within 2e-13 compiled (gcc fuses other multiply-adds)
        stage = ca.Function("stage", [zs, us, zn, rs, cs, ds_, sws, *ls], ca.cse(stage_out))
        rN = ocp.terminal_weighted(zs, rs, cs, sws)
        JN = ca.jacobian(rN, zs)
        term = ca.Function("term", [zs, rs, cs, sws], [ca.mtimes(JN.T, JN), ca.mtimes(JN.T, rN)])
        W, P = ca.MX.sym("w", ocp.nw), ca.MX.sym("p", ocp.n_params)
        SW = ca.MX.sym("sqrt_weights", len(ocp.cost_sqrt_weights))
        D, DS = ca.MX.sym("damping"), ca.MX.sym("state_damping")
        ZU = ca.reshape(W[: N * (NZ + NU)], NZ + NU, N)
        zN = W[N * (NZ + NU) :]
        Zk, Uk = ZU[:NZ, :], ZU[NZ:, :]
        Zk1 = ca.horzcat(Zk[:, 1:], zN)
        _, ref, count, dist = ocp.split_params(P)
        couples = [ocp.stage_couples(P)] if ocp.nl else []
        defect, Jf, Hk, gk, hk, Jh = stage.map(N, "serial")(
            Zk, Uk, Zk1, ref[:N].T, count[:N].T, dist, SW, *couples
        )
        HN, gN = term(zN, ref[N], count[N], SW)
        nv = NZ + NU
        # Levenberg-Marquardt damping of the input step (b̈): a trust region for the one
        # Gauss-Newton step per control step, without changing the OCP's optimum
        # and (state_damping) of the tumbling states' steps θ, ψ, θ̇, ψ̇, φ̇: a trust region in the
        # state space against the large linearised excursions a long horizon plans
        ds = ca.vertcat(1e-9 + DS * ca.DM.ones(5), ca.DM([1e-9] * 2))
        reg = ca.diag(ca.vertcat(ds, D, ca.DM([1e-9] * (NU - 1))))
        H = ca.diagcat(*[Hk[:, k * nv : (k + 1) * nv] + reg for k in range(N)], HN + ca.diag(ds))
        blocks = [
            ca.vertcat(Jf[:, k * nv : (k + 1) * nv], Jh[:, k * nv : (k + 1) * nv]) for k in range(N)
        ]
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
        qp_data = ca.Function(
            "cobra_rti_qp",
            [W, P, D, DS, SW],
            [H, g, A, lba, uba, lbx, ubx],
            ["w", "p", "damping", "state_damping", "sqrt_weights"],
            ["h", "g", "a", "lba", "uba", "lbx", "ubx"],
        )
        self.qp_data = compile_function(qp_data, cache_dir(s)) if s.solver.compile else qp_data
        self.compiled = self.qp_data is not qp_data
        # HPIPM's own residual tolerances (~1e-8) made 29 of 120 QPs of a step:+10 run stop at the
        # iteration limit (87-200 iterations needed); at 1e-4 they converge in 13-21 to the same
        # cost
        tol = (
            {}
            if s.solver.hpipm.tol <= 0
            else {
                k: s.solver.hpipm.tol for k in ("res_g_max", "res_b_max", "res_d_max", "res_m_max")
            }
        )
        opts = {
            "N": N,
            "nx": [NZ] * (N + 1),
            "nu": [NU] * N + [0],
            "ng": [ocp.n_path] * N + [0],
            "inf": QP_INF,
            "hpipm": {"iter_max": s.solver.hpipm.iter_max, "mode": s.solver.hpipm.mode, **tol},
            "error_on_fail": False,
            "print_problem": False,
        }
        self.qp = ca.conic("cobra_rti_hpipm", "hpipm", {"h": H.sparsity(), "a": A.sparsity()}, opts)
        # the same QP in HPIPM's robust mode, tried once when the fast mode fails: late in a run
        # (spin 50-70 rad/s at the horizon's end) its sensitivities are large and the speed
        # mode can return NaN where the robust one converges
        if s.solver.hpipm.mode != "robust":
            opts_robust = {**opts, "hpipm": {**opts["hpipm"], "mode": "robust"}}
            self.qps = [
                self.qp,
                ca.conic(
                    "cobra_rti_hpipm_robust",
                    "hpipm",
                    {"h": H.sparsity(), "a": A.sparsity()},
                    opts_robust,
                ),
            ]
        else:
            self.qps = [self.qp]

    def iterate(self, w, p, damping=None, trial=True):
        """One Gauss-Newton SQP step from w: (w + dw, status text, |dw|∞).  With
        rti_spin_step_max > 0 and ``trial`` the QP with the lighter rti_trial_damping on the
        states is tried first, and its step taken unless it moves some node's spin by more than
        that; ``trial_rejected`` says whether it was tried and not taken."""
        s = self.ocp.settings
        damping = s.solver.rti.damping if damping is None else damping
        spin_max = s.solver.rti.spin_step_max
        dw, self.trial_rejected = None, False
        if spin_max > 0 and trial:
            dw, _ = self._qp_step(w, p, damping, s.solver.rti.trial_damping)
            # the spin φ̇ (state 4) of nodes 0 … N−1: the steps the heavy damping is for
            if dw is not None and np.max(np.abs(self.ocp.split(dw)[0][:-1, 4])) > spin_max:
                dw, self.trial_rejected = None, True
        if dw is None:
            dw, stats = self._qp_step(w, p, damping, s.solver.rti.state_damping)
            if dw is None:
                code = stats.get("return_status")
                return np.asarray(w), f"qp:{HPIPM_STATUS.get(code, code)}", np.inf
        return np.asarray(w) + dw, "ok", float(np.max(np.abs(dw)))

    def _qp_step(self, w, p, damping, state_damping):
        """The QP's step dw from w (None if HPIPM fails in both modes) and its last stats."""
        H, g, A, lba, uba, lbx, ubx = self.qp_data(
            w, p, damping, state_damping, self.ocp.cost_sqrt_weights
        )
        for qp in self.qps:
            sol = qp(h=H, g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
            stats = qp.stats()
            dw = np.array(sol["x"]).ravel()
            if bool(stats.get("success", False)) and np.all(np.isfinite(dw)):
                return dw, stats
        return None, stats

    def solve(self, w, p) -> SolveResult:
        """sqp_iterations Gauss-Newton steps from w; a failed QP after a successful one ends the
        iterations and keeps the last successful iterate (status ok).  A rejected trial QP
        (rti_spin_step_max) makes this and the next rti_trial_skip solves take the heavy QP
        alone."""
        s = self.ocp.settings
        trial = self.trial_skip_left == 0
        self.trial_skip_left = max(self.trial_skip_left - 1, 0)
        done = 0
        for _ in range(s.solver.rti.iterations):
            w_new, status, _ = self.iterate(w, p, trial=trial)
            if self.trial_rejected:
                # the steps that need the heavy damping come in runs (the twin's step:−10:
                # every trial from 0.25 s on moves a spin 0.32-1.05 rad/s): one QP per step
                # there, not two
                self.trial_skip_left = s.solver.rti.trial_skip
                trial = False
            if status != "ok":
                break
            w, done = w_new, done + 1
        if done:
            return SolveResult(np.asarray(w), SolverStatus.OK, info={"iter": done})
        return SolveResult(np.asarray(w), SolverStatus.FAILED, status, {"iter": done})

    def shift(self) -> None:
        """Nothing to shift: a Gauss-Newton step keeps no multipliers between steps."""

    def reset(self) -> None:
        """The trial QP is tried at the next solve."""
        self.trial_skip_left = 0


HPIPM_STATUS = {0: "success", 1: "max_iter", 2: "min_step", 3: "nan", 4: "inconsistent"}


#: the NLP solvers built per OCP (10-30 s each with the ring model's expanded SX), reused by every
#: NLPSolver on it: their warm starts live in the NLPSolver, so each still starts cold
_NLP_SOLVERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _nlpsol(ocp: HeadingOCP, name: str, max_iter: int):
    """The casadi nlpsol of ``ocp``'s NLP with ``name`` (ipopt or fatrop) and its bounds."""
    s = ocp.settings
    nlp, lbg, ubg, eq = ocp.nlp()
    if name == "ipopt":
        ip = {**IPOPT_OPTIONS, "max_iter": max_iter, **s.solver.ipopt}
        if s.solver.time_limit_s > 0:
            ip["max_wall_time"] = s.solver.time_limit_s
        opts = {"expand": True, "print_time": False, "ipopt": ip}
    elif name == "fatrop":
        opts = {
            "expand": True,
            "print_time": False,
            "structure_detection": "auto",
            "equality": eq,
            "fatrop": {"print_level": 0, "max_iter": max_iter, "tolerance": 1e-6},
        }
    else:
        raise ValueError(f"solver = {name!r}; valid: rti, ipopt, fatrop")
    return ca.nlpsol(f"cobra_{name}", name, nlp, opts), lbg, ubg


class NLPSolver:
    """A full NLP solve per control step: IPOPT (exact Hessian, warm-started from the shifted
    previous primal and dual solution) or fatrop (structure-exploiting interior point)."""

    def __init__(self, ocp: HeadingOCP, name: str, max_iter: int | None = None):
        self.ocp, self.name = ocp, name
        max_iter = max_iter or ocp.settings.solver.max_iter
        cache = _NLP_SOLVERS.setdefault(ocp, {})
        if (name, max_iter) not in cache:
            cache[name, max_iter] = _nlpsol(ocp, name, max_iter)
        self.solver, self.lbg, self.ubg = cache[name, max_iter]
        self.lam_g = self.lam_x = None
        self.compiled = False

    def shift(self) -> None:
        """Shift the multipliers one stage, like the primal guess."""
        ocp = self.ocp
        nc, nv = NZ + ocp.n_path, NZ + NU
        if self.lam_g is not None:
            lg = self.lam_g.copy()
            lg[NZ:-nc] = self.lam_g[NZ + nc :]
            self.lam_g = lg
            lx = self.lam_x.copy()
            lx[:-nv] = self.lam_x[nv:]
            self.lam_x = lx

    def reset(self) -> None:
        """No warm start from the multipliers of an earlier run."""
        self.lam_g = self.lam_x = None

    def solve(self, w, p):
        args = {
            "x0": w,
            "p": p,
            "lbx": self.ocp.lbw,
            "ubx": self.ocp.ubw,
            "lbg": self.lbg,
            "ubg": self.ubg,
        }
        if self.lam_g is not None and self.name == "ipopt":
            args["lam_g0"], args["lam_x0"] = self.lam_g, self.lam_x
        sol = self.solver(**args)
        st = self.solver.stats()
        w_new = np.array(sol["x"]).ravel()
        ok = bool(st.get("success", False)) and np.all(np.isfinite(w_new))
        info = {"iter": st.get("iter_count")}
        if not ok:
            return SolveResult(
                np.asarray(w),
                SolverStatus.FAILED,
                f"{self.name}:{st.get('return_status', 'failed')}",
                info,
            )
        self.lam_g, self.lam_x = np.array(sol["lam_g"]).ravel(), np.array(sol["lam_x"]).ravel()
        return SolveResult(w_new, SolverStatus.OK, info=info)


def make_solver(ocp, name: str | None = None) -> Solver:
    """The solver ``name`` (rti, ipopt, fatrop; default: the OCP's settings.solver.name)."""
    name = name or ocp.settings.solver.name
    return RTISolver(ocp) if name == "rti" else NLPSolver(ocp, name)
