"""The paper's contact law and what both discrete rings share (issue 12): the law against its
closed form, the lattice inertia against the explicit sum, the common start."""

from __future__ import annotations

import math

import numpy as np
import pytest
from paper import paper

from cobra_casadi.discrete_settings import DiscreteSettings
from cobra_casadi.geometry import ellipse_radius, gimbal
from cobra_casadi.model import load_model
from cobra_casadi.scenario import GRAVITY
from cobra_sim.contact import (
    contact_law,
    contact_window,
    lattice_inertia,
    lattice_phase,
    ring_start,
    spring_sink,
)

PAPER_LAW = (1.0e4, 1.0e3, 1.0e-3, 5.0, 1.0e-3)


def law_from_the_issue(d, ddot, vt, k, c, w, mu, vc):
    """The law exactly as the issue states it, branch by branch (an independent restatement)."""
    if d <= 0:
        s = 0.0
    elif d < w:
        s = 3 * (d / w) ** 2 - 2 * (d / w) ** 3
    else:
        s = 1.0
    fn = max(s * (k * d + c * ddot), 0.0)
    speed = math.hypot(*vt)
    if speed == 0:
        return np.array([0.0, 0.0, fn])
    ft = -mu * min(speed / vc, 1.0) * fn * np.asarray(vt) / speed
    return np.array([ft[0], ft[1], fn])


def test_compiled_law_matches_the_issues_formula_on_random_states(rng):
    n = 2000
    d = rng.uniform(-2e-3, 4e-3, n)
    ddot = rng.normal(0, 0.05, n)
    vt = rng.normal(0, 2e-3, (n, 2)) * rng.choice([1e-2, 1, 1e2], (n, 1))
    got = contact_law(d, ddot, vt, PAPER_LAW)
    want = np.array([law_from_the_issue(*args, *PAPER_LAW) for args in zip(d, ddot, vt)])
    assert np.max(np.abs(got - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))
    # the compiled library and the serialized SX are the same function
    sx = load_model(compiled=False).function("contact_law")
    k = 17
    assert np.allclose(
        np.array(sx(d[k], ddot[k], vt[k], PAPER_LAW)).ravel(), got[k], rtol=0, atol=1e-12
    )


def test_law_limits_no_adhesion_smoothing_and_stick_slip():
    k, c, w, mu, vc = PAPER_LAW
    # no contact, no force; no adhesion when the element leaves fast
    assert np.all(contact_law([-1e-3, 0.0], [1.0, 1.0], [[1, 0], [1, 0]], PAPER_LAW) == 0)
    assert contact_law([2e-3], [-1.0], [[0, 0]], PAPER_LAW)[0, 2] == 0.0
    # full spring beyond the transition width, s = 1/2 at its middle (3/4 - 2/8)
    assert contact_law([3e-3], [0.0], [[0, 0]], PAPER_LAW)[0, 2] == pytest.approx(
        k * 3e-3, rel=1e-14
    )
    assert contact_law([w / 2], [0.0], [[0, 0]], PAPER_LAW)[0, 2] == pytest.approx(
        0.5 * k * w / 2, rel=1e-14
    )
    # w = 0: a step to the full spring-damper
    step = (k, c, 0.0, mu, vc)
    assert contact_law([1e-9], [0.01], [[0, 0]], step)[0, 2] == pytest.approx(
        k * 1e-9 + c * 0.01, rel=1e-14
    )
    # friction: viscous below v_c (linear in v_t), Coulomb above, always against the slip
    fn = k * 3e-3
    slow = contact_law([3e-3], [0.0], [[0.3 * vc, -0.4 * vc]], PAPER_LAW)[0]
    assert slow[:2] == pytest.approx(-mu * fn * np.array([0.3, -0.4]), rel=1e-13)
    fast = contact_law([3e-3], [0.0], [[3.0, 4.0]], PAPER_LAW)[0]
    assert fast[:2] == pytest.approx(-mu * fn * np.array([0.6, 0.8]), rel=1e-13)
    assert contact_law([3e-3], [0.0], [[0.0, 0.0]], PAPER_LAW)[0, :2] == pytest.approx(
        [0.0, 0.0], abs=0
    )


def test_lattice_inertia_is_the_explicit_sum_for_every_even_n(rng):
    worst = 0.0
    for _ in range(200):
        n = int(rng.choice([4, 6, 24, 150, 302, 1200]))
        a, b = rng.uniform(0.02, 0.4, 2)
        phi = rng.uniform(-7, 7)
        s = phi + 2 * np.pi * np.arange(n) / n
        r = ellipse_radius(s, a, b)[0]
        x, y = r * np.cos(s), r * np.sin(s)
        lump = 6.0 / n
        want = lump * np.array([np.sum(y * y), np.sum(x * x), -np.sum(x * y), np.sum(r * r)])
        got = lattice_inertia(a, b, phi, n, 6.0)
        worst = max(worst, float(np.max(np.abs(got - want)) / np.max(np.abs(want))))
    assert worst < 1e-13


def test_lattice_inertia_tends_to_the_angle_mass_model_and_is_exact_for_a_circle():
    model = load_model()
    a, b = 0.35, 0.15
    angle = np.array(model.function("inertia_angle")(a, b, 6.0)).ravel()
    assert angle[:2] == pytest.approx(
        [6.0 * a * b * b / (a + b), 6.0 * a * a * b / (a + b)], rel=1e-12
    )
    errors = []
    for n in (6, 12, 24, 48):
        got = lattice_inertia(a, b, 0.1, n, 6.0)
        errors.append(np.max(np.abs(got[[0, 1, 3]] - angle) / angle))
    assert all(e2 < e1 / 10 for e1, e2 in zip(errors, errors[1:]))  # geometric: aliasing of q^(n/2)
    assert lattice_inertia(a, b, 0.1, 150, 6.0)[[0, 1, 3]] == pytest.approx(angle, rel=1e-13)
    r = 0.25
    assert lattice_inertia(r, r, 0.3, 8, 6.0) == pytest.approx(
        [6 * r * r / 2, 6 * r * r / 2, 0.0, 6 * r * r], abs=1e-15
    )


@pytest.mark.parametrize("n", [4, 24, 150, 152, 600])
def test_lattice_phase_puts_an_element_at_the_lowest_point(n):
    phi = lattice_phase(n)
    assert -math.pi / n < phi <= math.pi / n + 1e-15
    s = 2 * math.pi * np.arange(n) / n + phi
    assert np.min(np.abs(np.sin(s) + 1)) < 1e-14


def test_the_springs_alone_carry_the_weight_at_the_start():
    sc = paper()
    cfg = sc.discrete
    sink = spring_sink(sc, sc.input.b0)
    assert 0 < sink < cfg.transition_width  # the paper's flat bottom spreads the load: 0.9 mm
    start = ring_start(sc)
    s = 2 * math.pi * np.arange(cfg.elements) / cfg.elements + start.phi
    r = ellipse_radius(s, start.a, start.b)[0]
    G = gimbal(start.theta, start.psi)
    z = start.com[2] + r * (np.cos(s) * G[2, 0] + np.sin(s) * G[2, 1]) - cfg.sphere_radius
    spring = contact_law(
        -z,
        np.zeros(cfg.elements),
        np.zeros((cfg.elements, 2)),
        [cfg.contact_stiffness, 0.0, cfg.transition_width, cfg.friction, cfg.critical_velocity],
    )
    weight = sc.ring.mass * GRAVITY * math.cos(math.radians(sc.slope.angle_deg))
    assert spring[:, 2].sum() == pytest.approx(weight, rel=1e-9)
    assert np.min(z) == pytest.approx(-start.sink, abs=1e-15)
    assert start.sink == pytest.approx(sink, abs=1e-10)  # b(0) is b0 + 8e-10 (the impulse's tail)


@pytest.mark.parametrize("tilt", [0.0, 12.0])
def test_the_start_rolls_without_slip_on_the_lowest_sphere(tilt):
    sc = paper(
        **{
            "initial.tilt_deg": tilt,
            "initial.tilt_rate": 0.4,
            "input.kind": "step",
            "input.t0": 0.0,
        }
    )
    start = ring_start(sc)
    G = gimbal(start.theta, start.psi)
    arm = -start.b * G[:, 1] - np.array([0.0, 0.0, sc.discrete.sphere_radius])
    # the material point moves with the body plus the element's radial rate ḃ along −G_y
    v = start.velocity + np.cross(start.omega, arm) - start.db * G[:, 1]
    assert start.db > 0.1  # the step's steepest rate
    assert np.linalg.norm(v) < 1e-14
    assert start.momentum == pytest.approx(
        G
        @ np.diag(
            np.array(lattice_inertia(start.a, start.b, start.phi, 150, 6.0 - 0.01))[[0, 1, 3]]
        )
        @ G.T
        @ start.omega,
        rel=1e-12,
    )


def test_the_window_grows_with_elements_and_flatter_shapes():
    w150 = contact_window(paper())
    assert contact_window(paper(**{"discrete.elements": 600})) > w150
    assert contact_window(paper(), b_range=(0.05, 0.3)) >= w150


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("engine", "bullet", "pybullet, twin"),
        ("contact", "simscape", "paper, pybullet"),
        ("sphere_radius", 0.1, "[0, 0.05]"),
        ("transition_width", -1e-3, "[0, 0.1]"),
        ("critical_velocity", 0.0, "(0, 10]"),
        ("friction", 0.0, "(0, 100]"),
        ("elements", 1202, "[4, 1200]"),
        ("rtol", 0.1, "(0, 0.01]"),
        ("solver_iterations", 0, "[1, 1000]"),
    ],
)
def test_new_settings_reject_out_of_range_values_naming_the_bound(field, value, words):
    with pytest.raises(ValueError) as err:
        DiscreteSettings(**{field: value})
    assert f"discrete.{field}" in str(err.value) and words in str(err.value)


def test_engine_specific_bounds():
    assert DiscreteSettings(engine="twin", elements=4800).elements == 4800
    with pytest.raises(ValueError, match="must be 'paper' on the twin"):
        DiscreteSettings(engine="twin", contact="pybullet")
    with pytest.raises(ValueError, match="'sphere' on the twin"):
        DiscreteSettings(engine="twin", collision_shape="box")
    with pytest.raises(
        ValueError, match=r"friction = 20.0 must lie in \(0, 10\] with contact = 'pybullet'"
    ):
        DiscreteSettings(contact="pybullet", friction=20.0)
    assert DiscreteSettings().step == 6.25e-5 and DiscreteSettings(contact="pybullet").step == 1e-3
