"""The arm-through-a-trocar component shared by every trocar scene (teleoperation, vessel clamping, suction).

A 6-DOF velocity-controlled arm holds a rigid 40 cm instrument through an incision in a compliant abdominal wall
(Krupa et al., Sec. 1), simulated by MuJoCo as a closed chain (``models/assets/trocar_arm/``). This component owns,
for the env that composes it: validation of the shared kwargs, the per-episode wall and placement (with the
settle), the action mapping (tip twist through ``J_N^{-1}``, Eq. 4, or joint velocity), the F/T measurement, the
arm's observation blocks, its terminations, its reward terms, its ``info`` entries and its ``policy_params()``.
Joint, actuator and sensor addresses are looked up by name (``TrocarPhysics``), so a scene may add bodies,
joints and actuators (a gripper, a suction pump) anywhere.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

from surg_envs.envs.obs_layout import ObsBlock, symmetric
from surg_envs.models.trocar import SHAFT_LENGTH, TrocarPhysics
from surg_envs.sensors.ft_sensor import FTSensorModel
from surg_envs.validation import check_choice, check_number, check_positive, check_range_pair

ACTION_MODES = ("tip_twist", "joint_velocity")
DEPTH_VALID = (0.02, 0.38)  # keeps the incision on the 40 cm shaft with margin (m)
STIFFNESS_VALID = (1.0, 1e5)  # N/m
FT_RANGE = np.array([100.0] * 3 + [10.0] * 3)  # sensor saturation (N, N m)
JOINT_LIMIT_MARGIN = 0.01  # rad
SINGULAR_FRACTION = 0.05  # |det J_N| below this fraction of its home value ends the episode
DEPTH_END = (0.01, 0.39)  # m
SETTLE_S = 0.3  # s of physics at rest before each episode
#: the arm's reward terms and their default weights
REWARD_WEIGHTS = {"lateral_force": -1.0, "action_rate": -0.05}
#: constructor kwargs of the arm (and their defaults); the envs pass them through
ARM_KWARGS = dict(
    depth=None, depth_range=(0.05, 0.25), stiffness=None, stiffness_range=(300.0, 800.0), wall_damping=5.0,
    trocar_friction=0.0, action_mode="tip_twist", max_linear_velocity=0.05, max_angular_velocity=0.35,
    ft_force_noise_std=0.05, ft_torque_noise_std=0.005, ft_force_bias=0.0, ft_torque_bias=0.0,
    ft_bias_random_std=0.0, ft_gravity_compensation=True, force_limit=5.0, hard_force_limit=20.0,
)


class TrocarArm:
    """The arm, its F/T sensor and the trocar port of one env (composition, not a base class).

    Args: the keys of :data:`ARM_KWARGS` (documented in the envs' Arguments tables), and the env's
    ``model``/``data``.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, depth, depth_range, stiffness,
                 stiffness_range, wall_damping, trocar_friction, action_mode, max_linear_velocity,
                 max_angular_velocity, ft_force_noise_std, ft_torque_noise_std, ft_force_bias, ft_torque_bias,
                 ft_bias_random_std, ft_gravity_compensation, force_limit, hard_force_limit):
        self.fixed_depth = None if depth is None else check_number("depth", depth, *DEPTH_VALID)
        self.depth_range = check_range_pair("depth_range", depth_range, *DEPTH_VALID)
        self.fixed_stiffness = None if stiffness is None else check_number("stiffness", stiffness, *STIFFNESS_VALID)
        self.stiffness_range = check_range_pair("stiffness_range", stiffness_range, *STIFFNESS_VALID)
        self.wall_damping = check_number("wall_damping", wall_damping, 0.0, 1e3)
        self.trocar_friction = check_number("trocar_friction", trocar_friction, 0.0, 10.0)
        self.action_mode = check_choice("action_mode", action_mode, ACTION_MODES)
        self.max_linear_velocity = check_number("max_linear_velocity", max_linear_velocity, 1e-4, 0.5)
        self.max_angular_velocity = check_number("max_angular_velocity", max_angular_velocity, 1e-3, 3.0)
        self.ft_sensor = FTSensorModel(ft_force_noise_std, ft_torque_noise_std, ft_force_bias, ft_torque_bias,
                                       ft_bias_random_std)
        self.ft_gravity_compensation = bool(ft_gravity_compensation)
        self.force_limit = check_positive("force_limit", force_limit)
        self.hard_force_limit = check_number("hard_force_limit", hard_force_limit, self.force_limit, 1e4)
        self.twist_scale = np.array([self.max_linear_velocity] * 3 + [self.max_angular_velocity] * 3)
        self._quat = np.zeros(4)
        self.bind(model, data)
        # home manipulability, for the singularity test
        p = self.physics
        p.place(0.5 * sum(self.depth_range))
        p.update_jacobian()
        self._home_det = p.abs_det_jacobian
        self._q_low = p.joint_range[:, 0] + JOINT_LIMIT_MARGIN
        self._q_high = p.joint_range[:, 1] - JOINT_LIMIT_MARGIN
        self.true_ft = np.zeros(6)
        self.lateral = 0.0
        self.saturated = False
        self.prev_action = np.zeros(6)

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """(Re)create the physics accessor (after construction and unpickling)."""
        self.physics = TrocarPhysics(model, data)
        self.physics.update_jacobian()

    @property
    def command_limits(self) -> np.ndarray:
        """Largest 4-DOF command ``(d_dot, omega_x, omega_y, omega_z)`` the arm executes (m/s, rad/s)."""
        return np.array([self.max_linear_velocity] + [self.max_angular_velocity] * 3)

    # -------------------------------------------------------------- episode
    def reset(self, rng: np.random.Generator, options: dict, settle: Callable[[int], bool], model) -> None:
        """Draw depth ``d`` and stiffness ``g`` (``options`` or fixed values win), set the wall, place the tool
        through the incision, let the servos take up the tool's weight (``SETTLE_S``; the clock restarts at 0),
        reset the F/T sensor's bias and the measurement state."""
        depth = options.get("depth", self.fixed_depth)
        depth = rng.uniform(*self.depth_range) if depth is None else check_number("depth", depth, *DEPTH_VALID)
        g = options.get("stiffness", self.fixed_stiffness)
        g = rng.uniform(*self.stiffness_range) if g is None else check_number("stiffness", g, *STIFFNESS_VALID)
        p = self.physics
        p.set_wall(g, self.wall_damping, self.trocar_friction)
        p.place(depth)
        settle(int(round(SETTLE_S / model.opt.timestep)))
        p.data.time = 0.0
        self.ft_sensor.reset(rng)
        self.prev_action = np.zeros(6)
        self.saturated = False
        self.measure()

    def apply(self, a: np.ndarray) -> None:
        """Send a normalised action: a tip twist in F_c (through ``J_N^{-1}``) or joint velocities. Joint
        velocities beyond their limits are scaled down together (direction kept); ``saturated`` says so."""
        p = self.physics
        limit = p.joint_velocity_limit
        if self.action_mode == "tip_twist":
            qdot = p.joint_velocity_for(a * self.twist_scale)
        else:
            qdot = a * limit
        ratio = float((np.abs(qdot) / limit).max())
        self.saturated = ratio > 1.0
        p.set_joint_velocity_command(qdot / ratio if self.saturated else qdot)

    def measure(self) -> None:
        """Read the new physics state: ``J_N`` (for terminations and the next action) and the true wrench."""
        p = self.physics
        p.update_jacobian()
        self.true_ft = p.ft_external(self.ft_gravity_compensation)
        self.lateral = math.hypot(self.true_ft[0], self.true_ft[1])

    # ---------------------------------------------------------- observation
    def sensor_blocks(self) -> list[ObsBlock]:
        return [
            symmetric("ft_force", 3, FT_RANGE[:3], "N", "sensor frame F_s (z_s along the shaft, parallel to F_c); "
                      "wrench the trocar exerts on the tool; noise, bias, tool weight compensated"),
            symmetric("ft_torque", 3, FT_RANGE[3:], "N m", "about the sensor origin, F_s"),
        ]

    def kinematic_blocks(self) -> list[ObsBlock]:
        p = self.physics
        vlim = 2.0 * p.joint_velocity_limit
        return [
            ObsBlock("joint_pos", 6, p.joint_range[:, 0].tolist(), p.joint_range[:, 1].tolist(), "rad",
                     "arm joints j1..j6"),
            symmetric("joint_vel", 6, vlim, "rad/s", "arm joints"),
            symmetric("tip_pos", 3, 2.0, "m", "tool tip O_c in the world frame"),
            symmetric("tip_quat", 4, 1.0, "-", "orientation (w, x, y, z) of F_c in the world, w >= 0"),
        ]

    def privileged_blocks(self) -> list[ObsBlock]:
        return [ObsBlock("true_depth", 1, 0.0, SHAFT_LENGTH, "m", "incision point to tool tip (privileged only)"),
                ObsBlock("true_stiffness", 1, 0.0, STIFFNESS_VALID[1], "N/m",
                         "wall lateral stiffness (privileged only)")]

    def write_sensor(self, obs: np.ndarray, slices: dict, rng: np.random.Generator) -> None:
        reading = self.ft_sensor.measure(self.true_ft, rng)
        obs[slices["ft_force"]] = reading[:3]
        obs[slices["ft_torque"]] = reading[3:]

    def write_kinematics(self, obs: np.ndarray, slices: dict) -> None:
        p, d = self.physics, self.physics.data
        obs[slices["joint_pos"]] = p.joint_positions()
        obs[slices["joint_vel"]] = p.joint_velocities()
        obs[slices["tip_pos"]] = d.site_xpos[p.tip_sid]
        quat = self._quat
        mujoco.mju_mat2Quat(quat, d.site_xmat[p.tip_sid])
        obs[slices["tip_quat"]] = quat if quat[0] >= 0 else -quat

    def write_privileged(self, obs: np.ndarray, slices: dict) -> None:
        obs[slices["true_depth"]] = self.physics.depth
        obs[slices["true_stiffness"]] = self.physics.stiffness

    # ----------------------------------------------------- task interface
    def termination_reason(self) -> str:
        """``lateral_force_limit``, ``joint_limit``, ``depth_limit``, ``singularity`` or ``""``."""
        p = self.physics
        q = p.joint_positions()
        if self.lateral > self.hard_force_limit:
            return "lateral_force_limit"
        if (q < self._q_low).any() or (q > self._q_high).any():
            return "joint_limit"
        if not DEPTH_END[0] <= p.depth <= DEPTH_END[1]:
            return "depth_limit"
        if p.abs_det_jacobian < SINGULAR_FRACTION * self._home_det:
            return "singularity"
        return ""

    def reward_terms(self, a: np.ndarray) -> dict[str, float]:
        """``lateral_force = (|f_xy| / force_limit)^2`` (true, noise-free force) and ``action_rate`` = mean of
        ``(a_t - a_{t-1})^2`` over the arm's 6 action components; remembers ``a``."""
        da = a - self.prev_action
        self.prev_action = a
        return {"lateral_force": (self.lateral / self.force_limit) ** 2, "action_rate": float(da @ da) / 6.0}

    def cost(self) -> float:
        """The safety cost: 1.0 when the lateral force is above ``force_limit``, else 0.0."""
        return 1.0 if self.lateral > self.force_limit else 0.0

    def info(self) -> dict:
        p = self.physics
        return {
            "lateral_force_N": self.lateral,
            "lateral_force_vec_N": self.true_ft[:2].copy(),
            "true_depth_m": p.depth,
            "wall_stiffness_N_m": p.stiffness,
            "incision_displacement_m": p.incision_displacement(),
            "closure_error_m": p.closure_error(),
            "joint_velocity_saturated": self.saturated,
        }

    def policy_params(self) -> dict:
        """The arm's public facts: action scaling, joint velocity limits, the shaft length l (sensor origin to
        tool tip) and the force limit."""
        return {
            "twist_scale": self.twist_scale.tolist(),
            "joint_velocity_limit": self.physics.joint_velocity_limit.tolist(),
            "shaft_length": SHAFT_LENGTH,
            "force_limit": self.force_limit,
        }
