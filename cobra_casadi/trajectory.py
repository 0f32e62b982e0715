"""A run's result, whatever made it: the trajectory and its columns.

Public entry points
-------------------
Trajectory          arrays named as trajectory.csv's columns, the scenario, the model, the
                    contact-loss time and solver statistics; .summary(), .write(folder).
CSV_COLUMNS, UNITS  the column order of trajectory.csv and the units of its columns.
EXTRA_COLUMNS       what the discrete rings add to trajectory.csv.
STATE_NAMES         the cascade state x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy] as columns.
SimulationError     an integration failed: carries the time reached and the message.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scenario import Scenario

#: trajectory.csv: the required columns first, then the raw state, then extras.
CSV_COLUMNS = (
    "t",
    "heading_deg",
    "tilt_deg",
    "spin_rate",
    "heading_rate",
    "tilt_rate",
    "com_x",
    "com_y",
    "com_z",
    "contact_x",
    "contact_y",
    "speed",
    "a",
    "b",
    "normal_force",
    "friction_x",
    "friction_y",
    "friction_ratio",
    "theta",
    "psi",
    "phi",
    "dtheta",
    "dpsi",
    "dphi",
    "pc_x",
    "pc_y",
    "da",
    "db",
    "ddb",
    "I1",
    "I2",
    "I3",
    "kinetic_energy",
    "potential_energy",
)
#: the columns the discrete rings add (mean touching elements, worst actuator error, fraction
#: of time without contact, mean pivot torque of the patch, smallest clearance of the contact
#: window's edge elements)
EXTRA_COLUMNS = ("contacts", "tracking_error_mm", "lift_off", "pivot_torque", "window_clearance_mm")
UNITS = {
    "t": "s",
    "heading_deg": "deg",
    "tilt_deg": "deg",
    "spin_rate": "rad/s",
    "heading_rate": "rad/s",
    "tilt_rate": "rad/s",
    "com_x": "m",
    "com_y": "m",
    "com_z": "m",
    "contact_x": "m",
    "contact_y": "m",
    "speed": "m/s",
    "a": "m",
    "b": "m",
    "normal_force": "N",
    "friction_x": "N",
    "friction_y": "N",
    "friction_ratio": "1",
    "da": "m/s",
    "db": "m/s",
    "ddb": "m/s^2",
    "I1": "kg m^2",
    "I2": "kg m^2",
    "I3": "kg m^2",
    "kinetic_energy": "J",
    "potential_energy": "J",
    # the patch model's own columns
    "sink": "m",
    "cop_offset": "m",
    "couple_tilt": "N m",
    "couple_pivot": "N m",
    "couple_rolling": "N m",
    "slip_1": "m/s",
    "slip_lateral": "m/s",
}
STATE_NAMES = ("theta", "psi", "phi", "dtheta", "dpsi", "dphi", "pc_x", "pc_y")


class SimulationError(RuntimeError):
    """CVODES failed; ``time_reached`` (s) is the last output time it got to."""

    def __init__(self, message: str, time_reached: float):
        super().__init__(message)
        self.time_reached = time_reached


@dataclass
class Trajectory:
    """A run: ``columns`` maps every CSV column name to an array over the output times."""

    scenario: Scenario
    columns: dict
    model: str = "cascade"
    contact_loss_time: float | None = None
    stats: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    def __len__(self) -> int:
        return len(self.t)

    def summary(self) -> dict:
        c = self.columns
        k_min = int(np.argmin(c["normal_force"]))
        path = np.hypot(np.diff(c["com_x"]), np.diff(c["com_y"])).sum()
        out = {
            "scenario": self.scenario.name,
            "model": self.model,
            "mass_model": self.scenario.ring.mass_model,
            "duration": float(c["t"][-1]),
            "final_heading_deg": float(c["heading_deg"][-1]),
            "final_tilt_deg": float(c["tilt_deg"][-1]),
            "heading_change_deg": float(c["heading_deg"][-1] - c["heading_deg"][0]),
            "distance_travelled_m": float(path),
            "min_normal_force_N": float(c["normal_force"][k_min]),
            "min_normal_force_time_s": float(c["t"][k_min]),
            "max_friction_ratio": float(np.nanmax(c["friction_ratio"])),
            "contact_loss_time_s": self.contact_loss_time,
            "solver": self.stats,
        }
        return out

    def write(self, folder) -> None:
        """trajectory.csv (CSV_COLUMNS, EXTRA_COLUMNS, then any others) and summary.json into
        ``folder`` (created if missing)."""
        from .output import write_csv, write_summary

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        write_csv(folder / "trajectory.csv", self.columns, [*CSV_COLUMNS, *EXTRA_COLUMNS])
        write_summary(folder / "summary.json", self.summary())
