import numpy as np
import pytest
from paper import SCENARIO

from cobra_casadi.model import load_model


@pytest.fixture(scope="session")
def model():
    return load_model()


@pytest.fixture(scope="module")
def scenario():
    """The paper's no-input scenario (the controller's tests; modules may define their own)."""
    from cobra_casadi.scenario import Scenario

    return Scenario.from_toml(SCENARIO)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session", autouse=True)
def compile_cache(tmp_path_factory):
    """The controller's compiled libraries go to this run's temporary folder, not the user's
    ~/.cache: shared by the xdist workers of one run (their base folders' parent), so each
    library is compiled once per run, and a stale library from another checkout is never
    loaded."""
    import os

    base = tmp_path_factory.getbasetemp()
    folder = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "cobra-cache"
    folder.mkdir(exist_ok=True)
    old = os.environ.get("COBRA_CACHE_DIR")
    os.environ["COBRA_CACHE_DIR"] = str(folder)
    yield folder
    if old is None:
        del os.environ["COBRA_CACHE_DIR"]
    else:
        os.environ["COBRA_CACHE_DIR"] = old


@pytest.fixture(autouse=True)
def _pybullet_is_marked(request, monkeypatch):
    """A test that builds a PyBullet ring in this process carries ``@pytest.mark.pybullet``, so
    that ``-m "not pybullet"`` leaves out exactly the tests that need it; one that builds a ring
    without the marker fails here.  (Rings built in worker processes, by ``cobra validate`` or a
    sweep, are marked by hand.)"""
    from cobra_sim import ring

    built = []
    original = ring.DiscreteRing.__init__

    def init(self, *args, **kwargs):
        built.append(True)
        original(self, *args, **kwargs)

    monkeypatch.setattr(ring.DiscreteRing, "__init__", init)
    yield
    if built and request.node.get_closest_marker("pybullet") is None:
        pytest.fail("built a PyBullet ring (cobra_sim.ring.DiscreteRing): mark it pybullet")


@pytest.fixture(autouse=True)
def _compiler_is_marked(request, monkeypatch):
    """A test that asks for C to be compiled in this process (the controller's QP data and
    safety filter, ``compile_function``; generated/'s libraries, ``compile_libraries``) carries
    ``@pytest.mark.compiler``, even when the library comes from the cache, so that
    ``-m "not compiler"`` runs on a machine without gcc; one that compiles unmarked fails here.
    (Compilation in worker processes, by ``cobra mpc`` or ``cobra demo``, is marked by hand.)"""
    import cobra_derivation.emit as emit
    from cobra_casadi.control import compile as compile_mod
    from cobra_casadi.control import safety, solvers

    asked = []

    def counted(original):
        def wrapper(*args, **kwargs):
            asked.append(original.__name__)
            return original(*args, **kwargs)

        return wrapper

    for module, name in (
        (compile_mod, "compile_function"),
        (solvers, "compile_function"),
        (safety, "compile_function"),
        (emit, "compile_libraries"),
    ):
        monkeypatch.setattr(module, name, counted(getattr(module, name)))
    yield
    if asked and request.node.get_closest_marker("compiler") is None:
        pytest.fail(f"compiled C ({asked[0]}): mark it compiler")
