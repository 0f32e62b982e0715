"""The contact patch's effect on the ring, identified from the twin: the "ring" prediction model.

The cascade model touches the ground at one point that rolls without slip; the converged
discrete ring touches it with a damped patch of ~5 elements (c/k = 100 ms, each element 15-50 ms
in the patch; docs/guide/sweeps.md).  The patch resists tilting and turning, and more so when it is
pressed: raising b pushes the patch into the ground (the normal force rises by m b̈), and the
heading rate drops within one 50 ms interval (0.52 -> 0.07 rad/s on the twin at the paper's
start, 0.52 -> 0.28 without input).  The cascade model predicts the opposite
(docs/results/mpc-study.md).

The "ring" prediction model is the cascade model plus angular accelerations linear in 21
features of the state, of which 8 are scaled by the cascade model's normal force
n = N / (m g cos α) (clipped to [0, 3]):

    (θ̈, ψ̈, φ̈) = cascade(z, b̈) + K · f(z, b̈),
    f = [θ̇, θ̇ s, θ̇ Δb, ψ̇, ψ̇ s, ψ̇ Δb, τ, τ s, τ Δb, n ω_n, n θ̇, n τ, n ψ̇, n ω_n s, n θ̇ s,
         1, s, n, n s, Δb, Δb s]

with τ = θ − π/2 (tilt), s = φ̇ / 10 s⁻¹, Δb = b − 0.2 m and ω_n = ψ̇ + φ̇ cos θ (the ring's rate
about the plane's normal: the patch's drilling rate).  The ring is mirror-symmetric: mirrored,
it turns and tilts the other way and rolls the same.  So the θ̈ and ψ̈ rows of K act on the first
15 features (odd under the mirror: the patch's resistance to tilting and turning) and the φ̈ row
on the last 6 (even: its rolling resistance; the twin's spin accelerates ~20 % slower than the
cascade model's at the paper's start); the other entries are zero.  K is fitted to twin runs by
multi-step prediction error (tilt and heading in deg and the spin rate at SPIN_WEIGHT per
rad/s, over windows of control intervals rolled out by the controller's own RK4; ridge
``regularisation``), not by one-step residuals, which gave models worse than the cascade model
beyond 0.5 s.  Two sets of runs, each excited by random shape moves (every 4th run with b held):
runs of 2.5 s from randomised heading rates, tilt rates, spin rates, headings and shapes over
0.5 s windows (the patch's fast response after a start; a settled ring is uninformative), and
runs of 6 s from the scenario's own start over 2 s windows (the slow drift of the heading a
controller must hold; fitted on the 0.5 s windows alone, the model had the drift's sign but 40 %
of its size, and the closed loop let step:−10 drift back).  Then a third set (``identify``'s
n_closed_runs, ``make identify``'s ``--closed-runs``, 16 by default, 0 for the first fit alone):
closed loops of the controller steering on the first fit, fitted over the controller's 3 s
horizon, and K fitted again on all three.  The open-loop runs do not visit where the
controller takes the ring (b held at the band's bottom for a second and more), and over 3 s of
its own closed loops the first fit at 15° predicts the heading no better than the cascade
model (held out: 3.04° against 3.00°; refitted: 0.38°; docs/results/mpc-study.md).

The patch's effect changes with the slope (a slower ring on a gentler one), and one K fitted
across slopes fits none of them well (docs/results/mpc-study.md).  So `make identify` fits one K
per slope (the scenario's and SLOPE_OFFSETS_DEG either side, the same runs' seeds on each) and the
model
interpolates between them linearly in the slope (``RingPatch``): at the scenario's slope it is
that slope's K exactly; with the slope read before the run (or estimated) it is at that slope.

Public entry points
-------------------
PATCH_FEATURES                  the feature names, in K's column order.
patch_features(ocp, z, u)       f(z, u) (SX), with n from the OCP's generated contact force.
patch_correction(ocp, z, u, K)  the correction of ż: K f(z, u) on the θ̈, ψ̈, φ̈ rows.
PatchModel                      one slope's K and how it was identified.
RingPatch                       the PatchModels by slope: .correction(ocp, z, u, params) (K
                                interpolated in the slope), .load(path) / .save(path).
identification_stamp()          the hash of what a patch file is fitted from (STAMP_INPUTS):
                                save() writes it, load() refuses a file with another.
RANDOMISED, IDENT_*, TARGET, CLOSED_*, SLOPE_OFFSETS_DEG, IDENTIFY_DEFAULTS
                                what a file is fitted from (in its stamp); the identification
                                itself (the twin runs, the fit, ``cobra identify``) is
                                cobra_casadi.identification, which control/ never imports.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from cobra_build import generated_dir

from .model import full_x

PATCH_FILE = "ring_patch.json"
#: the features odd under the ring's mirror symmetry (tilt, heading rate, tilt rate →
#: their negatives, spin and shape kept): the θ̈ and ψ̈ rows of K act on these only
TURN_FEATURES = (
    "dtilt",
    "dtilt*s",
    "dtilt*db",
    "dpsi",
    "dpsi*s",
    "dpsi*db",
    "tilt",
    "tilt*s",
    "tilt*db",
    "n*w_n",
    "n*dtilt",
    "n*tilt",
    "n*dpsi",
    "n*w_n*s",
    "n*dtilt*s",
)
#: the features even under it: the φ̈ row acts on these only (the patch's rolling resistance)
ROLL_FEATURES = ("1", "s", "n", "n*s", "db", "db*s")
PATCH_FEATURES = TURN_FEATURES + ROLL_FEATURES
#: K's free entries (the rest are zero): a mirrored ring turns the other way and rolls the same
FREE = np.zeros((3, len(PATCH_FEATURES)), dtype=bool)
FREE[:2, : len(TURN_FEATURES)] = True
FREE[2, len(TURN_FEATURES) :] = True
#: the fit's target: tilt and heading in deg, the spin rate at this many units per rad/s (an
#: error of 1 rad/s counts as one of 3°; the one weight measured in closed loop,
#: docs/results/mpc-study.md)
SPIN_WEIGHT = 3.0
SPIN_SCALE = 10.0  # rad/s: s = φ̇ / SPIN_SCALE keeps K's columns of one order
B_REF = 0.2  # m: Δb = b − B_REF (the middle of the realistic band)
N_CLIP = 3.0  # the normal-force factor n is clipped to [0, N_CLIP]


def patch_features(ocp, z, u, params=None):
    """f(z, u) of the module docstring (SX); ``ocp`` supplies the generated posture and contact
    force and the scenario's parameters, or ``params`` = [m, P, g, α] (α may be a symbol: the
    slope estimator's); the normal force is the cascade model's, at b̈ = u[0]."""
    params = ocp.params if params is None else params
    mass, gravity, slope = params[0], params[2], params[3]
    y = ocp.posture(z[5], z[6])
    cos_slope = ca.cos(slope) if isinstance(slope, ca.SX) else math.cos(slope)
    n = ocp.contact(full_x(z), y, u[0], params)[2] / (mass * gravity * cos_slope)
    # a patch carries no tension, and far beyond the data (0.36-1.64) a linear term means nothing:
    # unclipped, plans 4-5 s ahead reached NaN in 22 of 120 QPs of a step:-10 run
    n = ca.fmin(ca.fmax(n, 0.0), N_CLIP)
    tilt, dtilt, dpsi = z[0] - math.pi / 2, z[2], z[3]
    s, db = z[4] / SPIN_SCALE, z[5] - B_REF
    w_n = dpsi + z[4] * ca.cos(z[0])
    return ca.vertcat(
        # TURN_FEATURES
        dtilt,
        dtilt * s,
        dtilt * db,
        dpsi,
        dpsi * s,
        dpsi * db,
        tilt,
        tilt * s,
        tilt * db,
        n * w_n,
        n * dtilt,
        n * tilt,
        n * dpsi,
        n * w_n * s,
        n * dtilt * s,
        # ROLL_FEATURES
        1,
        s,
        n,
        n * s,
        db,
        db * s,
    )


def patch_correction(ocp, z, u, K, params=None):
    """The correction of ż (SX, NZ rows): K f(z, u) on the rows of θ̈, ψ̈, φ̈, zero elsewhere
    (``params`` as in ``patch_features``)."""
    return _on_rates(K @ patch_features(ocp, z, u, params))


def _on_rates(acc):
    """The θ̈, ψ̈, φ̈ corrections ``acc`` as a correction of ż (NZ rows, zero elsewhere)."""
    return ca.vertcat(0, 0, acc, 0, 0)


@dataclass
class PatchModel:
    """The identified patch correction and its provenance.

    coefficients: K, 3 rows (θ̈, ψ̈, φ̈ in rad/s²) × len(PATCH_FEATURES) columns.
    identified_on: the twin runs (count, duration, seed, randomised ranges, the base scenario).
    fit: the fit's settings (horizon_steps, regularisation) and its tilt / heading (deg) and
      spin-rate (rad/s) RMS over the windows, of the cascade model and of the corrected one, on
      training and held-out runs.
    """

    coefficients: list
    features: list = field(default_factory=lambda: list(PATCH_FEATURES))
    identified_on: dict = field(default_factory=dict)
    fit: dict = field(default_factory=dict)

    @property
    def K(self) -> np.ndarray:
        return np.asarray(self.coefficients, dtype=float)

    @property
    def slope_deg(self) -> float:
        """The slope (deg) the model was identified on."""
        return float(self.identified_on["slope_deg"])

    def check(self, where) -> None:
        """ValueError naming ``where`` unless the features and K's shape are the code's and the
        slope it was identified on is stated."""
        if tuple(self.features) != PATCH_FEATURES or self.K.shape != (3, len(PATCH_FEATURES)):
            raise ValueError(f"{where}: features {self.features} do not match {PATCH_FEATURES}")
        if "slope_deg" not in self.identified_on:
            raise ValueError(f"{where}: a model without identified_on.slope_deg (`make identify`)")


@dataclass
class RingPatch:
    """The patch models identified at several slopes (``make identify``: the scenario's and
    SLOPE_OFFSETS_DEG either side).  At slope α the correction interpolates linearly in α between
    the two models around it and is the nearest one's beyond the ends; at a model's own slope it
    is that model's, exactly.  α is a number (the scenario's slope) or a symbol (the OCP's slope
    parameter d₃: read before the run or estimated, cobra_casadi.control.estimator).

    models: the PatchModels, by increasing slope.
    """

    models: list

    @property
    def slopes_deg(self) -> list:
        return [m.slope_deg for m in self.models]

    def weights(self, slope):
        """The interpolation weight of each model at ``slope`` (rad; float or SX): hat functions
        on the models' slopes, each 1 at its own and held beyond the ends; they sum to 1."""
        s = [math.radians(v) for v in self.slopes_deg]
        if len(s) == 1:
            return [1.0]
        symbolic = isinstance(slope, (ca.SX, ca.MX))
        lo, hi = (ca.fmax, ca.fmin) if symbolic else (max, min)
        last = len(s) - 1
        out = []
        # one clamp per side and one min or max per weight: casadi splits the derivative of a
        # tie in half, so at a model's slope (where the read slope starts exactly) each
        # weight's derivative is the mean of its two sides, and the derivatives sum to 0
        for i in range(len(s)):
            up = (slope - s[i - 1]) / (s[i] - s[i - 1]) if i > 0 else None
            down = (s[i + 1] - slope) / (s[i + 1] - s[i]) if i < last else None
            if up is None:
                out.append(hi(lo(down, 0.0), 1.0))
            elif down is None:
                out.append(hi(lo(up, 0.0), 1.0))
            else:
                out.append(lo(hi(up, down), 0.0))
        return out

    def correction(self, ocp, z, u, params=None):
        """The correction of ż (SX, NZ rows) at the slope of ``params`` (``patch_features``;
        default the OCP's): the models' K interpolated at a numeric slope, their corrections
        interpolated at a symbolic one."""
        slope = (ocp.params if params is None else params)[3]
        w = self.weights(slope)
        if not isinstance(slope, (ca.SX, ca.MX)):
            # at a model's own slope the weights are exactly 1 and 0: its K, bit for bit
            return patch_correction(
                ocp, z, u, sum(wi * m.K for m, wi in zip(self.models, w)), params
            )
        f = patch_features(ocp, z, u, params)
        return _on_rates(sum(wi * (m.K @ f) for m, wi in zip(self.models, w)))

    @classmethod
    def load(cls, path=None) -> "RingPatch":
        """The patch models of ``path`` (default generated/ring_patch.json).  FileNotFoundError
        if it is missing; ValueError if it is malformed or stale: its ``stamp`` is not
        ``identification_stamp()``, so it was fitted from another twin, contact law, model or
        identification (both name `make identify`)."""
        path = Path(path) if path is not None else generated_dir() / PATCH_FILE
        if not path.exists():
            raise FileNotFoundError(
                f"{path}: no identified patch model; run `make identify` (or set [mpc] "
                "prediction = 'cascade')"
            )
        data = json.loads(path.read_text())
        if not isinstance(data, dict) or not data.get("models"):
            raise ValueError(f"{path}: no 'models' (the patch models by slope, `make identify`)")
        models = [PatchModel(**m) for m in data["models"]]
        for m in models:
            m.check(path)
        slopes = [m.slope_deg for m in models]
        if slopes != sorted(set(slopes)):
            raise ValueError(f"{path}: slopes_deg {slopes} must increase")
        now = identification_stamp()
        if data.get("stamp") != now:
            raise ValueError(
                f"{path} is stale: fitted from other sources or settings (stamp "
                f"{str(data.get('stamp'))[:12]}, now {now[:12]}: {', '.join(STAMP_INPUTS)}); "
                "run `make identify` (or set [mpc] prediction = 'cascade')"
            )
        return cls(models)

    def save(self, path) -> None:
        """Write the models to ``path`` atomically, stamped with ``identification_stamp()``."""
        path = Path(path)
        tmp = path.with_suffix(".tmp")
        data = {"stamp": identification_stamp(), "models": [asdict(m) for m in self.models]}
        tmp.write_text(json.dumps(data, indent=1) + "\n")
        tmp.replace(path)


# --- what a patch file is fitted from: the identification's constants, in its stamp ------------
#: randomised start of the identification runs: (field, low, high)
RANDOMISED = (
    ("initial.heading_rate", -0.8, 0.8),
    ("initial.tilt_rate", -0.4, 0.4),
    ("initial.spin_rate", 5.0, 14.0),
    ("initial.heading_deg", -20.0, 20.0),
    ("input.b0", 0.13, 0.27),
)

#: the identification runs' shape envelope: wider than the controller's (b in [0.10, 0.90] of
#: P/4, [0.04, 0.36] m on the paper's ring; |ḃ| ≤ 1 m/s, |b̈| ≤ 6 m/s²), so that the model is
#: fitted beyond where it is used (the cascade model's posture fit covers the same band)
IDENT_BAND_FRAC, IDENT_DB_MAX, IDENT_DDB_MAX = (0.10, 0.90), 1.0, 6.0

#: the fit's target: tilt, heading and spin rate (rows of z), and their weights
TARGET = [0, 1, 4]
TARGET_SCALE = np.array([180 / math.pi, 180 / math.pi, SPIN_WEIGHT])

#: the closed loops of the identification's third set: the initial heading rate times a factor
#: drawn in this range, and every 4th run holding the heading, the rest a step at 1 s of up to
#: this many degrees either way (beyond the reachable +: the controller's pinned plans are data)
CLOSED_HEADING_RATE = (0.4, 1.6)
CLOSED_STEP_DEG = 15.0

#: the closed loops' seed is identify's plus this (5000 with the default seed: the runs whose
#: fits and closed loops docs/results/mpc-study.md reports)
CLOSED_SEED_OFFSET = 4000

#: `make identify` fits one model at the scenario's slope and one at each of these offsets (deg):
#: a robot on a hillside meets other slopes, and the fit at 15° does not carry to them (the
#: twin's step:-10, RMS after 2 s: 7.2° on 10° and 6.0° on 20° with it, 2.6° and 1.2° with each
#: slope's own fit and the slope read before the run; docs/results/mpc-study.md)
SLOPE_OFFSETS_DEG = (-5.0, 0.0, 5.0)

#: ``identify``'s defaults (cobra_casadi.identification), in the stamp: a test holds them equal
IDENTIFY_DEFAULTS = {
    "n_runs": 60,
    "duration": 2.5,
    "n_task_runs": 24,
    "task_duration": 6.0,
    "seed": 1000,
    "horizon_steps": 10,
    "task_horizon_steps": 40,
    "task_weight": 3.0,
    "task_hold_s": (0.2, 0.8),
    "task_held_every": 4,
    "n_closed_runs": 16,
    "closed_horizon_steps": 60,
    "closed_weight": 3.0,
    "regularisation": 0.01,
}


#: what a patch model's stamp covers (identification_stamp), in the stale file's error
STAMP_INPUTS = (
    "sim/twin.py",
    "sim/contact.py",
    "the contact law's defaults",
    "the generated cascade and twin functions",
    "the identification's constants and defaults",
)
#: the generated Functions a patch file depends on: the cascade model the OCP predicts with and
#: the discrete ring the twin integrates.  Named, so that a model added to the derivation
#: later (its own Functions) leaves the fitted file valid; a change to any of these does not.
STAMPED_FUNCTIONS = (
    "cascade_ode_angle",
    "cascade_outputs_angle",
    "cascade_rhs_angle",
    "center_of_mass",
    "contact_force",
    "contact_law",
    "energy",
    "inertia_angle",
    "lattice_inertia",
    "perimeter",
    "posture_angle",
    "posture_matrices",
    "semi_axis_a",
    "shape_signal",
    "tumbling_mass_matrix",
    "tumbling_rhs",
    *(f"twin_{kind}_w{w}" for kind in ("outputs", "rhs") for w in (8, 12, 24, 48)),
)


@functools.lru_cache(maxsize=4)
def _functions_hash(path: Path, mtime_ns: int) -> str:
    """SHA-256 of the serialized STAMPED_FUNCTIONS in ``path`` (generated/functions.json)."""
    import hashlib

    functions = json.loads(path.read_text())
    missing = [name for name in STAMPED_FUNCTIONS if name not in functions]
    if missing:
        raise ValueError(f"{path}: no generated {', '.join(missing)}: run `make derive`")
    h = hashlib.sha256()
    for name in STAMPED_FUNCTIONS:
        h.update(name.encode())
        h.update(functions[name].encode())
    return h.hexdigest()


def identification_stamp() -> str:
    """SHA-256 of what a patch model is fitted from, besides the runs' settings that its
    ``identified_on`` records (the scenario, its controller settings, the run counts and
    seeds): the twin's sources (sim/twin.py, sim/contact.py: the ring the runs are made on),
    the contact law's and the ring's defaults (DiscreteSettings), the generated Functions the
    cascade model the correction is added to and the twin's equations are made of
    (STAMPED_FUNCTIONS, serialized in generated/functions.json), and the identification's
    constants (the features, the randomised starts, the shape envelope, the fit's target and
    weights, the closed loops' draws, the slopes, and ``identify``'s defaults).  ``make
    identify`` writes it into generated/ring_patch.json and ``RingPatch.load`` refuses a file
    whose stamp differs."""
    import hashlib

    import cobra_sim.contact
    import cobra_sim.twin

    from ..discrete_settings import DiscreteSettings

    functions = generated_dir() / "functions.json"
    h = hashlib.sha256()
    for module in (cobra_sim.twin, cobra_sim.contact):
        path = Path(module.__file__)
        h.update(path.name.encode())
        h.update(path.read_bytes())
    constants = {
        "contact_defaults": asdict(DiscreteSettings()),
        "functions": _functions_hash(functions, functions.stat().st_mtime_ns),
        "features": PATCH_FEATURES,
        "free": FREE.tolist(),
        "randomised": RANDOMISED,
        "band": [IDENT_BAND_FRAC, IDENT_DB_MAX, IDENT_DDB_MAX],
        "target": [TARGET, TARGET_SCALE.tolist(), SPIN_SCALE, B_REF, N_CLIP],
        "closed": [CLOSED_HEADING_RATE, CLOSED_STEP_DEG, CLOSED_SEED_OFFSET],
        "slopes": SLOPE_OFFSETS_DEG,
        "identify": IDENTIFY_DEFAULTS,
    }
    h.update(json.dumps(constants, sort_keys=True, default=list).encode())
    return h.hexdigest()
