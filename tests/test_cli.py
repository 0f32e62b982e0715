"""`cobra simulate` end to end, and every bad input: exit status 2, a clear message, no files."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from paper import squeeze_lift_off_time

from cobra_build import REPO
from cobra_casadi.cli import main
from cobra_casadi.output import read_csv
from cobra_casadi.trajectory import CSV_COLUMNS

SCEN = REPO / "scenarios"
REQUIRED = [
    "t",
    "heading_deg",
    "tilt_deg",
    "spin_rate",
    "heading_rate",
    "tilt_rate",
    "com_x",
    "com_y",
    "com_z",
    "contact_x",
    "contact_y",
    "speed",
    "a",
    "b",
    "normal_force",
    "friction_x",
    "friction_y",
    "friction_ratio",
    "theta",
    "psi",
    "phi",
    "dtheta",
    "dpsi",
    "dphi",
    "pc_x",
    "pc_y",
]
FIGURES = ["heading.png", "com_path.png", "speed.png", "normal_force.png", "input.png"]


@pytest.mark.parametrize("name", ["paper_impulse", "paper_no_input", "circle"])
def test_simulate_writes_csv_summary_and_figures(tmp_path, name, capsys):
    out = tmp_path / "run"
    assert main(["simulate", str(SCEN / f"{name}.toml"), "--out", str(out)]) == 0
    with open(out / "trajectory.csv") as fh:
        header = fh.readline().strip().split(",")
    assert header[: len(REQUIRED)] == REQUIRED
    assert list(CSV_COLUMNS[: len(REQUIRED)]) == REQUIRED
    cols = read_csv(out / "trajectory.csv")
    assert len(cols["t"]) == 401 and cols["t"][-1] == pytest.approx(4.0)
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "scenario",
        "final_heading_deg",
        "final_tilt_deg",
        "heading_change_deg",
        "distance_travelled_m",
        "min_normal_force_N",
        "min_normal_force_time_s",
        "max_friction_ratio",
        "contact_loss_time_s",
        "solver",
    ):
        assert key in summary
    assert summary["scenario"] == name
    assert {"steps", "rhs_evaluations", "wall_time_s"} <= set(summary["solver"])
    for fig in FIGURES:
        assert (out / fig).stat().st_size > 10_000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_two_scenarios_overlay(tmp_path):
    out = tmp_path / "pair"
    assert (
        main(
            [
                "simulate",
                str(SCEN / "paper_impulse.toml"),
                str(SCEN / "paper_no_input.toml"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert (out / "paper_impulse" / "trajectory.csv").exists() and (
        out / "paper_no_input" / "summary.json"
    ).exists()
    assert (out / "heading.png").stat().st_size > 10_000


def test_console_script_and_module_exit_status(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[input]\nb0 = 0.3\namplitude = 0.2\n")
    for cmd in (
        [str(Path(sys.executable).parent / "cobra")],
        [sys.executable, "-m", "cobra_casadi"],
    ):
        r = subprocess.run(
            cmd + ["simulate", str(bad), "--out", str(tmp_path / "o")],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 2
        assert "cobra: error:" in r.stderr and "0.5" in r.stderr and "0.396" in r.stderr
        assert not (tmp_path / "o").exists()


def test_the_parser_imports_no_command_it_does_not_run():
    """``cobra --help`` and every sub-command parse without importing the experiment harness
    or the identification (they were +0.10 s on every call); ``cobra demo`` imports them."""
    probe = (
        "import sys, cobra_casadi.cli as c; c.build_parser().parse_args({args}); "
        "print(sorted({{m.split('.')[1] for m in sys.modules "
        "if m.startswith(('cobra_casadi.experiments', 'cobra_casadi.identification'))}}))"
    )
    for args in (["identify", "--runs", "10"], ["demo"], ["optimum"]):
        r = subprocess.run(
            [sys.executable, "-c", probe.format(args=args)], capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == "[]"
    with pytest.raises(SystemExit):
        main(["demo", "--robustness-cases"])  # a value is required


BAD = {
    "paper_literal": (
        "[input]\nb0 = 0.3\namplitude = 0.2\n",
        r"input b\(t\) = 0.5 m is outside the feasible band .* at t = 2 s",
    ),
    "unknown_key": (
        "[ring]\nradius = 1.0\n",
        r"unknown key\(s\) radius in \[ring\]; valid keys: mass, mass_model, perimeter",
    ),
    "unknown_table": ("[wheel]\nx = 1\n", r"unknown key\(s\) wheel; valid keys:"),
    "malformed": ("[ring\nmass = 6\n", r"malformed TOML"),
    "nan": ("[input]\nb0 = nan\n", r"input.b0 = nan is not finite"),
    "inf_mass": ("[ring]\nmass = inf\n", r"ring.mass = inf is not finite"),
    "slope_90": ("[slope]\nangle_deg = 90.0\n", r"slope.angle_deg = 90.0 is outside \(-90, 90\)"),
    "slope_-95": (
        "[slope]\nangle_deg = -95.0\n",
        r"slope.angle_deg = -95.0 is outside \(-90, 90\)",
    ),
    "duration_0": ("[run]\nduration = 0.0\n", r"run.duration = 0.0 must be > 0"),
    "output_dt_neg": ("[run]\noutput_dt = -0.01\n", r"run.output_dt = -0.01 must be > 0"),
    "mass_0": ("[ring]\nmass = 0.0\n", r"ring.mass = 0.0 must be > 0"),
    "perimeter_neg": ("[ring]\nperimeter = -1.6\n", r"ring.perimeter = -1.6 must be > 0"),
    "wrong_type": ('[ring]\nmass = "six"\n', r"ring.mass = 'six' must be a number"),
    "b_too_small": (
        '[input]\nkind = "constant"\nb0 = 0.001\n',
        r"b\(t\) = 0.001 m is outside the feasible band \[0.004, 0.396\] m",
    ),
    "step_too_far": (
        '[input]\nkind = "step"\nb0 = 0.2\namplitude = 0.3\n',
        r"b\(t\) = 0.5 m is outside .* at t = 4 s",
    ),
    "bad_kind": (
        '[input]\nkind = "ramp"\n',
        r"input.kind = 'ramp'; valid: constant, impulse, step",
    ),
    "cvodes": ("[run]\nrtol = 1e-17\natol = 1e-20\n", r"CVODES failed after t = 0 s of 4.0 s"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_fails_cleanly(tmp_path, capsys, case):
    text, pattern = BAD[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cobra: error: ")
    import re

    assert re.search(pattern, err), err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_missing_file(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read scenario" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_contact_loss_is_reported(tmp_path, capsys):
    path = tmp_path / "lift.toml"
    path.write_text(
        'name = "lift"\n[input]\nb0 = 0.12\namplitude = 0.2\nt0 = 1.0\nsharpness = '
        "25.0\n[run]\nduration = 2.0\n"
    )
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0
    assert "contact lost (normal force <= 0) at t = " in capsys.readouterr().out
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    # where b̈ falls below −g cos α (tests/paper.py; measured 0.9544 against 0.9545 s)
    expected = squeeze_lift_off_time(amplitude=0.2, sharpness=25.0, t0=1.0)
    assert s["contact_loss_time_s"] == pytest.approx(expected, abs=5e-3)
