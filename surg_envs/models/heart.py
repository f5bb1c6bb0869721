"""Physics queries for the beating-heart scene (``assets/beating_heart.xml``), separated from task logic.

The heart's area of interest is a mocap body whose pose the env prescribes every control step; the tool is an
ideal rigid body on a free joint whose input is its spatial acceleration (Duindam & Sastry, Eq. 20). Addresses
are looked up by name.
"""

from __future__ import annotations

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

    def tool_twist(self) -> np.ndarray:
        """``T_r^{0,0} = (omega, p_dot - omega x p)`` in the world frame."""
        d = self.data
        return tool_twist(d.qpos[None, self._quat], d.qpos[None, self._pos], d.qvel[None, self._omega],
                          d.qvel[None, self._vel])[0]

    def apply_spatial_acceleration(self, acc: np.ndarray) -> None:
        """Eq. 20 (:func:`spatial_acceleration_force`) written into ``qfrc_applied``."""
        d = self.data
        # a batch of one: bit for bit the native vector env's force (the physics sees no rounding difference)
        d.qfrc_applied[self._vel.start:self._omega.stop] = spatial_acceleration_force(
            d.qpos[None, self._quat], d.qpos[None, self._pos], d.qvel[None, self._omega], d.qvel[None, self._vel],
            np.asarray(acc, dtype=float)[None], self.tool_mass, self.tool_inertia)[0]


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
