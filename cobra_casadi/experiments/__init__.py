"""The experiment harness of the controller: what runs it, measures it and writes it up.

loop         run_closed_loop -> MPCResult, summarize: the controller steering a plant.
report       write_outputs, format_summary, main_mpc (``cobra mpc``).
robustness   run_robustness: the ring controller on perturbed plants.
reach        reachable_headings: the heading range the shape can reach.
optimum      ring_optimum: the whole-run optimum on the twin itself (IPOPT through its CVODES),
             the best heading the ring allows (``cobra optimum``; not imported here).
plancheck    plan_check: the controller's plans replayed on a copy of the twin, the prediction
             model's heading error by look-ahead along a closed loop.
demo         ``make mpc`` (``cobra demo``; not imported here).

The controller itself is cobra_casadi.control, which never imports this package.  The public
names are importable from here: ``from cobra_casadi.experiments import run_closed_loop``.
"""

from .loop import MPCResult, run_closed_loop, summarize
from .plancheck import PlanCheck, plan_check
from .reach import reachable_headings
from .report import MPC_COLUMNS, format_summary, main_mpc, write_outputs
from .robustness import run_robustness

__all__ = [
    "MPC_COLUMNS",
    "MPCResult",
    "PlanCheck",
    "format_summary",
    "main_mpc",
    "plan_check",
    "reachable_headings",
    "run_closed_loop",
    "run_robustness",
    "summarize",
    "write_outputs",
]
