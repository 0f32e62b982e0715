"""Posture subsystem: six-state matrices, perimeter, A(b), inertias, against independent checks."""

import math

import numpy as np
import pytest
import sympy as sp
from paper import MASS, P0, R_CIRCLE
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.special import ellipe

from cobra_derivation import posture

B_GRID = np.concatenate([np.linspace(0.004, 0.396, 25), [R_CIRCLE, 0.15, 0.25]])


def quad_periodic(f):
    return quad(f, 0, 2 * np.pi, epsabs=0, epsrel=1e-13, limit=1000)[0]


def perimeter_ref(a, b):
    big, small = max(a, b), min(a, b)
    return 4 * big * ellipe(1 - (small / big) ** 2)


def a_ref(b):
    return brentq(lambda a: perimeter_ref(a, b) - P0, 1e-9, P0 / 4 + 1e-9, xtol=1e-17, rtol=9e-16)


def test_posture_matrices_equal_the_corrected_ones():
    E, B, xi, u = posture.posture_matrices()
    x1, x2, x3, x4, x5, x6 = xi
    C, S = sp.cos(x4), sp.sin(x4)
    gamma = sp.sqrt(x5**2 * C**2 + x6**2 * S**2)
    E_corr = sp.Matrix(
        [
            [1, 0, -C, x2, 0, 0],
            [0, 1, -S, -x1, 0, 0],  # printed [1, 0, -S, xi1, 0, 0] is wrong
            [x1 / x5**2, x2 / x6**2, 0, 0, 0, 0],
            [0, 0, 0, gamma, 0, 0],
            [0, 0, 0, 0, 1, 0],
            [0, 0, 0, 0, 0, 1],
        ]
    )
    B_corr = sp.Matrix(
        [[0, 0], [0, 0], [x1**2 / x5**3, x2**2 / x6**3], [0, 0], [1, 0], [0, 1]]
    )  # no factor 2
    # Row 1 of the derivation comes out with xi3*sin(xi4), which equals xi2 on the manifold.
    on_manifold = {x1: x3 * C, x2: x3 * S}
    assert sp.simplify((E - E_corr).subs(on_manifold)) == sp.zeros(6, 6)
    assert sp.simplify(B - B_corr) == sp.zeros(6, 2)


def test_posture_radius_rate_matches_the_actuator_mapping(model):
    """The normal form's r-dot equals d/dt of r = ab/sqrt(b^2 cos^2 + a^2 sin^2) (Eq.
    sim-actuator)."""
    f = model.function("posture_matrices")
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.uniform(0.05, 0.35, 2)
        sig = rng.uniform(0, 2 * np.pi)
        r = a * b / math.sqrt(b**2 * math.cos(sig) ** 2 + a**2 * math.sin(sig) ** 2)
        u = rng.normal(size=2)
        E, B = (np.array(v) for v in f([r * math.cos(sig), r * math.sin(sig), r, sig, a, b], u))
        xidot = np.linalg.solve(E, B @ u)
        h = 1e-6
        rr = lambda a_, b_: (
            a_ * b_ / math.sqrt(b_**2 * math.cos(sig) ** 2 + a_**2 * math.sin(sig) ** 2)
        )
        rdot = (rr(a + h * u[0], b + h * u[1]) - rr(a - h * u[0], b - h * u[1])) / (2 * h)
        assert xidot[2] == pytest.approx(rdot, rel=1e-7, abs=1e-10)
        assert xidot[3] == 0  # radial shape change: the lump keeps its polar angle
        assert xidot[0] == pytest.approx(rdot * math.cos(sig), abs=1e-9)


def test_arc_identity_holds_symbolically():
    assert posture.check_arc_identity()


@pytest.mark.parametrize(
    "a,b", [(0.3, 0.2), (0.2, 0.3), (0.3999, 0.004), (0.02, 0.395), (R_CIRCLE, R_CIRCLE)]
)
def test_perimeter_against_ellipe(model, a, b):
    P, Pa, Pb = (float(v) for v in model.function("perimeter")(a, b))
    assert P == pytest.approx(perimeter_ref(a, b), rel=1e-13)
    h = 1e-6 * a
    assert Pa == pytest.approx(
        (perimeter_ref(a + h, b) - perimeter_ref(a - h, b)) / (2 * h), rel=1e-7
    )


def test_semi_axis_a_against_ellipe_and_coupling(model):
    for b in B_GRID:
        a, dadb = model.semi_axis_a(b, P0)
        assert a == pytest.approx(a_ref(b), rel=1e-12)
        _, Pa, Pb = (float(v) for v in model.function("perimeter")(a, b))
        assert Pa * dadb + Pb == pytest.approx(0, abs=1e-12)  # dP/da u1 + dP/db u2 = 0
        assert dadb < 0  # b grows, a shrinks
    a, _ = model.semi_axis_a(R_CIRCLE, P0)
    assert a == pytest.approx(R_CIRCLE, rel=1e-14)


@pytest.mark.parametrize("mass_model", ["arc", "angle"])
def test_inertia_against_adaptive_quadrature(model, mass_model):
    worst = 0.0
    for b in B_GRID:
        a, _ = model.semi_axis_a(b, P0)
        I = model.posture(b, 0.0, MASS, P0, mass_model)["inertia"]
        if mass_model == "arc":
            dm = lambda s: (
                MASS / P0 * math.sqrt(a * a * math.sin(s) ** 2 + b * b * math.cos(s) ** 2)
            )
            I1 = quad_periodic(lambda s: (b * math.sin(s)) ** 2 * dm(s))  # distance to G-x is |y|
            I2 = quad_periodic(lambda s: (a * math.cos(s)) ** 2 * dm(s))
        else:
            r2 = lambda s: (a * b) ** 2 / (b * b * math.cos(s) ** 2 + a * a * math.sin(s) ** 2)
            I1 = MASS / (2 * np.pi) * quad_periodic(lambda s: r2(s) * math.sin(s) ** 2)
            I2 = MASS / (2 * np.pi) * quad_periodic(lambda s: r2(s) * math.cos(s) ** 2)
        for got, ref in ((I[0], I1), (I[1], I2), (I[2], I1 + I2)):
            worst = max(worst, abs(got / ref - 1))
    assert worst < 1e-10


@pytest.mark.parametrize("mass_model", ["arc", "angle"])
def test_inertia_circle_limit(model, mass_model):
    I = model.posture(R_CIRCLE, 0.0, MASS, P0, mass_model)["inertia"]
    assert I == pytest.approx(
        [MASS * R_CIRCLE**2 / 2, MASS * R_CIRCLE**2 / 2, MASS * R_CIRCLE**2], rel=1e-13
    )


@pytest.mark.parametrize("mass_model", ["arc", "angle"])
def test_inertia_rates_by_finite_differences(model, mass_model):
    for b in (0.05, 0.15, R_CIRCLE, 0.35):
        h = 1e-6
        out = model.posture(b, 0.7, MASS, P0, mass_model)
        Ip = model.posture(b + h, 0, MASS, P0, mass_model)
        Im = model.posture(b - h, 0, MASS, P0, mass_model)
        assert out["inertia_rate"] == pytest.approx(
            0.7 * (Ip["inertia"] - Im["inertia"]) / (2 * h), rel=1e-6, abs=1e-10
        )
        assert out["da"] == pytest.approx(0.7 * (Ip["a"] - Im["a"]) / (2 * h), rel=1e-6)


def test_elongating_b_raises_I1_and_lowers_I2(model):
    """Stretching the ring along b moves mass away from the line of nodes (G-x)."""
    lo = model.posture(0.15, 0, MASS, P0)["inertia"]
    hi = model.posture(0.35, 0, MASS, P0)["inertia"]
    assert hi[0] > lo[0] and hi[1] < lo[1]


@pytest.mark.parametrize("b", [0.0, -0.1, 0.4, 0.5, 0.001, float("nan"), float("inf")])
def test_infeasible_shape_is_rejected_with_the_bound(model, b):
    with pytest.raises(ValueError) as err:
        model.posture(b, 0.0, MASS, P0)
    msg = str(err.value)
    assert "b = " in msg and ("feasible band" in msg or "not finite" in msg)
    if math.isfinite(b):
        assert "0.396" in msg and "0.004" in msg


@pytest.mark.parametrize(
    "mass,perimeter,what",
    [
        (0.0, 1.6, "mass"),
        (-1, 1.6, "mass"),
        (6, 0.0, "perimeter"),
        (6, -1.6, "perimeter"),
        (float("nan"), 1.6, "mass"),
    ],
)
def test_non_physical_parameters_are_rejected(model, mass, perimeter, what):
    with pytest.raises(ValueError, match=what):
        model.posture(0.15, 0.0, mass, perimeter)
    with pytest.raises(ValueError, match=what):
        model.cascade_rhs(np.zeros(8) + 1.0, 0.15, 0.0, [mass, perimeter, 9.81, 0.2])


def test_semi_axis_rejects_infeasible_b(model):
    with pytest.raises(
        ValueError, match=r"b = 0\.5 m is outside the feasible band \[0\.004, 0\.396\] m"
    ):
        model.semi_axis_a(0.5, P0)
