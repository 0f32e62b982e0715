"""Sweeps of the discrete ring and compare sweeps (issue 14): the sweep file's ring keys and its
bad input, one compare point against cobra validate's metrics of the same runs, the verdicts and
VALIDITY.md against the table, local processes and Dask giving identical tables, the shipped
validity sweeps."""

import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from paper import paper

from cobra_build import REPO
from cobra_casadi import simulate
from cobra_casadi.cli import main
from cobra_casadi.discrete_settings import LAW_FIELDS
from cobra_casadi.sweep import (
    Execution,
    Sweep,
    load_sweep,
    ring_point_metrics,
    run_chunk,
    run_sweep,
    sweepable_fields,
)
from cobra_casadi.sweep.store import schema, task
from cobra_casadi.sweep.validity import classes, classify, write_validity
from cobra_casadi.trajectory import Trajectory
from cobra_casadi.validation.metrics import agreement_time, compare, input_effect
from cobra_sim.run import simulate_discrete

PAPER = str(REPO / "scenarios" / "paper_impulse.toml")
QUIET = dict(progress=False)
#: the paper's run shortened to 1 s, the impulse at 0.5 s (a twin run costs ~0.3 s)
SHORT = {"duration": 1.0}
SHORT_INPUT = {"t0": 0.5}
#: compare_sweep's point at amplitude 0.1, as a scenario
SHORT_POINT = {
    "run.duration": 1.0,
    "input.t0": 0.5,
    "ring.mass_model": "angle",
    "discrete.engine": "twin",
    "input.amplitude": 0.1,
}


def compare_sweep(grid, model="twin", **kw) -> Sweep:
    data = {
        "name": "cmp",
        "base": {"run": SHORT, "input": SHORT_INPUT, "ring": {"mass_model": "angle"}},
        "model": model,
        "compare": True,
        "times": [0.5],
        "grid": grid,
        **kw,
    }
    return Sweep.from_dict(data, where="cmp.toml")


# --- the sweep file ------------------------------------------------------------------------------
def test_ring_sweeps_offer_the_discrete_fields_and_refuse_bad_ones():
    assert "discrete.contact_damping" in sweepable_fields("twin")
    assert "discrete.engine" not in sweepable_fields("twin")  # the engine is the sweep's model
    assert not any(f.startswith("discrete.") for f in sweepable_fields("cascade"))
    sw = compare_sweep({"discrete.contact_damping": [100.0, 1000.0]})
    assert sw.base.discrete.engine == "twin" and sw.model == "twin" and sw.tolerance_deg == 2.0
    with pytest.raises(ValueError, match='need model = "patch", "twin" or "pybullet"'):
        Sweep.from_dict({"base": PAPER, "grid": {"discrete.friction": [1.0, 2.0]}})
    with pytest.raises(ValueError, match=r"discrete.elements = 151: .*even"):
        compare_sweep({"discrete.elements": [150, 151]})
    with pytest.raises(ValueError, match=r"discrete.contact_damping = -1.0: .*>= 0"):
        compare_sweep({"discrete.contact_damping": [-1.0, 10.0]})
    with pytest.raises(ValueError, match=r"discrete.friction = 0.0"):
        compare_sweep({"discrete.friction": [0.0]})
    with pytest.raises(ValueError, match=r"model = 'ode'; valid: cascade, patch, twin, pybullet"):
        compare_sweep({"input.t0": [0.4]}, model="ode")
    for reduced in ("cascade", "patch"):
        with pytest.raises(
            ValueError, match=f"compare = true compares a reduced-order .*{reduced}"
        ):
            compare_sweep({"input.t0": [0.4]}, model=reduced)
    with pytest.raises(ValueError, match=r"prediction = 'ring'; valid: cascade, patch"):
        compare_sweep({"input.t0": [0.4]}, prediction="ring")
    with pytest.raises(ValueError, match="prediction applies to compare sweeps"):
        Sweep.from_dict({"base": PAPER, "prediction": "patch", "grid": {"input.t0": [1.0]}})
    # the patch model reads the contact law from [discrete], not a ring's numerics
    assert "discrete.contact_damping" in sweepable_fields("patch")
    assert "discrete.links_per_body" not in sweepable_fields("patch")
    # exactly what the patch model's `discrete` argument carries (but its unused hub_mass)
    d = paper().discrete
    assert d.vector == [
        d.elements,
        d.sphere_radius,
        d.hub_mass,
        *(getattr(d, k) for k in LAW_FIELDS),
    ]
    swept = {f for f in sweepable_fields("patch") if f.startswith("discrete.")}
    assert swept == {f"discrete.{k}" for k in ("elements", "sphere_radius", *LAW_FIELDS)}
    with pytest.raises(ValueError, match="the patch model reads only its contact law"):
        Sweep.from_dict(
            {"base": PAPER, "model": "patch", "grid": {"discrete.links_per_body": [10, 20]}}
        )
    with pytest.raises(ValueError, match="tolerance_deg = 0.0 must be > 0"):
        compare_sweep({"input.t0": [0.4]}, tolerance_deg=0.0)
    with pytest.raises(ValueError, match="tolerance_deg applies to compare sweeps"):
        Sweep.from_dict({"base": PAPER, "tolerance_deg": 1.0, "grid": {"input.t0": [1.0]}})
    with pytest.raises(ValueError, match="unknown field 'discrete.colour'"):
        compare_sweep({"discrete.colour": [1.0]})


def test_bad_ring_sweeps_exit_2_and_write_nothing(tmp_path, capsys):
    def sweep_file(body: str):
        f = tmp_path / "bad.toml"
        f.write_text(f'base = "{PAPER}"\n{body}')
        return str(f)

    out = tmp_path / "out"
    cases = [
        (
            'model = "twin"\n[grid]\n"discrete.transition_width" = [0.001, 0.5]\n',
            "discrete.transition_width = 0.5: ",
        ),
        (  # each value valid alone, one combination not: checked together
            'model = "pybullet"\n[grid]\n"discrete.contact" = ["paper", "pybullet"]\n'
            '"discrete.sphere_radius" = [0.0, 0.01]\n',
            "discrete.contact = 'pybullet', discrete.sphere_radius = 0.0: ",
        ),
        ('model = "twin"\ncompare = true\n[grid]\n"initial.spin" = [1.0]\n', "unknown field"),
        (
            'model = "pybullet"\ncompare = true\n[grid]\n"input.t0" = '
            "{ start = 1.0, stop = 3.0, num = 9 }\n",
            "9 points, more than PYBULLET_MAX_POINTS = 8",
        ),
    ]
    for body, message in cases:
        assert main(["sweep", sweep_file(body), "--out", str(out), "--quiet"]) == 2
        assert message in capsys.readouterr().err
        assert not out.exists()


# --- one point, against cobra validate's metrics of the same runs ---------------------------------
def test_a_compare_point_equals_validates_comparison_of_the_same_runs(tmp_path):
    sw = compare_sweep({"input.amplitude": [0.06, 0.1]}, tolerance_deg=5.0)
    res = run_sweep(sw, tmp_path, Execution(workers=1, **QUIET))
    assert res.runs == 2 * 2 + 2  # cascade + twin per point, one shared pair of baselines
    rows = res.table.to_pylist()
    sc = paper(**SHORT_POINT)
    base = sc.with_updates({"input.kind": "constant"})
    cascade, ring = simulate(sc), simulate_discrete(sc, progress=False)
    base_cascade, base_ring = simulate(base), simulate_discrete(base, progress=False)
    d, e = compare(ring, cascade), input_effect(ring, base_ring)
    r = rows[1]
    assert r["status"] == "ok" and r["input.amplitude"] == 0.1
    assert r["heading_diff_final_deg"] == d["heading_final_deg"]
    assert r["heading_diff_rms_deg"] == d["heading_rms_deg"]
    assert r["heading_diff_max_deg"] == d["heading_max_deg"] >= abs(d["heading_final_deg"])
    assert r["tilt_diff_rms_deg"] == d["tilt_rms_deg"]
    assert r["com_deviation_final_rel"] == d["com_deviation_final_rel"]
    assert r["speed_diff_final_rel"] == d["speed_final_rel"]
    assert r["ring_heading_effect_deg"] == e["heading_effect_mean_deg"]
    assert r["ring_lateral_effect_m"] == e["lateral_effect_final_m"]
    assert (
        r["cascade_heading_effect_deg"]
        == (input_effect(cascade, base_cascade)["heading_effect_mean_deg"])
    )
    assert r["baseline_heading_diff_rms_deg"] == compare(base_ring, base_cascade)["heading_rms_deg"]
    # the sign: ring minus cascade, at the end and at the fixed time
    assert r["heading_diff_final_deg"] == pytest.approx(
        ring["heading_deg"][-1] - cascade["heading_deg"][-1], abs=1e-12
    )
    assert r["heading_diff_deg_t0.5"] == pytest.approx(
        ring["heading_deg"][50] - cascade["heading_deg"][50], abs=1e-12
    )
    assert r["heading_effect_sign_agree"] == (
        np.sign(r["ring_heading_effect_deg"]) == np.sign(r["cascade_heading_effect_deg"])
    )
    # the agreement time: within the tolerance up to it, beyond it at the next output time
    dh = np.abs(ring["heading_deg"] - cascade["heading_deg"])
    k = int(round(r["agreement_time_s"] / 0.01))
    assert np.all(dh[: k + 1] <= 5.0) and (k == 100 or dh[k + 1] > 5.0)
    assert r["ring_min_normal_force_N"] == float(np.nanmin(ring["normal_force"])) > 0
    assert r["compared_until_s"] == 1.0 and r["ring_steps"] == ring.stats["steps"] > 0
    # VALIDITY.md states the table's verdicts
    verdicts = classes(res.table, 5.0)
    text = (tmp_path / "VALIDITY.md").read_text()
    assert f"**{verdicts.count('agrees')} of 2 points agree**" in text
    assert "within **5°**" in text and "N = 150 elements" in text
    names = sorted(p.name for p in res.figures)
    assert names == ["compare_vs_input.amplitude.png"]
    assert res.figures[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_ring_point_metrics_read_the_ring_run():
    sc = paper(**{"run.duration": 1.0, "input.t0": 0.5, "discrete.engine": "twin"})
    m = ring_point_metrics(sc, (0.5, 1.0))
    tr = simulate_discrete(sc, progress=False)
    assert m["heading"] == [tr["heading_deg"][50], tr["heading_deg"][-1]]
    assert m["min_normal"] == float(np.min(tr["normal_force"])) > 0
    assert m["contact_loss"] is None
    assert m["steps"] == tr.stats["steps"] > 0


def test_a_slow_ring_on_a_gentle_slope_falls_where_the_cascade_model_rolls_on():
    import re

    from cobra_sim.contact import WindowTooSmall

    sc = paper(**{"slope.angle_deg": 5.0, "ring.mass_model": "angle", "discrete.engine": "twin"})
    assert np.max(np.abs(simulate(sc)["tilt_deg"])) < 10.0
    with pytest.raises(WindowTooSmall) as info:
        ring_point_metrics(sc, (4.0,))
    t, tilt = re.search(r"at t = ([\d.]+) s, tilt ([-+\d.]+) deg", str(info.value)).groups()
    assert 2.0 < float(t) < 3.5 and float(tilt) < -60.0  # lying down: the patch outgrows W


def test_a_ring_that_falls_is_a_window_exceeded_point(tmp_path):
    sw = Sweep.from_dict(
        {
            "name": "fall",
            "base": {"ring": {"mass_model": "angle"}},
            "model": "twin",
            "compare": True,
            "grid": {"slope.angle_deg": [5.0]},
        }
    )
    res = run_sweep(sw, tmp_path, Execution(workers=1, figures=False, **QUIET))
    (r,) = res.table.to_pylist()
    assert r["status"] == "window_exceeded" and res.runs == 2  # cascade, then the ring fails
    assert r["reason"].startswith("input run: twin: an element at the edge of the 25-element")
    assert r["heading_diff_max_deg"] is None
    assert "1 window_exceeded" in (tmp_path / "VALIDITY.md").read_text()


def test_a_worker_keeps_the_baselines_of_each_model_apart():
    base = {"run": SHORT, "input": SHORT_INPUT, "discrete": {"engine": "twin"}}
    rows = {}
    for model in ("cascade", "twin"):
        sw = Sweep.from_dict(
            {"name": model, "base": base, "model": model, "grid": {"input.amplitude": [0.1]}}
        )
        cols = run_chunk(task(sw, 0, sw.fingerprint()))  # the same process serves both
        rows[model] = cols["baseline_heading_deg"][0]
    sc = paper(**{"run.duration": 1.0, "input.t0": 0.5, "input.kind": "constant"})
    assert rows["cascade"] == simulate(sc)["heading_deg"][-1]
    ring = simulate_discrete(sc.with_engine("twin"), progress=False)
    assert rows["twin"] == ring["heading_deg"][-1] != rows["cascade"]


def test_verdicts():
    ok = {
        "status": "ok",
        "heading_diff_max_deg": 1.5,
        "heading_effect_sign_agree": True,
    }
    assert classify(ok, 2.0) == "agrees"
    assert classify(ok, 1.0) == "heading"
    assert classify({**ok, "heading_effect_sign_agree": False}, 2.0) == "sign"
    assert classify({**ok, "heading_effect_sign_agree": False}, 1.0) == "both"
    assert classify({**ok, "status": "contact_loss"}, 2.0) == "contact_loss"
    assert classify({**ok, "heading_diff_max_deg": 2.0}, 2.0) == "agrees"  # within: <=


def _trajectory(t, heading, contact_loss_time=None):
    return Trajectory(
        scenario=paper(),
        columns={"t": np.asarray(t), "heading_deg": heading},
        contact_loss_time=contact_loss_time,
    )


def test_agreement_time_is_the_last_output_time_within_the_tolerance():
    t = np.arange(0.0, 1.0001, 0.1)
    cascade = _trajectory(t, np.zeros_like(t))
    ramp = _trajectory(t, 10.0 * t)  # 1° at 0.1 s, 2° at 0.2 s, 3° at 0.3 s ...
    assert agreement_time(ramp, cascade, 2.5) == pytest.approx(0.2)  # 3° at 0.3 s is out
    assert agreement_time(ramp, cascade, 2.0) == pytest.approx(0.2)  # 2° is within
    assert agreement_time(ramp, cascade, 20.0) == 1.0  # never out: the whole span
    lost = _trajectory(t, np.zeros_like(t), contact_loss_time=0.5)
    assert agreement_time(ramp, lost, 20.0) == 0.5  # the span ends at a contact loss
    jump = _trajectory(t, np.where(t > 0, 5.0, 0.0))
    assert agreement_time(jump, cascade, 2.0) == 0.0  # out at the first step
    # the ring's heading on its own grid, interpolated onto the cascade's
    fine = np.linspace(0.0, 1.0, 1001)
    assert agreement_time(_trajectory(fine, 10.0 * fine), cascade, 2.5) == pytest.approx(0.2)


def test_validity_md_states_the_region_and_the_agreement_times(tmp_path):
    sw = compare_sweep({"slope.angle_deg": [10.0, 20.0], "initial.spin_rate": [4.0, 8.0, 12.0]})
    verdicts = {  # (slope, spin): (status, largest heading difference, sign agrees)
        (10.0, 4.0): ("contact_loss", None, None),
        (10.0, 8.0): ("ok", 1.0, True),
        (10.0, 12.0): ("ok", 1.5, True),
        (20.0, 4.0): ("ok", 1.0, True),
        (20.0, 8.0): ("ok", 3.0, True),
        (20.0, 12.0): ("ok", 0.5, False),
    }
    names = [f.name for f in schema(sw)]
    rows = []
    for i, ((slope, spin), (status, hmax, sign)) in enumerate(verdicts.items()):
        row = dict.fromkeys(names)
        row.update(
            {"point": i, "slope.angle_deg": slope, "initial.spin_rate": spin, "status": status}
        )
        row["reason"] = "ring: lift-off at t = 0.5 s" if status != "ok" else ""
        if status == "ok":
            row.update(
                heading_diff_max_deg=hmax,
                heading_diff_final_deg=-hmax,
                heading_diff_rms_deg=hmax / 2,
                heading_effect_sign_agree=sign,
                lateral_effect_sign_agree=True,
                speed_diff_final_rel=-0.1,
                agreement_time_s=1.0 if hmax <= 2.0 else 0.4,
            )
        rows.append(row)
    table = pa.Table.from_pylist(rows, schema=schema(sw))
    text = write_validity(sw, table, tmp_path).read_text()
    assert "**3 of 6 points agree** (50 %)" in text
    assert "| 10 | 8–12 |" in text and "| 20 | 4 |" in text  # the region, by slope
    assert "| 10 | – | 1.00 | 1.00 |" in text and "| 20 | 1.00 | 0.40 | 1.00 |" in text
    assert "Verdicts: 3 agrees, 1 heading, 1 sign, 1 contact_loss." in text
    assert "| 2 | 4 of 6 | 3 of 6 |" in text  # tolerance table: heading alone, and with the sign
    assert "slope.angle_deg = 10, initial.spin_rate = 4: ring: lift-off at t = 0.5 s" in text
    assert classes(table, 2.0) == ["contact_loss", "agrees", "agrees", "agrees", "heading", "sign"]


# --- the map: a grid end to end, local vs Dask ---------------------------------------------------
@pytest.mark.slow
def test_a_compare_grid_local_and_dask_give_identical_tables(tmp_path):
    grid = {
        "slope.angle_deg": [10.0, 20.0],
        "initial.spin_rate": [3.0, 6.283185307179586],
    }
    sw = compare_sweep(grid, chunk_size=1)
    local = run_sweep(sw, tmp_path / "local", Execution(workers=2, **QUIET))
    dask = run_sweep(sw, tmp_path / "dask", Execution(workers=2, dask="local", **QUIET))
    a, b = (r.table.drop_columns(["wall_time_s"]) for r in (local, dask))
    assert a.num_rows == 4 and a.equals(b)
    assert sorted(p.name for p in local.figures) == [
        "compare_initial.spin_rate_vs_slope.angle_deg.png",
        "effects_initial.spin_rate_vs_slope.angle_deg.png",
        "validity_initial.spin_rate_vs_slope.angle_deg.png",
    ]
    assert (tmp_path / "local" / "VALIDITY.md").read_text().replace("dask", "local") == (
        tmp_path / "dask" / "VALIDITY.md"
    ).read_text().replace("dask", "local")
    rows = pq.read_table(tmp_path / "local" / "results.parquet").to_pylist()
    slow = [r for r in rows if r["initial.spin_rate"] == 3.0]
    # a slow ring tilts further from the cascade model's path than a fast one, on both slopes
    fast = [r for r in rows if r["initial.spin_rate"] != 3.0]
    for s, f in zip(slow, fast):
        assert s["tilt_diff_rms_deg"] > f["tilt_diff_rms_deg"]


@pytest.mark.pybullet
@pytest.mark.slow
def test_a_pybullet_compare_point(tmp_path):
    sw = Sweep.from_dict(
        {
            "name": "pb",
            "base": {"run": {"duration": 0.3}, "input": {"t0": 0.15}},
            "model": "pybullet",
            "compare": True,
            "grid": {"input.amplitude": [0.1]},
        }
    )
    res = run_sweep(sw, tmp_path, Execution(workers=1, **QUIET))
    (r,) = res.table.to_pylist()
    assert r["status"] == "ok" and res.runs == 4
    # 0.3 s from the common start: the PyBullet ring and the cascade model are still together
    assert 0 < r["heading_diff_max_deg"] < 2.0 and r["ring_min_normal_force_N"] > 0
    assert (tmp_path / "VALIDITY.md").read_text().count("the PyBullet ring (step 6.25e-05 s") == 1


@pytest.mark.slow
def test_a_stiffer_contact_removes_the_reversal_of_the_input_effect(tmp_path):
    # docs/guide/sweeps.md: on the paper's contact (c/k = 0.1 s) the input moves the ring's CoM
    # left where the cascade model moves it right; with k 10x (c/k = 10 ms) it goes right too
    sw = load_sweep(REPO / "sweeps" / "validity_contact_from_paper.toml")
    two = Sweep.from_dict(
        {
            "name": "two",
            "base": {"ring": {"mass_model": "angle"}},
            "model": "twin",
            "compare": True,
            "points": [
                {"discrete.contact_stiffness": 1e4},
                {"discrete.contact_stiffness": 1e5},
            ],
        }
    )
    assert sw.explicit[4] == (150, 0.01, 1e-3, 1e-3, 1e5, 1e3)  # the file's k x 10 point
    paper_ring, stiff = run_sweep(two, tmp_path, Execution(workers=2, **QUIET)).table.to_pylist()
    assert (
        paper_ring["cascade_lateral_effect_m"] < -0.05 < 0.05 < paper_ring["ring_lateral_effect_m"]
    )
    assert not paper_ring["lateral_effect_sign_agree"]
    assert stiff["ring_lateral_effect_m"] < 0 and stiff["lateral_effect_sign_agree"]
    assert abs(stiff["ring_heading_effect_deg"]) < 0.2 < paper_ring["ring_heading_effect_deg"]


def test_the_shipped_validity_sweeps_load():
    for name in ("validity_contact_from_paper", "validity_contact_from_continuum"):
        sw = load_sweep(REPO / "sweeps" / f"{name}.toml")
        assert sw.compare and sw.model == "twin" and sw.axes is None and sw.n_points >= 7
    small = load_sweep(REPO / "sweeps" / "validity_b0_amplitude.toml")
    large = load_sweep(REPO / "sweeps" / "validity_slope_spin.toml")
    for sw in (small, large):
        assert sw.compare and sw.model == "twin" and sw.tolerance_deg == 2.0
        assert sw.base.ring.mass_model == "angle" and sw.base.discrete.elements == 150
    assert small.n_points < large.n_points
    spins = large.axes[1].values
    assert spins[0] == pytest.approx(2 * np.pi) and spins[-1] == pytest.approx(8 * np.pi)
    assert large.axes[0].values[0] == 5.0 and large.axes[0].values[-1] == 25.0
    # the patch model's maps: the same grids and ring, the patch model as the prediction
    for sw, name in ((small, "validity_b0_amplitude_patch"), (large, "validity_slope_spin_patch")):
        patch = load_sweep(REPO / "sweeps" / f"{name}.toml")
        assert patch.prediction == "patch" and sw.prediction == "cascade"
        assert patch.axes == sw.axes and patch.base.discrete == sw.base.discrete
        assert patch.base.ring == sw.base.ring and patch.tolerance_deg == sw.tolerance_deg
        assert patch.base.run.rtol == 1e-6 and patch.fingerprint() != sw.fingerprint()


# --- the patch model in the prediction's place ---------------------------------------------------
def test_a_patch_compare_point_is_the_patch_models_runs_against_the_ring(tmp_path):
    sw = compare_sweep({"input.amplitude": [0.1]}, prediction="patch", tolerance_deg=5.0)
    assert sw.prediction == "patch" and sw.spec()["prediction"] == "patch"
    # the cascade sweep's fingerprint is what it was before the prediction key existed
    assert "prediction" not in compare_sweep({"input.amplitude": [0.1]}).spec()
    res = run_sweep(sw, tmp_path, Execution(workers=1, **QUIET))
    assert res.runs == 4  # patch + twin, with input and without
    (r,) = res.table.to_pylist()
    assert "patch_heading_effect_deg" in r and "cascade_heading_effect_deg" not in r
    sc = paper(**SHORT_POINT)
    base = sc.with_updates({"input.kind": "constant"})
    patch, ring = simulate(sc, "patch"), simulate_discrete(sc, progress=False)
    base_patch, base_ring = simulate(base, "patch"), simulate_discrete(base, progress=False)
    d = compare(ring, patch)
    assert r["status"] == "ok"
    assert r["heading_diff_rms_deg"] == d["heading_rms_deg"]
    assert r["speed_diff_final_rel"] == d["speed_final_rel"]
    assert (
        r["patch_heading_effect_deg"]
        == (input_effect(patch, base_patch)["heading_effect_mean_deg"])
    )
    assert r["patch_min_normal_force_N"] == float(np.nanmin(patch["normal_force"])) > 0
    assert r["baseline_heading_diff_rms_deg"] == compare(base_ring, base_patch)["heading_rms_deg"]
    # the patch model's prediction differs from the cascade model's on the same point
    cascade = simulate(sc)
    assert abs(compare(ring, cascade)["heading_rms_deg"] - d["heading_rms_deg"]) > 1e-3
    text = (tmp_path / "VALIDITY.md").read_text()
    assert "patch model" in text and "cascade model" not in text.split("##")[0]


def test_where_the_ring_lies_down_the_patch_model_ends_there_too(tmp_path):
    """Slope 5 deg at 1 rev/s: the twin falls (its window is exceeded near -80 deg of tilt) and
    so does the patch model, whose curvature radius a^2/(b sin theta) diverges as it lies down;
    the cascade model rolls on upright.  The point is the ring's window_exceeded."""
    import re

    sw = Sweep.from_dict(
        {
            "name": "fall",
            "base": {"ring": {"mass_model": "angle"}, "run": {"rtol": 1e-6, "atol": 1e-8}},
            "model": "twin",
            "compare": True,
            "prediction": "patch",
            "grid": {"slope.angle_deg": [5.0], "initial.spin_rate": [2 * math.pi]},
        }
    )
    res = run_sweep(sw, tmp_path, Execution(workers=1, figures=False, **QUIET))
    (r,) = res.table.to_pylist()
    assert r["status"] == "window_exceeded" and res.runs == 2
    assert r["reason"].startswith("input run; the patch model failed too (")
    assert "25-element contact window" in r["reason"]
    # the patch model's own error (simulate's SimulationError) names the tilt it reached
    tilt = re.search(r"tilt (-[\d.]+) deg: the ring lies down", r["reason"]).group(1)
    assert -90.5 < float(tilt) < -80.0
