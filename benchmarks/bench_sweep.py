"""Sweep throughput: runs of the 4 s paper scenario per minute, local processes and Dask.

``run()`` sweeps the paper scenario over impulse time t0 x initial spin rate (every point: the
impulse run and its no-input baseline, shared by the points of equal spin rate within a worker
process) with the local executor on 1 and 2 workers, then on a Dask LocalCluster of 2 workers,
and prints CVODES runs per minute (executor start-up included, table and figures excluded), the
1 -> 2 worker speed-up and Dask's overhead.  Goals (issue 6): >= 10,000 runs/minute on 2 cores,
speed-up >= 1.7x.  "cores obtained" = worker CPU time / wall time: on a machine shared with
other jobs it shows how much of the cores the sweep actually got.  Also checks that the three
tables are identical (wall times aside).

    python -m benchmarks.bench_sweep [POINTS]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cobra_build import REPO

GOAL_RUNS_PER_MIN = 10_000
GOAL_SPEEDUP = 1.7


def bench_sweep(points: int = 600):
    from cobra_casadi.sweep import Sweep

    n_spin = 10
    n_t0 = max(1, points // n_spin)
    data = {
        "name": "bench",
        "base": str(REPO / "scenarios" / "paper_impulse.toml"),
        "grid": {
            "input.t0": {"start": 1.5, "stop": 2.5, "num": n_t0},
            "initial.spin_rate": {"start": 6.0, "stop": 6.6, "num": n_spin},
        },
        "max_points": 10**7,
    }
    return Sweep.from_dict(data, where="bench")


def _timed(sweep, out, **kw):
    from cobra_casadi.sweep import Execution, run_sweep

    return run_sweep(sweep, out, Execution(progress=False, figures=False, **kw))


def run(points: int = 600) -> None:
    from cobra_casadi.model import load_model

    load_model()
    sweep = bench_sweep(points)
    cores = len(os.sched_getaffinity(0))
    print(
        f"sweep benchmark: {sweep.n_points} points of the 4 s paper scenario (input.t0 x "
        f"initial.spin_rate), {sweep.n_chunks} chunks of {sweep.chunk_size}; {cores} cores, load "
        f"average {os.getloadavg()[0]:.2f}"
    )
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        res = {}
        for label, kw in (
            ("local, 1 worker", dict(workers=1)),
            ("local, 2 workers", dict(workers=2)),
            ("dask local, 2 workers", dict(workers=2, dask="local")),
        ):
            r = _timed(sweep, Path(tmp) / label.replace(" ", "_").replace(",", ""), **kw)
            res[label] = r
            print(
                f"  {label:22s} {r.runs_per_minute:8.0f} runs/min  ({r.runs} CVODES runs, "
                f"{60 * r.points_run / r.wall_time_s:6.0f} points/min, {r.wall_time_s:.2f} s; "
                f"worker CPU {1e3 * r.cpu_time_s / r.runs:.1f} ms/run, cores obtained "
                f"{r.cpu_time_s / r.wall_time_s:.2f})"
            )
        one, two, dk = res["local, 1 worker"], res["local, 2 workers"], res["dask local, 2 workers"]
        speedup = one.wall_time_s / two.wall_time_s * (two.runs / one.runs)
        print(
            f"  speed-up 1 -> 2 workers: {speedup:.2f}x (goal >= {GOAL_SPEEDUP}x: "
            f"{'met' if speedup >= GOAL_SPEEDUP else 'NOT met'})"
        )
        print(
            f"  local, 2 workers vs goal {GOAL_RUNS_PER_MIN} runs/min: "
            f"{'met' if two.runs_per_minute >= GOAL_RUNS_PER_MIN else 'NOT met'}"
        )
        cpu_ms = 1e3 * two.cpu_time_s / two.runs
        print(
            f"  at {cpu_ms:.1f} ms of CPU per run, {cores} free cores would give "
            f"{cores * 60e3 / cpu_ms:.0f} runs/min "
            f"(the wall-clock figures above share the cores with whatever else runs)"
        )
        over = dk.wall_time_s - two.wall_time_s
        t0 = time.perf_counter()
        from distributed import LocalCluster

        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ).close()
        startup = time.perf_counter() - t0
        print(
            f"  dask local overhead vs local: {over:+.2f} s ({100 * over / two.wall_time_s:+.0f} "
            f"%), of which LocalCluster start + stop alone {startup:.2f} s"
        )
        tables = [r.table.drop_columns(["wall_time_s"]) for r in (one, two, dk)]
        same = all(t.equals(tables[0]) for t in tables[1:])
        status = np.array(one.table.column("status").to_pylist())
        print(
            f"  tables identical across executors: {'yes' if same else 'NO'}; "
            + ", ".join(f"{(status == s).sum()} {s}" for s in np.unique(status))
        )


if __name__ == "__main__":
    run(int(sys.argv[1]) if len(sys.argv) > 1 else 600)
