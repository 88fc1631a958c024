"""Member axes and the rotation taking +Z onto a direction (quaternion and matrix forms).

Used by the exporters that place a unit prototype (tube, cylinder: axis +Z) on every member:
:mod:`nodes.export_usd` (instance quaternions) and :mod:`nodes.solids` (affine matrices).
"""
from __future__ import annotations

import numpy as np

__all__ = ["member_axes", "quat_matrix", "quat_rotate", "quat_z_to", "rot_z_to"]


def member_axes(V: np.ndarray, edges: np.ndarray):
    """End points and axes of the members: ``(a, b, axis = b - a, length)`` with a = V[edges[:, 0]],
    b = V[edges[:, 1]] (length in the unit of V). Zero-length members are a ValueError."""
    a, b = V[edges[:, 0]], V[edges[:, 1]]
    axis = b - a
    length = np.linalg.norm(axis, axis=1)
    if np.any(length <= 0):
        raise ValueError(f"{int(np.sum(length <= 0))} member(s) have zero length")
    return a, b, axis, length


def quat_z_to(d: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` rotating +Z onto the unit vectors ``d`` (m,3).

    Half-way construction q = (e_z x d, 1 + e_z . d)/|.| = (-d_y, d_x, 0, 1 + d_z)/|.| for d_z >= 0.
    For d_z < 0, where 1 + d_z loses precision, q = r p with p = (1, 0, 0, 0) the half turn about x
    (e_z -> -e_z) and r = ((-e_z) x d, 1 - d_z)/|.| = (d_y, -d_x, 0, 1 - d_z)/|.| (-e_z -> d);
    the product r p = (r_w, 0, -r_y, -r_x) in (x, y, z, w) order."""
    d = np.asarray(d, float)
    zero = np.zeros(len(d))
    up = np.c_[-d[:, 1], d[:, 0], zero, 1.0 + d[:, 2]]
    down = np.c_[1.0 - d[:, 2], zero, d[:, 0], -d[:, 1]]
    q = np.where((d[:, 2] >= 0)[:, None], up, down)
    return q / np.linalg.norm(q, axis=1)[:, None]


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (m,3) by unit quaternions q (m,4) in (x, y, z, w) order."""
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (m,3,3) of unit quaternions q (m,4) in (x, y, z, w) order (R v = q v q*)."""
    x, y, z, w = (np.asarray(q, float)[:, i] for i in range(4))
    R = np.empty((len(x), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    return R


def rot_z_to(d: np.ndarray) -> np.ndarray:
    """Rotation matrices (m,3,3) taking +Z onto the unit vectors d (m,3): the matrices of
    :func:`quat_z_to` (robust near -Z)."""
    return quat_matrix(quat_z_to(d))
