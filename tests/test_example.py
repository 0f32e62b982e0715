"""The worked example (examples/worked_example.py) runs top to bottom on its short setting and
writes what it promises: the paper's figures and a validity map with its VALIDITY.md."""

import subprocess
import sys

import pytest

from cobra_build import REPO


@pytest.mark.slow
def test_the_worked_example_runs(tmp_path):
    out = tmp_path / "example"
    script = REPO / "examples" / "worked_example.py"
    run = subprocess.run(
        [sys.executable, str(script), "--short", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    text = run.stdout
    for step in ("1. the generated model", "2. cascade model", "3. twin (150 elements", "4. 6 "):
        assert step in text
    assert "5. validity map: the models agree at" in text and "of 4 points" in text
    for name in ("heading.png", "tilt.png", "speed.png", "normal_force.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    validity = out / "validity"
    assert (validity / "VALIDITY.md").read_text().startswith("# Where the cascade model holds")
    assert (validity / "validity_initial.spin_rate_vs_slope.angle_deg.png").stat().st_size > 10_000
    # the static check the example prints: at rest on the slope the normal force is the weight's
    # normal component (56.85 N for 6 kg on 15 degrees)
    assert "[-11.11301611  -3.91533116  56.85439414] N" in text
