"""Writing results: atomic output folders, trajectory.csv and summary.json.

Public entry points: atomic_output(out_dir), write_atomic(path, write), write_csv(path, columns,
order), write_json(path, obj), write_summary(path, summary), read_csv(path).
Everything a command writes goes to a temporary folder beside ``out_dir`` first and is moved
into place only when the whole command succeeded, so a failed run leaves no partial files.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def atomic_output(out_dir):
    """Yield a temporary folder; on success move its contents into ``out_dir``."""
    out_dir = Path(out_dir)
    parent = out_dir.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=parent))
    try:
        yield tmp
        out_dir.mkdir(parents=True, exist_ok=True)
        for item in sorted(tmp.rglob("*")):
            target = out_dir / item.relative_to(tmp)
            if item.is_dir():
                target.mkdir(parents=True, exist_ok=True)
            else:
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(item, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_summary(path, summary: dict) -> None:
    """summary.json: ``summary`` with the package's version first (which code made it)."""
    from cobra_build import package_version

    write_json(path, {"package_version": package_version(), **summary})


def write_atomic(path: Path, write) -> None:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it into place: a reader
    sees the old file or the whole new one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_csv(path, columns: dict, order) -> None:
    """Write named arrays as CSV with a header; columns in ``order`` first, then the rest."""
    names = [n for n in order if n in columns] + [n for n in columns if n not in order]
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g")


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON, NaN and infinities as null, NumPy values as Python ones."""
    Path(path).write_text(json.dumps(_clean(obj), indent=2) + "\n")


def read_csv(path) -> dict:
    """Read a CSV written by write_csv back into named arrays."""
    with open(path) as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}
