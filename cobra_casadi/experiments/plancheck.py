"""The controller's plans against the ring: the prediction model's error along a closed loop.

At the times asked, the plan the controller holds after its step (the states it predicts from
the next control step on and the b̈ it would apply) is replayed open loop on a copy of the twin
taken at that moment (``DiscretePlant.clone``), and the twin's heading is compared with the
plan's at every node.  The fits of the ring model (docs/results/mpc-study.md) score it on the
identification runs' windows; this scores it where the controller takes the ring, on its own plans,
which is
where a closed loop that misses a goal goes wrong: on the 15° ring's step:−10 from half the
heading rate, the twin under the plan made at 2 s is within 0.3° of it 0.5 s and 1 s ahead, and
2.7° above it 3 s ahead, from where the plan raises b off the band's bottom
(docs/results/mpc-study.md, "Where the plans part from the ring").

Public entry points
-------------------
LEADS_S                   the look-aheads (s) of the summary's errors.
PlanCheck                 per check time the plan's and the twin's heading at every node and
                          the error at LEADS_S; the closed loop; .figure(path).
plan_check(scenario, reference, at_s, settings, duration, controller, progress)
                          the closed loop on the twin with the replays -> PlanCheck.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..geometry import unwrap

#: look-aheads (s) of the summary's heading errors: the fit's two windows, 0.5 s and 2 s, and
#: the ends of the first second and of the ring model's 3 s horizon
LEADS_S = (0.5, 1.0, 2.0, 3.0)


@dataclass
class PlanCheck:
    """The replays of a closed loop's plans on the twin.

    ``rows``: one dict per check time: ``t_s`` (the replay's start), ``lead_s`` (each node's
    look-ahead, s), ``plan_heading_deg`` and ``twin_heading_deg`` (the heading, ψ − π, at each
    node: the plan's prediction and the twin under the plan's b̈; the twin's row ends early if
    the twin failed), ``error_deg`` (twin − plan) and ``error_at_deg`` ({lead: error} at
    LEADS_S within the horizon).  ``result``: the closed loop (an MPCResult)."""

    rows: list = field(default_factory=list)
    result: object = None

    def figure(self, path) -> None:
        """The plans' and the twin's heading beside the closed loop's, and the error by
        look-ahead, as a labelled PNG at ``path``."""
        from ..figures import finish_axes, plt, save_figure

        fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7))
        c = self.result.columns
        top.plot(c["t"], c["heading_ref_deg"], color="0.6", lw=1, label="reference")
        top.plot(c["t"], c["heading_deg"], color="k", lw=1.2, label="closed loop (twin)")
        for i, row in enumerate(self.rows):
            color = f"C{i % 10}"
            t = row["t_s"] + row["lead_s"]
            top.plot(
                t, row["plan_heading_deg"], "--", color=color, label=f"plan at {row['t_s']:g} s"
            )
            n = len(row["twin_heading_deg"])
            top.plot(t[:n], row["twin_heading_deg"], color=color, lw=1, label="twin under it")
            bottom.plot(row["lead_s"][:n], row["error_deg"], color=color, label=f"{row['t_s']:g} s")
        top.set(xlabel="time t (s)", ylabel="heading (deg)", title="Plans against the twin")
        bottom.axhline(0.0, color="0.6", lw=0.8)
        bottom.set(
            xlabel="look-ahead (s)",
            ylabel="twin − plan heading (deg)",
            title="The prediction model's heading error on its own plans",
        )
        finish_axes(top)
        finish_axes(bottom)
        save_figure(fig, path)


def _replay(plant, inputs, dt: float) -> list[float]:
    """ψ (rad) of ``plant`` now and after each interval of b̈ ``inputs``, open loop; it ends at
    the first interval the plant cannot integrate (a trial plan may take the ring where the
    twin's contact window ends)."""
    psi = [float(plant.estimated_state()[0][1])]
    t = plant.t
    for u in inputs:
        try:
            plant.step(float(u), t + dt)
        except RuntimeError:
            break
        t += dt
        psi.append(float(plant.estimated_state()[0][1]))
    plant.close()
    return psi


def plan_check(
    scenario,
    reference,
    at_s,
    settings=None,
    duration: float = 6.0,
    controller=None,
    progress: bool = True,
    uncontrolled: bool = False,
) -> PlanCheck:
    """The closed loop on ``scenario``'s twin (``run_closed_loop``'s ``settings``, ``duration``,
    ``controller`` and ``uncontrolled``: pass a controller built for another scenario to check
    the plans of a controller that does not know the plant, as in the robustness table; the
    replays leave the closed loop as it is without them), and at each time of ``at_s`` (s,
    multiples of the control interval inside the run) the held plan replayed on a copy of the
    twin.  ValueError, before the run, if a time is outside (0, duration) or not a multiple of
    the control interval, or the engine is not the twin."""
    from .loop import run_closed_loop
    from .optimum import intervals

    if scenario.discrete.engine != "twin":
        raise ValueError(
            f"discrete.engine = {scenario.discrete.engine!r}: the plan check copies the twin's "
            "state (engine 'twin')"
        )
    if controller is not None:
        dt = controller.ocp.dt
    else:
        dt = (settings if settings is not None else scenario.mpc).control_dt
    steps = {}
    for t in at_s:
        if not (0.0 < t < duration):
            raise ValueError(f"at_s: {t} s must lie inside (0, duration = {duration} s)")
        steps[intervals(t, dt, "at_s") - 1] = float(t)
    check = PlanCheck()

    def on_step(k, plant, ctl):
        if k not in steps or ctl.w is None:
            return
        # shifted (and, with the patch prediction, prepared): Z[0] predicts (k + 1) dt
        Z, U = ctl.ocp.split(ctl.w)
        plan = Z[:, 1]
        psi = _replay(plant.clone(), U[:, 0], dt)
        twin = np.array([unwrap(p, q) for p, q in zip(psi, plan)])
        error = np.degrees(twin - plan[: len(twin)])
        lead = dt * np.arange(len(plan))
        check.rows.append(
            {
                "t_s": steps[k],
                "lead_s": lead,
                "plan_heading_deg": np.degrees(plan - math.pi),
                "twin_heading_deg": np.degrees(twin - math.pi),
                "error_deg": error,
                "error_at_deg": {
                    lead_s: float(error[j])
                    for lead_s in LEADS_S
                    if (j := int(round(lead_s / dt))) < len(error)
                },
            }
        )

    check.result = run_closed_loop(
        scenario,
        reference,
        "discrete",
        settings=settings,
        duration=duration,
        progress=progress,
        controller=controller,
        uncontrolled=uncontrolled,
        on_step=on_step,
    )
    return check
