"""The paper scenario's numbers the tests compare against (scenarios/paper_*.toml), and the
scenarios the tests start from."""

import math

from cobra_build import REPO
from cobra_casadi.scenario import Scenario

P0 = 1.6  # perimeter (m)
MASS = 6.0  # kg
G = 9.81  # m/s²
R_CIRCLE = P0 / (2 * math.pi)  # radius of the circle of perimeter P0 (m)
SCENARIOS = REPO / "scenarios"


def paper(**updates) -> Scenario:
    """The paper's impulse scenario with dotted fields replaced."""
    return Scenario.from_toml(SCENARIOS / "paper_impulse.toml").with_updates(updates)


def circle_straight(**updates) -> Scenario:
    """The circle rolling straight down the slope (no heading rate) for 1 s, 150 elements."""
    base = {
        "initial.heading_rate": 0.0,
        "run.duration": 1.0,
        "run.output_dt": 0.02,
        "discrete.elements": 150,
    }
    return Scenario.from_toml(SCENARIOS / "circle.toml").with_updates({**base, **updates})


def short_scenario(
    folder,
    name: str = "paper_impulse",
    duration: float = 0.6,
    t0: float | None = None,
    elements: int | None = None,
) -> str:
    """scenarios/``name``.toml shortened to ``duration`` s (impulse at ``t0``; None: the file's),
    with ``elements`` ring elements (None: the default), written into ``folder``; its path."""
    text = (SCENARIOS / f"{name}.toml").read_text()
    text = text.replace("duration = 4.0", f"duration = {duration}")
    if t0 is not None:
        text = text.replace("t0 = 2.0", f"t0 = {t0}")
    if elements is not None:
        text += f"\n[discrete]\nelements = {elements}\n"
    path = folder / f"{name}.toml"
    path.write_text(text)
    return str(path)


def short_pair(folder, duration: float = 0.6, t0: float = 0.3, elements: int | None = 26):
    """The paper's pair shortened to ``duration`` s (impulse at ``t0``), written into ``folder``
    with ``elements`` ring elements (None: the default); returns the two paths."""
    return [
        short_scenario(folder, name, duration, t0, elements)
        for name in ("paper_impulse", "paper_no_input")
    ]
