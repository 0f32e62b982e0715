"""Closed-loop heading control of the tumbling ring by nonlinear MPC: one module per job.

settings     MPCSettings (the [mpc] table) and every tuning constant, with its reason.
model        the controller's state z, input u and the prediction model's pieces.
ocp          HeadingOCP: dynamics, constraints, cost, variable layout, the NLP.
safety       SafetyFilter: the input actually applied (b band, |ḃ|, N, friction over the interval).
compile      compile_function: compiled solver functions, cached by hash.
solvers      the Solver protocol, SolveResult/SolverStatus, RTISolver, NLPSolver, make_solver.
controller   Controller: receding horizon, warm start, fallback on failure; StepInfo.
estimator    DisturbanceObserver: the model's acceleration error, estimated for the OCP.
reference    Reference, parse_reference.
plants       the Plant protocol, CascadePlant, DiscretePlant (PyBullet or the twin), make_plant.
loop         run_closed_loop -> MPCResult, summarize.
report       write_outputs, format_summary, main_mpc (``cobra mpc``).
reach        reachable_headings.
patch        the ring prediction model: the contact patch's correction, read from the file that
             cobra_casadi.identification fits (``cobra identify``); so not imported here.
robustness   run_robustness: the ring controller on perturbed plants.
optimum      ring_optimum: the whole-run optimum on the twin itself (IPOPT through its CVODES),
             the best heading the ring allows (``cobra optimum``, so
             not imported here).
plancheck    plan_check: the controller's plans replayed on a copy of the twin, the prediction
             model's heading error by look-ahead along a closed loop.
demo         ``make mpc`` (cobra demo).

The public names are importable from here: ``from cobra_casadi.control import run_closed_loop``.
"""

from .controller import Controller, StepInfo
from .estimator import DisturbanceObserver
from .loop import MPCResult, run_closed_loop, summarize
from .model import NU, NZ, Z_NAMES, z_from_x
from .ocp import HeadingOCP
from .plancheck import PlanCheck, plan_check
from .plants import CascadePlant, DiscretePlant, Plant, make_plant
from .reach import reachable_headings
from .reference import Reference, parse_reference
from .report import MPC_COLUMNS, format_summary, main_mpc, write_outputs
from .robustness import run_robustness
from .safety import SafetyFilter
from .settings import MPCSettings, goal_task
from .solvers import NLPSolver, RTISolver, Solver, SolveResult, SolverStatus, make_solver

__all__ = [
    "MPC_COLUMNS",
    "NU",
    "NZ",
    "Z_NAMES",
    "CascadePlant",
    "Controller",
    "DiscretePlant",
    "DisturbanceObserver",
    "HeadingOCP",
    "MPCResult",
    "MPCSettings",
    "NLPSolver",
    "Plant",
    "PlanCheck",
    "RTISolver",
    "Reference",
    "SafetyFilter",
    "SolveResult",
    "Solver",
    "SolverStatus",
    "StepInfo",
    "format_summary",
    "goal_task",
    "main_mpc",
    "make_plant",
    "make_solver",
    "parse_reference",
    "plan_check",
    "reachable_headings",
    "run_closed_loop",
    "run_robustness",
    "summarize",
    "write_outputs",
    "z_from_x",
]
