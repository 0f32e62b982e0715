"""The contact on the PyBullet ring, step by step.

Public entry points
-------------------
contact_buffers(ring)     the generated contact step (``ring_contact_step_w<W>``) bound to numpy
                          buffers, kept as ``ring._buffers`` ([discrete] contact = "paper").
apply_contact_law(ring)   the paper's law on the contact window's elements for the coming step,
                          applied as external forces at their contact points, and accumulated.
solver_contacts(ring)     PyBullet's own contact with the plane ([discrete] contact =
                          "pybullet"): force, centre of pressure, count, pivot torque.
window_elements(ring)     the element indices of the window's slots.
"""

from __future__ import annotations

import math

import numpy as np

from .contact import WindowTooSmall


def window_elements(ring) -> list:
    """Element indices of the contact window's slots, as the generated step orders them:
    slot j holds the element at G-angle −π/2 + δ + jΔβ (cobra_derivation.discrete)."""
    step = 2 * math.pi / ring.n
    shift = math.floor((ring.hub["euler"][2] + math.pi / 2) / step + 0.5)
    return [(j - shift) % ring.n for j in range(-ring.window, ring.window + 1)]


def contact_buffers(ring) -> None:
    """The generated contact step with its arguments and results in numpy arrays (CasADi's
    buffer interface: no conversion per call).  Arrays are C-ordered point by point, which
    is CasADi's column-major 3 × P."""
    S, K = (
        2 * ring.window + 1,
        len(ring.corners) if ring.settings.collision_shape == "box" else 1,
    )
    buf, evaluate = ring._contact_step.buffer()
    arrays = {
        "x": np.zeros(12),
        "shape": np.zeros(3),
        "params": ring.params.copy(),
        "discrete": ring.discrete.copy(),
        "points": np.zeros((S * K, 3)),
        "velocities": np.zeros((S * K, 3)),
        "offsets": np.zeros((S * K, 3)),
        "dt": np.array([ring.dt]),
    }
    results = {"forces": np.zeros((S * K, 3)), "patch": np.zeros(8)}
    for i, name in enumerate(arrays):
        buf.set_arg(i, memoryview(arrays[name]))
    for i, name in enumerate(results):
        buf.set_res(i, memoryview(results[name]))
    ring._buffers = (buf, evaluate, arrays, results, S, K)


def apply_contact_law(ring) -> None:
    """The law's forces on the window's elements for the coming step, from their link states."""
    p, cid, cfg = ring.p, ring.cid, ring.settings
    _, evaluate, args, res, S, K = ring._buffers
    idx = window_elements(ring)
    by_body = {}
    for slot, i in enumerate(idx):
        by_body.setdefault(i % ring.n_bodies, []).append((slot, i // ring.n_bodies))
    pos, vel, omg, rot = np.empty((S, 3)), np.empty((S, 3)), np.empty((S, 3)), np.empty((S, 4))
    for k, links in by_body.items():
        states = p.getLinkStates(
            ring.bodies[k],
            [link for _, link in links],
            computeLinkVelocity=1,
            physicsClientId=cid,
        )
        for (slot, _), st in zip(links, states):
            pos[slot], rot[slot], vel[slot], omg[slot] = st[0], st[1], st[6], st[7]
    if K > 1:
        R = np.array([p.getMatrixFromQuaternion(q) for q in rot]).reshape(S, 3, 3)
        offsets = np.einsum("sij,kj->ski", R, ring.corners)  # S × 8 × 3
    else:
        offsets = np.broadcast_to(np.array([0.0, 0.0, -cfg.sphere_radius]), (S, 1, 3))
    args["offsets"][:] = offsets.reshape(S * K, 3)
    args["points"][:] = (pos[:, None, :] + offsets).reshape(S * K, 3)
    args["velocities"][:] = (vel[:, None, :] + np.cross(omg[:, None, :], offsets)).reshape(S * K, 3)
    hub = ring.hub
    args["x"][:3] = hub["euler"]
    args["x"][3:6], args["x"][6:9], args["x"][9:12] = hub["pos"], hub["vel"], hub["omega"]
    args["shape"][:] = ring._shape[1], ring._shape[3], ring._shape[4]
    evaluate()
    forces, patch = res["forces"], res["patch"]
    if patch[7] <= 0:
        tilt = math.degrees(hub["euler"][0] - math.pi / 2)
        raise WindowTooSmall.at("discrete ring", S, ring.t, tilt)
    points = args["points"]
    for k in np.nonzero(forces[:, 2] > 0)[0]:
        i = idx[k // K]
        p.applyExternalForce(
            ring.bodies[i % ring.n_bodies],
            i // ring.n_bodies,
            forces[k].tolist(),
            points[k].tolist(),
            p.WORLD_FRAME,
            physicsClientId=cid,
        )
    ring._accumulate(
        patch[:3].copy(), patch[3:5].copy(), int(patch[5]), float(patch[6]), float(patch[7])
    )


def solver_contacts(ring):
    """PyBullet's own contact points with the plane: force, centre of pressure, count, pivot."""
    p, cid = ring.p, ring.cid
    points, forces = [], []
    for body in ring.bodies:
        for c in p.getContactPoints(bodyA=body, bodyB=ring.plane, physicsClientId=cid):
            if c[9] > 0.0:
                points.append(c[6])
                forces.append(
                    c[9] * np.array(c[7]) + c[10] * np.array(c[11]) + c[12] * np.array(c[13])
                )
    if not forces:
        return np.zeros(3), ring._lowest_point()[:2], 0, 0.0, math.nan
    points, forces = np.array(points), np.array(forces)
    total = forces.sum(axis=0)
    cop = (forces[:, 2] @ points[:, :2]) / total[2]
    arm = points[:, :2] - cop
    return (
        total,
        cop,
        len(forces),
        float(np.sum(arm[:, 0] * forces[:, 1] - arm[:, 1] * forces[:, 0])),
        math.nan,
    )
