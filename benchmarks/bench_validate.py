"""``cobra validate`` on one worker and on every core, side by side (issue 37: the main job on
every core).  The full-size paper pair on the twin alone (``--engine twin``: 19 runs, the
patch model's and the 1200-element twin's among them), wall time; the metrics of the two runs
are compared but for their wall-clock fields.  The whole job (both rings) is timed by ``make
validate`` itself (metrics.json's wall_time_s).

    python -m benchmarks.bench_validate
"""

from __future__ import annotations

import math
import os
import time

from cobra_build import REPO


def _timed(workers):
    from cobra_casadi.validation.runs import run_validation

    pair = [REPO / "scenarios" / f"{n}.toml" for n in ("paper_impulse", "paper_no_input")]
    wall = time.perf_counter()
    result = run_validation(pair, quiet=True, engines=("twin",), workers=workers)
    return result, time.perf_counter() - wall


def run() -> None:
    cores = len(os.sched_getaffinity(0))
    print(f"== cobra validate --engine twin, the paper pair, 1 worker and {cores} ==")
    one, wall_one = _timed(1)
    many, wall_many = _timed(None)
    same = all(
        many["metrics"][k] == v or (isinstance(v, float) and math.isnan(v))
        for k, v in one["metrics"].items()
        if "wall" not in k
    )
    print(f"1 worker:      {wall_one:6.1f} s wall")
    print(
        f"{many['workers']} workers:     {wall_many:6.1f} s wall ({wall_one / wall_many:.2f}x "
        f"faster); metrics identical but wall clocks: {same}"
    )


if __name__ == "__main__":
    run()
