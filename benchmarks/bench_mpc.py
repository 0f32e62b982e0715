"""Heading NMPC (issue 5): solve time per step, tracking, do-mpc side by side, reachability.

``run()`` prints, on this machine:
  1. the default controller (settings in cobra_casadi/control/settings.py) on the cascade plant over
     6 s from the paper's initial state for hold, step:+10 and step:-10: RMS heading error after
     2 s against the goals (1.5, 4, 1.5 deg), min normal force vs N_min, solve time median / p90
     / max against 5 ms / 25 ms;
  2. do-mpc (PyPI, its defaults: orthogonal collocation, IPOPT with MUMPS) on the same OCP (same
     model Functions, cost, bounds, path constraints, horizon and interval) against our
     controller in one run on the same plant and reference: median solve times and their ratio
     (goal >= 10x), tracking of both;
  3. the reachable heading range at 1, 2, 4 s from the paper's initial state under the
     constraints (open-loop OCPs), which shows where a tracking goal is out of reach;
  4. the whole run optimised at once (one IPOPT solve over all 6 s from the initial state,
     perfect model, inputs then applied open loop to the same plant) for step:+10: what a
     receding-horizon controller could hope for at best;
  5. under issue 15's realistic envelope (the defaults: b in [0.10, 0.30] m, |db| <= 0.5 m/s,
     |ddb| <= 5 m/s^2), on the goals' task (goal_task: the heading counts from 2 s on, in the
     controller's cost as in the optimum's): the closed loop beside the whole-run optimum for
     the three references, and their ratio (goal <= 1.2);
  6. on the converged discrete ring (the twin), on the goals' task: the closed loop on the ring
     prediction model beside the uncontrolled ring and the cascade plant's closed loop (goal
     <= 1.5 x), contact and falls, and the solve time against 5 ms median / 15 ms p99.

    python -m benchmarks.bench_mpc [--quick]
"""

from __future__ import annotations

import itertools
import math
import sys
import time
import warnings

import numpy as np

from cobra_build import REPO

warnings.filterwarnings("ignore", message="The .* feature", category=UserWarning)

GOALS_RMS = {"hold": 1.5, "step:+10": 4.0, "step:-10": 1.5}
GOAL_MEDIAN_MS, GOAL_MAX_MS, GOAL_RATIO = 5.0, 25.0, 10.0
SCENARIO = "scenarios/paper_no_input.toml"


def _scenario():

    from cobra_casadi.scenario import Scenario

    return Scenario.from_toml(REPO / SCENARIO)


class DoMPCController:
    """do-mpc with its defaults on our OCP, a controller run_closed_loop drives like its own
    (reset, call, failures, init, solver_name, compiled)."""

    solver_name = "do-mpc"
    compiled = False

    def __init__(self, ocp):
        import casadi as ca
        import do_mpc

        from cobra_casadi.control import NU, NZ
        from cobra_casadi.control.settings import W_SLACK

        self.ocp, self.failures = ocp, 0
        self.last_u = 0.0  # the jerk bound's last applied b̈, as the Controller's
        self.init = {"solve_ms": 0.0, "status": "not started"}
        s = ocp.settings
        model = do_mpc.model.Model("continuous", "SX")
        z = model.set_variable("_x", "z", (NZ, 1))
        u = model.set_variable("_u", "u", (NU, 1))
        ref = model.set_variable("_tvp", "ref")
        model.set_rhs("z", ocp.rhs(z, u))
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = ocp.N
        mpc.settings.t_step = ocp.dt
        mpc.settings.store_full_solution = False
        mpc.settings.supress_ipopt_output()
        err = z[1] - math.pi - ref
        lterm = (
            s.cost.w_heading * err**2
            + s.cost.w_db * z[6] ** 2
            + s.cost.w_tilt_rate * z[2] ** 2
            + s.cost.w_ddb * u[0] ** 2
            + W_SLACK * (u[1] + u[1] ** 2)
        )
        mpc.set_objective(
            lterm=lterm,
            mterm=(s.cost.w_heading + s.cost.w_terminal) * err**2,
        )
        big = 1e20
        mpc.bounds["lower", "_x", "z"] = np.where(np.isfinite(ocp.z_lb), ocp.z_lb, -big)
        mpc.bounds["upper", "_x", "z"] = np.where(np.isfinite(ocp.z_ub), ocp.z_ub, big)
        mpc.bounds["lower", "_u", "u"] = ocp.u_lb
        mpc.bounds["upper", "_u", "u"] = np.where(np.isfinite(ocp.u_ub), ocp.u_ub, big)
        mpc.set_nl_cons("path", -ocp.path(z, u), ub=np.zeros(ocp.n_path))
        tvp = mpc.get_tvp_template()
        self._tvp = tvp
        self._ref = lambda t: np.zeros_like(np.asarray(t, dtype=float))

        def tvp_fun(t_now):
            r = np.radians(
                self._ref(float(np.asarray(t_now).ravel()[0]) + ocp.dt * np.arange(ocp.N + 1))
            )
            for k in range(ocp.N + 1):
                tvp["_tvp", k, "ref"] = r[k]
            return tvp

        mpc.set_tvp_fun(tvp_fun)
        mpc.setup()
        self.mpc = mpc
        self.ca = ca

    def reset(self, z0, t0=0.0, reference=None, slope=None):
        self._ref = reference
        self.mpc.x0 = np.asarray(z0, dtype=float)
        self.mpc.u0 = np.zeros(2)
        self.last_u = 0.0
        self.mpc.set_initial_guess()
        t = time.perf_counter()
        self.mpc.make_step(np.asarray(z0, dtype=float))  # the cold first solve, before the loop
        self.init = {
            "solve_ms": (time.perf_counter() - t) * 1e3,
            "status": self.mpc.solver_stats.get("return_status"),
        }
        self.mpc.t0 = t0

    def __call__(self, z, t, reference):
        from cobra_casadi.control import StepInfo

        self._ref = reference
        self.mpc.t0 = t
        t0 = time.perf_counter()
        try:
            u = np.array(self.mpc.make_step(np.asarray(z, dtype=float))).ravel()
            status = (
                "ok"
                if self.mpc.solver_stats.get("success")
                else str(self.mpc.solver_stats.get("return_status"))
            )
        except Exception as exc:  # noqa: BLE001
            u, status = np.zeros(2), f"error:{type(exc).__name__}"
        u0 = self.ocp.safety.safe_input(z, float(u[0]), self.last_u)
        self.last_u = u0
        ms = (time.perf_counter() - t0) * 1e3  # as ours: the solve and the safety filter
        if status != "ok":
            self.failures += 1
        return u0, StepInfo(status, ms, status != "ok", float("nan"), float("nan"), float(u[0]))


def _line(name, s):
    sm = s["solve_ms"]
    return (
        f"  {name:<22} {s['reference']:<9} RMS>2s {s['rms_heading_error_after_2s_deg']:6.2f} deg  "
        f"RMS>1s {s['rms_heading_error_deg']:6.2f} deg  min N {s['min_normal_force_N']:6.2f} N  "
        f"solve med {sm['median']:8.2f}  p90 {sm['p90']:8.2f}  max {sm['max']:8.2f} ms  "
        f"failures {s['solver_failures']}"
    )


def bench_tracking(duration=6.0, references=("hold", "step:+10", "step:-10")):
    from cobra_casadi.experiments import run_closed_loop

    sc = _scenario()
    s = sc.mpc.resolved()
    print(
        f"-- tracking on the cascade plant, {duration:g} s from the paper's initial state "
        f"(solver {s.solver.name}, N = {s.horizon}, dt = {s.control_dt} s, "
        f"rk_steps = {s.model.rk_steps}, "
        f"posture {s.model.posture})"
    )
    out = {}
    for ref in references:
        r = run_closed_loop(sc, ref, duration=duration, progress=False)
        out[ref] = r.summary
        g = GOALS_RMS.get(ref)
        ok = r.summary["rms_heading_error_after_2s_deg"] <= g if g else None
        print(
            _line("ours", r.summary)
            + (f"  goal <= {g} deg: {'met' if ok else 'NOT met'}" if g else "")
        )
        v = r.summary["constraint_violations"]
        print(
            f"    N_min {r.summary['n_min_N']:.2f} N: samples below "
            f"{v['normal_force_below_n_min']}; "
            f"initial solve {r.summary['initial_solve']['solve_ms']:.0f} ms before t = 0"
        )
    med = max(o["solve_ms"]["median"] for o in out.values())
    mx = max(o["solve_ms"]["max"] for o in out.values())
    print(
        f"  solve time: worst median {med:.2f} ms (goal <= {GOAL_MEDIAN_MS}), worst max {mx:.2f} "
        f"ms (goal <= {GOAL_MAX_MS}): "
        f"{'met' if med <= GOAL_MEDIAN_MS and mx <= GOAL_MAX_MS else 'NOT met'}"
    )
    return out


def bench_do_mpc(duration=3.0, reference="hold"):
    from cobra_casadi.control import HeadingOCP
    from cobra_casadi.experiments import run_closed_loop

    sc = _scenario()
    print(
        f"-- do-mpc (defaults) vs ours on the same OCP, {reference}, {duration:g} s, cascade "
        f"plant, N = {sc.mpc.resolved().horizon}, dt = {sc.mpc.control_dt} s"
    )
    try:
        import do_mpc  # noqa: F401
    except ImportError:
        print("  do-mpc is not installed (pip install do-mpc): skipped")
        return None
    ours = run_closed_loop(sc, reference, duration=duration, progress=False).summary
    ctrl = DoMPCController(HeadingOCP(sc, sc.mpc))
    theirs = run_closed_loop(
        sc, reference, duration=duration, progress=False, controller=ctrl
    ).summary
    print(_line("ours (" + ours["solver"] + ")", ours))
    print(_line("do-mpc", theirs))
    ratio = theirs["solve_ms"]["median"] / ours["solve_ms"]["median"]
    better = ours["rms_heading_error_deg"] <= theirs["rms_heading_error_deg"]
    print(
        f"  median solve-time ratio do-mpc / ours = {ratio:.0f}x (goal >= {GOAL_RATIO:g}x); "
        f"tracking (RMS after 1 s) ours {ours['rms_heading_error_deg']:.2f} vs do-mpc "
        f"{theirs['rms_heading_error_deg']:.2f} deg: {'equal or better' if better else 'worse'}"
    )
    return ours, theirs, ratio


def bench_reachability(times=(1.0, 2.0, 4.0)):
    from cobra_casadi.experiments import reachable_headings

    sc = _scenario()
    print(
        f"-- reachable heading from the paper's initial state (|db| <= {sc.mpc.limits.db_max} "
        f"m/s, |ddb| <= {sc.mpc.limits.ddb_max} m/s^2, N >= (n_min_frac + n_backoff_frac) m g "
        "cos(alpha), "
        "open-loop IPOPT, local optima)"
    )
    rows = reachable_headings(sc, times)
    for r in rows:
        print(
            f"  t = {r['time_s']:.1f} s: [{r['min_deg']:+7.2f}, {r['max_deg']:+7.2f}] deg "
            f"({r['min_status']}, {r['max_status']}; {r['min_wall_s'] + r['max_wall_s']:.0f} s)"
        )
    return rows


def whole_run_optimum(sc, reference, duration=6.0, track_from=2.0, warm_u=None):
    """The closed-loop summary of the whole run optimised at once (IPOPT, N = duration /
    control_dt, the controller's constraints, perfect model and future), its inputs applied
    open loop to the cascade plant; the cost tracks the heading from ``track_from`` s on (2 s:
    the metric itself, the best any controller can reach up to local optima).  ``warm_u``: the
    b̈ per control step to start IPOPT from (a closed loop's: its local optimum is then no worse
    than that loop on the cost), default the rollout at b̈ = 0.  Returns (summary, IPOPT status,
    IPOPT wall time in s)."""

    from cobra_casadi.control import Controller, HeadingOCP, NLPSolver, StepInfo
    from cobra_casadi.experiments import run_closed_loop

    class WholeRunOptimum(Controller):
        """The whole run as one OCP, solved to convergence by IPOPT in Controller.reset before
        t = 0; its inputs then applied open loop."""

        def reset(self, z0, t0=0.0, reference=None, slope=None):
            super().reset(z0, t0, None, slope)  # the rollout
            if warm_u is not None:
                u = np.zeros((self.ocp.N, 2))
                u[: len(warm_u), 0] = warm_u[: self.ocp.N]
                self.w = self.ocp.initial_guess(z0, u)
            t = time.perf_counter()
            result = self.solver.solve(self.w, self.params(z0, t0, reference))
            self.init = {"solve_ms": (time.perf_counter() - t) * 1e3, "status": str(result)}
            if result.ok:
                self.w = result.iterate

        def __call__(self, z, t, reference):
            U = self.ocp.split(self.w)[1]  # the plan of t = 0: never shifted
            k = min(int(round(t / self.ocp.dt)), len(U) - 1)
            return self.ocp.safety.safe_input(z, float(U[k, 0])), StepInfo(
                "ok", 0.0, False, float("nan"), float("nan")
            )

    n = int(round(duration / sc.mpc.control_dt))
    ocp = HeadingOCP(sc, sc.mpc.updated({"horizon": n, "cost.track_from_s": track_from}))
    ctrl = WholeRunOptimum(ocp, NLPSolver(ocp, "ipopt", max_iter=3000))
    r = run_closed_loop(sc, reference, duration=duration, progress=False, controller=ctrl)
    return r.summary, ctrl.init["status"], ctrl.init["solve_ms"] / 1e3


def bench_whole_run(duration=6.0, reference="step:+10"):
    sc = _scenario()
    n = int(round(duration / sc.mpc.control_dt))
    g = GOALS_RMS.get(reference)
    print(
        f"-- {reference}, the whole {duration:g} s optimised at once (N = {n}, IPOPT, perfect "
        "model and future), inputs applied open loop to the cascade plant:"
    )
    out = {}
    # the controller's cost (heading error from t = 0), and the metric itself (from t = 2 s):
    # the second is the best any controller can reach on "RMS after 2 s" (up to local optima)
    for label, track_from in (("controller's cost", 0.0), ("cost = the metric", 2.0)):
        r, status, wall = whole_run_optimum(sc, reference, duration, track_from)
        out[label] = r
        print(
            f"  {label:<18} RMS after 2 s {r['rms_heading_error_after_2s_deg']:.2f} deg (goal <= "
            f"{g} deg), min N {r['min_normal_force_N']:.2f} N, samples below N_min "
            f"{r['constraint_violations']['normal_force_below_n_min']} (IPOPT "
            f"{status}, {wall:.0f} s)"
        )
    return out


GOAL_OPTIMUM_RATIO = 1.2


def bench_envelope(duration=6.0):
    """Under issue 15's realistic envelope (the defaults: b in [0.10, 0.30] m of P/4 = 0.4 m,
    |db| <= 0.5 m/s, |ddb| <= 5 m/s^2), on the cascade plant: the RTI closed loop beside the
    whole-run optimum of the metric for hold, step:+10 and step:-10, and their ratio (issue 15's
    goal: <= 1.2)."""
    from cobra_casadi.control import goal_task
    from cobra_casadi.experiments import run_closed_loop

    sc = goal_task(_scenario())
    lo, hi = sc.mpc.band(sc.ring.perimeter)
    print(
        f"-- realistic envelope (b in [{lo:.2f}, {hi:.2f}] m, |db| <= {sc.mpc.limits.db_max} m/s), "
        f"cascade plant, {duration:g} s, RMS after 2 s: closed loop vs whole-run optimum"
    )
    out = {}
    for reference in ("hold", "step:+10", "step:-10"):
        run = run_closed_loop(sc, reference, duration=duration, progress=False, uncontrolled=False)
        loop = run.summary
        cold, _, _ = whole_run_optimum(sc, reference, duration, 2.0)
        best, status, wall = whole_run_optimum(sc, reference, duration, 2.0, run.steps["u"])
        # both are local optima: the better one bounds the loop
        a = loop["rms_heading_error_after_2s_deg"]
        b = min(best["rms_heading_error_after_2s_deg"], cold["rms_heading_error_after_2s_deg"])
        out[reference] = (a, b)
        print(
            f"  {reference:<9} closed loop {a:6.2f} deg, optimum {b:6.2f} deg (IPOPT {status} "
            f"from the loop's inputs {best['rms_heading_error_after_2s_deg']:.2f} deg, "
            f"{wall:.0f} s; from a rollout {cold['rms_heading_error_after_2s_deg']:.2f} deg): "
            f"ratio {a / b:.2f} (goal <= "
            f"{GOAL_OPTIMUM_RATIO}: {'met' if a <= GOAL_OPTIMUM_RATIO * b else 'NOT met'}); "
            f"closed-loop min N {loop['min_normal_force_N']:.1f} N"
        )
    return out


GOAL_RING_RATIO, GOAL_RING_MEDIAN_MS, GOAL_RING_P99_MS = 1.5, 5.0, 15.0


def bench_ring(
    duration=6.0,
    engine="twin",
    references=("hold", "step:+10", "step:-10"),
    predictions=("ring", "patch"),
):
    """Issue 15 on the converged discrete ring (``engine``, the paper's contact law), with each
    of ``predictions`` (the fitted ring model, the derived patch model; issue 39): per reference
    the closed loop, the uncontrolled ring and the cascade plant's closed loop, the goal RMS <=
    1.5 x cascade, contact (min 10 ms-mean N, lift-off samples, |tilt|), and the solve time
    (one BLAS thread) against 5 ms median / 15 ms p99."""
    from cobra_casadi.control import goal_task
    from cobra_casadi.experiments import run_closed_loop
    from cobra_casadi.experiments.robustness import fell

    sc = goal_task(_scenario()).with_engine(engine)
    print(
        f"-- converged ring ({engine}), {duration:g} s, RMS after 2 s: NMPC on the ring model, "
        "the uncontrolled ring, the cascade plant's closed loop"
    )
    out, cascades = {}, {}  # the cascade plant's loop once per reference, beside every prediction
    for reference, prediction in itertools.product(references, predictions):
        settings = sc.mpc.updated({"prediction": prediction})
        ring = run_closed_loop(
            sc, reference, "discrete", settings, duration=duration, progress=False
        )
        if reference not in cascades:
            cascades[reference] = run_closed_loop(
                sc, reference, duration=duration, progress=False, uncontrolled=False
            ).summary
        r, c = ring.summary, cascades[reference]
        a, b = r["rms_heading_error_after_2s_deg"], c["rms_heading_error_after_2s_deg"]
        free = r["uncontrolled"]["rms_heading_error_after_2s_deg"]
        sm = r["solve_ms"]
        lift = r["constraint_violations"].get("lift_off_samples", 0)
        sustained = r["sustained_lift_off_s"]
        contact_ok = r["min_normal_force_N"] >= r["n_min_N"] and sustained is None
        down = fell(r)
        out[reference, prediction] = (a, b, free, sm["median"], sm["p99"])

        def verdict(ok):
            return "met" if ok else "NOT met"

        print(
            f"  {reference:<9} {prediction:<6} {a:6.2f} deg (uncontrolled {free:6.2f}), "
            f"cascade {b:6.2f}: "
            f"ratio {a / b:.2f} (goal <= {GOAL_RING_RATIO}: {verdict(a <= GOAL_RING_RATIO * b)})"
        )
        print(
            f"            min N {r['min_normal_force_N']:.1f} N vs N_min {r['n_min_N']:.2f} N, "
            f"samples with lift-off {lift}, contact lost >= 5 ms at "
            f"{'never' if sustained is None else f'{sustained:.3f} s'} "
            f"(contact {verdict(contact_ok)}), max |tilt| "
            f"{r['max_abs_tilt_deg']:.1f} deg (no fall: {verdict(not down)})"
        )
        print(
            f"            solve median {sm['median']:.2f} ms (goal <= {GOAL_RING_MEDIAN_MS:g}: "
            f"{verdict(sm['median'] <= GOAL_RING_MEDIAN_MS)}), p99 {sm['p99']:.2f} ms (goal <= "
            f"{GOAL_RING_P99_MS:g}: {verdict(sm['p99'] <= GOAL_RING_P99_MS)})"
        )
        if r["patch_refresh"] is not None:  # the patch prediction: its preparation phase
            pm = r["prepare_ms"]
            print(
                f"            prepare (after the input) median {pm['median']:.2f} ms, p99 "
                f"{pm['p99']:.2f} ms; solve + prepare p99 {sm['p99'] + pm['p99']:.1f} ms of the "
                f"{1e3 * r['control_dt_s']:.0f} ms step"
            )
    return out


def _couple_by_differences(pc, Z, U, params):
    """The baseline the implicit-function Jacobian replaced: J by forward differences of the
    compiled patch_outputs, 9 evaluations per stage in one batched call."""
    from cobra_casadi.control.couple import NXI
    from cobra_casadi.control.model import X_OF_Z

    steps = np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-5, 1e-7, 1e-6, 1e-5])
    n = len(Z)
    xi = np.vstack([Z.T, U[:, :1].T])
    cols = np.repeat(xi[:, None, :], NXI + 1, axis=1)
    cols[np.arange(NXI), np.arange(1, NXI + 1), :] += steps[:, None]
    cols = cols.reshape(NXI, -1)
    x = np.zeros((8, cols.shape[1]))
    x[list(X_OF_Z)] = cols[:5]
    out = np.array(pc.model.mapped(pc.name, n * (NXI + 1))(x, cols[5:8], params, pc.discrete))
    c = out[pc.rows].reshape(3, NXI + 1, n)
    return (c[:, 1:, :] - c[:, :1, :]) / steps[None, :, None]  # 3 × 8 × n


def bench_couple(stages=(8, 60), repeat=50):
    """Issue 39: the patch prediction's couple linearisation per control step, the implicit
    function theorem's two compiled calls per stage against forward differences of
    patch_outputs (the baseline it replaced), on the stages of a rollout from the paper's
    start; and the largest difference between the two Jacobians."""
    from cobra_casadi.control import HeadingOCP, MPCSettings, z_from_x
    from cobra_casadi.control.couple import NXI

    sc = _scenario()
    ocp = HeadingOCP(sc, MPCSettings().updated({"prediction": "patch", "solver.compile": False}))
    Z, U = ocp.split(ocp.initial_guess(z_from_x(sc.initial_state(), sc.input.b0, 0.0)))
    params = np.asarray(ocp.params, dtype=float)
    print("-- the patch couple's linearisation (one call per step, batched over the stages)")
    for n in stages:
        mid, u = (Z[:n] + Z[1 : n + 1]) / 2, U[:n]
        timings = {}
        for name, fn in (
            ("implicit function", lambda: ocp.couple.linearise(mid, u, params)),
            ("forward differences", lambda: _couple_by_differences(ocp.couple, mid, u, params)),
        ):
            fn()
            t = time.perf_counter()
            for _ in range(repeat):
                fn()
            timings[name] = (time.perf_counter() - t) / repeat * 1e3
        J = ocp.couple.linearise(mid, u, params)[:, 3:].reshape(n, NXI, 3).transpose(2, 1, 0)
        J_fd = _couple_by_differences(ocp.couple, mid, u, params)
        diff = float(np.abs(J - J_fd).max() / np.abs(J_fd).max())
        a, b = timings["implicit function"], timings["forward differences"]
        print(
            f"  {n:3d} stages: implicit function {a:.2f} ms ({1e3 * a / n:.0f} us per stage), "
            f"forward differences {b:.2f} ms: {b / a:.1f}x; Jacobians within {diff:.1e} of "
            "their size"
        )


#: Issue 39's grounds that no shipped file was fitted on: (name, scenario updates)
GROUNDS = (
    ("stiffer (k 1e5 N/m)", {"discrete.contact_stiffness": 1e5}),
    ("less damped (c 200 N s/m)", {"discrete.contact_damping": 200.0}),
    ("more slippery (mu 1)", {"discrete.friction": 1.0, "mpc.limits.friction_mu": 1.0}),
)
GOAL_GROUND_HOLD_DEG, GOAL_GROUND_STEP_DEG = 0.3, 1.0


def bench_grounds(duration=6.0, engine="twin", predictions=("patch", "ring"), grounds=GROUNDS):
    """Issue 39 on grounds no file was fitted on (the twin): hold and step:-10 with the derived
    patch prediction beside the fitted ring model (identified on the paper's ground), against
    hold <= 0.3 deg, step:-10 <= 1.0 deg, no fall, no lift-off and the 10 ms-mean N >= N_min."""
    from cobra_casadi.control import goal_task
    from cobra_casadi.experiments import run_closed_loop
    from cobra_casadi.experiments.robustness import fell

    print(f"-- grounds no file was fitted on ({engine}), {duration:g} s, RMS after 2 s")
    out = {}
    for (name, updates), reference in itertools.product(grounds, ("hold", "step:-10")):
        goal = GOAL_GROUND_HOLD_DEG if reference == "hold" else GOAL_GROUND_STEP_DEG
        sc = goal_task(_scenario().with_updates(updates)).with_engine(engine)
        row, free = [], None
        for prediction in predictions:
            settings = sc.mpc.updated({"prediction": prediction})
            r = run_closed_loop(
                sc,
                reference,
                "discrete",
                settings,
                duration=duration,
                progress=False,
                uncontrolled=free is None,
            ).summary
            if free is None:
                free = r["uncontrolled"]["rms_heading_error_after_2s_deg"]
            a = r["rms_heading_error_after_2s_deg"]
            contact = (
                r["min_normal_force_N"] >= r["n_min_N"]
                and r["sustained_lift_off_s"] is None
                and not fell(r)
            )
            out[name, reference, prediction] = a
            row.append(
                f"{prediction} {a:5.2f} deg ({'met' if a <= goal else 'NOT met'}; contact "
                f"{'met' if contact else 'NOT met'}, min N {r['min_normal_force_N']:.1f} N)"
            )
        print(f"  {name:<26} {reference:<9} goal <= {goal:g} deg, uncontrolled {free:5.2f}:")
        print("            " + "; ".join(row))
    return out


def run(quick: bool = False) -> None:
    print("== bench_mpc: heading NMPC (issue 5) ==")
    bench_tracking(duration=2.0 if quick else 6.0)
    bench_do_mpc(duration=1.0 if quick else 3.0)
    bench_reachability((1.0,) if quick else (1.0, 2.0, 4.0))
    if not quick:
        bench_whole_run()
        bench_envelope()
        bench_couple()
        bench_ring()
        bench_grounds()


if __name__ == "__main__":
    run(quick="--quick" in sys.argv[1:])
