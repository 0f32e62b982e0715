"""The whole-run optimum on the twin itself (issue 15): the twin as one differentiable CasADi
Function must be the twin that is stepped, its adjoint gradient must be the cost's derivative,
and IPOPT on it must improve on its start inside the shape envelope."""

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from cobra_casadi.cli import main as cli_main
from cobra_casadi.control.plants import make_plant
from cobra_casadi.experiments.optimum import heading_problem, replay, ring_optimum
from cobra_casadi.scenario import Scenario
from cobra_sim.twin import TwinRing

SCENARIO = "scenarios/paper_no_input.toml"
DT = 0.05


@pytest.fixture(scope="module")
def scenario():
    return Scenario.from_toml(SCENARIO).with_engine("twin")


@pytest.fixture(scope="module")
def settings(scenario):
    return scenario.mpc.updated({"model.mass_model": "angle"})


def test_shooting_is_the_stepped_twin(scenario, settings):
    """Six intervals of random b̈: every interval end of twin_shooting is the ring stepped by
    the MPC plant (to the solver's tolerance: rtol 1e-9 here; the plant restarts CVODES at
    every 10 ms output), b and ḃ integrate b̈, each column's impulse is that interval's contact
    impulse (the plant's 10 ms mean forces times 10 ms), and one interval is ``step_to``'s own
    integration, bit for bit."""
    scenario = scenario.with_updates({"discrete.rtol": 1e-9, "discrete.atol": 1e-11})
    band = settings.band(scenario.ring.perimeter)
    u = np.random.default_rng(3).uniform(-3.0, 3.0, 6)
    ring = TwinRing(scenario, band)
    X = np.array(ring.shooting(DT, len(u))(ring.shooting_start(), u))
    plant = make_plant("discrete", scenario, DT, b_range=band)
    b, db = scenario.input.b0, 0.0
    try:
        for k, uk in enumerate(u):
            cols = plant.step(float(uk), (k + 1) * DT)
            b, db = b + db * DT + 0.5 * uk * DT**2, db + uk * DT
            np.testing.assert_allclose(X[:12, k], plant.ring.x, rtol=1e-8, atol=1e-9)
            assert X[12, k] == pytest.approx(b, abs=1e-12)
            assert X[13, k] == pytest.approx(db, abs=1e-12)
            # a sample's force is the mean over the 10 ms that end at it: this interval's are the
            # step's samples after its first and the one that ends it
            forces = [*cols["normal_force"][1:], *plant.measure()["normal_force"]]
            assert len(forces) == round(DT / scenario.run.output_dt)
            impulse = float(np.sum(forces)) * scenario.run.output_dt
            assert X[16, k] == pytest.approx(impulse, rel=1e-4)
            assert X[16, k] / DT > 10.0  # the ring presses on the ground: N is tens of N
    finally:
        plant.close()
    # one interval from the start is step_to's own integration, to the bit
    ring = TwinRing(scenario, band)
    b0 = ring.b
    ring.step_to(DT, lambda t: (b0 + 0.5 * u[0] * t**2, u[0] * t, u[0]))
    assert np.array_equal(X[:14, 0], np.concatenate([ring.x, [ring.b, ring.db]]))


@pytest.mark.slow
def test_adjoint_gradient_is_the_cost_s_derivative(scenario, settings):
    """The gradient IPOPT gets (CVODES's adjoint through the chain of intervals) against central
    differences of the cost along two random directions, at tight tolerances (rtol 1e-8)."""
    tight = scenario.with_updates({"discrete.rtol": 1e-8, "discrete.atol": 1e-10})
    U, cost, _, _, _ = heading_problem(tight, "step:-5@0.1", settings, 0.3, 0.1)
    f = ca.Function("f", [U], [cost, ca.gradient(cost, U)])
    rng = np.random.default_rng(0)
    u = rng.uniform(-2.0, 2.0, U.shape[0])
    J, G = (np.array(v).ravel() for v in f(u))
    assert J[0] > 1.0  # a 5° step in 0.3 s: the cost is degrees squared, not zero
    h = 1e-4
    for _ in range(2):
        v = rng.standard_normal(U.shape[0])
        fd = (float(f(u + h * v)[0]) - float(f(u - h * v)[0])) / (2 * h)
        assert G @ v == pytest.approx(fd, rel=2e-3)


@pytest.mark.slow
def test_the_optimum_improves_on_its_start_inside_the_envelope(scenario, settings):
    """Three IPOPT iterations on a 0.5 s step from b̈ = 0: a lower cost than the start, the
    replay's RMS (10 ms samples) near the optimiser's (50 ms interval ends), and the replay keeps
    the band and |ḃ| bound; replaying b̈ = 0 is the start's cost."""
    ref = "step:-5@0.1"
    opt = ring_optimum(scenario, ref, settings, 0.5, max_iter=3, progress=False, track_from_s=0.1)
    assert opt.iterations >= 1 and len(opt.history) >= 1
    assert opt.rms_at_interval_ends_deg < opt.warm_rms_at_interval_ends_deg - 0.05
    assert opt.rms_heading_error_deg == pytest.approx(opt.rms_at_interval_ends_deg, abs=0.3)
    lo, hi = settings.band(scenario.ring.perimeter)
    s = opt.summary
    assert lo - 1e-9 <= s["b_range_m"][0] and s["b_range_m"][1] <= hi + 1e-9
    assert s["max_abs_db_m_s"] <= settings.limits.db_max + 1e-9
    assert np.max(np.abs(opt.ddb)) <= settings.limits.ddb_max + 1e-9
    held, _ = replay(scenario, np.zeros(10), settings, ref, 0.1)
    assert held["rms_heading_error_deg"] == pytest.approx(
        opt.warm_rms_at_interval_ends_deg, abs=0.3
    )


@pytest.mark.slow
def test_cli_writes_the_record_and_figures(tmp_path):
    """A 2.1 s run with one IPOPT iteration on a plant of 50 elements (the controller knows the
    nominal ring of 150; an integer field through --set): the JSON names the closed loop and
    the optimum, the b̈ table has both, and the figures are PNGs."""
    out = tmp_path / "opt"
    # the controller uncompiled: the RTI's C would take most of the test's time to build
    toml = tmp_path / "s.toml"
    toml.write_text(Path(SCENARIO).read_text() + "\n[mpc.solver]\ncompile = false\n")
    args = ["--duration", "2.1", "--max-iter", "1", "--set", "discrete.elements=50"]
    assert cli_main(["optimum", str(toml), *args, "--out", str(out), "--quiet"]) == 0
    rec = json.loads((out / "optimum.json").read_text())
    assert rec["reference"] == "step:-10" and rec["twin"]["elements"] == 50
    assert rec["plant_updates"] == {"discrete.elements": 50}
    cl, opt = rec["closed_loop"], rec["optimum"]
    assert math.isfinite(cl["rms_heading_error_after_2s_deg"])
    assert opt["rms_at_interval_ends_deg"] <= opt["warm_rms_at_interval_ends_deg"] + 1e-9
    head = (out / "ddb.csv").read_text().splitlines()[0]
    assert head == "t,ddb_optimum,ddb_closed_loop"
    for name in ("heading_error.png", "optimum_history.png", "heading.png", "input.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "args, message",
    [
        (["--max-iter", "0"], "--max-iter = 0 must be >= 1"),
        (["--set", "slope.steepness=3"], "unknown scenario field 'slope.steepness'"),
        (["--set", "slope.angle_deg"], "expected FIELD=VALUE"),
        (["--set", "slope.angle_deg=steep"], "'steep' is not a number"),
        (["--set", "discrete.elements=50.5"], "discrete.elements = 50.5 must be an integer"),
        (["--duration", "0.07"], "--duration = 0.07 s must be a positive multiple"),
        (["--reference", "turn"], "reference 'turn'"),
    ],
)
def test_cli_bad_input(tmp_path, capsys, args, message):
    out = tmp_path / "opt"
    assert cli_main(["optimum", SCENARIO, *args, "--out", str(out), "--quiet"]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
