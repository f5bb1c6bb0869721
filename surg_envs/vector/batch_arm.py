"""The shared :class:`~surg_envs.envs.trocar_arm.TrocarArm` over a batch: what every native vector env of a trocar
scene (TrocarTeleop, VesselClamping, CleaningSuction) needs of the arm, on ``(N, ...)`` arrays.

It reads the arm's physics from the read-out sensors of the last substep (:func:`arm_readouts`, recorded by
``mujoco.rollout``; :mod:`surg_envs.vector.batch_physics`) and computes, with the batched functions the single env
also calls (``surg_envs/envs/trocar_math.py``): the action mapping (Eq. 4's ``J_N^{-1}`` tip-twist solve, or joint
velocities, then the joint-velocity saturation), the tared F/T wrench, ``J_N`` (for the next action and the
singularity test), the closure error, the arm's observation blocks (F/T reading, joints with encoder noise, tip
pose, privileged depth and stiffness), its termination codes, its reward terms and its ``info`` entries.
Per-episode values (robot base position, F/T bias, wall stiffness) are loaded from the template single env's arm
after each reset (:meth:`BatchArm.load_row`).
"""

from __future__ import annotations

from importlib import resources

import mujoco
import numpy as np

from surg_envs.envs import trocar_math as tm
from surg_envs.envs.mujoco_env import load_model
from surg_envs.envs.trocar_arm import DEPTH_END, SINGULAR_FRACTION, TrocarArm
from surg_envs.models.trocar import ARM_JOINTS
from surg_envs.vector.batch_physics import add_readout_sensors, readout_name, sensor_slice

#: model fields an episode's reset of the arm changes (wall stiffness and damping, trocar friction, robot base)
EPISODE_MODEL_FIELDS = ("body_pos", "jnt_stiffness", "dof_damping", "dof_frictionloss")
#: the read-out sensors of the arm's sites and bodies (``(objtype, objname, kind)``; the arm bodies' frames are added
#: by :func:`arm_readouts`)
SITE_READOUTS = [("site", "tool_tip", k) for k in ("pos", "xaxis", "yaxis", "zaxis", "linvel", "angvel")] + \
    [("site", "incision", "pos")] + [("site", "ft_site", k) for k in ("pos", "xaxis", "yaxis", "zaxis")] + \
    [("body", "instrument", "com")]
_FRAME = ("pos", "xaxis", "yaxis", "zaxis")


def frame_columns(axes: list[slice]) -> np.ndarray:
    """``(3, 3)`` sensordata columns of a frame's rotation matrix from its x, y, z axis readouts (entry ``[i, c]``:
    component ``i`` of axis ``c``)."""
    return np.stack([np.arange(sl.start, sl.stop) for sl in axes], axis=1)


def arm_bodies(model: mujoco.MjModel) -> list[str]:
    """Names of the bodies of the arm's six joints."""
    return [model.body(model.joint(j).bodyid[0]).name for j in ARM_JOINTS]


def arm_readouts(model: mujoco.MjModel) -> list[tuple[str, str, str]]:
    """Every read-out sensor :class:`BatchArm` needs: :data:`SITE_READOUTS` and the arm bodies' frames."""
    return SITE_READOUTS + [("xbody", b, k) for b in arm_bodies(model) for k in _FRAME]


def asset_spec(xml_name: str) -> mujoco.MjSpec:
    """The ``MjSpec`` of an MJCF file shipped in ``surg_envs/models/assets``."""
    path = resources.files("surg_envs.models") / "assets" / xml_name
    with resources.as_file(path) as p:
        return mujoco.MjSpec.from_file(str(p))


def compile_with_arm_readouts(xml_name: str, extra: list[tuple[str, str, str]] = ()) -> mujoco.MjModel:
    """An asset scene compiled with the arm's read-out sensors (and ``extra`` ones; sensors do not act on the
    dynamics): what a template single env's ``_load_model`` returns."""
    spec = asset_spec(xml_name)
    add_readout_sensors(spec, arm_readouts(load_model(xml_name)) + list(extra))
    return spec.compile()


#: the arm action modes the batch maps (``fulcrum_twist``'s force loop runs in the single env only)
BATCHED_ACTION_MODES = ("tip_twist", "joint_velocity")


class BatchArm:
    """The arm of ``n`` envs: per-env arrays, filled from sensor rows (``sensordata``) and full physics states.

    ``arm`` is the template env's :class:`TrocarArm` (its settings are the batch's), ``model`` the compiled model
    with :func:`arm_readouts`. Rows are addressed by index arrays ``idx``.
    """

    def __init__(self, arm: TrocarArm, model: mujoco.MjModel, n: int):
        if arm.action_mode not in BATCHED_ACTION_MODES:
            raise ValueError(f"action_mode must be one of {BATCHED_ACTION_MODES} for a native vector env, got "
                             f"{arm.action_mode!r} (the ids' vector entry points fall back to SyncVectorEnv for it)")
        self.arm = arm
        self._sl = {f"{o}_{k}": sensor_slice(model, readout_name(o, k)) for _, o, k in SITE_READOUTS}
        self._sl["ft_force"] = sensor_slice(model, "ft_force")
        self._sl["ft_torque"] = sensor_slice(model, "ft_torque")
        body_sl = [[sensor_slice(model, readout_name(b, k)) for k in _FRAME] for b in arm_bodies(model)]
        jids = [model.joint(j).id for j in ARM_JOINTS]
        self._jnt_pos = model.jnt_pos[jids].copy()  # (6, 3) in the body frames
        self._jnt_axis = model.jnt_axis[jids].copy()
        # sensordata columns of the frames read each step: rotation (x, y, z axes as columns) and position, one gather
        s = self._sl
        self._rot_cols = frame_columns([s["tool_tip_xaxis"], s["tool_tip_yaxis"], s["tool_tip_zaxis"]])
        self._ft_rot_cols = frame_columns([s["ft_site_xaxis"], s["ft_site_yaxis"], s["ft_site_zaxis"]])
        self._body_rot_cols = np.stack([frame_columns(b[1:]) for b in body_sl])  # (6, 3, 3)
        self._body_pos_cols = np.stack([np.arange(b[0].start, b[0].stop) for b in body_sl])  # (6, 3)
        p = arm.physics
        self.qadr, self.dadr = p.arm_qadr, p.arm_dadr
        self.wall_qadr, self.depth_qadr = p.wall_qadr, p.depth_qadr
        self.act = p.arm_act
        self.limit = p.joint_velocity_limit
        self._min_det = SINGULAR_FRACTION * arm._home_det
        #: standard normals one observation of the arm draws (F/T, then the noisy joint blocks)
        self.k_noise = tm.noise_size(arm.ft_sensor._noisy, arm.joint_position_noise_std,
                                     arm.joint_velocity_noise_std)
        self._tip_world = arm.port_placement == "legacy"
        self._nq = model.nq
        self.base_position = np.tile(arm.base_position, (n, 1))
        self.ft_bias = np.zeros((n, 6))
        self.stiffness = np.zeros(n)
        self.true_ft = np.zeros((n, 6))
        self.lateral = np.zeros(n)
        self.jacobian = np.tile(np.eye(6), (n, 1, 1))
        self.abs_det = np.ones(n)
        self.closure = np.zeros(n)
        self.prev_action = np.zeros((n, 6))
        self.tip = np.zeros((n, 3))
        self.rot = np.tile(np.eye(3), (n, 1, 1))

    def sensor(self, name: str) -> slice:
        """The sensordata slice of a site read-out (``"tool_tip_linvel"``...) or the F/T sensor."""
        return self._sl[name]

    # ---------------------------------------------------------------- rows
    def load_row(self, i: int, arm: TrocarArm) -> None:
        """Env ``i``'s per-episode values from the template's arm after its reset (the sensor rows follow with
        :meth:`measure`)."""
        self.base_position[i] = arm.base_position
        self.ft_bias[i] = arm.ft_sensor._episode_bias
        self.stiffness[i] = arm.physics.stiffness
        self.prev_action[i] = 0.0

    def joint_command(self, a: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint velocity commands ``(len(idx), 6)`` and saturated flags for normalised (clipped) arm actions
        ``a``: the tip twist ``a * twist_scale`` in F_c through ``J_N^{-1}`` (Eq. 4) or ``a * limit``, scaled down
        together where a joint exceeds its limit."""
        arm = self.arm
        if arm.action_mode == "tip_twist":
            twist = a * arm.twist_scale
            try:
                qdot = tm.solve_tip_twist(self.jacobian[idx], twist)
            except np.linalg.LinAlgError:  # an exactly singular J_N (the episode ends there anyway)
                qdot = (np.linalg.pinv(self.jacobian[idx]) @ twist[:, :, None])[:, :, 0]
        else:  # "joint_velocity" (the constructor admits no other mode)
            qdot = a * self.limit
        return tm.saturate_joint_velocity(qdot, self.limit)

    def measure(self, idx: np.ndarray, sd: np.ndarray) -> None:
        """From the last substep's sensor rows ``sd`` of envs ``idx``: the tared wrench, its lateral force,
        ``J_N`` and ``|det J_N|``, the closure error and the tip pose."""
        s = self._sl
        tip = sd[:, s["tool_tip_pos"]]
        rot = sd[:, self._rot_cols]
        wrench = -np.concatenate([sd[:, s["ft_force"]], sd[:, s["ft_torque"]]], axis=1)
        arm = self.arm
        if arm.ft_gravity_compensation:
            ft_rot = sd[:, self._ft_rot_cols]
            tm.compensate_tool_weight(wrench, ft_rot, arm.tool_weight, sd[:, s["instrument_com"]],
                                      sd[:, s["ft_site_pos"]])
        self.true_ft[idx] = wrench
        self.lateral[idx] = tm.lateral_force(wrench)
        brot = sd[:, self._body_rot_cols]  # (N, 6, 3, 3): each arm body's frame
        anchors = sd[:, self._body_pos_cols] + (brot @ self._jnt_pos[:, :, None])[..., 0]
        axes = (brot @ self._jnt_axis[:, :, None])[..., 0]
        jac = tm.natural_jacobian(tip, rot, anchors, axes)
        self.jacobian[idx] = jac
        self.abs_det[idx] = np.abs(np.linalg.det(jac))
        self.closure[idx] = tm.closure_error(sd[:, s["incision_pos"]], tip, rot[:, :, 2])
        self.tip[idx] = tip
        self.rot[idx] = rot

    def write_sensor(self, obs: np.ndarray, sl: dict, idx: np.ndarray, normals: np.ndarray) -> None:
        """The F/T reading block (``normals[:, :6]``: its noise when the sensor is noisy)."""
        s = self.arm.ft_sensor
        tm.write_ft_reading(obs, sl, self.true_ft[idx], self.ft_bias[idx], s._std, s._noisy, normals[:, :6])

    def write_kinematics(self, obs: np.ndarray, sl: dict, idx: np.ndarray, state: np.ndarray,
                         normals: np.ndarray) -> None:
        """The joint blocks (encoder noise from ``normals`` after the F/T's six) and the tip pose (robot base frame;
        legacy placement: world) of envs ``idx`` with full physics states ``state``."""
        arm = self.arm
        n = len(idx)
        q = state[:, 1 + self.qadr]
        qdot = state[:, 1 + self._nq + self.dadr]
        tip, rot = self.tip[idx], self.rot[idx]
        tip_pos = tip if self._tip_world else tip - self.base_position[idx]
        tm.write_kinematic_blocks(obs, sl, q, qdot, arm.joint_position_noise_std, arm.joint_velocity_noise_std,
                                  tip_pos, tm.mat2quat(rot.reshape(n, 9)),
                                  normals[:, 6 if arm.ft_sensor._noisy else 0:])

    def write_privileged(self, obs: np.ndarray, sl: dict, idx: np.ndarray, state: np.ndarray) -> None:
        obs[:, sl["true_depth"]] = state[:, 1 + self.depth_qadr][:, None]
        obs[:, sl["true_stiffness"]] = self.stiffness[idx][:, None]

    def termination_codes(self, idx: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Index into ``trocar_math.TERMINATION_REASONS`` ``(len(idx),)`` of the arm's first end condition."""
        arm = self.arm
        return tm.termination_codes(self.closure[idx], arm.closure_limit, self.lateral[idx], arm.hard_force_limit,
                                    state[:, 1 + self.qadr], arm._q_low, arm._q_high, state[:, 1 + self.depth_qadr],
                                    DEPTH_END, self.abs_det[idx], self._min_det)

    def reward_terms(self, idx: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``lateral_force`` and ``action_rate`` ``(len(idx),)`` for arm actions ``a``; remembers ``a``."""
        lat, rate = tm.arm_reward_terms(self.lateral[idx], self.arm.force_limit, a, self.prev_action[idx])
        self.prev_action[idx] = a
        return lat, rate

    def cost(self, idx: np.ndarray) -> np.ndarray:
        return tm.safety_cost(self.lateral[idx], self.arm.force_limit)

    def write_info(self, info: dict, idx: np.ndarray, state: np.ndarray, saturated: np.ndarray) -> None:
        """The arm's ``info`` entries (``TrocarArm.info``) of envs ``idx``."""
        info["lateral_force_N"][idx] = self.lateral[idx]
        info["lateral_force_vec_N"][idx] = self.true_ft[idx, :2]
        info["true_depth_m"][idx] = state[:, 1 + self.depth_qadr]
        info["wall_stiffness_N_m"][idx] = self.stiffness[idx]
        info["incision_displacement_m"][idx] = state[:, 1 + self.wall_qadr]
        info["closure_error_m"][idx] = self.closure[idx]
        info["joint_velocity_saturated"][idx] = saturated
