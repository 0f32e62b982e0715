"""The ring's geometry, shared by the cascade model's outputs, both discrete rings and the figures.

Public entry points
-------------------
ellipse_radius(s, a, b)        r(s) = ab/√(b²cos²s + a²sin²s) and ∂r/∂s, ∂r/∂a, ∂r/∂b (numpy).
gimbal(θ, ψ)                   G = Rz(ψ) Rx(θ): columns G_x (line of nodes), G_y, G_z.
spin(φ)                        Rz(φ); the body frame is B = G·Rz(φ).
euler_zxz(R), euler_rates(ω, θ, ψ)   z-x-z angles (θ, ψ, φ) of a rotation and their rates
                               (θ̇, ψ̇, φ̇) from ω (world): the order of the state x.
quat_from_matrix(R), unwrap(angle, previous)
"""

from __future__ import annotations

import math

import numpy as np


def ellipse_radius(s, a, b):
    """r(s) = ab/√(b²cos²s + a²sin²s) and its partials ∂r/∂s, ∂r/∂a, ∂r/∂b."""
    c, sn = np.cos(s), np.sin(s)
    d = b * b * c * c + a * a * sn * sn
    d32 = d * np.sqrt(d)
    r = a * b / np.sqrt(d)
    dr_ds = -a * b * (a * a - b * b) * sn * c / d32
    dr_da = b**3 * c * c / d32
    dr_db = a**3 * sn * sn / d32
    return r, dr_ds, dr_da, dr_db


def gimbal(theta: float, psi: float) -> np.ndarray:
    """G = Rz(ψ) Rx(θ): columns G_x (line of nodes), G_y (towards the CoM from the contact), G_z."""
    cp, sp, ct, st = math.cos(psi), math.sin(psi), math.cos(theta), math.sin(theta)
    return np.array([[cp, -sp * ct, sp * st], [sp, cp * ct, -cp * st], [0.0, st, ct]])


def spin(q):
    """The rotation by ``q`` (rad) about the body z axis, Rz(q), as a 3 × 3 array."""
    c, s = math.cos(q), math.sin(q)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_zxz(R):
    """(θ, ψ, φ) of R = Rz(ψ) Rx(θ) Rz(φ), θ in [0, π], angles in (−π, π]: the state's order."""
    theta = math.acos(max(-1.0, min(1.0, R[2, 2])))
    psi = math.atan2(R[0, 2], -R[1, 2])
    phi = math.atan2(R[2, 0], R[2, 1])
    return theta, psi, phi


def euler_rates(omega, theta, psi):
    """(θ̇, ψ̇, φ̇) from the world angular velocity: ω = ψ̇ e_z + θ̇ n + φ̇ G_z."""
    n = np.array([math.cos(psi), math.sin(psi), 0.0])
    gz = np.array(
        [math.sin(psi) * math.sin(theta), -math.cos(psi) * math.sin(theta), math.cos(theta)]
    )
    s2 = math.sin(theta) ** 2
    wz, wg = omega[2], float(omega @ gz)
    return float(omega @ n), (wz - math.cos(theta) * wg) / s2, (wg - math.cos(theta) * wz) / s2


def quat_from_matrix(R):
    """PyBullet quaternion (x, y, z, w) of a rotation matrix."""
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (R[j, i] + R[i, j]) / s
    q[k] = (R[k, i] + R[i, k]) / s
    q[3] = (R[k, j] - R[j, k]) / s
    return tuple(q)


def unwrap(angle: float, previous: float) -> float:
    """angle + 2πk closest to previous."""
    return angle + 2 * math.pi * round((previous - angle) / (2 * math.pi))
