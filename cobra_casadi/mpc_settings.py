"""Settings of the heading controller: the scenario's [mpc] table."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MPCSettings:
    """control_dt: control interval (s); horizon: prediction horizon (intervals)."""

    control_dt: float = 0.05
    horizon: int = 40
