"""Native vector env of SurgEnvs/TrocarTeleop-v0/-v1: N envs, one ``mujoco.rollout`` call per control step.

The step is batched end to end: the tip-twist action mapping (Eq. 4's ``J_N^{-1}``, one batched LAPACK solve),
the physics (:class:`~surg_envs.vector.batch_physics.BatchPhysics`), the F/T wrench with the tool-weight tare, the
Jacobian for the next action, the observation, the terminations, the reward terms and ``info``, all with the
batched functions the single env also calls (``surg_envs/envs/trocar_math.py``). Each env's observation noise
comes from its own generator (per-env seeding: env ``i`` draws exactly the numbers the single env seeded alike
would draw), in blocks of steps (``vector/base.py: NoiseBlocks``): one array gather a step.

Resets reuse the single env's own code: a template :class:`TrocarTeleopEnv` (built with the same kwargs, so it
also validates them and raises the same errors) runs the episode draw, the inverse kinematics and the settle for
the env being reset with that env's generator; its state, model parameters and per-episode draws are then copied
into the batch arrays. Resets are rare (one per episode), steps are not.
"""

from __future__ import annotations

from importlib import resources

import mujoco
import numpy as np
from gymnasium.vector.utils import batch_space

from surg_envs.envs import trocar_math as tm
from surg_envs.envs.mujoco_env import load_model
from surg_envs.envs.trocar_arm import DEPTH_END, SINGULAR_FRACTION
from surg_envs.envs.trocar_teleop import TrocarTeleopEnv
from surg_envs.models.trocar import ARM_JOINTS
from surg_envs.tasks.surgeon_commands import command_values
from surg_envs.vector.base import NativeVectorEnv, parse_vector_args
from surg_envs.vector.batch_physics import BatchPhysics, add_readout_sensors, readout_name, sensor_slice

#: model fields an episode's reset changes (wall stiffness and damping, trocar friction, robot base position)
EPISODE_MODEL_FIELDS = ("body_pos", "jnt_stiffness", "dof_damping", "dof_frictionloss")
_SITE_READOUTS = [("site", "tool_tip", k) for k in ("pos", "xaxis", "yaxis", "zaxis", "linvel", "angvel")] + \
    [("site", "incision", "pos")] + [("site", "ft_site", k) for k in ("pos", "xaxis", "yaxis", "zaxis")] + \
    [("body", "instrument", "com")]


def _frame_columns(axes: list[slice]) -> np.ndarray:
    """``(3, 3)`` sensordata columns of a frame's rotation matrix from its x, y, z axis readouts (entry ``[i, c]``:
    component ``i`` of axis ``c``)."""
    return np.stack([np.arange(sl.start, sl.stop) for sl in axes], axis=1)


def _arm_bodies(model: mujoco.MjModel) -> list[str]:
    return [model.body(model.joint(j).bodyid[0]).name for j in ARM_JOINTS]


class _TemplateTrocarTeleop(TrocarTeleopEnv):
    """The single env, compiled with the read-out sensors the batch needs (they do not act on the dynamics)."""

    def _load_model(self, xml_name: str) -> mujoco.MjModel:
        bodies = _arm_bodies(load_model(xml_name))
        path = resources.files("surg_envs.models") / "assets" / xml_name
        with resources.as_file(path) as p:
            spec = mujoco.MjSpec.from_file(str(p))
        add_readout_sensors(spec, _SITE_READOUTS + [("xbody", b, k) for b in bodies
                                                    for k in ("pos", "xaxis", "yaxis", "zaxis")])
        return spec.compile()


class TrocarTeleopVectorEnv(NativeVectorEnv):
    """``num_envs`` TrocarTeleop envs stepped together (``gymnasium.make_vec(id, num_envs=N,
    vectorization_mode="vector_entry_point")``).

    Same semantics as ``SyncVectorEnv`` over the single env: Gymnasium 1.x autoreset (``autoreset_mode``
    ``"next_step"``, the default, or ``"same_step"`` with ``info["final_obs"]``/``info["final_info"]``), ``info``
    batched with ``_key`` masks, env ``i`` seeded with ``seed + i`` (or ``seed[i]``), identical trajectories to the
    single env for the same seeds (to ~1e-13: the rollout's solver warm start, ``J_N``'s solve and the hypotenuse
    differ from the single env's in the last bits), the same bad-input errors. ``reset(options=...)`` takes the
    single env's options (applied to every env reset) and Gymnasium's ``reset_mask``.

    Args: ``num_envs``, ``nthread`` (threads of the rollout pool; default ``min(cpu_count, num_envs)``),
    ``autoreset_mode``, and the single env's kwargs. Rendering is not supported (use
    ``vectorization_mode="sync"``).
    """

    def __init__(self, num_envs: int = 1, *, nthread: int | None = None, autoreset_mode="next_step",
                 render_mode: str | None = None, **kwargs):
        n, mode, nthread = parse_vector_args(num_envs, autoreset_mode, nthread, render_mode)
        self.template = t = _TemplateTrocarTeleop(**kwargs)
        self._init_base(n, mode, t.layout.size)
        arm = t.arm
        self.single_observation_space = t.observation_space
        self.single_action_space = t.action_space
        self.observation_space = batch_space(t.observation_space, self.num_envs)
        self.action_space = batch_space(t.action_space, self.num_envs)
        self.physics = BatchPhysics(t.model, self.num_envs, t.n_substeps, nthread)
        m = t.model
        n = self.num_envs
        self._sl = {name: sensor_slice(m, readout_name(o, k)) for _, o, k in _SITE_READOUTS
                    for name in [f"{o}_{k}"]}
        self._sl["ft_force"] = sensor_slice(m, "ft_force")
        self._sl["ft_torque"] = sensor_slice(m, "ft_torque")
        bodies = _arm_bodies(m)
        self._body_sl = [[sensor_slice(m, readout_name(b, k)) for k in ("pos", "xaxis", "yaxis", "zaxis")]
                         for b in bodies]
        jids = [m.joint(j).id for j in ARM_JOINTS]
        self._jnt_pos = m.jnt_pos[jids].copy()  # (6, 3) in the body frames
        self._jnt_axis = m.jnt_axis[jids].copy()
        # sensordata columns of the frames read each step: rotation (x, y, z axes as columns) and position, one gather
        s = self._sl
        self._rot_cols = _frame_columns([s["tool_tip_xaxis"], s["tool_tip_yaxis"], s["tool_tip_zaxis"]])
        self._ft_rot_cols = _frame_columns([s["ft_site_xaxis"], s["ft_site_yaxis"], s["ft_site_zaxis"]])
        self._body_rot_cols = np.stack([_frame_columns(b[1:]) for b in self._body_sl])  # (6, 3, 3)
        self._body_pos_cols = np.stack([np.arange(b[0].start, b[0].stop) for b in self._body_sl])  # (6, 3)
        p = arm.physics
        self._arm_qadr, self._arm_dadr = p.arm_qadr, p.arm_dadr
        self._wall_qadr, self._depth_qadr = p.wall_qadr, p.depth_qadr
        self._limit = p.joint_velocity_limit
        self._min_det = SINGULAR_FRACTION * arm._home_det
        self._k_noise = tm.noise_size(arm.ft_sensor._noisy, arm.joint_position_noise_std,
                                      arm.joint_velocity_noise_std)
        self._init_noise(self._k_noise)
        self._tip_world = arm.port_placement == "legacy"
        # per-env episode arrays
        self.base_position = np.tile(arm.base_position, (n, 1))
        self.ft_bias = np.zeros((n, 6))
        self._freq, self._phase, self._weight = np.zeros((n, 4, 3)), np.zeros((n, 4, 3)), np.zeros((n, 4, 3))
        self.stiffness = np.zeros(n)
        self.true_ft = np.zeros((n, 6))
        self.lateral = np.zeros(n)
        self.jacobian = np.tile(np.eye(6), (n, 1, 1))
        self.abs_det = np.ones(n)
        self.closure = np.zeros(n)
        self.achieved = np.zeros((n, 4))
        self.w_star = np.zeros((n, 4))
        self.w_active = np.zeros((n, 4))
        self.prev_action = np.zeros((n, 6))
        self.success = np.ones(n, dtype=bool)
        self.n_clipped = np.zeros(n, dtype=np.int64)
        self._weights = t.rewards.weights

    # ------------------------------------------------------------- helpers
    def _reset_one(self, i: int, options: dict) -> None:
        """Reset env ``i`` with the single env's code (template) and env ``i``'s generator; load the batch rows."""
        t = self.template
        t._np_random = self._rng(i)
        t._achieved = self.achieved[i].copy()  # the single env's reset info reports the last achieved command
        obs, info = t.reset(options=options)
        ph = self.physics
        mi = ph.models[i]
        for f in EPISODE_MODEL_FIELDS:
            getattr(mi, f)[:] = getattr(t.model, f)
        ph.load(i, t.data)
        arm = t.arm
        self.base_position[i] = arm.base_position
        self.ft_bias[i] = arm.ft_sensor._episode_bias
        c = t.command
        self._freq[i], self._phase[i], self._weight[i] = c._freq, c._phase, c._weight
        self.stiffness[i] = arm.physics.stiffness
        self.w_star[i] = t._w_star
        self.w_active[i] = t._w_active
        self.prev_action[i] = 0.0
        self.success[i] = True
        self.n_clipped[i] = 0
        self._measure(np.array([i]))
        self._obs[i] = obs
        self._store_info(i, info)

    def _measure(self, idx: np.ndarray) -> None:
        """Read the last substep's sensors of envs ``idx``: the tared wrench, ``J_N``, the tip twist, the closure."""
        sd = self.physics.sensordata[idx]
        s = self._sl
        tip = sd[:, s["tool_tip_pos"]]
        rot = sd[:, self._rot_cols]
        wrench = -np.concatenate([sd[:, s["ft_force"]], sd[:, s["ft_torque"]]], axis=1)
        arm = self.template.arm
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
        self.achieved[idx, 0] = sd[:, s["tool_tip_linvel"]][:, 2]
        self.achieved[idx, 1:] = sd[:, s["tool_tip_angvel"]]
        self.closure[idx] = tm.closure_error(sd[:, s["incision_pos"]], tip, rot[:, :, 2])
        self._tip = (tip, rot)

    def _observe(self, idx: np.ndarray) -> np.ndarray:
        """Fresh observations of envs ``idx`` (float32, clipped to the space), drawing their noise."""
        t = self.template
        arm = t.arm
        lay = t.layout
        sl = lay.slices
        n = len(idx)
        k = self._k_noise
        normals = self._step_noise(idx) if k else np.zeros((n, 0))
        obs = np.empty((n, lay.size), dtype=np.float32)
        s = arm.ft_sensor
        tm.write_ft_reading(obs, sl, self.true_ft[idx], self.ft_bias[idx], s._std, s._noisy, normals[:, :6])
        obs[:, sl["command"]] = self.w_star[idx]
        tip, rot = self._tip
        st = self.physics.state[idx]
        q = st[:, 1 + self._arm_qadr]
        qdot = st[:, 1 + self.physics.nq + self._arm_dadr]
        tip_pos = tip if self._tip_world else tip - self.base_position[idx]
        tm.write_kinematic_blocks(obs, sl, q, qdot, arm.joint_position_noise_std, arm.joint_velocity_noise_std,
                                  tip_pos, tm.mat2quat(rot.reshape(n, 9)), normals[:, 6 if s._noisy else 0:])
        if t.privileged:
            obs[:, sl["true_depth"]] = st[:, 1 + self._depth_qadr][:, None]
            obs[:, sl["true_stiffness"]] = self.stiffness[idx][:, None]
        np.clip(obs, lay.low, lay.high, out=obs)
        return obs

    # ---------------------------------------------------------------- step
    def _step_rows(self, idx, a, reward, terminated, truncated, info) -> None:
        clipped = np.clip(a, -1.0, 1.0)
        self.n_clipped[idx] += (clipped != a).any(axis=1)
        a = clipped
        t = self.template
        arm = t.arm
        ph = self.physics
        if arm.action_mode == "tip_twist":
            twist = a * arm.twist_scale
            try:
                qdot = tm.solve_tip_twist(self.jacobian[idx], twist)
            except np.linalg.LinAlgError:  # an exactly singular J_N (the episode ends there anyway)
                qdot = (np.linalg.pinv(self.jacobian[idx]) @ twist[:, :, None])[:, :, 0]
        else:
            qdot = a * self._limit
        cmd, saturated = tm.saturate_joint_velocity(qdot, self._limit)
        ph.ctrl[np.ix_(idx, arm.physics.arm_act)] = cmd
        self.w_active[idx] = self.w_star[idx]
        stable = ph.step(idx)
        bad = idx[~stable]
        good = idx[stable]
        if len(bad):
            self._unstable_rows(bad, truncated, info)
        if not len(good):
            return
        a = a[stable]
        self._measure(good)
        cost = tm.safety_cost(self.lateral[good], arm.force_limit)
        self.success[good] &= cost == 0.0
        time = ph.time[good]
        self.w_star[good] = command_values(t.command.profile, t.command.amplitude, t.command.period, time,
                                           self._freq[good], self._phase[good], self._weight[good])
        self._obs[good] = self._observe(good)
        st = ph.state[good]
        depth = st[:, 1 + self._depth_qadr]
        q = st[:, 1 + self._arm_qadr]
        code = tm.termination_codes(self.closure[good], arm.closure_limit, self.lateral[good], arm.hard_force_limit,
                                    q, arm._q_low, arm._q_high, depth, DEPTH_END, self.abs_det[good], self._min_det)
        term = code > 0
        lat, rate = tm.arm_reward_terms(self.lateral[good], arm.force_limit, a, self.prev_action[good])
        self.prev_action[good] = a
        terms = {"alive": np.ones(len(good)), "tracking": tm.tracking_term(self.achieved[good], self.w_active[good],
                                                                         t._inv_tracking_scale),
                 "lateral_force": lat, "action_rate": rate}
        reward[good] = t.rewards.combine_batch(terms)
        horizon = (time >= t.horizon_s - 1e-9) & ~term
        reasons = np.asarray(tm.TERMINATION_REASONS, dtype=object)[code]
        reasons[horizon] = "horizon"
        terminated[good] = term
        truncated[good] = horizon
        # info rows
        info["lateral_force_N"][good] = self.lateral[good]
        info["lateral_force_vec_N"][good] = self.true_ft[good, :2]
        info["true_depth_m"][good] = depth
        info["wall_stiffness_N_m"][good] = self.stiffness[good]
        info["incision_displacement_m"][good] = st[:, 1 + self._wall_qadr]
        info["closure_error_m"][good] = self.closure[good]
        info["joint_velocity_saturated"][good] = saturated[stable]
        info["command"][good] = self.w_star[good]
        info["achieved_command"][good] = self.achieved[good]
        info["executed_command"][good] = self.w_active[good]
        info["cost"][good] = cost
        info["success"][good] = self.success[good]
        info["sim_unstable"][good] = False
        info["time_s"][good] = time
        for k, v in terms.items():
            info["reward_terms"][k][good] = v
        info["termination_reason"][good] = reasons
        info["n_clipped_actions"][good] = self.n_clipped[good]
        info["is_success"][good] = horizon & self.success[good]

    def _unstable_rows(self, rows, truncated, info) -> None:
        """The physics of envs ``rows`` blew up: last valid observation, reward 0, truncated, flagged (as the
        single env's ``_unstable_step``); the envs reset on the next step."""
        truncated[rows] = True
        info["sim_unstable"][rows] = True
        info["termination_reason"][rows] = "sim_unstable"
        for v in info["reward_terms"].values():
            v[rows] = 0.0
        info["n_clipped_actions"][rows] = self.n_clipped[rows]
        info["is_success"][rows] = False
        info["success"][rows] = self.success[rows]
        info["executed_command"][rows] = self.w_active[rows]

    def close(self, **kwargs):
        self.physics.close()
        self.template.close()
        super().close(**kwargs)
