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
    inside the front half-width).  Without smoothing the damped pressure jumps to 0 at the front
    edge, which the trapezoid rule's end point misses by half a panel: about 1/(points - 1) of W
    (the paper's w = 1 mm > delta makes the edge smooth; the other tests hold to 1e-4)."""
    kp, cp = K / SPACING, C / SPACING
    delta = 4e-4
    W, M = linear_law(delta, R, u, kp, cp)
    sink, offset, load = bed(model, W=W, u=u, w=0.0)
    assert sink == pytest.approx(delta, rel=1.5e-2)
    assert offset == pytest.approx(M / W, rel=1.5e-2)
    assert 0 < offset < math.sqrt(2 * R * delta)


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
