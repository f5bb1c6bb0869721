"""The trocar arm's task maths on arrays with a leading batch dimension, shared by the single env and the native
vector env (``surg_envs/vector/``).

Every function takes ``(N, ...)`` arrays (the single env passes ``N = 1``) and is written so that the single env's
results stay bit-identical to the per-env code it replaced (component sums in a fixed order, ``matmul`` dot
products, the scalar ``math.hypot`` path for one wrench): the frozen goldens (``tests/test_golden.py``) guard that.
The physics queries that feed them (the F/T wrench, ``J_N``, the tip's pose and twist) come from MuJoCo: the single
env reads them from its ``MjData``, the vector env from sensor rows recorded by ``mujoco.rollout``.
"""

from __future__ import annotations

import math

import numpy as np

#: termination reasons by code (0: none), in the order they are tested (the first that holds wins)
TERMINATION_REASONS = ("", "trocar_closure", "lateral_force_limit", "joint_limit", "depth_limit", "singularity")


def dot_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of ``(N, k)`` arrays (the same BLAS kernel as a 1-D ``a @ b``, so bit-identical)."""
    return np.matmul(a[:, None, :], b[:, :, None])[:, 0, 0]


def lateral_force(ft: np.ndarray):
    """``|f_xy|`` of a wrench ``(fx, fy, fz, ...)``: one wrench (1-D) gives a float (``math.hypot``), a batch
    ``(N, 6)`` an ``(N,)`` array (``np.hypot``; both are the correctly rounded hypotenuse to within 1 ulp)."""
    if ft.ndim == 1:
        return math.hypot(ft[0], ft[1])
    return np.hypot(ft[:, 0], ft[:, 1])


def saturate_joint_velocity(qdot: np.ndarray, limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale each row of joint velocities ``(N, 6)`` down together (direction kept) where one exceeds its limit;
    return the commands and the ``(N,)`` saturated flags."""
    ratio = (np.abs(qdot) / limit).max(axis=1)
    saturated = ratio > 1.0
    out = qdot.copy()
    out[saturated] = qdot[saturated] / ratio[saturated, None]
    return out, saturated


def solve_tip_twist(jac: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """Eq. 4's ``J_N^{-1}`` over a batch: joint velocities ``(N, 6)`` giving the tip twists ``(N, 6)`` (F_c) for
    natural Jacobians ``(N, 6, 6)`` (one LU solve per env inside LAPACK; the single env uses MuJoCo's Cholesky of
    ``J^T J``, the same solution for a non-singular ``J``)."""
    return np.linalg.solve(jac, twist[:, :, None])[:, :, 0]


def natural_jacobian(tip_pos: np.ndarray, tip_rot: np.ndarray, anchors: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """``J_N`` ``(N, 6, 6)``: the tip twist in F_c per arm joint velocity, for hinge joints with world anchors and
    axes ``(N, 6, 3)``, the tip position ``(N, 3)`` and rotation ``(N, 3, 3)`` (columns x_c, y_c, z_c). Column j is
    ``R^T (a_j x (p - o_j), a_j)``, what ``mj_jacSite`` rotated into F_c gives."""
    lin = np.cross(axes, tip_pos[:, None, :] - anchors)  # (N, 6, 3)
    rt = np.swapaxes(tip_rot, 1, 2)
    jac = np.empty((tip_pos.shape[0], 6, 6))
    jac[:, :3] = rt @ np.swapaxes(lin, 1, 2)
    jac[:, 3:] = rt @ np.swapaxes(axes, 1, 2)
    return jac


def closure_error(incision: np.ndarray, tip: np.ndarray, z_axis: np.ndarray):
    """Distance from the incision point to the shaft axis (m): the trocar constraint's violation. One env (1-D
    inputs) gives a float computed in Python floats, a batch ``(N, 3)`` an ``(N,)`` array (the difference of squares
    cancels, so the two paths agree to ~1e-14 m, not bit for bit)."""
    if incision.ndim == 1:  # the difference on floats: the same subtractions as NumPy's
        (x0, x1, x2), (t0, t1, t2) = incision.tolist(), tip.tolist()
        r, a = (x0 - t0, x1 - t1, x2 - t2), z_axis.tolist()
        dot = r[0] * a[0] + r[1] * a[1] + r[2] * a[2]
        return math.sqrt(max(0.0, r[0] ** 2 + r[1] ** 2 + r[2] ** 2 - dot * dot))
    r = incision - tip
    dot = r[:, 0] * z_axis[:, 0] + r[:, 1] * z_axis[:, 1] + r[:, 2] * z_axis[:, 2]
    return np.sqrt(np.maximum(0.0, r[:, 0] ** 2 + r[:, 1] ** 2 + r[:, 2] ** 2 - dot * dot))


def compensate_tool_weight(wrench: np.ndarray, ft_rot: np.ndarray, weight: np.ndarray, com: np.ndarray,
                           ft_pos: np.ndarray) -> np.ndarray:
    """Remove the instrument's weight ``m g`` (world, 3) acting at its centre of mass ``com`` ``(N, 3)`` from a
    sensor-frame wrench ``(N, 6)`` (force; torque about the sensor origin ``ft_pos``), in place; ``ft_rot`` is the
    sensor frame ``(N, 3, 3)``. A tared F/T sensor's tool-weight compensation."""
    rt = np.swapaxes(ft_rot, 1, 2)
    w = (rt @ weight)
    c = (rt @ (com - ft_pos)[:, :, None])[:, :, 0]
    wrench[:, :3] -= w
    wrench[:, 3] -= c[:, 1] * w[:, 2] - c[:, 2] * w[:, 1]
    wrench[:, 4] -= c[:, 2] * w[:, 0] - c[:, 0] * w[:, 2]
    wrench[:, 5] -= c[:, 0] * w[:, 1] - c[:, 1] * w[:, 0]
    return wrench


def termination_codes(closure: np.ndarray, closure_limit: float | None, lateral: np.ndarray, hard_force_limit: float,
                      q: np.ndarray, q_low: np.ndarray, q_high: np.ndarray, depth: np.ndarray,
                      depth_end: tuple[float, float], abs_det: np.ndarray, min_det: float) -> np.ndarray:
    """Index into :data:`TERMINATION_REASONS` ``(N,)`` of the first end condition that holds (0: none)."""
    code = np.zeros(len(lateral), dtype=np.int64)
    code[abs_det < min_det] = 5
    code[~((depth_end[0] <= depth) & (depth <= depth_end[1]))] = 4
    code[((q < q_low) | (q > q_high)).any(axis=1)] = 3
    code[lateral > hard_force_limit] = 2
    if closure_limit is not None:
        code[~(closure <= closure_limit)] = 1
    return code


def arm_reward_terms(lateral: np.ndarray, force_limit: float, action: np.ndarray,
                     prev_action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``lateral_force = (|f_xy| / force_limit)^2`` and ``action_rate`` = mean of ``(a_t - a_{t-1})^2`` over the 6
    action components, each ``(N,)``; a float ``lateral`` (one env) is squared in Python floats (``pow``, which
    differs from NumPy's ``x * x`` in the last bit for ~0.1 % of values)."""
    da = action - prev_action
    return (lateral / force_limit) ** 2, dot_rows(da, da) / 6.0


def tracking_term(achieved: np.ndarray, commanded: np.ndarray, inv_scale: np.ndarray) -> np.ndarray:
    """Mean over the 4 command components of ``((W - W*) / scale)^2`` ``(N,)``."""
    e = (achieved - commanded) * inv_scale
    return dot_rows(e, e) * 0.25


def mat2quat(mat: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(N, 4)`` (w, x, y, z) of rotation matrices ``(N, 9)`` (row-major), by the largest of
    ``|w|, |x|, |y|, |z|`` as ``mju_mat2Quat`` does."""
    m = mat
    n = len(m)
    q = np.empty((n, 4))
    tr = m[:, 0] + m[:, 4] + m[:, 8]
    b0 = tr > 0
    b1 = ~b0 & (m[:, 0] > m[:, 4]) & (m[:, 0] > m[:, 8])
    b2 = ~b0 & ~b1 & (m[:, 4] > m[:, 8])
    b3 = ~(b0 | b1 | b2)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = 0.5 * np.sqrt(np.maximum(1 + m[:, 0] + m[:, 4] + m[:, 8], 0.0))
        q[b0, 0] = s[b0]
        q[b0, 1] = (0.25 * (m[b0, 7] - m[b0, 5])) / s[b0]
        q[b0, 2] = (0.25 * (m[b0, 2] - m[b0, 6])) / s[b0]
        q[b0, 3] = (0.25 * (m[b0, 3] - m[b0, 1])) / s[b0]
        s = 0.5 * np.sqrt(np.maximum(1 + m[:, 0] - m[:, 4] - m[:, 8], 0.0))
        q[b1, 1] = s[b1]
        q[b1, 0] = (0.25 * (m[b1, 7] - m[b1, 5])) / s[b1]
        q[b1, 2] = (0.25 * (m[b1, 1] + m[b1, 3])) / s[b1]
        q[b1, 3] = (0.25 * (m[b1, 2] + m[b1, 6])) / s[b1]
        s = 0.5 * np.sqrt(np.maximum(1 - m[:, 0] + m[:, 4] - m[:, 8], 0.0))
        q[b2, 2] = s[b2]
        q[b2, 0] = (0.25 * (m[b2, 2] - m[b2, 6])) / s[b2]
        q[b2, 1] = (0.25 * (m[b2, 1] + m[b2, 3])) / s[b2]
        q[b2, 3] = (0.25 * (m[b2, 5] + m[b2, 7])) / s[b2]
        s = 0.5 * np.sqrt(np.maximum(1 - m[:, 0] - m[:, 4] + m[:, 8], 0.0))
        q[b3, 3] = s[b3]
        q[b3, 0] = (0.25 * (m[b3, 3] - m[b3, 1])) / s[b3]
        q[b3, 1] = (0.25 * (m[b3, 2] + m[b3, 6])) / s[b3]
        q[b3, 2] = (0.25 * (m[b3, 5] + m[b3, 7])) / s[b3]
    return q / np.sqrt(dot_rows(q, q))[:, None]


def positive_w(quat: np.ndarray) -> np.ndarray:
    """Quaternions ``(N, 4)`` with ``w >= 0`` (q and -q are the same rotation)."""
    return np.where(quat[:, :1] >= 0, quat, -quat)


def safety_cost(lateral: np.ndarray, force_limit: float) -> np.ndarray:
    """The safety cost ``(N,)``: 1.0 where the lateral force is above ``force_limit``, else 0.0."""
    return np.where(lateral > force_limit, 1.0, 0.0)


def noise_size(ft_noisy: bool, joint_position_std: float, joint_velocity_std: float) -> int:
    """Standard normals one observation draws: 6 for the F/T noise, 6 per noisy joint block (in that order)."""
    return 6 * (bool(ft_noisy) + (joint_position_std > 0) + (joint_velocity_std > 0))


def write_ft_reading(obs: np.ndarray, sl: dict, ft: np.ndarray, bias: np.ndarray, std: np.ndarray, noisy: bool,
                     normals: np.ndarray) -> None:
    """Write the F/T reading ``ft + bias + noise`` ``(N, 6)`` into observations ``obs`` ``(N, size)``; ``normals``
    ``(N, 6)`` are this reading's standard normals (ignored when not ``noisy``)."""
    reading = ft + bias
    if noisy:
        reading = reading + normals * std
    obs[:, sl["ft_force"]] = reading[:, :3]
    obs[:, sl["ft_torque"]] = reading[:, 3:]


def write_kinematic_blocks(obs: np.ndarray, sl: dict, q: np.ndarray, qdot: np.ndarray, joint_position_std: float,
                           joint_velocity_std: float, tip_pos: np.ndarray, tip_quat: np.ndarray,
                           normals: np.ndarray) -> None:
    """Write joint positions and velocities with encoder noise and the tip pose (``tip_quat`` made ``w >= 0``)
    into observations ``obs`` ``(N, size)`` (float32, so the noise is added after the cast, as the per-env code
    did). ``normals`` ``(N, k)``: the joint position then joint velocity standard normals of the noisy blocks."""
    obs[:, sl["joint_pos"]] = q
    obs[:, sl["joint_vel"]] = qdot
    k = 0
    if joint_position_std > 0:
        obs[:, sl["joint_pos"]] += 0.0 + joint_position_std * normals[:, :6]
        k = 6
    if joint_velocity_std > 0:
        obs[:, sl["joint_vel"]] += 0.0 + joint_velocity_std * normals[:, k:k + 6]
    obs[:, sl["tip_pos"]] = tip_pos
    obs[:, sl["tip_quat"]] = positive_w(tip_quat)
