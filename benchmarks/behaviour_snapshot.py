"""Record the deterministic results a refactor must keep (issue 13), or compare with a record.

    python -m benchmarks.behaviour_snapshot record DIR     # before
    python -m benchmarks.behaviour_snapshot compare DIR    # after: prints the largest difference

Cascade simulations (paper pair, circle), the cascade closed loops (hold, step:+10, step:-10,
default settings, 6 s), a closed loop on the twin (1 s), the twin and a short PyBullet run, a
sweep (local executor) and the metrics of `cobra validate` on a short pair. Solve times and
wall-clock statistics are not deterministic and are left out.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from cobra_build import REPO

SKIP = (
    "solve_ms",
    "prepare_ms",
    "wall",
    "time_s",
    "elapsed",
    "per_sim",
    "runs_per_minute",
    "median",
    "p99",
    "max_ms",
    "mean_ms",
)


def _numeric(d, prefix="") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if any(s in key for s in SKIP):
            continue
        if isinstance(v, dict):
            out.update(_numeric(v, key + "."))
        elif isinstance(v, (bool, np.bool_)):
            out[key] = float(v)
        elif isinstance(v, (int, float, np.floating, np.integer)):
            out[key] = float(v)
        elif isinstance(v, np.ndarray) and v.dtype.kind in "fiub":
            out[key] = v.astype(float)
    return out


def snapshot() -> dict:
    from cobra_casadi import Scenario, simulate
    from cobra_casadi.cli import main as cli_main
    from cobra_sim.run import simulate_discrete

    out = {}
    scen = {
        n: Scenario.from_toml(REPO / "scenarios" / f"{n}.toml")
        for n in ("paper_impulse", "paper_no_input", "circle")
    }
    for name, sc in scen.items():
        out.update(_numeric(simulate(sc).columns, f"simulate.{name}."))
    twin = scen["paper_impulse"].with_updates({"discrete.engine": "twin"})
    out.update(_numeric(simulate_discrete(twin, progress=False).columns, "twin."))
    short = scen["paper_impulse"].with_updates({"run.duration": 0.1})
    out.update(_numeric(simulate_discrete(short, progress=False).columns, "pybullet."))
    try:
        from cobra_casadi.experiments import run_closed_loop
    except ImportError:  # before issue 37's rooms
        from cobra_casadi.control import run_closed_loop
    base = scen["paper_no_input"]
    for ref in ("hold", "step:+10", "step:-10"):
        res = run_closed_loop(base, ref, plant="cascade", duration=6.0, progress=False)
        out.update(_numeric(res.columns, f"mpc.{ref}.columns."))
        out.update(_numeric(res.steps, f"mpc.{ref}.steps."))
        out.update(_numeric(res.summary, f"mpc.{ref}.summary."))
    res = run_closed_loop(
        base.with_updates({"discrete.engine": "twin"}),
        "hold",
        plant="discrete",
        duration=1.0,
        progress=False,
    )
    out.update(_numeric(res.columns, "mpc.twin.columns."))
    with tempfile.TemporaryDirectory() as d:
        rc = cli_main(
            [
                "sweep",
                str(REPO / "sweeps" / "points.toml"),
                "--out",
                f"{d}/sweep",
                "--workers",
                "1",
                "--quiet",
            ]
        )
        assert rc == 0
        import pyarrow.parquet as pq

        table = pq.read_table(f"{d}/sweep/results.parquet").to_pydict()
        out.update(
            _numeric(
                {
                    k: np.array(v, dtype=float)
                    for k, v in table.items()
                    if all(isinstance(x, (int, float)) or x is None for x in v)
                },
                "sweep.",
            )
        )
        paths = []
        for name in ("paper_impulse", "paper_no_input"):
            text = (REPO / "scenarios" / f"{name}.toml").read_text()
            text = text.replace("duration = 4.0", "duration = 0.6").replace("t0 = 2.0", "t0 = 0.3")
            path = Path(d) / f"{name}.toml"
            path.write_text(text + "\n[discrete]\nelements = 26\n")
            paths.append(str(path))
        cli_main(["validate", *paths, "--out", f"{d}/validate", "--quiet"])
        metrics = json.loads(Path(f"{d}/validate/metrics.json").read_text())["metrics"]
        out.update(_numeric(metrics, "validate."))
    return out


def main(argv=None) -> int:
    argv = argv if argv is not None else sys.argv[1:]
    mode, folder = argv[0], Path(argv[1])
    snap = snapshot()
    if mode == "record":
        folder.mkdir(parents=True, exist_ok=True)
        np.savez(folder / "snapshot.npz", **{k: np.asarray(v) for k, v in snap.items()})
        print(f"recorded {len(snap)} quantities in {folder / 'snapshot.npz'}")
        return 0
    ref = np.load(folder / "snapshot.npz")
    worst, missing = (0.0, ""), sorted(set(ref.files) - set(snap))
    for k in ref.files:
        if k not in snap:
            continue
        a, b = np.asarray(ref[k], dtype=float), np.asarray(snap[k], dtype=float)
        if a.shape != b.shape:
            print(f"shape changed: {k} {a.shape} -> {b.shape}")
            worst = (np.inf, k)
            continue
        both_nan = np.isnan(a) & np.isnan(b)
        d = float(np.max(np.abs(np.where(both_nan, 0, a - b)), initial=0.0))
        if d > worst[0] or np.isnan(d):
            worst = (d, k)
    print(
        f"compared {len(ref.files) - len(missing)} quantities: largest difference {worst[0]:.3g} "
        f"({worst[1]}); missing now: {missing[:10]}"
    )
    return 0 if worst[0] <= 1e-12 and not missing else 1


if __name__ == "__main__":
    sys.exit(main())
