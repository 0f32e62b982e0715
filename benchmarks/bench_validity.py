"""Ring sweeps (issue 14): twin runs of the 4 s paper scenario per minute, and cascade-vs-twin
compare points per minute, on 1 and 2 local workers side by side.

``run()`` sweeps the paper scenario on the twin over the impulse time t0 (1.9–2.1 s: the paper's
settings, every point a 4 s run; the no-input baseline is shared) with 1 and then 2 workers, and
prints twin runs per minute (executor start-up included, table and figures excluded); then a
compare sweep (slope × spin, both models with and without input at every point) on 2 workers,
in points per minute.  Goal (issue 14): >= 150 twin runs/min on 2 cores.  "cores obtained" =
worker CPU time / wall time.  The twin is also timed at a looser CVODES tolerance (rtol 1e-4),
printed with its heading error against an rtol 1e-9 run of the paper scenario, beside the
default's.

    python -m benchmarks.bench_validity [POINTS]
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from pathlib import Path

from cobra_build import REPO

GOAL_TWIN_RUNS_PER_MIN = 150


#: the looser CVODES tolerance measured beside the default (its accuracy printed with it)
LOOSE_RTOL, LOOSE_ATOL = 1e-4, 1e-6


def twin_sweep(points: int, rtol: float | None = None, atol: float | None = None):
    from cobra_casadi import Scenario
    from cobra_casadi.sweep import Sweep

    base = Scenario.from_toml(REPO / "scenarios" / "paper_impulse.toml").to_dict()
    if rtol is not None:
        base["discrete"].update(rtol=rtol, atol=atol)
    return Sweep.from_dict(
        {
            "name": "bench_twin",
            "base": base,
            "model": "twin",
            "chunk_size": 1,
            "grid": {"input.t0": {"start": 1.9, "stop": 2.1, "num": points}},
        },
        where="bench",
    )


def tolerance_errors(*tolerances) -> list[float]:
    """Largest heading difference (deg) of the paper's twin run at each (rtol, atol) from the
    same run at rtol 1e-9, atol 1e-11 (run once)."""
    import numpy as np

    from cobra_casadi import Scenario
    from cobra_sim.twin import simulate_twin

    sc = Scenario.from_toml(REPO / "scenarios" / "paper_impulse.toml").with_engine("twin")

    def heading(rtol, atol):
        tol = {"discrete.rtol": rtol, "discrete.atol": atol}
        return simulate_twin(sc.with_updates(tol), progress=False)["heading_deg"]

    reference = heading(1e-9, 1e-11)
    return [float(np.max(np.abs(heading(r, a) - reference))) for r, a in tolerances]


def compare_sweep():
    from cobra_casadi.sweep import Sweep

    return Sweep.from_dict(
        {
            "name": "bench_compare",
            "base": {"ring": {"mass_model": "angle"}},
            "model": "twin",
            "compare": True,
            "chunk_size": 1,
            "grid": {
                "slope.angle_deg": [10.0, 15.0, 20.0, 25.0],
                "initial.spin_rate": [2 * math.pi, 4 * math.pi],
            },
        },
        where="bench",
    )


def _timed(sweep, out, workers):
    from cobra_casadi.sweep import Execution, run_sweep

    return run_sweep(sweep, out, Execution(workers=workers, progress=False, figures=False))


def run(points: int = 16) -> None:
    from cobra_casadi.model import load_model

    load_model()
    cores = len(os.sched_getaffinity(0))
    sweep = twin_sweep(points)
    print(
        f"ring sweep benchmark: {sweep.n_points} twin points of the 4 s paper scenario "
        f"(input.t0 1.9–2.1 s, one shared baseline per worker); {cores} cores, load average "
        f"{os.getloadavg()[0]:.2f}"
    )
    with tempfile.TemporaryDirectory(prefix="bench_validity_") as tmp:
        res = {}
        for workers in (1, 2):
            r = _timed(sweep, Path(tmp) / f"twin_{workers}", workers)
            res[workers] = r
            print(
                f"  twin, {workers} worker(s): {r.runs_per_minute:6.1f} runs/min ({r.runs} runs in "
                f"{r.wall_time_s:.1f} s; worker CPU {r.cpu_time_s / r.runs:.2f} s/run, cores "
                f"obtained {r.cpu_time_s / r.wall_time_s:.2f})"
            )
        two = res[2]
        met = two.runs_per_minute >= GOAL_TWIN_RUNS_PER_MIN
        per_run = two.cpu_time_s / two.runs
        print(
            f"  twin, 2 workers vs goal {GOAL_TWIN_RUNS_PER_MIN} runs/min: "
            f"{'met' if met else 'NOT met'}; at {per_run:.2f} s of CPU per run, {cores} free "
            f"cores would give {cores * 60 / per_run:.0f} runs/min"
        )
        same = (
            res[1]
            .table.drop_columns(["wall_time_s"])
            .equals(res[2].table.drop_columns(["wall_time_s"]))
        )
        print(f"  tables identical on 1 and 2 workers: {'yes' if same else 'NO'}")
        default = sweep.base.discrete
        loose = _timed(twin_sweep(points, LOOSE_RTOL, LOOSE_ATOL), Path(tmp) / "loose", 2)
        err_loose, err_default = tolerance_errors(
            (LOOSE_RTOL, LOOSE_ATOL), (default.rtol, default.atol)
        )
        print(
            f"  twin at rtol {LOOSE_RTOL:g} / atol {LOOSE_ATOL:g}, 2 workers: "
            f"{loose.runs_per_minute:6.1f} runs/min (goal "
            f"{'met' if loose.runs_per_minute >= GOAL_TWIN_RUNS_PER_MIN else 'NOT met'}); "
            f"heading from the rtol 1e-9 run: {err_loose:.4f} deg at most, against "
            f"{err_default:.4f} deg at the default rtol {default.rtol:g} / atol {default.atol:g}"
        )
        cmp = compare_sweep()
        r = _timed(cmp, Path(tmp) / "compare", 2)
        print(
            f"  compare (cascade vs twin, slope x spin), 2 workers: "
            f"{60 * r.points_run / r.wall_time_s:.1f} points/min ({r.points_run} points, "
            f"{r.runs} runs of either model in {r.wall_time_s:.1f} s; cores obtained "
            f"{r.cpu_time_s / r.wall_time_s:.2f})"
        )


if __name__ == "__main__":
    run(int(sys.argv[1]) if len(sys.argv) > 1 else 16)
