"""The beating-heart task's maths on batches: one definition that the single env (``beating_heart.py``, batch of
one) and the native vector env (``surg_envs/vector/heart.py``, batch of N) both call, so that the two cannot drift
apart. Shapes: quaternions ``(..., 4)`` (w, x, y, z), positions ``(..., 3)``, rotation matrices ``(..., 3, 3)``.
"""

from __future__ import annotations

import math

import numpy as np

from surg_envs.geometry import se3
from surg_envs.tasks.heart_pose_cost import error_terms_batch

DEG = math.pi / 180.0
#: fig. 4 reference schedule (Duindam & Sastry, Sec. V): E turned 90 deg about the normal at 7 s, Delta reduced at
#: 14 s
FIG4_TURN_S, FIG4_DELTA_S = 7.0, 14.0


def relative_pose(q_h, p_h, q_r, p_r, r_h=None, r_r=None) -> tuple[np.ndarray, np.ndarray]:
    """``H_r^h = (H_h^0)^{-1} H_r^0`` (Eq. 11) from ``(quat, pos)`` poses: ``(R_r^h, p_r^h)`` (``r_h``, ``r_r``:
    the rotation matrices if already computed)."""
    rt = np.swapaxes(se3.quat_to_mat(q_h) if r_h is None else r_h, -1, -2)
    return rt @ (se3.quat_to_mat(q_r) if r_r is None else r_r), np.einsum("...ij,...j->...i", rt,
                                                                          np.asarray(p_r) - p_h)


def position_error(r_rel, p_rel, delta) -> np.ndarray:
    """``p - Delta r_z`` of Eq. 12 (``delta`` of shape ``(...)``)."""
    return p_rel - np.asarray(delta, dtype=float)[..., None] * r_rel[..., :, 2]


def rotation_error(q_e, q_h, q_r) -> np.ndarray:
    """Rotation vector of ``E^T R_r^h`` (``R_r^h = R_h^T R_r``), from quaternions."""
    return se3.rotvec_from_quat(se3.quat_mul(se3.quat_conj(q_e), se3.quat_mul(se3.quat_conj(q_h), q_r)))


def pose_errors(q_h, p_h, q_r, p_r, delta, e, k_p: float, k, r_h=None, r_r=None) -> dict[str, np.ndarray]:
    """Eq. 12 against the true heart pose: ``J_tran``, ``J_rot``, the position error (mm) and the angle of
    ``E^T R_r^h`` (deg), batched."""
    r_rel, p_rel = relative_pose(q_h, p_h, q_r, p_r, r_h, r_r)
    err = position_error(r_rel, p_rel, delta)
    j_tran, j_rot = error_terms_batch(r_rel, err, e, k_p, k)
    cos_angle = (np.einsum("...ji,...ji->...", e, r_rel) - 1.0) / 2.0
    return {"J_tran": j_tran, "J_rot": j_rot, "position_error_mm": np.linalg.norm(err, axis=-1) * 1e3,
            "orientation_error_deg": np.degrees(np.arccos(np.clip(cos_angle, -1.0, 1.0)))}


def reward_terms(form: str, j_tran, j_rot, remaining, j_runaway: float) -> dict:
    """The reward terms: ``eq12`` gives ``J_tran``, ``J_rot`` and ``remaining * J(runaway)``; ``log`` gives
    ``log(1 + .)`` of each J and ``remaining * log(1 + J(runaway))`` (``remaining``: control steps left to the
    horizon on a terminating step, else 0)."""
    if form == "log":
        return {"position": np.log1p(j_tran), "orientation": np.log1p(j_rot),
                "termination": remaining * math.log1p(j_runaway)}
    return {"position": j_tran, "orientation": j_rot, "termination": remaining * j_runaway}


def remaining_steps(horizon_s: float, t, control_dt: float):
    """Control steps left to the horizon at time ``t`` (a terminating step's charge), ``max(0, round(.))``."""
    return np.maximum(0.0, np.round((horizon_s - np.asarray(t, dtype=float)) / control_dt))


def reference_stage(schedule: str, t) -> tuple[np.ndarray, np.ndarray]:
    """Which reference holds at ``t``: ``(turned, reduced)`` booleans (fig4: E turned at 7 s, Delta reduced at
    14 s; constant: never)."""
    t = np.asarray(t, dtype=float)
    on = schedule == "fig4"
    return on & (t >= FIG4_TURN_S - 1e-9), on & (t >= FIG4_DELTA_S - 1e-9)
