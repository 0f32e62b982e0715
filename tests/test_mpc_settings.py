"""The controller's settings ([mpc]): infeasible and mistyped values rejected, checked against
the scenario, and the README's table."""

import numpy as np
import pytest

from cobra_build import REPO
from cobra_casadi.control import (
    HeadingOCP,
    MPCSettings,
)
from cobra_casadi.scenario import Scenario


@pytest.mark.parametrize(
    "table, match",
    [
        ({"n_min_frac": 1.2}, "m g cos"),
        ({"n_min_frac": 0.95}, "tightened N_min"),
        ({"b_min_frac": 0.6, "b_max_frac": 0.4}, "empty b band"),
        ({"solver": "magic"}, "valid: rti, ipopt, fatrop"),
        ({"horizon": 1}, "horizon"),
        ({"db_max": -1.0}, "db_max"),
        ({"bogus": 1}, "unknown key"),
        ({"rti_state_damping": -1.0}, "rti_state_damping"),
        ({"ring_rti_state_damping": -1e-3}, r"mpc.ring_rti_state_damping = -0.001 must be >= 0"),
        ({"jerk_max": -1.0}, r"mpc.jerk_max = -1.0 must be >= 0"),
        ({"ring_jerk_max": float("nan")}, r"mpc.ring_jerk_max = nan"),
        ({"ring_rti_trial_skip": -1}, r"mpc.ring_rti_trial_skip = -1 must be >= 0"),
        ({"ring_rti_trial_skip": 2.5}, r"mpc.ring_rti_trial_skip = 2.5 must be an integer"),
        ({"path_checks": 3}, "divide mpc.rk_steps"),
        ({"force_checks": -1}, r"mpc.force_checks = -1 must be >= 0"),
        ({"ref_window_deg": -5.0}, r"mpc.ref_window_deg = -5.0 must be >= 0"),
        ({"track_from_s": -1.0}, r"mpc.track_from_s = -1.0 must be >= 0"),
        ({"ring_w_db": -1e-3}, r"mpc.ring_w_db = -0.001 must be >= 0"),
        ({"ring_w_ddb": -1e-4}, r"mpc.ring_w_ddb = -0.0001 must be >= 0"),
        ({"ring_w_terminal": float("inf")}, r"mpc.ring_w_terminal = inf"),
        ({"ring_w_tilt_rate": -1e-3}, r"mpc.ring_w_tilt_rate = -0.001 must be >= 0"),
        ({"disturbance_tau_s": -0.5}, r"mpc.disturbance_tau_s = -0.5 must be >= 0"),
        ({"disturbance_tau_s": float("nan")}, r"mpc.disturbance_tau_s = nan is not finite"),
    ],
)
def test_infeasible_settings_are_rejected(table, match):
    data = {"name": "x", "mpc": table}
    with pytest.raises(ValueError, match=match):
        Scenario.from_dict(data)


def test_integer_settings_are_checked_in_python_too():
    """TOML and --set check the types; MPCSettings itself rejects a non-integer count too
    (2.5 steps would skip 3)."""
    with pytest.raises(ValueError, match=r"mpc.ring_rti_trial_skip = 2.5 must be an integer"):
        MPCSettings(ring_rti_trial_skip=2.5)
    with pytest.raises(ValueError, match=r"mpc.horizon = True must be an integer"):
        MPCSettings(horizon=True)
    assert MPCSettings(ring_rti_trial_skip=np.int64(3)).ring_rti_trial_skip == 3


def test_settings_checked_against_the_scenario(scenario):
    with pytest.raises(ValueError, match="initial shape"):
        HeadingOCP(scenario.with_updates({"input.b0": 0.38}), MPCSettings(b_max_frac=0.9))
    with pytest.raises(ValueError, match="feasible band"):
        HeadingOCP(scenario, MPCSettings(b_min_frac=0.005))


def test_readme_mpc_table_is_valid():
    """The [mpc] example in the README parses into settings equal to the defaults it states."""
    import re
    import tomllib

    text = (REPO / "README.md").read_text()
    block = re.search(r"```toml\n(\[mpc\]\n.*?)```", text, re.S).group(1)
    table = tomllib.loads(block)["mpc"]
    sc = Scenario.from_dict({"name": "readme", "mpc": table})
    assert sc.mpc == MPCSettings(**table)
    assert all(
        getattr(MPCSettings(), k) == v for k, v in table.items()
    )  # the README states the defaults
