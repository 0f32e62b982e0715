"""Small helpers for settings dataclasses read from TOML tables.

``read_toml(path, what)`` parses a TOML file with errors that name it; ``resolve_path`` and
``shipped`` find the shipped scenarios and sweeps by name.
``from_table(cls, table, where)`` builds a dataclass from a dict, rejecting unknown keys (the
message lists the valid ones), wrong types and non-finite numbers.  Every settings table of a
scenario ([ring], [run], [discrete], [mpc], ...) goes through it.  ``coerce(value, tp, where)``
is its check of one value; ``to_table(obj)`` is the way back, for writing TOML.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def coerce(value, tp, where: str):
    """Check ``value`` against the annotation ``tp`` (float, int, str, bool, or Optional[...])."""
    origin = typing.get_origin(tp)
    if origin is typing.Union or str(origin) == "types.UnionType":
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
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where} = {value!r} must be an integer")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where} = {value!r} must be true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"{where} = {value!r} must be a string")
        return value
    return value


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
    if unknown:
        raise ValueError(
            f"unknown key(s) {', '.join(unknown)} in [{where}]; valid keys: "
            f"{', '.join(sorted(fields))}"
        )
    kwargs = {k: coerce(v, hints[k], f"{where}.{k}") for k, v in table.items()}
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
    """The dataclass ``obj`` as a TOML-ready table of its init fields."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}
