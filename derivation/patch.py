"""The ring's contact patch on the paper's contact law: the couple it adds to the torus.

Public entry points: ``couple_function()`` (the bed's rolling resistance, derivation/bed.py, and
the pivot friction, derivation/friction.py, made consistent with the torus's contact force),
``couple_pass_function()`` (one refining pass of that couple and its Jacobian, what the patch
prediction linearises at the fixed point) and ``build_functions(fn)`` (the pieces named for code
generation, with the ``_refine`` variants of COUPLE_PIECES); codegen composes the patch model's
ODE and outputs from them.

Quadrature, chosen for cost (the right-hand side calls it every step; docs/guide/model.md, "Cost"):
the bed's Gauss points are exact, the friction's follow the slip field, and the couple's second
pass starts from the first pass's sink and slip (REFINE_STEPS).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .bed import BED_INPUTS, RR_INPUTS, bed_function, rolling_resistance_function
from .friction import PIVOT_INPUTS, pivot_function


def build_functions(fn) -> dict:
    """{name: (Function, docstring)} through codegen's ``fn(name, inputs, outputs, doc)``."""
    bed = bed_function()
    ins = [ca.MX.sym(name) for name, _ in BED_INPUTS]
    out = bed(*ins)
    funcs = {
        "patch_bed": fn(
            "patch_bed",
            [(name, v, doc) for (name, doc), v in zip(BED_INPUTS, ins)],
            [
                ("sink", out[0], "delta, the lowest point's penetration (m)"),
                ("cop_offset", out[1], "e, the centre of pressure's offset ahead (m)"),
                ("load", out[2], "the integral of p at delta (N): W where it converged"),
            ],
            "The ring's patch on a Kelvin-Voigt bed: p = max(s(d, w)(k' d + c' u x/R), 0) with "
            "d = delta - x^2/(2R), x forward; delta solves the integral of p = W.",
        )
    }
    rr_outputs = [
        ("couple", "(-e g1) x W e_z about the contact, G components (N m)"),
        ("sink", "delta (m)"),
        ("cop_offset", "e ahead of the lowest point (m)"),
    ]
    pivot_outputs = [
        ("couple", "the friction's moment about the lowest point, G components (N m)"),
        ("slip", "the patch's translational slip [along g1, lateral] (m/s)"),
        ("force", "the friction it sums to [along g1, lateral] (N)"),
    ]
    rr_doc = (
        "Rolling resistance of the element lattice smeared at the contact: k' = k/ds, "
        "c' = c/ds with ds = 2 pi b/N, R = (a^2/b)/sin(theta), u = b dphi."
    )
    pivot_doc = (
        "Friction over the patch: the lattice's slip field plus one translational slip solved "
        "so that the law's friction sums to the demanded force; its moment is the pivot couple."
    )
    pieces = (
        (
            "patch_rolling_resistance",
            rolling_resistance_function(bed),
            RR_INPUTS,
            rr_outputs,
            rr_doc,
            ("sink_guess", "delta of the previous pass (m)"),
        ),
        (
            "patch_pivot",
            pivot_function(),
            PIVOT_INPUTS,
            pivot_outputs,
            pivot_doc,
            ("slip_guess", "slip of the previous pass [along g1, lateral] (m/s)"),
        ),
    )
    refined = {
        "patch_rolling_resistance": rolling_resistance_function(bed_function(refine=True)),
        "patch_pivot": pivot_function(refine=True),
    }
    for name, f, inputs, outputs, doc, guess in pieces:
        ins = [ca.MX.sym(n_, f.size_in(i)) for i, (n_, _) in enumerate(inputs)]
        out = f(*ins)
        funcs[name] = fn(
            name,
            [(n_, v, d) for (n_, d), v in zip(inputs, ins)],
            [(n_, v, d) for (n_, d), v in zip(outputs, out)],
            doc,
        )
        g = refined[name]
        g_ins = [ca.MX.sym(guess[0], g.size_in(0))] + [ca.MX.sym(n_) for n_, _ in inputs]
        out = g(*g_ins)
        funcs[name + "_refine"] = fn(
            name + "_refine",
            [(guess[0], g_ins[0], guess[1])]
            + [(n_, v, d) for (n_, d), v in zip(inputs, g_ins[1:])],
            [(n_, v, d) for (n_, d), v in zip(outputs, out)],
            doc + f" REFINE_STEPS Newton steps from {guess[0]}.",
        )
    return funcs


#: Columns of ``patch_outputs_*``: the cascade model's, then the patch's own.
PATCH_COLUMNS = (
    "sink",
    "cop_offset",
    "couple_tilt",
    "couple_pivot",
    "couple_rolling",
    "slip_1",
    "slip_lateral",
)
#: The discrete-ring settings vector the patch model reads (as the twin's ``discrete``).
DISCRETE_DOC = (
    "[elements N, sphere_radius (m), hub_mass (kg, unused), contact_stiffness (N/m), "
    "contact_damping (N s/m), transition_width (m), friction (1), critical_velocity (m/s)]"
)
#: Fixed-point passes couple -> contact force -> couple (the force is linear in the couple,
#: with a gain of order r_s/b): two give the heading of four to 1e-5° on six grounds.
COUPLE_PASSES = 2


#: The patch couple's terms; ``couple_function(terms=...)`` leaves some out for the ablation.
COUPLE_TERMS = ("rolling_resistance", "pivot")


#: The pieces ``couple_function`` composes (generated by ``build_functions``).
COUPLE_PIECES = (
    "patch_rolling_resistance",
    "patch_rolling_resistance_refine",
    "patch_pivot",
    "patch_pivot_refine",
)


def _couple_pass(torus_force, pieces, terms, x, y, ddb, a, da, params, disc, couple, sink, slip):
    """One pass couple -> contact force -> (sink, slip) -> couple; cold starts when ``sink`` and
    ``slip`` are None.  Returns (couple, sink, cop_offset, slip)."""
    th, psi = x[0], x[1]
    b, db = y[6], y[7]
    n, rs, k, c, w, mu, vc = disc[0], disc[1], disc[3], disc[4], disc[5], disc[6], disc[7]
    st, ct = ca.sin(th), ca.cos(th)
    cp_, sp_ = ca.cos(psi), ca.sin(psi)
    G = ca.vertcat(
        ca.horzcat(cp_, -sp_ * ct, sp_ * st),
        ca.horzcat(sp_, cp_ * ct, -cp_ * st),
        ca.horzcat(0, st, ct),
    )
    spacing = 2 * np.pi * b / n
    R = a * a / b / st
    force = torus_force(x, y, ddb, couple, params, rs)
    force_G = ca.mtimes(G.T, force)
    W = ca.fmax(force[2], 1e-9)
    rr_args = [W, a, b, th, x[5], n, k, c, w]
    if sink is None:
        rr, sink, offset = pieces["patch_rolling_resistance"](*rr_args)
    else:
        rr, sink, offset = pieces["patch_rolling_resistance_refine"](sink, *rr_args)
    pivot_args = [
        th,
        x[3],
        x[4],
        x[5],
        a,
        b,
        da,
        db,
        force_G[0],
        ca.dot(force_G, ca.vertcat(0, ct, -st)),
        sink,
        R,
        b * x[5],
        k / spacing,
        c / spacing,
        w,
        mu,
        vc,
    ]
    if slip is None:
        pv, slip, _ = pieces["patch_pivot"](*pivot_args)
    else:
        pv, slip, _ = pieces["patch_pivot_refine"](slip, *pivot_args)
    parts = [v for name, v in zip(COUPLE_TERMS, (rr, pv)) if name in terms]
    couple = sum(parts[1:], parts[0]) if parts else ca.MX.zeros(3)
    return couple, sink, offset, slip


def _symbols():
    return (
        *(ca.MX.sym(n, k) for n, k in (("x", 8), ("y", 8), ("params", 4), ("discrete", 8))),
        ca.MX.sym("ddb"),
        ca.MX.sym("a"),
        ca.MX.sym("da"),
    )


def couple_function(torus_force, pieces, terms=COUPLE_TERMS) -> ca.Function:
    """patch_couple(x, y, ddb, a, da, params, discrete) -> (couple, force, sink, cop_offset,
    slip): the patch couple about the torus's contact, consistent with its contact force.
    ``pieces`` maps COUPLE_PIECES to Functions; the first pass solves the sink and the slip
    from their cold starts, the later ones refine the previous pass's.  ``terms`` (a subset of
    COUPLE_TERMS) is what the couple sums; the generated model has both, the ablation
    (docs/results/patch-study/ablation_model.py) leaves them out one at a time."""
    unknown = set(terms) - set(COUPLE_TERMS)
    if unknown:
        raise ValueError(f"unknown couple terms {sorted(unknown)}; valid: {COUPLE_TERMS}")
    x, y, params, disc, ddb, a, da = _symbols()
    couple = ca.MX.zeros(3)
    sink = slip = None
    for _ in range(COUPLE_PASSES):
        couple, sink, offset, slip = _couple_pass(
            torus_force, pieces, terms, x, y, ddb, a, da, params, disc, couple, sink, slip
        )
    force = torus_force(x, y, ddb, couple, params, disc[1])
    return ca.Function(
        "patch_couple",
        [x, y, ddb, a, da, params, disc],
        [couple, force, sink, offset, slip],
        ["x", "y", "ddb", "a", "da", "params", "discrete"],
        ["couple", "force", "sink", "cop_offset", "slip"],
    )


#: The columns of patch_couple_pass's Jacobian: the state entries the couple reads (x's θ, ψ,
#: θ̇, ψ̇, φ̇), the posture state y, b̈, a, ȧ, and the couple the pass starts from.
PASS_JACOBIAN_COLUMNS = (
    ("theta", "psi", "dtheta", "dpsi", "dphi")
    + ("I1", "I2", "I3", "dI1", "dI2", "dI3", "b", "db")
    + ("ddb", "a", "da", "couple_tilt", "couple_pivot", "couple_rolling")
)


def couple_pass_function(torus_force, pieces):
    """(inputs, outputs) of patch_couple_pass: one refining pass P of the couple from (sink,
    slip, couple) and its Jacobian in PASS_JACOBIAN_COLUMNS.  At the couple's fixed point
    c* = P(ξ, c*) the implicit function theorem gives dc*/dξ = (I - P_c)^-1 P_ξ.  The sink and
    slip are Newton solves (REFINE_STEPS each), so P barely depends on where they start: leaving
    them out of the fixed point moves no entry of dc*/dξ by more than ~1e-4 of its column
    (tests/test_couple.py holds it to the exact Jacobian).  That is the patch prediction's
    linearisation (cobra_casadi/control/couple.py)."""
    x, y, params, disc, ddb, a, da = _symbols()
    sink, slip, couple = ca.MX.sym("sink"), ca.MX.sym("slip", 2), ca.MX.sym("couple", 3)
    nxt = _couple_pass(
        torus_force, pieces, COUPLE_TERMS, x, y, ddb, a, da, params, disc, couple, sink, slip
    )[0]
    mx_in = [x, y, ddb, a, da, params, disc, sink, slip, couple]
    f = ca.Function("pass", mx_in, [nxt]).expand()
    names = [v.name() for v in mx_in]
    sx_in = [ca.SX.sym(n_, v.sparsity()) for n_, v in zip(names, mx_in)]
    xs, ys, ddbs, as_, das, _, _, _, _, cs = sx_in
    wrt = ca.vertcat(xs[[0, 1, 3, 4, 5]], ys, ddbs, as_, das, cs)
    value = f(*sx_in)
    docs = (
        "x = [theta, psi, phi, dtheta, dpsi, dphi, pc_x, pc_y] (rad, rad/s, m)",
        "y = [I1, I2, I3, dI1, dI2, dI3, b, db] (kg m^2, kg m^2/s, m, m/s)",
        "d2b/dt2 (m/s^2)",
        "a (m), the semi-axis the posture gives",
        "da/dt (m/s)",
        "[mass (kg), perimeter (m), gravity (m/s^2), slope (rad)]",
        DISCRETE_DOC,
        "sink delta the pass starts from (m)",
        "slip the pass starts from [along g1, lateral] (m/s)",
        "couple the pass starts from [tilt, pivot, rolling] (N m)",
    )
    inputs = [(n_, v, d) for n_, v, d in zip(names, sx_in, docs)]
    outputs = [
        ("next_couple", value, "the couple after one pass (N m)"),
        (
            "jacobian",
            ca.jacobian(value, wrt),
            "d couple / d [" + ", ".join(PASS_JACOBIAN_COLUMNS) + "] (3 x "
            f"{len(PASS_JACOBIAN_COLUMNS)}, SI units)",
        ),
    ]
    return inputs, outputs
