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
from cobra_sim.ring import simulate_discrete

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
@pytest.mark.parametrize(
    "updates, heading_bound",
    [
        ({}, None),  # the paper's ground: speed and spin within goal, heading not (3.2 deg)
        ({"discrete.contact_stiffness": 1e5}, 1.0),  # tau = c/k = 10 ms
        ({"slope.angle_deg": 20.0, "initial.spin_rate": 3 * math.pi}, 1.0),
    ],
)
def test_it_follows_the_converged_ring_in_speed_and_on_stiffer_grounds(updates, heading_bound):
    """Against the twin (150 elements): speed at 4 s within 3 % and spin within 2 % (the cascade
    model: +8 ... +18 % and +16 ... +26 % here); heading within 1 deg RMS over 4 s where the
    damper's relaxation is short (cascade: 4.75 deg and 1.86 deg)."""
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
    if heading_bound is not None:
        assert heading < heading_bound < cascade
    else:
        assert 2.0 < heading < 4.0  # the open pivot term (docs/model.md): guarded, not hidden
    # the rolling resistance the bed derives: 0.6-0.8 N m measured on the paper's ground
    assert -1.0 < float(np.mean(patch["couple_rolling"][t > 0.2])) < -0.1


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
