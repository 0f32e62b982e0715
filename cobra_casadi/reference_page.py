"""The reference pages (docs/reference/), generated: the settings from the dataclasses, the
command line from the ``cobra`` parser.

Public entry points
-------------------
settings_page()       the settings page's Markdown: every field of the controller's tables ([mpc]
                      and its sub-tables) and of [sensor] and [report], with its type, default
                      and the docstring under it; the prediction models' defaults for the unset
                      ones.
cli_page(parser)      the command-line page's Markdown: every ``cobra`` subcommand with its help,
                      its usage line and a table of its arguments (type, default, help), read off
                      ``parser`` (cobra_casadi.cli.build_parser(), passed in: the command line
                      imports this module). The usage lines are formatted at a fixed width
                      (WIDTH), without colour, so the page does not depend on the terminal.
pages(parser)         {path: Markdown} of both pages, in the order ``cobra reference`` prints them.
SETTINGS_PAGE, CLI_PAGE  where the pages live in the repository.

``cobra reference`` prints both pages, ``cobra reference --write`` writes them; a test fails when
a committed page is not what this generates.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing

from .settings import field_docs, is_optional, is_settings, sub_tables

SETTINGS_PAGE = "docs/reference/settings.md"
CLI_PAGE = "docs/reference/cli.md"
#: the width the usage lines are wrapped at (argparse would take the terminal's)
WIDTH = 100


def _type(tp) -> str:
    if is_optional(tp):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return f"{_type(args[0])} (unset: the prediction model's)"
    return getattr(tp, "__name__", str(tp))


def _default(f) -> str:
    if f.default is not dataclasses.MISSING:
        return "unset" if f.default is None else f"`{f.default!r}`"
    if f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
        return "`{}`" if value == {} else ""
    return ""


def _table_lines(name: str, cls) -> list[str]:
    hints, docs = typing.get_type_hints(cls), field_docs(cls)
    doc = (cls.__doc__ or "").strip().splitlines()[0]
    doc = doc.split(":", 1)[-1].strip() if doc.startswith("[") else doc
    lines = [f"## [{name}]", "", doc[:1].upper() + doc[1:]]
    lines += ["", "| field | type | default | meaning |", "|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        if not f.init or is_settings(hints[f.name]):
            continue
        text = " ".join(docs.get(f.name, "").split()).replace("|", "\\|")
        lines.append(f"| `{f.name}` | {_type(hints[f.name])} | {_default(f)} | {text} |")
    return lines + [""]


def settings_page() -> str:
    """The reference page's Markdown."""
    from .control.predictions import DEFAULTED_FIELDS, PREDICTION_MODELS
    from .control.settings import MPCSettings
    from .scenario import Report, Sensor

    lines = [
        "# Settings reference",
        "",
        "Generated from the dataclasses by `cobra reference --write`; a test fails when this page",
        "is stale. Every table is a TOML table of a scenario file; a field left out takes its",
        "default, and a field whose default is *unset* takes the prediction model's (below). A",
        "key of the flat `[mpc]` table of earlier versions is an error that names its new place.",
        "",
    ]
    for name, cls in sub_tables(MPCSettings, "mpc"):
        lines += _table_lines(name, cls)
    lines += [
        "## The prediction models' defaults",
        "",
        "What an unset field takes with each `[mpc] prediction` (cobra_casadi.control.predictions;"
        " the reasons are there).",
        "",
        "| field | " + " | ".join(PREDICTION_MODELS) + " |",
        "|---|" + "---|" * len(PREDICTION_MODELS),
    ]
    for field in DEFAULTED_FIELDS:
        values = " | ".join(f"`{m.value(field)!r}`" for m in PREDICTION_MODELS.values())
        lines.append(f"| `mpc.{field}` | {values} |")
    lines.append("")
    for name, cls in (("sensor", Sensor), ("report", Report)):
        lines += _table_lines(name, cls)
    return "\n".join(lines).rstrip() + "\n"


def _formatter(prog):
    return argparse.HelpFormatter(prog, width=WIDTH)


def _usage(parser) -> str:
    parser.formatter_class, parser.color = _formatter, False  # color: Python 3.14's argparse
    return parser.format_usage().strip()


def _cell(text) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _invocation(action) -> str:
    name = action.metavar or (action.dest.upper() if action.option_strings else action.dest)
    if action.choices is not None and action.metavar is None:
        name = "{" + ",".join(str(c) for c in action.choices) + "}"
    value = {
        None: name,
        "?": f"[{name}]",
        "*": f"[{name} ...]",
        "+": f"{name} [{name} ...]",
    }.get(action.nargs, "" if action.nargs == 0 else f"{name} ...")
    flag = ", ".join(action.option_strings)
    return " ".join(part for part in (flag, value) if part)


def _arg_type(action) -> str:
    if action.nargs == 0:
        return "flag"
    if action.type is None:
        return "str"
    return getattr(action.type, "__name__", str(action.type))


def _arg_default(action) -> str:
    if action.required and action.nargs not in ("?", "*"):  # argparse marks "*" required
        return "required"
    if action.nargs == 0 or action.default in (None, [], argparse.SUPPRESS):
        return ""
    return f"`{action.default}`"


def _help(action, prog) -> str:
    text = action.help or ""
    if "%" in text:
        text = text % dict(vars(action), prog=prog)
    return _cell(text)


def _arguments(parser) -> list[str]:
    lines = ["| argument | type | default | help |", "|---|---|---|---|"]
    for action in parser._actions:  # argparse has no public list of a parser's arguments
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        row = (
            _invocation(action),
            _arg_type(action),
            _arg_default(action),
            _help(action, parser.prog),
        )
        lines.append("| `{}` | {} | {} | {} |".format(*row))
    return lines + [""]


def cli_page(ap: argparse.ArgumentParser) -> str:
    """The command-line reference page's Markdown, of the ``cobra`` parser ``ap``."""
    (commands,) = (a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in commands._choices_actions}
    lines = [
        "# Command-line reference",
        "",
        "Generated from the parser of `cobra_casadi/cli.py` by `cobra reference --write`; a",
        "test fails when this page is stale. `cobra COMMAND --help` prints the same, and",
        "`python -m cobra_casadi` is the same command. Bad input prints one line",
        "`cobra: error: ...` and exits with status 2, leaving no output files.",
        "",
        "```text",
        _usage(ap),
        "```",
        "",
        ap.description,
        "",
        *_arguments(ap),
        "| command | what it does |",
        "|---|---|",
        *(f"| [`{name}`](#cobra-{name}) | {_cell(helps[name])} |" for name in commands.choices),
        "",
    ]
    for name, parser in commands.choices.items():
        lines += [f"## cobra {name}", "", _cell(helps[name]), "", "```text"]
        lines += [_usage(parser), "```", "", *_arguments(parser)]
    return "\n".join(lines).rstrip() + "\n"


def pages(parser: argparse.ArgumentParser) -> dict[str, str]:
    """Both reference pages, {path in the repository: Markdown}; ``parser`` is the ``cobra``
    parser (cobra_casadi.cli.build_parser())."""
    return {SETTINGS_PAGE: settings_page(), CLI_PAGE: cli_page(parser)}
