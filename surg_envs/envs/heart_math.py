"""The beating-heart task's maths on batches: one definition that the single env (``beating_heart.py``, batch of
one) and the native vector env (``surg_envs/vector/heart.py``, batch of N) both call, so that the two cannot drift
apart. Shapes: quaternions ``(..., 4)`` (w, x, y, z), positions ``(..., 3)``, rotation matrices ``(..., 3, 3)``.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from surg_envs.geometry import se3
from surg_envs.models import heart as tool
from surg_envs.physiology import batch_rotations as br
from surg_envs.physiology.heart_motion import HeartMotionModel
from surg_envs.tasks.heart_pose_cost import error_terms_batch
from surg_envs.tasks.reward_terms import remaining_steps  # noqa: F401 (shared with the trocar task envs)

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
    return se3.rotvec_from_quat(br.quat_mul(se3.quat_conj(q_e), br.quat_mul(se3.quat_conj(q_h), q_r)))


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


def reference_stage(schedule: str, t) -> tuple[np.ndarray, np.ndarray]:
    """Which reference holds at ``t``: ``(turned, reduced)`` booleans (fig4: E turned at 7 s, Delta reduced at
    14 s; constant: never)."""
    on = schedule == "fig4"
    if type(t) is float:  # one time: Python booleans
        return on and t >= FIG4_TURN_S - 1e-9, on and t >= FIG4_DELTA_S - 1e-9
    t = np.asarray(t, dtype=float)
    return on & (t >= FIG4_TURN_S - 1e-9), on & (t >= FIG4_DELTA_S - 1e-9)


# --- one env, Python floats: the batched functions above for a batch of one, bit for bit (the same IEEE operations
# in the same order; the matrix product and the trace by the same NumPy calls, the arc functions from NumPy), at a
# fraction of the cost of NumPy on arrays of one row; ``tests/test_heart_math_one.py`` checks the equality; the
# rotation of one quaternion is ``surg_envs.models.heart.rot_one`` ---------------------------------------------------


def relative_pose_one(q_h, p_h, q_r, p_r) -> tuple[np.ndarray, list]:
    """:func:`relative_pose` of one pair of poses: ``(R_r^h (3, 3) array, p_r^h list)``."""
    r_h = tool.rot_one(q_h)
    rt = np.array(r_h).T
    r_rel = rt @ np.array(tool.rot_one(q_r))
    d0, d1, d2 = p_r[0] - p_h[0], p_r[1] - p_h[1], p_r[2] - p_h[2]
    # einsum over the transposed view: a strided contraction, added in order
    p_rel = [r_h[0][i] * d0 + r_h[1][i] * d1 + r_h[2][i] * d2 for i in range(3)]
    return r_rel, p_rel


def position_error_one(r_rel: np.ndarray, p_rel, delta: float) -> list:
    """:func:`position_error` of one pose."""
    z = r_rel[:, 2].tolist()
    return [p_rel[i] - delta * z[i] for i in range(3)]


def rotation_error_one(q_e, q_h, q_r) -> list:
    """:func:`rotation_error` of one pose (quaternions as lists)."""
    ew, ex, ey, ez = q_e[0], -q_e[1], -q_e[2], -q_e[3]
    hw, hx, hy, hz = q_h[0], -q_h[1], -q_h[2], -q_h[3]
    w2, x2, y2, z2 = q_r
    rel = [hw * w2 - hx * x2 - hy * y2 - hz * z2, hw * x2 + hx * w2 + hy * z2 - hz * y2,
           hw * y2 - hx * z2 + hy * w2 + hz * x2, hw * z2 + hx * y2 - hy * x2 + hz * w2]
    w2, x2, y2, z2 = rel
    w, x, y, z = (ew * w2 - ex * x2 - ey * y2 - ez * z2, ew * x2 + ex * w2 + ey * z2 - ez * y2,
                  ew * y2 - ex * z2 + ey * w2 + ez * x2, ew * z2 + ex * y2 - ey * x2 + ez * w2)
    # se3.rotvec_from_quat, batched branch
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    angle = 2.0 * float(np.arctan2(s, w))
    k = angle / s if s > 1e-12 else 2.0
    return [k * x, k * y, k * z]


def pose_errors_one(q_h, p_h, q_r, p_r, delta: float, e: np.ndarray, k_p: float, k) -> dict[str, float]:
    """:func:`pose_errors` (Eq. 12) of one pose: floats."""
    r_rel, p_rel = relative_pose_one(q_h, p_h, q_r, p_r)
    e0, e1, e2 = position_error_one(r_rel, p_rel, delta)
    # error_terms_batch: the contiguous dot as (a0 b0 + a2 b2) + a1 b1, the column sums (strided) in order
    j_tran = 0.5 * k_p * ((e0 * e0 + e2 * e2) + e1 * e1)
    el, rl = e.tolist(), r_rel.tolist()
    cols = [el[0][i] * rl[0][i] + el[1][i] * rl[1][i] + el[2][i] * rl[2][i] for i in range(3)]
    kl = k.tolist() if type(k) is np.ndarray and k.shape == (3,) else np.broadcast_to(np.asarray(k, float), 3).tolist()
    j_rot = kl[0] * (1.0 - cols[0]) + kl[1] * (1.0 - cols[1]) + kl[2] * (1.0 - cols[2])
    cos_angle = (float(np.einsum("...ji,...ji->...", e, r_rel)) - 1.0) / 2.0
    return {"J_tran": j_tran, "J_rot": j_rot,
            "position_error_mm": math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) * 1e3,
            "orientation_error_deg": float(np.degrees(np.arccos(min(max(cos_angle, -1.0), 1.0))))}


@functools.cache
def one_row_forms_exact() -> bool:
    """Whether the one-row forms (``*_one`` here, in ``models/heart.py`` and :meth:`HeartMotionModel.pose_one`)
    equal the batched functions bit for bit on this machine: they hard-code the order in which this NumPy build
    adds small contractions (einsum), so they are compared once per process on 64 random rows (a different order
    shows on about a third of them); where they differ the single env evaluates batches of one instead (slower, and
    equal to the batched values too)."""
    rng = np.random.default_rng(20261216)
    n = 64
    q = rng.normal(size=(4, n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    p, w, v = rng.normal(size=(3, n, 3)) * [[[0.1]], [[5.0]], [[1.0]]]
    acc, inertia = rng.uniform(-50, 50, (n, 6)), np.array([1e-5, 2e-5, 3e-5])
    e = se3.quat_to_mat(q[2])
    delta, phases = rng.uniform(0, 0.05, n), rng.uniform(0, 1, (3, n))
    model = HeartMotionModel()
    force = tool.spatial_acceleration_force(q[0], p, w, v, acc, 0.05, inertia)
    twist = tool.tool_twist(q[0], p, w, v)
    q_heart, p_heart = model.pose(phases[0], phases[1], 0.5 + phases[2])
    rot = rotation_error(q[3], q[1], q[0])
    for i in range(n):
        args = (q[0, i].tolist(), p[i].tolist(), w[i].tolist(), v[i].tolist())
        one = pose_errors_one(q[1, i].tolist(), v[i].tolist(), *args[:2], float(delta[i]), e[i], 1e6, 2.0)
        batch = pose_errors(q[1, i:i + 1], v[i:i + 1], q[0, i:i + 1], p[i:i + 1], delta[i:i + 1], e[i], 1e6, 2.0)
        q1, p1 = model.pose_one(float(phases[0, i]), float(phases[1, i]), float(0.5 + phases[2, i]))
        if (tool.spatial_acceleration_force_one(*args, acc[i].tolist(), 0.05, inertia.tolist()) != force[i].tolist()
                or tool.tool_twist_one(*args) != twist[i].tolist() or any(one[k] != batch[k][0] for k in one)
                or q1.tolist() != q_heart[i].tolist() or p1.tolist() != p_heart[i].tolist()
                or rotation_error_one(q[3, i].tolist(), q[1, i].tolist(), args[0]) != rot[i].tolist()):
            return False
    return True
