"""``cobra identify`` (``make identify``): identify the ring model per slope and write
generated/ring_patch.json.

main_identify(args)   the command (its arguments in cobra_casadi.cli; exit status 2 on bad
                      input, naming the bound).
"""

from __future__ import annotations

import json
import sys

from cobra_build import generated_dir

from ..control.patch import PATCH_FILE, SLOPE_OFFSETS_DEG
from .fit import identify_slopes


def main_identify(args) -> int:
    """``cobra identify`` (``make identify``): identify the patch models and write them (exit
    status 2 on bad input)."""
    from ..scenario import Scenario

    if args.runs < 10:
        print(f"error: --runs = {args.runs} must be >= 10 (every 5th is held out)", file=sys.stderr)
        return 2
    if args.task_runs < 5:
        print(f"error: --task-runs = {args.task_runs} must be >= 5", file=sys.stderr)
        return 2
    if args.closed_runs != 0 and args.closed_runs < 5:
        print(
            f"error: --closed-runs = {args.closed_runs} must be 0 or >= 5 (every 5th is held out)",
            file=sys.stderr,
        )
        return 2
    try:
        sc = Scenario.from_toml(args.scenario)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    slopes = args.slopes
    if slopes is None:
        slopes = [sc.slope.angle_deg + v for v in SLOPE_OFFSETS_DEG]
    bad = [v for v in slopes if not 0.0 < v < 90.0]
    if bad:
        where = (
            "--slopes"
            if args.slopes is not None
            else f"the default slopes (the scenario's {sc.slope.angle_deg:g} deg and "
            f"{max(SLOPE_OFFSETS_DEG):g} deg either side; name others with --slopes):"
        )
        print(f"error: {where} {bad[0]} must be in (0, 90) deg", file=sys.stderr)
        return 2
    patch = identify_slopes(
        sc,
        sc.mpc,
        slopes,
        n_runs=args.runs,
        n_task_runs=args.task_runs,
        n_closed_runs=args.closed_runs,
        progress=not args.quiet,
    )
    patch.save(args.out or generated_dir() / PATCH_FILE)
    for model in patch.models:
        for name in ("randomised", "task", "closed")[: 3 if args.closed_runs else 2]:
            rms = model.fit[name]["rms_tilt_heading_deg_spin_rad_s"]
            print(f"{model.slope_deg:g} deg", name, json.dumps(rms))
    return 0
