"""What both discrete rings share: the paper's contact law, its window, and how a ring starts.

Public entry points
-------------------
discrete_vector(scenario)       the generated Functions' ``discrete`` argument (DISCRETE_NAMES).
contact_law(d, ddot, v_t, law)  the law (the generated ``contact_law``) on arrays of elements.
lattice_inertia(a, b, phi, n, mass)   [Ixx, Iyy, Ixy, Izz] in G of n equal lumps (generated).
contact_window(scenario, b_range)     the window W (2W + 1 elements around the lowest point).
EXTRA_COLUMNS                         what both rings add to trajectory.csv (trajectory's).
ring_columns(rows, interval)          a ring run's rows as trajectory.csv columns.
RingStart, ring_start(scenario)       the common initial state of both rings.
LiftOff(duration, sample_dt)          the first sustained loss of contact, from samples.
WindowTooSmall                        raised when contact reaches the edge of the window.
lattice_phase(n)                      the φ₀ that puts an element at the lowest point.
simulated_time_bar(scenario, ring, progress)   the tqdm bar of a run, in simulated seconds.
spring_sink(scenario, b, theta)       the lowest sphere's static penetration (m).

The law itself is defined once, in ``cobra_derivation.discrete.contact_law``, and compiled
with the rest of generated/: the twin integrates it, the PyBullet ring calls it every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cobra_build import SETTINGS
from cobra_casadi.geometry import ellipse_radius, gimbal
from cobra_casadi.model import load_model
from cobra_casadi.scenario import GRAVITY, Scenario
from cobra_casadi.trajectory import CSV_COLUMNS, EXTRA_COLUMNS

WINDOWS = tuple(SETTINGS["contact_windows"])
#: the windows with a generated PyBullet contact step
PYBULLET_WINDOWS = WINDOWS[: SETTINGS["pybullet_windows"]]
#: What a ring reports over the output interval before a sample (means, counts, the lift-off
#: flag): the first sample has no interval before it and takes the second's.
INTERVAL_COLUMNS = (
    "normal_force",
    "friction_x",
    "friction_y",
    "friction_ratio",
    "contacts",
    "lift_off",
    "pivot_torque",
)


def ring_columns(rows: list[dict], interval=INTERVAL_COLUMNS) -> dict:
    """The trajectory.csv columns (CSV_COLUMNS, EXTRA_COLUMNS) of a ring's sample rows; the
    first row's ``interval`` quantities are replaced by the second row's."""
    if len(rows) > 1:
        for key in interval:
            rows[0][key] = rows[1][key]
    return {name: np.array([r[name] for r in rows]) for name in (*CSV_COLUMNS, *EXTRA_COLUMNS)}


class WindowTooSmall(RuntimeError):
    """An element at the edge of the contact window touched the plane: a larger W is needed."""

    @classmethod
    def at(cls, ring: str, elements: int, t: float, tilt_deg: float | None = None):
        """The error of ``ring`` whose window of ``elements`` was reached at t (s), the ring at
        ``tilt_deg`` (deg, if known: a ring lying down lays a long patch)."""
        tilt = "" if tilt_deg is None else f", tilt {tilt_deg:+.1f} deg"
        return cls(
            f"{ring}: an element at the edge of the {elements}-element contact window touched the "
            f"plane at t = {t:.4f} s{tilt}; the patch is wider than contact_window() estimated"
        )


class LiftOff:
    """The first sustained loss of contact: the start (s) of the first span of at least
    ``duration`` s with no element touching, judged from samples ``sample_dt`` s apart (a span
    of samples counts if it lasts the duration minus 1.5 samples, for rounding)."""

    def __init__(self, duration: float, sample_dt: float):
        self.span = max(0.0, duration - 1.5 * sample_dt)
        self.time = None
        self._since = None

    def update(self, t: float, touching) -> None:
        """Record the sample at time t (s): ``touching`` elements carry load."""
        if touching:
            self._since = None
            return
        if self._since is None:
            self._since = t
        if self.time is None and t - self._since >= self.span:
            self.time = self._since


#: the window must reach every element that could touch: those the ellipse lifts less than
#: this many static sinks (plus the transition width) above its lowest point, at this tilt
WINDOW_SINKS = 3.0
WINDOW_TILT_DEG = 30.0


def simulated_time_bar(scenario: Scenario, ring: str, progress: bool):
    """A tqdm bar over the run's simulated seconds for ``ring`` ("discrete", "twin"), with the
    wall time (and a postfix the caller may set); disabled unless ``progress``."""
    from tqdm import tqdm

    return tqdm(
        total=float(scenario.output_times()[-1]),
        unit="s",
        disable=not progress,
        leave=False,
        desc=f"{scenario.name} ({ring})",
        bar_format="{desc}: {n:.2f}/{total:.2f} s simulated |{bar}| {elapsed} wall{postfix}",
    )


def discrete_vector(scenario: Scenario) -> list[float]:
    """[elements, sphere_radius, hub_mass, contact_stiffness, contact_damping, transition_width,
    friction, critical_velocity] of the scenario's [discrete] table."""
    cfg = scenario.discrete
    return [float(cfg.elements), cfg.sphere_radius, cfg.hub_mass, *cfg.law]


def contact_law(d, ddot, v_t, law) -> np.ndarray:
    """Forces (n × 3: fx, fy, fn; N) of the paper's law on n elements: penetration d (m), its
    rate (m/s), tangential velocity v_t (n × 2, m/s), law as DiscreteSettings.law."""
    d = np.atleast_1d(np.asarray(d, dtype=float))
    n = d.size
    v_t = np.asarray(v_t, dtype=float).reshape(n, 2)
    f = load_model().mapped("contact_law", n)
    # the one law column is broadcast by the map (no n copies of it)
    out = f(d[None, :], np.asarray(ddot, dtype=float).reshape(1, n), v_t.T, np.asarray(law, float))
    return np.array(out).T


def lattice_inertia(a: float, b: float, phi: float, n: int, mass: float) -> np.ndarray:
    """[Ixx, Iyy, Ixy, Izz] (kg m²) in G of n lumps of total ``mass`` at G-angles φ + 2πi/n."""
    return np.array(load_model().function("lattice_inertia")(a, b, phi, n, mass)).ravel()


def _inertia_G(v) -> np.ndarray:
    Ixx, Iyy, Ixy, Izz = v
    return np.array([[Ixx, Ixy, 0.0], [Ixy, Iyy, 0.0], [0.0, 0.0, Izz]])


def lattice_phase(n: int) -> float:
    """φ₀ in (−π/n, π/n] that puts an element (hub angle 2πi/n) exactly at the lowest point −π/2."""
    step = 2 * math.pi / n
    phi = math.remainder(-math.pi / 2, step)
    return phi + step if phi <= -step / 2 + 1e-15 else phi


def _sphere_heights(
    com_z: float, theta: float, psi: float, phi: float, a: float, b: float, n: int, rs: float
):
    s = 2 * math.pi * np.arange(n) / n + phi
    r = ellipse_radius(s, a, b)[0]
    G = gimbal(theta, psi)
    return com_z + r * (np.cos(s) * G[2, 0] + np.sin(s) * G[2, 1]) - rs


def spring_sink(scenario: Scenario, b: float, theta: float | None = None) -> float:
    """Penetration (m) of the lowest sphere when the springs alone (k d with the smoothing, no
    damper) carry m g cos α, the ring at tilt θ (default: the scenario's) with an element at
    the lowest point."""
    cfg = scenario.discrete
    model = load_model()
    a = float(model.function("semi_axis_a")(b, scenario.ring.perimeter)[0])
    theta = scenario.initial_state()[0] if theta is None else theta
    n, rs = cfg.elements, cfg.sphere_radius
    phi = lattice_phase(n)
    weight = scenario.ring.mass * GRAVITY * math.cos(math.radians(scenario.slope.angle_deg))
    spring = [cfg.contact_stiffness, 0.0, cfg.transition_width, cfg.friction, cfg.critical_velocity]
    G = gimbal(theta, 0.0)
    lowest = b * G[2, 1] + rs  # height of the CoM above the lowest sphere's bottom
    zeros = np.zeros(n)

    def load(sink):
        z = _sphere_heights(lowest - sink, theta, 0.0, phi, a, b, n, rs)
        return float(contact_law(-z, zeros, np.zeros((n, 2)), spring)[:, 2].sum())

    lo, hi = 0.0, cfg.transition_width + weight / cfg.contact_stiffness
    while load(hi) < weight:
        lo, hi = hi, 2 * hi
    for _ in range(100):  # bisection to rounding: the load is monotone in the sink
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if load(mid) < weight else (lo, mid)
        if hi - lo <= 1e-15:
            break
    return 0.5 * (lo + hi)


def contact_window(
    scenario: Scenario, b_range: tuple[float, float] | None = None, windows=WINDOWS
) -> int:
    """The smallest generated window W whose 2W + 1 elements reach every element the ellipse
    lifts less than WINDOW_SINKS static sinks (+ w) above its lowest point at WINDOW_TILT_DEG of
    tilt, for the flattest shape in ``b_range`` (default: the scenario's input).  The runtime
    still checks every step that the edge elements carry no force."""
    cfg = scenario.discrete
    lo = min(b_range) if b_range is not None else min(scenario.shape_extremes()[1])
    model = load_model()
    a = float(model.function("semi_axis_a")(lo, scenario.ring.perimeter)[0])
    reach = WINDOW_SINKS * spring_sink(scenario, lo, theta=math.pi / 2) + cfg.transition_width
    step = 2 * math.pi / cfg.elements
    fits = [W for W in windows if 2 * W + 2 <= cfg.elements]  # every slot a different element
    for W in fits:
        s = -math.pi / 2 + (W + 0.5) * step  # beyond the window edge, whatever the lattice phase
        rise = lo + ellipse_radius(s, a, lo)[0] * math.sin(s)
        if rise * math.cos(math.radians(WINDOW_TILT_DEG)) >= reach:
            return W
    return fits[-1]


@dataclass(frozen=True)
class RingStart:
    """The common start: the scenario's angles and rates, the lattice phase φ₀, the lowest
    sphere's contact point at rest, at the spring-equilibrium height (or drop_height above)."""

    theta: float
    psi: float
    phi: float
    com: np.ndarray  # m, plane frame C
    velocity: np.ndarray  # m/s
    omega: np.ndarray  # rad/s, in C
    momentum: np.ndarray  # H about the CoM (kg m²/s), in C
    a: float
    b: float
    da: float
    db: float
    ddb: float
    sink: float  # m, penetration of the lowest sphere

    @property
    def twin_state(self) -> np.ndarray:
        """x = [θ, ψ, φ, p, v, H] (TWIN_STATE_NAMES)."""
        return np.concatenate(
            [[self.theta, self.psi, self.phi], self.com, self.velocity, self.momentum]
        )


def ring_start(scenario: Scenario) -> RingStart:
    """The initial state both rings use (docs/guide/rings.md, "How a ring starts")."""
    from cobra_casadi.scenario import shape_signal

    cfg = scenario.discrete
    x0 = scenario.initial_state()
    theta, psi, _, dtheta, dpsi, dphi, pcx, pcy = x0
    b, db, ddb = (float(v[0]) for v in shape_signal([0.0], scenario.signal_vector()))
    a, dadb = (float(v) for v in load_model().function("semi_axis_a")(b, scenario.ring.perimeter))
    phi = lattice_phase(cfg.elements)
    G = gimbal(theta, psi)
    omega = dpsi * np.array([0.0, 0.0, 1.0]) + dtheta * G[:, 0] + dphi * G[:, 2]
    inertia = (
        G
        @ _inertia_G(lattice_inertia(a, b, phi, cfg.elements, scenario.ring.mass - cfg.hub_mass))
        @ G.T
    )
    # the lowest sphere's point: −b G_y − r_s e_z from the CoM; at rest, its element moving out at ḃ
    arm = -b * G[:, 1] - np.array([0.0, 0.0, cfg.sphere_radius])
    velocity = -np.cross(omega, arm) + db * G[:, 1]
    sink = -cfg.drop_height if cfg.drop_height > 0 else spring_sink(scenario, b)
    com = np.array([pcx, pcy, -sink]) - arm
    return RingStart(
        theta=theta,
        psi=psi,
        phi=phi,
        com=com,
        velocity=velocity,
        omega=omega,
        momentum=inertia @ omega,
        a=a,
        b=b,
        da=dadb * db,
        db=db,
        ddb=ddb,
        sink=sink,
    )
