"""What `cobra mpc` and `cobra demo` write (control/report, demo, reach): the outputs, the
robustness table's report, the demo end to end, reachability."""

import json

import numpy as np
import pytest
from paper import FAST, SCENARIO, SHORT

from cobra_casadi.control import MPCSettings
from cobra_casadi.experiments import reachable_headings, run_closed_loop
from cobra_casadi.output import read_csv


def test_cli_writes_outputs(tmp_path):
    from pathlib import Path

    from cobra_casadi.cli import main

    toml = tmp_path / "sc.toml"
    toml.write_text(
        Path(SCENARIO).read_text() + "\n[mpc]\nhorizon = 40\n[mpc.solver]\ncompile = false\n"
    )
    out = tmp_path / "run"
    rc = main(
        [
            "mpc",
            str(toml),
            "--plant",
            "cascade",
            "--reference",
            "step:-10@0.2",
            "--duration",
            "0.5",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    for name in (
        "trajectory.csv",
        "summary.json",
        "heading.png",
        "tilt.png",
        "shape.png",
        "normal_force.png",
        "solve_time.png",
    ):
        assert (out / name).exists(), name
    # what the files say is the run: the step reference, b̈ within its bound, the summary's
    # numbers those of the trajectory
    cols = read_csv(out / "trajectory.csv")
    summary = json.loads((out / "summary.json").read_text())
    t, ref = cols["t"], cols["heading_ref_deg"]
    assert np.all(ref[t < 0.2 - 1e-9] == 0.0) and np.all(ref[t >= 0.2 + 1e-9] == -10.0)
    limits = MPCSettings().limits  # the file sets the horizon and compile only
    assert np.abs(cols["u"]).max() <= limits.ddb_max + 1e-9
    assert summary["max_abs_db_m_s"] <= limits.db_max + 1e-9
    assert summary["final_heading_deg"] == pytest.approx(cols["heading_deg"][-1], abs=1e-9)
    assert summary["final_heading_error_deg"] == pytest.approx(
        cols["heading_deg"][-1] + 10.0, abs=1e-9
    )
    assert np.all(cols["solver_status"] == 0.0) and summary["solver_failures"] == 0  # 1: fallback
    # and it steers to the step: measured +0.42 deg from -10 at 0.5 s, the ring with b held
    # +3.11 deg from it
    free_error = summary["uncontrolled"]["final_heading_deg"] + 10.0
    assert abs(summary["final_heading_error_deg"]) < 0.5 * abs(free_error), (summary, free_error)
    assert main(["mpc", SCENARIO, "--reference", "step:x", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()
    with pytest.raises(SystemExit) as exit_:
        main(["mpc", SCENARIO, "--prediction", "fitted", "--out", str(tmp_path / "bad")])
    assert exit_.value.code == 2 and not (tmp_path / "bad").exists()


def test_the_report_of_the_robustness_table_alone_names_its_engine(scenario):
    """`make robustness-pybullet` runs no demo runs: the report has the PyBullet table and no
    empty runs table or figures section."""
    from cobra_casadi.experiments.demo import report

    row = {
        "case": "nominal",
        "reference": "hold",
        "rms_heading_error_after_2s_deg": 0.17,
        "ratio_to_nominal": 1.0,
        "max_abs_tilt_deg": 2.0,
        "min_normal_force_N": 35.7,
        "n_min_N": 11.37,
        "sustained_lift_off_s": None,
        "slope_estimate_final_deg": 15.0,
        "fell": False,
        "goal_met": True,
    }
    text = report([], [], scenario, 6.0, (), [row], "pybullet")
    assert "## Robustness on the PyBullet ring" in text and "| nominal | hold | 0.17 |" in text
    assert "| plant |" not in text and "## Figures" not in text


@pytest.mark.slow
def test_demo_writes_the_report(tmp_path, capsys):
    """``make mpc``'s module end to end on a short run: REPORT.md with both tables and figures."""
    from pathlib import Path

    from cobra_casadi.cli import main

    toml = tmp_path / "sc.toml"
    toml.write_text(
        Path(SCENARIO).read_text() + "\n[mpc]\nhorizon = 40\n[mpc.solver]\ncompile = false\n"
    )
    out = tmp_path / "demo"
    rc = main(
        [
            "demo",
            "--out",
            str(out),
            "--scenario",
            str(toml),
            "--duration",
            "0.5",
            "--plants",
            "cascade",
            "--references",
            "hold",
            "--unreachable",
            "step:+90@0.2",
            "--robustness",
            "hold",
            "--robustness-cases",
            "nominal,mass +20 %",
            "--no-reach",
            "--quiet",
        ]
    )
    assert rc == 0
    report = (out / "REPORT.md").read_text()
    assert "| cascade | cascade, arc | hold |" in report and "| step:+90@0.2 |" in report
    assert "## Robustness on the twin ring" in report and "| mass +20 % | hold |" in report
    assert "| slope 10° |" not in report  # the cases asked for, not all eight
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robustness_engine"] == "twin"
    assert [r["case"] for r in summary["robustness"]] == ["nominal", "mass +20 %"]
    bad_case = [
        "demo",
        "--out",
        str(tmp_path / "bad"),
        "--robustness-cases",
        "mass +30 %",
        "--quiet",
    ]
    assert main(bad_case) == 2 and not (tmp_path / "bad").exists()
    assert "--robustness-cases mass +30 %: valid: nominal, mass -20 %" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--out", str(tmp_path / "bad"), "--robustness-engine", "bullet", "--quiet"])
    assert exc.value.code == 2 and not (tmp_path / "bad").exists()
    assert (out / "cascade_stepplus90_at_0.2" / "heading.png").exists()
    assert main(["demo", "--out", str(tmp_path / "bad"), "--references", "step:x", "--quiet"]) == 2
    assert not (tmp_path / "bad").exists()
    assert (
        main(
            [
                "demo",
                "--out",
                str(tmp_path / "bad"),
                "--references",
                "",
                "--unreachable",
                "step:+90@x",
                "--quiet",
            ]
        )
        == 2
    )
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_reachability_brackets_the_uncontrolled_heading(scenario):
    from cobra_casadi.simulate import simulate

    rows = reachable_headings(
        scenario, times=(1.0,), settings=MPCSettings().updated({"model.rk_steps": 2, **FAST})
    )
    free = simulate(scenario.with_updates({"run.duration": 1.0}))["heading_deg"][-1]
    lo, hi = rows[0]["min_deg"], rows[0]["max_deg"]
    # measured [-15.4, -0.37] deg around the uncontrolled -4.91 deg: the bracket is strict
    # (b moves the heading both ways within 1 s) and its top stays below 0, the asymmetry of
    # the paper's start (docs/results/mpc-study.md: the ring falls into a right lean, turning
    # left is hard)
    assert lo < free - 5.0 and free + 2.0 < hi < 0.0, (lo, free, hi)
    assert rows[0]["min_status"] == rows[0]["max_status"] == "Solve_Succeeded"


@pytest.mark.slow
def test_unreachable_reference_is_reported(scenario):
    res = run_closed_loop(
        scenario, "step:+90@1", settings=MPCSettings().updated(SHORT), duration=2.0, progress=False
    )
    s = res.summary
    assert s["reference_unreachable"] is True
    assert s["governed_steps"] == 40
    assert all(v == 0 for v in s["constraint_violations"].values()), s["constraint_violations"]
    assert s["solve_ms"]["steps"] == 40
