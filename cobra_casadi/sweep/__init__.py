"""Parameter sweeps: the input's heading effect over grids of scenarios, in the cascade model or on
the discrete ring, and where the two agree (compare sweeps), on every core or on Dask.

spec       Sweep, Axis, load_sweep: what a sweep is.
worker     run_chunk, point_metrics, ring_point_metrics: one chunk in whatever process runs it.
table      columns, suffix: the results table's columns, in order.
executors  Execution; local processes or Dask.
store      the output folder: chunks, sweep.json, the assembled table.
run        run_sweep, main_sweep (``cobra sweep``).
validity   a compare point's verdict, VALIDITY.md.
Figures: cobra_casadi.figures.sweep, cobra_casadi.figures.validity.

Public entry points
-------------------
load_sweep(path) -> Sweep            parse and check a sweep file (schema: docs/guide/sweeps.md).
Sweep.from_dict(data, where, root)   the same from a dict (``root``: folder for a relative base).
run_sweep(sweep, out, ...) -> SweepResult    run it (local processes or Dask), write DIR.
point_metrics(scenario, times)       the numbers one run contributes (equal to simulate()'s).
ring_point_metrics(scenario, times)  the same from a run of the discrete ring.
main_sweep(args) -> int              ``cobra sweep SWEEP.toml --out DIR [...]``.

Each point is the base scenario with the swept fields replaced; it runs twice: as given and as
its no-input baseline (the same scenario with ``input.kind = "constant"``; the baseline's
amplitude, t0 and sharpness, which a constant b ignores, are reset to the base's so that points
differing only in them share one baseline run, cached per process).  The table's "effect"
columns are (with input) minus (without) at the end and at the fixed ``times``.

DIR holds sweep.json (what is being run), chunks/chunk-NNNNNN.parquet (one per finished chunk,
written under a temporary name and renamed, so a killed sweep loses only the chunks in flight),
and, when every chunk is done, results.parquet, results.csv and the PNG figures.
"""

from .executors import Execution
from .run import SweepResult, main_sweep, run_sweep
from .spec import MODELS, STATUSES, SWEEPABLE_TABLES, Axis, Sweep, load_sweep, sweepable_fields
from .worker import point_metrics, ring_point_metrics, run_chunk, trajectory_metrics

__all__ = [
    "MODELS",
    "STATUSES",
    "SWEEPABLE_TABLES",
    "Axis",
    "Execution",
    "Sweep",
    "SweepResult",
    "load_sweep",
    "main_sweep",
    "point_metrics",
    "ring_point_metrics",
    "run_chunk",
    "run_sweep",
    "sweepable_fields",
    "trajectory_metrics",
]
