"""The thresholds of ``cobra validate``: validation.toml, read and checked.

Public entry points
-------------------
Threshold                       one bound on one metric (max, min or equals) and why it has it.
load_thresholds(path)           validation.toml as {name: Threshold} (errors name the file).
check_thresholds(metrics, thresholds, engines)   one row per threshold.
DEFAULT_THRESHOLDS              the shipped thresholds, cobra_casadi/validation/validation.toml.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..discrete_settings import ENGINES

DEFAULT_THRESHOLDS = Path(__file__).with_name("validation.toml")


@dataclass(frozen=True)
class Threshold:
    """``metric`` must satisfy value <= max, value >= min, or value == equals; ``why`` says why.
    ``engines`` are the rings the metric comes from (none: the cascade model's)."""

    name: str
    metric: str
    max: float | None = None
    min: float | None = None
    equals: bool | None = None
    why: str = ""
    engines: tuple = ()

    def bound_text(self) -> str:
        if self.equals is not None:
            return f"== {str(self.equals).lower()}"
        parts = []
        if self.min is not None:
            parts.append(f">= {self.min:g}")
        if self.max is not None:
            parts.append(f"<= {self.max:g}")
        return " and ".join(parts)

    def holds(self, value) -> bool:
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return False
        if self.equals is not None:
            return bool(value) == self.equals
        if self.max is not None and not value <= self.max:
            return False
        if self.min is not None and not value >= self.min:
            return False
        return True


def load_thresholds(path=None) -> dict:
    """Read validation.toml: one table per threshold with ``metric``, one of max/min/equals,
    ``why`` and, for a metric of the rings, ``engines``."""
    path = Path(path) if path is not None else DEFAULT_THRESHOLDS
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read thresholds {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: malformed TOML: {exc}") from None
    table = data.get("thresholds")
    if not isinstance(table, dict) or not table:
        raise ValueError(f"{path}: needs a [thresholds.NAME] table per threshold")
    out = {}
    for name, spec in table.items():
        if not isinstance(spec, dict):
            raise ValueError(f"{path}: thresholds.{name} must be a table")
        unknown = sorted(set(spec) - {"metric", "max", "min", "equals", "why", "engines"})
        if unknown:
            raise ValueError(
                f"{path}: unknown key(s) {', '.join(unknown)} in thresholds.{name}; valid: "
                "engines, equals, max, metric, min, why"
            )
        engines = spec.get("engines", [])
        if not isinstance(engines, list) or not set(engines) <= set(ENGINES):
            raise ValueError(
                f"{path}: thresholds.{name}.engines = {engines!r} must be a list of "
                f"{', '.join(ENGINES)}"
            )
        if not isinstance(spec.get("metric"), str):
            raise ValueError(f"{path}: thresholds.{name}.metric must name a metric")
        bounds = [k for k in ("max", "min", "equals") if k in spec]
        if not bounds or ("equals" in spec and len(bounds) > 1):
            raise ValueError(f"{path}: thresholds.{name} needs max and/or min, or equals")
        for k in ("max", "min"):
            if k in spec and (
                isinstance(spec[k], bool)
                or not isinstance(spec[k], (int, float))
                or not math.isfinite(spec[k])
            ):
                raise ValueError(
                    f"{path}: thresholds.{name}.{k} = {spec[k]!r} must be a finite number"
                )
        if "equals" in spec and not isinstance(spec["equals"], bool):
            raise ValueError(
                f"{path}: thresholds.{name}.equals = {spec['equals']!r} must be true or false"
            )
        out[name] = Threshold(
            name=name,
            metric=spec["metric"],
            max=spec.get("max"),
            min=spec.get("min"),
            equals=spec.get("equals"),
            why=str(spec.get("why", "")),
            engines=tuple(engines),
        )
    return out


def check_thresholds(metrics: dict, thresholds: dict, engines=ENGINES) -> list[dict]:
    """One row per threshold.  A threshold on a ring that did not run (one of its ``engines``
    is not in ``engines``) is reported as not run and passes; any other missing metric is an
    error."""
    rows = []
    for th in thresholds.values():
        if not set(th.engines) <= set(engines):
            rows.append(
                {
                    "threshold": th.name,
                    "metric": th.metric,
                    "value": None,
                    "bound": th.bound_text(),
                    "pass": True,
                    "not_run": True,
                    "why": th.why,
                }
            )
            continue
        if th.metric not in metrics:
            raise ValueError(
                f"threshold {th.name}: unknown metric {th.metric!r}; metrics: "
                f"{', '.join(sorted(metrics))}"
            )
        value = metrics[th.metric]
        rows.append(
            {
                "threshold": th.name,
                "metric": th.metric,
                "value": value,
                "bound": th.bound_text(),
                "pass": th.holds(value),
                "why": th.why,
            }
        )
    return rows
