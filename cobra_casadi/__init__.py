"""cobra-casadi: the tumbling cascade model of the COBRA snake robot, derived with SymPy and
run as compiled CasADi code.

Public entry points
-------------------
load_model()                 the generated Functions (compiled C, or serialized SX).
Scenario, simulate()         scenarios and their CVODES runs (a ``Trajectory``).
cobra_casadi.cli.main        the ``cobra`` command (simulate, validate, mpc, sweep).
"""

from .model import ModelOutOfDate, load_model
from .scenario import Scenario
from .simulate import simulate
from .trajectory import SimulationError, Trajectory

__all__ = ["ModelOutOfDate", "Scenario", "SimulationError", "Trajectory", "load_model", "simulate"]
