"""The engine-free twin of the discrete ring, integrated by CVODES (BDF, exact Jacobian).

Public entry points
-------------------
TwinRing(scenario, b_range=None)   the twin, stepped by hand (the MPC plant); the same API as
                                   cobra_sim.ring.DiscreteRing: .t, .step_to(t_end, shape),
                                   .estimated_state(), .measure(), .lift_off_time, .close();
                                   .clone(): a copy at the same state.
simulate_twin(scenario, progress=True) -> Trajectory   a whole run, in one CVODES call.
WindowTooSmall                     (cobra_sim.contact's) raised when contact reaches the edge
                                   of the window.

The equations (docs/guide/rings.md) are generated with the rest of generated/ from
``cobra_derivation.discrete``: ``twin_rhs_w<W>`` and ``twin_outputs_w<W>``, W the contact
window chosen by ``cobra_sim.contact.contact_window``.  Contact quantities are reported like the
PyBullet ring's: the force is the mean over each output interval (from the impulse, a
quadrature state), the loaded-element count and lift-off come from samples every SAMPLE_DT.
The output rows are named by the manifest's ``twin_output_columns``.
"""

from __future__ import annotations

import copy
import math
import time

import casadi as ca
import numpy as np

from cobra_casadi.geometry import ellipse_radius
from cobra_casadi.model import check_shape, load_model
from cobra_casadi.scenario import Scenario
from cobra_casadi.trajectory import SimulationError, Trajectory

from .contact import (
    LiftOff,
    WindowTooSmall,
    contact_window,
    discrete_vector,
    ring_columns,
    ring_start,
    simulated_time_bar,
)
from .interface import measured_row

__all__ = ["TwinRing", "WindowTooSmall", "simulate_twin"]

#: s between the samples behind the contact count, lift-off and the window check
SAMPLE_DT = 5.0e-4


def _samples(span: float) -> int:
    """The output samples ``step_to`` takes over ``span`` s: one every SAMPLE_DT (at least one)."""
    return max(1, math.ceil(span / SAMPLE_DT - 1e-9))


def _integrator(name, rhs, mode, grid, rtol, atol):
    """CVODES over s in [0, 1] (t = t0 + s h), outputs at ``grid`` (fractions of h).

    mode "signal": x = [twin state (12), impulse (3)], p = [signal (5), params, discrete, t0, h].
    mode "ddb":    x = [twin state (12), b, ḃ, impulse (3)], p = [b̈, params, discrete, t0, h].
    """
    model = load_model()
    s = ca.MX.sym("s")
    params, disc = ca.MX.sym("params", 4), ca.MX.sym("discrete", 8)
    t0, h = ca.MX.sym("t0"), ca.MX.sym("h")
    if mode == "signal":
        X, sig = ca.MX.sym("X", 15), ca.MX.sym("signal", 5)
        b, db, _ = model.function("shape_signal")(t0 + s * h, sig)
        xdot = rhs(X[:12], ca.vertcat(b, db), params, disc)
        extra, p_head = [], sig
    else:
        X, ddb = ca.MX.sym("X", 17), ca.MX.sym("ddb")
        xdot = rhs(X[:12], X[12:14], params, disc)
        extra, p_head = [X[13], ddb], ddb
    gravity = params[2] * ca.vertcat(ca.sin(params[3]), 0, -ca.cos(params[3]))
    force = params[0] * (xdot[6:9] - gravity)  # the contact force, from m v̇ = m g + F
    ode = h * ca.vertcat(xdot, *extra, force)
    p = ca.vertcat(p_head, params, disc, t0, h)
    opts = {
        "abstol": atol,
        "reltol": rtol,
        "linear_multistep_method": "bdf",
        "max_num_steps": 10**8,
        "disable_internal_warnings": True,
    }
    return ca.integrator(
        name, "cvodes", {"t": s, "x": X, "p": p, "ode": ode}, 0.0, list(grid), opts
    )


def _integrate(F, x0, p, t0: float, who: str) -> np.ndarray:
    """The states F(x0, p) reaches; a CVODES failure becomes a SimulationError at t0 (s)."""
    try:
        return np.array(F(x0=x0, p=p)["xf"])
    except RuntimeError as exc:
        message = str(exc).strip().splitlines()[-1]
        raise SimulationError(f"{who}: CVODES failed after t = {t0:.6g} s: {message}", t0) from None


class TwinRing:
    """The twin of ``scenario``'s discrete ring at t = 0 in the common start (RingStart).

    ``b_range`` (m) is the span of b the run will command (default: the scenario's input); it
    sets the contact window.  ``step_to`` takes a shape(t) -> (b, ḃ, b̈) callback: b̈ is held
    over the interval if the callback's b̈ is constant on it (the MPC's), else over pieces of
    at most 1 ms (b and ḃ reset to the callback's at every piece).
    """

    engine = "twin"

    def __init__(self, scenario: Scenario, b_range=None):
        if not isinstance(scenario, Scenario):
            raise TypeError(f"TwinRing() takes a Scenario, got {type(scenario).__name__}")
        cfg = scenario.discrete
        if cfg.engine != "twin":
            scenario = scenario.with_updates({"discrete.engine": "twin"})
            cfg = scenario.discrete
        if not cfg.hub_mass < scenario.ring.mass:
            raise ValueError(
                f"discrete.hub_mass = {cfg.hub_mass} kg must be below ring.mass = "
                f"{scenario.ring.mass} kg"
            )
        self.scenario, self.settings = scenario, cfg
        self.n = cfg.elements
        self.window = contact_window(scenario, b_range)
        self.model = load_model()
        self.params = np.array(scenario.params())
        self.discrete = np.array(discrete_vector(scenario))
        self._integrators = {}
        start = ring_start(scenario)
        self.x = start.twin_state
        self.b, self.db, self.ddb = start.b, start.db, start.ddb
        self.t = 0.0
        self._reset_accumulators()
        self._lift_off = LiftOff(cfg.lift_off_duration, SAMPLE_DT)
        self.max_tracking_error = 0.0  # the twin's radii are exact
        self.min_window_clearance = math.inf
        self._last = {
            k: v[0]
            for k, v in self._evaluate(self.x[:, None], np.array([[self.b], [self.db]])).items()
        }

    # --- the generated functions ---------------------------------------------------------------
    @property
    def rhs(self):
        return self.model.function(f"twin_rhs_w{self.window}")

    def _evaluate(self, x, shape) -> dict:
        """twin_outputs for states x (12 × n) and shapes (2 × n), as arrays named by the manifest's
        twin_output_columns (the runtime reads the names there, it never imports the derivation)."""
        n = x.shape[1]
        f = self.model.mapped(f"twin_outputs_w{self.window}", n)
        rows = np.array(f(x, shape, self.params, self.discrete))  # the map broadcasts the columns
        return dict(zip(self.model.manifest["twin_output_columns"], rows))

    def integrator(self, mode: str, samples: int):
        key = (mode, samples)
        if key not in self._integrators:
            grid = np.arange(1, samples + 1) / samples
            self._integrators[key] = _integrator(
                f"twin_{mode}_{samples}",
                self.rhs,
                mode,
                grid,
                self.settings.rtol,
                self.settings.atol,
            )
        return self._integrators[key]

    def shooting(self, dt: float, n: int) -> ca.Function:
        """The twin over ``n`` intervals of ``dt`` s with b̈ held on each, from t = 0, as one
        differentiable CasADi Function (CVODES's sensitivities; the whole-run optimum on the
        twin itself, cobra_casadi.control.optimum).

        twin_shooting(x0[17], ddb[n]) -> X[17 × n]: x0 = [twin state (12), b, ḃ, 0, 0, 0] (the
        ring's ``shooting_start()``), ddb the b̈ of each interval (m/s²); column k of X is the
        state at the end of interval k: the twin state, b (m), ḃ (m/s) and the contact impulse
        over that interval (N s).  The integrator ``step_to`` uses, with its output samples
        every SAMPLE_DT: an interval from the same state is the stepped twin's bit for bit, and
        a chain agrees with stepping to the solver's tolerance (t0 and h round differently).
        The samples also bound the adjoint's work: CVODES's backward problem may take at most
        500 steps between two outputs (casadi sets no CVodeSetMaxNumStepsB), and with one
        output per 50 ms interval a trial plan of IPOPT's for the 15° ring at half the heading
        rate stopped it with CV_TOO_MUCH_WORK; the gradient costs the same with 100 outputs.
        """
        if not (math.isfinite(dt) and dt > 0 and n >= 1):
            raise ValueError(f"shooting: dt = {dt} s must be > 0 and n = {n} >= 1")
        F = self.integrator("ddb", _samples(dt))
        x, u, t0 = ca.MX.sym("x", 17), ca.MX.sym("ddb"), ca.MX.sym("t0")
        p = ca.vertcat(u, ca.DM(self.params), ca.DM(self.discrete), t0, dt)
        # the impulse is the interval's: it starts from zero at every interval
        xf = F(x0=ca.vertcat(x[:14], ca.DM.zeros(3)), p=p)["xf"][:, -1]
        step = ca.Function("twin_interval", [x, u, t0], [xf], ["x", "ddb", "t0"], ["xf"])
        chain = step.mapaccum("twin_chain", n)
        x0, ddb = ca.MX.sym("x0", 17), ca.MX.sym("ddb", n)
        X = chain(x0, ddb.T, ca.DM(dt * np.arange(n)).T)
        return ca.Function("twin_shooting", [x0, ddb], [X], ["x0", "ddb"], ["X"])

    def shooting_start(self) -> np.ndarray:
        """x0 of ``shooting``: the ring's state now, its shape (b, ḃ) and a zero impulse."""
        return np.concatenate([self.x, [self.b, self.db], np.zeros(3)])

    def clone(self) -> "TwinRing":
        """A twin at this one's state (time, ring state, shape, the last sample), with its own
        accumulators and lift-off record: its future under another input, for the same CVODES
        integrators (shared, they hold no state).  Stepped alike, it and this twin agree bit for
        bit."""
        twin = copy.copy(self)
        twin.x = self.x.copy()
        twin._last = dict(self._last)
        twin._reset_accumulators()
        twin._lift_off = LiftOff(self.settings.lift_off_duration, SAMPLE_DT)
        return twin

    # --- stepping ------------------------------------------------------------------------------
    def step_to(self, t_end: float, shape) -> None:
        """Integrate to ``t_end`` (s) commanding b(t), ḃ, b̈ = shape(t)."""
        if not math.isfinite(t_end):
            raise ValueError(f"t_end = {t_end!r} is not finite")
        if t_end < self.t - 1e-12:
            raise ValueError(f"t_end = {t_end} s lies before the ring's time t = {self.t} s")
        span = t_end - self.t
        if span <= 1e-12:
            return
        ddb = [float(shape(self.t + f * span)[2]) for f in (0.0, 0.5, 1.0)]
        pieces = (
            1
            if max(ddb) - min(ddb) <= 1e-12 * max(1.0, abs(ddb[1]))
            else max(1, math.ceil(span / 1e-3))
        )
        for k in range(pieces):
            t0, t1 = self.t, self.t + span / pieces if k < pieces - 1 else t_end
            b, db, _ = (float(v) for v in shape(t0))
            check_shape(b, self.scenario.ring.perimeter, what="commanded b")
            ddb_mid = float(shape(0.5 * (t0 + t1))[2])
            samples = _samples(t1 - t0)
            F = self.integrator("ddb", samples)
            X0 = np.concatenate([self.x, [b, db], np.zeros(3)])
            p = np.concatenate([[ddb_mid], self.params, self.discrete, [t0, t1 - t0]])
            xs = _integrate(F, X0, p, t0, "twin")
            times = t0 + (t1 - t0) * np.arange(1, samples + 1) / samples
            self._absorb(t0, times, xs[:12], xs[12:14], xs[14:17, -1])
            self.b, self.db, self.ddb = float(xs[12, -1]), float(xs[13, -1]), ddb_mid
            self.x, self.t = xs[:12, -1].copy(), t1

    def _absorb(self, t_start, times, x, shape, impulse, rows=None):
        """Fold the samples at ``times`` (states x, shapes) of the interval from ``t_start`` and its
        impulse into the accumulators; check the window's edge.  ``rows``: the samples' outputs,
        if already evaluated (_evaluate of x and shape)."""
        if rows is None:
            rows = self._evaluate(x, shape)
        self._last = {k: v[-1] for k, v in rows.items()}
        clearance = rows["patch_edge_clearance"]
        self.min_window_clearance = min(self.min_window_clearance, float(clearance.min()))
        if clearance.min() <= 0:
            k = int(np.argmax(clearance <= 0))
            raise WindowTooSmall.at(
                "twin", 2 * self.window + 1, float(times[k]), math.degrees(rows["tilt"][k])
            )
        contacts = rows["patch_contacts"]
        acc = self._acc
        acc["impulse"] += impulse
        acc["duration"] += float(times[-1] - t_start)
        acc["samples"] += len(times)
        acc["contacts"] += float(contacts.sum())
        acc["pivot"] += float(rows["patch_pivot_torque"].sum())
        fz = rows["patch_force_z"]
        acc["cop"] += np.array(
            [float((fz * rows["patch_cop_x"]).sum()), float((fz * rows["patch_cop_y"]).sum())]
        )
        acc["cop_weight"] += float(fz.sum())
        acc["airborne"] += int(np.sum(contacts == 0))
        for t, c in zip(times, contacts):
            self._lift_off.update(float(t), c)

    def _reset_accumulators(self):
        self._acc = {
            "impulse": np.zeros(3),
            "duration": 0.0,
            "samples": 0,
            "contacts": 0.0,
            "pivot": 0.0,
            "airborne": 0,
            "cop": np.zeros(2),
            "cop_weight": 0.0,
        }

    @property
    def lift_off_time(self):
        """Start (s) of the first span of at least lift_off_duration with no element touching, or
        None."""
        return self._lift_off.time

    # --- measurement ---------------------------------------------------------------------------
    def estimated_state(self) -> np.ndarray:
        """x = [θ, ψ, φ, θ̇, ψ̇, φ̇, p_cx, p_cy] in the cascade convention; p_c is the lowest
        point of the spheres on the commanded ellipse."""
        r = self._last
        return np.array(
            [
                self.x[0],
                self.x[1],
                self.x[2],
                r["tilt_rate"],
                r["heading_rate"],
                r["spin_rate"],
                r["lowest_x"],
                r["lowest_y"],
            ]
        )

    def kinetic_energy(self) -> float:
        """½ m|v|² + ½ ω·H + ½ Σ m_e ṙ_i² (J): the elements slide radially through the ellipse."""
        r = self._last
        omega = np.array([r[k] for k in ("omega_x", "omega_y", "omega_z")])
        s = 2 * math.pi * np.arange(self.n) / self.n + self.x[2]
        _, dr_ds, dr_da, dr_db = ellipse_radius(s, r["a"], self.b)
        rdot = dr_ds * r["spin_rate"] + dr_da * r["da"] + dr_db * self.db
        element = self.settings.element_mass(self.scenario.ring.mass)
        v = self.x[6:9]
        return float(
            0.5 * self.scenario.ring.mass * v @ v
            + 0.5 * omega @ self.x[9:12]
            + 0.5 * element * rdot @ rdot
        )

    def measure(self) -> dict:
        """The trajectory.csv columns (plus EXTRA_COLUMNS) now.  Contact force, centre of
        pressure, contacts, pivot torque and lift-off describe the interval since the previous
        measure() (mean force from the impulse; the rest from samples every SAMPLE_DT)."""
        r = self._last
        acc = self._acc
        if acc["samples"]:
            duration = max(acc["duration"], 1e-15)
            force = acc["impulse"] / duration
            contacts, lift, pivot = (
                acc["contacts"] / acc["samples"],
                acc["airborne"] / acc["samples"],
                acc["pivot"] / acc["samples"],
            )
        else:  # no step since the last measure (t = 0): the instantaneous patch
            force = np.array([r["patch_force_x"], r["patch_force_y"], r["patch_force_z"]])
            contacts, lift, pivot = (
                r["patch_contacts"],
                float(r["patch_contacts"] == 0),
                r["patch_pivot_torque"],
            )
        cop = (
            acc["cop"] / acc["cop_weight"]
            if acc["cop_weight"] > 0
            else np.array([r["patch_cop_x"], r["patch_cop_y"]])
        )
        gravity = self.params[2] * np.array(
            [math.sin(self.params[3]), 0.0, -math.cos(self.params[3])]
        )
        com = self.x[3:6]
        row = measured_row(
            t=self.t,
            euler=self.x[0:3],
            rates=(r["tilt_rate"], r["heading_rate"], r["spin_rate"]),
            heading=r["heading"],
            tilt=r["tilt"],
            com=com,
            cop=cop,
            speed=r["speed"],
            shape=(r["a"], self.b, r["da"], self.db, self.ddb),
            force=force,
            lowest=(r["lowest_x"], r["lowest_y"]),
            inertia=(r["I1"], r["I2"], r["I3"]),
            kinetic_energy=self.kinetic_energy(),
            potential_energy=-self.scenario.ring.mass * float(gravity @ com),
            contacts=contacts,
            tracking_error_mm=0.0,
            lift_off=lift,
            pivot_torque=pivot,
            clearance=float(r["patch_edge_clearance"]),
        )
        self._reset_accumulators()
        return row

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def simulate_twin(scenario: Scenario, progress: bool = True) -> Trajectory:
    """Run ``scenario`` on the twin; outputs on the scenario's output grid (the t = 0 row's
    contact columns repeat the first interval's, as on the PyBullet ring)."""
    times = scenario.output_times()
    ring = TwinRing(scenario)
    scenario = ring.scenario
    wall0 = time.perf_counter()
    rows = [ring.measure()]
    sig = np.array(scenario.signal_vector())
    bar = simulated_time_bar(scenario, "twin", progress)
    # one CVODES call per output interval keeps the samples of each interval together; the
    # integrator is not restarted between them (one call per piece of at most a second)
    per_out = max(1, round((times[1] - times[0]) / SAMPLE_DT)) if len(times) > 1 else 1
    chunk = max(1, int(round(1.0 / (times[1] - times[0])))) if len(times) > 1 else 1
    k = 0
    stats = {"steps": 0, "rhs_evaluations": 0, "jacobian_evaluations": 0}
    while k < len(times) - 1:
        k_end = min(len(times) - 1, k + chunk)
        t0, t1 = float(times[k]), float(times[k_end])
        n_out = k_end - k
        F = ring.integrator("signal", n_out * per_out)
        X0 = np.concatenate([ring.x, np.zeros(3)])
        p = np.concatenate([sig, ring.params, ring.discrete, [t0, t1 - t0]])
        xs = _integrate(F, X0, p, t0, f"{scenario.name} (twin)")
        st = F.stats()
        stats["steps"] += int(st.get("nsteps", 0))
        stats["rhs_evaluations"] += int(st.get("nfevals", 0))
        stats["jacobian_evaluations"] += int(st.get("nlinsetups", 0))
        sample_t = t0 + (t1 - t0) * np.arange(1, n_out * per_out + 1) / (n_out * per_out)
        b, db, ddb = (
            np.array(v).ravel()
            for v in ring.model.mapped("shape_signal", sample_t.size)(
                sample_t[None, :], np.repeat(sig[:, None], sample_t.size, 1)
            )
        )
        impulse_prev = np.zeros(3)
        # the outputs of every sample of the call at once (one mapped evaluation, not n_out)
        outputs = ring._evaluate(xs[:12], np.vstack([b, db]))
        for j in range(n_out):
            sl = slice(j * per_out, (j + 1) * per_out)
            impulse = xs[12:15, sl.stop - 1]
            ring._absorb(
                ring.t,
                sample_t[sl],
                xs[:12, sl],
                np.vstack([b[sl], db[sl]]),
                impulse - impulse_prev,
                {name: column[sl] for name, column in outputs.items()},
            )
            impulse_prev = impulse
            ring.x, ring.t = xs[:12, sl.stop - 1].copy(), float(sample_t[sl.stop - 1])
            ring.b, ring.db, ring.ddb = (
                float(b[sl.stop - 1]),
                float(db[sl.stop - 1]),
                float(ddb[sl.stop - 1]),
            )
            rows.append(ring.measure())
        bar.update(t1 - t0)
        k = k_end
    bar.close()
    wall = time.perf_counter() - wall0
    columns = ring_columns(rows)
    cfg = ring.settings
    stats.update(
        {
            "engine": "twin",
            "integrator": "cvodes (bdf)",
            "elements": ring.n,
            "window": ring.window,
            "rtol": cfg.rtol,
            "atol": cfg.atol,
            "sample_dt_s": SAMPLE_DT,
            "wall_time_s": wall,
            "wall_per_sim_s": wall / max(ring.t, 1e-12),
            "max_tracking_error_mm": 1000.0 * ring.max_tracking_error,
            "min_window_clearance_mm": 1000.0 * ring.min_window_clearance,
            "contact": "paper",
            "collision_shape": "sphere",
            "critical_velocity": cfg.critical_velocity,
        }
    )
    return Trajectory(
        scenario=scenario,
        columns=columns,
        model="discrete",
        contact_loss_time=ring.lift_off_time,
        stats=stats,
    )
