"""SymPy expressions -> the named CasADi SX Functions of every model, with their docstrings.

Public entry points
-------------------
build_functions()   every model Function (casadi.Function, SX) with its docstring: the posture
                    subsystem, the tumbling and cascade models, the torus and patch models
                    (cobra_derivation.torus_functions), the discrete ring's contact law and twin
                    (cobra_derivation.discrete).  cobra_derivation.emit writes them to generated/.
sx_of(exprs, symbols, values)   SymPy expressions evaluated as CasADi SX (cobra_derivation.sx).

Canonical parameter vector of every Function that needs one:
``params = [mass (kg), perimeter (m), gravity (m/s²), slope (rad)]``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import sympy as sp

from cobra_build import MASS_MODELS, SETTINGS

from . import discrete, patch, posture, signal, tumbling
from .sx import PARAMS_DOC, POSTURE_Y_DOC, STATE_DOC, sx_of
from .sx import named_function as _fn
from .torus_functions import patch_model_functions, torus_functions

NEWTON_STEPS = SETTINGS["newton_steps"]
PARAM_NAMES = ("mass", "perimeter", "gravity", "slope")

#: Columns of ``cascade_outputs_*`` (SI units: rad, rad/s, m, m/s, N, J).
OUTPUT_COLUMNS = (
    "heading",
    "tilt",
    "spin_rate",
    "heading_rate",
    "tilt_rate",
    "com_x",
    "com_y",
    "com_z",
    "contact_x",
    "contact_y",
    "speed",
    "a",
    "b",
    "normal_force",
    "friction_x",
    "friction_y",
    "friction_ratio",
    "da",
    "db",
    "I1",
    "I2",
    "I3",
    "kinetic_energy",
    "potential_energy",
)


def build_functions():
    """Return {name: (casadi.Function, docstring)} for every model Function."""
    funcs = {}

    # --- perimeter and A(b) -------------------------------------------------------------
    a_sx, b_sx = ca.SX.sym("a"), ca.SX.sym("b")
    P_expr = posture.perimeter_expression()
    (P,) = sx_of([P_expr], [posture.a, posture.b], [a_sx, b_sx])
    P_a, P_b = ca.vertsplit(ca.jacobian(P, ca.vertcat(a_sx, b_sx)).T)  # one reverse sweep
    P_a_fwd = ca.jtimes(P, a_sx, ca.SX(1))  # forward mode: all a Newton step needs
    funcs["perimeter"] = _fn(
        "perimeter",
        [
            ("a", a_sx, "semi-axis along the line of nodes (m)"),
            ("b", b_sx, "semi-axis through the contact (m)"),
        ],
        [
            ("perimeter", P, "P(a, b) (m)"),
            ("dperimeter_da", P_a, "dP/da (1)"),
            ("dperimeter_db", P_b, "dP/db (1)"),
        ],
        "Perimeter of the ellipse, P = int_0^2pi sqrt(a^2 sin^2 s + b^2 cos^2 s) ds "
        "(Gauss-Kummer/AGM).",
    )
    perim = ca.Function("P", [a_sx, b_sx], [P, P_a, P_b])
    perim_a = ca.Function("P_a", [a_sx, b_sx], [P, P_a_fwd])

    P0 = ca.SX.sym("perimeter")
    # Initial guess: Ramanujan's first approximation P ~ pi (3(a+b) - sqrt((3a+b)(a+3b))),
    # solved for a (a quadratic); then safeguarded Newton on u = a^2, where P is nearly linear.
    p = P0 / np.pi
    qb = 8 * b_sx - 6 * p
    qc = 6 * b_sx**2 - 6 * p * b_sx + p**2
    a_guess = (-qb + ca.sqrt(ca.fmax(qb**2 - 24 * qc, 0))) / 12
    u = ca.fmax(a_guess, 1e-3 * b_sx) ** 2
    # Early steps only need a coarse perimeter (Newton corrects its own errors): the first
    # half use a shorter AGM, the last steps the full one.
    (P_coarse,) = sx_of(
        [posture.perimeter_expression(iterations=SETTINGS["coarse_agm_iterations"])],
        [posture.a, posture.b],
        [a_sx, b_sx],
    )
    perim_coarse = ca.Function("Pc", [a_sx, b_sx], [P_coarse, ca.jtimes(P_coarse, a_sx, ca.SX(1))])
    for step in range(NEWTON_STEPS):
        f_step = perim_coarse if step < NEWTON_STEPS // 2 else perim_a
        Pk, Pak = f_step(ca.sqrt(u), b_sx)
        u = ca.fmax(u - (Pk - P0) / (Pak / (2 * ca.sqrt(u))), u / 16)
    a_of_b = ca.sqrt(u)
    _, Pa_s, Pb_s = perim(a_of_b, b_sx)
    da_db = -Pb_s / Pa_s
    funcs["semi_axis_a"] = _fn(
        "semi_axis_a",
        [
            ("b", b_sx, "semi-axis through the contact (m)"),
            ("perimeter", P0, "fixed perimeter P0 (m)"),
        ],
        [
            ("a", a_of_b, "a = A(b) with P(A(b), b) = P0 (m)"),
            ("da_db", da_db, "A'(b) = -P_b/P_a (1)"),
        ],
        "Semi-axis a = A(b) of the fixed-perimeter ellipse (Newton on a^2 from Ramanujan's guess).",
    )
    semi_axis = ca.Function("A", [b_sx, P0], [a_of_b, da_db])

    # --- inertias ----------------------------------------------------------------------------
    m_sx, db_sx = ca.SX.sym("mass"), ca.SX.sym("db")
    Ps, Pas, Pbs = sp.symbols("P P_a P_b", positive=True)
    posture_fns = {}
    for model in MASS_MODELS:
        I_exprs = posture.inertia_expressions(model, Ps, Pas, Pbs)
        Pv, Pav, Pbv = perim(a_sx, b_sx)
        I_ab = ca.vertcat(
            *sx_of(
                I_exprs,
                [posture.a, posture.b, posture.mass, Ps, Pas, Pbs],
                [a_sx, b_sx, m_sx, Pv, Pav, Pbv],
            )
        )
        # Chain rule through a = A(b): dI/dt = (dI/da A'(b) + dI/db) db.
        a_val, dadb = semi_axis(b_sx, P0)
        # One forward sweep along the shape velocity (ȧ, ḃ) = (A'(b), 1)·ḃ.
        dadb_s = ca.SX.sym("dadb")
        dI_ab = ca.jtimes(I_ab, ca.vertcat(a_sx, b_sx), ca.vertcat(dadb_s, 1))
        I_b = ca.substitute(I_ab, a_sx, a_val)
        dI_b = ca.substitute(ca.substitute(dI_ab, dadb_s, dadb), a_sx, a_val) * db_sx
        name = f"posture_{model}"
        funcs[f"inertia_{model}"] = _fn(
            f"inertia_{model}",
            [
                ("a", a_sx, "semi-axis (m)"),
                ("b", b_sx, "semi-axis (m)"),
                ("mass", m_sx, "ring mass (kg)"),
            ],
            [("inertia", I_ab, "[I1, I2, I3] about G-x (line of nodes), G-y, G-z (kg m^2)")],
            f"Inertia of an ellipse (a, b) of any perimeter, mass model '{model}'.",
        )
        funcs[name] = _fn(
            name,
            [
                ("b", b_sx, "semi-axis through the contact (m)"),
                ("db", db_sx, "its rate (m/s)"),
                ("mass", m_sx, "ring mass (kg)"),
                ("perimeter", P0, "fixed perimeter (m)"),
            ],
            [
                ("a", a_val, "semi-axis along the line of nodes (m)"),
                ("da", dadb * db_sx, "its rate (m/s)"),
                ("inertia", I_b, "[I1, I2, I3] (kg m^2)"),
                ("inertia_rate", dI_b, "their rates (kg m^2/s)"),
            ],
            f"Posture subsystem output y = h(xi) for mass model '{model}', "
            "shape driven by b alone.",
        )
        posture_fns[model] = funcs[name][0]

    # --- six-state posture matrices ---------------------------------------------------------
    E, B, xi, uu = posture.posture_matrices()
    xi_sx, u_sx = ca.SX.sym("xi", 6), ca.SX.sym("u", 2)
    syms = list(xi) + list(uu)
    vals = [xi_sx[i] for i in range(6)] + [u_sx[i] for i in range(2)]
    E_sx = ca.reshape(ca.vertcat(*sx_of(list(E.T), syms, vals)), 6, 6)
    B_sx = ca.reshape(ca.vertcat(*sx_of(list(B.T), syms, vals)), 6, 2)
    funcs["posture_matrices"] = _fn(
        "posture_matrices",
        [
            ("xi", xi_sx, "[x, y, r (m), sigma (rad), a, b (m)] of one lump"),
            ("u", u_sx, "[da, db] (m/s)"),
        ],
        [("E", E_sx, "E(xi) (6x6)"), ("B", B_sx, "B(xi) (6x2)")],
        "Six-state posture model E(xi) dxi/dt = B(xi) u.",
    )

    # --- tumbling -------------------------------------------------------------------------------
    tm = tumbling.derive_tumbling()
    x_sx, y_sx, par_sx = ca.SX.sym("x", 8), ca.SX.sym("y", 8), ca.SX.sym("params", 4)
    ddb_sx = ca.SX.sym("ddb")
    base_syms = list(tm.x) + list(tm.y) + list(tm.params)
    base_vals = (
        [x_sx[i] for i in range(8)]
        + [y_sx[i] for i in range(8)]
        + [par_sx[0], par_sx[2], par_sx[3]]
    )
    M_sx = ca.reshape(ca.vertcat(*sx_of(list(tm.mass_matrix.T), base_syms, base_vals)), 8, 8)
    N_sx = ca.vertcat(*sx_of(list(tm.forcing), base_syms, base_vals))
    qdd = ca.vertcat(*sx_of(list(tm.accelerations), base_syms, base_vals))
    xdot = ca.vertcat(N_sx[0:3], qdd, N_sx[6:8])
    funcs["tumbling_mass_matrix"] = _fn(
        "tumbling_mass_matrix",
        [("x", x_sx, STATE_DOC), ("y", y_sx, POSTURE_Y_DOC), ("params", par_sx, PARAMS_DOC)],
        [("M", M_sx, "M(x, y) (8x8)"), ("N", N_sx, "N(x, y) (8)")],
        "Tumbling dynamics in the canonical form M(x, y) dx/dt = N(x, y).",
    )
    funcs["tumbling_rhs"] = _fn(
        "tumbling_rhs",
        [("x", x_sx, STATE_DOC), ("y", y_sx, POSTURE_Y_DOC), ("params", par_sx, PARAMS_DOC)],
        [("xdot", xdot, "dx/dt = M^-1 N")],
        "Tumbling right-hand side f(x, y) = M(x, y)^-1 N(x, y).",
    )
    syms_f = base_syms + [tm.ddb] + list(tm.qdd)
    vals_f = base_vals + [ddb_sx] + [qdd[i] for i in range(3)]
    F_sx = ca.vertcat(*sx_of(list(tm.contact_force), syms_f, vals_f))
    funcs["contact_force"] = _fn(
        "contact_force",
        [
            ("x", x_sx, STATE_DOC),
            ("y", y_sx, POSTURE_Y_DOC),
            ("ddb", ddb_sx, "d2b/dt2 (m/s^2)"),
            ("params", par_sx, PARAMS_DOC),
        ],
        [
            (
                "force",
                F_sx,
                "contact force on the ring in the plane frame [Fx, Fy (friction), Fz (normal)] (N)",
            )
        ],
        "Contact force F = m (a_cm - g), with the accelerations of the tumbling dynamics.",
    )
    pos_sx = ca.vertcat(*sx_of(list(tm.com_position), base_syms, base_vals))
    vel_sx = ca.vertcat(*sx_of(list(tm.com_velocity), base_syms, base_vals))
    funcs["center_of_mass"] = _fn(
        "center_of_mass",
        [("x", x_sx, STATE_DOC), ("y", y_sx, POSTURE_Y_DOC), ("params", par_sx, PARAMS_DOC)],
        [
            ("position", pos_sx, "CoM in the plane frame (m)"),
            ("velocity", vel_sx, "CoM velocity (m/s)"),
        ],
        "Centre of mass p = p_c + b e2 and its velocity under rolling without slip.",
    )
    ke_sx, pe_sx = sx_of([tm.kinetic_energy, tm.potential_energy], base_syms, base_vals)
    funcs["energy"] = _fn(
        "energy",
        [("x", x_sx, STATE_DOC), ("y", y_sx, POSTURE_Y_DOC), ("params", par_sx, PARAMS_DOC)],
        [
            (
                "kinetic",
                ke_sx,
                "1/2 m |v|^2 + 1/2 w^T I w (J); excludes radial sliding of the lumps",
            ),
            ("potential", pe_sx, "-m g . p_cm (J), zero at the plane origin"),
        ],
        "Energy of the ring; conserved for a rigid circular ring.",
    )

    funcs.update(torus_functions(x_sx, y_sx, par_sx, ddb_sx))
    funcs.update(patch.build_functions(_fn))

    # --- input signal ----------------------------------------------------------------------------
    t_s, sig_syms, sig_exprs = signal.shape_signal()
    t_sx, sig_sx = ca.SX.sym("t"), ca.SX.sym("signal", len(signal.SIGNAL_NAMES))
    bsig = sx_of(sig_exprs, [t_s, *sig_syms], [t_sx, *[sig_sx[i] for i in range(sig_sx.numel())]])
    funcs["shape_signal"] = _fn(
        "shape_signal",
        [
            ("t", t_sx, "time (s)"),
            (
                "signal",
                sig_sx,
                "[b0 (m), impulse_amplitude (m), step_amplitude (m), t0 (s), sharpness (1/s)]",
            ),
        ],
        [
            ("b", bsig[0], "b(t) (m)"),
            ("db", bsig[1], "db/dt (m/s)"),
            ("ddb", bsig[2], "d2b/dt2 (m/s^2)"),
        ],
        "Scenario input b(t) = b0 + impulse 4 s(1-s) + step s, s = 1/(1+exp(-sharpness (t - t0))).",
    )
    shape_fn = funcs["shape_signal"][0]
    tumbling_fn = funcs["tumbling_rhs"][0]
    force_fn = funcs["contact_force"][0]
    com_fn = funcs["center_of_mass"][0]
    energy_fn = funcs["energy"][0]

    # --- cascades: posture feeding tumbling -----------------------------------------------------
    shape_sx = ca.SX.sym("shape", 2)
    shape3_sx = ca.SX.sym("shape", 3)
    for model in MASS_MODELS:
        post = posture_fns[model]

        def cascade_y(bv, dbv):
            a_v, da_v, I_v, dI_v = post(bv, dbv, par_sx[0], par_sx[1])
            return ca.vertcat(I_v, dI_v, bv, dbv), a_v, da_v, I_v

        y_c, _, _, _ = cascade_y(shape_sx[0], shape_sx[1])
        funcs[f"cascade_rhs_{model}"] = _fn(
            f"cascade_rhs_{model}",
            [
                ("x", x_sx, STATE_DOC),
                ("shape", shape_sx, "[b (m), db (m/s)]"),
                ("params", par_sx, PARAMS_DOC),
            ],
            [("xdot", tumbling_fn(x_sx, y_c, par_sx), "dx/dt")],
            f"Cascade right-hand side (posture '{model}' into tumbling) for a given b, db.",
        )
        b_t, db_t, ddb_t = shape_fn(t_sx, sig_sx)
        y_t, _, _, _ = cascade_y(b_t, db_t)
        funcs[f"cascade_ode_{model}"] = _fn(
            f"cascade_ode_{model}",
            [
                ("t", t_sx, "time (s)"),
                ("x", x_sx, STATE_DOC),
                ("signal", sig_sx, "shape_signal parameters"),
                ("params", par_sx, PARAMS_DOC),
            ],
            [("xdot", tumbling_fn(x_sx, y_t, par_sx), "dx/dt")],
            f"Cascade ODE with the scenario input b(t) (mass model '{model}'): what CVODES "
            "integrates.",
        )
        bo, dbo, ddbo = shape3_sx[0], shape3_sx[1], shape3_sx[2]
        y_o, a_o, da_o, I_o = cascade_y(bo, dbo)
        F = force_fn(x_sx, y_o, ddbo, par_sx)
        pos, vel = com_fn(x_sx, y_o, par_sx)
        ke, pe = energy_fn(x_sx, y_o, par_sx)
        psi = x_sx[1]
        travel = ca.vertcat(-ca.cos(psi), -ca.sin(psi), 0)
        friction = ca.sqrt(F[0] ** 2 + F[1] ** 2)
        outs = ca.vertcat(
            psi - np.pi,
            x_sx[0] - np.pi / 2,
            x_sx[5],
            x_sx[4],
            x_sx[3],
            pos,
            x_sx[6],
            x_sx[7],
            ca.dot(vel, travel),
            a_o,
            bo,
            F[2],
            F[0],
            F[1],
            friction / F[2],
            da_o,
            dbo,
            I_o,
            ke,
            pe,
        )
        funcs[f"cascade_outputs_{model}"] = _fn(
            f"cascade_outputs_{model}",
            [
                ("x", x_sx, STATE_DOC),
                ("shape", shape3_sx, "[b (m), db (m/s), ddb (m/s^2)]"),
                ("params", par_sx, PARAMS_DOC),
            ],
            [
                (
                    "outputs",
                    outs,
                    "[" + ", ".join(OUTPUT_COLUMNS) + "] in SI units (rad, rad/s, m, m/s, N, J)",
                )
            ],
            f"User-facing outputs of the cascade model (mass model '{model}'): heading = psi - pi "
            "(0 = down the slope), tilt = theta - pi/2 (positive: CoM left of the contact).",
        )

    # --- the patch model: the torus with the patch couple ----------------------------------------
    pieces = {name: funcs[name][0] for name in patch.COUPLE_PIECES}
    couple_fn = patch.couple_function(funcs["torus_contact_force"][0], pieces)
    funcs["patch_couple_pass"] = _fn(
        "patch_couple_pass",
        *patch.couple_pass_function(funcs["torus_contact_force"][0], pieces),
        "One refining pass of the patch couple and its Jacobian: what the patch prediction "
        "linearises at its fixed point (dc/dxi = (I - P_c)^-1 P_xi).",
    )
    for model in MASS_MODELS:
        funcs.update(
            patch_model_functions(
                model, posture_fns[model], shape_fn, couple_fn, funcs, OUTPUT_COLUMNS
            )
        )

    # --- the discrete ring: contact law, twin, PyBullet contact step --------------------------
    funcs.update(
        discrete.build_functions(
            semi_axis, SETTINGS["contact_windows"], SETTINGS["pybullet_windows"], _fn
        )
    )
    return funcs
