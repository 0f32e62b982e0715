"""Light-weight build facts shared by `make derive` and the runtime loader (no SymPy import).

source_hash() is what generated/manifest.json records: a sha256 of this package's sources and
SETTINGS.  The runtime refuses a generated/ folder whose manifest names another hash.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Iterations of the arithmetic–geometric mean in P(a, b); six reach machine precision for
#: b/a (or a/b) down to 1e-3.  Newton steps on u = a² for a = A(b): four reach machine
#: precision on the supported band (tests/test_posture.py).
SETTINGS = {"agm_iterations": 6, "newton_steps": 4, "coarse_agm_iterations": 4}
LIBRARY_STEM = "cobra_model"
#: The supported band of b as fractions of P/4: the ellipse degenerates at both ends.
FEASIBLE_FRACTION = (0.01, 0.99)


def source_hash() -> str:
    h = hashlib.sha256()
    for path in sorted(HERE.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(json.dumps(SETTINGS, sort_keys=True).encode())
    return h.hexdigest()


def library_name(c_hash: str) -> str:
    """File name of the compiled library for a C source of sha256 ``c_hash``."""
    return f"lib{LIBRARY_STEM}_{c_hash[:12]}.so"
