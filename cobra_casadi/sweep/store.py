"""A sweep's output folder: sweep.json, one parquet file per finished chunk, the assembled table.

Public entry points
-------------------
schema(sweep), task(sweep, k, fingerprint)   the table's schema; chunk k as a worker's task.
check_out(out, sweep, fingerprint, resume)   the chunks DIR already holds (or None: a new DIR).
create_out(out, sweep, fingerprint), chunk_path(out, k), done_chunks(out, n), chunk_table(res,
schema)
assemble(out, sweep, schema)                 results.parquet and results.csv from the chunks.

Every file is written under a temporary name and renamed (output.write_atomic), so a killed
sweep loses only the chunks in flight.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..output import write_atomic
from .spec import Sweep, field_type
from .table import columns


def schema(sweep: Sweep):
    """The Arrow schema of a sweep's results: bookkeeping, swept fields, then the metrics."""
    import pyarrow as pa

    types = {
        "point": pa.int64(),
        "status": pa.string(),
        "reason": pa.string(),
        "steps": pa.int64(),
        "rhs_evaluations": pa.int64(),
        "ring_steps": pa.int64(),
        "heading_effect_sign_agree": pa.bool_(),
        "lateral_effect_sign_agree": pa.bool_(),
    }
    pytype = {float: pa.float64(), int: pa.int64(), str: pa.string(), bool: pa.bool_()}
    for f in sweep.fields:
        types[f] = pytype[field_type(sweep.base, f)]
    names = columns(sweep.fields, sweep.times, sweep.compare, sweep.prediction)
    return pa.schema([(c, types.get(c, pa.float64())) for c in names])


def task(sweep: Sweep, k: int, fingerprint: str) -> dict:
    """Everything a worker process needs to run chunk ``k``, as plain data that pickles."""
    from ..model import load_model

    return {
        "fingerprint": fingerprint,
        "model": load_model().manifest.get("c_sha256"),
        "base": sweep.base.to_dict(),
        "fields": list(sweep.fields),
        "times": list(sweep.times),
        "sweep_model": sweep.model,
        "compare": sweep.compare,
        "prediction": sweep.prediction,
        "tolerance_deg": sweep.tolerance_deg,
        "first": k * sweep.chunk_size,
        "points": sweep.chunk_points(k),
    }


def chunk_path(out: Path, k: int) -> Path:
    """Where chunk ``k`` of the sweep in ``out`` is stored."""
    return out / "chunks" / f"chunk-{k:06d}.parquet"


def done_chunks(out: Path, n_chunks: int) -> set:
    """The chunk indices below ``n_chunks`` already written to ``out``."""
    done = set()
    for p in (out / "chunks").glob("chunk-*.parquet"):
        k = int(p.stem.split("-")[1])
        if k < n_chunks:
            done.add(k)
    return done


def check_out(out: Path, sweep: Sweep, fingerprint: str, resume: bool) -> set | None:
    """Check DIR; return the chunks already done, or None if DIR holds no sweep yet."""
    manifest = out / "sweep.json"
    if manifest.exists():
        old = json.loads(manifest.read_text())
        n_old = len(done_chunks(out, old.get("chunks", 0)))
        if not resume:
            raise ValueError(
                f"{out} already holds sweep {old.get('name')!r} ({n_old} of {old.get('chunks')} "
                "chunks done); pass --resume to continue it, or choose another --out"
            )
        if old.get("fingerprint") != fingerprint:
            why = (
                "the generated model changed since"
                if old.get("spec") == sweep.spec()
                else "the sweep file (base, fields, values, times or chunk_size) differs from"
            )
            raise ValueError(
                f"cannot --resume into {out}: {why} the run that wrote it; choose another --out"
            )
        for stale in (out / "chunks").glob(".*.tmp-*"):
            stale.unlink()
        return done_chunks(out, sweep.n_chunks)
    return None


def create_out(out: Path, sweep: Sweep, fingerprint: str) -> None:
    """DIR/chunks and DIR/sweep.json, which records what is being run (for --resume)."""
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    spec = {
        "name": sweep.name,
        "fingerprint": fingerprint,
        "points": sweep.n_points,
        "chunks": sweep.n_chunks,
        "chunk_size": sweep.chunk_size,
        "fields": list(sweep.fields),
        "spec": sweep.spec(),
    }
    write_atomic(out / "sweep.json", lambda p: p.write_text(json.dumps(spec, indent=2) + "\n"))


def chunk_table(res: dict, schema):
    """The worker's result columns ``res`` as an Arrow table of ``schema``."""
    import pyarrow as pa

    return pa.Table.from_pydict({f.name: res[f.name] for f in schema}, schema=schema)


def assemble(out: Path, sweep: Sweep, schema):
    """Join the chunks in order into results.parquet and results.csv (written atomically);
    raise RuntimeError if a point is missing or out of order."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    parts = [pq.read_table(chunk_path(out, k), schema=schema) for k in range(sweep.n_chunks)]
    table = pa.concat_tables(parts)
    if table.num_rows != sweep.n_points or table.column("point").to_pylist() != list(
        range(sweep.n_points)
    ):
        raise RuntimeError(f"{out}/chunks holds {table.num_rows} rows for {sweep.n_points} points")
    write_atomic(out / "results.parquet", lambda p: pq.write_table(table, p))
    write_atomic(out / "results.csv", lambda p: pacsv.write_csv(table, p))
    return table
