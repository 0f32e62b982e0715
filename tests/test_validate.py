"""`cobra validate`: thresholds file, the report and its figures, and a non-zero exit naming the
breached threshold.  A shortened pair (0.6 s, impulse at 0.3 s, 26 elements) keeps it fast; the
full-size comparison is `make validate`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from paper import short_pair

from cobra_casadi.cli import main as cli_main
from cobra_casadi.output import read_csv
from cobra_casadi.validation import (
    DEFAULT_THRESHOLDS,
    Threshold,
    check_thresholds,
    load_thresholds,
)

#: the short run's own thresholds (its ring is a 26-gon that hops, not the paper's ring)
SHORT_THRESHOLDS = Path(__file__).with_name("validation_short.toml")

FIGURES = (
    "snapshots.png",
    "animation.gif",
    "input.png",
    "com_path.png",
    "heading.png",
    "tilt.png",
    "speed.png",
    "normal_force.png",
    "engines.png",
    "convergence.png",
    "explain.png",
    "contact.png",
    "box.png",
    "tall.png",
)


def test_repo_thresholds_parse_and_explain_themselves():
    thresholds = load_thresholds(DEFAULT_THRESHOLDS)
    assert len(thresholds) >= 8
    for th in thresholds.values():
        assert th.why, f"{th.name} needs a why"


@pytest.mark.parametrize(
    "text, words",
    [
        ("[thresholds.x]\nmetric = 'a'\n", "needs max and/or min, or equals"),
        ("[thresholds.x]\nmetric = 'a'\nmax = 'big'\n", "must be a finite number"),
        ("[thresholds.x]\nmetric = 'a'\nmax = 1\nlimit = 2\n", "unknown key(s) limit"),
        ("[thresholds.x\n", "malformed TOML"),
        ("title = 'no thresholds'\n", "needs a [thresholds.NAME] table"),
        ("[thresholds.x]\nmetric = 'a'\nmax = 1\nengines = ['bullet']\n", "pybullet, twin"),
    ],
)
def test_bad_thresholds_files_are_rejected(tmp_path, text, words):
    path = tmp_path / "v.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        load_thresholds(path)
    assert words in str(err.value)


def test_one_engine_skips_only_the_other_rings_thresholds_and_still_catches_a_misspelling():
    """With --engine twin, a threshold on the PyBullet ring is not run; a misspelled metric of
    the twin's (or of the cascade model's) is still an error, not a silent pass."""
    pybullet = Threshold(
        "tracking", "with_input.discrete.max_tracking_error_mm", max=1.0, engines=("pybullet",)
    )
    twin = Threshold("twin_ground", "with_input.twin.lifted_off", equals=False, engines=("twin",))
    metrics = {"with_input.twin.lifted_off": False}
    rows = check_thresholds(metrics, {"a": pybullet, "b": twin}, engines=("twin",))
    assert rows[0]["not_run"] and rows[0]["pass"] and rows[1]["pass"] and "not_run" not in rows[1]
    for typo in (
        Threshold("t", "with_input.twin.liftedoff", equals=False, engines=("twin",)),
        Threshold("c", "with_input.cascade.contact_loss", max=1.0),
    ):
        with pytest.raises(ValueError, match="unknown metric"):
            check_thresholds(metrics, {"t": typo}, engines=("twin",))
    with pytest.raises(ValueError, match="unknown metric"):
        check_thresholds(metrics, {"a": pybullet})  # both rings ran: its metric must be there


@pytest.mark.pybullet
def test_validate_writes_the_report_and_exits_nonzero_naming_the_breach(tmp_path, capsys):
    pair = short_pair(tmp_path)
    strict = tmp_path / "strict.toml"
    strict.write_text(
        "[thresholds.tracking]\nmetric = 'with_input.discrete.max_tracking_error_mm'\nmax = "
        "1.0\nwhy = 'shape held'\n[thresholds.impossible_heading]\nmetric = "
        "'with_input.angle.heading_rms_deg'\nmax = 0.0\nwhy = 'cannot hold'\n"
    )
    out = tmp_path / "out"
    code = cli_main(["validate", *pair, "--out", str(out), "--thresholds", str(strict), "--quiet"])
    assert code == 1
    err = capsys.readouterr().err
    assert (
        "threshold impossible_heading exceeded" in err and "with_input.angle.heading_rms_deg" in err
    )
    assert "tracking" not in err
    for name in FIGURES + ("REPORT.md", "metrics.csv", "metrics.json"):
        assert (out / name).stat().st_size > 200, name
    report = (out / "REPORT.md").read_text()
    assert "impossible_heading" in report and "cannot hold" in report and "![" in report
    data = json.loads((out / "metrics.json").read_text())
    assert data["passed"] is False
    metrics = data["metrics"]
    assert 0 <= metrics["with_input.discrete.max_tracking_error_mm"] < 1.0
    # the metric is the RMS of the written trajectories' heading difference over their span
    ring = read_csv(out / "paper_impulse_discrete" / "trajectory.csv")
    cascade = read_csv(out / "paper_impulse_cascade_angle" / "trajectory.csv")
    t = cascade["t"][cascade["t"] <= metrics["with_input.angle.compared_until_s"] + 1e-9]
    dh = np.interp(t, ring["t"], ring["heading_deg"]) - np.interp(
        t, cascade["t"], cascade["heading_deg"]
    )
    assert metrics["with_input.angle.heading_rms_deg"] == pytest.approx(
        math.sqrt(np.mean(dh**2)), rel=1e-6
    )
    # the short run's own thresholds hold on both engines (the twin alone: below)
    short = check_thresholds(metrics, load_thresholds(SHORT_THRESHOLDS))
    assert [r["threshold"] for r in short if not r["pass"]] == [] and len(short) == 18
    assert isinstance(metrics["effect.sign_agree_angle.heading_effect_mean_deg"], bool)
    assert "convergence.heading_max_deg" in metrics
    # every threshold of the repo's validation.toml names a metric the run produces
    rows = check_thresholds(metrics, load_thresholds(DEFAULT_THRESHOLDS))
    assert rows and all(r["metric"] in metrics for r in rows)
    for run in (
        "paper_impulse_discrete",
        "paper_no_input_cascade_arc",
        "paper_impulse_cascade_angle",
    ):
        assert (out / run / "trajectory.csv").exists()


def test_validate_rejects_a_pair_in_the_wrong_order(tmp_path):
    pair = short_pair(tmp_path)
    assert cli_main(["validate", pair[1], pair[0], "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert not (tmp_path / "o").exists()


def test_validate_on_the_twin_alone_reports_the_pybullet_thresholds_as_not_run(tmp_path):
    pair = short_pair(tmp_path)
    out = tmp_path / "out"
    args = ["validate", *pair, "--out", str(out), "--engine", "twin", "--quiet"]
    assert cli_main([*args, "--thresholds", str(SHORT_THRESHOLDS)]) == 0
    data = json.loads((out / "metrics.json").read_text())
    assert data["engines"] == ["twin"] and data["passed"] is True
    rows = {r["threshold"]: r for r in data["thresholds"]}
    assert rows["tracking_with_input"].get("not_run") and rows["tracking_with_input"]["pass"]
    assert sum(not r.get("not_run") for r in rows.values()) == 11
    assert not rows["twin_convergence_heading"].get("not_run")
    assert "with_input.twin_angle.heading_rms_deg" in data["metrics"]
    assert not any(k.startswith("with_input.discrete.") for k in data["metrics"])
    assert (out / "explain.png").exists() and not (out / "engines.png").exists()
    assert "not run" in (out / "REPORT.md").read_text()


@pytest.mark.pybullet
@pytest.mark.slow
def test_the_runs_on_every_core_give_the_one_worker_metrics(tmp_path):
    """The runs are independent and deterministic: on a pool of two they give the metrics of
    one worker, in the same order, but for the wall-clock ones; the frames come back too."""
    from cobra_casadi.validation.runs import run_validation

    pair = short_pair(tmp_path)
    one = run_validation(pair, quiet=True, workers=1)
    two = run_validation(pair, quiet=True, workers=2)
    assert one["workers"] == 1 and two["workers"] == 2
    assert list(one["metrics"]) == list(two["metrics"])
    clock = [k for k in one["metrics"] if "wall" in k]
    assert len(clock) == 6
    for k, v in one["metrics"].items():
        if k not in clock:
            assert two["metrics"][k] == v or (v != v and two["metrics"][k] != two["metrics"][k]), k
    frames = one["frames"]["with_input"].frames, two["frames"]["with_input"].frames
    assert frames[0] and list(frames[0]) == list(frames[1])
    assert all(np.array_equal(frames[0][t], frames[1][t]) for t in frames[0])
    for role in one["runs"]:
        assert list(one["runs"][role]) == list(two["runs"][role])


@pytest.mark.parametrize("workers", ["0", "-2"])
def test_validate_rejects_a_worker_count_below_one(tmp_path, capsys, workers):
    pair = short_pair(tmp_path)
    out = tmp_path / "o"
    assert cli_main(["validate", *pair, "--out", str(out), "--workers", workers]) == 2
    assert f"--workers = {workers}" in capsys.readouterr().err and not out.exists()
