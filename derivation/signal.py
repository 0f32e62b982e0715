"""The shape input b(t) of the scenarios, as SymPy expressions (exact b, ḃ, b̈).

b(t) = b₀ + impulse·4σ(1 − σ) + step·σ,  σ = 1 / (1 + exp(−sharpness·(t − t₀))).
``impulse`` is the paper's b′ (the peak rise above b₀), ``step`` the final rise of a step;
a constant input has both zero.  ``shape_signal()`` returns the symbols and the three
expressions.
"""

from __future__ import annotations

import sympy as sp

#: Order of the signal parameter vector (m, m, m, s, 1/s).
SIGNAL_NAMES = ("b0", "impulse_amplitude", "step_amplitude", "t0", "sharpness")


def shape_signal():
    """Return (t, params, [b, ḃ, b̈]) with params ordered as SIGNAL_NAMES."""
    t = sp.symbols("t", real=True)
    b0, imp, step, t0, k = sp.symbols("b0 impulse_amplitude step_amplitude t0 sharpness", real=True)
    sigma = 1 / (1 + sp.exp(-k * (t - t0)))
    b = b0 + imp * 4 * sigma * (1 - sigma) + step * sigma
    return t, sp.Matrix([b0, imp, step, t0, k]), [b, b.diff(t), b.diff(t, 2)]
