"""The explicit synchronizing controller of Duindam & Sastry, Sec. IV (Eqs. 13-17); the cost J it descends (Eq. 12)
is the task's, in ``surg_envs/tasks/heart_pose_cost.py``.

Frames: 0 inertial, h the area of interest on the heart, r the tool ("robot"). Twists are ``(omega, v)``
(Eq. 4). ``H_r^h = H_h^{0,-1} H_r^0 = [r_x r_y r_z p]`` (Eq. 11).
"""

from __future__ import annotations

import numpy as np

from surg_envs.geometry import se3
from surg_envs.tasks.heart_pose_cost import error_function


def error_gradient(h_rel: np.ndarray, delta: float, e: np.ndarray, k_p: float, k: np.ndarray) -> np.ndarray:
    """Eq. 13: ``dJ = (sum_i k_i e_i^ r_i, k_p (p - Delta r_z))``, so that ``J_dot = dJ^T T_r^{h,h}``."""
    r, p = h_rel[:3, :3], h_rel[:3, 3]
    rot = sum(k[i] * se3.cross(e[:, i], r[:, i]) for i in range(3))
    return np.concatenate([rot, k_p * (p - delta * r[:, 2])])


def error_gradient_rate_matrix(h_rel: np.ndarray, delta: float, e: np.ndarray, k_p: float,
                               k: np.ndarray) -> np.ndarray:
    """Eq. 15: the 6x6 matrix ``D`` with ``d/dt (dJ) = D T_r^{h,h}``:
    ``[[-sum_i k_i e_i^ r_i^, 0], [-k_p (p^ - Delta r_z^), k_p I]]``."""
    r, p = h_rel[:3, :3], h_rel[:3, 3]
    d = np.zeros((6, 6))
    d[:3, :3] = -sum(k[i] * se3.hat(e[:, i]) @ se3.hat(r[:, i]) for i in range(3))
    d[3:, :3] = -k_p * (se3.hat(p) - delta * se3.hat(r[:, 2]))
    d[3:, 3:] = k_p * np.eye(3)
    return d


class SynchronizingController:
    """Eq. 16, the desired inertial acceleration of the tool:

    ``(dT_r^{0,0}/dt)_des = dT_h^{0,0}/dt - Ad_{H_h^0} K1 d/dt(dJ) + ad_{T_h^{0,0}} T_r^{0,h}
    - Ad_{H_h^0} K2 (T_r^{h,h} + K1 dJ)``

    (the second term is the time derivative of dJ, Eq. 15: the text rendering of Eq. 16 drops the dot; the
    Lyapunov derivation of Eq. 17 needs it), with ``T_r^{0,h} = T_r^{0,0} - T_h^{0,0}`` and
    ``T_r^{h,h} = Ad_{H_h^0}^{-1} T_r^{0,h}``. The Lyapunov function of Sec. IV-B,
    ``V = kappa1 J + 1/2 (T_r^{h,h} + K1 dJ)^T K2^{-1} (T_r^{h,h} + K1 dJ)``, uses ``kappa1 = 2 sigma_min(K1)``
    (the proof needs ``0 < kappa1 < 4 sigma_min(K1)``).

    Args:
        K1, K2: symmetric positive-definite 6x6 gains (or scalars / 6-vectors for diagonal gains).
        k_p: translational weight of J (1/m^2). k: rotational weights (k_x, k_y, k_z).
    """

    def __init__(self, K1=1.0, K2=1.0, k_p: float = 1.0, k=(1.0, 1.0, 1.0)):
        self.K1 = self._spd("K1", K1)
        self.K2 = self._spd("K2", K2)
        self.K2_inv = np.linalg.inv(self.K2)
        if not k_p > 0 or np.any(np.asarray(k, dtype=float) <= 0):
            raise ValueError(f"k_p and k_x, k_y, k_z must be > 0, got k_p={k_p}, k={k}")
        self.k_p, self.k = float(k_p), np.asarray(k, dtype=float).reshape(3)
        self.kappa1 = 2.0 * float(np.linalg.svd(self.K1, compute_uv=False).min())

    @staticmethod
    def _spd(name, value) -> np.ndarray:
        m = np.asarray(value, dtype=float)
        if m.ndim == 0:
            m = m * np.eye(6)
        elif m.shape == (6,):
            m = np.diag(m)
        if m.shape != (6, 6) or not np.allclose(m, m.T) or np.linalg.eigvalsh(m).min() <= 0:
            raise ValueError(f"{name} must be a symmetric positive-definite 6x6 matrix (or a positive scalar or "
                             f"6-vector), got {value!r}")
        return m

    def __call__(self, h_h: np.ndarray, t_h: np.ndarray, t_h_dot: np.ndarray, h_r: np.ndarray, t_r: np.ndarray,
                 delta: float, e: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Return ``(desired spatial acceleration of the tool, V, J)``.

        Args: heart pose ``H_h^0`` (4x4), twist ``T_h^{0,0}`` and its derivative; tool pose ``H_r^0`` and twist
        ``T_r^{0,0}``; desired ``Delta`` (m) and ``E`` (3x3).
        """
        ad_h = se3.adjoint(h_h)
        h_rel = se3.pose_inv(h_h) @ h_r
        t_rel0 = t_r - t_h  # T_r^{0,h}
        t_rel = np.linalg.solve(ad_h, t_rel0)  # T_r^{h,h}
        dj = error_gradient(h_rel, delta, e, self.k_p, self.k)
        dj_dot = error_gradient_rate_matrix(h_rel, delta, e, self.k_p, self.k) @ t_rel
        s = t_rel + self.K1 @ dj
        acc = t_h_dot - ad_h @ (self.K1 @ dj_dot) + se3.ad(t_h) @ t_rel0 - ad_h @ (self.K2 @ s)
        j = error_function(h_rel, delta, e, self.k_p, self.k)
        v = self.kappa1 * j + 0.5 * float(s @ self.K2_inv @ s)
        return acc, v, j
