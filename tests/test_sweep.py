"""Parameter sweeps: the sweep file, one point against simulate(), a small grid end to end,
identical results from local processes and a real Dask LocalCluster, resume after a kill."""

import math
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from paper import MASS, G, squeeze_lift_off_time

from cobra_build import REPO
from cobra_casadi import Scenario, simulate
from cobra_casadi.cli import main
from cobra_casadi.sweep import (
    Execution,
    Sweep,
    load_sweep,
    point_metrics,
    run_sweep,
    sweepable_fields,
    trajectory_metrics,
)

PAPER = str(REPO / "scenarios" / "paper_impulse.toml")
QUIET = dict(progress=False)


def sweep_of(grid=None, points=None, **kw) -> Sweep:
    data = {"name": "t", "base": PAPER, **kw}
    if grid is not None:
        data["grid"] = grid
    if points is not None:
        data["points"] = points
    return Sweep.from_dict(data, where="test.toml")


def write_toml(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def strip_wall(table):
    return table.drop_columns(["wall_time_s"])


# --- the sweep file -------------------------------------------------------------------------------
def test_unknown_field_is_rejected_with_the_valid_list():
    with pytest.raises(ValueError) as err:
        sweep_of(grid={"input.t00": [1.0, 2.0]})
    msg = str(err.value)
    assert "'input.t00'" in msg and "valid fields:" in msg
    for name in ("input.t0", "input.amplitude", "initial.spin_rate", "slope.angle_deg"):
        assert name in msg
    assert "discrete." not in msg  # fields that do not change a cascade run are not offered
    with pytest.raises(ValueError, match="unknown field 'initial.spin'"):
        sweep_of(points=[{"initial.spin": 3.0}])


@pytest.mark.parametrize(
    "spec, match",
    [
        ({"start": 1.0, "stop": 2.0, "num": 0}, "num = 0 gives an empty range"),
        ([], "list of values is empty"),
        ({"start": 1.0, "stop": 1.0, "num": 3}, "identical values"),
        ({"start": 0.0, "stop": 2.0, "num": 3, "scale": "log"}, "start > 0"),
        ({"start": 1.0, "stop": 2.0, "num": 3, "scale": "cubic"}, "valid: linear, log"),
        ({"start": 1.0, "num": 3}, "missing stop"),
        ({"start": 1.0, "stop": 2.0, "num": 3, "step": 1}, "unknown range key"),
        (["a", "b"], "must be a number"),
        ([1.0, 1.0], "more than once"),
    ],
)
def test_bad_ranges(spec, match):
    with pytest.raises(ValueError, match=match):
        sweep_of(grid={"input.t0": spec})


def test_sweep_file_schema(tmp_path):
    sw = load_sweep(
        write_toml(
            tmp_path / "s.toml",
            f'''
base = "{PAPER}"
times = [1.5]
[grid]
input.t0 = {{ start = 1.0, stop = 3.0, num = 5 }}
"input.amplitude" = {{ start = 0.01, stop = 0.1, num = 3, scale = "log" }}
[grid.initial]
spin_rate = [5, 6.5]
''',
        )
    )
    assert sw.name == "s" and sw.fields == ("input.t0", "input.amplitude", "initial.spin_rate")
    assert sw.n_points == 30 and sw.axes[0].values == (1.0, 1.5, 2.0, 2.5, 3.0)
    assert np.allclose(sw.axes[1].values, [0.01, 0.1**1.5, 0.1]) and sw.axes[1].log
    assert sw.axes[2].values == (5.0, 6.5)  # integers coerced to the field's type
    assert sw.chunk_size == 1 and sw.chunk_points(0) + sw.chunk_points(1) == [
        (1.0, 0.01, 5.0),
        (1.0, 0.01, 6.5),
    ]
    inline = sweep_of(points=[{"input": {"t0": 1.0}}, {"input.kind": "step"}])
    assert inline.fields == ("input.t0", "input.kind")
    assert inline.explicit == (
        (1.0, "impulse"),
        (2.0, "step"),
    )  # missing fields keep the base's value
    with pytest.raises(ValueError, match="not on the output grid"):
        sweep_of(grid={"input.t0": [1.0]}, times=[1.005])
    with pytest.raises(ValueError, match=r"outside \(0, 4\) s"):
        sweep_of(grid={"input.t0": [1.0]}, times=[4.5])
    with pytest.raises(
        ValueError, match="either a \\[grid\\] table or \\[\\[points\\]\\], not both"
    ):
        sweep_of(grid={"input.t0": [1.0]}, points=[{"input.t0": 1.0}])
    with pytest.raises(ValueError, match="a range needs a numeric field"):
        sweep_of(grid={"input.kind": {"start": 1, "stop": 2, "num": 2}})
    assert set(sweepable_fields()) >= {
        "input.t0",
        "input.sharpness",
        "initial.tilt_deg",
        "slope.angle_deg",
    }


def test_more_points_than_max_points_need_yes(tmp_path):
    sw = sweep_of(grid={"input.t0": {"start": 1.5, "stop": 2.5, "num": 3}}, max_points=2)
    with pytest.raises(ValueError, match=r"3 points, more than max_points = 2; pass --yes"):
        run_sweep(sw, tmp_path / "a", Execution(workers=1, **QUIET))
    assert not (tmp_path / "a").exists()
    res = run_sweep(sw, tmp_path / "b", Execution(workers=1, yes=True, figures=False, **QUIET))
    assert res.table.num_rows == 3


# --- one point
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "updates",
    [
        {},
        {"input.sharpness": 60.0},
        {"input.kind": "constant"},
        {"run.on_contact_loss": "warn", "input.sharpness": 60.0},
    ],
)
def test_point_metrics_equal_simulate_to_the_last_bit(updates):
    sc = Scenario.from_toml(PAPER).with_updates(updates)
    want = (1.0, 2.5, 4.0)
    got = point_metrics(sc, want)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # on_contact_loss = "warn"
        tr = simulate(sc)
    c = tr.columns
    ref = trajectory_metrics(
        c["t"],
        c["heading_deg"],
        c["tilt_deg"],
        c["normal_force"],
        c["friction_ratio"],
        tr.contact_loss_time,
        tr.stats["steps"],
        tr.stats["rhs_evaluations"],
        want,
    )
    assert got == ref
    s = tr.summary()
    assert (
        got["min_normal"] == s["min_normal_force_N"]
        and got["max_friction"] == s["max_friction_ratio"]
    )
    assert got["contact_loss"] == s["contact_loss_time_s"]


def test_constant_baseline_ignores_the_unused_input_fields():
    """The shared baseline resets amplitude, t0 and sharpness: a constant b ignores them."""
    base = Scenario.from_toml(PAPER).with_updates({"input.kind": "constant"})
    other = base.with_updates({"input.t0": 0.7, "input.amplitude": 0.2, "input.sharpness": 33.0})
    a, b = simulate(base).columns, simulate(other).columns
    assert all(np.array_equal(a[k], b[k]) for k in a)


# --- end to end
# -------------------------------------------------------------------------------------
GRID_TOML = """
name = "small"
base = "{paper}"
times = [2.0, 3.0]
[grid]
"input.amplitude" = [0.05, 0.10, 0.30]          # 0.15 + 0.30 = 0.45 m > 0.396 m: infeasible
"input.sharpness" = [5.0, 10.0, 60.0]           # 60 1/s: the normal force reaches zero
"""


def test_small_grid_end_to_end(tmp_path, capsys):
    f = write_toml(tmp_path / "small.toml", GRID_TOML.format(paper=PAPER))
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    assert "9 points (4 ok, 2 contact_loss, 3 infeasible)" in capsys.readouterr().out
    t = pq.read_table(out / "results.parquet")
    assert t.num_rows == 9 and t.column("point").to_pylist() == list(range(9))
    rows = t.to_pylist()
    for r in rows:
        if r["input.amplitude"] == 0.30:
            assert r["status"] == "infeasible"
            assert "outside the feasible band" in r["reason"] and "0.396" in r["reason"]
            assert r["heading_effect_deg"] is None
        elif r["input.sharpness"] == 60.0:
            # the closed form of the upright ring's lift-off (tests/paper.py), before t0 = 2 s
            lift = squeeze_lift_off_time(r["input.amplitude"], 60.0, 2.0)
            assert r["status"] == "contact_loss"
            assert r["contact_loss_time_s"] == pytest.approx(lift, abs=0.01), (r, lift)
            assert "input run: normal force <= 0" in r["reason"]
            assert r["heading_effect_deg"] is None  # the run stops at contact loss
            assert r["heading_effect_deg_t2"] is None or r["contact_loss_time_s"] > 2.0
            assert r["min_normal_force_N"] <= 1e-6
        else:
            assert r["status"] == "ok" and r["reason"] == "" and r["contact_loss_time_s"] is None
            assert r["heading_effect_deg"] == r["heading_deg"] - r["baseline_heading_deg"]
            # the impulse unloads the ring below its weight's normal part without lifting it
            weight = MASS * G * math.cos(math.radians(15.0))
            assert 0 < r["min_normal_force_N"] < weight - 1.0, r
            assert r["steps"] > 0 and r["wall_time_s"] > 0
    # the paper point, against two simulate() runs
    paper = next(r for r in rows if r["input.amplitude"] == 0.10 and r["input.sharpness"] == 10.0)
    with_in = simulate(Scenario.from_toml(PAPER)).columns
    without = simulate(Scenario.from_toml(REPO / "scenarios" / "paper_no_input.toml")).columns
    assert paper["heading_effect_deg"] == with_in["heading_deg"][-1] - without["heading_deg"][-1]
    assert paper["min_normal_force_N"] == pytest.approx(with_in["normal_force"].min(), rel=1e-9)
    assert paper["tilt_effect_deg_t3"] == with_in["tilt_deg"][300] - without["tilt_deg"][300]
    # CSV: same table, empty cells where Parquet has nulls
    csv = pacsv.read_csv(out / "results.csv")
    assert (
        csv.column("heading_effect_deg").to_pylist() == t.column("heading_effect_deg").to_pylist()
    )
    assert csv.column("status").to_pylist() == t.column("status").to_pylist()
    fig = out / "heading_effect_input.sharpness_vs_input.amplitude.png"
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "chunks",
        fig.name,
        "results.csv",
        "results.parquet",
        "sweep.json",
    ]
    # the same folder again without --resume is refused; with it, nothing is recomputed
    with pytest.raises(ValueError, match="already holds sweep 'small'.*--resume"):
        run_sweep(load_sweep(f), out, Execution(workers=1, **QUIET))
    res = run_sweep(load_sweep(f), out, Execution(workers=1, resume=True, **QUIET))
    assert res.points_run == 0 and res.table.equals(t)
    f.write_text(GRID_TOML.format(paper=PAPER).replace("times = [2.0, 3.0]", "times = [2.0]"))
    with pytest.raises(ValueError, match="cannot --resume into .*: the sweep file .* differs"):
        run_sweep(load_sweep(f), out, Execution(workers=1, resume=True, **QUIET))


def test_one_parameter_sweep_draws_a_line_plot(tmp_path):
    sw = sweep_of(
        grid={"initial.spin_rate": {"start": 1.2, "stop": 12.0, "num": 4, "scale": "log"}},
        times=[2.0],
    )
    res = run_sweep(sw, tmp_path, Execution(workers=1, **QUIET))
    assert [p.name for p in res.figures] == ["heading_effect_vs_initial.spin_rate.png"]
    assert res.figures[0].stat().st_size > 10_000
    assert "contact_loss" in res.table.column("status").to_pylist()  # the slowest ring lifts off


@pytest.mark.slow
def test_local_and_dask_localcluster_give_identical_tables(tmp_path):
    sw = sweep_of(
        grid={
            "input.t0": {"start": 1.0, "stop": 3.0, "num": 5},
            "initial.spin_rate": [1.3, 6.0, 9.0],
        },
        chunk_size=2,
    )
    local = run_sweep(sw, tmp_path / "local", Execution(workers=2, figures=False, **QUIET))
    dask = run_sweep(
        sw, tmp_path / "dask", Execution(workers=2, dask="local", figures=False, **QUIET)
    )
    assert local.table.num_rows == dask.table.num_rows == 15
    assert strip_wall(local.table).equals(strip_wall(dask.table))
    assert set(local.table.column("status").to_pylist()) >= {"ok", "contact_loss"}
    read = [strip_wall(pq.read_table(tmp_path / d / "results.parquet")) for d in ("local", "dask")]
    assert read[0].equals(read[1])


def test_bad_execution_settings():
    with pytest.raises(ValueError, match="--workers = 0 must be an integer >= 1"):
        Execution(workers=0)
    with pytest.raises(ValueError, match="give 'local' or a scheduler address"):
        Execution(dask="somehost:8786")


@pytest.mark.slow
def test_resume_after_a_killed_sweep_gives_the_same_table(tmp_path, capsys):
    f = write_toml(
        tmp_path / "kill.toml",
        f"""
name = "kill"
base = "{PAPER}"
chunk_size = 4
[grid]
"input.t0" = {{ start = 0.5, stop = 3.5, num = 200 }}
""",
    )
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "cobra_casadi",
        "sweep",
        str(f),
        "--out",
        str(out),
        "--workers",
        "1",
        "--quiet",
    ]
    proc = subprocess.Popen(
        cmd, cwd=REPO, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "chunks").glob("chunk-*.parquet"))) < 3:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no chunks written in 60 s"
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its worker, mid-way
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    done = len(list((out / "chunks").glob("chunk-*.parquet")))
    assert proc.returncode == -signal.SIGKILL and 3 <= done < 50
    assert not (out / "results.parquet").exists()
    assert main(["sweep", str(f), "--out", str(out), "--resume", "--workers", "2", "--quiet"]) == 0
    assert f"this run: {200 - 4 * done} points" in capsys.readouterr().out
    whole = run_sweep(
        load_sweep(f), tmp_path / "whole", Execution(workers=2, figures=False, **QUIET)
    )
    assert strip_wall(pq.read_table(out / "results.parquet")).equals(strip_wall(whole.table))
    assert pq.read_table(out / "results.parquet").num_rows == 200
