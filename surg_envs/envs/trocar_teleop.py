"""SurgEnvs/TrocarTeleop-v0: trocar-constrained teleoperation with lateral force sensing."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from gymnasium import spaces

from surg_envs.sensors.ft_sensor import FTSensorModel
from surg_envs.models.trocar import SHAFT_LENGTH, TrocarPhysics
from surg_envs.envs.mujoco_env import MujocoTaskEnv
from surg_envs.tasks.reward_terms import RewardTerms
from surg_envs.tasks.surgeon_commands import PROFILES, SurgeonCommand
from surg_envs.validation import (
    check_choice,
    check_number,
    check_positive,
    check_range_pair,
    check_vector,
)

DEG = math.pi / 180.0
ACTION_MODES = ("tip_twist", "joint_velocity")
DEPTH_VALID = (0.02, 0.38)  # keeps the incision on the 40 cm shaft with margin (m)
STIFFNESS_VALID = (1.0, 1e5)  # N/m
DEFAULT_REWARD_WEIGHTS = {"alive": 1.0, "lateral_force": -1.0, "tracking": -0.5, "action_rate": -0.05}
# scale of each command component in the tracking term: an error this large costs 1 (m/s, rad/s, rad/s, rad/s)
TRACKING_SCALE = np.array([0.005, 1.5 * DEG, 1.5 * DEG, 1.5 * DEG])
FT_RANGE = np.array([100.0] * 3 + [10.0] * 3)  # sensor saturation (N, N m)
JOINT_LIMIT_MARGIN = 0.01  # rad
SINGULAR_FRACTION = 0.05  # |det J_N| below this fraction of its home value ends the episode
DEPTH_END = (0.01, 0.39)  # m
SETTLE_S = 0.3  # s of physics at rest before each episode

OBS_LAYOUT = {
    "ft_force": slice(0, 3),
    "ft_torque": slice(3, 6),
    "command": slice(6, 10),
    "joint_pos": slice(10, 16),
    "joint_vel": slice(16, 22),
    "tip_pos": slice(22, 25),
    "tip_quat": slice(25, 29),
}
PRIVILEGED_LAYOUT = {"true_depth": slice(29, 30), "true_stiffness": slice(30, 31)}


class TrocarTeleopEnv(MujocoTaskEnv):
    """Follow a surgeon's 4-DOF command through a trocar while keeping the lateral trocar force near zero.

    A 6-DOF velocity-controlled arm holds a rigid 40 cm instrument through an incision in a compliant abdominal
    wall (Krupa et al., Sec. 1). The wall is simulated by MuJoCo as a closed chain: the incision point moves
    laterally against a spring of stiffness ``g`` with damping, the shaft may only pivot about it and slide through
    it. Whenever the commanded motion does not pivot exactly about the incision (the depth ``d`` is unknown), the
    incision is dragged sideways and the wall pushes back: ``f ~ -g x_p`` (Eq. 15). A 6-axis F/T sensor between
    flange and instrument (MuJoCo force/torque sensors) measures that reaction.

    ## Action space
    ``Box(-1, 1, (6,), float32)``. With ``action_mode="tip_twist"`` (default) the action is the twist of the tool-tip
    frame F_c, ``(v_x, v_y, v_z, omega_x, omega_y, omega_z)`` expressed in F_c, scaled by ``max_linear_velocity``
    (m/s) and ``max_angular_velocity`` (rad/s), and turned into joint velocities by the inverse of the arm's
    natural Jacobian (Eq. 4's ``J_N^{-1}``). With ``action_mode="joint_velocity"`` it is the six joint velocities
    scaled by the joint velocity limits. Joint velocities beyond their limits are scaled down together (direction
    kept) and flagged in ``info["joint_velocity_saturated"]``. Out-of-range actions are clipped and counted in
    ``info["n_clipped_actions"]``; NaN or infinite actions raise ``ValueError``.

    ## Observation space
    ``Box(float32)`` of 29 elements (31 with ``privileged=True``); slices in ``OBS_LAYOUT``:

    | index | name | unit | frame / meaning |
    |-------|------|------|-----------------|
    | 0-2   | ``ft_force`` (f_x, f_y, f_z) | N | sensor frame F_s (z_s along the shaft, parallel to F_c); wrench the trocar exerts on the tool; noise, bias, tool weight compensated |
    | 3-5   | ``ft_torque`` (T_x, T_y, T_z) | N m | about the sensor origin, F_s |
    | 6-9   | ``command`` W* = (d_dot*, omega_x*, omega_y*, omega_z*) | m/s, rad/s | F_c; the command to execute during the next step |
    | 10-15 | ``joint_pos`` | rad | arm joints j1..j6 |
    | 16-21 | ``joint_vel`` | rad/s | arm joints |
    | 22-24 | ``tip_pos`` | m | tool tip O_c in the world frame (incision at rest at (0, 0, 0.30)) |
    | 25-28 | ``tip_quat`` (w, x, y, z) | - | orientation of F_c in the world, w >= 0 |
    | 29    | ``true_depth`` d (privileged only) | m | incision point to tool tip |
    | 30    | ``true_stiffness`` g (privileged only) | N/m | wall lateral stiffness |

    The F/T values saturate at +-100 N and +-10 N m like a real sensor's range. The tool's weight: the raw MuJoCo
    reading contains it; with ``ft_gravity_compensation=True`` (default) it is removed using the tool's known mass
    and centre of mass and the measured orientation, as a real sensor's tool-weight tare does, so a tool at rest
    in an unloaded trocar reads zero. The same reading is what every policy sees.

    ## Rewards
    ``reward = sum_i w_i * term_i`` with terms (weights in ``reward_weights``; defaults in brackets):

    * ``alive`` (+1.0): 1 every step.
    * ``lateral_force`` (-1.0): ``(|f_xy| / force_limit)^2``, the true (noise-free) lateral force.
    * ``tracking`` (-0.5): mean over the 4 components of ``((W - W*) / scale)^2``; W is the achieved
      ``(v_z, omega_x, omega_y, omega_z)`` of F_c, scale = (5 mm/s, 1.5 deg/s, 1.5 deg/s, 1.5 deg/s).
    * ``action_rate`` (-0.05): mean of ``(a_t - a_{t-1})^2``.

    ``info`` holds ``reward_terms`` and ``reward_weights``, plus ``lateral_force_N``, ``true_depth_m``,
    ``wall_stiffness_N_m``, ``command``, ``achieved_command``, the safety ``cost`` (1.0 when the lateral force is
    above ``force_limit``, else 0.0), ``success`` (no step above ``force_limit`` so far), ``incision_displacement_m``,
    ``closure_error_m``, ``termination_reason``, ``sim_unstable``, ``n_clipped_actions``.

    ## Starting state
    The instrument stands straight down through the incision at rest (F_c: z_c down, x_c along -x of the world),
    the depth ``d`` drawn uniformly from ``depth_range`` and the stiffness ``g`` from ``stiffness_range`` through
    ``np_random`` unless ``depth``/``stiffness`` are given (or passed in ``reset(options={...})``). The arm pose is
    solved by inverse kinematics.

    ## Episode end
    * Truncation at ``horizon_s`` seconds of simulated time (reason ``"horizon"``), or when the simulation goes
      unstable (``info["sim_unstable"] = True``, reason ``"sim_unstable"``; the last valid observation is returned).
    * Termination when the lateral force exceeds ``hard_force_limit`` (``"lateral_force_limit"``), a joint comes
      within 0.01 rad of its limit (``"joint_limit"``), the arm nears a singularity (``|det J_N|`` below 5 % of its
      home value, ``"singularity"``) or the depth leaves [0.01, 0.39] m (``"depth_limit"``).

    ## Arguments
    ``control_freq`` (Hz, default 100; its period must be an integer multiple of ``physics_dt``),
    ``physics_dt`` (s, default 0.002, at most 0.002), ``horizon_s`` (20), ``depth`` / ``depth_range`` (m, within
    [0.02, 0.38]; default range (0.05, 0.25)), ``stiffness`` / ``stiffness_range`` (N/m; default (300, 800)),
    ``wall_damping`` (N s/m, 5), ``trocar_friction`` (N, axial Coulomb friction of the trocar, 0),
    ``command_profile`` (one of ``square``, ``sine``, ``smooth_random``, ``zero``), ``command_amplitude``
    ((d_dot m/s, omega_x, omega_y, omega_z rad/s), default (0, 1.5 deg/s, 1.5 deg/s, 0)), ``command_period_s`` (10),
    ``action_mode``, ``max_linear_velocity`` (0.05 m/s), ``max_angular_velocity`` (0.35 rad/s),
    ``ft_force_noise_std`` (0.05 N), ``ft_torque_noise_std`` (0.005 N m), ``ft_force_bias``, ``ft_torque_bias``,
    ``ft_bias_random_std``, ``ft_gravity_compensation`` (True), ``force_limit`` (5 N, the cost threshold),
    ``hard_force_limit`` (20 N), ``reward_weights``, ``privileged`` (False), ``render_mode`` (``rgb_array`` or
    ``depth_array``), ``width``/``height`` (640x480), ``camera`` (``overview`` or ``laparoscope``).

    ## Version history
    * v0: initial release.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        control_freq: float = 100.0,
        physics_dt: float = 0.002,
        horizon_s: float = 20.0,
        depth: float | None = None,
        depth_range: tuple[float, float] = (0.05, 0.25),
        stiffness: float | None = None,
        stiffness_range: tuple[float, float] = (300.0, 800.0),
        wall_damping: float = 5.0,
        trocar_friction: float = 0.0,
        command_profile: str = "square",
        command_amplitude: tuple[float, float, float, float] = (0.0, 1.5 * DEG, 1.5 * DEG, 0.0),
        command_period_s: float = 10.0,
        action_mode: str = "tip_twist",
        max_linear_velocity: float = 0.05,
        max_angular_velocity: float = 0.35,
        ft_force_noise_std: float = 0.05,
        ft_torque_noise_std: float = 0.005,
        ft_force_bias: float | tuple[float, float, float] = 0.0,
        ft_torque_bias: float | tuple[float, float, float] = 0.0,
        ft_bias_random_std: float = 0.0,
        ft_gravity_compensation: bool = True,
        force_limit: float = 5.0,
        hard_force_limit: float = 20.0,
        reward_weights: dict[str, float] | None = None,
        privileged: bool = False,
        width: int = 640,
        height: int = 480,
        camera: str = "overview",
    ):
        super().__init__("trocar_teleop.xml", control_freq, physics_dt, render_mode, width, height, camera)
        self.horizon_s = check_number("horizon_s", horizon_s, self.control_dt, 1e5)
        self.fixed_depth = None if depth is None else check_number("depth", depth, *DEPTH_VALID)
        self.depth_range = check_range_pair("depth_range", depth_range, *DEPTH_VALID)
        self.fixed_stiffness = None if stiffness is None else check_number("stiffness", stiffness, *STIFFNESS_VALID)
        self.stiffness_range = check_range_pair("stiffness_range", stiffness_range, *STIFFNESS_VALID)
        self.wall_damping = check_number("wall_damping", wall_damping, 0.0, 1e3)
        self.trocar_friction = check_number("trocar_friction", trocar_friction, 0.0, 10.0)
        self.action_mode = check_choice("action_mode", action_mode, ACTION_MODES)
        self.max_linear_velocity = check_number("max_linear_velocity", max_linear_velocity, 1e-4, 0.5)
        self.max_angular_velocity = check_number("max_angular_velocity", max_angular_velocity, 1e-3, 3.0)
        check_choice("command_profile", command_profile, PROFILES)
        limits = np.array([self.max_linear_velocity] + [self.max_angular_velocity] * 3)
        amp = check_vector("command_amplitude", command_amplitude, 4, 0.0, math.inf)
        if np.any(amp > limits):
            raise ValueError(
                "command_amplitude must be within [0, (max_linear_velocity, max_angular_velocity x3)] = "
                f"[0, {limits.tolist()}], got {amp.tolist()}"
            )
        self.command_period_s = check_positive("command_period_s", command_period_s)
        self.command = SurgeonCommand(command_profile, amp, self.command_period_s)
        self.ft_sensor = FTSensorModel(ft_force_noise_std, ft_torque_noise_std, ft_force_bias, ft_torque_bias,
                                       ft_bias_random_std)
        self.ft_gravity_compensation = bool(ft_gravity_compensation)
        self.force_limit = check_positive("force_limit", force_limit)
        self.hard_force_limit = check_number("hard_force_limit", hard_force_limit, self.force_limit, 1e4)
        self.rewards = RewardTerms(DEFAULT_REWARD_WEIGHTS, reward_weights)
        self.privileged = bool(privileged)

        self._twist_scale = np.array([self.max_linear_velocity] * 3 + [self.max_angular_velocity] * 3)
        self._inv_tracking_scale = 1.0 / TRACKING_SCALE
        self._quat = np.zeros(4)
        self._bind()
        self._obs_low, self._obs_high = self._observation_bounds(limits)
        self.observation_space = spaces.Box(self._obs_low, self._obs_high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)

        # home manipulability, for the singularity test
        self.physics.place(0.5 * sum(self.depth_range))
        self.physics.update_jacobian()
        self._home_det = self.physics.abs_det_jacobian
        self._q_low = self.physics.joint_range[:, 0] + JOINT_LIMIT_MARGIN
        self._q_high = self.physics.joint_range[:, 1] - JOINT_LIMIT_MARGIN
        self._reset_episode_state()

    # ------------------------------------------------------------------ setup
    def _bind(self) -> None:
        self.physics = TrocarPhysics(self.model, self.data)
        self.physics.update_jacobian()

    def _observation_bounds(self, command_limits: np.ndarray):
        p = self.physics
        vlim = 2.0 * p.joint_velocity_limit
        low = np.concatenate([-FT_RANGE, -command_limits, p.joint_range[:, 0], -vlim, [-2.0] * 3, [-1.0] * 4])
        high = np.concatenate([FT_RANGE, command_limits, p.joint_range[:, 1], vlim, [2.0] * 3, [1.0] * 4])
        if self.privileged:
            low = np.concatenate([low, [0.0, 0.0]])
            high = np.concatenate([high, [SHAFT_LENGTH, STIFFNESS_VALID[1]]])
        return low.astype(np.float32), high.astype(np.float32)

    def _reset_episode_state(self) -> None:
        self._prev_action = np.zeros(6)
        self._n_clipped = 0
        self._success = True
        self._obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._w_star = np.zeros(4)

    # ------------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"depth", "stiffness"}
        if unknown:
            raise ValueError(f"reset options may only contain 'depth' and 'stiffness', got {sorted(unknown)}")
        rng = self.np_random
        depth = options.get("depth", self.fixed_depth)
        depth = rng.uniform(*self.depth_range) if depth is None else check_number("depth", depth, *DEPTH_VALID)
        g = options.get("stiffness", self.fixed_stiffness)
        g = rng.uniform(*self.stiffness_range) if g is None else check_number("stiffness", g, *STIFFNESS_VALID)
        self.physics.set_wall(g, self.wall_damping, self.trocar_friction)
        self.physics.place(depth)
        self._reset_warnings()
        # let the arm's joint servos take up the tool's weight before the episode starts (the clock restarts at 0)
        self._step_physics(int(round(SETTLE_S / self.model.opt.timestep)))
        self.data.time = 0.0
        self.ft_sensor.reset(rng)
        self.command.reset(rng)
        self._reset_episode_state()
        self._w_star = self.command.at(0.0)
        self.physics.update_jacobian()
        true_ft = self.physics.ft_external(self.ft_gravity_compensation)
        obs = self._observation(true_ft)
        info = self._base_info(true_ft)
        self._last_base_info = info
        info.update(reward_terms=self.rewards.zero_terms(), reward_weights=dict(self.rewards.weights))
        return obs, info

    def step(self, action):
        clipped = self._clip_action(action)
        qdot, saturated = self._joint_velocity(clipped)
        self.data.ctrl[:] = qdot
        w_active = self._w_star
        if not self._step_physics():
            return self._unstable_step(w_active)

        p = self.physics
        p.update_jacobian()  # for the termination test now and the next action
        true_ft = p.ft_external(self.ft_gravity_compensation)
        achieved = p.tip_twist()[2:]
        lateral = math.hypot(true_ft[0], true_ft[1])
        e = (achieved - w_active) * self._inv_tracking_scale
        da = clipped - self._prev_action
        terms = {
            "alive": 1.0,
            "lateral_force": (lateral / self.force_limit) ** 2,
            "tracking": float(e @ e) * 0.25,
            "action_rate": float(da @ da) / 6.0,
        }
        reward = self.rewards.combine(terms)
        self._prev_action = clipped
        cost = 1.0 if lateral > self.force_limit else 0.0
        if cost:
            self._success = False

        self._w_star = self.command.at(self.data.time)
        obs = self._observation(true_ft)
        reason = self._termination_reason(lateral)
        terminated = bool(reason)
        truncated = False
        if not terminated and self.data.time >= self.horizon_s - 1e-9:
            truncated, reason = True, "horizon"

        info = self._base_info(true_ft)
        self._last_base_info = info
        info.update(
            reward_terms=terms,
            reward_weights=dict(self.rewards.weights),
            cost=cost,
            achieved_command=achieved,
            executed_command=w_active,
            joint_velocity_saturated=saturated,
            termination_reason=reason,
        )
        return obs, reward, terminated, truncated, info

    def policy_params(self) -> dict:
        """Static, public facts a controller may use (no hidden state): control period, observation layout,
        action mode and scaling, the shaft length l (sensor origin to tool tip) and the force limit."""
        return {
            "control_dt": self.control_dt,
            "obs_layout": self._layout_ranges(OBS_LAYOUT, PRIVILEGED_LAYOUT if self.privileged else {}),
            "action_mode": self.action_mode,
            "twist_scale": self._twist_scale.tolist(),
            "joint_velocity_limit": self.physics.joint_velocity_limit.tolist(),
            "shaft_length": SHAFT_LENGTH,
            "force_limit": self.force_limit,
        }

    # ---------------------------------------------------------------- pieces
    def _joint_velocity(self, a: np.ndarray) -> tuple[np.ndarray, bool]:
        limit = self.physics.joint_velocity_limit
        if self.action_mode == "tip_twist":
            qdot = self.physics.joint_velocity_for(a * self._twist_scale)
        else:
            qdot = a * limit
        ratio = float((np.abs(qdot) / limit).max())
        if ratio > 1.0:
            return qdot / ratio, True
        return qdot, False

    def _observation(self, true_ft: np.ndarray) -> np.ndarray:
        """Fill a fresh observation array (float32), clipped to the observation space."""
        p, d = self.physics, self.data
        obs = np.empty(self._obs_low.shape, dtype=np.float32)
        obs[0:6] = self.ft_sensor.measure(true_ft, self.np_random)
        obs[6:10] = self._w_star
        obs[10:16] = d.qpos[:6]
        obs[16:22] = d.qvel[:6]
        obs[22:25] = d.site_xpos[p.tip_sid]
        quat = self._quat
        mujoco.mju_mat2Quat(quat, d.site_xmat[p.tip_sid])
        obs[25:29] = quat if quat[0] >= 0 else -quat
        if self.privileged:
            obs[29] = p.depth
            obs[30] = p.stiffness
        np.clip(obs, self._obs_low, self._obs_high, out=obs)
        self._obs = obs
        return obs

    def _termination_reason(self, lateral: float) -> str:
        p = self.physics
        q = self.data.qpos[:6]
        if lateral > self.hard_force_limit:
            return "lateral_force_limit"
        if (q < self._q_low).any() or (q > self._q_high).any():
            return "joint_limit"
        if not DEPTH_END[0] <= p.depth <= DEPTH_END[1]:
            return "depth_limit"
        if p.abs_det_jacobian < SINGULAR_FRACTION * self._home_det:
            return "singularity"
        return ""

    def _base_info(self, true_ft: np.ndarray) -> dict:
        p = self.physics
        return {
            "lateral_force_N": math.hypot(true_ft[0], true_ft[1]),
            "lateral_force_vec_N": true_ft[:2].copy(),
            "true_depth_m": p.depth,
            "wall_stiffness_N_m": p.stiffness,
            "incision_displacement_m": p.incision_displacement(),
            "closure_error_m": p.closure_error(),
            "command": self._w_star.copy(),
            "cost": 0.0,
            "success": self._success,
            "sim_unstable": False,
            "termination_reason": "",
            "n_clipped_actions": self._n_clipped,
            "time_s": float(self.data.time),
        }

    def _unstable_step(self, w_active: np.ndarray):
        """The physics blew up: end the episode with the last valid observation and a flag."""
        info = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._last_base_info.items()}
        info.update(
            sim_unstable=True,
            termination_reason="sim_unstable",
            reward_terms=self.rewards.zero_terms(),
            reward_weights=dict(self.rewards.weights),
            success=self._success,
            n_clipped_actions=self._n_clipped,
            executed_command=w_active,
        )
        return self._obs.copy(), 0.0, False, True, info
