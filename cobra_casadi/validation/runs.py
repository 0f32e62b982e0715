"""The runs of ``cobra validate``: the pair in the cascade model, in the patch model and on both
rings, and the runs that say why they agree or part (convergence, point contacts, the continuum
limit, boxes, the tall shape).

Public entry points
-------------------
run_validation(paths, quiet, frames, engines) -> result   the runs and their metrics.
scenario_pair(paths)         (with input, without input) from 0, 1 or 2 scenario files.
continuum_scenario(scenario, elements)   the twin towards its continuum limit.
FrameRecorder                TinyRenderer frames of the PyBullet run, for the figures.
RING_KEYS, TALL_B, CONTINUUM_ELEMENTS, DEFAULT_SCENARIOS
"""

from __future__ import annotations

from cobra_build import data_dir

from ..discrete_settings import ENGINES
from ..figures.ring import GIF_DT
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
#: the twin's continuum limit in the report: N up with k ∝ N³, c ∝ N^1.5, w ∝ N⁻³ (docs/twin.md)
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
            self.frames[round(k * GIF_DT, 6)] = ring.render(self.width, self.height)


def continuum_scenario(scenario: Scenario, elements: int = CONTINUUM_ELEMENTS) -> Scenario:
    """The twin towards its continuum limit: N elements, k ∝ N³, c ∝ N^1.5, w ∝ N⁻³ from the
    scenario's (N, k, c, w), point contacts (r_s = 0), v_c = 1e-4 m/s and no hub: the patch
    shrinks faster than the spacing, so its pivot torque and its rolling resistance vanish
    (docs/twin.md)."""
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


def run_validation(paths=None, quiet=False, frames=True, engines=ENGINES) -> dict:
    """Run the pair in both cascade mass models, in the patch model (``angle``) and on the rings
    of ``engines``, plus the convergence, explanation, box and tall-shape runs of the input
    scenario."""
    from cobra_sim.ring import simulate_discrete

    pair = dict(zip(("with_input", "without_input"), scenario_pair(paths)))
    runs, recorders, extra = {}, {}, {}
    for role, sc in pair.items():
        runs[role] = {
            mm: simulate(sc.with_updates({"ring.mass_model": mm})) for mm in ("arc", "angle")
        }
        # the patch model in the rings' own mass distribution, on their [discrete] contact law
        runs[role]["patch"] = simulate(
            sc.with_updates({"ring.mass_model": REFERENCE_MASS_MODEL}), model="patch"
        )
        recorders[role] = (
            FrameRecorder() if frames and role == "with_input" and "pybullet" in engines else None
        )
        for engine in engines:
            ring_sc = sc.with_updates({"discrete.engine": engine})
            runs[role][RING_KEYS[engine]] = simulate_discrete(
                ring_sc,
                progress=not quiet,
                on_sample=recorders[role] if engine == "pybullet" else None,
            )
    sc = pair["with_input"]
    if "pybullet" in engines:
        cfg = sc.discrete
        extra["half_step"] = simulate_discrete(
            sc.with_updates(
                {
                    "discrete.engine": "pybullet",
                    "discrete.time_step": cfg.step / 2,
                    "name": f"{sc.name}_half_step",
                }
            ),
            progress=not quiet,
        )
        extra["box"] = simulate_discrete(
            sc.with_updates(
                {
                    "discrete.engine": "pybullet",
                    "discrete.collision_shape": "box",
                    "name": f"{sc.name}_box",
                }
            ),
            progress=not quiet,
        )
    if "twin" in engines:
        twin = sc.with_updates({"discrete.engine": "twin"})
        extra["twin_tight"] = simulate_discrete(
            twin.with_updates(
                {
                    "discrete.rtol": twin.discrete.rtol / 100,
                    "discrete.atol": twin.discrete.atol / 100,
                    "name": f"{sc.name}_twin_tight",
                }
            ),
            progress=not quiet,
        )
        extra["twin_point_contact"] = simulate_discrete(
            twin.with_updates(
                {"discrete.sphere_radius": 0.0, "name": f"{sc.name}_twin_point_contact"}
            ),
            progress=not quiet,
        )
        extra["twin_continuum"] = simulate_discrete(continuum_scenario(twin), progress=not quiet)
        extra["twin_continuum_no_input"] = simulate_discrete(
            continuum_scenario(pair["without_input"]),
            progress=not quiet,
        )
    tall = pair["without_input"].with_updates(
        {
            "input.b0": TALL_B,
            "name": f"{pair['without_input'].name}_tall",
            "run.on_contact_loss": "warn",
        }
    )
    extra["tall"] = {
        "cascade": _quiet_cascade(tall.with_updates({"ring.mass_model": REFERENCE_MASS_MODEL}))
    }
    for engine in engines:
        extra["tall"][RING_KEYS[engine]] = simulate_discrete(
            tall.with_updates({"discrete.engine": engine}), progress=not quiet
        )
    result = {
        "pair": pair,
        "runs": runs,
        "extra": extra,
        "frames": recorders,
    }
    result["metrics"] = flat_metrics(result)
    return result


def _quiet_cascade(scenario: Scenario) -> Trajectory:
    """A cascade run whose contact loss is expected (reported, not warned about)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return simulate(scenario)
