"""Identification of the "ring" prediction model (cobra_casadi.control.patch) from twin runs:
the data, the fit and the command.  The controller reads the fitted file; it never imports this
package.

Modules (re-exported here)
--------------------------
runs      excitation(...), twin_runs(...), closed_runs(...): the identification's twin runs.
fit       identify(scenario, settings, ...) -> PatchModel, identify_slopes(...) -> RingPatch,
          held_out_rms(scenario, model), identification_settings(settings).
command   main_identify(args) (``cobra identify``, ``make identify``: writes
          generated/ring_patch.json, ~45 min per slope on one core, the first fit ~12 min of
          it; its arguments in cobra_casadi.cli).
"""

from .command import main_identify
from .fit import held_out_rms, identification_settings, identify, identify_slopes
from .runs import closed_runs, excitation, twin_runs

__all__ = [
    "closed_runs",
    "excitation",
    "held_out_rms",
    "identification_settings",
    "identify",
    "identify_slopes",
    "main_identify",
    "twin_runs",
]
