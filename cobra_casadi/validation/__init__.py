"""``cobra validate``: the paper's comparison of the cascade model with the discrete ring, measured.

thresholds  validation.toml: Threshold, load_thresholds, check_thresholds.
metrics     compare, input_effect, flat_metrics.
runs        run_validation: the pair, the convergence, explanation, box and tall-shape runs.
report      REPORT.md.
command     main_validate (``cobra validate``).
Figures: cobra_casadi.figures.ring and figures.runs.

Public entry points
-------------------
main_validate(args) -> int          the CLI command (0: every threshold holds, 1: one is exceeded).
run_validation(scenarios, ...)      the runs and metrics without writing anything.
load_thresholds(path)               validation.toml as {name: Threshold}.
compare(discrete, cascade)          agreement metrics of two trajectories.

The pair is (with input, without input): by default scenarios/paper_impulse.toml and
scenarios/paper_no_input.toml; a single scenario gets its partner by holding b at b0.  Each runs
in the cascade model (mass models "arc" and "angle") and on both discrete rings on the paper's
contact law: the PyBullet ring ("discrete", as the outputs have always called it) and its
engine-free twin ("twin").  The input scenario runs once more on PyBullet at half the step and on
the twin at tighter tolerances (convergence), on the twin with point contacts (r_s = 0) and in
the twin's continuum limit (why the rings and the cascade model part), and on PyBullet with box
elements; a taller shape (b held at TALL_B, the pointed end down) runs on all three models.
The thresholds compare the rings with the cascade model of the same mass distribution
("angle": equal lumps at equal hub angles, how the rings are built), and the rings with each
other; the "arc" figures are reported beside them.
"""

from .command import main_validate
from .metrics import compare, flat_metrics, input_effect
from .runs import ENGINES, continuum_scenario, run_validation, scenario_pair
from .thresholds import DEFAULT_THRESHOLDS, Threshold, check_thresholds, load_thresholds

__all__ = [
    "DEFAULT_THRESHOLDS",
    "ENGINES",
    "Threshold",
    "check_thresholds",
    "compare",
    "continuum_scenario",
    "flat_metrics",
    "input_effect",
    "load_thresholds",
    "main_validate",
    "run_validation",
    "scenario_pair",
]
