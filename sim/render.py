"""Pictures of the PyBullet ring.

Public entry points
-------------------
render(ring, width, height, distance)   an RGB image of a DiscreteRing (TinyRenderer).
"""

from __future__ import annotations

import math

import numpy as np

from cobra_casadi.scenario import GRAVITY


def render(ring, width: int = 480, height: int = 360, distance: float = 1.1) -> np.ndarray:
    """RGB image (height × width × 3, uint8) of the PyBullet ``ring`` (a DiscreteRing) from
    PyBullet's TinyRenderer, looking at the hub
    from behind-left with the true vertical (against gravity) up, so the slope shows."""
    p, cid = ring.p, ring.cid
    target = ring.hub["pos"]
    up = -ring.gravity / GRAVITY
    psi = ring.hub["euler"][1]
    travel = -np.array([math.cos(psi), math.sin(psi), 0.0])
    side = np.cross(up, travel)
    eye = target - 0.9 * distance * travel + 0.45 * distance * side + 0.35 * distance * up
    view = p.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist(), physicsClientId=cid)
    proj = p.computeProjectionMatrixFOV(50, width / height, 0.05, 50, physicsClientId=cid)
    img = p.getCameraImage(
        width, height, view, proj, renderer=p.ER_TINY_RENDERER, shadow=0, physicsClientId=cid
    )
    rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))
    return rgba[:, :, :3].copy()
