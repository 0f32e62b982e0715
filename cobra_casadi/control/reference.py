"""Heading references: hold, steps and tabulated headings.

Public entry points: Reference (callable: heading in degrees at times t), parse_reference(text)
(a Reference passes through).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Reference:
    """Heading reference (degrees) as a function of time (s); ``step_time``/``step_deg`` for
    steps."""

    text: str
    times: np.ndarray
    values: np.ndarray
    step_time: float | None = None
    step_deg: float | None = None

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        if self.step_time is not None:
            return np.where(t >= self.step_time, self.step_deg, 0.0)
        return np.interp(t, self.times, self.values)


def parse_reference(text) -> Reference:
    """``hold`` (0 deg), ``step:+10`` / ``step:-10`` (a step at t = 1 s; ``step:+10@2`` at 2 s),
    or the path of a CSV file of (t s, heading_deg) rows (header optional; linear in between,
    held beyond the ends); a Reference is returned as it is."""
    if isinstance(text, Reference):
        return text
    text = str(text).strip()
    if text == "hold":
        return Reference(text, np.array([0.0]), np.array([0.0]))
    if text.startswith("step:"):
        body = text[5:]
        amp, _, at = body.partition("@")
        try:
            amp_v = float(amp)
            t_v = float(at) if at else 1.0
        except ValueError:
            raise ValueError(
                f"reference {text!r}: expected step:<degrees>[@<seconds>], e.g. step:+10"
            ) from None
        if not (math.isfinite(amp_v) and math.isfinite(t_v)) or t_v < 0:
            raise ValueError(f"reference {text!r}: step size and time must be finite, time >= 0")
        return Reference(text, np.array([0.0]), np.array([0.0]), step_time=t_v, step_deg=amp_v)
    path = Path(text)
    if path.suffix.lower() != ".csv":
        raise ValueError(
            f"reference {text!r}: use hold, step:+10, step:-10 or a .csv file of (t, heading_deg)"
        )
    try:
        lines = [
            ln
            for ln in path.read_text().splitlines()
            if ln.strip() and not ln.lstrip().startswith("#")
        ]
    except OSError as exc:
        raise ValueError(f"cannot read reference {path}: {exc.strerror or exc}") from None
    rows = []
    for i, ln in enumerate(lines):
        parts = [q.strip() for q in ln.split(",")]
        try:
            rows.append([float(parts[0]), float(parts[1])])
        except (ValueError, IndexError):
            if i == 0:
                continue  # header
            raise ValueError(
                f"reference {path}: line {i + 1} {ln!r} is not 't, heading_deg'"
            ) from None
    data = np.array(rows, dtype=float).reshape(-1, 2)
    if len(data) == 0:
        raise ValueError(f"reference {path}: no (t, heading_deg) rows")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"reference {path}: non-finite values")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"reference {path}: times must increase strictly")
    return Reference(text, data[:, 0], data[:, 1])
