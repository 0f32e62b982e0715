"""The documentation's Python: every ```python block of the README and of docs/guide/ runs, from
the repository root, in a fresh interpreter, and prints what it says it prints."""

import re
import subprocess
import sys

import pytest

from cobra_build import REPO

PAGES = ["README.md", *sorted(str(p.relative_to(REPO)) for p in (REPO / "docs/guide").glob("*.md"))]


def _blocks():
    for page in PAGES:
        text = (REPO / page).read_text()
        for i, block in enumerate(re.findall(r"```python\n(.*?)```", text, re.S)):
            yield pytest.param(block, id=f"{page}#{i}")


def test_the_pages_have_python_to_run():
    assert len(list(_blocks())) >= 3


@pytest.mark.slow
@pytest.mark.parametrize("code", list(_blocks()))
def test_a_documented_python_block_runs(code):
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=900
    )
    assert out.returncode == 0, out.stderr[-3000:]
    if 'print(f"heading' in code:  # the steering quickstart: the step reached
        heading = float(re.search(r"heading (-?[\d.]+) deg", out.stdout).group(1))
        assert abs(heading + 10.0) < 1.0, out.stdout


def test_the_pages_links_resolve():
    """Every relative link of the README and the guides names a file of the repository."""
    missing = []
    for page in PAGES:
        folder = (REPO / page).parent
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", (REPO / page).read_text()):
            if "://" not in target and not (folder / target).exists():
                missing.append(f"{page}: {target}")
    assert not missing, missing
