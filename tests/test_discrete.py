"""The PyBullet discrete ring (issues 4 and 12): geometry, the common start, shape tracking,
rolling physics on the paper's law, agreement with the engine-free twin, lift-off, PyBullet's own
contact kept for comparison, box corners, the step-by-step API used by the MPC, the CLI.

Rolling tests use the full 150-element ring for one simulated second: with 24 elements the 1 cm
spheres sit 6.7 cm apart and the outer surface is a 24-lobed wheel that hops (measured: 36 % below
the no-slip acceleration), so it cannot test rolling.  The other tests use 24 elements.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from paper import SCENARIOS, circle_straight, paper, short_scenario

from cobra_casadi.cli import main as cli_main
from cobra_casadi.discrete_settings import DiscreteSettings
from cobra_casadi.geometry import ellipse_radius, euler_rates, euler_zxz, gimbal, spin
from cobra_casadi.model import load_model
from cobra_casadi.output import read_csv
from cobra_casadi.scenario import GRAVITY, Scenario
from cobra_casadi.trajectory import CSV_COLUMNS
from cobra_sim.contact import EXTRA_COLUMNS, ring_start
from cobra_sim.ring import DiscreteRing
from cobra_sim.run import scenario_shape, simulate_discrete

SLOPE = math.radians(15.0)


# --- settings and geometry (no PyBullet) -------------------------------------------------------
@pytest.mark.parametrize(
    "field, value, words",
    [
        ("elements", 25, "even"),
        ("elements", 2, "[4, 1200]"),
        ("elements", 16, ">= 18 with contact = 'paper'"),
        ("time_step", 0.0, "(0, 0.01]"),
        ("collision_shape", "cube", "sphere, box"),
        ("friction", 200.0, "(0, 100]"),
        ("position_gain", 1.5, "(0, 1]"),
        ("drop_height", -1.0, "[0, 100]"),
        ("links_per_body", 121, "[1, 120]"),
        ("links_per_body", 0, "[1, 120]"),
        ("friction_anchor", 1, "true or false"),
    ],
)
def test_settings_reject_out_of_range_values_naming_the_bound(field, value, words):
    with pytest.raises(ValueError) as err:
        DiscreteSettings(**{field: value})
    assert f"discrete.{field}" in str(err.value) and words in str(err.value)


def test_the_engine_option_sets_the_bounds_the_table_is_checked_against(tmp_path, capsys):
    """--engine twin on a file that names no engine: the twin's bounds, not PyBullet's."""
    from cobra_casadi.cli import main

    f = tmp_path / "many.toml"
    f.write_text("[discrete]\nelements = 2000\n")
    with pytest.raises(ValueError, match=r"2000 must be an integer in \[4, 1200\] on the pybullet"):
        Scenario.from_toml(f)
    assert Scenario.from_toml(f, engine="twin").discrete.elements == 2000
    f.write_text("[discrete]\nelements = 2\n")
    out = tmp_path / "out"
    assert (
        main(["simulate", str(f), "--model", "discrete", "--engine", "twin", "--out", str(out)])
        == 2
    )
    assert "discrete.elements = 2 must be an integer in [4, 100000] on the twin engine" in (
        capsys.readouterr().err
    )
    assert not out.exists()


def test_scenario_rejects_unknown_discrete_key_listing_valid_ones():
    with pytest.raises(ValueError, match="unknown key.*elemnts.*valid keys: .*elements"):
        Scenario.from_dict({"discrete": {"elemnts": 24}})


def test_ellipse_radius_and_its_partials():
    a, b, s, h = 0.35, 0.15, np.linspace(0, 2 * np.pi, 13), 1e-6
    r, dr_ds, dr_da, dr_db = ellipse_radius(s, a, b)
    assert np.allclose((r * np.cos(s) / a) ** 2 + (r * np.sin(s) / b) ** 2, 1)  # on the ellipse
    assert ellipse_radius(0.0, a, b)[0] == pytest.approx(a) and ellipse_radius(-np.pi / 2, a, b)[
        0
    ] == pytest.approx(b)
    assert np.allclose(
        dr_ds,
        (ellipse_radius(s + h, a, b)[0] - ellipse_radius(s - h, a, b)[0]) / (2 * h),
        atol=1e-6,
    )
    assert np.allclose(
        dr_da,
        (ellipse_radius(s, a + h, b)[0] - ellipse_radius(s, a - h, b)[0]) / (2 * h),
        atol=1e-6,
    )
    assert np.allclose(
        dr_db,
        (ellipse_radius(s, a, b + h)[0] - ellipse_radius(s, a, b - h)[0]) / (2 * h),
        atol=1e-6,
    )


def test_zxz_euler_angles_and_rates_round_trip():
    rng = np.random.default_rng(4)
    for _ in range(20):
        psi, theta, phi = rng.uniform(-3, 3), rng.uniform(0.2, 2.9), rng.uniform(-3, 3)
        R = gimbal(theta, psi) @ spin(phi)
        assert np.allclose(euler_zxz(R), (theta, psi, phi))
        dpsi, dtheta, dphi = rng.normal(size=3)
        n, gz = gimbal(theta, psi)[:, 0], gimbal(theta, psi)[:, 2]
        omega = dpsi * np.array([0, 0, 1.0]) + dtheta * n + dphi * gz
        assert np.allclose(euler_rates(omega, theta, psi), (dtheta, dpsi, dphi))


# --- the ring ----------------------------------------------------------------------------------
@pytest.mark.pybullet
def test_initial_state_is_the_common_start_rolling_without_slip():
    """The hub starts in the twin's state (RingStart): angles and rates of the scenario, the
    lattice phase, the springs' height; the lowest sphere's material point at rest."""
    sc = paper(**{"discrete.elements": 24})
    start = ring_start(sc)
    with DiscreteRing(sc) as ring:
        assert ring.t == 0.0
        x = ring.estimated_state()
        assert x.shape == (8,)
        x0 = sc.initial_state()
        assert np.allclose(x[[0, 1, 3, 4, 5]], x0[[0, 1, 3, 4, 5]], atol=1e-9)
        assert x[2] == pytest.approx(start.phi, abs=1e-12) and abs(start.phi) <= math.pi / 24
        assert np.allclose(x[6:], [0.0, 0.0], atol=1e-9)
        m = ring.measure()
        assert m["com_z"] == pytest.approx(start.com[2], abs=1e-9)
        rc = (
            sc.input.b0 + sc.discrete.sphere_radius
        )  # the elements touch with their sphere's bottom
        assert m["speed"] == pytest.approx(
            sc.initial.spin_rate * rc, rel=1e-6
        )  # v = ω r_c: no slip
        assert m["heading_rate"] == pytest.approx(math.pi / 6) and m[
            "heading_deg"
        ] == pytest.approx(0.0, abs=1e-9)
        assert set(CSV_COLUMNS) | set(EXTRA_COLUMNS) <= set(m)
        # the lowest element's link: its sphere's bottom point is at rest (ḃ(0) = 8e-9 m/s here)
        i = int(np.argmin(np.sin(ring.beta + start.phi)))
        body, link = ring.bodies[i % ring.n_bodies], i // ring.n_bodies
        st = ring.p.getLinkState(body, link, computeLinkVelocity=1, physicsClientId=ring.cid)
        v = np.array(st[6]) + np.cross(st[7], [0.0, 0.0, -sc.discrete.sphere_radius])
        assert np.linalg.norm(v) < 1e-8 * sc.initial.spin_rate


@pytest.mark.pybullet
def test_actuators_track_the_ellipse_fixed_in_the_gimbal_frame():
    """b rises from 0.15 to 0.25 m within 0.3 s: tracking stays under 1 mm and the element
    positions give the inertia of the 'angle' mass model and the semi-axis b through the contact."""
    sc = paper(
        **{"discrete.elements": 24, "input.kind": "step", "input.t0": 0.15, "input.sharpness": 30.0}
    )
    shape = scenario_shape(sc)
    model = load_model()
    with DiscreteRing(sc) as ring:
        for t in np.arange(0.05, 0.301, 0.05):
            ring.step_to(t, shape)
            m = ring.measure()
            assert m["tracking_error_mm"] < 1.0
            b, db, _ = shape(t)
            assert m["b"] == pytest.approx(b)
            a, _, inertia, _ = model.function("posture_angle")(
                b, db, ring.element_mass * 24, sc.ring.perimeter
            )
            assert m["a"] == pytest.approx(float(a))
            inertia = np.array(inertia).ravel()
            # element lumps in G: I1 about the line of nodes (from b), I2 in-plane (from a)
            assert m["I1"] == pytest.approx(inertia[0], rel=0.01)
            assert m["I2"] == pytest.approx(inertia[1], rel=0.01)
        assert ring.max_tracking_error < 1e-3
        assert b > 0.24  # the shape really changed


@pytest.mark.pybullet
@pytest.mark.slow
def test_circle_rolls_straight_down_with_the_no_slip_acceleration():
    """g sin α / (1 + I3/(m r_c²)) with r_c = r + 1 cm, the radius where the spheres touch, on
    the paper's law with a stiff contact (1e6 N/m) that keeps the patch small."""
    sc = circle_straight(**{"discrete.contact_stiffness": 1.0e6, "discrete.contact_damping": 3.0e2})
    traj = simulate_discrete(sc, progress=False)
    t, v = traj.t, traj["speed"]
    keep = t >= 0.2
    accel = np.polyfit(t[keep], v[keep], 1)[0]
    r = sc.input.b0
    rc = r + sc.discrete.sphere_radius
    m = sc.ring.mass
    hub = sc.discrete.hub_mass
    I3 = (m - hub) * r**2
    ideal = GRAVITY * math.sin(SLOPE) / (1 + I3 / (m * rc**2))
    assert ideal == pytest.approx(1.318, abs=0.002)
    assert accel == pytest.approx(ideal, rel=0.02)
    # rolling without slip: CoM speed = spin rate × contact radius (measured within 3.4e-4)
    assert np.allclose(v[keep], traj["spin_rate"][keep] * rc, rtol=0.01)
    # friction pushes up the slope (−x), no sideways force, heading and tilt stay zero
    assert np.mean(traj["friction_x"][keep]) < -0.3 * m * GRAVITY * math.sin(SLOPE)
    assert np.max(np.abs(traj["heading_deg"])) < 0.1 and np.max(np.abs(traj["tilt_deg"])) < 0.1
    assert traj.contact_loss_time is None


@pytest.mark.pybullet
@pytest.mark.slow
def test_normal_force_averages_the_weight_component_while_rolling_straight():
    """The paper's contact (1e4 N/m, 1e3 N s/m, w 1 mm, friction 5, v_c 1e-3 m/s)."""
    sc = circle_straight()
    traj = simulate_discrete(sc, progress=False)
    keep = traj.t >= 0.2
    weight = sc.ring.mass * GRAVITY * math.cos(SLOPE)
    assert np.mean(traj["normal_force"][keep]) == pytest.approx(weight, rel=0.005)
    assert np.all(traj["contacts"][keep] >= 1.0)
    assert traj.stats["max_tracking_error_mm"] < 1.0
    assert traj.contact_loss_time is None
    assert np.min(traj["window_clearance_mm"]) > 0


@pytest.mark.pybullet
def test_a_dropped_ring_is_flagged_as_lifted_off_and_falls_with_gravity():
    sc = paper(
        **{
            "discrete.elements": 24,
            "discrete.drop_height": 0.05,
            "run.duration": 0.2,
            "run.output_dt": 0.01,
        }
    )
    traj = simulate_discrete(sc, progress=False)
    assert traj.contact_loss_time == pytest.approx(0.0)
    airborne = traj.t < 0.08  # 5 cm takes sqrt(2·0.05/(g cos α)) = 0.102 s
    assert np.all(traj["lift_off"][airborne] == 1.0) and np.all(
        traj["normal_force"][airborne] == 0.0
    )
    assert np.all(traj["contacts"][airborne] == 0.0)
    # free fall: CoM = CoM₀ + v₀ t + ½ g t², g tilted by the slope
    g = GRAVITY * np.array([math.sin(SLOPE), 0.0, -math.cos(SLOPE)])
    k = int(np.argmin(np.abs(traj.t - 0.07)))
    v0 = np.array([traj["speed"][0], 0.0, 0.0])
    com0 = np.array([traj[c][0] for c in ("com_x", "com_y", "com_z")])
    expected = com0 + v0 * traj.t[k] + 0.5 * g * traj.t[k] ** 2
    assert np.allclose([traj[c][k] for c in ("com_x", "com_y", "com_z")], expected, atol=1e-3)
    assert traj["lift_off"][-1] == 0.0 and traj["contacts"][-1] >= 1  # landed


@pytest.mark.pybullet
def test_step_to_rounds_to_whole_steps_and_rejects_going_back():
    sc = paper(**{"discrete.elements": 24})
    shape = scenario_shape(sc)
    with DiscreteRing(sc) as ring:
        dt = sc.discrete.step
        ring.step_to(10.4 * dt, shape)
        assert ring.t == pytest.approx(10 * dt)
        with pytest.raises(ValueError, match="lies before"):
            ring.step_to(0.0, shape)
        with pytest.raises(ValueError, match="commanded b = 0.5 m is outside the feasible band"):
            ring.step_to(0.05, lambda t: (0.5, 0.0, 0.0))
        x = ring.estimated_state()
        assert np.all(np.isfinite(x))
        # rolled down the slope at the spheres' rolling speed, φ̇₀ (b₀ + r_s) = 1.005 m/s
        # (measured 1.017 m/s over these 0.6 ms: the 24-gon's lowest vertex leads a little)
        v = x[6] / ring.t
        roll = sc.initial.spin_rate * (sc.input.b0 + sc.discrete.sphere_radius)
        assert v == pytest.approx(roll, rel=0.03) and abs(x[7]) < 1e-4


@pytest.mark.pybullet
def test_simulate_discrete_and_the_cli_write_the_trajectory_columns(tmp_path):
    sc_path = short_scenario(tmp_path, duration=0.1, elements=24)
    assert (
        cli_main(
            [
                "simulate",
                str(sc_path),
                "--model",
                "discrete",
                "--out",
                str(tmp_path / "out"),
                "--quiet",
            ]
        )
        == 0
    )
    cols = read_csv(tmp_path / "out" / "trajectory.csv")
    assert list(cols)[: len(CSV_COLUMNS)] == list(CSV_COLUMNS)
    for extra in EXTRA_COLUMNS:
        assert extra in cols
    assert len(cols["t"]) == 11 and cols["t"][-1] == pytest.approx(0.1)
    assert np.all(cols["tracking_error_mm"] < 1.0)
    for png in (
        "heading.png",
        "tilt.png",
        "speed.png",
        "normal_force.png",
        "com_path.png",
        "input.png",
    ):
        assert (tmp_path / "out" / png).stat().st_size > 1000


@pytest.mark.pybullet
@pytest.mark.slow
def test_full_size_paper_run_stays_on_the_ground_and_its_first_second_is_the_twin_s():
    """The paper scenario on the default 150-element ring (what `make validate` runs) tracks the
    shape and stays on the ground; and the same ring, start and law in two engines, PyBullet's
    articulated bodies, motors and welds and the twin's one-body ODE, agree over the first
    second (before the impulse at 2 s; one PyBullet run serves both checks)."""
    sc = paper()
    traj = simulate_discrete(sc, progress=False)
    assert traj.stats["elements"] == 150 and traj.stats["bodies"] == 6  # 25 elements per body
    assert traj.stats["max_tracking_error_mm"] < 1.0
    assert traj.stats["max_weld_error_mm"] < 0.1  # the welded hubs move as one
    assert traj.contact_loss_time is None
    assert np.min(traj["normal_force"]) > 0
    weight = sc.ring.mass * GRAVITY * math.cos(SLOPE)
    assert np.mean(traj["normal_force"][1:]) == pytest.approx(weight, rel=0.02)
    assert traj["b"].max() == pytest.approx(0.25, abs=1e-3)
    assert traj["com_x"][-1] > 5.0  # rolled down the slope
    # the twin's first second only: the comparison ends there
    twin_sc = sc.with_updates({"discrete.engine": "twin", "run.duration": 1.0})
    twin = simulate_discrete(twin_sc, progress=False)
    names = ("t", "heading_deg", "tilt_deg", "speed", "contacts", "normal_force")
    pybullet, twin = ({k: run[k][run["t"] <= 1.0 + 1e-9] for k in names} for run in (traj, twin))
    np.testing.assert_allclose(pybullet["t"], twin["t"], rtol=0, atol=1e-9)
    assert pybullet["t"][-1] == pytest.approx(1.0)
    dh = pybullet["heading_deg"] - twin["heading_deg"]
    assert np.sqrt(np.mean(dh**2)) < 0.1 and np.max(np.abs(dh)) < 0.2
    assert np.sqrt(np.mean((pybullet["tilt_deg"] - twin["tilt_deg"]) ** 2)) < 0.1
    assert pybullet["speed"][-1] == pytest.approx(twin["speed"][-1], rel=0.01)
    assert np.mean(pybullet["contacts"]) == pytest.approx(np.mean(twin["contacts"]), rel=0.05)
    assert np.mean(pybullet["normal_force"]) == pytest.approx(
        np.mean(twin["normal_force"]), rel=0.005
    )


@pytest.mark.pybullet
@pytest.mark.slow
def test_pybullet_agrees_with_the_twin_with_b_held_near_a_circle():
    """b held at 0.25 m (a = 0.26 m), where the ring rolls on three to four elements: at
    0.125 ms PyBullet kept a tilt wobble going that the twin damps (1.5 s: heading 0.98° RMS,
    1.9° at most from the twin, tilt rate swinging 0.30 rad/s peak to peak from 1 s against the
    twin's 0.09); the default step follows the twin (0.07° RMS, 0.15° at most, 0.097 rad/s)."""
    sc = Scenario.from_toml(SCENARIOS / "paper_no_input.toml").with_updates(
        {"input.b0": 0.25, "run.duration": 1.5, "run.output_dt": 0.002}
    )
    pybullet = simulate_discrete(sc, progress=False)
    twin = simulate_discrete(sc.with_updates({"discrete.engine": "twin"}), progress=False)
    dh = pybullet["heading_deg"] - twin["heading_deg"]
    assert np.sqrt(np.mean(dh**2)) < 0.15 and np.max(np.abs(dh)) < 0.3
    assert np.sqrt(np.mean((pybullet["tilt_deg"] - twin["tilt_deg"]) ** 2)) < 0.1
    late = pybullet["t"] >= 1.0
    wobble, damped = np.ptp(pybullet["tilt_rate"][late]), np.ptp(twin["tilt_rate"][late])
    assert wobble == pytest.approx(damped, rel=0.2)


@pytest.mark.pybullet
@pytest.mark.slow
def test_the_actuators_lose_the_shape_where_the_pointed_ends_need_more_than_max_force():
    """An element swinging round the pointed end of the ellipse moves on r(s) with
    r'' = a (1 − a²/b²): its actuator must pull it in with m_e (a³/b²) φ̇², 182 N on a flat
    ring (b = 0.10 m) spinning at 30 rad/s.  With max_force 25 % above that the actuators track
    the shape exactly; 20 % below it they fall centimetres behind within a few steps (what
    mpc.limits.actuator_force_frac keeps the controller away from, through the safety filter)."""
    b, spin_rate = 0.10, 30.0
    sc = Scenario.from_toml(SCENARIOS / "paper_no_input.toml")
    cfg = sc.discrete
    a = load_model().semi_axis_a(b, sc.ring.perimeter)[0]
    end_load = (sc.ring.mass - cfg.hub_mass) / cfg.elements * a**3 / b**2 * spin_rate**2
    assert end_load == pytest.approx(182.0, abs=1.0)
    base = {
        "input.b0": b,
        "initial.spin_rate": spin_rate,
        "run.duration": 0.05,
        "run.output_dt": 0.005,
    }
    strong, weak = (
        simulate_discrete(sc.with_updates({**base, "discrete.max_force": f * end_load}), False)
        for f in (1.25, 0.8)
    )
    assert strong.stats["max_tracking_error_mm"] < 0.01
    assert weak.stats["max_tracking_error_mm"] > 5.0


@pytest.mark.pybullet
def test_pybullets_own_contact_stays_for_comparison():
    sc = paper(**{"discrete.elements": 24, "discrete.contact": "pybullet", "run.duration": 0.1})
    traj = simulate_discrete(sc, progress=False)
    assert traj.stats["contact"] == "pybullet" and traj.stats["time_step_s"] == 1e-3
    assert np.all(traj["contacts"][1:] >= 1) and np.all(np.isnan(traj["window_clearance_mm"]))
    assert np.mean(traj["normal_force"][1:]) == pytest.approx(
        6.0 * GRAVITY * math.cos(SLOPE), rel=0.1
    )


@pytest.mark.pybullet
def test_box_elements_touch_with_their_corners_on_the_paper_law():
    sc = paper(**{"discrete.collision_shape": "box", "run.duration": 0.1})
    traj = simulate_discrete(sc, progress=False)
    weight = 6.0 * GRAVITY * math.cos(SLOPE)
    assert traj.stats["window"] == 12
    assert np.mean(traj["normal_force"][1:]) == pytest.approx(weight, rel=0.05)
    assert np.min(traj["contacts"][1:]) >= 2  # corners, two per element at least
    assert traj.contact_loss_time is None
