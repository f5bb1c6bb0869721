"""Rigid-motion math on NumPy arrays (no other dependency): unit quaternions, SO(3) exponential/log, SE(3)
homogeneous matrices, twists and adjoints in the notation of Duindam & Sastry, Sec. II.

Quaternions are ``(w, x, y, z)`` with the Hamilton product, ``quat_mul(q, p) <-> R(q) R(p)``. The paper's Grassman
product of Eq. 3, ``(q0, q) o (p0, p) = (q0 p0 - q.p, q0 p + p0 q + p x q)``, is the Hamilton product with its
arguments swapped: ``q o p = quat_mul(p, q)``. So the paper's ``Q = Q_h o Q_d`` (Eq. 9) is ``quat_mul(Q_d, Q_h)``,
the quaternion of ``R_d R_h`` (Eq. 7).

A twist is ``T = (omega, v)`` (Eq. 4, angular part first). For a pose ``H_b^a`` the twist ``T_b^{a,a}`` (``c = a``
in Eq. 5) has ``omega`` the angular velocity in frame a and ``v = p_dot - omega x p``.

Functions accept leading batch dimensions where that is natural.
"""

from __future__ import annotations

import math

import numpy as np


def hat(w: np.ndarray) -> np.ndarray:
    """The skew matrix ``w^`` with ``w^ x = w x x`` (batched over leading dims)."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` (batched); faster than ``np.cross`` for small arrays."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.ndim == 1 and b.ndim == 1:
        a0, a1, a2 = a.tolist()
        b0, b1, b2 = b.tolist()
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    a, b = np.broadcast_arrays(a, b)
    out = np.empty(a.shape)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def quat_mul(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Hamilton product ``q * p`` (quaternion of ``R(q) R(p)``)."""
    q, p = np.asarray(q, dtype=float), np.asarray(p, dtype=float)
    if q.ndim == 1 and p.ndim == 1:
        w1, x1, y1, z1 = q.tolist()
        w2, x2, y2, z2 = p.tolist()
        return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                         w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
    w1, x1, y1, z1 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    w2, x2, y2, z2 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def quat_normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        return q / math.sqrt(float(q @ q))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_canonical(q: np.ndarray) -> np.ndarray:
    """The sign of ``q`` with ``w >= 0`` (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        return -q if q[0] < 0 else q
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    q = quat_normalize(q)
    if q.ndim == 1:
        w, x, y, z = q.tolist()
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def mat_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrix to unit quaternion (w >= 0), numerically stable (Shepperd's method), batched."""
    r = np.asarray(r, dtype=float)
    if r.ndim == 2:
        return _mat_to_quat_single(r)
    flat = r.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        out[i] = _mat_to_quat_single(m)
    return out.reshape(r.shape[:-2] + (4,))


def _mat_to_quat_single(m: np.ndarray) -> np.ndarray:
    """Shepperd's method for one 3x3 rotation matrix."""
    (a, b, c), (d, e, f), (g, h, i) = np.asarray(m, dtype=float).tolist()
    tr = a + e + i
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (h - f) / s, (c - g) / s, (d - b) / s]
    elif a > e and a > i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        q = [(h - f) / s, 0.25 * s, (b + d) / s, (c + g) / s]
    elif e > i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        q = [(c - g) / s, (b + d) / s, 0.25 * s, (f + h) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + i - a - e)
        q = [(d - b) / s, (c + g) / s, (f + h) / s, 0.25 * s]
    return quat_canonical(quat_normalize(np.array(q)))


def quat_from_rotvec(r: np.ndarray) -> np.ndarray:
    """Exponential coordinates (axis * angle, rad) to unit quaternion."""
    r = np.asarray(r, dtype=float)
    if r.ndim == 1:
        x, y, z = r.tolist()
        theta = math.sqrt(x * x + y * y + z * z)
        k = math.sin(0.5 * theta) / theta if theta > 1e-12 else 0.5 - theta**2 / 48.0
        return np.array([math.cos(0.5 * theta), k * x, k * y, k * z])
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * theta
    # sin(theta/2)/theta, with its limit 1/2 at 0
    k = np.where(theta > 1e-12, np.sin(half) / np.where(theta > 1e-12, theta, 1.0), 0.5 - theta**2 / 48.0)
    return np.concatenate([np.cos(half), k * r], axis=-1)


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternion to exponential coordinates (angle in [0, pi])."""
    q = quat_canonical(quat_normalize(q))
    if q.ndim == 1:
        w, x, y, z = q.tolist()
        s = math.sqrt(x * x + y * y + z * z)
        k = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0
        return np.array([k * x, k * y, k * z])
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return k * v


def exp_so3(r: np.ndarray) -> np.ndarray:
    return quat_to_mat(quat_from_rotvec(r))


def log_so3(m: np.ndarray) -> np.ndarray:
    return rotvec_from_quat(mat_to_quat(m))


def rotation_angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle (rad) of the rotation between two unit quaternions (atan2 form: accurate for tiny angles too)."""
    rel = quat_mul(quat_conj(quat_normalize(q1)), quat_normalize(q2))
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def mat_rotation_angle(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of ``ra^T rb`` for rotation matrices (batched), from the trace ``cos a = (tr - 1) / 2``
    (clipped); prefer :func:`rotation_angle` on quaternions for angles below ~1e-7 rad."""
    tr = np.einsum("...ji,...ji->...", np.asarray(ra, dtype=float), np.asarray(rb, dtype=float))
    return np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))


def pose(r: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Homogeneous matrix of Eq. 1 from a rotation matrix and a position."""
    r, p = np.asarray(r, dtype=float), np.asarray(p, dtype=float)
    h = np.zeros(r.shape[:-2] + (4, 4))
    h[..., :3, :3] = r
    h[..., :3, 3] = p
    h[..., 3, 3] = 1.0
    return h


def pose_inv(h: np.ndarray) -> np.ndarray:
    r = np.swapaxes(h[..., :3, :3], -1, -2)
    return pose(r, -np.einsum("...ij,...j->...i", r, h[..., :3, 3]))


def adjoint(h: np.ndarray) -> np.ndarray:
    """``Ad_H = [[R, 0], [p^ R, R]]`` for twists ``(omega, v)`` (Sec. II)."""
    r, p = h[..., :3, :3], h[..., :3, 3]
    out = np.zeros(h.shape[:-2] + (6, 6))
    out[..., :3, :3] = r
    out[..., 3:, 3:] = r
    out[..., 3:, :3] = hat(p) @ r
    return out


def ad(t: np.ndarray) -> np.ndarray:
    """``ad_T = [[omega^, 0], [v^, omega^]]`` (Sec. II)."""
    t = np.asarray(t, dtype=float)
    out = np.zeros(t.shape[:-1] + (6, 6))
    wh = hat(t[..., :3])
    out[..., :3, :3] = wh
    out[..., 3:, 3:] = wh
    out[..., 3:, :3] = hat(t[..., 3:])
    return out


def twist_from_motion(p: np.ndarray, p_dot: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``T_b^{a,a} = (omega, p_dot - omega x p)`` for a frame at ``p`` moving with ``p_dot`` and angular velocity
    ``omega`` (all in frame a)."""
    return np.concatenate([omega, p_dot - cross(omega, p)], axis=-1)


def twist_dot_from_motion(p, p_dot, p_ddot, omega, omega_dot) -> np.ndarray:
    """Time derivative of :func:`twist_from_motion`: ``(omega_dot, p_ddot - omega_dot x p - omega x p_dot)``."""
    return np.concatenate([omega_dot, p_ddot - cross(omega_dot, p) - cross(omega, p_dot)], axis=-1)


def quat_angular_velocity(q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """Spatial angular velocity of a unit quaternion trajectory: ``omega = 2 vec(q_dot * conj(q))``."""
    return 2.0 * quat_mul(q_dot, quat_conj(q))[..., 1:]


def quat_angular_acceleration(q: np.ndarray, q_ddot: np.ndarray) -> np.ndarray:
    """``omega_dot = 2 vec(q_ddot * conj(q))`` (the ``q_dot * conj(q_dot)`` term is a scalar for unit q)."""
    return 2.0 * quat_mul(q_ddot, quat_conj(q))[..., 1:]


def rot_z(angle: float) -> np.ndarray:
    """Rotation matrix about z by ``angle`` (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def compose_pose(q_d: np.ndarray, p_d: np.ndarray, q_h: np.ndarray, p_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Duindam & Sastry, Eq. 7: the group product ``H_h^0 = H_d^0 H_h^d`` of two poses given as (quaternion,
    position): ``q = q_d * q_h``, ``p = p_d + R(q_d) p_h`` (batched over leading dimensions)."""
    return quat_mul(q_d, q_h), p_d + np.einsum("...ij,...j->...i", quat_to_mat(q_d), p_h)


# --- left/right multiplication matrices of the Hamilton product: q * p = quat_left(q) p = quat_right(p) q -----
def quat_left(q: np.ndarray) -> np.ndarray:
    """The 4x4 matrix ``L(q)`` with ``quat_mul(q, p) = L(q) p`` (batched)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, -z, y], -1),
                     np.stack([y, z, w, -x], -1), np.stack([z, -y, x, w], -1)], -2)


def quat_right(p: np.ndarray) -> np.ndarray:
    """The 4x4 matrix ``R(p)`` with ``quat_mul(q, p) = R(p) q`` (batched)."""
    w, x, y, z = np.moveaxis(np.asarray(p, dtype=float), -1, 0)
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, z, -y], -1),
                     np.stack([y, -z, w, x], -1), np.stack([z, y, -x, w], -1)], -2)


def quat_hemisphere(quats: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Flip quaternions ``(n, 4)`` to the hemisphere of ``ref`` (q and -q are the same rotation)."""
    s = np.sign(quats @ ref)
    s[s == 0] = 1.0
    return quats * s[:, None]
