"""Code generation: the committed generated/ is current, stale builds are refused, fallback
works."""

import json
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest

import cobra_casadi.model as model_mod
from cobra_build import LIBRARY_STEMS, REPO, source_hash
from cobra_casadi.model import ModelOutOfDate, load_model
from cobra_derivation import emit

GEN = REPO / "generated"


def test_committed_generated_code_is_up_to_date(tmp_path):
    manifest = emit.write_sources(tmp_path)
    committed = json.loads((GEN / "manifest.json").read_text())
    assert committed["source_hash"] == source_hash() == manifest["source_hash"]
    for stem in LIBRARY_STEMS:
        assert (tmp_path / f"{stem}.c").read_text() == (GEN / f"{stem}.c").read_text()
    assert (
        committed["c_sha256"] == manifest["c_sha256"]
        and committed["libraries"] == manifest["libraries"]
    )
    assert (tmp_path / "functions.json").read_text() == (GEN / "functions.json").read_text()


def test_every_function_has_named_io_and_a_docstring(model):
    for name in model.names:
        f = model.function(name)
        doc = model.doc(name)
        assert "Inputs:" in doc and "Outputs:" in doc
        for i in range(f.n_in()):
            assert f.name_in(i) in doc
        for i in range(f.n_out()):
            assert f.name_out(i) in doc
    assert model.compiled, "the test machine has a C compiler: the compiled library must be in use"


def copy_generated(tmp_path, libraries=()):
    """generated/ without its compiled libraries, but for the stems in ``libraries``."""
    dst = tmp_path / "generated"
    dst.mkdir()
    manifest = json.loads((GEN / "manifest.json").read_text())
    names = ["manifest.json", "functions.json"]
    for stem, lib in manifest["libraries"].items():
        names += [lib["c_source"], f"{stem}.h"] + ([lib["library"]] if stem in libraries else [])
    for name in names:
        shutil.copy(GEN / name, dst / name)
    return dst


def test_a_stale_manifest_is_refused_with_the_command_to_run(tmp_path):
    dst = copy_generated(tmp_path)
    m = json.loads((dst / "manifest.json").read_text())
    m["source_hash"] = "0" * 64
    (dst / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ModelOutOfDate, match="make derive"):
        load_model(dst)
    (dst / "manifest.json").unlink()
    with pytest.raises(ModelOutOfDate, match="make derive"):
        load_model(dst)


def test_edited_c_source_is_refused(tmp_path):
    dst = copy_generated(tmp_path)
    with open(dst / "cobra_model.c", "a") as fh:
        fh.write("\n/* edited */\n")
    with pytest.raises(ModelOutOfDate, match="differs from its manifest"):
        load_model(dst)


def test_missing_library_is_compiled_from_the_committed_c(tmp_path):
    """The cascade model's library is missing (the discrete ring's two are there: compiling them
    takes minutes, and it is the same path)."""
    dst = copy_generated(tmp_path, libraries=("cobra_discrete", "cobra_twin"))
    m = load_model(dst)
    assert m.compiled and all(p.exists() and p.parent == dst for p in m.libraries.values())
    ref = load_model()
    args = ([1.5, 3.0, 0.1, 0.2, 0.5, 6.0, 0, 0], [0.2, 0.1], [6, 1.6, 9.81, 0.26])
    np.testing.assert_array_equal(
        np.array(m.function("cascade_rhs_arc")(*args)),
        np.array(ref.function("cascade_rhs_arc")(*args)),
    )


def test_without_a_compiler_it_falls_back_to_sx_with_one_warning(tmp_path, monkeypatch):
    dst = copy_generated(tmp_path, libraries=("cobra_discrete", "cobra_twin"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setattr(model_mod, "_WARNED", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = load_model(dst)
        load_model(dst)
    msgs = [w for w in caught if "serialized SX" in str(w.message)]
    assert len(msgs) == 1
    assert not m.compiled
    ref = load_model()
    args = ([1.5, 3.0, 0.1, 0.2, 0.5, 6.0, 0, 0], [0.2, 0.1], [6, 1.6, 9.81, 0.26])
    np.testing.assert_allclose(
        np.array(m.function("cascade_rhs_arc")(*args)),
        np.array(ref.function("cascade_rhs_arc")(*args)),
        rtol=1e-13,
    )


def test_derive_is_a_no_op_when_nothing_changed():
    out = subprocess.run(
        [sys.executable, "-m", "cobra_derivation"], capture_output=True, text=True, cwd=REPO
    )
    assert out.returncode == 0 and "up to date" in out.stdout


@pytest.mark.slow
def test_two_concurrent_builds_leave_a_consistent_folder(tmp_path):
    """Both rebuild everything (--force) at once; the libraries built from the same C are reused
    by hash (their names carry it), so the two derivations race on the renames, not on gcc."""
    dst = tmp_path / "gen"
    dst.mkdir()
    for lib in json.loads((GEN / "manifest.json").read_text())["libraries"].values():
        shutil.copy(GEN / lib["library"], dst / lib["library"])
    cmd = [sys.executable, "-m", "cobra_derivation", "--out", str(dst), "--force"]
    procs = [
        subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for _ in range(2)
    ]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err.decode()
    names = sorted(p.name for p in dst.iterdir())
    assert not [n for n in names if n.startswith(".build-")]
    assert len([n for n in names if n.endswith(".so")]) == len(
        LIBRARY_STEMS
    )  # one per library: the second build reused them
    m = load_model(dst)
    assert m.compiled
    for stem in LIBRARY_STEMS:
        assert (dst / f"{stem}.c").read_text() == (GEN / f"{stem}.c").read_text()
