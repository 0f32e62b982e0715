"""How far the heading can be steered: reachable headings from the scenario's start.

Public entry point: reachable_headings(scenario, times, settings) -> rows of min/max headings.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from ..control.model import z_from_x
from ..control.ocp import HeadingOCP
from ..control.settings import REACH_IPOPT_OPTIONS, MPCSettings
from ..scenario import Scenario


def reachable_headings(
    scenario: Scenario,
    times=(1.0, 2.0, 4.0),
    settings: MPCSettings | None = None,
    progress: bool = False,
) -> list[dict]:
    """Smallest and largest heading (deg) reachable at each time from the scenario's initial
    state and shape, under the controller's constraints (open-loop OCPs, IPOPT, perfect model).
    Local optima: each value is a heading the ring does reach (a lower bound of the true range's
    extent), with the IPOPT status."""
    settings = settings if settings is not None else scenario.mpc
    out = []
    z0 = None
    for T in times:
        N = max(2, int(round(T / settings.control_dt)))
        ocp = HeadingOCP(scenario, settings.updated({"horizon": N}))
        if z0 is None:
            z0 = z_from_x(scenario.initial_state(), scenario.input.b0, 0.0)
        row = {"time_s": N * ocp.dt}
        for sense in ("min", "max"):
            nlp, lbg, ubg, _ = ocp.nlp(objective=sense)
            t0 = time.perf_counter()
            solver = ca.nlpsol(
                "reach",
                "ipopt",
                nlp,
                {
                    "print_time": False,
                    "ipopt": REACH_IPOPT_OPTIONS,
                },
            )
            sol = solver(
                x0=ocp.initial_guess(z0),
                p=ocp.params_vector(z0, np.zeros(N + 1)),
                lbx=ocp.lbw,
                ubx=ocp.ubw,
                lbg=lbg,
                ubg=ubg,
            )
            Z, U = ocp.split(np.array(sol["x"]).ravel())
            st = solver.stats()
            row[f"{sense}_deg"] = math.degrees(Z[-1, 1] - math.pi)
            row[f"{sense}_status"] = st["return_status"]
            row[f"{sense}_max_slack"] = float(np.max(U[:, 1]))
            row[f"{sense}_wall_s"] = time.perf_counter() - t0
            if progress:
                print(
                    f"  reachable at {row['time_s']:.2f} s: {sense} {row[f'{sense}_deg']:+.2f} deg "
                    f"({st['return_status']}, {row[f'{sense}_wall_s']:.1f} s)",
                    flush=True,
                )
        out.append(row)
    return out
