"""``se3.quat_to_mat`` and ``se3.quat_mul`` for batches of quaternions ``(N, 4)``, bit for bit, in a few NumPy calls:
every entry is the same IEEE products and sums in the same order as ``se3``'s batched branch, taken from one outer
product ``q_a p_b`` instead of ~30 separate column operations (the native heart vector env's per-step poses:
``surg_envs/vector/heart.py``, ``physiology/batch_signals.py``). ``tests/test_lazy_signals.py`` checks the equality.
"""

from __future__ import annotations

import numpy as np

from surg_envs.geometry import se3

# quat_to_mat: entry (i, j) = 2 (q_a q_b + s q_c q_d), minus from 1 on the diagonal (flat outer-product indices)
_MAT_A = np.array([2 * 4 + 2, 1 * 4 + 2, 1 * 4 + 3, 1 * 4 + 2, 1 * 4 + 1, 2 * 4 + 3, 1 * 4 + 3, 2 * 4 + 3, 1 * 4 + 1])
_MAT_B = np.array([3 * 4 + 3, 0 * 4 + 3, 0 * 4 + 2, 0 * 4 + 3, 3 * 4 + 3, 0 * 4 + 1, 0 * 4 + 2, 0 * 4 + 1, 2 * 4 + 2])
_MAT_S = np.array([1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0])
_DIAG = np.array([0, 4, 8])
# quat_mul: component c = t0 + t1 + t2 + t3 (left to right), t = sign q1_a q2_b
_MUL = [[(0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, -1)],
        [(0, 1, 1), (1, 0, 1), (2, 3, 1), (3, 2, -1)],
        [(0, 2, 1), (1, 3, -1), (2, 0, 1), (3, 1, 1)],
        [(0, 3, 1), (1, 2, 1), (2, 1, -1), (3, 0, 1)]]
_MUL_I = np.array([[4 * a + b for a, b, _ in row] for row in _MUL]).T  # (term, component)
_MUL_S = np.array([[float(s) for _, _, s in row] for row in _MUL]).T


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """``se3.quat_to_mat`` of ``(N, 4)`` quaternions, bit for bit (other shapes: ``se3.quat_to_mat``)."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2:
        return se3.quat_to_mat(q)
    q = se3.quat_normalize(q)  # the same call on the same array: the same norm
    p = (q[:, :, None] * q[:, None, :]).reshape(-1, 16)
    m = 2 * (p.take(_MAT_A, axis=1) + _MAT_S * p.take(_MAT_B, axis=1))  # a + (-b) is a - b exactly
    m[:, _DIAG] = 1 - m[:, _DIAG]
    return np.ascontiguousarray(m).reshape(-1, 3, 3)  # se3's layout (later sums depend on it)


def quat_mul(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``se3.quat_mul`` of ``(N, 4)`` quaternions, bit for bit (other shapes: ``se3.quat_mul``)."""
    q, p = np.asarray(q, dtype=float), np.asarray(p, dtype=float)
    if q.ndim != 2 or q.shape != p.shape:
        return se3.quat_mul(q, p)
    t = (q[:, :, None] * p[:, None, :]).reshape(-1, 16).take(_MUL_I, axis=1) * _MUL_S  # (N, term, component)
    return np.ascontiguousarray(t[:, 0] + t[:, 1] + t[:, 2] + t[:, 3])  # se3's layout (later sums depend on it)


def compose_pose(q_d: np.ndarray, p_d: np.ndarray, q_h: np.ndarray, p_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``se3.compose_pose`` (Eq. 7's group product) of ``(N, ...)`` batches, bit for bit."""
    return quat_mul(q_d, q_h), p_d + np.einsum("...ij,...j->...i", quat_to_mat(q_d), p_h)
