"""Tumbling dynamics: closed-form results of the rolling hoop, conservation, and consistency."""

import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from paper import MASS, P0, R_CIRCLE, G

from cobra_derivation import tumbling

ALPHA = math.radians(15)
PARAMS = [MASS, P0, G, ALPHA]


def upright(spin, heading_rate=0.0, tilt=0.0, heading=0.0, tilt_rate=0.0):
    return np.array(
        [math.pi / 2 + tilt, math.pi + heading, 0.0, tilt_rate, heading_rate, spin, 0.0, 0.0]
    )


def cvodes(model, x0, T, params, b=R_CIRCLE, mass_model="arc", n=201, rtol=1e-12, atol=1e-12):
    f = model.function(f"cascade_rhs_{mass_model}")
    x = ca.MX.sym("x", 8)
    dae = {"x": x, "ode": f(x, ca.DM([b, 0.0]), ca.DM(params))}
    F = ca.integrator(
        "F", "cvodes", dae, 0, list(np.linspace(0, T, n)[1:]), {"abstol": atol, "reltol": rtol}
    )
    return np.linspace(0, T, n), np.hstack([np.array(x0)[:, None], np.array(F(x0=x0)["xf"])])


def test_M_is_nonsingular_across_the_feasible_set(model, rng):
    Mf = model.function("tumbling_mass_matrix")
    post = model.function("posture_arc")
    worst = 0.0
    for _ in range(300):
        b = rng.uniform(0.004, 0.396)
        a, da, I, dI = post(b, rng.normal(), MASS, P0)
        y = np.concatenate([np.array(I).ravel(), np.array(dI).ravel(), [b, 0.3]])
        x = np.concatenate([[math.pi / 2 + rng.uniform(-1.4, 1.4)], rng.normal(size=5) * 3, [0, 0]])
        M = np.array(Mf(x, y, PARAMS)[0])
        worst = max(worst, np.linalg.cond(M))
    assert np.isfinite(worst) and worst < 1e6


def test_circle_rolls_down_with_the_hoop_acceleration(model):
    """a = g sin(alpha) / (1 + I3/(m b^2)): g sin(alpha)/2 for a hoop."""
    xdot = model.cascade_rhs(upright(2.0), R_CIRCLE, 0.0, PARAMS)
    I3 = MASS * R_CIRCLE**2
    expected = G * math.sin(ALPHA) / (1 + I3 / (MASS * R_CIRCLE**2))
    assert R_CIRCLE * xdot[5] == pytest.approx(expected, rel=1e-12)
    assert xdot[3] == pytest.approx(0, abs=1e-12) and xdot[4] == pytest.approx(0, abs=1e-12)
    assert xdot[6] == pytest.approx(R_CIRCLE * 2.0, rel=1e-12) and xdot[7] == pytest.approx(
        0, abs=1e-12
    )
    # An ellipse: the same law with its own I3 and contact radius b.
    b = 0.2
    xdot = model.cascade_rhs(upright(2.0), b, 0.0, PARAMS)
    I3 = model.posture(b, 0.0, MASS, P0)["inertia"][2]
    assert b * xdot[5] == pytest.approx(G * math.sin(ALPHA) / (1 + I3 / (MASS * b**2)), rel=1e-12)


def test_contact_force_of_the_circle_rolling_straight(model):
    """Normal force m g cos(alpha); friction holds back m g sin(alpha) I3/(I3 + m r^2) = half of
    it."""
    y = [MASS * R_CIRCLE**2 / 2, MASS * R_CIRCLE**2 / 2, MASS * R_CIRCLE**2, 0, 0, 0, R_CIRCLE, 0]
    F = np.array(model.function("contact_force")(upright(3.0), y, 0.0, PARAMS)).ravel()
    assert F[2] == pytest.approx(MASS * G * math.cos(ALPHA), rel=1e-12)
    assert F[0] == pytest.approx(-MASS * G * math.sin(ALPHA) / 2, rel=1e-12)
    assert F[1] == pytest.approx(0, abs=1e-10)
    # A growing b pushes the CoM up: b-ddot adds m b-ddot sin(theta) to the normal force.
    F2 = np.array(model.function("contact_force")(upright(3.0), y, 2.0, PARAMS)).ravel()
    assert F2[2] - F[2] == pytest.approx(MASS * 2.0, rel=1e-12)


def test_energy_of_a_rigid_circular_ring_is_conserved(model):
    x0 = upright(2 * math.pi, heading_rate=math.pi / 6, tilt=0.1, tilt_rate=0.3)
    t, x = cvodes(model, x0, 4.0, PARAMS)
    E = model.function("energy")
    y = [MASS * R_CIRCLE**2 / 2, MASS * R_CIRCLE**2 / 2, MASS * R_CIRCLE**2, 0, 0, 0, R_CIRCLE, 0]
    tot = np.array([sum(float(v) for v in E(x[:, k], y, PARAMS)) for k in range(x.shape[1])])
    ke0 = float(E(x0, y, PARAMS)[0])
    assert np.max(np.abs(tot - tot[0])) / ke0 < 1e-8
    assert float(E(x[:, -1], y, PARAMS)[1]) < -50  # it did roll far down the slope


def steady_turn_rate(theta, spin):
    """Hand derivation (Newton-Euler for a thin hoop on flat ground, independent of the code):
    Omega sin(th) ((C + m R^2) w3 - J Omega cos(th)) + m g R cos(th) = 0, w3 = Omega cos(th) + spin,
    with J = m R^2/2, C = m R^2. Returns the root Omega with the smaller magnitude."""
    m, R = MASS, R_CIRCLE
    J, C = m * R**2 / 2, m * R**2
    s, c = math.sin(theta), math.cos(theta)
    # (C + mR^2) c s O^2 + (C + mR^2) spin s O - J c s O^2 + m g R c = 0
    qa = (C + m * R**2 - J) * c * s
    qb = (C + m * R**2) * spin * s
    qc = m * G * R * c
    roots = np.roots([qa, qb, qc])
    return float(roots[np.argmin(np.abs(roots))])


@pytest.mark.parametrize("tilt_deg", [10.0, -20.0])
def test_steady_turn_of_the_circle_on_flat_ground_is_held(model, tilt_deg):
    theta = math.pi / 2 + math.radians(tilt_deg)
    spin = 8.0
    omega = steady_turn_rate(theta, spin)
    assert np.sign(omega) == np.sign(tilt_deg)  # leaning left turns left
    x0 = np.array([theta, math.pi, 0, 0, omega, spin, 0, 0])
    t, x = cvodes(model, x0, 2.0, [MASS, P0, G, 0.0])
    assert np.max(np.abs(x[0] - theta)) < 1e-7
    assert np.max(np.abs(x[4] - omega)) < 1e-7
    assert np.max(np.abs(x[5] - spin)) < 1e-7
    # The contact point runs on a circle of radius (b spin) / omega.
    rho = R_CIRCLE * spin / abs(omega)
    centre = np.array([0.0, rho * np.sign(omega)])
    dist = np.hypot(x[6] - centre[0], x[7] - centre[1])
    assert np.max(np.abs(dist - rho)) < 1e-6 * rho
    # Off the condition it is not held.
    x0[4] = 1.2 * omega
    _, xo = cvodes(model, x0, 1.0, [MASS, P0, G, 0.0])
    assert np.max(np.abs(xo[0] - theta)) > 1e-3


def max_growth_rate(model, spin):
    f = model.sx("cascade_rhs_arc")
    x = ca.SX.sym("x", 8)
    J = ca.Function(
        "J", [x], [ca.jacobian(f(x, ca.DM([R_CIRCLE, 0]), ca.DM([MASS, P0, G, 0.0])), x)]
    )
    A = np.array(J(upright(spin)))[:6, :6]  # pc does not feed back
    return np.max(np.linalg.eigvals(A).real)


def test_upright_hoop_is_stable_above_the_critical_spin(model):
    """Linearised upright rolling of a hoop on flat ground: stable iff spin^2 > g/(4R)."""
    crit = math.sqrt(G / (4 * R_CIRCLE))
    assert max_growth_rate(model, 1.05 * crit) < 1e-9
    assert max_growth_rate(model, 3.0 * crit) < 1e-9
    assert max_growth_rate(model, 0.95 * crit) > 0.1
    assert max_growth_rate(model, 0.5 * crit) > 1.0


def test_contact_point_moves_along_the_line_of_nodes():
    tm = tumbling.derive_tumbling()
    th, ps, ph, dth, dps, dph, pcx, pcy = tm.x
    b = tm.y[6]
    assert sp.simplify(tm.forcing[6] + b * dph * sp.cos(ps)) == 0
    assert sp.simplify(tm.forcing[7] + b * dph * sp.sin(ps)) == 0


def test_symbolic_sx_and_compiled_c_agree(model, rng):
    """The same RHS from SymPy (lambdified to NumPy), CasADi SX, and the compiled library."""
    tm = tumbling.derive_tumbling()
    syms = list(tm.x) + list(tm.y) + [tm.params[0], tm.params[1], tm.params[2]]
    rhs = sp.Matrix([*tm.forcing[0:3], *tm.accelerations, *tm.forcing[6:8]])
    f_np = sp.lambdify(syms, list(rhs), "numpy")
    F_np = sp.lambdify(syms + [tm.ddb] + list(tm.qdd), list(tm.contact_force), "numpy")
    for name in (
        "tumbling_rhs",
        "contact_force",
        "cascade_rhs_arc",
        "cascade_outputs_angle",
        "cascade_ode_arc",
    ):
        f_c, f_sx = model.function(name), model.sx(name)
        for _ in range(20):
            args = [rng.uniform(0.1, 0.3, f_sx.size_in(i)) for i in range(f_sx.n_in())]
            out_c = [np.array(v) for v in f_c(*args)] if f_c.n_out() > 1 else [np.array(f_c(*args))]
            out_sx = (
                [np.array(v) for v in f_sx(*args)] if f_sx.n_out() > 1 else [np.array(f_sx(*args))]
            )
            for c, s in zip(out_c, out_sx):
                np.testing.assert_allclose(c, s, rtol=1e-12, atol=1e-12)
    for _ in range(20):
        x = np.concatenate([[rng.uniform(1.0, 2.0)], rng.normal(size=5), [0.1, 0.2]])
        y = np.concatenate(
            [
                rng.uniform(0.1, 0.4, 3),
                rng.normal(size=3) * 0.1,
                [rng.uniform(0.1, 0.3), rng.normal()],
            ]
        )
        par = [MASS, P0, G, ALPHA]
        xdot = np.array(model.function("tumbling_rhs")(x, y, par)).ravel()
        np.testing.assert_allclose(xdot, f_np(*x, *y, MASS, G, ALPHA), rtol=1e-12, atol=1e-12)
        F = np.array(model.function("contact_force")(x, y, 0.7, par)).ravel()
        np.testing.assert_allclose(
            F, F_np(*x, *y, MASS, G, ALPHA, 0.7, *xdot[3:6]), rtol=1e-11, atol=1e-11
        )
