"""The layers (issue 13): the runtime never loads SymPy or the derivation, and the core of
cobra_casadi never imports the discrete ring (cobra_sim), which builds on it."""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest
from paper import short_pair

from cobra_build import REPO

#: cobra_casadi's core: what cobra_sim imports; none of it may import cobra_sim back
CORE = (
    "model",
    "scenario",
    "trajectory",
    "geometry",
    "settings",
    "discrete_settings",
    "output",
    "simulate",
)


def imports_of(path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_no_runtime_module_imports_sympy_or_the_derivation():
    runtime = [
        *(REPO / "cobra_casadi").rglob("*.py"),
        *(REPO / "sim").glob("*.py"),
        *(REPO / "cobra_build").glob("*.py"),
    ]
    for path in runtime:
        bad = {m for m in imports_of(path) if m.split(".")[0] in ("sympy", "cobra_derivation")}
        assert not bad, f"{path.relative_to(REPO)} imports {bad}"


def test_the_derivation_imports_no_runtime_and_the_core_no_ring():
    for path in (REPO / "derivation").glob("*.py"):
        bad = {m for m in imports_of(path) if m.split(".")[0] in ("cobra_casadi", "cobra_sim")}
        assert not bad, f"{path.relative_to(REPO)} imports {bad}"
    for name in CORE:
        path = REPO / "cobra_casadi" / f"{name}.py"
        assert "cobra_sim" not in {m.split(".")[0] for m in imports_of(path)}, path


@pytest.mark.slow
def test_a_simulate_a_closed_loop_and_a_validate_run_load_no_sympy(tmp_path):
    pair = short_pair(tmp_path, duration=0.3, t0=0.15, elements=None)
    code = f"""
import sys
from cobra_casadi import Scenario, simulate
from cobra_casadi.cli import main
from cobra_casadi.control import MPCSettings
from cobra_casadi.experiments import run_closed_loop
sc = Scenario.from_toml({pair[1]!r})
simulate(sc)
settings = MPCSettings().updated({{"solver.compile": False, "horizon": 20}})
run_closed_loop(sc, "hold", settings=settings, duration=0.2, progress=False)
out = {str(tmp_path / "v")!r}
main(["validate", {pair[0]!r}, {pair[1]!r}, "--engine", "twin", "--out", out, "--quiet"])
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("sympy", "cobra_derivation"))
print("LOADED", loaded)
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=600
    )
    assert "LOADED []" in out.stdout, out.stdout + out.stderr


#: the packages whose modules may not import each other in a circle (issue 37), and their roots
PACKAGES = {
    "cobra_casadi": REPO / "cobra_casadi",
    "cobra_sim": REPO / "sim",
    "cobra_build": REPO / "cobra_build",
    "cobra_derivation": REPO / "derivation",
}
#: import cycles allowed (issue 37: none; the last, control/'s fitted ring model identifying
#: itself through the controller, went with the identification to its own package)
KNOWN_CYCLES: list[list[str]] = []


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules it imports (at module level or inside functions), for PACKAGES."""
    modules = {}
    for package, root in PACKAGES.items():
        for path in root.rglob("*.py"):
            parts = [package, *path.relative_to(root).with_suffix("").parts]
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path

    def known(name):
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name

    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps |= {known(a.name) for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
                    here = here[: len(here) - node.level + 1]
                    base = ".".join([*here, *([node.module] if node.module else [])])
                for a in node.names:  # `from . import x` imports the module x
                    deps.add(
                        known(f"{base}.{a.name}") if f"{base}.{a.name}" in modules else known(base)
                    )
        graph[name] = {d for d in deps if d and d != name}
    return graph


def cycles(graph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, found = {}, {}, [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def test_no_import_cycle():
    graph = import_graph()
    assert "cobra_derivation.sx" in graph["cobra_derivation.discrete"]  # the graph sees imports
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles(graph) == KNOWN_CYCLES
    # the controller imports neither the identification nor the experiment harness (issue 37)
    control = [m for m in graph if m.startswith("cobra_casadi.control")]
    rooms = ("cobra_casadi.identification", "cobra_casadi.experiments")
    assert len(control) > 10 and all(r in {d for m in graph for d in graph[m]} for r in rooms)
    assert not [(m, d) for m in control for d in graph[m] if d.startswith(rooms)]
