"""Scenarios: the TOML files users run, as validated dataclasses.

Public entry points
-------------------
Scenario.from_toml(path), Scenario.from_dict(data), Scenario(...)   build and validate.
Ring, Slope, Initial, Input, Run, Sensor, Report                    its tables.
field_names()                                                       every dotted field name.
Scenario.with_updates({"input.t0": 2.5, ...})                        a modified copy (sweeps).
Scenario.with_engine(engine)                                         the ``--engine`` option.
Scenario.signal_vector(), .params(), .initial_state()                what the Functions take.
shape_signal(t, signal)                                              b, ḃ, b̈ at times t.

Schema (lengths m, angles degrees, rates rad/s); missing keys take the paper scenario's
values below, unknown keys are errors that list the valid keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cobra_build import MASS_MODELS

from .discrete_settings import DiscreteSettings
from .model import check_shape, shape_band
from .settings import dotted_fields, from_table, read_toml, set_dotted, to_table

GRAVITY = 9.81  # m/s²
INPUT_KINDS = ("constant", "impulse", "step")


@dataclass(frozen=True)
class Ring:
    """perimeter: P₀ (m), fixed; mass: m (kg); mass_model: "arc" (uniform per arc length, the
    ROM) or "angle" (equal lumps at equal hub angles, as the discrete ring is built)."""

    perimeter: float = 1.6
    mass: float = 6.0
    mass_model: str = "arc"


@dataclass(frozen=True)
class Slope:
    """angle_deg: incline α (degrees), in (−90, 90); positive x runs down the slope."""

    angle_deg: float = 15.0


@dataclass(frozen=True)
class Initial:
    """heading_deg: direction of travel (0 = straight down, positive toward +y);
    tilt_deg: lean from upright (positive: CoM left of the contact point), in (−90, 90);
    spin_rate (rad/s, positive rolls forward), heading_rate (rad/s, positive turns left),
    tilt_rate (rad/s)."""

    heading_deg: float = 0.0
    tilt_deg: float = 0.0
    spin_rate: float = 2 * math.pi
    heading_rate: float = math.pi / 6
    tilt_rate: float = 0.0


@dataclass(frozen=True)
class Input:
    """The semi-axis b(t) through the contact point (m).

    kind: "constant" (b = b0), "impulse" (b0 + 4·amplitude·σ(1−σ), peak b0 + amplitude at t0),
    "step" (b0 + amplitude·σ); σ = 1/(1 + exp(−sharpness·(t − t0))).
    b0 (m), amplitude (m), t0 (s), sharpness (1/s, > 0).
    The paper's "0.3 m / 0.2 m" are full axis lengths: as semi-axes b0 = 0.15, amplitude = 0.10.
    """

    kind: str = "impulse"
    b0: float = 0.15
    amplitude: float = 0.10
    t0: float = 2.0
    sharpness: float = 10.0


@dataclass(frozen=True)
class Run:
    """duration (s) and output_dt (s) of the output grid, CVODES rtol and atol, and what to do
    when the normal force crosses zero: on_contact_loss = "stop" (default) or "warn"."""

    duration: float = 4.0
    output_dt: float = 0.01
    rtol: float = 1e-8
    atol: float = 1e-10
    on_contact_loss: str = "stop"


@dataclass(frozen=True)
class Sensor:
    """The hub's IMU as the controller reads it: white noise on what it measures."""

    noise_pose_deg: float = 0.0
    """Standard deviation of the noise on the measured tilt and heading (deg; 0 = exact)."""
    noise_rate: float = 0.0
    """Standard deviation of the noise on the measured tilt, heading and spin rates (rad/s)."""
    noise_slope_deg: float = 0.0
    """Standard deviation of the slope read from the gravity vector before the run (deg)."""
    noise_seed: int = 0
    """Seed of that noise."""


@dataclass(frozen=True)
class Report:
    """The windows of a closed loop's report (summary.json)."""

    rms_from_s: float = 1.0
    """RMS heading error over t ≥ rms_from_s (s); the goals' window is GOAL_RMS_FROM_S, 2 s
    (summary.json reports both)."""
    settle_band_deg: float = 1.0
    """A step has settled when the error stays within this band afterwards (deg)."""
    reach_tol_deg: float = 5.0
    """A step is reported unreachable if the plan ends farther than this from it (deg)."""


def _mpc_cls():
    # lazily: the control package imports the scenario
    from .control.settings import MPCSettings

    return MPCSettings


_TABLES = {
    "ring": Ring,
    "slope": Slope,
    "initial": Initial,
    "input": Input,
    "run": Run,
    "discrete": DiscreteSettings,
    "sensor": Sensor,
    "report": Report,
}
_LAZY_TABLES = {"mpc": _mpc_cls}


@dataclass(frozen=True)
class Scenario:
    """One run: ring, slope, initial state, input and run settings, plus the optional
    [discrete] (the discrete ring), [sensor] (the hub's measurement noise), [report] (a closed
    loop's report windows) and [mpc] (controller) tables."""

    name: str = "paper_impulse"
    ring: Ring = field(default_factory=Ring)
    slope: Slope = field(default_factory=Slope)
    initial: Initial = field(default_factory=Initial)
    input: Input = field(default_factory=Input)
    run: Run = field(default_factory=Run)
    sensor: Sensor = field(default_factory=Sensor)
    report: Report = field(default_factory=Report)
    discrete: object = None
    mpc: object = None

    def __post_init__(self):
        if self.discrete is None:
            object.__setattr__(self, "discrete", DiscreteSettings())
        if self.mpc is None:
            object.__setattr__(self, "mpc", _mpc_cls()())
        self.validate()

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def from_dict(
        cls, data: dict, where: str = "scenario", engine: str | None = None
    ) -> "Scenario":
        """Build and validate; ``engine`` (the ``--engine`` option, None: as the table says)
        replaces [discrete] engine *before* the table is checked, so that its bounds are that
        engine's (the twin takes more elements than PyBullet)."""
        if not isinstance(data, dict):
            raise ValueError(f"{where}: a scenario must be a table")
        if engine is not None:
            discrete = data.get("discrete", {})
            if isinstance(discrete, dict):
                data = {**data, "discrete": {**discrete, "engine": engine}}
        valid = {"name", *_TABLES, *_LAZY_TABLES}
        unknown = sorted(set(data) - valid)
        if unknown:
            raise ValueError(
                f"{where}: unknown key(s) {', '.join(unknown)}; valid keys: "
                f"{', '.join(sorted(valid))}"
            )
        name = data.get("name", "scenario")
        if not isinstance(name, str) or not name or any(c in name for c in "/\\"):
            raise ValueError(f"{where}: name = {name!r} must be a non-empty string without slashes")
        try:
            kwargs = {k: from_table(c, data.get(k), k) for k, c in _TABLES.items()}
            for k, getter in _LAZY_TABLES.items():
                kwargs[k] = from_table(getter(), data.get(k), k)
            return cls(name=name, **kwargs)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    @classmethod
    def from_toml(cls, path, engine: str | None = None) -> "Scenario":
        return cls.from_dict(read_toml(path, "scenario"), where=str(path), engine=engine)

    def to_dict(self) -> dict:
        out = {"name": self.name}
        for k in (*_TABLES, *_LAZY_TABLES):
            out[k] = to_table(getattr(self, k))
        return out

    def with_updates(self, updates: dict) -> "Scenario":
        """Copy with dotted fields replaced, e.g. {"input.t0": 2.5, "mpc.cost.w_db": 1e-3,
        "name": "x"} (None unsets a field that may be unset)."""
        data = self.to_dict()
        valid = set(field_names())
        for key, value in updates.items():
            if key == "name":
                data["name"] = value
                continue
            if key not in valid:
                raise ValueError(
                    f"unknown scenario field {key!r}; valid fields: {', '.join(field_names())}"
                )
            set_dotted(data, key, value)
        return Scenario.from_dict(data)

    def with_engine(self, engine: str | None) -> "Scenario":
        """Copy with [discrete] engine = ``engine`` (None: as this scenario says)."""
        return self if engine is None else self.with_updates({"discrete.engine": engine})

    # --- checks -------------------------------------------------------------------------------
    def validate(self) -> None:
        r, s, i, u, run = self.ring, self.slope, self.initial, self.input, self.run
        if r.mass_model not in MASS_MODELS:
            raise ValueError(f"ring.mass_model = {r.mass_model!r}; valid: {', '.join(MASS_MODELS)}")
        for where, v in (("ring.mass", r.mass), ("ring.perimeter", r.perimeter)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{where} = {v} must be > 0")
        if not -90 < s.angle_deg < 90:
            raise ValueError(f"slope.angle_deg = {s.angle_deg} is outside (-90, 90) degrees")
        if not -90 < i.tilt_deg < 90:
            raise ValueError(f"initial.tilt_deg = {i.tilt_deg} is outside (-90, 90) degrees")
        for where, v in (
            ("run.duration", run.duration),
            ("run.output_dt", run.output_dt),
            ("run.rtol", run.rtol),
            ("run.atol", run.atol),
        ):
            if not v > 0:
                raise ValueError(f"{where} = {v} must be > 0")
        if run.output_dt > run.duration:
            raise ValueError(
                f"run.output_dt = {run.output_dt} s exceeds run.duration = {run.duration} s"
            )
        if run.duration / run.output_dt > 10_000_000:
            raise ValueError(
                f"run.duration / run.output_dt = {run.duration / run.output_dt:.3g} output points "
                "exceeds 1e7"
            )
        if run.on_contact_loss not in ("stop", "warn"):
            raise ValueError(f"run.on_contact_loss = {run.on_contact_loss!r}; valid: stop, warn")
        for where, v, lo_open in (
            ("sensor.noise_pose_deg", self.sensor.noise_pose_deg, False),
            ("sensor.noise_rate", self.sensor.noise_rate, False),
            ("sensor.noise_slope_deg", self.sensor.noise_slope_deg, False),
            ("report.rms_from_s", self.report.rms_from_s, False),
            ("report.settle_band_deg", self.report.settle_band_deg, True),
            ("report.reach_tol_deg", self.report.reach_tol_deg, True),
        ):
            if not (v > 0 if lo_open else v >= 0):
                raise ValueError(f"{where} = {v} must be {'>' if lo_open else '>='} 0")
        if u.kind not in INPUT_KINDS:
            raise ValueError(f"input.kind = {u.kind!r}; valid: {', '.join(INPUT_KINDS)}")
        if u.kind != "constant" and not u.sharpness > 0:
            raise ValueError(f"input.sharpness = {u.sharpness} 1/s must be > 0")
        self.check_shape_signal()

    def check_shape_signal(self) -> None:
        """Reject a b(t) that leaves the feasible band anywhere on [0, duration]."""
        lo, hi = shape_band(self.ring.perimeter)
        t_ext, b_ext = self.shape_extremes()
        for t, bv in zip(t_ext, b_ext):
            if not lo <= bv <= hi:
                try:
                    check_shape(bv, self.ring.perimeter, what="input b(t)")
                except ValueError as exc:
                    raise ValueError(f"{exc} at t = {t:.6g} s") from None

    def shape_extremes(self):
        """Times and values of the smallest and largest b(t) on [0, duration] (exact)."""
        u, T = self.input, self.run.duration
        cand = [0.0, T]
        if u.kind == "impulse" and 0.0 < u.t0 < T:
            cand.append(u.t0)  # 4σ(1−σ) peaks at σ = ½, t = t0
        t = np.array(cand)
        b = shape_signal(t, self.signal_vector())[0]
        k_min, k_max = int(np.argmin(b)), int(np.argmax(b))
        return [t[k_min], t[k_max]], [b[k_min], b[k_max]]

    # --- what the generated Functions take ----------------------------------------------------
    def signal_vector(self) -> list[float]:
        """shape_signal parameters [b0, impulse_amplitude, step_amplitude, t0, sharpness]."""
        u = self.input
        imp = u.amplitude if u.kind == "impulse" else 0.0
        step = u.amplitude if u.kind == "step" else 0.0
        return [u.b0, imp, step, u.t0, u.sharpness]

    def params(self) -> list[float]:
        """[mass (kg), perimeter (m), gravity (m/s²), slope (rad)]."""
        return [self.ring.mass, self.ring.perimeter, GRAVITY, math.radians(self.slope.angle_deg)]

    def initial_state(self) -> np.ndarray:
        """x₀ = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy]: θ = π/2 + tilt, ψ = π + heading (rad)."""
        i = self.initial
        return np.array(
            [
                math.pi / 2 + math.radians(i.tilt_deg),
                math.pi + math.radians(i.heading_deg),
                0.0,
                i.tilt_rate,
                i.heading_rate,
                i.spin_rate,
                0.0,
                0.0,
            ]
        )

    def output_times(self) -> np.ndarray:
        n = int(math.floor(self.run.duration / self.run.output_dt + 1e-9))
        t = np.arange(n + 1) * self.run.output_dt
        if self.run.duration - t[-1] > 1e-9 * self.run.duration:
            t = np.append(t, self.run.duration)
        return t


def field_names() -> list[str]:
    """Every dotted scenario field, e.g. "input.t0"."""
    names = []
    for k, c in {**_TABLES, **{k: g() for k, g in _LAZY_TABLES.items()}}.items():
        names += dotted_fields(c, f"{k}.")
    return names


def shape_signal(t, signal):
    """b, ḃ, b̈ (m, m/s, m/s²) at times t (s), from the generated ``shape_signal`` Function."""
    from .model import load_model

    t = np.atleast_1d(np.asarray(t, dtype=float))
    f = load_model().mapped("shape_signal", t.size)
    b, db, ddb = f(t[None, :], np.repeat(np.asarray(signal, dtype=float)[:, None], t.size, axis=1))
    return np.array(b).ravel(), np.array(db).ravel(), np.array(ddb).ravel()
