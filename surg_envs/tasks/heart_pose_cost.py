"""The beating-heart task's cost: Duindam & Sastry's error function J (Eq. 12).

It scores the env (reward ``-J``) and is what the synchronizing controller descends (its gradient, Eqs. 13-15,
lives with the controller in ``baselines/heart/sync_controller.py``). Frames: ``H_r^h = [r_x r_y r_z p]`` is the
tool pose relative to the area of interest on the heart (Eq. 11).
"""

from __future__ import annotations

import numpy as np


def error_terms(h_rel: np.ndarray, delta: float, e: np.ndarray, k_p: float, k) -> tuple[float, float]:
    """The two parts of Eq. 12 for ``H_r^h = h_rel``: ``(J_tran, J_rot) = (1/2 k_p |p - Delta r_z|^2,
    sum_i k_i (1 - e_i^T r_i))``."""
    r, p = h_rel[:3, :3], h_rel[:3, 3]
    j_tran, j_rot = error_terms_batch(r, p - delta * r[:, 2], e, k_p, k)
    return float(j_tran), float(j_rot)


def error_terms_batch(r: np.ndarray, err: np.ndarray, e: np.ndarray, k_p: float, k) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 12's two parts over a batch: ``r`` the rotations ``R_r^h`` ``(..., 3, 3)``, ``err = p - Delta r_z``
    ``(..., 3)``, ``e`` the desired ``E`` (broadcast): ``(1/2 k_p |err|^2, sum_i k_i (1 - e_i^T r_i))``."""
    j_tran = 0.5 * k_p * np.einsum("...i,...i->...", err, err)
    j_rot = np.sum(np.asarray(k, dtype=float) * (1.0 - np.einsum("...ji,...ji->...i", e, r)), axis=-1)
    return j_tran, j_rot


def error_function(h_rel: np.ndarray, delta: float, e: np.ndarray, k_p: float, k) -> float:
    """Eq. 12: ``J = 1/2 k_p |p - Delta r_z|^2 + sum_i k_i (1 - e_i^T r_i)``."""
    return sum(error_terms(h_rel, delta, e, k_p, k))
