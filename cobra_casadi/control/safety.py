"""The safety filter behind the OCP: the input actually applied.

Public entry point
------------------
SafetyFilter(ocp)   .safe_input(z, b̈, last=None) (the jerk bound from the last applied b̈,
                    b band, |ḃ|, and N ≥ N_min, |F_t| ≤ μ N at force_checks + 1 points of the
                    interval on the prediction model), .shape_safe(z, b̈),
                    .shape_excess(z, candidates), .force_margin(z, candidates),
                    .shape_floor(spin) (the band's bottom the actuators allow at that spin).

The OCP's rows hold at its nodes and path_checks points per interval; the filter checks the
b̈ about to be applied over its whole interval and applies the closest one that passes.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..model import load_model
from .compile import cache_dir, compile_function
from .model import NZ, rk4
from .settings import ACTUATOR_GRID, FORCE_BISECTIONS, FORCE_GRID, SHAPE_GRID, SHAPE_TOL


class SafetyFilter:
    """The checks of one HeadingOCP (its settings, band, N_min and prediction model)."""

    def __init__(self, ocp):
        self.settings = s = ocp.settings
        self.band, self.n_min, self.dt = ocp.band, ocp.n_min, ocp.dt
        #: the largest change of the applied b̈ from one interval to the next (m/s²; 0 = none)
        self.jerk_step = s.limits.jerk_max * ocp.dt
        # the filter's model: RK4 substeps of dt/force_checks and the contact forces
        # with the "patch" prediction: on the couple of the interval's stage (set by the
        # controller's linearisation, ``couple`` of safe_input)
        self.nl = ocp.nl
        zf, uf = ca.SX.sym("z", NZ), ca.SX.sym("u")
        lf = [ca.SX.sym("l", ocp.nl)] if ocp.nl else []
        self.rk4 = ca.Function(
            "rk4_check",
            [zf, uf, *lf],
            [
                rk4(
                    lambda zz, uu: ocp.rhs(zz, uu, *lf),
                    zf,
                    ca.vertcat(uf, 0),
                    self.dt / max(s.limits.force_checks, 1),
                )
            ],
        )
        fc = ocp.contact_force(zf, ca.vertcat(uf, 0), *lf)
        self.forces = ca.Function(
            "forces", [zf, uf, *lf], [fc[2], ca.sqrt(fc[0] ** 2 + fc[1] ** 2)]
        )
        # the two sizes the filter uses (one candidate, the grid), built here, not on first use
        # inside the loop (code generation to hash, dlopen: ~15 ms); other sizes are built per call
        self._force_functions = (
            {n: self._force_function(n) for n in (1, FORCE_GRID + 1)}
            if s.limits.force_checks
            else {}
        )
        # the radial force an element's actuator needs at the ring's pointed ends per unit φ̇²,
        # m_e a³/b² (N s²): the elements there move on r(s) with r'' = a (1 − a²/b²), so their
        # radial acceleration is r'' φ̇² − a φ̇² = −(a³/b²) φ̇²; it falls as b rises (a falls)
        self._end_load = None
        if s.limits.actuator_force_frac > 0:
            cfg, ring = ocp.scenario.discrete, ocp.scenario.ring
            b = np.linspace(*self.band, ACTUATOR_GRID)
            a = np.array(
                load_model().mapped("semi_axis_a", len(b))(
                    b[None, :], np.full((1, len(b)), ring.perimeter)
                )[0]
            ).ravel()
            load = cfg.element_mass(ring.mass) * a**3 / b**2
            self._end_load = (b, load, s.limits.actuator_force_frac * cfg.max_force)

    def shape_floor(self, spin: float) -> float:
        """The lowest b (m) in the band whose pointed ends the actuators carry at spin rate
        ``spin`` (rad/s): m_e (a³/b²) φ̇² ≤ actuator_force_frac · max_force; the band's top if
        no b in it does, its bottom without the limit."""
        lo, hi = self.band
        if self._end_load is None:
            return lo
        b, load, allowed = self._end_load
        w2 = float(spin) ** 2
        if w2 * load[0] <= allowed:
            return lo
        if w2 * load[-1] > allowed:
            return hi
        return float(np.interp(allowed / w2, load[::-1], b[::-1]))

    def shape_safe(self, z, ddb: float) -> float:
        """The b̈ closest to ``ddb`` (to 0.03 m/s²) with |b̈| ≤ ddb_max that keeps b inside its
        band over the whole interval (the exact extremum of the quadratic b(t)), |ḃ| ≤ db_max and
        the braking reach b + ḃ|ḃ|/(2 b̈_max) and the next interval's Bézier middle point inside
        the band at its end, so that full braking can always keep the band; ``ddb`` itself when
        it passes.  If none passes, the one that
        violates least.  The OCP's rows (the Bézier middle point, which implies the band over the
        interval, the reach, |ḃ| at the nodes) are stricter, so a converged plan passes
        unchanged."""
        amax = self.settings.limits.ddb_max
        if abs(ddb) <= amax and self.shape_excess(z, [ddb])[0] <= SHAPE_TOL:
            return float(ddb)
        cand = np.concatenate([[ddb], np.linspace(-amax, amax, SHAPE_GRID)])
        cand = cand[np.abs(cand) <= amax] if abs(ddb) > amax else cand
        excess = self.shape_excess(z, cand)
        ok = excess <= SHAPE_TOL
        if ok.any():
            c = cand[ok]
            return float(c[np.argmin(np.abs(c - ddb))])
        return float(cand[np.argmin(excess)])

    def shape_excess(self, z, cand) -> np.ndarray:
        """How far (m or m/s) each b̈ in ``cand`` takes b out of its band over the interval, the
        braking reach out of it at the end or |ḃ| beyond db_max; 0 where all hold.  The band's
        bottom is ``shape_floor`` at the measured spin."""
        s, dt = self.settings, self.dt
        b, db = float(z[5]), float(z[6])
        lo, hi = self.shape_floor(z[4]), self.band[1]
        cand = np.asarray(cand, dtype=float)
        b_end, db_end = b + db * dt + 0.5 * cand * dt**2, db + cand * dt
        with np.errstate(divide="ignore", invalid="ignore"):
            t_ext = np.where(cand != 0, -db / cand, -1.0)
        inside = (t_ext > 0) & (t_ext < dt)
        b_ext = np.where(inside, b + db * t_ext + 0.5 * cand * t_ext**2, b_end)
        reach = b_end + db_end * np.abs(db_end) / (2 * s.limits.ddb_max)
        middle = b_end + db_end * dt / 2  # the next interval's Bézier middle point (an OCP row)
        b_max = np.maximum.reduce([np.full_like(cand, b), b_end, b_ext, reach, middle])
        b_min = np.minimum.reduce([np.full_like(cand, b), b_end, b_ext, reach, middle])
        return np.maximum.reduce(
            [
                np.maximum(b_max - hi, 0),
                np.maximum(lo - b_min, 0),
                np.maximum(np.abs(db_end) - s.limits.db_max, 0),
            ]
        )

    def force_margin(self, z, cand, couple=None) -> np.ndarray:
        """For each b̈ in ``cand`` held over the interval from z: the minimum over force_checks + 1
        evenly spaced points (node to interval end) of N − N_min and of μ N − |F_t|, in N
        (one row per candidate).  ``couple``: the stage couple (NL) with the "patch"
        prediction (required there)."""
        cand = np.atleast_1d(np.asarray(cand, dtype=float))
        f = self._force_functions.get(len(cand))
        if f is None:
            f = self._force_function(len(cand))
        extra = []
        if self.nl:
            if couple is None:
                raise ValueError("the patch prediction's safety filter needs the stage couple")
            extra = [np.asarray(couple, dtype=float)]
        return np.array(f(np.asarray(z, dtype=float), cand[None, :], *extra)).T

    def _force_function(self, n: int) -> ca.Function:
        """(z (7), b̈ (1×n)) -> 2×n: the force margins of n candidates, compiled when
        settings.solver.compile."""
        s = self.settings
        z, u = ca.MX.sym("z", NZ), ca.MX.sym("u")
        lm = [ca.MX.sym("l", self.nl)] if self.nl else []
        zk, n_margin, f_margin = z, [], []
        for j in range(s.limits.force_checks + 1):
            if j:
                zk = self.rk4(zk, u, *lm)
            normal, tangential = self.forces(zk, u, *lm)
            n_margin.append(normal - self.n_min)
            f_margin.append(s.limits.friction_mu * normal - tangential)
        one = ca.Function(
            "one",
            [z, u, *lm],
            [ca.vertcat(ca.mmin(ca.vertcat(*n_margin)), ca.mmin(ca.vertcat(*f_margin)))],
        )
        zs, us = ca.MX.sym("z", NZ), ca.MX.sym("u", 1, n)
        ls = [ca.MX.sym("l", self.nl)] if self.nl else []
        args = [ca.repmat(zs, 1, n), us] + [ca.repmat(v, 1, n) for v in ls]
        f = ca.Function(f"cobra_force_check_{n}", [zs, us, *ls], [one.map(n, "serial")(*args)])
        return compile_function(f, cache_dir(s)) if s.solver.compile else f

    def _filter_checks(self, z, cand, couple=None):
        """(passes, shape passes, shape excess, min force margin) per candidate b̈."""
        excess = self.shape_excess(z, cand)
        margin = self.force_margin(z, cand, couple).min(axis=1)
        shape_ok = excess <= SHAPE_TOL
        return shape_ok & (margin >= 0), shape_ok, excess, margin

    def safe_input(self, z, ddb: float, last: float | None = None, couple=None) -> float:
        """The input actually applied.  ``ddb`` (the plan's b̈, m/s²) is first clipped to
        last ± jerk_step (the jerk bound; ``last`` is the b̈ applied over the previous interval,
        None for no bound): the ring model overestimates N after a jump of b̈.  Then the b̈
        closest to it (to ~0.02 m/s²) that passes shape_safe's checks and keeps, on the
        prediction model over the whole interval (force_checks + 1 points), N ≥ N_min and
        |F_t| ≤ μ N: a safety filter behind the OCP, whose rows hold at path_checks points per
        interval only.  The clipped b̈ itself when it passes.  If no b̈ passes: the shape-safe
        one with the largest force margin.  Where the clipped b̈ fails, the b̈ that passes may
        lie outside the jerk bound: the checks come first.  ``couple``: the interval's stage
        couple with the "patch" prediction."""
        if last is not None and self.jerk_step > 0:
            ddb = min(max(ddb, last - self.jerk_step), last + self.jerk_step)
        u = self.shape_safe(z, ddb)
        if self.settings.limits.force_checks == 0 or self.force_margin(z, [u], couple).min() >= 0:
            return u
        amax = self.settings.limits.ddb_max
        grid = np.concatenate([[u], np.linspace(-amax, amax, FORCE_GRID)])
        ok, shape_ok, excess, margin = self._filter_checks(z, grid, couple)
        if not ok.any():
            pool = shape_ok if shape_ok.any() else excess == excess.min()
            return float(grid[pool][np.argmax(margin[pool])])
        good = float(grid[ok][np.argmin(np.abs(grid[ok] - u))])
        bad = good + math.copysign(min(2 * amax / (FORCE_GRID - 1), abs(u - good)), u - good)
        for _ in range(FORCE_BISECTIONS):  # toward the plan's b̈, from the grid point next to it
            mid = 0.5 * (good + bad)
            if self._filter_checks(z, [mid], couple)[0][0]:
                good = mid
            else:
                bad = mid
        return good
