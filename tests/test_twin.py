"""The engine-free twin of the discrete ring (issue 12): conservation in free flight, no slip at
the start, tolerance convergence, the no-slip rolling limit, the continuum limit, the CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest
from paper import circle_straight, short_scenario
from paper import paper as paper_impulse

from cobra_build import REPO
from cobra_casadi.cli import main as cli_main
from cobra_casadi.geometry import ellipse_radius, gimbal
from cobra_casadi.output import read_csv
from cobra_casadi.scenario import GRAVITY, Scenario
from cobra_casadi.simulate import simulate
from cobra_casadi.trajectory import CSV_COLUMNS
from cobra_casadi.validation import continuum_scenario
from cobra_sim.contact import EXTRA_COLUMNS
from cobra_sim.run import scenario_shape
from cobra_sim.twin import SAMPLE_DT, TwinRing, WindowTooSmall, simulate_twin

SLOPE = math.radians(15.0)


def paper(**updates) -> Scenario:
    """The paper's impulse scenario on the twin."""
    return paper_impulse(**{"discrete.engine": "twin", **updates})


def element_positions(ring: TwinRing) -> np.ndarray:
    """World positions (N × 3) of the twin's point masses, from its state alone."""
    theta, psi, phi = ring.x[:3]
    s = 2 * math.pi * np.arange(ring.n) / ring.n + phi
    from cobra_casadi.model import load_model

    aa = float(load_model().function("semi_axis_a")(ring.b, ring.scenario.ring.perimeter)[0])
    r = ellipse_radius(s, aa, ring.b)[0]
    G = gimbal(theta, psi)
    return ring.x[3:6] + (r * np.cos(s))[:, None] * G[:, 0] + (r * np.sin(s))[:, None] * G[:, 1]


def momenta_by_finite_differences(sc: Scenario, times, h=1e-3):
    """Linear momentum and angular momentum about the CoM from fourth-order central
    differences of the element positions (and the hub's), at ``times``; and the twin's state."""
    shape = scenario_shape(sc)
    ring = TwinRing(sc)
    lump = (sc.ring.mass - sc.discrete.hub_mass) / ring.n
    out = []
    for t in times:
        samples = {}
        for k in (-2, -1, 0, 1, 2):
            ring.step_to(t + k * h, shape)
            samples[k] = (element_positions(ring), ring.x.copy())
        weights = {-2: 1, -1: -8, 1: 8, 2: -1}
        velocity = sum(w * samples[k][0] for k, w in weights.items()) / (12 * h)
        com_velocity = sum(w * samples[k][1][3:6] for k, w in weights.items()) / (12 * h)
        mid, state = samples[0]
        momentum = lump * velocity.sum(axis=0) + sc.discrete.hub_mass * com_velocity
        H = lump * np.cross(mid - state[3:6], velocity).sum(axis=0)
        out.append((momentum, H, state))
    return out


def test_free_flight_keeps_momentum_and_angular_momentum_while_the_shape_changes():
    """Dropped 1 m, the impulse moved into the flight (b 0.15 -> 0.25 -> 0.15 m in 0.3 s): the
    momentum follows gravity, H stays put, both read off the point masses' own motion."""
    sc = paper(
        **{
            "discrete.drop_height": 1.0,
            "input.t0": 0.15,
            "input.sharpness": 40.0,
            "discrete.rtol": 1e-10,
            "discrete.atol": 1e-12,
        }
    )
    g = GRAVITY * np.array([math.sin(SLOPE), 0.0, -math.cos(SLOPE)])
    ring0 = TwinRing(sc)
    H0, v0 = ring0.x[9:12].copy(), ring0.x[6:9].copy()
    checks = momenta_by_finite_differences(sc, [0.05, 0.15, 0.3])
    for t, (momentum, H, state) in zip([0.05, 0.15, 0.3], checks):
        assert momentum == pytest.approx(sc.ring.mass * (v0 + g * t), rel=1e-6, abs=1e-6)
        assert np.linalg.norm(H - H0) < 1e-5 * np.linalg.norm(H0)
        assert state[9:12] == pytest.approx(H0, rel=1e-12)
    assert ring0.lift_off_time is None  # nothing to judge before the first step
    ring0.step_to(0.3, scenario_shape(sc))
    assert ring0.lift_off_time == pytest.approx(SAMPLE_DT)  # in the air from the first sample


def test_a_rigid_circle_spinning_in_free_flight_keeps_H_to_the_tolerance():
    sc = Scenario.from_toml(REPO / "scenarios" / "circle.toml").with_updates(
        {
            "discrete.engine": "twin",
            "discrete.drop_height": 5.0,
            "initial.tilt_rate": 1.0,
            "discrete.rtol": 1e-9,
            "discrete.atol": 1e-11,
        }
    )
    H0 = TwinRing(sc).x[9:12].copy()
    for _, H, _ in momenta_by_finite_differences(sc, [0.2, 0.6]):
        assert np.linalg.norm(H - H0) < 1e-5 * np.linalg.norm(H0)


def test_the_lowest_contact_point_does_not_slip_at_the_start():
    """The material point of the lowest sphere, followed from the twin's own motion (its
    element's position plus a point of the sphere turning with the body), starts at rest."""
    for updates in ({}, {"initial.tilt_deg": 10.0, "input.kind": "step", "input.t0": 0.0}):
        sc = paper(**updates, **{"discrete.rtol": 1e-12, "discrete.atol": 1e-14})
        shape = scenario_shape(sc)
        ring = TwinRing(sc)
        lowest = int(np.argmin(element_positions(ring)[:, 2]))
        R0 = gimbal(*ring.x[:2]) @ np.array(
            [
                [math.cos(ring.x[2]), -math.sin(ring.x[2]), 0],
                [math.sin(ring.x[2]), math.cos(ring.x[2]), 0],
                [0, 0, 1],
            ]
        )
        in_body = R0.T @ np.array([0.0, 0.0, -sc.discrete.sphere_radius])
        path = []
        h = 2e-6  # the friction builds up from zero slip: the point creeps at mm/s within 0.1 ms
        for t in (0, 1, 2):
            ring.step_to(t * h, shape)
            c, s_ = math.cos(ring.x[2]), math.sin(ring.x[2])
            R = gimbal(*ring.x[:2]) @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
            path.append(element_positions(ring)[lowest] + R @ in_body)
        velocity = (-3 * path[0] + 4 * path[1] - path[2]) / (2 * h)
        assert np.linalg.norm(velocity) < 1e-4, velocity  # the CoM moves at 1 m/s


@pytest.mark.slow
def test_heading_at_4_s_moves_less_than_a_hundredth_of_a_degree_from_rtol_1e6_to_1e9():
    runs = [
        simulate_twin(paper(**{"discrete.rtol": r, "discrete.atol": a}), progress=False)
        for r, a in ((1e-6, 1e-8), (1e-9, 1e-11))
    ]
    assert abs(runs[0]["heading_deg"][-1] - runs[1]["heading_deg"][-1]) < 0.01
    assert np.max(np.abs(runs[0]["heading_deg"] - runs[1]["heading_deg"])) < 0.01
    assert runs[0].contact_loss_time is None and runs[0].stats["min_window_clearance_mm"] > 0


def test_a_stiff_circle_rolls_with_the_no_slip_acceleration_of_its_outer_radius():
    """g sin α / (1 + I3/(m r_c²)), r_c = r + r_s: a stiff contact (small patch), small v_c."""
    sc = circle_straight(
        **{
            "discrete.engine": "twin",
            "discrete.contact_stiffness": 1e6,
            "discrete.contact_damping": 3e2,
            "discrete.critical_velocity": 1e-4,
        }
    )
    traj = simulate_twin(sc, progress=False)
    keep = traj.t >= 0.2
    accel = np.polyfit(traj.t[keep], traj["speed"][keep], 1)[0]
    r = sc.input.b0
    rc = r + sc.discrete.sphere_radius
    I3 = (sc.ring.mass - sc.discrete.hub_mass) * r**2
    ideal = GRAVITY * math.sin(SLOPE) / (1 + I3 / (sc.ring.mass * rc**2))
    assert accel == pytest.approx(ideal, rel=0.01)
    # rolling without slip on r_c (measured 2e-4)
    ratio = traj["speed"][keep] / (traj["spin_rate"][keep] * rc)
    assert np.max(np.abs(ratio - 1)) < 1e-3
    assert traj.contact_loss_time is None
    assert (
        np.max(np.abs(traj["heading_deg"])) < 1e-4 and np.max(np.abs(traj["tilt_deg"])) < 1e-4
    )  # symmetric: no turn
    assert np.mean(traj["normal_force"][keep]) == pytest.approx(
        sc.ring.mass * GRAVITY * math.cos(SLOPE), rel=0.002
    )


@pytest.mark.slow
def test_the_continuum_limit_approaches_the_cascade_angle_model():
    """N up with k ∝ N³, c ∝ N^1.5, w ∝ N⁻³ (the patch shrinks faster than the spacing, so it
    keeps one or two elements and its pivot torque vanishes), r_s = 0, v_c = 1e-4, no hub:
    the twin's heading error against the cascade 'angle' model falls with every doubling."""
    sc = paper(**{"run.duration": 1.0})
    cascade = simulate(sc.with_updates({"ring.mass_model": "angle"}))
    errors = []
    for n in (600, 1200, 2400):
        run = simulate_twin(continuum_scenario(sc, n), progress=False)
        errors.append(float(np.max(np.abs(run["heading_deg"] - cascade["heading_deg"]))))
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 0.5 and errors[2] < errors[0] / 3, errors


def test_a_window_that_is_too_small_is_an_error_not_a_wrong_answer():
    """b = 0.06 m lies nearly flat (curvature radius 2 m at the bottom): its patch spans more
    than 8 elements either side, so the smallest window must refuse to run it."""
    sc = paper(**{"input.kind": "constant", "input.b0": 0.06})
    ring = TwinRing(sc)
    assert ring.window > 8
    ring.window = 8
    with pytest.raises(WindowTooSmall, match="edge of the 17-element contact window"):
        ring.step_to(0.01, scenario_shape(sc))


def test_cli_simulates_the_twin_and_writes_its_columns(tmp_path):
    sc_path = short_scenario(tmp_path, duration=0.2)
    out = tmp_path / "out"
    assert (
        cli_main(
            [
                "simulate",
                sc_path,
                "--model",
                "discrete",
                "--engine",
                "twin",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    cols = read_csv(out / "trajectory.csv")
    assert list(cols)[: len(CSV_COLUMNS)] == list(CSV_COLUMNS)
    assert set(EXTRA_COLUMNS) <= set(cols)
    assert np.all(cols["contacts"] >= 1) and np.all(cols["lift_off"] == 0)
    assert np.mean(cols["normal_force"][1:]) == pytest.approx(
        6.0 * GRAVITY * math.cos(SLOPE), rel=0.01
    )
    for png in ("heading.png", "normal_force.png"):
        assert (out / png).stat().st_size > 1000


def test_cli_rejects_a_bad_discrete_setting_with_exit_2_and_no_files(tmp_path, capsys):
    sc_path = tmp_path / "bad.toml"
    sc_path.write_text(
        (REPO / "scenarios" / "paper_impulse.toml").read_text()
        + "\n[discrete]\nengine = 'twin'\ncritical_velocity = -1.0\n"
    )
    out = tmp_path / "out"
    assert cli_main(["simulate", str(sc_path), "--model", "discrete", "--out", str(out)]) == 2
    assert "discrete.critical_velocity = -1.0 m/s must lie in (0, 10]" in capsys.readouterr().err
    assert not out.exists()
