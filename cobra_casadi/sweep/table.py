"""The columns of a sweep's results table (results.parquet, results.csv), in order.

Public entry points
-------------------
columns(fields, times, compare, prediction)   the table's columns: an effect sweep's, or a
                              compare sweep's with ``prediction`` against the ring.
COMPARE_COLUMNS, compare_columns(prediction)  a compare sweep's own columns (docs/guide/sweeps.md).
suffix(t)                     the column-name suffix of output time t (_t2, _t2.5).
"""

from __future__ import annotations


def suffix(t: float) -> str:
    """The column suffix of the fixed time t (s): _t2, _t2.5."""
    return f"_t{t:g}"


#: the columns of a compare sweep after the swept fields, status and reason
#: (docs/guide/sweeps.md), for the cascade model as its prediction (compare_columns: any prediction)
COMPARE_COLUMNS = (
    "heading_diff_final_deg",
    "heading_diff_rms_deg",
    "heading_diff_max_deg",
    "agreement_time_s",
    "tilt_diff_rms_deg",
    "com_deviation_final_rel",
    "speed_diff_final_rel",
    "baseline_heading_diff_final_deg",
    "baseline_heading_diff_rms_deg",
    "cascade_heading_effect_deg",
    "ring_heading_effect_deg",
    "heading_effect_sign_agree",
    "cascade_lateral_effect_m",
    "ring_lateral_effect_m",
    "lateral_effect_sign_agree",
    "cascade_heading_deg",
    "ring_heading_deg",
    "cascade_min_normal_force_N",
    "ring_min_normal_force_N",
    "cascade_contact_loss_time_s",
    "ring_lift_off_time_s",
    "ring_lift_off_fraction",
    "compared_until_s",
    "ring_steps",
    "wall_time_s",
)


def compare_columns(prediction: str = "cascade") -> tuple:
    """COMPARE_COLUMNS with the prediction's columns named after it (cascade_..., patch_...)."""
    return tuple(c.replace("cascade", prediction, 1) for c in COMPARE_COLUMNS)


def columns(fields, times, compare: bool = False, prediction: str = "cascade") -> list[str]:
    """The results table's columns, in order (an effect sweep's, or a compare sweep's with
    ``prediction`` against the ring)."""
    if compare:
        at = [f"heading_diff_deg{suffix(t)}" for t in times]
        cc = compare_columns(prediction)
        return [
            "point",
            *fields,
            "status",
            "reason",
            *cc[:4],
            *at,
            *cc[4:],
        ]
    eff = [f"heading_effect_deg{s}" for s in ["", *map(suffix, times)]]
    eff += [f"tilt_effect_deg{s}" for s in ["", *map(suffix, times)]]
    return [
        "point",
        *fields,
        "status",
        "reason",
        *eff,
        "heading_deg",
        "baseline_heading_deg",
        "min_normal_force_N",
        "min_normal_force_time_s",
        "contact_loss_time_s",
        "baseline_min_normal_force_N",
        "baseline_contact_loss_time_s",
        "max_friction_ratio",
        "baseline_max_friction_ratio",
        "steps",
        "rhs_evaluations",
        "wall_time_s",
    ]
