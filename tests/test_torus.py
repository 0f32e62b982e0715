"""The ring as a torus (``derive_tumbling(tube=True)``): the contact at the sphere's lowest point,
r_s below the ring, with a patch couple about it.  Closed forms of the rolling torus, its limit
r_s -> 0 (the cascade model), conservation, and SymPy against SX against C."""

import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from paper import MASS, P0, R_CIRCLE, G

from cobra_derivation import tumbling

ALPHA = math.radians(15)
PARAMS = [MASS, P0, G, ALPHA]
R_S = 0.01  # the paper ring's contact spheres (m)
#: A rigid circular ring: I1 = I2 = m R^2 / 2, I3 = m R^2, b = R, no shape rate.
CIRCLE_Y = [
    MASS * R_CIRCLE**2 / 2,
    MASS * R_CIRCLE**2 / 2,
    MASS * R_CIRCLE**2,
    0,
    0,
    0,
    R_CIRCLE,
    0,
]


def upright(spin, heading_rate=0.0, tilt=0.0, tilt_rate=0.0):
    return np.array([math.pi / 2 + tilt, math.pi, 0.0, tilt_rate, heading_rate, spin, 0.0, 0.0])


def torus_rhs(model, x, y=CIRCLE_Y, ddb=0.0, couple=(0, 0, 0), params=PARAMS, rs=R_S):
    return np.array(model.function("torus_rhs")(x, y, ddb, couple, params, rs)).ravel()


def random_arguments(rng):
    x = np.concatenate([[rng.uniform(1.0, 2.0)], rng.normal(size=5) * 2, [0.1, 0.2]])
    y = np.concatenate(
        [rng.uniform(0.1, 0.4, 3), rng.normal(size=3) * 0.1, [rng.uniform(0.1, 0.3), rng.normal()]]
    )
    return x, y, rng.normal() * 3


def test_without_the_tube_and_the_couple_it_is_the_cascade_model(model, rng):
    """r_s = 0, C = 0 is the cascade model's contact: every output agrees to rounding."""
    for _ in range(30):
        x, y, ddb = random_arguments(rng)
        np.testing.assert_allclose(
            torus_rhs(model, x, y, ddb, rs=0.0),
            np.array(model.function("tumbling_rhs")(x, y, PARAMS)).ravel(),
            rtol=1e-12,
            atol=1e-12,
        )
        np.testing.assert_allclose(
            np.array(model.function("torus_contact_force")(x, y, ddb, [0] * 3, PARAMS, 0.0)),
            np.array(model.function("contact_force")(x, y, ddb, PARAMS)),
            rtol=1e-11,
            atol=1e-11,
        )
        for name in ("center_of_mass", "energy"):
            for a, b in zip(
                model.function(f"torus_{name}")(x, y, PARAMS, 0.0),
                model.function(name)(x, y, PARAMS),
            ):
                np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)


def test_it_rolls_down_as_a_hoop_of_radius_b_plus_rs(model):
    """Upright and straight, the rolling radius is b + r_s: a = g sin(alpha)/(1 + I3/(m r^2))
    with r = b + r_s, and the contact runs at r spin."""
    spin, r = 2.0, R_CIRCLE + R_S
    xdot = torus_rhs(model, upright(spin))
    I3 = CIRCLE_Y[2]
    assert r * xdot[5] == pytest.approx(G * math.sin(ALPHA) / (1 + I3 / (MASS * r**2)), rel=1e-12)
    assert xdot[3] == pytest.approx(0, abs=1e-12) and xdot[4] == pytest.approx(0, abs=1e-12)
    assert xdot[6] == pytest.approx(r * spin, rel=1e-12) and xdot[7] == pytest.approx(0, abs=1e-12)
    # The CoM sits r_s higher and moves at r spin down the slope.
    pos, vel = (
        np.array(v).ravel()
        for v in model.function("torus_center_of_mass")(upright(spin), CIRCLE_Y, PARAMS, R_S)
    )
    assert pos[2] == pytest.approx(r, rel=1e-12)
    assert vel[0] == pytest.approx(r * spin, rel=1e-12)
    # A growing b lifts the CoM: b-ddot adds m b-ddot to the normal force, as for the cascade.
    F = [
        np.array(
            model.function("torus_contact_force")(upright(3.0), CIRCLE_Y, ddb, [0] * 3, PARAMS, R_S)
        ).ravel()
        for ddb in (0.0, 2.0)
    ]
    assert F[0][2] == pytest.approx(MASS * G * math.cos(ALPHA), rel=1e-12)
    assert F[1][2] - F[0][2] == pytest.approx(MASS * 2.0, rel=1e-12)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_couple_turns_the_resting_ring_about_its_own_axis(model, axis):
    """At rest, upright on flat ground, a couple C about g_k: rolling and tilting pivot on the
    contact (I + m r^2, r = b + r_s), the pivot about the vertical does not move the CoM (I2);
    the contact force is what the CoM's acceleration needs."""
    couple = [0.0, 0.0, 0.0]
    couple[axis] = 0.37
    flat = [MASS, P0, G, 0.0]
    xdot = torus_rhs(model, upright(0.0), couple=couple, params=flat)
    r = R_CIRCLE + R_S
    inertia = [CIRCLE_Y[0] + MASS * r**2, CIRCLE_Y[1], CIRCLE_Y[2] + MASS * r**2][axis]
    rate_index = [3, 4, 5][axis]
    assert xdot[rate_index] == pytest.approx(0.37 / inertia, rel=1e-12)
    others = [i for i in (3, 4, 5) if i != rate_index]
    assert np.abs(xdot[others]).max() < 1e-12
    F = np.array(
        model.function("torus_contact_force")(upright(0.0), CIRCLE_Y, 0.0, couple, flat, R_S)
    ).ravel()
    # heading pi: g1 = -x, g2 = z, g3 = y; the CoM at r g2 moves at omega x (r g2): rolling
    # (about g3) along +x, tilting (about g1) along +y
    expected = {
        0: [0, MASS * r * xdot[3], MASS * G],
        1: [0, 0, MASS * G],
        2: [MASS * r * xdot[5], 0, MASS * G],
    }[axis]
    np.testing.assert_allclose(F, expected, rtol=1e-12, atol=1e-12)


def test_energy_of_a_rigid_circular_torus_is_conserved(model):
    """No slip does no work: a rigid circular torus rolling, tilting and turning on a slope keeps
    its energy (CVODES at 1e-12 over 4 s); the r_s terms of the kinematics, the balance and the
    CoM height must be consistent for this to hold."""
    x = ca.MX.sym("x", 8)
    f = model.function("torus_rhs")
    dae = {"x": x, "ode": f(x, ca.DM(CIRCLE_Y), 0.0, ca.DM.zeros(3), ca.DM(PARAMS), R_S)}
    times = list(np.linspace(0, 4.0, 201)[1:])
    F = ca.integrator("F", "cvodes", dae, 0, times, {"abstol": 1e-12, "reltol": 1e-12})
    x0 = upright(2 * math.pi, heading_rate=math.pi / 6, tilt=0.1, tilt_rate=0.3)
    xs = np.hstack([x0[:, None], np.array(F(x0=x0)["xf"])])
    E = model.function("torus_energy")
    total = np.array(
        [sum(float(v) for v in E(xs[:, k], CIRCLE_Y, PARAMS, R_S)) for k in range(xs.shape[1])]
    )
    kinetic0 = float(E(x0, CIRCLE_Y, PARAMS, R_S)[0])
    assert np.max(np.abs(total - total[0])) / kinetic0 < 1e-8
    assert float(E(xs[:, -1], CIRCLE_Y, PARAMS, R_S)[1]) < -50  # it rolled far down
    # the torus is a different body: its run parts from the cascade model's
    cascade = model.function("cascade_rhs_arc")
    G_ = ca.integrator(
        "G",
        "cvodes",
        {"x": x, "ode": cascade(x, ca.DM([R_CIRCLE, 0.0]), ca.DM(PARAMS))},
        0,
        times,
        {"abstol": 1e-12, "reltol": 1e-12},
    )
    assert np.abs(np.array(G_(x0=x0)["xf"])[1, -1] - xs[1, -1]) > 1e-3


def test_symbolic_sx_and_compiled_c_agree(model, rng):
    """The torus's right-hand side from SymPy (M3 solved by NumPy), CasADi SX and the compiled
    library; the contact force and energy from SX and C."""
    tm = tumbling.derive_tumbling(tube=True)
    syms = list(tm.x) + list(tm.y) + list(tm.params) + [tm.ddb] + list(tm.couple)
    M3 = sp.lambdify(syms, tm.mass_matrix[3:6, 3:6], "numpy")
    N = sp.lambdify(syms, list(tm.forcing), "numpy")
    for _ in range(20):
        x, y, ddb = random_arguments(rng)
        couple = rng.normal(size=3)
        vals = [*x, *y, MASS, G, ALPHA, R_S, ddb, *couple]
        n = np.array(N(*vals), dtype=float)
        expected = np.concatenate(
            [n[0:3], np.linalg.solve(np.array(M3(*vals), float), n[3:6]), n[6:8]]
        )
        args = (x, y, ddb, couple, PARAMS, R_S)
        for f in (model.function("torus_rhs"), model.sx("torus_rhs")):
            np.testing.assert_allclose(np.array(f(*args)).ravel(), expected, rtol=1e-11, atol=1e-11)
        for name in ("torus_contact_force", "torus_center_of_mass", "torus_energy"):
            f_c, f_sx = model.function(name), model.sx(name)
            a = args if f_c.n_in() == 6 else (x, y, PARAMS, R_S)
            out_c, out_sx = f_c.call(list(a)), f_sx.call(list(a))
            for c, s in zip(out_c, out_sx):
                np.testing.assert_allclose(np.array(c), np.array(s), rtol=1e-12, atol=1e-12)
