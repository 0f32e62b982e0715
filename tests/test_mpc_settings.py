"""The controller's settings ([mpc] and its sub-tables): infeasible and mistyped values
rejected, the old flat keys pointed to their new place, the prediction models' defaults, the
generated reference page and the control guide's example."""

import dataclasses

import numpy as np
import pytest

from cobra_build import REPO
from cobra_casadi.control import HeadingOCP, MPCSettings
from cobra_casadi.control.predictions import DEFAULTED_FIELDS, PREDICTION_MODELS
from cobra_casadi.control.settings import MOVED
from cobra_casadi.scenario import Report, Scenario, Sensor, field_names
from cobra_casadi.settings import dotted_fields, field_docs, sub_tables


@pytest.mark.parametrize(
    "table, match",
    [
        ({"limits": {"n_min_frac": 1.2}}, "m g cos"),
        ({"limits": {"n_min_frac": 0.95}}, "tightened N_min"),
        ({"limits": {"b_min_frac": 0.6, "b_max_frac": 0.4}}, "empty b band"),
        ({"solver": {"name": "magic"}}, "valid: rti, ipopt, fatrop"),
        ({"horizon": 1}, r"mpc.horizon = 1 must be >= 2"),
        ({"limits": {"db_max": -1.0}}, r"mpc.limits.db_max = -1.0 must be > 0"),
        ({"bogus": 1}, "unknown key"),
        ({"cost": {"bogus": 1}}, r"unknown key\(s\) bogus in \[mpc.cost\]"),
        ({"solver": {"rti": {"state_damping": -1e-3}}}, r"state_damping = -0.001 must be >= 0"),
        ({"limits": {"jerk_max": -1.0}}, r"mpc.limits.jerk_max = -1.0 must be >= 0"),
        ({"limits": {"jerk_max": float("nan")}}, r"mpc.limits.jerk_max = nan"),
        ({"solver": {"rti": {"trial_skip": -1}}}, r"mpc.solver.rti.trial_skip = -1 must be >= 0"),
        ({"solver": {"rti": {"trial_skip": 2.5}}}, r"trial_skip = 2.5 must be an integer"),
        ({"limits": {"path_checks": 3}}, "divide mpc.model.rk_steps"),
        ({"limits": {"force_checks": -1}}, r"mpc.limits.force_checks = -1 must be >= 0"),
        ({"cost": {"ref_window_deg": -5.0}}, r"mpc.cost.ref_window_deg = -5.0 must be >= 0"),
        ({"cost": {"track_from_s": -1.0}}, r"mpc.cost.track_from_s = -1.0 must be >= 0"),
        ({"cost": {"w_db": -1e-3}}, r"mpc.cost.w_db = -0.001 must be >= 0"),
        ({"cost": {"w_ddb": -1e-4}}, r"mpc.cost.w_ddb = -0.0001 must be >= 0"),
        ({"cost": {"w_terminal": float("inf")}}, r"mpc.cost.w_terminal = inf"),
        ({"cost": {"w_tilt_rate": -1e-3}}, r"mpc.cost.w_tilt_rate = -0.001 must be >= 0"),
        ({"solver": {"hpipm": {"mode": "fast"}}}, r"mpc.solver.hpipm.mode = 'fast'; valid"),
        ({"solver": {"ipopt": 3}}, r"mpc.solver.ipopt = 3 must be a table"),
        (
            {"estimation": {"disturbance_tau_s": -0.5}},
            r"mpc.estimation.disturbance_tau_s = -0.5 must be >= 0",
        ),
        (
            {"estimation": {"disturbance_tau_s": float("nan")}},
            r"mpc.estimation.disturbance_tau_s = nan is not finite",
        ),
        ({"cost": 3}, r"\[mpc.cost\] must be a table"),
    ],
)
def test_infeasible_settings_are_rejected(table, match):
    data = {"name": "x", "mpc": table}
    with pytest.raises(ValueError, match=match):
        Scenario.from_dict(data)


@pytest.mark.parametrize(
    "table, match",
    [
        ({"sensor": {"noise_pose_deg": -0.1}}, r"sensor.noise_pose_deg = -0.1 must be >= 0"),
        ({"sensor": {"noise_seed": 1.5}}, r"sensor.noise_seed = 1.5 must be an integer"),
        ({"report": {"settle_band_deg": 0.0}}, r"report.settle_band_deg = 0.0 must be > 0"),
        ({"report": {"rms_from_s": -1.0}}, r"report.rms_from_s = -1.0 must be >= 0"),
    ],
)
def test_sensor_and_report_tables_are_checked(table, match):
    with pytest.raises(ValueError, match=match):
        Scenario.from_dict({"name": "x", **table})


@pytest.mark.parametrize("old", sorted(MOVED))
def test_every_key_of_the_flat_table_names_its_new_place(old):
    """A key of the flat [mpc] table is an error that names the table and key it moved to, and
    that place exists (in [mpc]'s tables, or [sensor], [report])."""
    with pytest.raises(ValueError, match=rf"mpc.{old} (has moved|= .* is a table now)"):
        Scenario.from_dict({"name": "x", "mpc": {old: 1.0}})
    place = MOVED[old]
    if place.startswith("the table "):
        table, key = place.removeprefix("the table ").strip("[]").rsplit(".", 1)
    else:
        table, key = place.split(" ")[0].strip("[]"), place.split(" ")[1]
    assert f"{table}.{key}" in field_names() or f"{table}.{key}" == "mpc.solver.ipopt"


def test_a_record_of_the_flat_table_translates():
    """translate_flat: a flat [mpc] table of earlier versions (the fitted ring model's record)
    as nested tables, noise and report windows in [sensor] and [report]; a field and its ring_
    twin at their models' defaults become one unset field; a twin off its model's default is an
    error naming both."""
    from cobra_casadi.control.flat_schema import translate_flat

    flat = {
        "name": "old",
        "mpc": {
            "horizon": 100,
            "ring_horizon": 60,
            "w_db": 1e-4,
            "ring_w_db": 1e-3,
            "solver": "ipopt",
            "qp_mode": "robust",
            "ipopt_options": {"tol": 1e-8},
            "noise_rate": 0.05,
            "rms_from_s": 2.0,
            "b_min_frac": 0.3,
        },
    }
    sc = Scenario.from_dict(translate_flat(flat))
    assert sc.mpc.horizon is None and sc.mpc.cost.w_db is None
    assert sc.mpc.solver.name == "ipopt" and sc.mpc.solver.hpipm.mode == "robust"
    assert sc.mpc.solver.ipopt == {"tol": 1e-8} and sc.mpc.limits.b_min_frac == 0.3
    assert sc.sensor.noise_rate == 0.05 and sc.report.rms_from_s == 2.0
    assert translate_flat(sc.to_dict()) == sc.to_dict()  # a nested table passes unchanged
    with pytest.raises(ValueError, match=r"mpc.ring_w_db = 0.01 is not the ring model's"):
        translate_flat({"mpc": {"ring_w_db": 1e-2}})


def test_integer_settings_are_checked_in_python_too():
    """TOML and --set check the types; MPCSettings itself rejects a non-integer count too
    (2.5 steps would skip 3), and takes numpy's integers."""
    with pytest.raises(ValueError, match=r"mpc.solver.rti.trial_skip = 2.5 must be an integer"):
        MPCSettings().updated({"solver.rti.trial_skip": 2.5})
    with pytest.raises(ValueError, match=r"mpc.horizon = True must be an integer"):
        MPCSettings().updated({"horizon": True})
    with pytest.raises(ValueError, match=r"mpc.horizon = 2.0 must be an integer"):
        MPCSettings(horizon=2.0)
    assert MPCSettings().updated({"solver.rti.trial_skip": np.int64(3)}).solver.rti.trial_skip == 3
    with pytest.raises(ValueError, match=r"unknown field 'mpc.cost.w_bd'"):
        MPCSettings().updated({"cost.w_bd": 1.0})


def test_unset_fields_take_the_prediction_model_s_defaults():
    """Every field left unset (None) is one of DEFAULTED_FIELDS, and each prediction model sets
    all of them; a field set keeps its value with every model; resolving twice changes nothing;
    the prediction left "" resolves to the one named."""
    unset = {k for k in dotted_fields(MPCSettings) if MPCSettings().get(k) is None}
    assert unset == set(DEFAULTED_FIELDS)
    for name, model in PREDICTION_MODELS.items():
        resolved = MPCSettings().resolved(name)
        assert resolved.prediction == name
        assert all(resolved.get(k) == model.value(k) for k in DEFAULTED_FIELDS)
        assert resolved.resolved() == resolved
        assert all(isinstance(reason, str) and reason for _, reason in model.defaults.values())
        chosen = MPCSettings().updated({"cost.w_db": 0.123, "horizon": 7}).resolved(name)
        assert chosen.cost.w_db == 0.123 and chosen.horizon == 7
    assert MPCSettings(prediction="patch").resolved("cascade").prediction == "patch"
    assert MPCSettings().resolved("ring").horizon == 60 != MPCSettings().resolved().horizon
    with pytest.raises(ValueError, match="mpc.prediction = 'twin'"):
        MPCSettings(prediction="twin")


def test_settings_round_trip_through_toml_tables_and_dotted_updates(scenario):
    """to_dict / from_dict and with_updates reach every nested field, unset stays unset."""
    sc = scenario.with_updates(
        {
            "mpc.cost.w_db": 2e-3,
            "mpc.solver.rti.prepare_iterations": 2,
            "mpc.solver.ipopt": {"tol": 1e-8},
            "sensor.noise_rate": 0.1,
            "report.reach_tol_deg": 3.0,
        }
    )
    assert sc.mpc.cost.w_db == 2e-3 and sc.mpc.solver.rti.prepare_iterations == 2
    assert sc.mpc.solver.ipopt == {"tol": 1e-8} and sc.mpc.cost.w_ddb is None
    assert sc.sensor.noise_rate == 0.1 and sc.report.reach_tol_deg == 3.0
    assert Scenario.from_dict(sc.to_dict()) == sc
    assert sc.with_updates({"mpc.cost.w_db": None}).mpc.cost.w_db is None
    with pytest.raises(ValueError, match="unknown scenario field 'mpc.w_db'"):
        sc.with_updates({"mpc.w_db": 1e-3})


def test_the_summary_holds_the_settings_as_they_ran(scenario):
    """summary.json's ``settings``: every field resolved (no unset one), as the OCP ran."""
    from cobra_casadi.experiments import run_closed_loop
    from cobra_casadi.settings import to_table

    res = run_closed_loop(
        scenario,
        "hold",
        settings=MPCSettings().updated({"solver.compile": False, "horizon": 10}),
        duration=0.1,
        progress=False,
        uncontrolled=False,
    )
    ran = res.summary["settings"]
    assert ran == to_table(res.settings) and ran["horizon"] == 10
    assert ran["prediction"] == "cascade" and ran["cost"]["w_db"] == 1e-4
    for key in dotted_fields(MPCSettings):  # every field, the unset ones filled in
        node = ran
        for part in key.split("."):
            node = node[part]
        assert node is not None, key


def test_every_settings_field_has_a_docstring():
    """Each field of [mpc] and its sub-tables, [sensor] and [report] has the docstring under
    it that the reference page shows."""

    for cls in (*(c for _, c in sub_tables(MPCSettings, "mpc")), Sensor, Report):
        docs = field_docs(cls)
        missing = [f.name for f in dataclasses.fields(cls) if f.init and not docs.get(f.name)]
        assert not missing, (cls.__name__, missing)


def test_the_reference_pages_are_current():
    """docs/reference/settings.md and docs/reference/cli.md are what ``cobra reference --write``
    generates."""
    from cobra_casadi.cli import build_parser
    from cobra_casadi.reference_page import CLI_PAGE, SETTINGS_PAGE, pages

    generated = pages(build_parser())
    assert set(generated) == {SETTINGS_PAGE, CLI_PAGE}
    for page, text in generated.items():
        assert (REPO / page).read_text() == text, f"{page} is stale: run `cobra reference --write`"


def test_settings_checked_against_the_scenario(scenario):
    with pytest.raises(ValueError, match="initial shape"):
        HeadingOCP(
            scenario.with_updates({"input.b0": 0.38}),
            MPCSettings().updated({"limits.b_max_frac": 0.9}),
        )
    with pytest.raises(ValueError, match="feasible band"):
        HeadingOCP(scenario, MPCSettings().updated({"limits.b_min_frac": 0.005}))


def test_the_guide_s_mpc_table_is_valid():
    """The [mpc] example in docs/guide/control.md parses, and its commented values are what it
    sets."""
    import re
    import tomllib

    text = (REPO / "docs/guide/control.md").read_text()
    block = re.search(r"```toml\n(\[mpc\]\n.*?)```", text, re.S).group(1)
    table = tomllib.loads(block)["mpc"]
    sc = Scenario.from_dict({"name": "readme", "mpc": table})
    assert sc.mpc.prediction == "patch" and sc.mpc.cost.w_db == 1e-3
    assert sc.mpc.limits.ddb_max == MPCSettings().limits.ddb_max  # states the default


def test_cobra_reference_prints_the_pages(capsys):
    """``cobra reference`` prints what --write writes (and lists among the subcommands)."""
    from cobra_casadi.cli import build_parser, main
    from cobra_casadi.reference_page import pages

    assert main(["reference"]) == 0
    assert capsys.readouterr().out == "\n".join(pages(build_parser()).values())
    assert "reference" in build_parser().format_help()


def test_the_cli_page_names_every_command_and_option_whatever_the_terminal(monkeypatch):
    """docs/reference/cli.md has a section per subcommand and a row per option, and is the same
    page on a narrow and a wide terminal (argparse wraps at $COLUMNS unless told a width)."""
    import argparse

    from cobra_casadi.cli import build_parser
    from cobra_casadi.reference_page import cli_page

    monkeypatch.setenv("COLUMNS", "40")
    narrow = cli_page(build_parser())
    monkeypatch.setenv("COLUMNS", "240")
    assert cli_page(build_parser()) == narrow
    (commands,) = (a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in commands.choices.items():
        section = narrow.split(f"## cobra {name}\n", 1)[1].split("\n## ", 1)[0]
        for action in parser._actions:
            for flag in action.option_strings:
                assert flag in ("-h", "--help") or f"| `{flag}" in section, (name, flag)
