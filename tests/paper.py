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
#: the controller's tests start from the paper's no-input scenario (a path from the repository)
SCENARIO = "scenarios/paper_no_input.toml"
#: the SX virtual machine (no 30-45 s C compilation) and a shorter horizon than the default
#: (a cheaper initial IPOPT solve) keep the tests fast; the defaults are measured in
#: docs/results/mpc-study.md
FAST = {"solver.compile": False, "horizon": 60}
#: shorter horizon (cheaper initial solve) where only the machinery is tested
SHORT = {"solver.compile": False, "horizon": 40}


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


def squeeze_lift_off_time(amplitude: float, sharpness: float, t0: float, slope_deg=15.0):
    """When a fast impulse of b lifts an upright ring off the plane, in closed form: the normal
    force of a ring whose contact is b below its CoM is N = m (g cos α + b̈) while it rolls
    upright, so it lifts off where b̈(t) first falls below −g cos α.  With
    b = b0 + 4 b′ σ(1 − σ), σ = σ(γ (t − t0)): b̈ = 4 b′ γ² [σ(1 − σ)(1 − 2σ)² − 2 σ²(1 − σ)²]
    (s)."""
    import numpy as np

    t = np.linspace(t0 - 8.0 / sharpness, t0, 400_001)
    s = 1.0 / (1.0 + np.exp(-sharpness * (t - t0)))
    f = s * (1 - s)
    ddb = 4 * amplitude * sharpness**2 * (f * (1 - 2 * s) ** 2 - 2 * f**2)
    below = np.nonzero(ddb < -G * math.cos(math.radians(slope_deg)))[0]
    return float(t[below[0]])
