"""The identification's twin runs: open-loop runs with random shape moves (``excitation``,
``twin_runs``) and the closed loops of its third set (``closed_runs``).  What they draw from
(RANDOMISED, IDENT_*, CLOSED_*) is in cobra_casadi.control.patch, in the fitted file's stamp."""

from __future__ import annotations

import numpy as np

from ..control.model import z_from_x
from ..control.patch import (
    CLOSED_HEADING_RATE,
    CLOSED_STEP_DEG,
    IDENT_DB_MAX,
    IDENT_DDB_MAX,
    RANDOMISED,
    RingPatch,
)


def excitation(
    rng, n: int, dt: float, b: float, band, db_max: float, ddb_max: float, hold=(0.2, 0.8)
):
    """Random shape moves inside ``band`` (m): a new target every ``hold`` s (uniform in the
    range), approached at up to 0.9 db_max (m/s) with |b̈| ≤ ddb_max (m/s²), starting after
    0-0.6 s."""
    lo, hi = band[0] + 0.01, band[1] - 0.01
    db, target, t_next = 0.0, b, rng.uniform(0.0, 0.6)
    out = np.empty(n)
    for k in range(n):
        if k * dt >= t_next:
            target, t_next = rng.uniform(lo, hi), k * dt + rng.uniform(*hold)
        db_target = np.clip(4.0 * (target - b), -0.9 * db_max, 0.9 * db_max)
        u = float(np.clip((db_target - db) / dt, -ddb_max, ddb_max))
        out[k] = u
        b, db = b + db * dt + 0.5 * u * dt * dt, db + u * dt
    return out


def twin_runs(
    scenario,
    settings,
    n_runs: int,
    duration: float,
    seed: int,
    progress: bool,
    randomise: bool = True,
    hold=(0.2, 0.8),
    held_every: int = 4,
    indices=None,
):
    """``n_runs`` twin runs inside the band and control interval of ``settings``, from
    randomised starts (``randomise``, RANDOMISED) or from the scenario's own; every
    ``held_every``-th with b held (0 = none), the rest with random shape moves held ``hold`` s
    (``excitation``): [(Z, U), ...] with Z the controller's state z at every control step (from
    the hub's estimated state) and U the applied b̈ (m/s²).  Run i draws from seed + i;
    ``indices`` (default all of range(n_runs)) makes those runs of the set alone (the held-out
    ones, say), each the same as in the whole set."""
    from tqdm import tqdm

    from ..control.plants import make_plant

    dt, band = settings.control_dt, settings.band(scenario.ring.perimeter)
    n = int(round(duration / dt))
    runs = []
    todo = range(n_runs) if indices is None else indices
    for i in tqdm(todo, desc="twin runs", disable=not progress):
        rng = np.random.default_rng(seed + i)
        updates = {"run.duration": duration}
        if randomise:
            updates.update({key: float(rng.uniform(lo, hi)) for key, lo, hi in RANDOMISED})
        sc = scenario.with_updates(updates).with_engine("twin")
        if held_every and i % held_every == 0:
            U = np.zeros(n)
        else:
            U = excitation(rng, n, dt, sc.input.b0, band, IDENT_DB_MAX, IDENT_DDB_MAX, hold)
        plant = make_plant("discrete", sc, dt, b_range=band)
        Z = []
        try:
            for k in range(n):
                Z.append(z_from_x(*plant.estimated_state()))
                plant.step(float(U[k]), (k + 1) * dt)
            Z.append(z_from_x(*plant.estimated_state()))
        finally:
            plant.close()
        runs.append((np.array(Z), U))
    return runs


def closed_runs(scenario, settings, model, n_runs: int, duration: float, seed: int, progress):
    """``n_runs`` closed loops of ``duration`` s on the scenario's twin, steered by the
    controller of ``settings`` on the ring model ``model`` (a PatchModel) with the goals' task
    (``goal_task``), from the scenario's start with the heading rate scaled (CLOSED_HEADING_RATE)
    and random references (CLOSED_STEP_DEG): [(Z, U), ...] as ``twin_runs``.  The model is fitted
    on the states its controller takes the ring to, which the open-loop runs do not visit (b
    held at the band's bottom for a second and more, then raised: docs/results/mpc-study.md)."""

    from tqdm import tqdm

    from ..control.controller import Controller
    from ..control.ocp import HeadingOCP
    from ..control.plants import make_plant
    from ..control.settings import goal_task
    from ..experiments.loop import run_closed_loop

    task = goal_task(scenario).with_engine("twin")
    rs = settings.updated(
        {
            "model.mass_model": "angle",
            "prediction": "ring",
            "cost.track_from_s": task.mpc.cost.track_from_s,
        }
    )
    ocp = HeadingOCP(task, rs, patch=RingPatch([model]))
    rng = np.random.default_rng(seed)
    runs = []
    for i in tqdm(range(n_runs), desc="closed loops", disable=not progress):
        factor = float(rng.uniform(*CLOSED_HEADING_RATE))
        step = float(rng.uniform(-CLOSED_STEP_DEG, CLOSED_STEP_DEG))
        reference = "hold" if i % 4 == 0 else f"step:{step:+.2f}"
        plant = task.with_updates(
            {"initial.heading_rate": task.initial.heading_rate * factor, "run.duration": duration}
        )
        start = make_plant("discrete", plant, rs.control_dt, b_range=ocp.band)
        Z = [z_from_x(*start.estimated_state())]
        start.close()
        res = run_closed_loop(
            plant,
            reference,
            "discrete",
            settings=rs,
            duration=duration,
            progress=False,
            controller=Controller(ocp),
            uncontrolled=False,
            on_step=lambda k, sim, ctl: Z.append(z_from_x(*sim.estimated_state())),
        )
        U = np.asarray(res.steps["u"], dtype=float)
        runs.append((np.array(Z)[: len(U) + 1], U))
    return runs
