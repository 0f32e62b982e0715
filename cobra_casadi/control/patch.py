"""The contact patch's effect on the ring, identified from the twin: the "ring" prediction model.

The cascade model touches the ground at one point that rolls without slip; the converged
discrete ring touches it with a damped patch of ~5 elements (c/k = 100 ms, each element 15-50 ms
in the patch; docs/validity.md).  The patch resists tilting and turning, and more so when it is
pressed: raising b pushes the patch into the ground (the normal force rises by m b̈), and the
heading rate drops within one 50 ms interval (0.52 -> 0.07 rad/s on the twin at the paper's
start, 0.52 -> 0.28 without input).  The cascade model predicts the opposite (docs/mpc.md).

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
model (held out: 3.04° against 3.00°; refitted: 0.38°; docs/mpc.md).

The patch's effect changes with the slope (a slower ring on a gentler one), and one K fitted
across slopes fits none of them well (docs/mpc.md).  So `make identify` fits one K per slope
(the scenario's and SLOPE_OFFSETS_DEG either side, the same runs' seeds on each) and the model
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
held_out_rms(scenario, model)   a model's held-out fit recomputed from its coefficients.
identification_settings(s)      the settings of the identification's runs and fit.
identify(scenario, ...)         -> PatchModel: twin runs on the scenario, the multi-step fit.
closed_runs(...)                the closed loops of identify's third set.
identify_slopes(scenario, ...)  -> RingPatch: one identify per slope.
twin_runs(...), excitation(...) the identification runs and their random shape moves.
main_identify(args)             ``cobra identify`` (``make identify``): writes
                                generated/ring_patch.json (~12 min per slope).
"""

from __future__ import annotations

import functools
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from cobra_build import generated_dir

from .model import NZ, full_x, z_from_x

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
#: error of 1 rad/s counts as one of 3°; the one weight measured in closed loop, docs/mpc.md)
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
    import inspect

    import cobra_sim.contact
    import cobra_sim.twin

    from ..discrete_settings import DiscreteSettings

    functions = generated_dir() / "functions.json"
    h = hashlib.sha256()
    for module in (cobra_sim.twin, cobra_sim.contact):
        path = Path(module.__file__)
        h.update(path.name.encode())
        h.update(path.read_bytes())
    defaults = {
        name: p.default
        for name, p in inspect.signature(identify).parameters.items()
        if p.default is not inspect.Parameter.empty and name not in ("progress", "saved_runs")
    }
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
        "identify": defaults,
    }
    h.update(json.dumps(constants, sort_keys=True, default=list).encode())
    return h.hexdigest()


# --- identification -----------------------------------------------------------------------------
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


def excitation(
    rng, n: int, dt: float, b: float, band, db_max: float, ddb_max: float, hold=(0.2, 0.8)
):
    """Random shape moves inside ``band`` (m): a new target every ``hold`` s (uniform in the
    range), approached at up to 0.9 db_max (m/s) with |b̈| ≤ ddb_max (m/s²), starting after
    0-0.6 s."""
    lo, hi = band[0] + 0.01, band[1] - 0.01
    db, target, t_next = 0.0, b, rng.uniform(0.0, 0.6)
    out = np.empty(n)
    for k in range(n):
        if k * dt >= t_next:
            target, t_next = rng.uniform(lo, hi), k * dt + rng.uniform(*hold)
        db_target = np.clip(4.0 * (target - b), -0.9 * db_max, 0.9 * db_max)
        u = float(np.clip((db_target - db) / dt, -ddb_max, ddb_max))
        out[k] = u
        b, db = b + db * dt + 0.5 * u * dt * dt, db + u * dt
    return out


def twin_runs(
    scenario,
    settings,
    n_runs: int,
    duration: float,
    seed: int,
    progress: bool,
    randomise: bool = True,
    hold=(0.2, 0.8),
    held_every: int = 4,
    indices=None,
):
    """``n_runs`` twin runs inside the band and control interval of ``settings``, from
    randomised starts (``randomise``, RANDOMISED) or from the scenario's own; every
    ``held_every``-th with b held (0 = none), the rest with random shape moves held ``hold`` s
    (``excitation``): [(Z, U), ...] with Z the controller's state z at every control step (from
    the hub's estimated state) and U the applied b̈ (m/s²).  Run i draws from seed + i;
    ``indices`` (default all of range(n_runs)) makes those runs of the set alone (the held-out
    ones, say), each the same as in the whole set."""
    from tqdm import tqdm

    from .plants import make_plant

    dt, band = settings.control_dt, settings.band(scenario.ring.perimeter)
    n = int(round(duration / dt))
    runs = []
    todo = range(n_runs) if indices is None else indices
    for i in tqdm(todo, desc="twin runs", disable=not progress):
        rng = np.random.default_rng(seed + i)
        updates = {"run.duration": duration}
        if randomise:
            updates.update({key: float(rng.uniform(lo, hi)) for key, lo, hi in RANDOMISED})
        sc = scenario.with_updates(updates).with_engine("twin")
        if held_every and i % held_every == 0:
            U = np.zeros(n)
        else:
            U = excitation(rng, n, dt, sc.input.b0, band, IDENT_DB_MAX, IDENT_DDB_MAX, hold)
        plant = make_plant("discrete", sc, dt, b_range=band)
        Z = []
        try:
            for k in range(n):
                Z.append(z_from_x(*plant.estimated_state()))
                plant.step(float(U[k]), (k + 1) * dt)
            Z.append(z_from_x(*plant.estimated_state()))
        finally:
            plant.close()
        runs.append((np.array(Z), U))
    return runs


def _step_with(ocp, K):
    """One control interval of the corrected model with K symbolic (SX 3 × nf)."""
    from .model import rk4

    z, u = ca.SX.sym("z", NZ), ca.SX.sym("u", 1)
    uu = ca.vertcat(u, 0)
    zdot = ocp.rhs_cascade(z, uu) + patch_correction(ocp, z, uu, K)
    f = ca.Function("f", [z, u, K], [zdot])
    zk, h = z, ocp.dt / ocp.settings.rk_steps
    for _ in range(ocp.settings.rk_steps):
        zk = rk4(lambda zz, uu_: f(zz, uu_, K), zk, u, h)
    return ca.Function("step_k", [z, u, K], [zk])


def _windows(runs, horizon: int, every: int):
    Z0, U, target = [], [], []
    for Z, Uk in runs:
        for i in range(0, len(Uk) - horizon + 1, every):
            Z0.append(Z[i])
            U.append(Uk[i : i + horizon])
            target.append(Z[i + 1 : i + horizon + 1][:, TARGET])
    return np.array(Z0), np.array(U), np.array(target)


#: the fit's target: tilt, heading and spin rate (rows of z), and their weights
TARGET = [0, 1, 4]
TARGET_SCALE = np.array([180 / math.pi, 180 / math.pi, SPIN_WEIGHT])


def _free_to_K():
    """S with vec(K) = S k for the free entries k of K (FREE, casadi's column-major vec)."""
    idx = np.flatnonzero(FREE.T.ravel())
    S = np.zeros((FREE.size, len(idx)))
    S[idx, np.arange(len(idx))] = 1.0
    return S


def _residual_function(ocp, runs, horizon: int, every: int):
    """r(k): tilt and heading errors (deg) and spin-rate errors (SPIN_WEIGHT per rad/s) over
    every window, as functions of K's free entries k; J(k), its Jacobian (a function of its own:
    it costs tens of r's, and the fit asks for r alone at its trial steps); the window count."""
    nf = len(PATCH_FEATURES)
    K = ca.SX.sym("K", 3, nf)
    step = _step_with(ocp, K)
    S = ca.DM(_free_to_K())
    kv = ca.MX.sym("k", S.shape[1])
    Km = ca.reshape(ca.mtimes(S, kv), 3, nf)
    z0, uw = ca.MX.sym("z0", NZ), ca.MX.sym("u", horizon)
    zz, rows = z0, []
    for i in range(horizon):
        zz = step(zz, uw[i], Km)
        rows.append(zz[TARGET] * ca.DM(TARGET_SCALE))
    window = ca.Function("window", [z0, uw, kv], [ca.horzcat(*rows)])
    Z0, U, target = _windows(runs, horizon, every)
    W = len(Z0)
    out = window.map(W)(ca.DM(Z0.T), ca.DM(U.T), ca.repmat(kv, 1, W))
    err = ca.vec(out) - ca.DM((target * TARGET_SCALE).reshape(W * horizon * len(TARGET)))
    return ca.Function("r", [kv], [err]), ca.Function("J", [kv], [ca.jacobian(err, kv)]), W


def _rms(r) -> list:
    """RMS of the tilt (deg), heading (deg) and spin-rate (rad/s) errors of r."""
    e = np.asarray(r).reshape(-1, len(TARGET)) / TARGET_SCALE  # rad, rad, rad/s
    e[:, :2] = np.degrees(e[:, :2])
    return [float(v) for v in np.sqrt((e**2).mean(0))]


#: the closed loops of the identification's third set: the initial heading rate times a factor
#: drawn in this range, and every 4th run holding the heading, the rest a step at 1 s of up to
#: this many degrees either way (beyond the reachable +: the controller's pinned plans are data)
CLOSED_HEADING_RATE = (0.4, 1.6)
CLOSED_STEP_DEG = 15.0
#: the closed loops' seed is identify's plus this (5000 with the default seed: the runs whose
#: fits and closed loops docs/mpc.md reports)
CLOSED_SEED_OFFSET = 4000


def closed_runs(scenario, settings, model, n_runs: int, duration: float, seed: int, progress):
    """``n_runs`` closed loops of ``duration`` s on the scenario's twin, steered by the
    controller of ``settings`` on the ring model ``model`` (a PatchModel) with the goals' task
    (``goal_task``), from the scenario's start with the heading rate scaled (CLOSED_HEADING_RATE)
    and random references (CLOSED_STEP_DEG): [(Z, U), ...] as ``twin_runs``.  The model is fitted
    on the states its controller takes the ring to, which the open-loop runs do not visit (b
    held at the band's bottom for a second and more, then raised: docs/mpc.md)."""
    import dataclasses

    from tqdm import tqdm

    from .controller import Controller
    from .loop import run_closed_loop
    from .ocp import HeadingOCP
    from .plants import make_plant
    from .settings import goal_task

    task = goal_task(scenario).with_engine("twin")
    rs = dataclasses.replace(
        settings, mass_model="angle", prediction="ring", track_from_s=task.mpc.track_from_s
    )
    ocp = HeadingOCP(task, rs, patch=RingPatch([model]))
    rng = np.random.default_rng(seed)
    runs = []
    for i in tqdm(range(n_runs), desc="closed loops", disable=not progress):
        factor = float(rng.uniform(*CLOSED_HEADING_RATE))
        step = float(rng.uniform(-CLOSED_STEP_DEG, CLOSED_STEP_DEG))
        reference = "hold" if i % 4 == 0 else f"step:{step:+.2f}"
        plant = task.with_updates(
            {"initial.heading_rate": task.initial.heading_rate * factor, "run.duration": duration}
        )
        start = make_plant("discrete", plant, rs.control_dt, b_range=ocp.band)
        Z = [z_from_x(*start.estimated_state())]
        start.close()
        res = run_closed_loop(
            plant,
            reference,
            "discrete",
            settings=rs,
            duration=duration,
            progress=False,
            controller=Controller(ocp),
            uncontrolled=False,
            on_step=lambda k, sim, ctl: Z.append(z_from_x(*sim.estimated_state())),
        )
        U = np.asarray(res.steps["u"], dtype=float)
        runs.append((np.array(Z)[: len(U) + 1], U))
    return runs


def _fit(ocp, sets: dict, regularisation: float):
    """K's free entries by multi-step prediction error over ``sets`` ({name: (runs, horizon,
    window every, weight)}, every 5th run of each held out): the least-squares solution and,
    per set, (r on the training runs, its Jacobian, r on the held-out runs, the set's scale,
    training windows, held-out windows)."""
    from scipy.optimize import least_squares

    parts = {}
    for name, (runs, horizon, every, weight) in sets.items():
        train = [r for i, r in enumerate(runs) if i % 5 != 1]
        test = [r for i, r in enumerate(runs) if i % 5 == 1]
        r_train, j_train, w_train = _residual_function(ocp, train, horizon, every)
        r_test, _, w_test = _residual_function(ocp, test, horizon, every)
        scale = weight / math.sqrt(w_train * horizon)
        parts[name] = (r_train, j_train, r_test, scale, w_train, w_test)
    n = int(FREE.sum())

    def fun(k):
        r = [np.array(p[0](k)).ravel() * p[3] for p in parts.values()]
        return np.concatenate([*r, regularisation * k])

    def jac(k):
        j = [np.array(p[1](k)) * p[3] for p in parts.values()]
        return np.vstack([*j, regularisation * np.eye(n)])

    return least_squares(fun, np.zeros(n), jac=jac, method="lm", max_nfev=100), parts


def _K(k) -> np.ndarray:
    """K (3 × len(PATCH_FEATURES)) of its free entries k (casadi's column-major vec)."""
    return (_free_to_K() @ k).reshape(len(PATCH_FEATURES), 3).T


def identification_settings(settings):
    """The settings the identification's open-loop runs and its fit use: ``settings`` with the
    cascade prediction, the angle mass model and the identification's wider shape envelope
    (IDENT_BAND_FRAC, IDENT_DB_MAX, IDENT_DDB_MAX)."""
    import dataclasses

    return dataclasses.replace(
        settings,
        prediction="cascade",
        mass_model="angle",
        b_min_frac=IDENT_BAND_FRAC[0],
        b_max_frac=IDENT_BAND_FRAC[1],
        db_max=IDENT_DB_MAX,
        ddb_max=max(settings.ddb_max, IDENT_DDB_MAX),
    )


def held_out_rms(scenario, model, name: str = "randomised", progress: bool = False) -> dict:
    """The held-out fit of ``model`` (a PatchModel) recomputed from its coefficients: the
    held-out runs of its set ``name`` ("randomised" or "task") made again on the twin from
    ``model.identified_on`` (seeds, durations) on ``scenario`` (the one it was identified on),
    rolled out over the set's windows with K and with K = 0 (the cascade model).  Returns
    {"ring_held_out": [tilt, heading (deg), spin rate (rad/s)], "cascade_held_out": [...]},
    which ``model.fit[name]`` states: a changed coefficient, twin or cascade model shows as a
    difference."""
    from .ocp import HeadingOCP

    settings = identification_settings(scenario.mpc)
    rec, fit = model.identified_on[name], model.fit[name]
    held = [i for i in range(rec["runs"]) if i % 5 == 1]
    # the task set starts from the scenario's own state, as identify makes it
    task = {}
    if name != "randomised":
        task = {"randomise": False, "hold": tuple(rec["hold_s"]), "held_every": rec["b_held_every"]}
    runs = twin_runs(
        scenario,
        settings,
        rec["runs"],
        rec["duration_s"],
        rec["seed"],
        progress,
        indices=held,
        **task,
    )
    ocp = HeadingOCP(scenario, settings)
    r, _, _ = _residual_function(ocp, runs, fit["horizon_steps"], fit["window_every"])
    k = model.K.T.ravel()[FREE.T.ravel()]  # _K's inverse: the free entries, column-major
    return {"ring_held_out": _rms(r(k)), "cascade_held_out": _rms(r(np.zeros_like(k)))}


def identify(
    scenario,
    settings,
    n_runs: int = 60,
    duration: float = 2.5,
    n_task_runs: int = 24,
    task_duration: float = 6.0,
    seed: int = 1000,
    horizon_steps: int = 10,
    task_horizon_steps: int = 40,
    task_weight: float = 3.0,
    task_hold_s=(0.2, 0.8),
    task_held_every: int = 4,
    n_closed_runs: int = 16,
    closed_horizon_steps: int = 60,
    closed_weight: float = 3.0,
    regularisation: float = 0.01,
    progress: bool = True,
    saved_runs=None,
) -> PatchModel:
    """Identify K (module docstring) from two sets of twin runs, every 5th run of each held out:
    ``n_runs`` of ``duration`` s from randomised starts, fitted over windows of
    ``horizon_steps`` intervals (the patch's fast response), and ``n_task_runs`` of
    ``task_duration`` s from the scenario's own start, fitted over windows of
    ``task_horizon_steps`` (the slow drift of the heading a controller must hold, which 0.5 s
    windows leave to the noise), weighted ``task_weight``; all on the scenario's slope
    (``identify_slopes`` for several).  With ``n_closed_runs`` > 0, a third set: that many
    closed loops of ``task_duration`` s steered by the controller on the first fit's model
    (``closed_runs``), over windows of ``closed_horizon_steps`` (the controller's horizon),
    weighted ``closed_weight``, and K fitted again on all three.  ``saved_runs``: {"randomised":
    ..., "task": ..., "closed": ...}, sets of runs made with the same arguments before (a refit
    without simulating)."""
    from .ocp import HeadingOCP

    control_settings = settings
    settings = identification_settings(settings)
    ocp = HeadingOCP(scenario, settings)
    saved_runs = saved_runs or {}
    sets = {
        "randomised": (
            saved_runs.get("randomised")
            or twin_runs(scenario, settings, n_runs, duration, seed, progress),
            horizon_steps,
            5,
            1.0,
        ),
        "task": (
            saved_runs.get("task")
            or twin_runs(
                scenario,
                settings,
                n_task_runs,
                task_duration,
                seed + n_runs,
                progress,
                False,
                task_hold_s,
                task_held_every,
            ),
            task_horizon_steps,
            10,
            task_weight,
        ),
    }
    sol, parts = _fit(ocp, sets, regularisation)
    identified_on = {
        "engine": "twin",
        "held_out": "every 5th run of each set (i % 5 == 1)",
        "b_held": "every 4th run of each set (i % 4 == 0)",
        "randomised": {
            "runs": n_runs,
            "duration_s": duration,
            "seed": seed,
            "ranges": {key: [lo, hi] for key, lo, hi in RANDOMISED},
        },
        "task": {
            "runs": n_task_runs,
            "duration_s": task_duration,
            "seed": seed + n_runs,
            "hold_s": list(task_hold_s),
            "b_held_every": task_held_every,
        },
        "slope_deg": float(scenario.slope.angle_deg),
        "band_m": list(settings.band(scenario.ring.perimeter)),
        "db_max": IDENT_DB_MAX,
        "ddb_max": IDENT_DDB_MAX,
        "scenario": scenario.to_dict(),
    }
    first = None
    if n_closed_runs > 0:
        first = sol.x
        closed_seed = seed + CLOSED_SEED_OFFSET
        sets["closed"] = (
            saved_runs.get("closed")
            or closed_runs(
                scenario,
                control_settings,
                PatchModel(_K(first).tolist(), identified_on=identified_on),
                n_closed_runs,
                task_duration,
                closed_seed,
                progress,
            ),
            closed_horizon_steps,
            10,
            closed_weight,
        )
        identified_on["closed"] = {
            "runs": n_closed_runs,
            "duration_s": task_duration,
            "seed": closed_seed,
            "heading_rate_factor": list(CLOSED_HEADING_RATE),
            "step_deg": [-CLOSED_STEP_DEG, CLOSED_STEP_DEG],
            "hold_every": 4,
            "steered_by": "the first fit (randomised and task sets)",
        }
        sol, parts = _fit(ocp, sets, regularisation)
    k0 = np.zeros(int(FREE.sum()))
    fit = {
        "regularisation": regularisation,
        "least_squares": {"status": int(sol.status), "evaluations": int(sol.nfev)},
    }
    for name, (runs, horizon, every, weight) in sets.items():
        r_train, _, r_test, _, w_train, w_test = parts[name]
        rms = {
            "cascade_train": _rms(r_train(k0)),
            "cascade_held_out": _rms(r_test(k0)),
            "ring_train": _rms(r_train(sol.x)),
            "ring_held_out": _rms(r_test(sol.x)),
        }
        if first is not None:
            rms["first_fit_held_out"] = _rms(r_test(first))
        fit[name] = {
            "horizon_steps": horizon,
            "window_every": every,
            "weight": weight,
            "windows": {"train": w_train, "held_out": w_test},
            "rms_tilt_heading_deg_spin_rad_s": rms,
        }
    return PatchModel(_K(sol.x).tolist(), identified_on=identified_on, fit=fit)


#: `make identify` fits one model at the scenario's slope and one at each of these offsets (deg):
#: a robot on a hillside meets other slopes, and the fit at 15° does not carry to them (the
#: twin's step:-10, RMS after 2 s: 7.2° on 10° and 6.0° on 20° with it, 2.6° and 1.2° with each
#: slope's own fit and the slope read before the run; docs/mpc.md)
SLOPE_OFFSETS_DEG = (-5.0, 0.0, 5.0)


def identify_slopes(scenario, settings, slopes_deg, progress: bool = True, **kwargs) -> RingPatch:
    """One ``identify`` per slope (deg; each on the scenario with that slope, the same runs'
    seeds and settings, ``kwargs``): the RingPatch of them, by increasing slope."""
    if "saved_runs" in kwargs:
        raise ValueError("identify_slopes: saved_runs are one slope's; refit with identify")
    models = []
    for slope in sorted(set(float(v) for v in slopes_deg)):
        if progress:
            print(f"slope {slope:g} deg", file=sys.stderr)
        sc = scenario.with_updates({"slope.angle_deg": slope})
        models.append(identify(sc, settings, progress=progress, **kwargs))
    return RingPatch(models)


#: ``cobra identify``'s one-line description
IDENTIFY_HELP = "identify the ring prediction model's patch correction from twin runs"


def add_identify_arguments(parser) -> None:
    """``cobra identify``'s arguments (cli.build_parser)."""
    parser.add_argument("scenario", nargs="?", default="paper_no_input")
    parser.add_argument(
        "--out", default=None, help=f"the model file (default: generated/{PATCH_FILE})"
    )
    parser.add_argument("--runs", type=int, default=60, help="randomised runs of 2.5 s")
    parser.add_argument(
        "--task-runs", type=int, default=24, help="runs of 6 s from the scenario's start"
    )
    parser.add_argument(
        "--closed-runs",
        type=int,
        default=16,
        help="closed loops of 6 s steered on the first fit, then fitted again on all (0: the "
        "first fit alone)",
    )
    parser.add_argument(
        "--slopes",
        type=float,
        nargs="+",
        default=None,
        metavar="DEG",
        help="one model per slope (deg; default: the scenario's and 5 deg either side)",
    )
    parser.add_argument("--quiet", action="store_true")


def main_identify(args) -> int:
    """``cobra identify`` (``make identify``): identify the patch models and write them (exit
    status 2 on bad input)."""
    from ..scenario import Scenario

    if args.runs < 10:
        print(f"error: --runs = {args.runs} must be >= 10 (every 5th is held out)", file=sys.stderr)
        return 2
    if args.task_runs < 5:
        print(f"error: --task-runs = {args.task_runs} must be >= 5", file=sys.stderr)
        return 2
    if args.closed_runs != 0 and args.closed_runs < 5:
        print(
            f"error: --closed-runs = {args.closed_runs} must be 0 or >= 5 (every 5th is held out)",
            file=sys.stderr,
        )
        return 2
    try:
        sc = Scenario.from_toml(args.scenario)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    slopes = args.slopes
    if slopes is None:
        slopes = [sc.slope.angle_deg + v for v in SLOPE_OFFSETS_DEG]
    bad = [v for v in slopes if not 0.0 < v < 90.0]
    if bad:
        where = (
            "--slopes"
            if args.slopes is not None
            else f"the default slopes (the scenario's {sc.slope.angle_deg:g} deg and "
            f"{max(SLOPE_OFFSETS_DEG):g} deg either side; name others with --slopes):"
        )
        print(f"error: {where} {bad[0]} must be in (0, 90) deg", file=sys.stderr)
        return 2
    patch = identify_slopes(
        sc,
        sc.mpc,
        slopes,
        n_runs=args.runs,
        n_task_runs=args.task_runs,
        n_closed_runs=args.closed_runs,
        progress=not args.quiet,
    )
    patch.save(args.out or generated_dir() / PATCH_FILE)
    for model in patch.models:
        for name in ("randomised", "task", "closed")[: 3 if args.closed_runs else 2]:
            rms = model.fit[name]["rms_tilt_heading_deg_spin_rad_s"]
            print(f"{model.slope_deg:g} deg", name, json.dumps(rms))
    return 0
