"""The heading OCP and its solvers (control/ocp, controller, solvers): the dynamics equal the
generated Functions, the path rows, the safety filter, the QP and the compiled code."""

import math

import numpy as np
import pytest
from paper import FAST, SHORT

from cobra_casadi.control import (
    Controller,
    HeadingOCP,
    MPCSettings,
    SolveResult,
    SolverStatus,
    parse_reference,
    z_from_x,
)
from cobra_casadi.experiments import run_closed_loop


def _random_points(ocp, rng, n=20):
    lo, hi = ocp.band
    for _ in range(n):
        x = np.array(
            [
                math.pi / 2 + rng.uniform(-0.5, 0.5),
                math.pi + rng.uniform(-1, 1),
                0.0,
                rng.uniform(-2, 2),
                rng.uniform(-1, 1),
                rng.uniform(2, 40),
                0.0,
                0.0,
            ]
        )
        b, db, ddb = rng.uniform(lo, hi), rng.uniform(-1, 1), rng.uniform(-30, 30)
        yield x, b, db, ddb


@pytest.mark.parametrize("mass_model", ["arc", "angle"])
def test_ocp_dynamics_equal_generated_functions(model, scenario, rng, mass_model):
    params = scenario.params()
    exact = HeadingOCP(
        scenario,
        MPCSettings().updated({"model.posture": "exact", "model.mass_model": mass_model, **FAST}),
    )
    fit = HeadingOCP(
        scenario,
        MPCSettings().updated({"model.posture": "fit", "model.mass_model": mass_model, **FAST}),
    )
    rhs = model.function(f"cascade_rhs_{mass_model}")
    outs = model.function(f"cascade_outputs_{mass_model}")
    cols = model.output_columns
    for x, b, db, ddb in _random_points(exact, rng):
        ref = np.array(rhs(x, [b, db], params)).ravel()
        want = np.concatenate([ref[[0, 1, 3, 4, 5]], [db, ddb]])
        z = z_from_x(x, b, db)
        for ocp, tol in ((exact, 1e-12), (fit, 1e-5)):
            got = np.array(ocp.rhs(z, [ddb, 0.0])).ravel()
            assert np.allclose(got, want, rtol=tol, atol=tol * np.abs(want).max()), (
                ocp.settings.model.posture,
                got,
                want,
            )
        o = np.array(outs(x, [b, db, ddb], params)).ravel()
        heading, tilt, normal, ft2 = np.array(exact.outputs(z, [ddb, 0.0])).ravel()
        assert heading == pytest.approx(o[cols.index("heading")], abs=1e-12)
        assert tilt == pytest.approx(o[cols.index("tilt")], abs=1e-12)
        assert normal == pytest.approx(o[cols.index("normal_force")], rel=1e-10, abs=1e-9)
        assert ft2 == pytest.approx(
            o[cols.index("friction_x")] ** 2 + o[cols.index("friction_y")] ** 2, rel=1e-9, abs=1e-9
        )
    assert fit.fit.error["inertia_rel"] <= fit.settings.model.posture_fit_tol


def test_rk4_step_matches_cvodes(model, scenario):
    """The prediction model's RK4 step against CVODES on the generated right-hand side."""
    import casadi as ca

    ocp = HeadingOCP(scenario, MPCSettings().updated({"model.posture": "exact", **FAST}))
    x0 = scenario.initial_state()
    rhs = model.function(f"cascade_rhs_{scenario.ring.mass_model}")
    X = ca.MX.sym("X", 10)
    ode = ca.vertcat(rhs(X[:8], X[8:], ca.DM(scenario.params())), X[9], 2.0)
    F = ca.integrator(
        "F", "cvodes", {"x": X, "ode": ode}, 0, ocp.dt, {"reltol": 1e-11, "abstol": 1e-12}
    )
    xf = np.array(F(x0=np.concatenate([x0, [0.15, 0.1]]))["xf"]).ravel()
    z1 = np.array(ocp.step(z_from_x(x0, 0.15, 0.1), [2.0, 0.0])).ravel()
    assert np.allclose(z1, z_from_x(xf[:8], xf[8], xf[9]), atol=1e-6)


def test_normal_force_row_between_nodes_matches_cvodes(model, scenario):
    """The OCP's N ≥ N_min row at the interval's middle (path_checks = 2) is the generated
    contact force at the state CVODES reaches at dt/2 under the same b̈: an intersample bound,
    not a copy of the node's."""
    import casadi as ca

    s = MPCSettings().updated({"model.posture": "exact", "limits.path_checks": 2, **FAST})
    ocp = HeadingOCP(scenario, s)
    mass, _, gravity, _ = ocp.params
    x0, b0, db0, ddb = scenario.initial_state(), 0.25, 0.4, 5.0
    x0[0], x0[3], x0[5] = math.pi / 2 + 0.3, 2.0, 15.0  # tilted, wobbling: N changes within dt
    rhs = model.function(f"cascade_rhs_{scenario.ring.mass_model}")
    outs = model.function(f"cascade_outputs_{scenario.ring.mass_model}")
    X = ca.MX.sym("X", 10)
    ode = ca.vertcat(rhs(X[:8], X[8:], ca.DM(scenario.params())), X[9], ddb)
    F = ca.integrator(
        "F", "cvodes", {"x": X, "ode": ode}, 0, ocp.dt / 2, {"reltol": 1e-11, "abstol": 1e-12}
    )
    xm = np.array(F(x0=np.concatenate([x0, [b0, db0]]))["xf"]).ravel()
    n_mid = np.array(outs(xm[:8], [xm[8], xm[9], ddb], scenario.params())).ravel()[
        model.output_columns.index("normal_force")
    ]
    n_node = np.array(outs(x0, [b0, db0, ddb], scenario.params())).ravel()[
        model.output_columns.index("normal_force")
    ]
    rows = np.array(ocp.path(z_from_x(x0, b0, db0), [ddb, 0.0])).ravel()
    assert rows[0] * mass * gravity + ocp.n_min_ocp == pytest.approx(n_node, rel=1e-9)
    assert rows[1] * mass * gravity + ocp.n_min_ocp == pytest.approx(n_mid, rel=1e-4)
    assert abs(n_mid - n_node) > 1.0  # the two points differ: the row is not the node's again


def test_shape_safety_is_exact_and_matches_the_ocp_rows(scenario, rng):
    """An input whose b(t) peaks above the band between two nodes is braked just enough (the
    exact quadratic b(t), and full braking still possible at the interval's end); an input
    that passes is returned unchanged.  The OCP's shape rows (Bézier middle point b + ḃ dt/2
    and the braking reach) flag that state, and wherever they hold with both nodes in the
    band, b(t) stays in the band over the whole interval."""
    ocp = HeadingOCP(scenario, MPCSettings().updated(FAST))
    lo, hi = ocp.band
    dt, amax = ocp.dt, ocp.settings.limits.ddb_max
    z = z_from_x(scenario.initial_state(), hi - 0.002, 0.1)
    gentle = -0.5  # b would rise 2.4 mm above b_hi within the interval
    u = ocp.safety.shape_safe(z, gentle)
    assert u < gentle - 1.0
    tau = np.linspace(0, dt, 2001)
    b_t = z[5] + z[6] * tau + 0.5 * u * tau**2
    assert b_t.max() <= hi + 1e-9
    b_end, db_end = b_t[-1], z[6] + u * dt
    assert b_end + max(db_end, 0) ** 2 / (2 * amax) <= hi + 1e-9
    assert ocp.safety.shape_safe(z, u - 0.5) == u - 0.5  # passes: unchanged
    rows_gentle = np.array(ocp.path(z, [gentle, 0.0])).ravel()
    assert rows_gentle[-4:].min() < -1e-3  # the OCP sees the violation
    # a state whose braking reach is already outside the band: the least violating input
    assert ocp.safety.shape_safe(z_from_x(scenario.initial_state(), hi, 1.0), 0.0) == -amax
    # sufficiency of the rows: 2000 random (b, ḃ, b̈) near the band's edges
    checked = 0
    for _ in range(2000):
        b, db, ddb = rng.uniform(lo, hi), rng.uniform(-1, 1), rng.uniform(-amax, amax)
        z = z_from_x(scenario.initial_state(), b, db)
        rows = np.array(ocp.path(z, [ddb, 0.0])).ravel()[-4:]
        b_t = b + db * tau + 0.5 * ddb * tau**2
        if rows.min() >= 0 and lo <= b_t[-1] <= hi:
            checked += 1
            assert lo - 1e-12 <= b_t.min() and b_t.max() <= hi + 1e-12
            # and the filter passes it unchanged where the next node's rows and |ḃ| bound hold too
            z_next = z_from_x(scenario.initial_state(), b_t[-1], db + ddb * dt)
            if (
                abs(z_next[6]) <= ocp.settings.limits.db_max
                and np.array(ocp.path(z_next, [0.0, 0.0])).ravel()[[-4, -2]].min() >= 0
            ):
                assert ocp.safety.shape_excess(z, [ddb])[0] <= 1e-9
    assert checked > 500


def test_the_shape_floor_keeps_the_pointed_ends_within_the_actuators(model, scenario):
    """shape_floor(φ̇) is the b at which an element's actuator pulls actuator_force_frac of
    [discrete] max_force to swing the ring's pointed end round, m_e (a³/b²) φ̇² (closed form,
    a from semi_axis_a); the band's bottom at the paper's spin, its top beyond all reach.  A
    b̈ that would take b below it is braked; without the limit the same b̈ passes."""
    ocp = HeadingOCP(scenario, MPCSettings().updated(FAST))
    cfg, lo, hi = scenario.discrete, *ocp.band
    element_mass = (scenario.ring.mass - cfg.hub_mass) / cfg.elements
    allowed = ocp.settings.limits.actuator_force_frac * cfg.max_force
    assert ocp.safety.shape_floor(2 * math.pi) == lo  # the paper's start: 2π rad/s
    for spin_rate in (50.0, 60.0, 90.0):
        b = ocp.safety.shape_floor(spin_rate)
        a = model.semi_axis_a(b, scenario.ring.perimeter)[0]
        assert lo < b < hi
        assert element_mass * a**3 / b**2 * spin_rate**2 == pytest.approx(allowed, rel=1e-4)
    assert ocp.safety.shape_floor(1e3) == hi
    floor = ocp.safety.shape_floor(60.0)  # 0.127 m
    z = z_from_x(scenario.initial_state(), floor + 0.006, -0.2)
    z[4] = 60.0
    u = ocp.safety.shape_safe(z, -1.0)  # b would end the interval 5 mm below the floor
    tau = np.linspace(0, ocp.dt, 2001)
    assert u > -1.0 and (z[5] + z[6] * tau + 0.5 * u * tau**2).min() >= floor - 1e-9
    off = HeadingOCP(scenario, MPCSettings().updated({"limits.actuator_force_frac": 0.0, **FAST}))
    assert off.safety.shape_floor(60.0) == lo and off.safety.shape_safe(z, -1.0) == -1.0


def test_jerk_bound_clips_the_applied_input_and_yields_to_the_band(scenario):
    """With the last applied b̈ given, the filter moves b̈ by at most jerk_max · dt (here 2 m/s²)
    toward the plan's; without it (the first interval) or with jerk_max = 0 the plan's b̈ passes.
    Where only braking past that bound keeps b in its band, the band wins."""
    ocp = HeadingOCP(scenario, MPCSettings().updated({"limits.jerk_max": 40.0, **FAST}))
    step = 40.0 * ocp.dt
    assert step == pytest.approx(2.0)
    z = z_from_x(scenario.initial_state(), scenario.input.b0, 0.0)  # b = 0.15 m at rest
    assert ocp.safety.safe_input(z, 5.0, last=0.0) == step
    assert ocp.safety.safe_input(z, -5.0, last=1.0) == 1.0 - step
    assert ocp.safety.safe_input(z, 1.5, last=0.0) == 1.5  # within the bound: unchanged
    assert ocp.safety.safe_input(z, 5.0) == 5.0
    off = HeadingOCP(scenario, MPCSettings().updated(FAST))
    assert off.safety.jerk_step == 0.0 and off.safety.safe_input(z, 5.0, last=0.0) == 5.0
    # b 2 cm below the band's top rising at 0.3 m/s: with b̈ = +3 (the bound from +5) full
    # braking from the interval's end would stop 19 mm past the top; b̈ = -1 m/s² keeps it in
    z_top = z_from_x(scenario.initial_state(), ocp.band[1] - 0.02, 0.3)
    u = ocp.safety.safe_input(z_top, 5.0, last=5.0)
    assert u == pytest.approx(-1.0, abs=0.01) and ocp.safety.shape_excess(z_top, [u])[0] <= 1e-9
    assert ocp.safety.shape_excess(z_top, [5.0 - step])[0] > 0.015


def test_controller_bounds_the_jerk_of_what_it_applies(scenario):
    """The Controller hands the filter the b̈ it applied last (0 before the first interval), on
    ok and on fallback steps: plans whose first b̈ swings between ±5 m/s² are applied at most
    2 m/s² apart (jerk_max 40 m/s³), the first 2 m/s² from 0."""
    s = MPCSettings().updated({"limits.jerk_max": 40.0, **SHORT})
    ctrl = Controller(HeadingOCP(scenario, s))
    real = ctrl.solver.solve
    calls = {"n": 0}

    def swinging(w, p):
        calls["n"] += 1
        if calls["n"] == 6:
            return SolveResult(w, SolverStatus.FAILED, "injected:nan")
        result = real(w, p)
        iterate = result.iterate.copy()
        # +5, -5, -5, +5, ...: the applied b̈ swings about 0, so ḃ stays inside its bound
        iterate[ctrl.ocp.iu[0, 0]] = 5.0 if calls["n"] % 4 in (0, 1) else -5.0
        return SolveResult(iterate, result.status, result.detail, result.info)

    ctrl.solver.solve = swinging
    res = run_closed_loop(
        scenario, "hold", settings=s, duration=0.5, progress=False, controller=ctrl
    )
    u, planned = np.asarray(res.steps["u"]), np.asarray(res.steps["planned_u"])
    assert res.summary["solver_failures"] == 1 and len(u) == 10
    assert list(planned[:5]) == [5.0, -5.0, -5.0, 5.0, 5.0]
    assert u[:5] == pytest.approx([2.0, 0.0, -2.0, 0.0, 2.0], abs=1e-12)
    assert np.abs(np.diff(u)).max() <= 2.0 + 1e-12  # the fallback step (the sixth) too


def test_force_filter_keeps_n_and_friction_over_the_interval(model, scenario):
    """A b̈ that drives N below N_min within the interval is replaced by the closest one that
    keeps N ≥ N_min and |F_t| ≤ μ N at every point, checked here independently with CVODES
    and the generated outputs on a 1 ms grid; one that passes is applied unchanged.  (At the
    default |b̈| ≤ 5 m/s² no input drops N below N_min from this state: the bound is widened.)"""
    import casadi as ca

    ocp = HeadingOCP(scenario, MPCSettings().updated({"limits.ddb_max": 30.0, **FAST}))
    x0, b0, db0 = scenario.initial_state(), scenario.input.b0, 0.0
    z = z_from_x(x0, b0, db0)
    rhs = model.function(f"cascade_rhs_{scenario.ring.mass_model}")
    outs = model.function(f"cascade_outputs_{scenario.ring.mass_model}")
    cols = model.output_columns
    X, U = ca.MX.sym("X", 10), ca.MX.sym("u")
    ode = ca.vertcat(rhs(X[:8], X[8:], ca.DM(scenario.params())), X[9], U)
    grid = list(np.linspace(0, ocp.dt, 51)[1:])
    F = ca.integrator(
        "F", "cvodes", {"x": X, "p": U, "ode": ode}, 0, grid, {"reltol": 1e-10, "abstol": 1e-12}
    )

    def plant_forces(u):
        xs = np.hstack(
            [
                np.concatenate([x0, [b0, db0]])[:, None],
                np.array(F(x0=np.concatenate([x0, [b0, db0]]), p=u)["xf"]),
            ]
        )
        o = np.array(
            [
                np.array(outs(xs[:8, j], [xs[8, j], xs[9, j], u], scenario.params())).ravel()
                for j in range(xs.shape[1])
            ]
        )
        return o[:, cols.index("normal_force")], o[:, cols.index("friction_ratio")]

    bad = -30.0
    n_bad, _ = plant_forces(bad)
    assert n_bad.min() < ocp.n_min - 10  # the plan's input would drop N far below N_min
    u = ocp.safety.safe_input(z, bad)
    normal, ratio = plant_forces(u)
    assert (
        normal.min() >= ocp.n_min - 1e-3 and ratio.max() <= ocp.settings.limits.friction_mu + 1e-6
    )
    assert (
        ocp.safety.force_margin(z, [u - 0.05]).min() < 0
    )  # the closest such input (toward the plan's)
    assert ocp.safety.safe_input(z, 5.0) == 5.0  # passes: unchanged


def test_reference_governor_clips_to_the_heading_window(scenario):
    """The OCP's reference stays within heading ± ref_window_deg; a reference inside the window
    is passed unchanged; 0 switches the governor off."""
    ocp = HeadingOCP(scenario, MPCSettings().updated(SHORT))
    ctl = Controller(ocp, "ipopt")
    z = z_from_x(scenario.initial_state(), scenario.input.b0, 0.0)
    heading = math.degrees(z[1] - math.pi)
    p = ctl.params(z, 0.0, parse_reference("step:+90@0.5"))
    refs = np.degrees(ocp.split_params(p)[1])
    assert ctl.governed and refs.max() == pytest.approx(heading + 20.0)
    assert ctl.ref_end == pytest.approx(
        math.radians(90.0)
    )  # unreachability is judged on the real one
    p = ctl.params(z, 0.0, parse_reference("step:+10@0.5"))
    assert not ctl.governed and np.degrees(ocp.split_params(p)[1]).max() == pytest.approx(10.0)
    off = Controller(
        HeadingOCP(scenario, MPCSettings().updated({"cost.ref_window_deg": 0.0, **SHORT})), "ipopt"
    )
    p = off.params(z, 0.0, parse_reference("step:+90@0.5"))
    refs = np.degrees(off.ocp.split_params(p)[1])
    assert not off.governed and refs.max() == pytest.approx(90.0)


def test_rollout_guess_stays_inside_the_state_boxes(scenario):
    """Inputs that tip the open-loop model over give a guess held at its last in-box state,
    never a tail of huge values (which once poisoned the QP data with NaN)."""
    ocp = HeadingOCP(scenario, MPCSettings().updated(FAST))
    z0 = z_from_x(scenario.initial_state(), 0.15, 0.0)
    u = np.zeros((ocp.N, 2))
    u[:, 0] = 30.0 * np.sign(np.sin(np.arange(ocp.N) * 0.7))  # bang-bang shape changes
    Z, _ = ocp.split(ocp.initial_guess(z0, u))
    assert np.all(np.isfinite(Z))
    assert np.all(Z >= ocp.z_lb - 1e-12) and np.all(Z <= ocp.z_ub + 1e-12)


@pytest.mark.parametrize("prediction", ["cascade", "ring"])
def test_rti_qp_is_the_gauss_newton_model_of_the_nlp(scenario, prediction):
    """The RTI's QP data (one Function, its subexpressions merged) against the NLP the IPOPT
    solver gets, differentiated by CasADi on its own, at a plan with gaps, off the measured
    state and tracking: constraint rows and bounds are the NLP's linearisation, and the
    Hessian and gradient are half the NLP objective's (its residuals are linear in w, so the
    Gauss-Newton Hessian is exact) but for the exact penalty's linear slack term, which the QP
    weighs as it stands (W·slack beside ½‖r‖²: twice the NLP's, W·slack beside ‖r‖²)."""
    import casadi as ca

    from cobra_casadi.control.model import NZ
    from cobra_casadi.control.solvers import RTISolver

    # track from 0.2 s: the first nodes of a plan made at 0 s do not count, the rest do
    s = MPCSettings().updated(
        {"solver.compile": False, "horizon": 8, "prediction": prediction, "cost.track_from_s": 0.2}
    )
    ocp = HeadingOCP(scenario, s)
    rti = RTISolver(ocp)
    rng = np.random.default_rng(3)
    z0 = z_from_x(scenario.initial_state(), 0.2, 0.1)
    w = ocp.initial_guess(z0) * (1 + 1e-3 * rng.standard_normal(ocp.nw))
    w[ocp.iu[3]] = [2.0, 0.05]  # an active slack: the linear penalty term counts
    p = ocp.params_vector(
        z0 * (1 + 1e-3), np.radians(np.linspace(-2, -5, ocp.N + 1)), ocp.counts(0.0)
    )
    H, g, A, lba, uba, lbx, ubx = (
        np.array(v.full()) for v in rti.qp_data(w, p, 0.0, 0.0, ocp.cost_sqrt_weights)
    )
    nlp, _, _, _ = ocp.nlp()
    x, pp = nlp["x"], nlp["p"]
    f = ca.Function("f", [x, pp], [ca.hessian(nlp["f"], x)[0], ca.gradient(nlp["f"], x)])
    G = ca.Function("G", [x, pp], [nlp["g"], ca.jacobian(nlp["g"], x)])
    hess, grad = (np.array(v.full()) for v in f(w, p))
    grad = grad.ravel()
    gv, Jg = (np.array(v.full()) for v in G(w, p))
    gv, Jg = gv.ravel()[NZ:], Jg[NZ:]  # z0 = z_init is a bound of the QP, not a row
    rows = NZ + ocp.n_path
    dyn = np.concatenate([np.arange(k * rows, k * rows + NZ) for k in range(ocp.N)])
    path = np.setdiff1d(np.arange(ocp.N * rows), dyn)
    assert np.allclose(A[dyn], -Jg[dyn], rtol=1e-12, atol=1e-12)
    assert np.allclose(A[path], Jg[path], rtol=1e-12, atol=1e-12)
    assert np.allclose(lba.ravel()[dyn], gv[dyn], atol=1e-12)
    assert np.array_equal(lba.ravel()[dyn], uba.ravel()[dyn])
    assert np.allclose(lba.ravel()[path], -gv[path], atol=1e-12)
    assert np.all(np.isinf(uba.ravel()[path]))
    assert np.max(np.abs(gv[dyn])) > 1e-4  # the plan has gaps: lba is not trivially zero
    # no damping asked: the 1e-9 floor on the diagonal but for b̈'s (the damping itself)
    floor = np.full(ocp.nw, 1e-9)
    floor[ocp.iu[:, 0]] = 0.0
    assert np.allclose(H - np.diag(floor), 0.5 * hess, rtol=1e-12, atol=1e-12)
    assert np.array_equal(
        np.diag(rti.qp_data(w, p, 0.3, 0.0, ocp.cost_sqrt_weights)[0].full())[ocp.iu[:, 0]],
        np.diag(H)[ocp.iu[:, 0]] + 0.3,
    )
    penalty = np.zeros(ocp.nw)
    for k in range(ocp.N):
        penalty[ocp.iu[k]] = ocp.cost_linear
    assert np.allclose(g.ravel(), 0.5 * grad + 0.5 * penalty, rtol=1e-12, atol=1e-12)
    assert abs(grad[ocp.iu[3][1]]) > 1.0 and np.max(np.abs(grad[ocp.iz[:, 1]])) > 1e-3
    counts = ocp.counts(0.0)
    assert 0 < counts.sum() < ocp.N + 1  # both kinds of node in the plan
    assert np.all(grad[ocp.iz[counts == 0, 1]] == 0.0)  # heading errors that do not count
    # the state damping on θ, ψ, θ̇, ψ̇, φ̇ of every node
    damped = np.diag(rti.qp_data(w, p, 0.0, 0.2, ocp.cost_sqrt_weights)[0].full()) - np.diag(H)
    assert np.allclose(damped[ocp.iz[:, :5]], 0.2) and np.allclose(damped[ocp.iz[:, 5:]], 0.0)
    # the RTI step takes the settings' state damping (unset: the prediction model's default),
    # not another value
    own, other = 0.05, 0.4
    default = MPCSettings().resolved(prediction).solver.rti.state_damping
    assert s.resolved().solver.rti.state_damping == default > 0
    damped_rti = RTISolver(
        HeadingOCP(
            scenario,
            s.updated({"solver.rti.state_damping": own, "solver.rti.spin_step_max": 0.0}),
        )
    )
    w_next, status, _ = damped_rti.iterate(w, p)
    assert status == "ok"

    def qp_step(state_damping):
        Hd, gd, Ad, lbad, ubad, lbxd, ubxd = damped_rti.qp_data(
            w, p, s.solver.rti.damping, state_damping, damped_rti.ocp.cost_sqrt_weights
        )
        sol = damped_rti.qp(h=Hd, g=gd, a=Ad, lba=lbad, uba=ubad, lbx=lbxd, ubx=ubxd)
        return np.asarray(w) + np.array(sol["x"]).ravel()

    assert np.array_equal(w_next, qp_step(own))
    assert np.max(np.abs(qp_step(other) - w_next)) > 1e-6
    # the adaptive trust region: the trial QP's step (solver.rti.trial_damping) when no node's
    # spin moves by more than solver.rti.spin_step_max, else the step above
    own_trial, other_trial = 1e-3, 0.02
    tiny, huge = 1e-12, 1e6

    def trial_settings(spin_max):
        return damped_rti.ocp.settings.updated(
            {"solver.rti.trial_damping": own_trial, "solver.rti.spin_step_max": spin_max}
        )

    heavy = damped_rti.ocp.settings
    damped_rti.ocp.settings = trial_settings(tiny)  # the bound rejects the trial
    assert np.array_equal(damped_rti.iterate(w, p)[0], qp_step(own))
    damped_rti.ocp.settings = trial_settings(huge)  # the bound takes it
    w_trial, status, _ = damped_rti.iterate(w, p)
    assert status == "ok" and np.array_equal(w_trial, qp_step(own_trial))
    assert np.max(np.abs(qp_step(other_trial) - w_trial)) > 1e-6
    assert np.max(np.abs(w_trial - w_next)) > 1e-6
    spin = (w_trial - w)[ocp.iz[: ocp.N, 4]]
    assert np.max(np.abs(spin)) > 1e-6  # the tiny bound had something to reject
    # a rejected trial makes the next solver.rti.trial_skip solves (2) take the heavy QP
    # alone, even where the trial would now be taken; then it is tried again
    own_skip = 2

    def skip_settings(spin_max):
        return trial_settings(spin_max).updated({"solver.rti.trial_skip": own_skip})

    damped_rti.ocp.settings = skip_settings(tiny)
    damped_rti.reset()
    assert np.array_equal(damped_rti.solve(w, p).iterate, qp_step(own))
    assert damped_rti.trial_rejected and damped_rti.trial_skip_left == own_skip
    damped_rti.ocp.settings = skip_settings(huge)
    for left in range(own_skip - 1, -1, -1):
        assert np.array_equal(damped_rti.solve(w, p).iterate, qp_step(own))
        assert not damped_rti.trial_rejected and damped_rti.trial_skip_left == left
    assert np.array_equal(damped_rti.solve(w, p).iterate, qp_step(own_trial))
    damped_rti.trial_skip_left = 3
    damped_rti.reset()  # a run starts: the trial is tried at once
    assert damped_rti.trial_skip_left == 0
    damped_rti.ocp.settings = heavy
    assert np.array_equal(lbx.ravel()[:NZ], p[:NZ] - w[:NZ])
    assert np.array_equal(ubx.ravel()[:NZ], p[:NZ] - w[:NZ])
    assert np.array_equal(lbx.ravel()[NZ:], ocp.lbw[NZ:] - w[NZ:])
    assert np.array_equal(ubx.ravel()[NZ:], ocp.ubw[NZ:] - w[NZ:])


def test_the_warm_start_nlp_is_built_once_per_ocp_and_starts_cold(scenario):
    """Two controllers on one OCP (the robustness table's, the identification's closed loops):
    the second reuses the first's IPOPT (10-30 s to build on the ring model), and, its warm
    start its own, converges from the same rollout to the same plan in as many iterations."""
    from cobra_casadi.control.settings import INIT_MAX_ITER
    from cobra_casadi.control.solvers import _NLP_SOLVERS, NLPSolver

    ocp = HeadingOCP(scenario, MPCSettings().updated({"solver.compile": False, "horizon": 20}))
    z0 = z_from_x(scenario.initial_state(), 0.15, 0.0)
    first, second = Controller(ocp), Controller(ocp)
    first.reset(z0, reference=parse_reference("step:-10"))
    assert list(_NLP_SOLVERS[ocp]) == [("ipopt", INIT_MAX_ITER)]
    built = _NLP_SOLVERS[ocp]["ipopt", INIT_MAX_ITER][0]
    second.reset(z0, reference=parse_reference("step:-10"))
    assert list(_NLP_SOLVERS[ocp]) == [("ipopt", INIT_MAX_ITER)]
    assert _NLP_SOLVERS[ocp]["ipopt", INIT_MAX_ITER][0] is built
    assert first.init["iterations"] == second.init["iterations"] > 1
    assert np.array_equal(first.w, second.w)
    third = NLPSolver(ocp, "ipopt", max_iter=INIT_MAX_ITER)
    assert third.solver is built and third.lam_g is None and third.lam_x is None
    with pytest.raises(ValueError, match="valid: rti, ipopt, fatrop"):
        NLPSolver(ocp, "snopt")


@pytest.mark.compiler
def test_the_compiled_rti_qp_is_the_virtual_machine_s(scenario):
    """The RTI's QP data as the controller runs it by default (C, -O3 -march=native, cached)
    against the same Function in CasADi's virtual machine, at a perturbed plan (N = 8, the ring
    model: its correction's terms too): every matrix to 1e-12 of its scale (the stage's merged
    subexpressions compile to the same arithmetic up to rounding)."""
    from cobra_casadi.control.solvers import RTISolver

    s = MPCSettings().updated({"solver.compile": False, "horizon": 8, "prediction": "ring"})
    vm = RTISolver(HeadingOCP(scenario, s))
    c = RTISolver(HeadingOCP(scenario, s.updated({"solver.compile": True})))
    assert c.compiled and not vm.compiled
    rng = np.random.default_rng(4)
    z0 = z_from_x(scenario.initial_state(), 0.2, 0.1)
    w = vm.ocp.initial_guess(z0) * (1 + 1e-3 * rng.standard_normal(vm.ocp.nw))
    p = vm.ocp.params_vector(z0, np.radians(np.linspace(-2, -5, vm.ocp.N + 1)))
    sw = vm.ocp.cost_sqrt_weights
    for a, b in zip(vm.qp_data(w, p, 0.0, 0.0, sw), c.qp_data(w, p, 0.0, 0.0, sw)):
        a, b = np.array(a.full()), np.array(b.full())
        scale = max(1.0, float(np.nanmax(np.abs(np.where(np.isfinite(a), a, 0.0)))))
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale)


@pytest.mark.compiler
def test_a_retuned_weight_compiles_nothing(scenario, monkeypatch):
    """The compiled QP data take the cost's √weights as an input, not as constants of their C:
    an OCP with another w_db and w_terminal loads the library built for the first (gcc is not
    called), and its QP data are the virtual machine's for the new weights (the Gauss-Newton
    Hessian's ḃ entry of every stage moves by the change of w_db)."""
    from cobra_casadi.control import compile as compile_mod
    from cobra_casadi.control.solvers import RTISolver

    s = MPCSettings().updated({"horizon": 8, "prediction": "cascade"})
    first = RTISolver(HeadingOCP(scenario, s))
    assert first.compiled
    built = []
    original = compile_mod.compile_library

    def counted(*args, **kwargs):
        built.append(args)
        return original(*args, **kwargs)

    monkeypatch.setattr(compile_mod, "compile_library", counted)
    cost = first.ocp.settings.cost
    changed = {"cost.w_db": 10 * cost.w_db, "cost.w_terminal": 3 * cost.w_terminal + 1.0}
    retuned = RTISolver(HeadingOCP(scenario, s.updated(changed)))
    assert retuned.compiled and built == []
    vm = RTISolver(HeadingOCP(scenario, s.updated({**changed, "solver.compile": False})))
    ocp = vm.ocp
    z0 = z_from_x(scenario.initial_state(), 0.2, 0.1)
    w = ocp.initial_guess(z0) * (1 + 1e-3 * np.random.default_rng(5).standard_normal(ocp.nw))
    p = ocp.params_vector(z0, np.radians(np.linspace(-2, -5, ocp.N + 1)))
    new = retuned.qp_data(w, p, 0.0, 0.0, retuned.ocp.cost_sqrt_weights)
    for a, b in zip(vm.qp_data(w, p, 0.0, 0.0, ocp.cost_sqrt_weights), new):
        a, b = np.array(a.full()), np.array(b.full())
        scale = max(1.0, float(np.nanmax(np.abs(np.where(np.isfinite(a), a, 0.0)))))
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale)
    old = first.qp_data(w, p, 0.0, 0.0, first.ocp.cost_sqrt_weights)
    moved = np.diag(np.array(new[0].full()) - np.array(old[0].full()))
    np.testing.assert_allclose(moved[ocp.iz[: ocp.N, 6]], 9 * cost.w_db, rtol=1e-9)
    assert np.max(np.abs(np.delete(moved, ocp.iz[: ocp.N, 6]))) > 0  # and the terminal's


@pytest.mark.compiler
def test_compiled_functions_are_cached(tmp_path):
    import casadi as ca

    from cobra_casadi.control.compile import compile_function

    x = ca.SX.sym("x", 2)
    f = ca.Function("cobra_test_f", [x], [ca.sin(x[0]) * x[1]])
    g = compile_function(f, tmp_path)
    assert g is not f and float(g([0.5, 2.0])) == pytest.approx(math.sin(0.5) * 2.0)
    libs = list(tmp_path.glob("cobra_test_f_*.so"))
    assert len(libs) == 1
    stamp = libs[0].stat().st_mtime_ns
    compile_function(f, tmp_path)
    assert libs[0].stat().st_mtime_ns == stamp  # reused, not rebuilt
