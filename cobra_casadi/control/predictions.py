"""The controller's prediction models and the settings each brings.

Public entry points
-------------------
PredictionModel     a prediction model: name, what it is, and its defaults (dotted fields of
                    MPCSettings) with the reason for each.
PREDICTION_MODELS   {"cascade", "ring", "patch"}: the three.
DEFAULTED_FIELDS    the MPCSettings fields a prediction model sets when the [mpc] tables leave
                    them unset.
prediction_model(name)  the model of that name (a ValueError lists the valid ones).

A field of MPCSettings whose default is None (unset) takes the value of the prediction model
that runs (``MPCSettings.resolved``): a user sets ``[mpc.cost] w_db`` once and it applies to
whichever model predicts; the cascade model's defaults and the ring models' differ because
their errors differ, not because the task does.
"""

from __future__ import annotations

from dataclasses import dataclass

#: the fields a prediction model sets (MPCSettings' dotted names; None there means unset)
DEFAULTED_FIELDS = (
    "horizon",
    "cost.w_terminal",
    "cost.w_db",
    "cost.w_ddb",
    "cost.w_tilt_rate",
    "limits.jerk_max",
    "solver.rti.state_damping",
    "solver.rti.trial_damping",
    "solver.rti.spin_step_max",
    "solver.rti.trial_skip",
)


@dataclass(frozen=True)
class PredictionModel:
    """A prediction model of the heading controller and the defaults it brings.

    Attributes
    ----------
    name : str
        The ``[mpc] prediction`` value.
    description : str
        What predicts.
    defaults : dict
        {dotted MPCSettings field: (value, reason)} for every field of DEFAULTED_FIELDS.
    """

    name: str
    description: str
    defaults: dict

    def value(self, field: str):
        """The default of the dotted ``field``."""
        return self.defaults[field][0]


_CASCADE = PredictionModel(
    "cascade",
    "the generated cascade model (the paper's, no contact patch)",
    {
        "horizon": (100, "5 s of look-ahead at 50 ms: a step's whole manoeuvre fits in it"),
        "cost.w_terminal": (10.0, "extra weight (1/rad²) on the last node's heading error"),
        "cost.w_db": (1e-4, "regularisation of ḃ² (s²/m²)"),
        "cost.w_ddb": (1e-5, "regularisation of b̈² (s⁴/m²)"),
        "cost.w_tilt_rate": (1e-5, "regularisation of the tilt rate² (s²/rad²)"),
        "limits.jerk_max": (0.0, "none: the cascade plant follows any b̈ the OCP plans"),
        "solver.rti.state_damping": (3e-2, "a trust region on the states' steps"),
        "solver.rti.trial_damping": (5e-4, "unused: the adaptive trust region is off"),
        "solver.rti.spin_step_max": (0.0, "off: the model is the plant"),
        "solver.rti.trial_skip": (0, "unused: the adaptive trust region is off"),
    },
)

# the two models of the ring's contact patch predict the same patch-resisted ring; their
# defaults were measured with the fitted one (twin, goals' task, the robustness table) and
# carried over to the derived one, which meets its goals with them (docs/results/mpc-study.md)
_RING_DEFAULTS = {
    "horizon": (
        60,
        "3 s: the fitted correction is identified over 0.5 s and 2 s windows and beyond ~3 s "
        "its plans are extrapolations (N = 60 step:-10 0.72°, no QP failure; N = 80 0.69° with "
        "22 failed QPs; N = 100 1.29° with 38)",
    ),
    "cost.w_terminal": (
        30.0,
        "with w_ddb: 10 and 1e-5 left half the initial heading rate's step:-10 at 2.66 × "
        "nominal, 30 and 3e-5 within 1.7 ×, 100 and 1e-4 pushed six hold rows beyond 2 ×",
    ),
    "cost.w_db": (
        1e-3,
        "against the model's error: 1e-4 gave step:-10 0.74° (2.38° on the 10° ring), 1e-3 "
        "0.52° (0.67°), 1e-2 0.44° but N below N_min on step:+10",
    ),
    "cost.w_ddb": (3e-5, "see w_terminal"),
    "cost.w_tilt_rate": (
        3e-3,
        "on the ring's wobble: 1e-5 left 1.5 × the heading rate's step:-10 at 1.32° (the tilt "
        "rate swinging at ~4.5 Hz), 3e-3 0.31°",
    ),
    "limits.jerk_max": (
        100.0,
        "5 m/s² per 50 ms: without it step:+10's b̈ runs bang-bang near the band's top, the "
        "model's N is optimistic after a jump of b̈ and the twin's N fell below N_min on the 20° "
        "slope; with it every robustness row keeps N ≥ 13.4 N, step:+10 up to 0.28° worse",
    ),
    "solver.rti.state_damping": (
        3e-2,
        "how fast the holds close their last fraction of a degree against half the heading "
        "rate's step:-10: 1e-3 left that step at 3.2 × nominal, 0 let step:+10's N below N_min",
    ),
    "solver.rti.trial_damping": (5e-4, "the lighter trust region tried first"),
    "solver.rti.spin_step_max": (
        0.3,
        "the adaptive trust region on: all 24 robustness rows within 2 × (1.5 × the heading "
        "rate's hold 0.11°, 0.45° with it off)",
    ),
    "solver.rti.trial_skip": (
        4,
        "rejected trials come in runs: without the skip step:-10 cost a second QP on nearly "
        "every step (solve median 6.9 ms against 4.0 ms)",
    ),
}

PREDICTION_MODELS = {
    "cascade": _CASCADE,
    "ring": PredictionModel(
        "ring",
        "the cascade model plus the contact patch's correction fitted to twin runs "
        "(cobra_casadi.control.patch; `cobra identify`)",
        _RING_DEFAULTS,
    ),
    "patch": PredictionModel(
        "patch",
        "the cascade model on the torus with the derived patch couple, linearised along the "
        "plan (cobra_casadi.control.couple): no identification",
        _RING_DEFAULTS,
    ),
}


def prediction_model(name: str) -> PredictionModel:
    """The prediction model ``name`` ("cascade", "ring" or "patch")."""
    try:
        return PREDICTION_MODELS[name]
    except KeyError:
        raise ValueError(
            f"mpc.prediction = {name!r}; valid: {', '.join(PREDICTION_MODELS)}"
        ) from None
