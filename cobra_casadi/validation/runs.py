"""The runs of ``cobra validate``: the pair in the cascade model, in the patch model and on both
rings, and the runs that say why they agree or part (convergence, point contacts, the continuum
limit, boxes, the tall shape).

Public entry points
-------------------
run_validation(paths, quiet, frames, engines, workers) -> result   the runs and their metrics.
plan(pair, frames, engines)  the runs, as (slot, kind, scenario); run_job(job) runs one.
scenario_pair(paths)         (with input, without input) from 0, 1 or 2 scenario files.
continuum_scenario(scenario, elements)   the twin towards its continuum limit.
FrameRecorder                TinyRenderer frames of the PyBullet run, for the figures.
RING_KEYS, TALL_B, CONTINUUM_ELEMENTS, DEFAULT_SCENARIOS
"""

from __future__ import annotations

from cobra_build import data_dir

from ..discrete_settings import ENGINES
from ..figures.ring import GIF_DT
from ..pool import check_workers, local_pool, n_cores
from ..scenario import Scenario
from ..simulate import simulate
from ..trajectory import Trajectory
from .metrics import REFERENCE_MASS_MODEL, flat_metrics

DEFAULT_SCENARIOS = (
    data_dir("scenarios") / "paper_impulse.toml",
    data_dir("scenarios") / "paper_no_input.toml",
)

#: the model keys of the two rings in runs[role] and in the metric names
RING_KEYS = {"pybullet": "discrete", "twin": "twin"}
TALL_B = 0.32  # m: b held here stands the ring on its pointed end (curvature radius 4 cm)
#: the twin's continuum limit in the report: N up with k ∝ N³, c ∝ N^1.5, w ∝ N⁻³
#: (docs/guide/rings.md)
CONTINUUM_ELEMENTS = 1200


def scenario_pair(paths) -> tuple[Scenario, Scenario]:
    """(with input, without input) from 0, 1 or 2 scenario files."""
    paths = list(paths or DEFAULT_SCENARIOS)
    if len(paths) > 2:
        raise ValueError(
            "cobra validate takes a pair of scenarios (with input, without input), got "
            f"{len(paths)}"
        )
    with_input = Scenario.from_toml(paths[0])
    if len(paths) == 2:
        without = Scenario.from_toml(paths[1])
    else:
        without = with_input.with_updates(
            {"input.kind": "constant", "name": f"{with_input.name}_no_input"}
        )
    if with_input.input.kind == "constant":
        raise ValueError(
            f"{paths[0]}: the first scenario of the pair must have an input (input.kind = "
            "'constant')"
        )
    if without.input.kind != "constant":
        raise ValueError(
            f"{paths[-1]}: the second scenario of the pair must hold b constant (input.kind = "
            f"{without.input.kind!r})"
        )
    if with_input.name == without.name:
        raise ValueError(
            f"the two scenarios must have different names, both are {with_input.name!r}"
        )
    return with_input, without


class FrameRecorder:
    """on_sample callback of simulate_discrete: TinyRenderer images every GIF_DT seconds."""

    def __init__(self, width=400, height=300):
        self.width, self.height = width, height
        self.frames = {}

    def __call__(self, ring):
        k = round(ring.t / GIF_DT)
        if abs(ring.t - k * GIF_DT) < 1e-6 * max(1.0, ring.t):
            from cobra_sim.render import render

            self.frames[round(k * GIF_DT, 6)] = render(ring, self.width, self.height)


def continuum_scenario(scenario: Scenario, elements: int = CONTINUUM_ELEMENTS) -> Scenario:
    """The twin towards its continuum limit: N elements, k ∝ N³, c ∝ N^1.5, w ∝ N⁻³ from the
    scenario's (N, k, c, w), point contacts (r_s = 0), v_c = 1e-4 m/s and no hub: the patch
    shrinks faster than the spacing, so its pivot torque and its rolling resistance vanish
    (docs/guide/rings.md)."""
    cfg = scenario.discrete
    f = elements / cfg.elements
    return scenario.with_updates(
        {
            "discrete.engine": "twin",
            "discrete.elements": elements,
            "discrete.sphere_radius": 0.0,
            "discrete.contact_stiffness": cfg.contact_stiffness * f**3,
            "discrete.contact_damping": cfg.contact_damping * f**1.5,
            "discrete.transition_width": cfg.transition_width / f**3,
            "discrete.critical_velocity": 1e-4,
            "discrete.hub_mass": 1e-6,
            "name": f"{scenario.name}_twin_continuum",
        }
    )


def plan(pair: dict, frames: bool = True, engines=ENGINES) -> list[tuple[tuple, str, Scenario]]:
    """The runs of a validation, as (slot, kind, scenario).

    slot: ("runs", role, model), ("extra", key) or ("tall", key), where run_validation puts the
    trajectory; kind: "cascade", "cascade_quiet" (its contact loss is expected), "patch",
    "ring" or "ring_frames" (a PyBullet run that records the report's frames)."""
    jobs = []
    for role, sc in pair.items():
        for mm in ("arc", "angle"):
            jobs.append((("runs", role, mm), "cascade", sc.with_updates({"ring.mass_model": mm})))
        # the patch model in the rings' own mass distribution, on their [discrete] contact law
        jobs.append(
            (
                ("runs", role, "patch"),
                "patch",
                sc.with_updates({"ring.mass_model": REFERENCE_MASS_MODEL}),
            )
        )
        for engine in engines:
            kind = (
                "ring_frames"
                if frames and role == "with_input" and engine == "pybullet"
                else "ring"
            )
            jobs.append(
                (
                    ("runs", role, RING_KEYS[engine]),
                    kind,
                    sc.with_updates({"discrete.engine": engine}),
                )
            )
    sc = pair["with_input"]
    if "pybullet" in engines:
        cfg = sc.discrete
        pybullet = sc.with_updates({"discrete.engine": "pybullet"})
        half = {"discrete.time_step": cfg.step / 2, "name": f"{sc.name}_half_step"}
        jobs.append((("extra", "half_step"), "ring", pybullet.with_updates(half)))
        box = {"discrete.collision_shape": "box", "name": f"{sc.name}_box"}
        jobs.append((("extra", "box"), "ring", pybullet.with_updates(box)))
    if "twin" in engines:
        twin = sc.with_updates({"discrete.engine": "twin"})
        tight = {
            "discrete.rtol": twin.discrete.rtol / 100,
            "discrete.atol": twin.discrete.atol / 100,
            "name": f"{sc.name}_twin_tight",
        }
        point = {"discrete.sphere_radius": 0.0, "name": f"{sc.name}_twin_point_contact"}
        jobs += [
            (("extra", "twin_tight"), "ring", twin.with_updates(tight)),
            (("extra", "twin_point_contact"), "ring", twin.with_updates(point)),
            (("extra", "twin_continuum"), "ring", continuum_scenario(twin)),
            (
                ("extra", "twin_continuum_no_input"),
                "ring",
                continuum_scenario(pair["without_input"]),
            ),
        ]
    tall = pair["without_input"].with_updates(
        {
            "input.b0": TALL_B,
            "name": f"{pair['without_input'].name}_tall",
            "run.on_contact_loss": "warn",
        }
    )
    jobs.append(
        (
            ("tall", "cascade"),
            "cascade_quiet",
            tall.with_updates({"ring.mass_model": REFERENCE_MASS_MODEL}),
        )
    )
    for engine in engines:
        jobs.append(
            (("tall", RING_KEYS[engine]), "ring", tall.with_updates({"discrete.engine": engine}))
        )
    return jobs


def _cost_rank(job) -> int:
    """Longest first, so that the pool's last job is a short one: PyBullet's half step, the
    other PyBullet runs, the 1200-element twin, the other twins, the patch model, cascades."""
    slot, kind, sc = job
    if slot == ("extra", "half_step"):
        return 0
    if kind.startswith("ring"):
        if sc.discrete.engine == "pybullet":
            return 1
        return 2 if slot[-1].startswith("twin_continuum") else 3
    return 4 if kind == "patch" else 5


def run_job(job, progress: bool = False):
    """(slot, trajectory, frames or None) of one planned run (module level: the pool runs it)."""
    slot, kind, sc = job
    if kind == "cascade":
        return slot, simulate(sc), None
    if kind == "cascade_quiet":
        return slot, _quiet_cascade(sc), None
    if kind == "patch":
        return slot, simulate(sc, model="patch"), None
    from cobra_sim.run import simulate_discrete

    recorder = FrameRecorder() if kind == "ring_frames" else None
    traj = simulate_discrete(sc, progress=progress, on_sample=recorder)
    return slot, traj, None if recorder is None else recorder.frames


def run_validation(paths=None, quiet=False, frames=True, engines=ENGINES, workers=None) -> dict:
    """Run the pair in both cascade mass models, in the patch model (``angle``) and on the rings
    of ``engines``, plus the convergence, explanation, box and tall-shape runs of the input
    scenario: ``workers`` processes at once (None: every core; 1: in this process, each ring
    run with its own progress bar).  Every run is deterministic, so the metrics do not depend
    on ``workers`` (but for the wall-clock ones)."""
    check_workers(workers)
    pair = dict(zip(("with_input", "without_input"), scenario_pair(paths)))
    jobs = plan(pair, frames, engines)
    n = min(workers or n_cores(), len(jobs))
    done, images = {}, {}
    for slot, traj, frames_of_run in _execute(sorted(jobs, key=_cost_rank), n, quiet):
        done[slot] = traj
        if frames_of_run is not None:
            images[slot[1]] = frames_of_run
    # filled in plan order, whichever run finished first: the metrics' order is the same
    runs, extra = {role: {} for role in pair}, {}
    for slot, _, _ in jobs:
        if slot[0] == "runs":
            runs[slot[1]][slot[2]] = done[slot]
        elif slot[0] == "extra":
            extra[slot[1]] = done[slot]
        else:
            extra.setdefault("tall", {})[slot[1]] = done[slot]
    recorders = {role: None for role in pair}
    for role, frames_of_run in images.items():
        recorders[role] = FrameRecorder()
        recorders[role].frames = frames_of_run
    result = {"pair": pair, "runs": runs, "extra": extra, "frames": recorders, "workers": n}
    result["metrics"] = flat_metrics(result)
    return result


def _execute(jobs, n_workers: int, quiet: bool):
    """The planned runs' results: in this process for one worker, else on a local pool, with
    a bar over the simulated seconds done."""
    if n_workers == 1:
        for job in jobs:
            yield run_job(job, progress=not quiet)
        return
    from tqdm import tqdm

    total = sum(job[2].run.duration for job in jobs)
    with (
        tqdm(
            total=total, unit="sim s", desc=f"validate ({n_workers} workers)", disable=quiet
        ) as bar,
        local_pool(run_job, jobs, n_workers) as results,
    ):
        for slot, traj, images in results:
            bar.update(float(traj.scenario.run.duration))
            yield slot, traj, images


def _quiet_cascade(scenario: Scenario) -> Trajectory:
    """A cascade run whose contact loss is expected (reported, not warned about)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return simulate(scenario)
