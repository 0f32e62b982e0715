"""Running a sweep end to end, and the ``cobra sweep`` command.

Public entry points: run_sweep(sweep, out, execution) -> SweepResult, main_sweep(args).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from ..output import write_atomic
from .executors import Execution, dask_executor, local_executor
from .spec import STATUSES, Sweep, load_sweep
from .store import (
    assemble,
    check_out,
    chunk_path,
    chunk_table,
    create_out,
    done_chunks,
    schema,
    task,
)


@dataclass
class SweepResult:
    """What run_sweep did.

    table: the results (pyarrow.Table, one row per point, ordered by point).
    out: the output folder.  figures: the PNGs written.
    points_run / runs: points and runs (of either model) computed by this call (resumed chunks
      excluded).
    wall_time_s: wall time (s) from the call to the last chunk written, executor start-up
      included (runs_per_minute uses it); total_time_s adds the table and the figures;
      cpu_time_s: CPU time the workers spent in the chunks (their share of shared cores).
    """

    table: object
    out: Path
    figures: list = field(default_factory=list)
    points_run: int = 0
    runs: int = 0
    wall_time_s: float = 0.0
    total_time_s: float = 0.0
    cpu_time_s: float = 0.0

    @property
    def runs_per_minute(self) -> float:
        return 60 * self.runs / self.wall_time_s if self.wall_time_s > 0 else 0.0


def run_sweep(sweep: Sweep, out, execution: Execution = Execution()) -> SweepResult:
    """Run ``sweep`` into the folder ``out`` and return the assembled results."""
    import pyarrow.parquet as pq
    from tqdm import tqdm

    if sweep.n_points > sweep.point_limit and not execution.yes:
        if sweep.point_limit < sweep.max_points:
            bound = (
                f"PYBULLET_MAX_POINTS = {sweep.point_limit} (a PyBullet point runs twice, ~90 s)"
            )
            hint = "pass --yes to run it anyway"
        else:
            bound = f"max_points = {sweep.max_points}"
            hint = "pass --yes to run it anyway (or raise max_points in the sweep file)"
        raise ValueError(
            f"sweep {sweep.name!r} has {sweep.n_points} points, more than {bound}; {hint}"
        )
    t_start = time.perf_counter()
    out = Path(out)
    fingerprint = sweep.fingerprint()
    done = check_out(out, sweep, fingerprint, execution.resume)
    fresh, done = done is None, done or set()
    todo = [k for k in range(sweep.n_chunks) if k not in done]
    table_schema = schema(sweep)
    tasks = (task(sweep, k, fingerprint) for k in todo)
    points_done = sum(min(sweep.chunk_size, sweep.n_points - k * sweep.chunk_size) for k in done)
    runs = points_run = 0
    cpu = 0.0
    if todo:
        executor = (
            dask_executor(tasks, execution.dask, execution.n_workers)
            if execution.dask
            else local_executor(tasks, min(execution.n_workers, len(todo)))
        )
        with (
            executor as results
        ):  # workers start (or the scheduler answers) before DIR and the bar's thread
            if fresh:
                create_out(out, sweep, fingerprint)
            # (no tqdm object at all without a bar: a disabled one leaves its monitor thread
            # running)
            bar = (
                tqdm(
                    total=sweep.n_points,
                    initial=points_done,
                    unit="pt",
                    desc=sweep.name,
                    dynamic_ncols=True,
                )
                if execution.progress
                else None
            )
            try:
                for res in results:
                    k = res["point"][0] // sweep.chunk_size
                    table = chunk_table(res, table_schema)
                    write_atomic(chunk_path(out, k), lambda p: pq.write_table(table, p))
                    runs += res["_runs"]
                    cpu += res["_cpu"]
                    points_run += table.num_rows
                    if bar is not None:
                        bar.update(table.num_rows)
                        bar.set_postfix_str(
                            f"{60 * runs / (time.perf_counter() - t_start):.0f} runs/min",
                            refresh=False,
                        )
            finally:
                if bar is not None:
                    bar.close()
    wall = time.perf_counter() - t_start
    table = assemble(out, sweep, table_schema)
    if execution.figures and sweep.compare:
        from ..figures.validity import plot_compare  # pyplot is not loaded into the workers

        figures = plot_compare(sweep, table.to_pydict(), out)
    elif execution.figures:
        from ..figures.sweep import plot_sweep

        figures = plot_sweep(sweep, table, out)
    else:
        figures = []
    if sweep.compare:
        from .validity import write_validity

        write_validity(sweep, table, out, figures)
    return SweepResult(
        table=table,
        out=out,
        figures=figures,
        points_run=points_run,
        runs=runs,
        wall_time_s=wall,
        total_time_s=time.perf_counter() - t_start,
        cpu_time_s=cpu,
    )


def main_sweep(args) -> int:
    """``cobra sweep SWEEP.toml --out DIR [--dask ADDR|local] [--workers N] [--resume] [--yes]
    [--quiet]``."""
    sweep = load_sweep(args.sweep)
    execution = Execution(
        workers=args.workers,
        dask=args.dask,
        resume=args.resume,
        yes=args.yes,
        progress=not args.quiet,
    )
    try:
        res = run_sweep(sweep, args.out, execution)
    except KeyboardInterrupt:
        done = len(done_chunks(Path(args.out), sweep.n_chunks))
        print(
            f"\ninterrupted: {done} of {sweep.n_chunks} chunks are in {args.out}/chunks; "
            "run again with --resume to finish",
            flush=True,
        )
        return 130
    status = res.table.column("status").to_pylist()
    counts = ", ".join(f"{status.count(s)} {s}" for s in STATUSES if status.count(s))
    print(
        f"{sweep.name}: {sweep.n_points} points ({counts}); this run: {res.points_run} points, "
        f"{res.runs} runs in {res.wall_time_s:.1f} s ({res.runs_per_minute:.0f} runs/min); "
        f"table and figures {res.total_time_s - res.wall_time_s:.1f} s"
    )
    if sweep.compare:
        from .validity import classes

        agree = classes(res.table, sweep.tolerance_deg).count("agrees")
        print(
            f"the {sweep.prediction} model agrees with the {sweep.model} ring (heading within "
            f"{sweep.tolerance_deg:g} deg, effect of the same sign) at {agree} of "
            f"{sweep.n_points} points: {Path(args.out) / 'VALIDITY.md'}"
        )
    print(
        f"wrote {Path(args.out) / 'results.parquet'}, results.csv and {len(res.figures)} figure(s)"
    )
    return 0
