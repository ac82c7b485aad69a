"""Rigid-body rotation: quaternions and a torque-free rotation integrator, batched.

Quaternions are (w, x, y, z), unit, rotating body to world: ``world = R(q) @ body``.

Free rotation uses the symmetric splitting of Dullweber, Leimkuhler and McLachlan ("Symplectic
splitting methods for rigid body molecular dynamics", J. Chem. Phys. 107, 1997): the kinetic energy
``sum_i L_i^2 / (2 I_i)`` is split into its three principal terms, each of whose flows is an exact
rotation about one body axis; they are composed as 1(h/2) 2(h/2) 3(h) 2(h/2) 1(h/2). Each sub-flow
rotates the body angular momentum and the attitude by opposite angles, so the inertial angular
momentum ``R L_body`` is conserved to round-off, the map is symplectic (energy error bounded,
O(h^2), no drift), and the intermediate-axis instability is reproduced. Explicit Euler on Euler's
equations, by contrast, gains energy at every step.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "free_rotate",
    "quat_to_matrix",
    "rotate_quat_world",
]

_CYCLE = ((0, 1, 2), (1, 2, 0), (2, 0, 1))
_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions q (..., 4) -> (..., 3, 3)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    r = np.empty((*q.shape[:-1], 3, 3))
    r[..., 0, 0] = 1.0 - 2.0 * (yy + zz)
    r[..., 0, 1] = 2.0 * (xy - wz)
    r[..., 0, 2] = 2.0 * (xz + wy)
    r[..., 1, 0] = 2.0 * (xy + wz)
    r[..., 1, 1] = 1.0 - 2.0 * (xx + zz)
    r[..., 1, 2] = 2.0 * (yz - wx)
    r[..., 2, 0] = 2.0 * (xz - wy)
    r[..., 2, 1] = 2.0 * (yz + wx)
    r[..., 2, 2] = 1.0 - 2.0 * (xx + yy)
    return r


def rotate_quat_world(q: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
    """Apply a small world-frame rotation vector dtheta (B, 3) [rad] to q (B, 4), renormalised.

    First-order update q += 0.5 [0, dtheta] * q, as XPBD does for rigid-body corrections; the
    product with a pure quaternion written out: (-dtheta . v, w dtheta + dtheta x v).
    """
    w, v = q[:, 0], q[:, 1:]
    dw = -0.5 * np.einsum("bi,bi->b", dtheta, v)
    dv = 0.5 * (
        w[:, None] * dtheta + dtheta[:, _NEXT] * v[:, _PREV] - dtheta[:, _PREV] * v[:, _NEXT]
    )
    out = q + np.concatenate([dw[:, None], dv], axis=1)
    return out / np.sqrt(np.einsum("bi,bi->b", out, out))[:, None]


def free_rotate(
    q: np.ndarray, omega_body: np.ndarray, inertia: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """Advance torque-free rotation by h [s] (splitting described in the module docstring).

    Args:
        q: attitudes, unit quaternions body -> world, shape (B, 4).
        omega_body: angular velocities in the principal body frame [rad/s], shape (B, 3).
        inertia: principal moments [kg m^2], shape (B, 3).
        h: step [s].

    Returns:
        (q, omega_body) after the step, new arrays; q renormalised.
    """
    ell = omega_body * inertia  # body angular momentum [kg m^2/s]
    w, v = q[:, 0].copy(), q[:, 1:].copy()
    ell = ell.copy()
    for axis, tau in ((0, 0.5 * h), (1, 0.5 * h), (2, h), (1, 0.5 * h), (0, 0.5 * h)):
        i, j, k = _CYCLE[axis]
        theta = tau * ell[:, i] / inertia[:, i]
        c, s = np.cos(theta), np.sin(theta)
        # Body angular momentum rotates by -theta about e_i.
        lj, lk = ell[:, j], ell[:, k]
        ell[:, j], ell[:, k] = c * lj + s * lk, c * lk - s * lj
        # The body turns by +theta about its own axis e_i: q <- q * (cos, sin e_i) at theta / 2.
        c2, s2 = np.cos(0.5 * theta), np.sin(0.5 * theta)
        vi, vj, vk = v[:, i], v[:, j], v[:, k]
        w, v[:, i], v[:, j], v[:, k] = (
            w * c2 - vi * s2,
            w * s2 + vi * c2,
            vj * c2 + vk * s2,
            vk * c2 - vj * s2,
        )
    out = np.concatenate([w[:, None], v], axis=1)
    out /= np.sqrt(np.sum(out * out, axis=1, keepdims=True))
    return out, ell / inertia
