"""Settings of the PyBullet discrete ring: the scenario's [discrete] table (no PyBullet import)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DiscreteSettings:
    """elements: number of rigid elements N; time_step: physics step (s);
    solver_iterations: PyBullet constraint-solver iterations; collision_shape: "sphere" or "box";
    position_gain, velocity_gain: actuator servo gains (PyBullet POSITION_CONTROL);
    max_force: actuator force limit (N)."""

    elements: int = 150
    time_step: float = 1.0 / 2000.0
    solver_iterations: int = 10
    collision_shape: str = "sphere"
    position_gain: float = 1.0
    velocity_gain: float = 1.0
    max_force: float = 500.0
