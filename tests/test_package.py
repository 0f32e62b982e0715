"""The package as a user installs it (issue 38): the wheel carries what the runtime needs, and
`cobra` runs from any folder, outside the checkout, on the shipped scenarios by name."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cobra_build import REPO, generated_dir, package_version
from cobra_casadi import Scenario, simulate
from cobra_casadi.cli import main

#: what the runtime reads from the package's data (cobra_casadi/_data/...)
SHIPPED = (
    "cobra_casadi/_data/generated/manifest.json",
    "cobra_casadi/_data/generated/functions.json",
    "cobra_casadi/_data/generated/ring_patch.json",
    "cobra_casadi/_data/generated/cobra_model.c",
    "cobra_casadi/_data/generated/cobra_twin.h",
    "cobra_casadi/_data/scenarios/paper_impulse.toml",
    "cobra_casadi/_data/sweeps/validity_b0_amplitude.toml",
    "cobra_casadi/validation/validation.toml",
)


def test_scenarios_lists_prints_and_copies_the_shipped_ones(tmp_path, capsys, monkeypatch):
    """`cobra scenarios` lists them; with a name it prints one, with --out it writes a copy (a new
    file only); a name works wherever a scenario or sweep path does, from any folder."""
    monkeypatch.chdir(tmp_path)
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "paper_impulse" in out and "paper_no_input" in out and "validity_b0_amplitude" in out
    assert main(["scenarios", "paper_impulse"]) == 0
    assert capsys.readouterr().out == (REPO / "scenarios" / "paper_impulse.toml").read_text()
    assert main(["scenarios", "paper_impulse", "--out", "mine.toml"]) == 0
    assert (tmp_path / "mine.toml").read_text() == (
        REPO / "scenarios" / "paper_impulse.toml"
    ).read_text()
    capsys.readouterr()
    assert main(["scenarios", "paper_impulse", "--out", "mine.toml"]) == 2  # never overwrites
    assert main(["scenarios", "paper"]) == 2
    err = capsys.readouterr().err
    assert "mine.toml exists" in err and "no shipped scenario 'paper'" in err and "circle" in err
    assert Scenario.from_toml("paper_no_input") == Scenario.from_toml(
        REPO / "scenarios" / "paper_no_input.toml"
    )
    assert main(["simulate", "paper_nope", "--out", "o"]) == 2
    assert "(shipped: circle, paper_impulse, paper_no_input)" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_version_is_reported(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == (
        f"cobra-casadi {package_version()}"
    )
    manifest = json.loads((generated_dir() / "manifest.json").read_text())
    assert manifest["package_version"] == package_version()
    assert main(["simulate", "circle", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["package_version"] == package_version()


def _files(folder: Path) -> list:
    """Every file under ``folder`` with its size and modification time, bytecode aside."""
    return sorted(
        (str(p.relative_to(folder)), p.stat().st_size, p.stat().st_mtime_ns)
        for p in folder.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )


def _run(cmd, cwd, env, timeout=600):
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, (cmd, r.stdout[-2000:], r.stderr[-2000:])
    return r


@pytest.mark.slow
@pytest.mark.compiler
def test_the_wheel_runs_outside_the_checkout(tmp_path):
    """`pip wheel .` and an install into a fresh virtual environment: from a folder outside the
    checkout, `cobra simulate` on a shipped scenario by name and on a copied file gives the
    checkout's trajectory to 1e-12, and `cobra validate --engine twin` holds the repository's
    thresholds (the test of validation.toml on the full-size pair, run from the wheel).
    The first use compiles the generated C into the user's cache with one line of progress
    (the model's library; the two large ones of the discrete ring, ~85 s of gcc, are the
    checkout's, copied in under the same C hash), and the installed package is never written
    to."""
    # from a copy of the work tree: setuptools builds in place, and a build/ left by an earlier
    # build would leak its files into the wheel
    src = tmp_path / "src"
    shutil.copytree(
        REPO,
        src,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "build", "out", "*.egg-info", "__pycache__", "*.so", ".lock"
        ),
    )
    wheels = tmp_path / "wheels"
    _run(
        [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w", str(wheels)],
        tmp_path,
        {k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    (wheel,) = wheels.glob("cobra_casadi-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert set(SHIPPED) <= names
    assert not any(n.endswith(".so") for n in names)  # built on first use, never shipped
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path, dict(os.environ))
    py = venv / "bin" / "python"
    site = Path(
        subprocess.check_output(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            text=True,
        ).strip()
    )
    # the dependencies as the checkout's environment installed them (a path, not a site folder:
    # its .pth files, the checkout's editable install among them, are not run)
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "--no-deps",
            "-q",
            str(wheel),
        ],
        tmp_path,
        dict(os.environ),
    )
    cache = tmp_path / "cache"
    manifest = json.loads((generated_dir() / "manifest.json").read_text())
    models = cache / "models" / manifest["c_sha256"][:16]
    models.mkdir(parents=True)
    for stem in ("cobra_discrete", "cobra_twin"):
        lib = manifest["libraries"][stem]["library"]
        (models / lib).write_bytes((generated_dir() / lib).read_bytes())
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "COBRA_"))}
    env["COBRA_CACHE_DIR"] = str(cache)
    user = tmp_path / "elsewhere"
    user.mkdir()
    installed = site / "cobra_casadi"
    before = _files(installed)
    cobra = [str(venv / "bin" / "cobra")]

    where = _run([str(py), "-c", "import cobra_casadi; print(cobra_casadi.__file__)"], user, env)
    assert where.stdout.strip().startswith(str(site))  # the wheel's, not the checkout's
    assert _run([*cobra, "--version"], user, env).stdout.strip() == (
        f"cobra-casadi {package_version()}"
    )
    first = _run([*cobra, "simulate", "paper_impulse", "--out", "by_name"], user, env)
    assert first.stderr.count("compiling the generated C into") == 1
    assert (models / manifest["libraries"]["cobra_model"]["library"]).exists()
    _run([*cobra, "scenarios", "paper_impulse", "--out", "mine.toml"], user, env)
    again = _run([*cobra, "simulate", "mine.toml", "--out", "by_file"], user, env)
    assert "compiling" not in again.stderr  # compiled once
    # the command's files are the checkout's, to the digit; the library's numbers to 1e-12
    checkout = tmp_path / "checkout"
    assert (
        main(["simulate", str(REPO / "scenarios" / "paper_impulse.toml"), "--out", str(checkout)])
        == 0
    )
    for folder in ("by_name", "by_file"):
        csv = (user / folder / "trajectory.csv").read_text()
        assert csv == (checkout / "trajectory.csv").read_text(), folder
        summary = json.loads((user / folder / "summary.json").read_text())
        assert summary["package_version"] == package_version()
    script = (
        "import numpy as np; from cobra_casadi import Scenario, simulate; "
        "c = simulate(Scenario.from_toml('paper_impulse')).columns; "
        "np.savez('api.npz', **{k: np.asarray(v, dtype=float) for k, v in c.items()})"
    )
    _run([str(py), "-c", script], user, env)
    got = np.load(user / "api.npz")
    ref = simulate(Scenario.from_toml(REPO / "scenarios" / "paper_impulse.toml")).columns
    assert set(got.files) == set(ref)
    for name in got.files:
        np.testing.assert_allclose(got[name], ref[name], rtol=0, atol=1e-12, err_msg=name)
    # `make validate`'s own thresholds (the shipped validation.toml) on the full-size paper
    # pair, on the twin alone (15 s; `.ci/run` runs the whole `make validate`, PyBullet
    # included): every threshold of the twin and of the cascade model holds, exit status 0
    _run([*cobra, "validate", "--engine", "twin", "--out", "validate", "--quiet"], user, env)
    data = json.loads((user / "validate" / "metrics.json").read_text())
    assert data["passed"] is True and data["engines"] == ["twin"]
    ran = [r["threshold"] for r in data["thresholds"] if not r.get("not_run")]
    assert len(ran) == 19 and "twin_heading_at_end_with_input" in ran
    assert {"patch_speed_with_input", "patch_heading_effect_sign"} <= set(ran)  # the patch model
    assert all(r["pass"] for r in data["thresholds"])
    assert data["package_version"] == package_version()
    assert _files(installed) == before  # nothing written into the installed package


def test_every_package_of_the_tree_is_in_the_wheel():
    """pyproject.toml lists the packages the wheel carries: every folder of the four with an
    __init__.py is among them (a new subpackage missing there breaks the wheel outside the
    checkout, as the slow test below would find in minutes)."""
    import tomllib

    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    roots = {
        name: REPO / folder for name, folder in config["package-dir"].items() if "." not in name
    }
    found = set()
    for name, root in roots.items():
        for init in root.rglob("__init__.py"):
            parts = init.parent.relative_to(root).parts
            if "__pycache__" not in parts:
                found.add(".".join((name, *parts)))
    assert {"cobra_casadi.experiments", "cobra_casadi.identification"} <= found
    assert found - listed == set()
