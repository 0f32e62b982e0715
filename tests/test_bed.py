"""The contact patch as a Kelvin–Voigt bed (derivation/patch.py): closed forms of the linear law,
symmetry, the exact element sum, the lattice spacing, and the compiled C against the SX."""

import math

import numpy as np
import pytest

from cobra_derivation import discrete

#: The paper's ring at the contact: b, a, element law (k, c, w), elements.
B, A, N = 0.15, 0.30, 150
K, C, W_SMOOTH = 1e4, 1e3, 1e-3
SPACING = 2 * math.pi * B / N
R = A * A / B  # upright
LOAD = 57.0


def bed(model, W=LOAD, R=R, u=3.0, k=K, c=C, w=W_SMOOTH):
    out = model.function("patch_bed")(W, R, u, k / SPACING, c / SPACING, w)
    return [float(v) for v in out]


def linear_law(delta, R, u, kp, cp):
    """W and its moment of the linear law (w = 0) in closed form: front edge a = sqrt(2 R delta),
    rear edge where k'd + c'u x/R = 0, at distance -u tau + sqrt(u^2 tau^2 + a^2)."""
    tau = cp / kp
    a = math.sqrt(2 * R * delta)
    b = -u * tau + math.sqrt(u * u * tau * tau + a * a)
    W = kp * (delta * (a + b) - (a**3 + b**3) / (6 * R) + tau * u * (a * a - b * b) / (2 * R))
    M = kp * (
        delta * (a * a - b * b) / 2 - (a**4 - b**4) / (8 * R) + tau * u * (a**3 + b**3) / (3 * R)
    )
    return W, M


def test_spring_only_sink_is_the_closed_form_and_has_no_offset(model):
    """c = 0, w = 0: W = k' (4/3) delta sqrt(2 R delta), a symmetric patch."""
    sink, offset, load = bed(model, c=0.0, w=0.0)
    kp = K / SPACING
    assert sink == pytest.approx((3 * LOAD / (4 * kp * math.sqrt(2 * R))) ** (2 / 3), rel=1e-4)
    assert abs(offset) < 1e-12 and load == pytest.approx(LOAD, rel=1e-9)


@pytest.mark.parametrize("u", [0.0, 3.0])
def test_without_damping_there_is_no_rolling_resistance(model, u):
    """With the smoothing and at any speed, a spring bed's load stays centred."""
    sink, offset, load = bed(model, u=u, c=0.0)
    assert abs(offset) < 1e-12 and sink > W_SMOOTH / 2 and load == pytest.approx(LOAD, rel=1e-9)
    # at rest the damper does nothing either
    assert abs(bed(model, u=0.0)[1]) < 1e-12


@pytest.mark.parametrize("u", [0.3, 1.0, 3.5])
def test_the_damped_linear_law_matches_its_closed_form(model, u):
    """w = 0: the sink and the centre of pressure of the closed form (front-loaded: e > 0, and
    inside the front half-width).  The pressure is quadratic between the rear root and the front
    edge, where it jumps to 0: Gauss points on that piece integrate it exactly."""
    kp, cp = K / SPACING, C / SPACING
    delta = 4e-4
    W, M = linear_law(delta, R, u, kp, cp)
    sink, offset, load = bed(model, W=W, u=u, w=0.0)
    assert sink == pytest.approx(delta, rel=1e-10)
    assert offset == pytest.approx(M / W, rel=1e-10)
    assert 0 < offset < math.sqrt(2 * R * delta)


@pytest.mark.parametrize("u", [-2.0, 0.0, 0.5, 3.0])
@pytest.mark.parametrize("w", [0.0, 2e-4, 1e-3, 5e-3])
def test_the_bed_is_its_integral_to_rounding(model, u, w):
    """Whatever the pieces (the smoothing's cut d = w inside the span or beyond it, the rear
    root behind or, spinning backwards, ahead): the load and its moment at the returned sink
    are those of a fine trapezoid rule of the law."""
    kp, cp = K / SPACING, C / SPACING
    sink, offset, load = bed(model, u=u, w=w)
    x = np.linspace(-1, 1, 400_001) * math.sqrt(2 * R * sink)
    d = sink - x * x / (2 * R)
    z = np.clip(d / w, 0, 1) if w > 0 else (d > 0).astype(float)
    p = np.maximum(z * z * (3 - 2 * z) * (kp * d + cp * u * x / R), 0)
    assert load == pytest.approx(LOAD, rel=1e-12)
    assert np.trapezoid(p, x) == pytest.approx(LOAD, rel=1e-5)
    assert np.trapezoid(p * x, x) / LOAD == pytest.approx(offset, rel=1e-4, abs=1e-9)
    assert offset * u >= 0  # the load leans the way the material comes from


def test_the_bed_is_the_phase_average_of_the_element_sum(model):
    """Elements every ds = 2 pi b/N, each with the law (k, c, w): averaged over their phase, the
    sum of their forces and moments is the bed's integral at the same sink."""
    u = 3.0
    sink, offset, load = bed(model, u=u)
    loads, moments = [], []
    for xi in np.linspace(0, 1, 256, endpoint=False):
        x = (np.arange(-20, 21) + xi) * SPACING
        d = sink - x * x / (2 * R)
        z = np.clip(d / W_SMOOTH, 0, 1)
        f = np.maximum(z * z * (3 - 2 * z) * (K * d + C * u * x / R), 0)
        loads.append(f.sum())
        moments.append((f * x).sum())
    assert np.mean(loads) == pytest.approx(LOAD, rel=2e-3)
    assert np.mean(moments) / np.mean(loads) == pytest.approx(offset, rel=5e-3)
    # with only a few elements loaded at once, the instantaneous load swings with the phase
    assert np.ptp(loads) / LOAD > 0.02


def test_the_lattice_spacing_at_the_contact_is_2_pi_b_over_n():
    """Neighbouring elements at hub angles -pi/2 +- d_beta/2 on the ellipse are b d_beta apart
    (r = b and r' = 0 there), to O(d_beta^2); the mean spacing P/N is 70 % larger here."""
    radius = discrete._radius_functions()
    dbeta = 2 * math.pi / N
    pts = []
    for s in (-math.pi / 2 - dbeta / 2, -math.pi / 2 + dbeta / 2):
        r = float(radius(s, A, B)[0])
        pts.append(np.array([r * math.cos(s), r * math.sin(s)]))
    gap = float(np.linalg.norm(pts[1] - pts[0]))
    assert gap == pytest.approx(SPACING, rel=dbeta**2)


def test_the_rolling_resistance_couple_resists_the_spin(model):
    """(-e g1) x W e_z: for a positive spin the load is ahead (along -g1) and the couple about g3
    is negative; the pivot part is the tilted normal force's lever e W cos(theta)."""
    f = model.function("patch_rolling_resistance")
    for tilt in (0.0, 0.1, -0.2):
        theta = math.pi / 2 + tilt
        couple, sink, offset = (
            np.array(v).ravel() for v in f(LOAD, A, B, theta, 20.0, N, K, C, W_SMOOTH)
        )
        assert offset[0] > 0
        np.testing.assert_allclose(
            couple,
            [0, offset[0] * LOAD * math.cos(theta), -offset[0] * LOAD * math.sin(theta)],
            rtol=1e-12,
            atol=1e-15,
        )
        assert offset[0] == pytest.approx(
            bed(model, R=R / math.sin(theta), u=B * 20.0)[1], rel=1e-12
        )
    # the paper ring at 20 rad/s: e of 10-15 mm, M_rr of the 0.6-0.8 N m measured on the twin
    assert 0.010 < offset[0] < 0.015


def pivot(model, ftl, spin=20.0, vc=10.0, c=C, tilt=0.0):
    """patch_pivot's (couple, slip, force) for an upright ring rolling straight (no tilt or
    heading rate) at ``spin``, the bed's load at W = LOAD, the no-slip demand (0, ftl)."""
    theta = math.pi / 2 + tilt
    Rt, u = R / math.sin(theta), B * spin
    sink = bed(model, R=Rt, u=u, c=c)[0]
    out = model.function("patch_pivot")(
        theta,
        0,
        0,
        spin,
        A,
        B,
        0,
        0,
        0,
        ftl,
        sink,
        Rt,
        u,
        K / SPACING,
        c / SPACING,
        W_SMOOTH,
        5.0,
        vc,
    )
    return [np.array(v).ravel() for v in out]


@pytest.mark.parametrize("ftl", [10.0, -4.0])
def test_the_lateral_friction_acts_at_the_centre_of_pressure(model, ftl):
    """In the law's viscous range (v_c far above every slip) the friction is proportional to
    the load, so a lateral demand F acts at the bed's centre of pressure, e ahead of the lowest
    point along the travel (-g1): its moment about that point is (-e g1) x F lat = -e F e_z.
    The pivot's load must sit on the side the bed's damping puts it (it sat on the other once:
    the patch model's heading was then 3.2 deg RMS from the twin's on the paper pair, 0.47
    deg after)."""
    couple, slip, force = pivot(model, ftl)
    e = bed(model, u=B * 20.0)[1]
    assert force == pytest.approx([0.0, ftl], abs=1e-9 * abs(ftl))
    assert couple[0] == 0 and couple[2] == pytest.approx(0, abs=1e-15)  # upright: (0, 1, 0) mz
    assert couple[1] == pytest.approx(-e * ftl, rel=2e-3)  # 101 points against the bed's 201
    assert abs(slip[1]) < 10.0  # in the viscous range indeed
    # without damping the patch is symmetric and a lateral force has no moment about its centre
    couple, _, _ = pivot(model, ftl, c=0.0)
    assert abs(couple[1]) < 1e-6 * abs(ftl)


def test_compiled_c_and_sx_agree(model, rng):
    for name in ("patch_bed", "patch_rolling_resistance"):
        f_c, f_sx = model.function(name), model.sx(name)
        for _ in range(10):
            if name == "patch_bed":
                args = [
                    rng.uniform(20, 80),
                    rng.uniform(0.3, 2),
                    rng.uniform(0, 4),
                    K / SPACING,
                    C / SPACING * rng.uniform(0, 2),
                    rng.uniform(0, 2e-3),
                ]
            else:
                args = [
                    rng.uniform(20, 80),
                    A,
                    rng.uniform(0.1, 0.2),
                    math.pi / 2 + rng.normal(0, 0.2),
                    rng.uniform(0, 25),
                    N,
                    K * rng.uniform(1, 10),
                    C,
                    W_SMOOTH,
                ]
            for c, s in zip(f_c.call(args), f_sx.call(args)):
                np.testing.assert_allclose(np.array(c), np.array(s), rtol=1e-12, atol=1e-15)


#: patch_pivot's inputs (PIVOT_INPUTS order) at t = 1.5 s and 1.8 s of the patch model's paper
#: run, where a zero of the slip field lies inside the loaded span: the friction turns within
#: about 2 mm there, and nodes that missed it once put the couple 100 % off.
HARD_PIVOTS = [
    [1.505514, 0.055066, -0.028658, 11.485051, 0.338841, 0.152659, -0.017477, 0.026236,
     11.291575, 2.98967, 0.000631, 0.753693, 1.753299, 1563825.69, 156382.569, 1e-3, 5.0, 1e-3],
    [1.53954, 0.191421, 0.052909, 10.626626, 0.310307, 0.191997, -0.251164, 0.31985,
     4.955249, 2.695039, 0.0007, 0.501766, 2.040285, 1243414.61, 124341.461, 1e-3, 5.0, 1e-3],
]  # fmt: skip


def _pivot_cases(model, rng):
    cases = [list(v) for v in HARD_PIVOTS]
    for _ in range(6):
        theta = math.pi / 2 + rng.uniform(-0.2, 0.2)
        b = rng.uniform(0.13, 0.2)
        spin = rng.uniform(4, 20)
        Rt, u = A * A / b / math.sin(theta), b * spin
        k, c = K * 10 ** rng.uniform(0, 2), C * 10 ** rng.uniform(-1, 0)
        spacing = 2 * math.pi * b / N
        sink = float(model.function("patch_bed")(LOAD, Rt, u, k / spacing, c / spacing, 1e-3)[0])
        demand = rng.uniform(-0.4, 0.4, 2) * 5.0 * LOAD
        rates = [rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), spin]
        shape = [A, b, rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)]
        law = [sink, Rt, u, k / spacing, c / spacing, 1e-3, 5.0, 1e-3]
        cases.append([theta, *rates, *shape, *demand, *law])
    return cases


def _dense_friction(args, slip, points=40_001):
    """(force [along g1, lateral], moment about the lowest point) of the law over the patch
    by the trapezoid rule on the exact element kinematics (discrete._radius_functions)."""
    th, dth, dps, dph, a, b, da, db = args[:8]
    delta, Rt, u, kp, cp, w, mu, vc = args[10:]
    radius = discrete._radius_functions().map(points)
    x = np.linspace(-1, 1, points) * math.sqrt(2 * Rt * delta)  # along g1; forward is -x
    s = -math.pi / 2 + x / b
    r, r_s, r_a, r_b = (np.array(v).ravel() for v in radius(s[None, :], a, b))
    e = np.vstack([np.cos(s), np.sin(s), 0 * s])
    omega = np.array([dth, dps * math.sin(th), dps * math.cos(th) + dph])
    vel = np.cross(omega[:, None], r * e, axis=0) + (r_s * dph + r_a * da + r_b * db) * e
    vel -= np.cross(omega, [0, -b, 0])[:, None] + np.array([0, -db, 0])[:, None]  # - v(-pi/2)
    lateral = np.array([0, math.cos(th), -math.sin(th)])
    v1, vl = slip[0] + vel[0], slip[1] + lateral @ vel
    d = delta - x * x / (2 * Rt)
    z = np.clip(d / w, 0, 1)
    p = np.maximum(z * z * (3 - 2 * z) * (kp * d + cp * u * (-x) / Rt), 0)
    scale = -mu * p / np.maximum(np.hypot(v1, vl), vc)
    force = [np.trapezoid(scale * v1, x), np.trapezoid(scale * vl, x)]
    return np.array(force), np.trapezoid(x * scale * vl, x)


def test_the_pivot_is_its_friction_integral(model, rng):
    """At the slip patch_pivot returns, the law's friction over the patch, integrated finely on
    the exact kinematics, is the demanded force (to 1e-3 of mu W) and its moment is the pivot
    couple (to 0.2 %; 8 points per piece give at most 0.11 % on these cases, 6 gave 0.5 %): the
    nodes follow the field's sharp turns, and its interpolant is the kinematics."""
    f = model.function("patch_pivot")
    for args in _pivot_cases(model, rng):
        couple, slip, force = (np.array(v).ravel() for v in f(*args))
        np.testing.assert_allclose(force, args[8:10], rtol=1e-9, atol=1e-9)
        dense, moment = _dense_friction(args, slip)
        mu_w = 5.0 * np.trapezoid(*_load_profile(args))
        np.testing.assert_allclose(dense, args[8:10], atol=1e-3 * mu_w)
        bound = 2e-3 * abs(moment) + 1e-5 * mu_w * math.sqrt(2 * args[11] * args[10])
        direction = np.array([0, math.sin(args[0]), math.cos(args[0])])  # e_z in G
        np.testing.assert_allclose(couple, moment * direction, atol=bound)


def _load_profile(args, points=40_001):
    delta, Rt, u, kp, cp, w = args[10:16]
    x = np.linspace(-1, 1, points) * math.sqrt(2 * Rt * delta)
    d = delta - x * x / (2 * Rt)
    z = np.clip(d / w, 0, 1)
    return np.maximum(z * z * (3 - 2 * z) * (kp * d + cp * u * x / Rt), 0), x


def test_the_refining_passes_find_the_cold_solution(model, rng):
    """The couple's later passes refine the sink and slip of the previous pass: from the cold
    solution itself they stay there, and from a demand 2 % off they reach the cold solution of
    the new demand (the passes move it by less)."""
    pivot, refine = model.function("patch_pivot"), model.function("patch_pivot_refine")
    for args in _pivot_cases(model, rng):
        cold = [np.array(v).ravel() for v in pivot(*args)]
        again = [np.array(v).ravel() for v in refine(cold[1], *args)]
        for c_, a_ in zip(cold, again):  # slips to 1e-9 m/s, a millionth of v_c
            np.testing.assert_allclose(a_, c_, rtol=1e-6, atol=1e-9)
        moved = list(args)
        moved[8], moved[9] = args[8] * 1.02, args[9] * 0.98
        from_old = [np.array(v).ravel() for v in refine(cold[1], *moved)]
        # Newton from a 2 % move: at worst 4e-5 N of force after 3 steps, 4e-9 after 4
        for c_, a_, atol in zip(pivot(*moved), from_old, (1e-6, 1e-8, 1e-6 * 5.0 * LOAD)):
            np.testing.assert_allclose(a_, np.array(c_).ravel(), rtol=0, atol=atol)
    rr, rr_refine = (
        model.function("patch_rolling_resistance"),
        model.function("patch_rolling_resistance_refine"),
    )
    args = [LOAD, A, B, math.pi / 2 - 0.1, 20.0, N, K, C, W_SMOOTH]
    cold = [np.array(v).ravel() for v in rr(*args)]
    moved = [LOAD * 1.02, *args[1:]]
    for c_, a_ in zip(rr(*moved), rr_refine(cold[1], *moved)):
        np.testing.assert_allclose(np.array(a_).ravel(), np.array(c_).ravel(), rtol=1e-10)


def test_compiled_c_and_sx_agree_on_the_friction(model, rng):
    cases = _pivot_cases(model, rng)
    for name in ("patch_pivot", "patch_pivot_refine"):
        f_c, f_sx = model.function(name), model.sx(name)
        for args in cases:
            args = ([[-0.005, 0.001]] if name.endswith("refine") else []) + args
            for c, s in zip(f_c.call(args), f_sx.call(args)):
                np.testing.assert_allclose(np.array(c), np.array(s), rtol=1e-10, atol=1e-13)
