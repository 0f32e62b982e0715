"""The ring as a torus with the patch couple, as named SX/MX Functions (composed by codegen).

torus_functions(x, y, params, ddb)   torus_rhs, torus_contact_force, torus_center_of_mass,
                                     torus_energy: the tumbling model with the contact spheres'
                                     tube radius r_s and a patch couple about the contact.
patch_model_functions(model, posture_fn, shape_fn, couple_fn, funcs, columns)
                                     patch_ode_<model>, patch_outputs_<model>: the torus driven
                                     by the posture subsystem, with the patch couple of the
                                     scenario's contact law.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from . import patch, signal, tumbling
from .sx import PARAMS_DOC, POSTURE_Y_DOC, STATE_DOC, sx_of
from .sx import named_function as _fn

TORUS_DOC = "sphere radius r_s (m): the tube radius of the torus the ring's contact spheres make"
COUPLE_DOC = "patch couple about the contact [tilt, pivot, rolling] (N m, gimbal-frame components)"


def torus_functions(x_sx, y_sx, par_sx, ddb_sx):
    """The tumbling model of the ring as a torus of tube radius r_s with a patch couple
    (``derive_tumbling(tube=True)``): its right-hand side, contact force, CoM and energy."""
    tm = tumbling.derive_tumbling(tube=True)
    rs_sx, couple_sx = ca.SX.sym("sphere_radius"), ca.SX.sym("couple", 3)
    syms = list(tm.x) + list(tm.y) + list(tm.params) + [tm.ddb] + list(tm.couple)
    vals = (
        [x_sx[i] for i in range(8)]
        + [y_sx[i] for i in range(8)]
        + [par_sx[0], par_sx[2], par_sx[3], rs_sx, ddb_sx]
        + [couple_sx[i] for i in range(3)]
    )
    M3 = ca.reshape(ca.vertcat(*sx_of(list(tm.mass_matrix[3:6, 3:6].T), syms, vals)), 3, 3)
    N = ca.vertcat(*sx_of(list(tm.forcing), syms, vals))
    # M3 is full with r_s > 0 (the offset couples the rows) and well conditioned: an SX solve
    qdd = ca.solve(M3, N[3:6])
    xdot = ca.vertcat(N[0:3], qdd, N[6:8])
    F = ca.vertcat(
        *sx_of(list(tm.contact_force), syms + list(tm.qdd), vals + [qdd[i] for i in range(3)])
    )
    pos = ca.vertcat(*sx_of(list(tm.com_position), syms, vals))
    vel = ca.vertcat(*sx_of(list(tm.com_velocity), syms, vals))
    ke, pe = sx_of([tm.kinetic_energy, tm.potential_energy], syms, vals)
    common = [
        ("x", x_sx, STATE_DOC),
        ("y", y_sx, POSTURE_Y_DOC),
        ("ddb", ddb_sx, "d2b/dt2 (m/s^2)"),
        ("couple", couple_sx, COUPLE_DOC),
        ("params", par_sx, PARAMS_DOC),
        ("sphere_radius", rs_sx, TORUS_DOC),
    ]
    no_dynamics = [common[0], common[1], common[4], common[5]]
    return {
        "torus_rhs": _fn(
            "torus_rhs",
            common,
            [("xdot", xdot, "dx/dt, the state's rate")],
            "Tumbling of the ring as a torus: the no-slip contact at the sphere's lowest point "
            "r_c = -b g2 - r_s e_z, with the patch couple about it (M3 qdd = N3 + couple).",
        ),
        "torus_contact_force": _fn(
            "torus_contact_force",
            common,
            [
                (
                    "force",
                    F,
                    "contact force on the ring in the plane frame [Fx, Fy (friction), Fz "
                    "(normal)] (N)",
                )
            ],
            "Contact force F = m (a_cm - g) of the torus, with its accelerations.",
        ),
        "torus_center_of_mass": _fn(
            "torus_center_of_mass",
            no_dynamics,
            [
                ("position", pos, "CoM in the plane frame (m): p_c + b g2 + r_s e_z"),
                ("velocity", vel, "CoM velocity (m/s)"),
            ],
            "Centre of mass of the torus and its velocity under rolling without slip.",
        ),
        "torus_energy": _fn(
            "torus_energy",
            no_dynamics,
            [
                ("kinetic", ke, "1/2 m |v|^2 + 1/2 w^T I w (J)"),
                ("potential", pe, "-m g . p_cm (J), zero at the plane origin"),
            ],
            "Energy of the torus; conserved for a rigid circular ring without couple.",
        ),
    }


def patch_model_functions(model, posture_fn, shape_fn, couple_fn, funcs, columns):
    """patch_ode_<model> and patch_outputs_<model>: the torus driven by the posture subsystem,
    with the patch couple of the scenario's contact law (MX: they call the SX pieces)."""
    torus_rhs = funcs["torus_rhs"][0]
    com_fn, energy_fn = funcs["torus_center_of_mass"][0], funcs["torus_energy"][0]
    x, params = ca.MX.sym("x", 8), ca.MX.sym("params", 4)
    disc = ca.MX.sym("discrete", 8)
    t, sig = ca.MX.sym("t"), ca.MX.sym("signal", len(signal.SIGNAL_NAMES))

    def state(b, db):
        a, da, inertia, rate = posture_fn(b, db, params[0], params[1])
        return ca.vertcat(inertia, rate, b, db), a, da, inertia

    b, db, ddb = shape_fn(t, sig)
    y, a, da, _ = state(b, db)
    couple = couple_fn(x, y, ddb, a, da, params, disc)[0]
    xdot = torus_rhs(x, y, ddb, couple, params, disc[1])
    ode = _fn(
        f"patch_ode_{model}",
        [
            ("t", t, "time (s)"),
            ("x", x, STATE_DOC),
            ("signal", sig, "shape_signal parameters"),
            ("params", params, PARAMS_DOC),
            ("discrete", disc, patch.DISCRETE_DOC),
        ],
        [("xdot", xdot, "dx/dt")],
        f"Patch model ODE (mass model '{model}'): the ring as a torus with the patch couple "
        "of its contact law, driven by b(t); what CVODES integrates.",
    )
    shape = ca.MX.sym("shape", 3)
    y, a, da, inertia = state(shape[0], shape[1])
    couple, force, sink, offset, slip = couple_fn(x, y, shape[2], a, da, params, disc)
    pos, vel = com_fn(x, y, params, disc[1])
    ke, pe = energy_fn(x, y, params, disc[1])
    psi = x[1]
    travel = ca.vertcat(-ca.cos(psi), -ca.sin(psi), 0)
    outs = ca.vertcat(
        psi - np.pi,
        x[0] - np.pi / 2,
        x[5],
        x[4],
        x[3],
        pos,
        x[6],
        x[7],
        ca.dot(vel, travel),
        a,
        shape[0],
        force[2],
        force[0],
        force[1],
        ca.sqrt(force[0] ** 2 + force[1] ** 2) / force[2],
        da,
        shape[1],
        inertia,
        ke,
        pe,
        sink,
        offset,
        couple,
        slip,
    )
    columns = tuple(columns) + patch.PATCH_COLUMNS
    outputs = _fn(
        f"patch_outputs_{model}",
        [
            ("x", x, STATE_DOC),
            ("shape", shape, "[b (m), db (m/s), ddb (m/s^2)]"),
            ("params", params, PARAMS_DOC),
            ("discrete", disc, patch.DISCRETE_DOC),
        ],
        [
            (
                "outputs",
                outs,
                "[" + ", ".join(columns) + "] in SI units (rad, rad/s, m, m/s, N, N m, J)",
            )
        ],
        f"User-facing outputs of the patch model (mass model '{model}'): the cascade model's "
        "columns, then the sink, centre-of-pressure offset, patch couple (G) and slip.",
    )
    return {f"patch_ode_{model}": ode, f"patch_outputs_{model}": outputs}
