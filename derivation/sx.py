"""SymPy expressions as CasADi SX: the one bridge between the derivation and the generated code.

sx_of(exprs, symbols, values) -> [SX]   used by codegen and by the modules it composes (discrete,
patch, torus_functions), which therefore need not import codegen.
named_function(name, inputs, outputs, doc) -> (Function, docstring)   a named Function whose
    docstring lists its arguments in order, with units; PARAMS_DOC, STATE_DOC, POSTURE_Y_DOC
    are the shared argument descriptions.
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


def named_function(name, inputs, outputs, doc):
    """A named Function from [(name, SX, doc)] lists; the docstring lists order and units."""
    # Common subexpressions are merged jointly across outputs: SX does not do it by itself,
    # and the composites repeat the perimeter's AGM several times.
    outs = ca.cse([v for _, v, _ in outputs])
    f = ca.Function(
        name, [v for _, v, _ in inputs], outs, [n for n, _, _ in inputs], [n for n, _, _ in outputs]
    )
    lines = [doc.strip(), "", "Inputs:"]
    lines += [f"  {i}. {n} [{v.size1()}x{v.size2()}]: {d}" for i, (n, v, d) in enumerate(inputs)]
    lines += ["Outputs:"]
    lines += [f"  {i}. {n} [{v.size1()}x{v.size2()}]: {d}" for i, (n, v, d) in enumerate(outputs)]
    return f, "\n".join(lines)


PARAMS_DOC = "[mass (kg), perimeter (m), gravity (m/s^2), slope (rad)]"
STATE_DOC = (
    "x = [theta (rad, pi/2 upright), psi (rad), phi (rad), dtheta, dpsi, dphi (rad/s), "
    "pc_x, pc_y (m, contact point in the plane frame)]"
)
POSTURE_Y_DOC = "y = [I1, I2, I3 (kg m^2), dI1, dI2, dI3 (kg m^2/s), b (m), db (m/s)]"
