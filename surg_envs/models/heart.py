"""Physics queries for the beating-heart scene (``assets/beating_heart.xml``), separated from task logic.

The heart's area of interest is a mocap body whose pose the env prescribes every control step; the tool is an
ideal rigid body on a free joint whose input is its spatial acceleration (Duindam & Sastry, Eq. 20). Addresses
are looked up by name.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from surg_envs.geometry import se3


class HeartToolPhysics:
    """Typed access to the heart scene's MuJoCo state. Holds ids and views; cheap to rebuild after unpickling."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "tool")
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "tool")
        self.tool_mass = float(model.body_mass[bid])
        self.tool_inertia = model.body_inertia[bid].copy()
        self._inertia_list = self.tool_inertia.tolist()
        q, v = int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])
        self._pos, self._quat = slice(q, q + 3), slice(q + 3, q + 7)
        self._vel, self._omega = slice(v, v + 3), slice(v + 3, v + 6)
        self._mocap = int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "heart")])

    def place_tool(self, rot: np.ndarray, pos: np.ndarray) -> None:
        """Tool at rest at ``(rot, pos)`` (world)."""
        self.data.qpos[self._pos] = pos
        self.data.qpos[self._quat] = se3.mat_to_quat(rot)

    def set_heart(self, quat: np.ndarray, pos: np.ndarray) -> None:
        """Prescribe the pose of the area of interest (the mocap body)."""
        self.data.mocap_pos[self._mocap] = pos
        self.data.mocap_quat[self._mocap] = quat

    def update_contacts(self) -> int:
        """Positions and contacts after the mocap heart moved (without advancing time); returns the contact
        count."""
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)
        return int(self.data.ncon)

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """``(quat, pos)`` of the tool frame in the world."""
        return self.data.qpos[self._quat].copy(), self.data.qpos[self._pos].copy()

    #: evaluate the tool's twist and force by the one-row forms (:func:`tool_twist_one`,
    #: :func:`spatial_acceleration_force_one`); False: as batches of one of the batched functions (both equal the
    #: native vector env's batched values bit for bit; the env sets False where this machine's NumPy adds in
    #: another order than the one-row forms assume, ``heart_math.one_row_forms_exact``)
    one_row = True

    def tool_twist(self) -> np.ndarray:
        """``T_r^{0,0} = (omega, p_dot - omega x p)`` in the world frame (bit for bit the batched
        :func:`tool_twist` of the native vector env)."""
        d = self.data
        if self.one_row:
            qpos, qvel = d.qpos.tolist(), d.qvel.tolist()
            return np.array(tool_twist_one(qpos[self._quat], qpos[self._pos], qvel[self._omega], qvel[self._vel]))
        return tool_twist(d.qpos[None, self._quat], d.qpos[None, self._pos], d.qvel[None, self._omega],
                          d.qvel[None, self._vel])[0]

    def apply_spatial_acceleration(self, acc: np.ndarray) -> None:
        """Eq. 20 (:func:`spatial_acceleration_force`) written into ``qfrc_applied``."""
        d = self.data
        # bit for bit the native vector env's batched force (the physics sees no rounding difference)
        if self.one_row:
            qpos, qvel = d.qpos.tolist(), d.qvel.tolist()
            force = spatial_acceleration_force_one(qpos[self._quat], qpos[self._pos], qvel[self._omega],
                                                   qvel[self._vel], np.asarray(acc, dtype=float).tolist(),
                                                   self.tool_mass, self._inertia_list)
        else:
            force = spatial_acceleration_force(
                d.qpos[None, self._quat], d.qpos[None, self._pos], d.qvel[None, self._omega],
                d.qvel[None, self._vel], np.asarray(acc, dtype=float)[None], self.tool_mass, self.tool_inertia)[0]
        d.qfrc_applied[self._vel.start:self._omega.stop] = force


def tool_twist(quat, pos, omega_b, p_dot, r=None) -> np.ndarray:
    """``T_r^{0,0} = (omega, p_dot - omega x p)`` of the tool's free joint (``omega = R omega_b``; batched over
    leading dimensions: the single env and the native vector env call this; ``r``: ``R(quat)`` if known)."""
    r = se3.quat_to_mat(quat) if r is None else r
    w = np.einsum("...ij,...j->...i", r, omega_b)
    return se3.twist_from_motion(pos, p_dot, w)


def spatial_acceleration_force(quat, pos, omega_b, p_dot, acc, mass: float, inertia: np.ndarray, r=None
                               ) -> np.ndarray:
    """Eq. 20: the free joint's generalised force ``(f, tau)`` giving spatial acceleration ``acc = (alpha, a)``:
    ``p_ddot = a + alpha x p + omega x p_dot``, ``omega_dot = alpha``; Newton-Euler about the centre of mass (at
    the body origin): ``f = m p_ddot``, ``tau = I R^T alpha + w_b x I w_b`` (batched over leading dimensions)."""
    r = se3.quat_to_mat(quat) if r is None else r
    w = np.einsum("...ij,...j->...i", r, omega_b)
    acc = np.asarray(acc, dtype=float)
    alpha, a = acc[..., :3], acc[..., 3:]
    p_ddot = a + se3.cross(alpha, pos) + se3.cross(w, p_dot)
    tau = inertia * np.einsum("...ji,...j->...i", r, alpha) + se3.cross(omega_b, inertia * omega_b)
    return np.concatenate([mass * p_ddot, tau], axis=-1)


# --- one tool, Python floats: the same IEEE operations in the same order as the batched functions above (NumPy's
# einsum over a contiguous 3-vector adds ``(a0 b0 + a2 b2) + a1 b1``, over a strided one in order), so that the
# single env equals the native vector env bit for bit at a fraction of the cost of a batch of one
# (``tests/test_heart_math_one.py`` checks the equality on random inputs) ----------------------------------------
def rot_one(quat) -> list:
    """``se3.quat_to_mat`` of one quaternion (a list), as its batched branch computes it: rows as lists."""
    w, x, y, z = quat
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def matvec_one(r, v) -> list:
    """``einsum("...ij,...j->...i", r, v)`` for one contiguous ``r`` (the order NumPy's einsum adds in)."""
    v0, v1, v2 = v
    return [(a * v0 + c * v2) + b * v1 for a, b, c in r]


def cross_one(a, b) -> list:
    a0, a1, a2 = a
    b0, b1, b2 = b
    return [a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0]


def tool_twist_one(quat, pos, omega_b, p_dot) -> list:
    """:func:`tool_twist` of one tool (lists of floats in, a list of 6 out)."""
    w = matvec_one(rot_one(quat), omega_b)
    c = cross_one(w, pos)
    return w + [p_dot[0] - c[0], p_dot[1] - c[1], p_dot[2] - c[2]]


def spatial_acceleration_force_one(quat, pos, omega_b, p_dot, acc, mass: float, inertia) -> list:
    """:func:`spatial_acceleration_force` (Eq. 20) of one tool (lists of floats in, a list of 6 out)."""
    r = rot_one(quat)
    w = matvec_one(r, omega_b)
    alpha, a = acc[:3], acc[3:]
    c1, c2 = cross_one(alpha, pos), cross_one(w, p_dot)
    al0, al1, al2 = alpha
    # einsum("...ji,...j->...i", r, alpha): a strided contraction, added in order
    rt_alpha = [r[0][i] * al0 + r[1][i] * al1 + r[2][i] * al2 for i in range(3)]
    iw = [inertia[0] * omega_b[0], inertia[1] * omega_b[1], inertia[2] * omega_b[2]]
    c3 = cross_one(omega_b, iw)
    return ([mass * (a[i] + c1[i] + c2[i]) for i in range(3)]
            + [inertia[i] * rt_alpha[i] + c3[i] for i in range(3)])
