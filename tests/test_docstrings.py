"""Every module says what it holds: a module docstring that names each public function and
class the module defines, and a docstring on each of them (the reference a user reads with
``help()``, and what docs/ points to)."""

from __future__ import annotations

import ast

import pytest

from cobra_build import REPO

PACKAGES = ("cobra_casadi", "cobra_build", "derivation", "sim")


def modules():
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            if path.name != "__main__.py":
                yield path


def public_definitions(tree):
    return [
        node
        for node in tree.body
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_")
    ]


@pytest.mark.parametrize("path", list(modules()), ids=lambda p: str(p.relative_to(REPO)))
def test_module_documents_its_public_names(path):
    tree = ast.parse(path.read_text())
    doc = ast.get_docstring(tree)
    where = path.relative_to(REPO)
    assert doc, f"{where} has no module docstring"
    for node in public_definitions(tree):
        assert ast.get_docstring(node), f"{where}: {node.name} has no docstring"
        if path.name != "__init__.py":
            assert node.name in doc, f"{where}: the module docstring does not name {node.name}"


def test_the_scan_sees_the_packages():
    """The check above runs on the real tree (a wrong root would pass vacuously)."""
    paths = {str(p.relative_to(REPO)) for p in modules()}
    assert {"cobra_casadi/model.py", "cobra_casadi/control/ocp.py", "sim/twin.py"} <= paths
    assert len(paths) > 40
