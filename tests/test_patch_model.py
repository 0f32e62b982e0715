"""The patch model (``simulate(scenario, "patch")``, ``cobra simulate --model patch``): the ring
as a torus with the patch couple of the [discrete] table's contact law.  Its limit (the cascade
model), its agreement with the converged ring (the twin) where the issue's goals are met, and
its command line."""

import math

import numpy as np
import pytest
from paper import paper

from cobra_casadi.cli import main
from cobra_casadi.output import read_csv
from cobra_casadi.simulate import simulate
from cobra_sim.power import patch_ground_power, twin_ground_power
from cobra_sim.run import simulate_discrete

#: the patch model is compared with the ring's continuum limit, the 'angle' mass model
ANGLE = {"ring.mass_model": "angle", "discrete.engine": "twin"}


def rms_deg(a, b):
    return math.degrees(float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2))))


def test_on_a_rigid_ground_without_spheres_it_is_the_cascade_model():
    """r_s = 0, k -> infinity and a law far in its viscous range (v_c = 10 m/s): the patch
    shrinks (its length goes as k^(-1/3)), its friction with it, so the couple vanishes and the
    torus is the cascade's ring.  Measured: 0.02 deg RMS at k = 1e7, 0.0008 deg at 1e9."""
    errors = []
    for stiffness in (1e7, 1e9):
        rigid = paper(
            **ANGLE,
            **{
                "discrete.sphere_radius": 0.0,
                "discrete.contact_stiffness": stiffness,
                "discrete.critical_velocity": 10.0,
                "run.duration": 2.0,
            },
        )
        patch, cascade = simulate(rigid, "patch"), simulate(rigid)
        errors.append(rms_deg(np.radians(patch["heading_deg"]), np.radians(cascade["heading_deg"])))
        assert abs(patch["speed"][-1] / cascade["speed"][-1] - 1) < 2e-3
    assert errors[1] < 0.002 and errors[1] < errors[0] / 10
    assert np.abs(patch["couple_rolling"]).max() < 1e-3  # against 0.6 N m on the paper's ground
    # on the paper's ground the two models part
    soft = paper(**ANGLE, **{"run.duration": 2.0})
    assert (
        rms_deg(
            np.radians(simulate(soft, "patch")["heading_deg"]),
            np.radians(simulate(soft)["heading_deg"]),
        )
        > 0.3
    )


@pytest.mark.slow
def test_along_the_validations_continuum_sequence_it_becomes_the_cascade_model():
    """cobra validate's continuum limit (N up with k ~ N^3, c ~ N^1.5, w ~ N^-3, r_s = 0,
    v_c = 1e-4 m/s): the patch shrinks faster than the spacing, its couple vanishes and the
    patch model's heading approaches the cascade model's, as the twin's does (twin: 0.97 and
    0.145 deg RMS at N = 1200 and 4800).  Measured: 2.44, 2.25, 1.06, 0.44, 0.156 deg for
    N = 300 ... 4800, the speed at 4 s -8.9 % ... -0.2 %, the mean rolling couple ~ N^-1.4."""
    from cobra_casadi.validation.runs import continuum_scenario

    scenario = paper(**ANGLE)
    cascade = simulate(scenario)
    errors, couples = [], []
    for elements in (1200, 4800):
        patch = simulate(continuum_scenario(scenario, elements), "patch")
        heading = np.interp(cascade["t"], patch["t"], np.radians(patch["heading_deg"]))
        errors.append(rms_deg(heading, np.radians(cascade["heading_deg"])))
        couples.append(abs(float(np.mean(patch["couple_rolling"]))))
        speed = patch["speed"][-1] / cascade["speed"][-1] - 1
    assert errors[1] < 0.25 and errors[1] < errors[0] / 4
    assert couples[1] < couples[0] / 4 and couples[1] < 0.01  # 0.72 N m at the paper's law
    assert -0.005 < speed < 0


@pytest.mark.slow
@pytest.mark.parametrize(
    "updates, heading_bound",
    [
        ({}, 1.0),  # the paper's ground, tau = c/k = 100 ms: 0.47 deg (cascade 2.95 deg)
        ({"discrete.contact_stiffness": 1e5}, 0.3),  # tau = 10 ms: 0.07 deg (cascade 4.75)
        ({"slope.angle_deg": 20.0, "initial.spin_rate": 3 * math.pi}, 0.3),  # 0.12 (1.86)
    ],
)
def test_it_follows_the_converged_ring(updates, heading_bound):
    """Against the twin (150 elements): speed at 4 s within 3 % and spin within 2 % (the cascade
    model: +8 ... +18 % and +16 ... +26 % here); heading RMS over 4 s within the bound, which
    the cascade model misses by far."""
    scenario = paper(**ANGLE, **updates)
    patch, twin = simulate(scenario, "patch"), simulate_discrete(scenario, progress=False)
    t = patch["t"]

    def at_end(name, smooth_s=0.01):
        keep = twin["t"] >= twin["t"][-1] - smooth_s
        return float(np.mean(twin[name][keep]))

    assert patch["speed"][-1] / at_end("speed") - 1 == pytest.approx(0, abs=0.03)
    assert patch["spin_rate"][-1] / at_end("spin_rate") - 1 == pytest.approx(0, abs=0.02)
    heading = rms_deg(
        np.radians(patch["heading_deg"]), np.interp(t, twin["t"], np.radians(twin["heading_deg"]))
    )
    cascade = rms_deg(
        np.radians(simulate(scenario)["heading_deg"]),
        np.interp(t, twin["t"], np.radians(twin["heading_deg"])),
    )
    assert heading < heading_bound < cascade
    # the rolling resistance the bed derives: 0.6-0.8 N m measured on the paper's ground
    assert -1.0 < float(np.mean(patch["couple_rolling"][t > 0.2])) < -0.1


@pytest.mark.slow
def test_the_patch_takes_the_power_the_twins_elements_take():
    """The ground's power on the rolling ring.  Patch model: its couple's, C . omega_G with
    omega_G = (dtheta, dpsi sin theta, dpsi cos theta + dphi), plus F's at the torus's contact
    point, which moves with the shape change (v + omega x r_c = db e_2).  Twin: its element
    forces' on the rigid-body motion.  On the paper run every 0.5 s window agrees, through the
    shape impulse at 1.5-2 s, where F . db e_2 makes the power positive; measured over 0.5-4 s:
    -10.46 W (twin) against -10.60 W, 99 % of it rolling resistance (docs/guide/model.md)."""
    scenario = paper(**ANGLE)
    twin = twin_ground_power(scenario)
    t, twin_power = twin["t"], twin["rigid"]
    patch = simulate(scenario, "patch")
    power = patch_ground_power(patch)
    flow, patch_power = power["flow"], power["total"]
    theta = np.asarray(patch["theta"])
    spin_rate = patch["dpsi"] * np.cos(theta) + patch["dphi"]  # omega_G's third component
    tp = np.asarray(patch["t"])
    for start in np.arange(0.0, 4.0, 0.5):
        twin_mean = float(np.mean(twin_power[(t >= start) & (t < start + 0.5)]))
        patch_mean = float(np.mean(patch_power[(tp >= start) & (tp < start + 0.5)]))
        assert patch_mean == pytest.approx(twin_mean, rel=0.03, abs=0.2), start
    impulse = (tp >= 1.5) & (tp < 2.0)
    assert float(np.mean(flow[impulse])) > 5.0  # the shape change's own term, guarded
    twin_mean = float(np.mean(twin_power[t >= 0.5]))
    assert -15.0 < twin_mean < -5.0  # dissipating, at the rolling resistance's size
    assert float(np.mean(patch_power[tp >= 0.5])) == pytest.approx(twin_mean, rel=0.03)
    rolling = float(np.mean((patch["couple_rolling"] * spin_rate)[tp >= 0.5]))
    assert rolling == pytest.approx(twin_mean, rel=0.05)


def test_the_command_line_writes_the_patch_columns(tmp_path, capsys):
    out = tmp_path / "run"
    scenario = tmp_path / "short.toml"
    scenario.write_text(_short_toml())
    assert main(["simulate", str(scenario), "--model", "patch", "--out", str(out)]) == 0
    cols = read_csv(out / "trajectory.csv")
    for name in ("sink", "cop_offset", "couple_pivot", "couple_rolling", "slip_1"):
        assert name in cols and np.all(np.isfinite(cols[name]))
    assert 1e-4 < float(np.median(cols["sink"])) < 2e-3  # a fraction of a millimetre
    assert (out / "heading.png").exists()
    assert "(patch," in capsys.readouterr().out


def _short_toml() -> str:
    from cobra_build import REPO

    text = (REPO / "scenarios" / "paper_impulse.toml").read_text()
    return text.replace("duration = 4.0", "duration = 0.5")


def test_an_effect_sweep_of_the_patch_model_reads_each_points_contact_law(tmp_path):
    """model = "patch" in a sweep: each point is simulate(point, "patch") to the last bit, and the
    swept [discrete] damping reaches the model (the rolling resistance grows with it)."""
    from cobra_casadi.sweep import Execution, Sweep, run_sweep

    short = {"run": {"duration": 1.0}, "input": {"t0": 0.5}, "ring": {"mass_model": "angle"}}
    sw = Sweep.from_dict(
        {
            "name": "patch_damping",
            "base": short,
            "model": "patch",
            "grid": {"discrete.contact_damping": [300.0, 1000.0]},
        }
    )
    res = run_sweep(sw, tmp_path, Execution(workers=1, figures=False, progress=False))
    rows = res.table.to_pylist()
    speeds = []
    for r in rows:
        sc = paper(
            **{
                "run.duration": 1.0,
                "input.t0": 0.5,
                "ring.mass_model": "angle",
                "discrete.contact_damping": r["discrete.contact_damping"],
            }
        )
        tr = simulate(sc, "patch")
        assert r["status"] == "ok" and r["heading_deg"] == tr["heading_deg"][-1]
        assert r["min_normal_force_N"] == float(np.min(tr["normal_force"])) > 0
        speeds.append(tr["speed"][-1])
    assert speeds[1] < speeds[0]  # more damping, more rolling resistance, slower
