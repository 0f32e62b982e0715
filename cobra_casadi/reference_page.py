"""The settings reference page (docs/reference/settings.md), generated from the dataclasses.

Public entry points
-------------------
settings_page()       the page's Markdown: every field of the controller's tables ([mpc] and its
                      sub-tables) and of [sensor] and [report], with its type, default and the
                      docstring under it; the prediction models' defaults for the unset ones.
PAGE                  where the page lives in the repository.

``cobra settings`` prints it, ``cobra settings --write`` writes PAGE; a test fails when the
committed page is not what this generates.
"""

from __future__ import annotations

import dataclasses
import typing

from .settings import field_docs, is_optional, is_settings, sub_tables

PAGE = "docs/reference/settings.md"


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
        "Generated from the dataclasses by `cobra settings --write`; a test fails when this page",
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
