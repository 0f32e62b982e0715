"""SymPy expressions as CasADi SX: the one bridge between the derivation and the generated code.

sx_of(exprs, symbols, values) -> [SX]   used by codegen and by the modules it composes (discrete,
patch), which therefore need not import codegen.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import sympy as sp

_CASADI_NS = {
    "sin": ca.sin,
    "cos": ca.cos,
    "tan": ca.tan,
    "exp": ca.exp,
    "sqrt": ca.sqrt,
    "log": ca.log,
    "Abs": ca.fabs,
    "pi": np.pi,
    "atan2": ca.atan2,
}


def sx_of(exprs, symbols, values):
    """Evaluate SymPy ``exprs`` (a flat list) as CasADi SX with ``symbols`` bound to ``values``."""
    f = sp.lambdify(list(symbols), list(exprs), modules=[_CASADI_NS], cse=True)
    return [ca.SX(v) if not isinstance(v, ca.SX) else v for v in f(*values)]
