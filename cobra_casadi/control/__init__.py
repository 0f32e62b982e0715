"""Closed-loop heading control of the tumbling ring by nonlinear MPC: one module per job.

settings     MPCSettings (the [mpc] tables) and every tuning constant, with its reason.
predictions  the prediction models (cascade, ring, patch) and the defaults each brings.
flat_schema  MOVED: where each key of the old flat [mpc] table went.
model        the controller's state z, input u and the prediction model's pieces.
ocp          HeadingOCP: the problem (dynamics, constraints, cost, bounds).
transcription  MultipleShooting: its layout, parameters, NLP and initial guess.
safety       SafetyFilter: the input actually applied (b band, |ḃ|, N, friction over the interval).
compile      compile_function: compiled solver functions, cached by hash.
solvers      the Solver protocol, SolveResult/SolverStatus, RTISolver, NLPSolver, make_solver.
controller   Controller: receding horizon, warm start, fallback on failure; StepInfo.
estimator    DisturbanceObserver: the model's acceleration error, estimated for the OCP.
reference    Reference, parse_reference.
plants       the Plant protocol, CascadePlant, DiscretePlant (PyBullet or the twin), make_plant.
patch        the ring prediction model: the contact patch's correction, read from the file that
             cobra_casadi.identification fits (``cobra identify``); so not imported here.
couple       PatchCouple: the derived patch model's couple, linearised along the plan for the
             "patch" prediction model (no identification).

The public names are importable from here: ``from cobra_casadi.control import HeadingOCP``.
What runs the controller (the closed loop, its report, robustness, reach, the whole-run
optimum, the plan check, the demo) is cobra_casadi.experiments; control/ imports neither it
nor the identification.
"""

from .controller import Controller, StepInfo
from .couple import PatchCouple
from .estimator import DisturbanceObserver
from .model import NU, NZ, Z_NAMES, z_from_x
from .ocp import HeadingOCP
from .plants import CascadePlant, DiscretePlant, Plant, make_plant
from .predictions import PREDICTION_MODELS, PredictionModel
from .reference import Reference, parse_reference
from .safety import SafetyFilter
from .settings import MPCSettings, goal_task
from .solvers import NLPSolver, RTISolver, Solver, SolveResult, SolverStatus, make_solver

__all__ = [
    "NU",
    "NZ",
    "Z_NAMES",
    "CascadePlant",
    "Controller",
    "DiscretePlant",
    "DisturbanceObserver",
    "HeadingOCP",
    "MPCSettings",
    "PREDICTION_MODELS",
    "PredictionModel",
    "NLPSolver",
    "PatchCouple",
    "Plant",
    "RTISolver",
    "Reference",
    "SafetyFilter",
    "SolveResult",
    "Solver",
    "SolverStatus",
    "StepInfo",
    "goal_task",
    "make_plant",
    "make_solver",
    "parse_reference",
    "z_from_x",
]
