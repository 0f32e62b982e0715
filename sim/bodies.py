"""The PyBullet ring's bodies: the plane, the hubs and their elements on radial prismatic joints.

Public entry points
-------------------
build_bodies(ring)   create them in the ring's PyBullet client (a DiscreteRing being built) and
                     set its ``plane``, ``corners``, ``element_inertia``, ``bodies`` and
                     ``joint_indices``.
ELEMENT_RADIAL, ELEMENT_THICKNESS, WELD_MAX_FORCE, WELD_ERP   the element's size and the welds
                     between the hubs.

A PyBullet multibody holds at most 128 degrees of freedom, so the elements are dealt
round-robin onto ``ring.n_bodies`` bodies whose hubs are welded together (docs/guide/rings.md).
"""

from __future__ import annotations

import numpy as np

#: the paper's element: 2 cm radial × P/N tangential × 1 cm thick (the box's inertia for both
#: shapes)
ELEMENT_RADIAL = 0.02
ELEMENT_THICKNESS = 0.01
#: the welds between the sub-hubs: strong and stiff, so that the hubs move as one
WELD_MAX_FORCE = 1.0e6
WELD_ERP = 0.8


def build_bodies(ring) -> None:
    """The plane and the ring's bodies in ``ring.cid`` (see the module docstring)."""
    p, cfg, cid = ring.p, ring.settings, ring.cid
    p.setGravity(*ring.gravity, physicsClientId=cid)
    p.setPhysicsEngineParameter(
        fixedTimeStep=ring.dt,
        numSolverIterations=cfg.iterations,
        numSubSteps=0,
        enableConeFriction=1,
        deterministicOverlappingPairs=1,
        physicsClientId=cid,
    )
    plane_col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
    plane_vis = p.createVisualShape(
        p.GEOM_BOX,
        halfExtents=[500, 500, 0.001],
        rgbaColor=[0.82, 0.85, 0.8, 1],
        visualFramePosition=[0, 0, -0.001],
        physicsClientId=cid,
    )
    ring.plane = p.createMultiBody(0, plane_col, plane_vis, physicsClientId=cid)
    # friction multiplies across the pair: the plane carries 1, the elements the coefficient;
    # stiffness and damping on the elements only (they would combine in series / add).
    p.changeDynamics(ring.plane, -1, lateralFriction=1.0, restitution=0.0, physicsClientId=cid)
    p.setCollisionFilterGroupMask(ring.plane, -1, 1, 2, physicsClientId=cid)

    tangential = ring.perimeter / ring.n
    half = np.array([ELEMENT_RADIAL / 2, tangential / 2, ELEMENT_THICKNESS / 2])
    # the box's corners in the element frame (x radial, y tangential, z along the ring normal)
    ring.corners = half * np.array(
        [[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float
    )
    rs = max(cfg.sphere_radius, 1e-3)  # a visible marker also for r_s = 0
    if cfg.collision_shape == "box":
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=cid)
        vis = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=half.tolist(),
            rgbaColor=[0.15, 0.35, 0.8, 1],
            physicsClientId=cid,
        )
    else:
        col = p.createCollisionShape(p.GEOM_SPHERE, radius=rs, physicsClientId=cid)
        vis = p.createVisualShape(
            p.GEOM_SPHERE, radius=rs, rgbaColor=[0.15, 0.35, 0.8, 1], physicsClientId=cid
        )
    if ring.paper:
        col = -1  # the law replaces PyBullet's contact: no collision shapes at all
    mark = p.createVisualShape(
        p.GEOM_SPHERE, radius=rs, rgbaColor=[0.9, 0.5, 0.1, 1], physicsClientId=cid
    )
    hub_vis = p.createVisualShape(
        p.GEOM_SPHERE, radius=0.02, rgbaColor=[0.3, 0.3, 0.3, 1], physicsClientId=cid
    )
    # the same brick inertia for both collision shapes: only the contact geometry differs
    me = ring.element_mass
    lx, ly, lz = ELEMENT_RADIAL, tangential, ELEMENT_THICKNESS
    ring.element_inertia = np.array(
        [me / 12 * (ly**2 + lz**2), me / 12 * (lx**2 + lz**2), me / 12 * (lx**2 + ly**2)]
    )
    hub_mass = cfg.hub_mass / ring.n_bodies
    ring.bodies = []
    for k, idx in enumerate(ring.groups):
        m = len(idx)
        body = p.createMultiBody(
            baseMass=hub_mass,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=hub_vis if k == 0 else -1,
            basePosition=[0, 0, 1.0],
            linkMasses=[me] * m,
            linkCollisionShapeIndices=[col] * m,
            linkVisualShapeIndices=[mark if i % max(1, ring.n // 8) == 0 else vis for i in idx],
            linkPositions=[[0, 0, 0]] * m,
            linkOrientations=[p.getQuaternionFromEuler([0, 0, float(ring.beta[i])]) for i in idx],
            linkInertialFramePositions=[[0, 0, 0]] * m,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * m,
            linkParentIndices=[0] * m,
            linkJointTypes=[p.JOINT_PRISMATIC] * m,
            linkJointAxis=[[1, 0, 0]] * m,
            physicsClientId=cid,
        )
        if p.getNumJoints(body, physicsClientId=cid) != m:
            raise RuntimeError(
                f"PyBullet kept {p.getNumJoints(body, physicsClientId=cid)} of {m} links"
            )
        p.changeDynamics(
            body,
            -1,
            linearDamping=0.0,
            angularDamping=0.0,
            localInertiaDiagonal=[cfg.hub_inertia / ring.n_bodies] * 3,
            physicsClientId=cid,
        )
        p.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=cid)
        for j in range(m):
            if ring.paper:
                p.changeDynamics(
                    body,
                    j,
                    jointDamping=0.0,
                    linearDamping=0.0,
                    angularDamping=0.0,
                    localInertiaDiagonal=list(ring.element_inertia),
                    physicsClientId=cid,
                )
            else:
                p.changeDynamics(
                    body,
                    j,
                    lateralFriction=cfg.friction,
                    restitution=0.0,
                    contactStiffness=cfg.contact_stiffness,
                    contactDamping=cfg.contact_damping,
                    jointDamping=0.0,
                    linearDamping=0.0,
                    angularDamping=0.0,
                    localInertiaDiagonal=list(ring.element_inertia),
                    frictionAnchor=int(cfg.friction_anchor),
                    physicsClientId=cid,
                )
                p.setCollisionFilterGroupMask(body, j, 2, 1, physicsClientId=cid)
            # no joint motor until the first step commands one
            p.setJointMotorControl2(body, j, p.VELOCITY_CONTROL, force=0, physicsClientId=cid)
        ring.bodies.append(body)
    for body in ring.bodies[1:]:
        weld = p.createConstraint(
            ring.bodies[0],
            -1,
            body,
            -1,
            p.JOINT_FIXED,
            [0, 0, 0],
            [0, 0, 0],
            [0, 0, 0],
            physicsClientId=cid,
        )
        p.changeConstraint(weld, maxForce=WELD_MAX_FORCE, erp=WELD_ERP, physicsClientId=cid)
    ring.joint_indices = [list(range(len(idx))) for idx in ring.groups]
