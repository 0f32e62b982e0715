"""Small helpers for settings dataclasses read from TOML tables.

``read_toml(path, what)`` parses a TOML file with errors that name it; ``resolve_path`` and
``shipped`` find the shipped scenarios and sweeps by name.
``from_table(cls, table, where)`` builds a dataclass from a dict, rejecting unknown keys (the
message lists the valid ones, or names the new place of a key a class lists in its ``MOVED``),
wrong types and non-finite numbers; a field whose type is itself a settings dataclass is a
sub-table (``[mpc.cost]``).  Every settings table of a scenario ([ring], [run], [discrete],
[mpc], ...) goes through it.  ``coerce(value, tp, where)`` is its check of one value;
``to_table(obj)`` is the way back (fields left unset are None).
``updated(obj, {"cost.w_db": 1e-3})`` is a copy with dotted fields replaced;
``dotted_fields(cls)`` lists them, ``sub_tables(cls, name)`` the tables,
``set_dotted(table, key, value)`` sets one in a table;
``field_docs(cls)`` reads the docstring under each field; ``is_settings(tp)`` and
``is_optional(tp)`` tell a sub-table's and an unset-able field's type.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import types
import typing


def is_optional(tp) -> bool:
    """``tp`` is ``X | None`` (a field that may be left unset)."""
    return isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def coerce(value, tp, where: str):
    """Check ``value`` against the annotation ``tp`` (float, int, str, bool, or Optional[...])."""
    if is_optional(tp):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return coerce(value, args[0], where)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where} = {value!r} must be a number")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{where} = {value!r} is not finite")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{where} = {value!r} must be an integer")
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where} = {value!r} must be true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{where} = {value!r} must be a string")
        return value
    return value


def is_settings(tp) -> bool:
    """``tp`` is a settings dataclass (a sub-table), not a value."""
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


@functools.lru_cache(maxsize=None)
def _schema(cls):
    """Type hints and init field names of a settings dataclass (resolved once per class)."""
    return typing.get_type_hints(cls), frozenset(f.name for f in dataclasses.fields(cls) if f.init)


def from_table(cls, table, where: str):
    """Instantiate dataclass ``cls`` from the TOML table ``table`` found at ``where``."""
    if table is None:
        return cls()
    if not isinstance(table, dict):
        raise ValueError(f"[{where}] must be a table, got {table!r}")
    hints, fields = _schema(cls)
    unknown = sorted(set(table) - fields)
    moved = getattr(cls, "MOVED", {})
    for key in unknown:
        if key in moved:
            raise ValueError(f"{where}.{key} has moved: {moved[key]}")
    if unknown:
        raise ValueError(
            f"unknown key(s) {', '.join(unknown)} in [{where}]; valid keys: "
            f"{', '.join(sorted(fields))}"
        )
    kwargs = {}
    for k, v in table.items():
        tp = hints[k]
        at = f"{where}.{k}"
        if is_settings(tp) and not isinstance(v, dict) and k in moved:
            # a flat key that is a sub-table's name now ([mpc] solver = "ipopt")
            raise ValueError(f"{at} = {v!r}: {at} is a table now; the value is {moved[k]}")
        kwargs[k] = from_table(tp, v, at) if is_settings(tp) else coerce(v, tp, at)
    return cls(**kwargs)


#: the shipped folder of each kind of file that can be named instead of given as a path
SHIPPED = {"scenario": "scenarios", "sweep": "sweeps"}


def shipped(what: str) -> dict:
    """The shipped ``what`` files ("scenario" or "sweep") by name: {name: path}, sorted."""
    from cobra_build import data_dir

    folder = data_dir(SHIPPED[what])
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def resolve_path(path, what: str):
    """``path`` as given when it names a file; else, when it is a bare name of a shipped
    ``what`` (``paper_impulse``, or ``paper_impulse.toml``), that file: the shipped scenarios
    and sweeps are reachable by name from any folder."""
    from pathlib import Path

    path = Path(path)
    if what in SHIPPED and not path.exists() and len(path.parts) == 1:
        found = shipped(what).get(path.stem if path.suffix == ".toml" else path.name)
        if found is not None:
            return found
    return path


def read_toml(path, what: str) -> dict:
    """Parse the TOML file ``path`` (or the shipped ``what`` of that name, ``resolve_path``);
    a ValueError names the ``what`` file and the problem."""
    import tomllib

    path = resolve_path(path, what)
    try:
        text = path.read_text()
    except OSError as exc:
        known = f" (shipped: {', '.join(shipped(what))})" if what in SHIPPED else ""
        raise ValueError(f"cannot read {what} {path}: {exc.strerror or exc}{known}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: malformed TOML: {exc}") from None
    data.setdefault("name", path.stem)
    return data


def to_table(obj) -> dict:
    """The dataclass ``obj`` as a table of its init fields (sub-tables nested; a field left
    unset stays None, which a TOML writer leaves out)."""
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if not f.init:
            continue
        if dataclasses.is_dataclass(value):
            value = to_table(value)
        elif isinstance(value, dict):
            value = dict(value)
        out[f.name] = value
    return out


def dotted_fields(cls, prefix: str = "") -> list[str]:
    """Every leaf field of the settings dataclass ``cls``, dotted through its sub-tables
    (``cost.w_db``)."""
    hints, _ = _schema(cls)
    names = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if is_settings(hints[f.name]):
            names += dotted_fields(hints[f.name], f"{prefix}{f.name}.")
        else:
            names.append(f"{prefix}{f.name}")
    return names


def sub_tables(cls, name: str):
    """(dotted table name, class) of the settings dataclass ``cls`` (named ``name``) and of each
    of its sub-tables, depth first: ("mpc", MPCSettings), ("mpc.model", ModelSettings), ..."""
    yield name, cls
    hints, _ = _schema(cls)
    for f in dataclasses.fields(cls):
        if f.init and is_settings(hints[f.name]):
            yield from sub_tables(hints[f.name], f"{name}.{f.name}")


def updated(obj, updates: dict, where: str = ""):
    """A copy of the settings dataclass ``obj`` with the dotted fields of ``updates`` replaced
    (``{"cost.w_db": 1e-3, "solver.name": "ipopt"}``; None unsets a field), checked as a TOML
    table would be."""
    cls = type(obj)
    valid = set(dotted_fields(cls))
    data = to_table(obj)
    for key, value in updates.items():
        if key not in valid:
            raise ValueError(
                f"unknown field {where + key!r}; valid fields: {', '.join(sorted(valid))}"
            )
        set_dotted(data, key, value)
    return from_table(cls, data, where.rstrip(".") or cls.__name__)


def set_dotted(table: dict, key: str, value) -> None:
    """``table``'s entry at the dotted ``key`` (``cost.w_db``) set to ``value``, its
    sub-tables created where missing."""
    *tables, leaf = key.split(".")
    node = table
    for t in tables:
        node = node.setdefault(t, {})
    node[leaf] = value


@functools.lru_cache(maxsize=None)
def field_docs(cls) -> dict:
    """{field: docstring} of the settings dataclass ``cls``: the string literal under each
    field in its source (as do-mpc documents its settings)."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, body[1:]):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs
