"""The "patch" prediction (cobra_casadi.control.couple): the derived patch couple linearised along
the plan, and the OCP's model that it drives, against the generated patch model."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from cobra_build import REPO
from cobra_casadi.control import HeadingOCP, MPCSettings, z_from_x
from cobra_casadi.control.couple import NL, NXI, PatchCouple, affine_couple, xi_of
from cobra_casadi.control.model import X_OF_Z, full_x
from cobra_casadi.model import load_model
from cobra_casadi.scenario import Scenario, shape_signal

#: (z = [θ, ψ, θ̇, ψ̇, φ̇, b, ḃ], b̈): the paper's start, a leaning fast ring raising b, a slow
#: one lowering it near the band's bottom, one turning hard with the shape at rest
STATES = [
    ([math.pi / 2, math.pi, 0.0, 0.5236, 6.283, 0.15, 0.0], 0.0),
    ([math.pi / 2 + 0.2, math.pi + 0.3, 0.4, -0.3, 14.0, 0.22, 0.3], 3.0),
    ([math.pi / 2 - 0.1, math.pi - 0.2, -0.2, 0.8, 4.0, 0.11, -0.2], -4.0),
    ([math.pi / 2 + 0.05, math.pi, 0.0, 1.5, 9.0, 0.2, 0.0], 0.0),
]
#: the paper's ground and a stiffer, more slippery, less damped one
GROUNDS = [
    {},
    {
        "discrete.contact_stiffness": 1e5,
        "discrete.contact_damping": 300.0,
        "discrete.friction": 1.0,
    },
]


def scenario(**updates) -> Scenario:
    sc = Scenario.from_toml(REPO / "scenarios" / "paper_no_input.toml")
    return sc.with_updates({"discrete.engine": "twin", **updates})


def _ad_jacobian(mass_model: str):
    """The couple's exact Jacobian in ξ by automatic differentiation through the generated
    patch outputs' nested solves (expanded to SX): the independent reference."""
    f = load_model().sx(f"patch_outputs_{mass_model}").expand()
    pc = PatchCouple(mass_model, np.zeros(8))
    xi, par, disc = ca.SX.sym("xi", NXI), ca.SX.sym("p", 4), ca.SX.sym("d", 8)
    x = full_x(xi[:7])
    couple = f(x, xi[5:8], par, disc)[pc.rows]
    return ca.Function("j", [xi, par, disc], [couple, ca.jacobian(couple, xi)])


@pytest.mark.parametrize("ground", range(len(GROUNDS)))
def test_the_linearised_couple_is_the_couples_jacobian(ground):
    sc = scenario(**GROUNDS[ground])
    params, disc = sc.params(), sc.discrete.vector
    pc = PatchCouple("angle", disc)
    Z = np.array([z for z, _ in STATES])
    U = np.array([[ddb, 0.0] for _, ddb in STATES])
    L = pc.linearise(Z, U, params)
    assert L.shape == (len(STATES), NL)
    reference = _ad_jacobian("angle")
    for k, (z, u) in enumerate(zip(Z, U)):
        c_ad, j_ad = (np.array(v) for v in reference(xi_of(z, u), params, disc))
        j_fd = L[k, 3:].reshape(NXI, 3).T  # column-major: J[i, j] = l[3 + i + 3 j]
        scale = np.abs(j_ad).max()
        assert scale > 0.1  # a couple that moves with the state
        # each column (entry of ξ) to 1e-4 of its own size, floored at 1e-6 of the largest
        columns = np.maximum(np.abs(j_ad).max(axis=0), 1e-6 * scale)
        worst = float((np.abs(j_fd - j_ad) / columns[None, :]).max())
        assert worst < 1e-4, (k, worst)
        # c0 + J ξ̄ is the couple itself at the linearisation point
        c = np.array(affine_couple(ca.DM(L[k]), ca.DM(z), ca.DM(u))).ravel()
        np.testing.assert_allclose(c, c_ad.ravel(), rtol=0, atol=1e-10)
        np.testing.assert_allclose(pc.couple(z, u, params), c_ad.ravel(), rtol=0, atol=1e-12)


def test_the_patch_prediction_is_the_generated_patch_model():
    """The OCP's right-hand side on its stage couple, at that stage's point, is the generated
    patch_ode (the torus with the couple its nested solves give), on the shape the generated
    signal gives at a time inside its step (b̈ ≠ 0)."""
    sc = scenario()
    ocp = HeadingOCP(
        sc,
        MPCSettings().updated(
            {"solver.compile": False, "horizon": 4, "prediction": "patch", "model.posture": "exact"}
        ),
    )
    model = load_model()
    ode = model.function(f"patch_ode_{ocp.mass_model}")
    signal = [0.15, 0.0, 0.1, 2.0, 10.0]  # b0, impulse, step, t0, sharpness
    for t in (0.0, 1.95, 2.05):
        b, db, ddb = (float(v[0]) for v in shape_signal([t], signal))
        for z, _ in STATES:
            x = np.array(full_x(z)).ravel()
            zz = z_from_x(x, b, db)
            u = np.array([ddb, 0.0])
            l = ocp.linearise([zz], [u])[0]
            got = np.array(ocp.rhs(zz, u, l)).ravel()
            want = np.array(ode(t, x, signal, sc.params(), sc.discrete.vector)).ravel()
            np.testing.assert_allclose(got[:5], want[list(X_OF_Z)], rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(got[5:], [db, ddb], rtol=0, atol=1e-12)
            if t > 0:
                assert abs(ddb) > 0.1  # the input's term is exercised


def test_the_stage_couple_keeps_the_plan_on_the_patch_model():
    """Over 1 s of 50 ms intervals under b̈ = sin, RK4 steps on the couple affine about each
    interval's midpoint (the default of ``advance``) stay on RK4 with the exact couple at every
    stage: what the linearisation drops is the couple's curvature inside one interval.  About
    the interval's start the heading is measured 2.8x farther off (0.22° against 0.08°)."""
    sc = scenario()
    ocp = HeadingOCP(
        sc,
        MPCSettings().updated(
            {"solver.compile": False, "horizon": 4, "prediction": "patch", "model.posture": "exact"}
        ),
    )
    pc, params = ocp.couple, ocp.params
    torus = load_model().function("torus_rhs")
    rs = sc.discrete.sphere_radius

    def exact_rhs(z, u):
        x = np.array(full_x(z)).ravel()
        y = np.array(ocp.posture(z[5], z[6])).ravel()
        xdot = np.array(torus(x, y, u[0], pc.couple(z, u, params), params, rs)).ravel()
        return np.concatenate([xdot[list(X_OF_Z)], [z[6], u[0]]])

    h = ocp.dt / ocp.settings.model.rk_steps
    z_mid = z_start = z_ref = z_from_x(sc.initial_state(), sc.input.b0, 0.0)
    for k in range(20):
        u = np.array([math.sin(2 * math.pi * k / 10), 0.0])
        z_mid = ocp.advance(z_mid, u)
        z_start = ocp.advance(z_start, u, couple=ocp.linearise([z_start], [u])[0])
        for _ in range(ocp.settings.model.rk_steps):
            k1 = exact_rhs(z_ref, u)
            k2 = exact_rhs(z_ref + h / 2 * k1, u)
            k3 = exact_rhs(z_ref + h / 2 * k2, u)
            k4 = exact_rhs(z_ref + h * k3, u)
            z_ref = z_ref + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    heading, start = (math.degrees(abs(v[1] - z_ref[1])) for v in (z_mid, z_start))
    tilt = math.degrees(abs(z_mid[0] - z_ref[0]))
    spin = abs(z_mid[4] - z_ref[4]) / abs(z_ref[4])
    assert heading < 0.1 and tilt < 0.1 and spin < 1e-3, (heading, tilt, spin)
    assert heading < 0.5 * start, (heading, start)


def test_the_patch_prediction_refuses_what_it_lacks():
    sc = scenario()
    with pytest.raises(
        ValueError, match=r"mpc.estimation.disturbance_tau_s = 0.5.*prediction = 'patch'"
    ):
        HeadingOCP(
            sc,
            MPCSettings().updated(
                {
                    "solver.compile": False,
                    "prediction": "patch",
                    "estimation.disturbance_tau_s": 0.5,
                }
            ),
        )
    ocp = HeadingOCP(
        sc, MPCSettings().updated({"solver.compile": False, "horizon": 4, "prediction": "patch"})
    )
    z0 = z_from_x(sc.initial_state(), sc.input.b0, 0.0)
    with pytest.raises(ValueError, match="needs the stage couples"):
        ocp.params_vector(z0, np.zeros(ocp.N + 1))
    with pytest.raises(ValueError, match="safety filter needs the stage couple"):
        ocp.safety.force_margin(z0, [[0.0, 0.0]])
    with pytest.raises(ValueError, match=r"mpc.prediction = 'bogus'; valid: .*patch"):
        MPCSettings().updated({"prediction": "bogus"}).check(sc)
    with pytest.raises(ValueError, match=r"mpc.model.couple_refresh = -1 must be >= 0"):
        MPCSettings().updated({"model.couple_refresh": -1}).check(sc)


def test_the_preparation_phase_leaves_the_measurement_to_the_qp():
    """The real-time iteration's preparation (Controller._prepare, after the input is out):
    re-linearise the stale stages along the shifted plan, solve the QP on them from the plan's
    prediction of the next measurement, re-linearise along its solution.  The next solve then
    starts from exactly that plan and those couples (the measurement re-linearises nothing),
    and stage 0's affine couple on its interval from the measured state stays within 1e-3 of
    the couple linearised there."""
    from cobra_casadi.control import Controller, parse_reference
    from cobra_casadi.control.model import NZ

    sc = scenario()
    settings = MPCSettings().updated(
        {"solver.compile": False, "horizon": 12, "prediction": "patch", "model.couple_refresh": 6}
    )
    assert settings.solver.rti.prepare_iterations == 1
    reference = parse_reference("step:-10")
    z0 = z_from_x(sc.initial_state(), sc.input.b0, 0.0)
    ctrl = Controller(HeadingOCP(sc, settings))
    ctrl.reset(z0, 0.0, reference)  # the cold solve: the loop starts on a converged plan
    ocp, seen, solve = ctrl.ocp, [], ctrl.solver.solve

    def recorded(w, p):
        seen.append((np.array(w), np.array(p)))
        return solve(w, p)

    ctrl.solver.solve = recorded
    z, left = z0, None
    for k in range(4):
        t = k * ocp.dt
        cycle = ctrl._cycle
        u, info = ctrl(z, t, reference)
        assert len(seen) == 2 * k + 2  # the feedback QP, then the preparation's
        (w, p), (w_prep, p_prep) = seen[-2:]
        couples = np.array(ocp.stage_couples(p)).T
        if left is not None:  # the last preparation's plan and couples are this solve's
            np.testing.assert_array_equal(w, left[0])
            np.testing.assert_array_equal(couples, left[1])
        # stage 0 on its interval's midpoint from the measured state: linearised there
        # (exact) and about the prediction (first order)
        Z, U = ocp.split(w)
        exact = ocp.stage_couples_of(np.vstack([z, Z[1:]]), U, ctrl.observer.d, [0])[0]
        mid = ca.DM((z + Z[1]) / 2)
        c_p, c_x = (np.array(affine_couple(ca.DM(c), mid, U[0])) for c in (couples[0], exact))
        assert np.abs(c_p - c_x).max() < 1e-3 * np.abs(c_x).max(), (k, c_p, c_x)
        # the preparation's QP: from the shifted plan, at its prediction of the next state,
        # on the next step's references
        Zs = ocp.split(w_prep)[0]
        np.testing.assert_array_equal(p_prep[:NZ], Zs[0])
        refs_next = ocp.split_params(p_prep)[1]
        assert abs(math.degrees(refs_next[-1]) - reference(t + ocp.dt * (ocp.N + 1))) < 1e-9
        # and its couples: the stale set, stage 0 included, along the plan it left
        Z, U = ocp.split(ctrl.w)
        assert not np.array_equal(ctrl.w, w_prep)
        shifted = np.vstack([couples[1:], couples[-1:]])
        stages = np.flatnonzero(np.any(ctrl.couples != shifted, axis=1))
        if k:  # (the first step's params() drew a stale set before the preparation did)
            after, ctrl._cycle = ctrl._cycle, cycle
            expected = ctrl._stale_stages()  # the stale set this step's preparation drew
            ctrl._cycle = after
            assert 0 in expected and len(expected) == settings.model.couple_refresh, expected
            np.testing.assert_array_equal(stages, expected)
        np.testing.assert_array_equal(
            ctrl.couples[stages], ocp.stage_couples_of(Z, U, ctrl.observer.d, stages)
        )
        assert ctrl._prepared  # the next measurement re-linearises nothing
        left = (ctrl.w.copy(), ctrl.couples.copy())
        z = ocp.advance(z, [u, 0.0])


@pytest.mark.slow
def test_the_patch_prediction_plans_what_the_twin_does():
    """Closed loop on the twin (the paper's ground, step:−10, the goals' task) with the patch
    prediction, no identification: at 1 s the held plan replayed on a copy of the twin stays on
    it to 0.15° for the whole 3 s horizon (measured 0.005 / 0.001 / −0.024 / −0.062° at 0.5 / 1 /
    2 / 3 s ahead; the fitted ring model's plans part from the twin by 2.7° 3 s ahead,
    docs/results/mpc-study.md), and the loop takes the heading to the step within 1° by 2 s
    (−9.71°)."""
    from cobra_casadi.control import goal_task
    from cobra_casadi.experiments.plancheck import LEADS_S, plan_check

    task = goal_task(scenario(**{"mpc.solver.compile": False}))
    settings = task.mpc.updated({"model.mass_model": "angle", "prediction": "patch"})
    check = plan_check(task, "step:-10", (1.0,), settings, duration=2.0, progress=False)
    (row,) = check.rows
    assert sorted(row["error_at_deg"]) == list(LEADS_S)
    assert max(abs(e) for e in row["error_at_deg"].values()) < 0.15, row["error_at_deg"]
    s = check.result.summary
    assert s["prediction"] == "patch" and s["patch_refresh"] == settings.model.couple_refresh
    assert s["solver_failures"] == 0 and s["min_normal_force_N"] >= s["n_min_N"]
    assert abs(s["final_heading_deg"] + 10.0) < 1.0, s["final_heading_deg"]
