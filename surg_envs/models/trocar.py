"""Physics queries for the trocar-arm scenes (``assets/trocar_arm/*.xml``), separated from task logic.

The abdominal wall and the trocar are a closed chain simulated by MuJoCo (see the XML's header): the incision body
moves laterally on two slide joints with stiffness ``g`` and damping, a ball joint lets the shaft pivot about it and a
slide joint lets the shaft slide through it; a weld closes the chain on the instrument tip. This module sets those
physical parameters, places the arm with the instrument through the incision, and reads the state a real testbed
would measure (F/T sensor, joint encoders) and the hidden state (depth ``d``, incision displacement).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

ARM_JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6")
ARM_ACTUATORS = ("v1", "v2", "v3", "v4", "v5", "v6")
SHAFT_LENGTH = 0.40  # l: F/T sensor origin to tool tip (m)
HOME_SEED = np.array([0.0, 0.545, 1.535, 0.0, 1.061, 0.0])
# tool-tip frame F_c at the home pose: z_c straight down into the patient, x_c along -x of the world
HOME_TIP_ROTATION = np.diag([-1.0, 1.0, -1.0])


def _id(model, obj, name):
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise KeyError(f"model has no {obj.name} named {name!r}")
    return i


class TrocarPhysics:
    """Typed access to the trocar model's MuJoCo state. Holds ids and views; cheap to rebuild after unpickling."""

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self.arm_qadr]

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self.arm_dadr]

    def set_joint_velocity_command(self, qdot) -> None:
        self.data.ctrl[self._act_index] = qdot

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        J = mujoco.mjtObj
        jids = [_id(model, J.mjOBJ_JOINT, n) for n in ARM_JOINTS]
        self.arm_qadr = np.array([model.jnt_qposadr[j] for j in jids])
        self.arm_dadr = np.array([model.jnt_dofadr[j] for j in jids])
        aids = [_id(model, J.mjOBJ_ACTUATOR, n) for n in ARM_ACTUATORS]
        self.arm_act = np.array(aids)
        a0 = aids[0]
        self._act_index = slice(a0, a0 + 6) if aids == list(range(a0, a0 + 6)) else self.arm_act
        self.arm_actadr = np.array([model.actuator_actadr[a] for a in aids])
        self.joint_range = model.jnt_range[jids].copy()
        self.joint_velocity_limit = model.actuator_ctrlrange[aids, 1].copy()
        wx, wy = _id(model, J.mjOBJ_JOINT, "wall_x"), _id(model, J.mjOBJ_JOINT, "wall_y")
        self.wall_jids = np.array([wx, wy])
        self.wall_qadr = np.array([model.jnt_qposadr[wx], model.jnt_qposadr[wy]])
        self.wall_dadr = np.array([model.jnt_dofadr[wx], model.jnt_dofadr[wy]])
        pivot = _id(model, J.mjOBJ_JOINT, "trocar_pivot")
        self.pivot_qadr = model.jnt_qposadr[pivot]
        depth = _id(model, J.mjOBJ_JOINT, "trocar_depth")
        self.depth_qadr = model.jnt_qposadr[depth]
        self.depth_dadr = model.jnt_dofadr[depth]
        self.depth_range = model.jnt_range[depth].copy()
        self.tip_sid = _id(model, J.mjOBJ_SITE, "tool_tip")
        self.ft_sid = _id(model, J.mjOBJ_SITE, "ft_site")
        self.incision_sid = _id(model, J.mjOBJ_SITE, "incision")
        self.instrument_bid = _id(model, J.mjOBJ_BODY, "instrument")
        sleeve = _id(model, J.mjOBJ_BODY, "trocar_sleeve")
        r = np.zeros(9)
        mujoco.mju_quat2Mat(r, model.body_quat[sleeve])
        self._sleeve_ref_rot = r.reshape(3, 3)  # incision body is world-aligned
        self.incision_rest = model.body_pos[_id(model, J.mjOBJ_BODY, "incision")].copy()
        fs = _id(model, J.mjOBJ_SENSOR, "ft_force")
        ts = _id(model, J.mjOBJ_SENSOR, "ft_torque")
        self._f_adr = model.sensor_adr[fs]
        self._t_adr = model.sensor_adr[ts]
        self.tool_mass = float(model.body_subtreemass[self.instrument_bid])
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._vel6 = np.zeros(6)
        self._jac = np.zeros((6, 6))
        self._chol = np.zeros((6, 6))
        self._rhs = np.zeros(6)
        self._qdot = np.zeros(6)
        self.abs_det_jacobian = 0.0
        self._sensordata = data.sensordata
        self._site_xmat = data.site_xmat
        self._site_xpos = data.site_xpos
        self._subtree_com = data.subtree_com
        # views for update_jacobian (MjData's arrays never move): R^T of the tip, the arm's Jacobian columns (a
        # slice where the arm's dofs are consecutive, the first ones in these scenes), J_N's halves, diag(L)
        self._tip_rt = data.site_xmat[self.tip_sid].reshape(3, 3).T
        d0 = int(self.arm_dadr[0])
        if self.arm_dadr.tolist() == list(range(d0, d0 + 6)):
            self._jacp_arm, self._jacr_arm = self._jacp[:, d0:d0 + 6], self._jacr[:, d0:d0 + 6]
        else:
            self._jacp_arm = self._jacr_arm = None
        self._jac_top, self._jac_bottom, self._jac_t = self._jac[:3], self._jac[3:], self._jac.T
        self._chol_diag = self._chol.reshape(36)[::7]

    # ------------------------------------------------------------ parameters
    def set_wall(self, stiffness: float, damping: float, friction: float) -> None:
        """Set the wall's lateral stiffness g (N/m) and damping (N s/m), and the trocar's axial friction (N)."""
        self.model.jnt_stiffness[self.wall_jids] = stiffness
        self.model.dof_damping[self.wall_dadr] = damping
        self.model.dof_frictionloss[self.depth_dadr] = friction

    # ------------------------------------------------------------- placement
    def solve_arm_ik(self, tip_pos: np.ndarray, tip_rot: np.ndarray, seed: np.ndarray = HOME_SEED,
                     iters: int = 100, tol: float = 1e-10) -> np.ndarray:
        """Damped least-squares inverse kinematics of the arm for a tool-tip pose (world frame).

        Raises ``RuntimeError`` if the pose is not reached to 1e-6 (outside the workspace).
        """
        m, d = self.model, self.data
        q = np.array(seed, dtype=float)
        quat_err = np.zeros(4)
        rot_err = np.zeros(3)
        for _ in range(iters):
            d.qpos[self.arm_qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            pos = d.site_xpos[self.tip_sid]
            rot = d.site_xmat[self.tip_sid].reshape(3, 3)
            mujoco.mju_mat2Quat(quat_err, (tip_rot @ rot.T).ravel())
            mujoco.mju_quat2Vel(rot_err, quat_err, 1.0)
            err = np.concatenate([tip_pos - pos, rot_err])
            if err @ err < tol * tol:
                break
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self.tip_sid)
            jac = np.vstack([self._jacp[:, self.arm_dadr], self._jacr[:, self.arm_dadr]])
            q = q + np.linalg.solve(jac.T @ jac + 1e-8 * np.eye(6), jac.T @ err)
        if np.linalg.norm(err) > 1e-6:
            raise RuntimeError(f"arm IK did not converge (residual {np.linalg.norm(err):.2e})")
        return q

    def place(self, depth: float, tip_rot: np.ndarray = HOME_TIP_ROTATION) -> None:
        """Put the instrument through the incision (at rest) with penetration depth ``depth`` and tip orientation
        ``tip_rot``; arm joints at rest with their velocity integrators on the joint positions; closure satisfied."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        tip_pos = self.incision_rest + depth * tip_rot[:, 2]
        q = self.solve_arm_ik(tip_pos, tip_rot)
        d.qpos[self.arm_qadr] = q
        d.act[self.arm_actadr] = q
        d.qpos[self.wall_qadr] = 0.0
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (self._sleeve_ref_rot.T @ tip_rot).ravel())
        d.qpos[self.pivot_qadr:self.pivot_qadr + 4] = quat
        d.qpos[self.depth_qadr] = depth
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)

    # ----------------------------------------------------------------- state
    @property
    def depth(self) -> float:
        """True penetration depth d: distance from the incision point to the tool tip along the shaft (m)."""
        return float(self.data.qpos[self.depth_qadr])

    @property
    def stiffness(self) -> float:
        return float(self.model.jnt_stiffness[self.wall_jids[0]])

    def incision_displacement(self) -> np.ndarray:
        """Lateral (world x, y) displacement of the incision point from its rest position (m)."""
        return self.data.qpos[self.wall_qadr]  # fancy indexing: a new array

    def closure_error(self) -> float:
        """Distance from the incision point to the shaft axis (m): the trocar constraint's violation."""
        xpos, xmat = self._site_xpos, self._site_xmat[self.tip_sid]
        r = (xpos[self.incision_sid] - xpos[self.tip_sid]).tolist()
        a = (xmat[2], xmat[5], xmat[8])  # z axis of F_c
        dot = r[0] * a[0] + r[1] * a[1] + r[2] * a[2]
        return math.sqrt(max(0.0, r[0] ** 2 + r[1] ** 2 + r[2] ** 2 - dot * dot))

    def tip_rotation(self) -> np.ndarray:
        """Rotation of F_c in the world (columns x_c, y_c, z_c)."""
        return self.data.site_xmat[self.tip_sid].reshape(3, 3).copy()

    def tip_twist(self) -> np.ndarray:
        """Twist of the tool tip ``(v(O_c), omega)`` expressed in F_c (m/s, rad/s)."""
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self.tip_sid, self._vel6, 1)
        return np.concatenate([self._vel6[3:], self._vel6[:3]])

    def update_jacobian(self) -> None:
        """Compute J_N at the current state and factor ``J_N^T J_N`` (Cholesky), for :meth:`joint_velocity_for`
        and :attr:`abs_det_jacobian` (``|det J_N|``, the manipulability used for singularity detection)."""
        jac = self._jac
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.tip_sid)
        rt = self._tip_rt
        if self._jacp_arm is not None:
            np.matmul(rt, self._jacp_arm, out=self._jac_top)
            np.matmul(rt, self._jacr_arm, out=self._jac_bottom)
        else:
            np.matmul(rt, self._jacp[:, self.arm_dadr], out=self._jac_top)
            np.matmul(rt, self._jacr[:, self.arm_dadr], out=self._jac_bottom)
        np.matmul(self._jac_t, jac, out=self._chol)
        mujoco.mju_cholFactor(self._chol, 1e-12)
        self.abs_det_jacobian = math.prod(self._chol_diag.tolist())  # |det J| = prod(diag L)

    def joint_velocity_for(self, tip_twist: np.ndarray) -> np.ndarray:
        """Eq. 4's ``J_N^{-1}``: joint velocities giving ``tip_twist`` (F_c), using the factor of
        :meth:`update_jacobian` (the normal equations ``J^T J q_dot = J^T r``; exact for a non-singular J)."""
        np.matmul(self._jac_t, tip_twist, out=self._rhs)
        mujoco.mju_cholSolve(self._qdot, self._chol, self._rhs)
        return self._qdot.copy()

    def ft_external(self, compensate_gravity: bool = True) -> np.ndarray:
        """Wrench exerted by the environment (the trocar) on the instrument, in the sensor frame (force, torque
        about the sensor origin), as a tared F/T sensor reports it. MuJoCo's force/torque sensors give the wrench
        the flange exerts on the instrument (weight and dynamics included); its negative is the wrench of
        everything else on the instrument.

        With ``compensate_gravity`` the instrument's weight (known mass and centre of mass, orientation from the
        joint encoders) is removed, like a real sensor's tool-weight compensation; without it the weight stays in.
        Inertial forces of the accelerating instrument are left in, as on a real sensor.
        """
        s = self._sensordata
        out = np.empty(6)
        out[:3] = s[self._f_adr:self._f_adr + 3]
        out[3:] = s[self._t_adr:self._t_adr + 3]
        np.negative(out, out=out)
        if compensate_gravity:
            rot = self._site_xmat[self.ft_sid].reshape(3, 3)
            w = rot.T @ (self.tool_mass * self.model.opt.gravity)
            c = rot.T @ (self._subtree_com[self.instrument_bid] - self._site_xpos[self.ft_sid])
            out[0] -= w[0]
            out[1] -= w[1]
            out[2] -= w[2]
            out[3] -= c[1] * w[2] - c[2] * w[1]  # c x w
            out[4] -= c[2] * w[0] - c[0] * w[2]
            out[5] -= c[0] * w[1] - c[1] * w[0]
        return out
