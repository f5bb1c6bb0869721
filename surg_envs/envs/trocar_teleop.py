"""SurgEnvs/TrocarTeleop-v0/-v1: trocar-constrained teleoperation with lateral force sensing."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from surg_envs.envs import trocar_math as tm
from surg_envs.envs.mujoco_env import MujocoTaskEnv
from surg_envs.envs.obs_layout import ObsLayout, symmetric
from surg_envs.envs.trocar_arm import (
    ARM_KWARGS,
    CLOSURE_LIMIT_M,
    JOINT_POSITION_NOISE,
    JOINT_VELOCITY_NOISE,
    MAX_SHAFT_TILT_DEG,
    RESET_OPTIONS,
    REWARD_WEIGHTS,
    TIP_START_RANGE,
    TrocarArm,
)
from surg_envs.tasks.reward_terms import RewardTerms
from surg_envs.tasks.surgeon_commands import PROFILES, SurgeonCommand
from surg_envs.validation import check_bool, check_choice, check_number, check_vector

DEG = math.pi / 180.0
DEFAULT_REWARD_WEIGHTS = {"alive": 1.0, "lateral_force": REWARD_WEIGHTS["lateral_force"], "tracking": -0.5,
                          "action_rate": REWARD_WEIGHTS["action_rate"]}
# scale of each command component in the tracking term: an error this large costs 1 (m/s, rad/s, rad/s, rad/s)
TRACKING_SCALE = np.array([0.005, 1.5 * DEG, 1.5 * DEG, 1.5 * DEG])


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
    ``Box(float32)`` of 29 elements (31 with ``privileged=True``); slices in
    ``policy_params()["obs_layout"]`` (declared once, in ``self.layout``):

    | index | name | unit | frame / meaning |
    |-------|------|------|-----------------|
    | 0-2   | ``ft_force`` (f_x, f_y, f_z) | N | sensor frame F_s (z_s along the shaft, parallel to F_c); wrench the trocar exerts on the tool; noise, bias, tool weight compensated |
    | 3-5   | ``ft_torque`` (T_x, T_y, T_z) | N m | about the sensor origin, F_s |
    | 6-9   | ``command`` W* = (d_dot*, omega_x*, omega_y*, omega_z*) | m/s, rad/s | F_c; the command to execute during the next step |
    | 10-15 | ``joint_pos`` | rad | arm joints j1..j6 |
    | 16-21 | ``joint_vel`` | rad/s | arm joints |
    | 22-24 | ``tip_pos`` | m | tool tip O_c in the robot base frame (v0: the world frame, incision at rest at (0, 0, 0.30)) |
    | 25-28 | ``tip_quat`` (w, x, y, z) | - | orientation of F_c in the robot base frame (= the world's axes), w >= 0 |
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
    The instrument goes through the incision at rest, the depth ``d`` drawn uniformly from ``depth_range`` and the
    stiffness ``g`` from ``stiffness_range`` through ``np_random`` unless ``depth``/``stiffness`` are given (or passed
    in ``reset(options={...})``). v1: the port's position relative to the robot base is unknown to the robot: the
    tip starts in ``tip_start_range`` (robot base frame) with the shaft tilted from the vertical by up to
    ``max_shaft_tilt_deg`` (or ``shaft_tilt_deg``), the port ``d`` behind it along the shaft, or at ``port_position``
    when given (see ``surg_envs/envs/trocar_arm.py``); the controller compensates the instrument's weight
    (``payload_compensation``) and the episode starts at rest. v0: the incision at (0, 0, 0.30) m in the world,
    the tool straight down (F_c: z_c down, x_c along -x of the world). The arm pose is solved by inverse
    kinematics.

    ## Episode end
    * Truncation at ``horizon_s`` seconds of simulated time (reason ``"horizon"``), or when the simulation goes
      unstable (``info["sim_unstable"] = True``, reason ``"sim_unstable"``; the last valid observation is returned).
    * Termination when the trocar chain's closure error exceeds ``closure_limit_m`` (1 mm, v1; ``"trocar_closure"``,
      ``info["closure_error_m"]``), the lateral force exceeds ``hard_force_limit`` (``"lateral_force_limit"``), a joint comes
      within 0.01 rad of its limit (``"joint_limit"``), the arm nears a singularity (``|det J_N|`` below 5 % of its
      home value, ``"singularity"``) or the depth leaves [0.01, 0.39] m (``"depth_limit"``).
    * ``info["is_success"]`` is True on the last step of an episode that reached ``horizon_s`` with no step above
      ``force_limit``.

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
    ``hard_force_limit`` (20 N), ``port_placement`` (``random``; v0 ``legacy``), ``port_position`` (None: drawn),
    ``tip_start_range`` (m, base frame, ((0.56, 0.64), (-0.06, 0.06), (0.11, 0.19))), ``shaft_tilt_deg`` (None:
    drawn), ``max_shaft_tilt_deg`` (15), ``rigid_closure`` (True; v0 False), ``closure_limit_m`` (0.001; v0 None),
    ``payload_compensation`` (True; v0 False), ``joint_position_noise_std`` (2e-6 rad; v0 0),
    ``joint_velocity_noise_std`` (2e-4 rad/s; v0 0), ``reward_weights``, ``privileged`` (False), ``render_mode``
    (``rgb_array`` or
    ``depth_array``), ``width``/``height`` (640x480), ``camera`` (``overview`` or ``laparoscope``).

    ## Version history
    * v1: the depth is truly unknown (random port placement relative to the robot base, tilted start, poses in
      the base frame, payload compensation, encoder noise; a linear regression from the first observations to
      ``d`` explains < 10 % of its variance, ``tests/test_trocar_v1.py``); the trocar closure is rigid (within
      0.3 mm up to 20 N at every depth) and its failure ends the episode (``"trocar_closure"``).
    * v0: initial release (kept frozen: its registration row passes the legacy arm kwargs).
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
        port_placement: str = "random",
        port_position: tuple[float, float, float] | None = None,
        tip_start_range=TIP_START_RANGE,
        shaft_tilt_deg: float | None = None,
        max_shaft_tilt_deg: float = MAX_SHAFT_TILT_DEG,
        rigid_closure: bool = True,
        closure_limit_m: float | None = CLOSURE_LIMIT_M,
        payload_compensation: bool = True,
        joint_position_noise_std: float = JOINT_POSITION_NOISE,
        joint_velocity_noise_std: float = JOINT_VELOCITY_NOISE,
        reward_weights: dict[str, float] | None = None,
        privileged: bool = False,
        width: int = 640,
        height: int = 480,
        camera: str = "overview",
    ):
        super().__init__("trocar_teleop.xml", control_freq, physics_dt, render_mode, width, height, camera)
        self.horizon_s = check_number("horizon_s", horizon_s, self.control_dt, 1e5)
        arm_kwargs = {k: v for k, v in locals().items() if k in ARM_KWARGS}
        check_choice("command_profile", command_profile, PROFILES)
        if action_mode == "fulcrum_twist":  # its 4-DOF command would be the surgeon's: the action stays 6-d here
            raise ValueError("action_mode must be 'tip_twist' or 'joint_velocity' for TrocarTeleop "
                             "('fulcrum_twist' is for the clamping and suction envs), got 'fulcrum_twist'")
        self.arm = TrocarArm(self.model, self.data, **arm_kwargs)
        self.action_mode = self.arm.action_mode
        limits = self.arm.command_limits
        amp = check_vector("command_amplitude", command_amplitude, 4, 0.0, math.inf)
        if np.any(amp > limits):
            raise ValueError(
                "command_amplitude must be within [0, (max_linear_velocity, max_angular_velocity x3)] = "
                f"[0, {limits.tolist()}], got {amp.tolist()}"
            )
        self.command_period_s = check_number("command_period_s", command_period_s, 0.05, 1e5)
        self.command = SurgeonCommand(command_profile, amp, self.command_period_s)
        self.rewards = RewardTerms(DEFAULT_REWARD_WEIGHTS, reward_weights)
        self.privileged = check_bool("privileged", privileged)
        self._inv_tracking_scale = 1.0 / TRACKING_SCALE
        arm = self.arm
        blocks = [*arm.sensor_blocks(),
                  symmetric("command", 4, limits, "m/s, rad/s",
                            "W* = (d_dot*, omega_x*, omega_y*, omega_z*) in F_c; the command to execute next"),
                  *arm.kinematic_blocks()]
        if self.privileged:
            blocks += arm.privileged_blocks()
        self.layout = ObsLayout(blocks)
        self.observation_space = self.layout.space()
        self.action_space = spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
        self._success = True
        self._w_star = np.zeros(4)
        self._w_active = np.zeros(4)
        self._achieved = np.zeros(4)
        self._cost = 0.0

    def _bind(self) -> None:
        self.arm.bind(self.model, self.data)

    @property
    def physics(self):
        """The trocar arm's physics accessor (``surg_envs/models/trocar.py``)."""
        return self.arm.physics

    # ------------------------------------------------------------------ hooks
    def _reset_task(self, options: dict) -> None:
        self._check_reset_options(options, RESET_OPTIONS)
        rng = self.np_random
        self.arm.reset(rng, options, self._settle, self.model)
        self.command.reset(rng)
        self._success = True
        self._cost = 0.0
        self._w_star = self.command.at(0.0)
        self._w_active = self._w_star

    def _apply_action(self, a: np.ndarray) -> None:
        self._action = a
        self.arm.apply(a)
        self._w_active = self._w_star

    def _after_physics(self) -> None:
        arm = self.arm
        arm.measure()
        self._achieved = arm.physics.tip_twist()[2:]
        self._cost = arm.cost()
        if self._cost:
            self._success = False
        self._w_star = self.command.at(self.data.time)

    def _observation(self) -> np.ndarray:
        """Fill a fresh observation array (float32), clipped to the observation space."""
        sl = self.layout.slices
        obs = np.empty(self.layout.size, dtype=np.float32)
        self.arm.write_sensor(obs, sl, self.np_random)
        obs[sl["command"]] = self._w_star
        self.arm.write_kinematics(obs, sl, self.np_random)
        if self.privileged:
            self.arm.write_privileged(obs, sl)
        np.clip(obs, self.layout.low, self.layout.high, out=obs)
        return obs

    def _info(self) -> dict:
        return {
            **self.arm.info(),
            "command": self._w_star.copy(),
            "achieved_command": self._achieved.copy(),
            "executed_command": self._w_active.copy(),
            "cost": self._cost,
            "success": self._success,
            "sim_unstable": False,
            "time_s": float(self.data.time),
        }

    def _termination_reason(self, info: dict) -> str:
        return self.arm.termination_reason()

    def _reward_terms(self, info: dict, terminated: bool) -> dict[str, float]:
        tracking = tm.tracking_term(self._achieved[None], self._w_active[None], self._inv_tracking_scale)
        return {"alive": 1.0, "tracking": float(tracking[0]), **self.arm.reward_terms(self._action)}

    def _episode_succeeded(self, info: dict, reason: str) -> bool:
        return reason == "horizon" and self._success

    def _unstable_info(self) -> dict:
        return {"success": self._success, "executed_command": self._w_active.copy()}

    def _policy_params(self) -> dict:
        """The arm's public facts (action scaling, joint velocity limits, shaft length l, force limit)."""
        return self.arm.policy_params()
