"""The arm-through-a-trocar component shared by every trocar scene (teleoperation, vessel clamping, suction).

A 6-DOF velocity-controlled arm holds a rigid 40 cm instrument through an incision in a compliant abdominal wall
(Krupa et al., Sec. 1), simulated by MuJoCo as a closed chain (``models/assets/trocar_arm/``). This component owns,
for the env that composes it: validation of the shared kwargs, the per-episode wall and placement (with the
settle), the action mapping (tip twist through ``J_N^{-1}``, Eq. 4; joint velocity; or the 4-DOF fulcrum command
inside the Eq. 5 force loop, ``fulcrum_twist``), the F/T measurement, the
arm's observation blocks, its terminations, its reward terms, its ``info`` entries and its ``policy_params()``.
Joint, actuator and sensor addresses are looked up by name (``TrocarPhysics``), so a scene may add bodies,
joints and actuators (a gripper, a suction pump) anywhere.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

from surg_envs.envs import trocar_math as tm
from surg_envs.envs import trocar_one as t1
from surg_envs.envs.obs_layout import ObsBlock, symmetric
from surg_envs.geometry import se3
from surg_envs.geometry.trocar_kinematics import tip_twist_from_trocar_twist
from surg_envs.models.trocar import HOME_TIP_ROTATION, SHAFT_LENGTH, TrocarPhysics
from surg_envs.sensors.ft_sensor import FTSensorModel
from surg_envs.validation import check_bool, check_choice, check_number, check_range_pair, check_vector

ACTION_MODES = ("tip_twist", "joint_velocity", "fulcrum_twist")
#: ``action_mode="fulcrum_twist"``: apparent damping k of the lateral force loop (m/(s N)) and the constant depth
#: estimate d_hat (m) the rotations are executed about (Krupa et al., Eq. 5 with the constant-depth strategy of
#: Sec. 1.3). k = 0.01: the loop's rate k g is 3-8 1/s on the 300-800 N/m walls (k g dt <= 0.08 at 100 Hz) and a
#: depth error e at angular speed omega leaves a steady lateral force e omega / k, 3.5 N for e = 0.1 m at 0.35 rad/s
FULCRUM_GAIN = 0.01
FULCRUM_DEPTH = 0.15
PORT_PLACEMENTS = ("random", "legacy")
#: where the instrument tip starts, in the robot base frame (m): the surgical team places the patient and the cart
#: so that the instrument works in the middle of the arm's workspace; the port then lies d behind the tip along
#: the shaft, so neither the tip's start nor the arm's joints say anything about the depth d
TIP_START_RANGE = ((0.56, 0.64), (-0.06, 0.06), (0.11, 0.19))
MAX_SHAFT_TILT_DEG = 15.0  # initial shaft tilt from the vertical, drawn uniformly in [0, max], azimuth uniform
#: rotational inertia (kg m^2) given to the trocar sleeve and follower with ``rigid_closure``: it makes the weld that
#: closes the chain stiff in rotation (its stiffness scales with the inertia it acts on; the 1e-5 of the legacy
#: model let the shaft drift by f d^2 / 310 N m through the trocar), while its inertial torque at the command's
#: angular accelerations (< 1 rad/s^2) stays below 2e-3 N m
RIGID_SLEEVE_INERTIA = 2e-3
CLOSURE_LIMIT_M = 1e-3  # a closure error above this ends the episode ("trocar_closure")
#: encoder noise (std) of the joint readings: a 20-bit encoder quantises to 6e-6 rad, differentiated at 100 Hz
JOINT_POSITION_NOISE = 2e-6  # rad
JOINT_VELOCITY_NOISE = 2e-4  # rad/s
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
    port_placement="random", port_position=None, tip_start_range=TIP_START_RANGE, shaft_tilt_deg=None,
    max_shaft_tilt_deg=MAX_SHAFT_TILT_DEG, rigid_closure=True, closure_limit_m=CLOSURE_LIMIT_M,
    payload_compensation=True, joint_position_noise_std=JOINT_POSITION_NOISE,
    joint_velocity_noise_std=JOINT_VELOCITY_NOISE, fulcrum_gain=FULCRUM_GAIN, fulcrum_depth=FULCRUM_DEPTH,
)



#: the ``reset(options=...)`` keys the arm understands
RESET_OPTIONS = ("depth", "stiffness")


class TrocarArm:
    """The arm, its F/T sensor and the trocar port of one env (composition, not a base class).

    Port placement (``port_placement="random"``, the default): the incision's position relative to the robot base
    is unknown to the robot, as in an operating room. Each episode draws the instrument tip's start in the robot
    base frame uniformly from ``tip_start_range``, the shaft's tilt from the vertical uniformly from
    ``[0, max_shaft_tilt_deg]`` (azimuth uniform) unless ``shaft_tilt_deg`` is given, and the depth ``d``; the port
    lies ``d`` behind the tip along the shaft, and the robot base is placed accordingly relative to the patient (the
    patient, the incision and the cameras stay put in the world). With ``port_position`` (the incision in the base
    frame, m) the port is fixed instead and the tip starts ``d`` beyond it. Tool poses in the observation are in
    the robot base frame. ``port_placement="legacy"`` (the v0 envs) keeps the base fixed with the incision at
    (0.6, 0, 0.30) m in the base frame ((0, 0, 0.30) in the world), the shaft vertical, and world-frame poses.

    Closure: with ``rigid_closure`` the trocar chain's weld is stiff in rotation (``RIGID_SLEEVE_INERTIA``), so the
    shaft stays within a fraction of a millimetre of the incision up to ``hard_force_limit``; a closure error above
    ``closure_limit_m`` ends the episode (reason ``"trocar_closure"``).

    Payload and encoders: with ``payload_compensation`` the robot controller compensates the instrument's known
    weight at the joints, as an industrial controller's payload setting does (the link weights always are), so the
    servos do not sag under the tool and load the wall at rest; the F/T sensor still carries the weight, which its
    tare removes (``ft_gravity_compensation``). Joint readings carry encoder noise (``joint_position_noise_std``,
    ``joint_velocity_noise_std``). The episode starts at rest: joint velocities are zeroed after the settle.

    Action modes: ``tip_twist`` (default), 6 components, the tip twist in F_c scaled by ``max_linear_velocity`` /
    ``max_angular_velocity`` through ``J_N^{-1}`` (Eq. 4); ``joint_velocity``, 6 components scaled by the joint
    velocity limits; ``fulcrum_twist`` (opt-in, an interface for learning), 4 components, the command
    ``W* = (d_dot, omega_x, omega_y, omega_z)`` in F_c scaled by :attr:`command_limits`, executed inside the Eq. 5
    force loop: ``q_dot* = J_N^{-1} M(d_hat) (k f_x, k f_y, W*)`` with ``f_x, f_y`` the lateral force of the last
    F/T reading the observation carried (noise, bias and all), ``k = fulcrum_gain`` and the constant
    ``d_hat = fulcrum_depth``. Only measured quantities enter: never the true depth, port position or wall
    stiffness. The lateral motion at the port is then the force loop's, so exploration of ``W*`` cannot drive
    the shaft against the trocar wall. :attr:`action_dim` is the number of the arm's action components.

    Args: the env's ``model``/``data`` and any of the keys of :data:`ARM_KWARGS` (their defaults there; documented
    in the envs' Arguments tables). An env that adds nothing to the arm's arguments takes them as ``**arm_kwargs``
    and passes them through.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, **kwargs):
        unknown = sorted(set(kwargs) - set(ARM_KWARGS))
        if unknown:
            raise TypeError(f"unknown trocar-arm argument(s) {unknown}; valid: {sorted(ARM_KWARGS)}")
        a = {**ARM_KWARGS, **kwargs}
        self._init(model, data, **a)

    def _init(self, model, data, *, depth, depth_range, stiffness, stiffness_range, wall_damping, trocar_friction,
              action_mode, max_linear_velocity, max_angular_velocity, ft_force_noise_std, ft_torque_noise_std,
              ft_force_bias, ft_torque_bias, ft_bias_random_std, ft_gravity_compensation, force_limit,
              hard_force_limit, port_placement, port_position, tip_start_range, shaft_tilt_deg, max_shaft_tilt_deg,
              rigid_closure, closure_limit_m, payload_compensation, joint_position_noise_std,
              joint_velocity_noise_std, fulcrum_gain, fulcrum_depth):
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
        self.ft_gravity_compensation = check_bool("ft_gravity_compensation", ft_gravity_compensation)
        self.force_limit = check_number("force_limit", force_limit, 0.01, 1e4)  # N; far below the F/T noise
        self.hard_force_limit = check_number("hard_force_limit", hard_force_limit, self.force_limit, 1e4)
        self.twist_scale = np.array([self.max_linear_velocity] * 3 + [self.max_angular_velocity] * 3)
        self.fulcrum_gain = check_number("fulcrum_gain", fulcrum_gain, 0.0, 0.1)
        self.fulcrum_depth = check_number("fulcrum_depth", fulcrum_depth, 0.0, SHAFT_LENGTH)
        self.action_dim = 4 if self.action_mode == "fulcrum_twist" else 6
        self.measured_force_xy = np.zeros(2)  # lateral force of the last F/T reading written to an observation
        self.port_placement = check_choice("port_placement", port_placement, PORT_PLACEMENTS)
        self.port_position = None if port_position is None else check_vector("port_position", port_position, 3,
                                                                                -2.0, 2.0)
        self.tip_start_range = [check_range_pair(f"tip_start_range[{i}]", r, -2.0, 2.0)
                                for i, r in enumerate(_pairs("tip_start_range", tip_start_range))]
        self.max_shaft_tilt = check_number("max_shaft_tilt_deg", max_shaft_tilt_deg, 0.0, 30.0) * math.pi / 180
        self.fixed_tilt = None if shaft_tilt_deg is None else \
            check_number("shaft_tilt_deg", shaft_tilt_deg, 0.0, 30.0) * math.pi / 180
        self.rigid_closure = check_bool("rigid_closure", rigid_closure)
        self.closure_limit = None if closure_limit_m is None else \
            check_number("closure_limit_m", closure_limit_m, 1e-5, 0.05)
        self.payload_compensation = check_bool("payload_compensation", payload_compensation)
        self.joint_position_noise_std = check_number("joint_position_noise_std", joint_position_noise_std, 0.0, 0.01)
        self.joint_velocity_noise_std = check_number("joint_velocity_noise_std", joint_velocity_noise_std, 0.0, 1.0)
        self._quat = np.zeros(4)
        if self.payload_compensation:
            model.body_gravcomp[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "instrument")] = 1.0
        if self.rigid_closure:
            for body in ("trocar_sleeve", "trocar_follower"):
                model.body_inertia[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)] = RIGID_SLEEVE_INERTIA
            mujoco.mj_setConst(model, data)
        self.bind(model, data)
        self._base_bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "arm_base")
        self._base_home = model.body_pos[self._base_bid].copy()
        self.base_position = self._base_home.copy()
        # home manipulability, for the singularity test
        p = self.physics
        p.place(0.5 * sum(self.depth_range))
        p.update_jacobian()
        self._home_det = p.abs_det_jacobian
        if self.port_position is not None and self.port_placement != "legacy":
            self._check_port_reachable(model)
        self._q_low = p.joint_range[:, 0] + JOINT_LIMIT_MARGIN
        self._q_high = p.joint_range[:, 1] - JOINT_LIMIT_MARGIN
        self.true_ft = np.zeros(6)
        self.tool_weight = p.tool_mass * model.opt.gravity  # N, world frame
        self.lateral = 0.0
        self.saturated = False
        self.prev_action = np.zeros(self.action_dim)
        self._cache_floats()

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """(Re)create the physics accessor (after construction and unpickling)."""
        self.physics = TrocarPhysics(model, data)
        self.physics.update_jacobian()
        if "_home_det" in self.__dict__:
            self._cache_floats()

    def _cache_floats(self) -> None:
        """The per-step fast path's constants as Python floats and slices (:mod:`trocar_one`): used when the
        one-row forms equal the batched functions on this machine (``self.one_row``), else the batched forms run with
        ``N = 1``."""
        p = self.physics
        self.one_row = t1.one_row_forms_exact()
        self._limit_list = p.joint_velocity_limit.tolist()
        self._q_low_list, self._q_high_list = self._q_low.tolist(), self._q_high.tolist()
        self._weight_list = self.tool_weight.tolist()
        self._ft_list = self.true_ft.tolist()  # the true wrench as floats (measure() keeps both)
        self._min_det = SINGULAR_FRACTION * self._home_det
        self._qslice = _as_slice(p.arm_qadr)
        self._dslice = _as_slice(p.arm_dadr)
        self._kinematic_noise = tm.noise_size(False, self.joint_position_noise_std, self.joint_velocity_noise_std)
        both = self.joint_position_noise_std > 0 and self.joint_velocity_noise_std > 0
        self._joint_noise_std = np.array([self.joint_position_noise_std] * 6 + [self.joint_velocity_noise_std] * 6) \
            if both else None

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
        if self.port_placement == "legacy":
            p.place(depth)
        else:
            tip_rot = self._draw_tip_rotation(rng)
            if self.port_position is None:
                tip_base = np.array([rng.uniform(lo, hi) for lo, hi in self.tip_start_range])
                port_base = tip_base - depth * tip_rot[:, 2]
            else:
                port_base = self.port_position
            self.base_position = p.incision_rest - port_base
            model.body_pos[self._base_bid] = self.base_position
            p.place(depth, tip_rot)
        settle(int(round(SETTLE_S / model.opt.timestep)))
        if self.port_placement != "legacy":
            p.data.qvel[:] = 0.0  # at rest (the settle leaves ~1e-8 rad/s of numerical motion)
            mujoco.mj_forward(model, p.data)
        p.data.time = 0.0
        self.ft_sensor.reset(rng)
        self.prev_action = np.zeros(self.action_dim)
        self.measured_force_xy = np.zeros(2)
        self.saturated = False
        self.measure()

    def _check_port_reachable(self, model: mujoco.MjModel) -> None:
        """A given ``port_position`` must let the arm reach every start pose a reset can draw: checked by the arm's
        IK at the extreme depths and tilts, four azimuths; a one-line error naming it otherwise."""
        p = self.physics
        depths = self.depth_range if self.fixed_depth is None else (self.fixed_depth,)
        tilts = (0.0, self.max_shaft_tilt) if self.fixed_tilt is None else (self.fixed_tilt,)
        model.body_pos[self._base_bid] = p.incision_rest - self.port_position
        try:
            for depth in depths:
                for tilt in tilts:
                    for az in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi):
                        rot = se3.exp_so3(np.array([math.cos(az), math.sin(az), 0.0]) * tilt) @ HOME_TIP_ROTATION
                        p.solve_arm_ik(p.incision_rest + depth * rot[:, 2], rot)
        except RuntimeError:
            raise ValueError(f"port_position={tuple(float(x) for x in self.port_position)} is out of the arm's reach "
                             f"for depths {tuple(depths)} m and shaft tilts up to {math.degrees(max(tilts)):.0f} deg "
                             f"(the default random ports lie about depth above tip_start_range, e.g. (0.6, 0.0, 0.3))"
                             ) from None
        finally:
            model.body_pos[self._base_bid] = self._base_home
            p.place(0.5 * sum(self.depth_range))

    def _draw_tip_rotation(self, rng: np.random.Generator) -> np.ndarray:
        """The tool frame F_c at the start: the home orientation (z_c straight down) tilted about a horizontal
        axis of uniform azimuth by ``shaft_tilt_deg`` or a uniform draw in ``[0, max_shaft_tilt_deg]``."""
        azimuth = rng.uniform(0.0, 2 * math.pi)
        tilt = rng.uniform(0.0, self.max_shaft_tilt) if self.fixed_tilt is None else self.fixed_tilt
        axis = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
        return se3.exp_so3(axis * tilt) @ HOME_TIP_ROTATION

    def apply(self, a: np.ndarray) -> None:
        """Send a normalised action: a tip twist in F_c (through ``J_N^{-1}``), joint velocities, or (``fulcrum_twist``)
        a 4-DOF command inside the Eq. 5 force loop (:meth:`fulcrum_tip_twist`). Joint velocities beyond their
        limits are scaled down together (direction kept); ``saturated`` says so."""
        p = self.physics
        limit = p.joint_velocity_limit
        if self.action_mode == "tip_twist":
            qdot = p.joint_velocity_for(a * self.twist_scale)
        elif self.action_mode == "fulcrum_twist":
            qdot = p.joint_velocity_for(self.fulcrum_tip_twist(a))
        else:
            qdot = a * limit
        if self.one_row:
            cmd, self.saturated = t1.saturate_joint_velocity_one(qdot.tolist(), self._limit_list)
            p.set_joint_velocity_command(cmd)
            return
        cmd, saturated = tm.saturate_joint_velocity(qdot[None], limit)
        self.saturated = bool(saturated[0])
        p.set_joint_velocity_command(cmd[0])

    def fulcrum_tip_twist(self, a: np.ndarray) -> np.ndarray:
        """Eq. 5's tip twist for the normalised 4-DOF action ``a`` (``fulcrum_twist``): ``M(d_hat) (k f_x, k f_y,
        W*)`` (Eq. 3's transport to the tip) with ``W* = a * command_limits``, ``f_x, f_y`` =
        :attr:`measured_force_xy` (the last observed F/T reading), ``k = fulcrum_gain``, ``d_hat = fulcrum_depth``.
        Reads measured quantities and constants only."""
        f = self.measured_force_xy
        k = self.fulcrum_gain
        tw = np.empty(6)
        tw[0] = k * f[0]
        tw[1] = k * f[1]
        tw[2] = a[0] * self.max_linear_velocity
        tw[3:] = np.asarray(a[1:4]) * self.max_angular_velocity
        return tip_twist_from_trocar_twist(tw, self.fulcrum_depth, out=tw)

    def measure(self) -> None:
        """Read the new physics state: ``J_N`` (for terminations and the next action) and the true wrench."""
        p = self.physics
        p.update_jacobian()
        if self.one_row:
            d = p.data
            ft = t1.ft_external_one(d.sensordata, p._f_adr, p._t_adr)
            if self.ft_gravity_compensation:
                ft = t1.compensate_tool_weight_one(ft, d.site_xmat[p.ft_sid].tolist(), self._weight_list,
                                                   d.subtree_com[p.instrument_bid].tolist(),
                                                   d.site_xpos[p.ft_sid].tolist())
            self._ft_list = ft
            self.true_ft = np.array(ft)
            self.lateral = math.hypot(ft[0], ft[1])
            return
        self.true_ft = p.ft_external(False)
        if self.ft_gravity_compensation:
            d = p.data
            tm.compensate_tool_weight(self.true_ft[None], d.site_xmat[p.ft_sid].reshape(1, 3, 3), self.tool_weight,
                                      d.subtree_com[p.instrument_bid][None], d.site_xpos[p.ft_sid][None])
        self.lateral = tm.lateral_force(self.true_ft)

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
            symmetric("tip_pos", 3, 2.0, "m", "tool tip O_c in the robot base frame (v0: the world frame)"),
            symmetric("tip_quat", 4, 1.0, "-", "orientation (w, x, y, z) of F_c in the world, w >= 0"),
        ]

    def privileged_blocks(self) -> list[ObsBlock]:
        return [ObsBlock("true_depth", 1, 0.0, SHAFT_LENGTH, "m", "incision point to tool tip (privileged only)"),
                ObsBlock("true_stiffness", 1, 0.0, STIFFNESS_VALID[1], "N/m",
                         "wall lateral stiffness (privileged only)")]

    def write_sensor(self, obs: np.ndarray, slices: dict, rng: np.random.Generator) -> None:
        s = self.ft_sensor
        if self.one_row:
            normals = rng.standard_normal(6).tolist() if s._noisy else None
            reading = t1.ft_reading_one(self._ft_list, s._episode_bias.tolist(), s._std.tolist(), s._noisy, normals)
            obs[slices["ft_force"]] = reading[:3]
            obs[slices["ft_torque"]] = reading[3:]
        else:
            normals = rng.standard_normal(6)[None] if s._noisy else None
            tm.write_ft_reading(obs[None], slices, self.true_ft[None], s._episode_bias[None], s._std, s._noisy,
                                normals)
        if self.action_mode == "fulcrum_twist":  # the force loop's input: what the observation shows
            self.measured_force_xy = obs[slices["ft_force"]][:2].astype(float)

    def write_kinematics(self, obs: np.ndarray, slices: dict, rng: np.random.Generator) -> None:
        p, d = self.physics, self.physics.data
        # legacy: world frame; random placement: the robot base frame (the base is translated, not rotated)
        tip = d.site_xpos[p.tip_sid] if self.port_placement == "legacy" else \
            d.site_xpos[p.tip_sid] - self.base_position
        mujoco.mju_mat2Quat(self._quat, d.site_xmat[p.tip_sid])
        if self.one_row:  # write_kinematic_blocks on 1-D rows (elementwise, the same operations)
            k = self._kinematic_noise
            normals = rng.standard_normal(k) if k else None
            jp, jv = slices["joint_pos"], slices["joint_vel"]
            obs[jp] = d.qpos[self._qslice]
            obs[jv] = d.qvel[self._dslice]
            if self._joint_noise_std is not None and jp.stop == jv.start:  # both noisy blocks in one operation
                obs[jp.start:jv.stop] += np.add(normals * self._joint_noise_std, 0.0)
            else:
                k = 0
                if self.joint_position_noise_std > 0:
                    obs[jp] += 0.0 + self.joint_position_noise_std * normals[:6]
                    k = 6
                if self.joint_velocity_noise_std > 0:
                    obs[jv] += 0.0 + self.joint_velocity_noise_std * normals[k:k + 6]
            obs[slices["tip_pos"]] = tip
            quat = self._quat
            obs[slices["tip_quat"]] = quat if quat[0] >= 0 else -quat
            return
        k = tm.noise_size(False, self.joint_position_noise_std, self.joint_velocity_noise_std)
        tm.write_kinematic_blocks(obs[None], slices, p.joint_positions()[None], p.joint_velocities()[None],
                                  self.joint_position_noise_std, self.joint_velocity_noise_std, tip[None],
                                  self._quat[None], rng.standard_normal(k)[None] if k else None)

    def write_privileged(self, obs: np.ndarray, slices: dict) -> None:
        obs[slices["true_depth"]] = self.physics.depth
        obs[slices["true_stiffness"]] = self.physics.stiffness

    # ----------------------------------------------------- task interface
    def termination_reason(self) -> str:
        """``trocar_closure``, ``lateral_force_limit``, ``joint_limit``, ``depth_limit``, ``singularity`` or ``""``."""
        p = self.physics
        if self.one_row:
            return tm.TERMINATION_REASONS[t1.termination_code_one(
                self.closure_error(), self.closure_limit, self.lateral, self.hard_force_limit,
                p.data.qpos[self._qslice].tolist(), self._q_low_list, self._q_high_list, p.depth, DEPTH_END,
                p.abs_det_jacobian, self._min_det)]
        code = tm.termination_codes(np.array([self.closure_error()]), self.closure_limit, np.array([self.lateral]),
                                    self.hard_force_limit, p.joint_positions()[None], self._q_low, self._q_high,
                                    np.array([p.depth]), DEPTH_END, np.array([p.abs_det_jacobian]),
                                    SINGULAR_FRACTION * self._home_det)
        return tm.TERMINATION_REASONS[code[0]]

    def closure_error(self) -> float:
        """The trocar closure error (m): incision point to shaft axis."""
        p, d = self.physics, self.physics.data
        return tm.closure_error(d.site_xpos[p.incision_sid], d.site_xpos[p.tip_sid], d.site_xmat[p.tip_sid][2::3])

    def reward_terms(self, a: np.ndarray) -> dict[str, float]:
        """``lateral_force = (|f_xy| / force_limit)^2`` (true, noise-free force) and ``action_rate`` = mean of
        ``(a_t - a_{t-1})^2`` over the arm's action components (6, or 4 with ``fulcrum_twist``); remembers ``a``."""
        if self.action_dim != 6:
            prev, self.prev_action = self.prev_action, a
            return {"lateral_force": (self.lateral / self.force_limit) ** 2,
                    "action_rate": float(np.mean((np.asarray(a) - prev) ** 2))}
        if self.one_row:
            prev = self.prev_action
            self.prev_action = a
            return {"lateral_force": (self.lateral / self.force_limit) ** 2,
                    "action_rate": t1.action_rate_one(a.tolist(), prev.tolist())}
        lat, rate = tm.arm_reward_terms(self.lateral, self.force_limit, a[None], self.prev_action[None])
        self.prev_action = a
        return {"lateral_force": lat, "action_rate": float(rate[0])}

    def reward_term_ranges(self) -> dict[str, tuple[float, float]]:
        """The ranges of the arm's reward terms on a step that does not end the episode (for an early-termination
        charge): ``lateral_force`` up to ``(hard_force_limit / force_limit)^2`` (a larger lateral force terminates)
        and ``action_rate`` up to 4 (actions in [-1, 1])."""
        return {"lateral_force": (0.0, (self.hard_force_limit / self.force_limit) ** 2), "action_rate": (0.0, 4.0)}

    def cost(self) -> float:
        """The safety cost: 1.0 when the lateral force is above ``force_limit``, else 0.0."""
        if self.one_row:
            return t1.safety_cost_one(self.lateral, self.force_limit)
        return float(tm.safety_cost(np.array([self.lateral]), self.force_limit)[0])

    def info(self) -> dict:
        p = self.physics
        return {
            "lateral_force_N": self.lateral,
            "lateral_force_vec_N": self.true_ft[:2].copy(),
            "true_depth_m": p.depth,
            "wall_stiffness_N_m": p.stiffness,
            "incision_displacement_m": p.incision_displacement(),
            "closure_error_m": self.closure_error(),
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


def _as_slice(index: np.ndarray):
    """A slice for consecutive indices (a view, no fancy-indexing copy), else the index array."""
    i = index.tolist()
    if i == list(range(i[0], i[0] + len(i))):
        return slice(i[0], i[0] + len(i))
    return index


def _pairs(name: str, value) -> list:
    try:
        pairs = [tuple(v) for v in value]
    except TypeError:
        pairs = []
    if len(pairs) != 3:
        raise ValueError(f"{name} must be three (low, high) pairs (x, y, z in the robot base frame, m), got {value!r}")
    return pairs
