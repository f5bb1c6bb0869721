"""Tiny SO(3) helpers in plain NumPy for the physiology modules that must not depend on the geometry package.

Quaternions are ``(w, x, y, z)`` with the Hamilton product (the project's convention), so that
``quat_mul(q, p) <-> R(q) R(p)``. All functions broadcast over leading axes.
"""

from __future__ import annotations

import numpy as np


def hat(w: np.ndarray) -> np.ndarray:
    """Skew matrix ``[w]_x`` with ``[w]_x v = w x v``; shape (..., 3) -> (..., 3, 3)."""
    w = np.asarray(w, dtype=float)
    z = np.zeros(w.shape[:-1])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1),
                     np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def exp_rotvec(r: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``R = I + sin(a)/a [r] + (1 - cos(a))/a^2 [r]^2`` with ``a = |r|`` (series near 0)."""
    r = np.asarray(r, dtype=float)
    a = np.linalg.norm(r, axis=-1)[..., None, None]
    small = a < 1e-8
    a_safe = np.where(small, 1.0, a)
    s = np.where(small, 1.0 - a**2 / 6.0, np.sin(a_safe) / a_safe)
    c = np.where(small, 0.5 - a**2 / 24.0, (1.0 - np.cos(a_safe)) / a_safe**2)
    k = hat(r)
    return np.eye(3) + s * k + c * (k @ k)


def log_rot(m: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (angle in [0, pi]), via the quaternion for numerical robustness."""
    return rotvec_from_quat(mat_to_quat(m))


def quat_mul(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Hamilton product ``q p``."""
    q, p = np.asarray(q, dtype=float), np.asarray(p, dtype=float)
    w1, v1 = q[..., :1], q[..., 1:]
    w2, v2 = p[..., :1], p[..., 1:]
    return np.concatenate([w1 * w2 - np.sum(v1 * v2, -1, keepdims=True),
                           w1 * v2 + w2 * v1 + np.cross(v1, v2)], -1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., :1], -q[..., 1:]], -1)


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix: the eigenvector of Bar-Itzhack's symmetric 4x4 matrix
    (robust for every angle, and a least-squares projection for slightly non-orthonormal input)."""
    m = np.asarray(m, dtype=float)
    xx, xy, xz = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    yx, yy, yz = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    zx, zy, zz = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    k = np.stack([np.stack([xx + yy + zz, zy - yz, xz - zx, yx - xy], -1),
                  np.stack([zy - yz, xx - yy - zz, xy + yx, xz + zx], -1),
                  np.stack([xz - zx, xy + yx, yy - xx - zz, yz + zy], -1),
                  np.stack([yx - xy, xz + zx, yz + zy, zz - xx - yy], -1)], -2) / 3.0
    _, vecs = np.linalg.eigh(k)
    q = vecs[..., :, -1]
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def quat_from_rotvec(r: np.ndarray) -> np.ndarray:
    r = np.asarray(r, dtype=float)
    a = np.linalg.norm(r, axis=-1, keepdims=True)
    small = a < 1e-8
    s = np.where(small, 0.5 - a**2 / 48.0, np.sin(0.5 * a) / np.where(small, 1.0, a))
    return np.concatenate([np.cos(0.5 * a), s * r], -1)


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    a = 2.0 * np.arctan2(s, q[..., :1])
    small = s < 1e-12
    return np.where(small, 2.0 * v, v * a / np.where(small, 1.0, s))


def rotation_angle(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of ``ra^T rb`` for rotation matrices, from the trace (clipped)."""
    tr = np.einsum("...ji,...ji->...", ra, rb)
    return np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
