"""SurgEnvs/VesselClamping-v0/v1/v2: laser-spot visual servoing through a trocar to clamp a vessel (Krupa et al., Sec. 2)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from gymnasium import spaces

from surg_envs.envs.mujoco_env import MujocoTaskEnv
from surg_envs.envs.obs_layout import ObsBlock, ObsLayout
from surg_envs.envs.trocar_arm import ARM_KWARGS, RESET_OPTIONS, REWARD_WEIGHTS, TrocarArm
from surg_envs.geometry import camera as cam_geom
from surg_envs.models import clamping as scene
from surg_envs.models.trocar import SHAFT_LENGTH
from surg_envs.sensors.camera import Camera, _group_mask
from surg_envs.sensors.laser_features import (PAPER_TARGET, FeatureReading, LaserFeatureTracker, _features, _wrap,
                                              image_features)
from surg_envs.sensors.laser_spot import LaserSpots
from surg_envs.tasks.reward_terms import TERMINATION, RewardTerms, TerminationCharge, termination_weights
from surg_envs.validation import check_bool, check_choice, check_int, check_number, check_range_pair, check_vector

DEG = math.pi / 180.0
OBS_MODES = ("features", "pixels")
TARGETS = ("clamp", "paper")
CLEARANCE_AT = ("tip", "jaw_corners")
DEFAULT_REWARD_WEIGHTS = {"features": -0.2, "visibility": -0.5, "lateral_force": REWARD_WEIGHTS["lateral_force"],
                          "tissue_force": -1.0, "clamp": 2.0, "action_rate": REWARD_WEIGHTS["action_rate"]}
#: feature error that costs 1 in the ``features`` reward term: (u_c px, v_c px, alpha px, phi rad)
FEATURE_SCALE = np.array([20.0, 20.0, 10.0, 10.0 * DEG])
FEATURE_TERM_CAP = 25.0  # each feature's ((s - s*) / scale)^2 is clipped at this in the ``features`` term
#: camera pose per episode: position drawn uniformly in this box (m, world), looking at a point drawn uniformly in
#: ``LOOK_BOX`` around the vessel centre; within the insufflated cavity of the abdomen
CAMERA_POS_RANGE = ((0.085, 0.105), (-0.085, -0.065), (0.245, 0.26))
CAMERA_LOOK_JITTER = 0.01  # m, half-width of the look-at box around the vessel centre
CAVITY = ((-0.24, 0.34), (-0.24, 0.24), (0.13, 0.29))
MIN_CLEARANCE_START = 0.02  # m between the open jaws and the organ top at the largest starting depth
LED_OCCLUDERS = (0, scene.TISSUE_GROUP, scene.JAW_GROUP)  # geom groups that can hide the LED from the endoscope
_LED_OCCLUDER_MASK = _group_mask(LED_OCCLUDERS, "LED_OCCLUDERS")


def _box_pair(name, value, lo, hi):
    return check_range_pair(name, value, lo, hi)


class VesselClampingEnv(MujocoTaskEnv):
    """Servo the laser-spot image features to a target through a trocar, then close a clip applier on a vessel.

    The arm, F/T sensor and compliant trocar are the shared ``TrocarArm`` (see ``SurgEnvs/TrocarTeleop-v0``); the
    instrument ends in a clip applier with two MuJoCo-actuated jaws and carries two parallel laser pointers along
    ``z_c`` in the ``(z_c, y_c)`` plane and an LED on its tip on the ``x_c`` axis (Krupa et al., Sec. 2.1, Fig. 4;
    scene and geometry in ``surg_envs/models/clamping.py``). A fixed endoscope looks at a curved organ (a mesh dome)
    with a compliant vessel lying on it (capsules chained by hinge joints, tethered at both ends). Every step the
    beams are ray-cast (``mj_ray``) against the tissue; the spots are drawn as emissive markers, projected into the
    endoscope with its pinhole intrinsics and tested for the image border and occlusion; the image features of Eq. 6,
    ``s = (u_c, v_c, alpha, phi)``, follow (``surg_envs/sensors/laser_features.py``).

    ## Action space
    ``Box(-1, 1, (7,), float32)``: the arm's 6 components (tip twist in ``F_c`` scaled by ``max_linear_velocity`` /
    ``max_angular_velocity`` through ``J_N^{-1}``, or joint velocities with ``action_mode="joint_velocity"``), then the
    jaw command: ``<= 0`` fully open, ``1`` fully closed, linear in between (the target of the jaws' position
    servos; squeeze at most 3 N per jaw). ``action_mode="fulcrum_twist"`` (opt-in, for learning): ``Box(-1, 1, (5,))``,
    the 4-DOF command ``(d_dot, omega_x, omega_y, omega_z)`` executed inside the Eq. 5 force loop on the measured
    lateral force (``fulcrum_gain``, ``fulcrum_depth``; ``TrocarArm``), then the jaw command.

    ## Observation space
    ``obs_mode="features"`` (default): ``Box(float32)`` of 43 elements (45 with ``privileged=True``); slices in
    ``policy_params()["obs_layout"]`` (declared once, in ``self.layout``):

    | index | name | unit | meaning |
    |---|---|---|---|
    | 0-3 | ``features`` | px, px, px, rad | measured s = (u_c, v_c, alpha, phi), Eq. 6, with pixel noise; invalid features hold their last value |
    | 4-7 | ``feature_valid`` | - | visibility mask: 1 where the feature was measured this step (the markers it needs seen) |
    | 8-10 | ``marker_visible`` | - | p1, p2 (laser spots), p3 (LED): 1 if seen this step |
    | 11-14 | ``target`` | px, px, px, rad | s* = (u*, v*, alpha*, phi*) |
    | 15-17 | ``ft_force`` | N | sensor frame F_s; wrench the trocar (and the tissue) exert on the tool |
    | 18-20 | ``ft_torque`` | N m | about the sensor origin, F_s |
    | 21 | ``jaw_opening`` | m | distance between the jaws' inner faces (encoder) |
    | 22-27 | ``joint_pos`` | rad | arm joints j1..j6 |
    | 28-33 | ``joint_vel`` | rad/s | arm joints |
    | 34-36 | ``tip_pos`` | m | tool tip O_c in the world frame |
    | 37-40 | ``tip_quat`` | - | orientation (w, x, y, z) of F_c in the world, w >= 0 |
    | 41-42 | ``image_size`` | px | width and height of the endoscope image the features are measured in |
    | 43 | ``true_depth`` | m | incision point to tool tip (privileged only) |
    | 44 | ``true_stiffness`` | N/m | wall lateral stiffness (privileged only) |

    ``obs_mode="pixels"``: a ``Dict`` for SB3's ``MultiInputPolicy``: ``"image"``, the endoscope image
    ``(height, width, 3)`` uint8 (``image_size``, 84x84 up to 640x480 and beyond; shadows and reflections off; laser
    spots and LED on), with ``markers_off_image=True`` also ``"image_off"`` (the same frame with the markers off, as
    the paper's extraction compares), and ``"state"``: the ``target``, ``ft_force``, ``ft_torque``, ``jaw_opening``,
    arm blocks, ``image_size`` (and privileged) blocks above, in that order; its slices are
    ``policy_params()["obs_layout"]``.

    The features are measured in the endoscope's pixels at ``image_size`` (u right, v down, origin at the top left
    corner). A feature is invalid when a marker it needs is off the tissue, outside the image or occluded (or
    dropped with probability ``spot_dropout_prob``); ``info`` says which (``marker_visible``, ``spot_in_image``,
    ``spot_occluded``, ``led_occluded``).

    ## Target
    ``target="clamp"`` (default): per episode a clamping point is drawn on the vessel (``clamp_fraction_range`` of
    its length) and ``s*`` is what the image would show with the jaw tips ``clamp_clearance`` above the organ on both
    sides of the vessel, the instrument through the trocar and the jaws across the vessel: the features a surgeon
    designates by clicking the vessel on a touch screen, with ``target_click_noise_px`` of Gaussian noise on
    ``(u*, v*)``. ``target="paper"``: the paper's ``u* = 350 px, v* = 300 px, alpha* = 30 px, phi* = -20 deg`` (640x480
    image). A 4-tuple sets ``s*`` directly (px, px, px, rad).

    ## Rewards
    ``reward = sum_i w_i * term_i`` (weights in ``reward_weights``; defaults in brackets):
    ``features`` (-0.2): mean over the four features of ``((s - s*) / scale)^2``, scale = (20 px, 20 px, 10 px,
    10 deg), noise-free features, each clipped at 25; ``visibility`` (-0.5): fraction of the three markers not seen;
    ``lateral_force`` (-1.0) and ``action_rate`` (-0.05) of the arm; ``tissue_force`` (-1.0):
    ``(|f_tissue| / tissue_force_limit)^2``, the net contact force of the jaws on organ and vessel; ``clamp`` (+2.0):
    1 while the vessel is clamped (see below).

    ``termination`` (-1; only with ``termination_charge=True``, v2): zero except on a step that ends the episode by
    termination (every termination here is a failure) or on an unstable simulation (counted as a terminating step,
    :meth:`MujocoTaskEnv._unstable_step`, so that blowing the simulation up never pays either); not on the
    horizon's truncation. There it is a per-step charge times the control steps left to ``horizon_s``: ending the
    episode early costs as if every step left had been the worst step a policy that stays inside the limits can
    have. The per-step charge is ``-sum_i min(w_i lo_i, w_i hi_i)`` over the other terms at their ranges on a
    non-terminating step (:meth:`reward_term_ranges`), from this env's own weights and limits (so it follows
    ``reward_weights``, ``force_limit``...): ``features`` <= 25, ``visibility`` <= 1, ``lateral_force`` <=
    ``(hard_force_limit / force_limit)^2`` = 16, ``tissue_force`` <= ``(tissue_force_hard_limit /
    tissue_force_limit)^2`` = 25, ``action_rate`` <= 4, ``clamp`` >= 0: with the defaults 0.2 * 25 + 0.5 + 16 + 25 +
    0.05 * 4 = 46.7 per step (``self.termination.per_step``), up to 46.7 * 15,000 = 7.0e5 for a crash at the start
    of a 150 s episode. ``termination_charge_steps = N > 0`` charges at most ``N`` of the steps left (0, the
    default: all of them): for training with a discount gamma, ``N >= 1 / (1 - gamma)`` keeps a crash dearer than
    the discounted worst continuation (``configs/agents/*.yml`` train v2 with ``N = 200`` at gamma 0.995 and
    evaluate with 0).

    ``info``: ``features``, ``features_true`` (noise-free), ``target``, ``feature_error`` (s* - s, true),
    ``feature_error_px`` (|(u, v) error|), ``alpha_error_px``, ``phi_error_deg``, ``features_converged``,
    ``marker_visible``, ``spot_in_image``, ``spot_occluded``, ``led_occluded``, ``jaw_opening_m``,
    ``jaw_on_vessel`` (per jaw, from MuJoCo contacts), ``squeeze_N``, ``tissue_force_N``, ``clamped``, the arm's
    entries (``lateral_force_N``, ``true_depth_m``...), ``cost`` (1.0 when the lateral force is above
    ``force_limit`` or the tissue force above ``tissue_force_limit``), ``success``, ``time_s``.

    ## Success and episode end
    ``clamped``: all features within tolerance (``tol_uv_px``, ``tol_alpha_px``, ``tol_phi_deg``), the jaws commanded
    closed, both jaws in contact with the vessel, the opening within ``clamp_opening_range`` vessel diameters (v0:
    at most 2, so jaws closed over the vessel count; v1: 0.5 to 1.5, the vessel held between the jaws) and the
    squeeze of each jaw on the vessel at least ``clamp_min_squeeze_N`` (v0: 0; v1: 0.5 N). ``success``:
    clamped now and no step so far above ``force_limit`` (lateral) or ``tissue_force_limit``. Truncation at
    ``horizon_s`` (``"horizon"``; ``info["is_success"]`` is then ``success``) or on an unstable simulation;
    termination by the arm's limits (``lateral_force_limit``, ``joint_limit``, ``depth_limit``, ``singularity``) or
    when the tissue force exceeds ``tissue_force_hard_limit`` (``"tissue_force_limit"``).

    ## Starting state
    The instrument stands straight down through the incision, jaws open, its depth drawn from ``depth_range`` (the
    jaws start above the organ), the wall stiffness from ``stiffness_range``; the endoscope position is drawn in
    ``camera_pos_range`` (m, world) looking at a point within 1 cm of the vessel centre; fovy ``camera_fovy``
    (+ ``camera_fovy_error_deg``, a calibration error: ``policy_params()["camera_K"]`` keeps the nominal K).

    ## Arguments
    Every ``TrocarArm`` argument (``surg_envs/envs/trocar_arm.py: ARM_KWARGS``, passed through: port placement,
    depth, stiffness, F/T noise, limits...; here ``depth_range`` defaults to (0.06, 0.09) m so that the jaws start
    above the organ), ``control_freq`` (100 Hz), ``physics_dt`` (0.002 s),
    ``horizon_s`` (150 s), ``obs_mode``, ``image_size`` ((640, 480) px), ``markers_off_image`` (False),
    ``target``, ``target_click_noise_px`` (1.0), ``clamp_fraction_range`` ((0.35, 0.65)), ``clamp_clearance``
    (0.002 m; v1 0.0003 m), ``clearance_at`` (``"tip"``: the clearance is the jaw tips' centre's; v1
    ``"jaw_corners"``: the lowest far corner of the open jaws'), ``pixel_noise_std`` (0.2 px), ``spot_dropout_prob`` (0), ``camera_fovy`` (60 deg),
    ``camera_fovy_error_deg`` (0), ``camera_pos_range``, ``vessel_center`` ((0, 0.01) m), ``vessel_angle_deg``
    (-40), ``vessel_radius`` (0.0015 m; v1 0.002 m), ``vessel_on_organ`` (False; v1 True: the vessel collides with the
    organ and lies on it under its weight), ``stiff_clamp_contacts`` (False; v1 True: the jaw and vessel contacts of
    ``models/clamping.py: CLAMP_SOLREF`` instead of MuJoCo's default, which let the jaws sink 1.3 mm into each side
    of the light vessel), ``clamp_opening_range`` ((0, 2) diameters; v1 (0.5, 1.5)), ``clamp_min_squeeze_N`` (0;
    v1 0.5 N), ``tol_uv_px`` (3), ``tol_alpha_px`` (2), ``tol_phi_deg`` (3),
    ``tissue_force_limit`` (2 N), ``tissue_force_hard_limit`` (10 N), ``termination_charge`` (False; v2 True),
    ``termination_charge_steps`` (0: every step left), ``reward_weights``, ``privileged``,
    ``render_mode``, ``width``/``height`` of ``render()`` (640x480), ``camera`` (``overview``, ``laparoscope`` or
    ``endoscope``).

    ## Version history
    * v0: initial release.
    * v1: the vessel lies on the organ (organ-vessel contacts, no gravity compensation) and is 4 mm thick, jaw-vessel
      contacts are stiff, the target puts the lowest corner of the open jaws 0.3 mm above the organ (the jaws'
      inner faces below the vessel's axis), and ``clamped`` needs the vessel held between the jaws (opening 0.5-1.5
      diameters, >= 0.5 N squeeze per jaw). On v0 the target put the jaw tips 0.5 mm above the axis of the 3 mm
      vessel: closing, the jaws pushed it down through the organ and met above it (opening 0 mm, ~0.01 N of
      grazing contact), which v0's rule counted as clamped while the grazes lasted (issue 12).
    * v2: v1 with ``termination_charge=True``: a termination (a safety limit) is charged for the steps left to the
      horizon (the ``termination`` term above). On v1 the per-step rewards are all penalties and a crash ends them,
      so ending early paid: agents that hit the 20 N lateral limit within seconds scored -900..-3,400 against
      visual_servo_staged's -1.9e4 over the full horizon (``docs/results/rl/clamping_v1_small_results.md``).
    """

    #: the trocar arm's arguments, passed through ``**arm_kwargs`` (documented in ``envs/trocar_arm.py``)
    EXTRA_KWARGS = tuple(ARM_KWARGS)

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        control_freq: float = 100.0,
        physics_dt: float = 0.002,
        horizon_s: float = 150.0,
        obs_mode: str = "features",
        image_size: tuple[int, int] = (640, 480),
        markers_off_image: bool = False,
        target="clamp",
        target_click_noise_px: float = 1.0,
        clamp_fraction_range: tuple[float, float] = (0.35, 0.65),
        clamp_clearance: float = 0.002,
        clearance_at: str = "tip",
        pixel_noise_std: float = 0.2,
        spot_dropout_prob: float = 0.0,
        camera_fovy: float = 60.0,
        camera_fovy_error_deg: float = 0.0,
        camera_pos_range=CAMERA_POS_RANGE,
        vessel_center: tuple[float, float] = (0.0, 0.01),
        vessel_angle_deg: float = -40.0,
        vessel_radius: float = 0.0015,
        tol_uv_px: float = 3.0,
        tol_alpha_px: float = 2.0,
        tol_phi_deg: float = 3.0,
        tissue_force_limit: float = 2.0,
        tissue_force_hard_limit: float = 10.0,
        vessel_on_organ: bool = False,
        stiff_clamp_contacts: bool = False,
        clamp_opening_range: tuple[float, float] = (0.0, 2.0),
        clamp_min_squeeze_N: float = 0.0,
        termination_charge: bool = False,
        termination_charge_steps: int = 0,
        reward_weights: dict[str, float] | None = None,
        privileged: bool = False,
        width: int = 640,
        height: int = 480,
        camera: str = "overview",
        **arm_kwargs,
    ):
        arm_kwargs.setdefault("depth_range", (0.06, 0.09))
        self.obs_mode = check_choice("obs_mode", obs_mode, OBS_MODES)
        size = np.asarray(image_size, dtype=object) if not isinstance(image_size, (str, bytes)) else None
        if size is None or size.shape != (2,):
            raise ValueError(f"image_size must be a (width, height) pair of integers in [16, 4096] px, got "
                             f"{image_size!r}")
        self.image_width = check_int("image_size width", size[0], 16, 4096)
        self.image_height = check_int("image_size height", size[1], 16, 4096)
        self.camera_fovy = check_number("camera_fovy", camera_fovy, 1.0, 179.0)
        cam_geom.validate_intrinsics(self.camera_fovy, self.image_width, self.image_height)
        self.camera_fovy_error = check_number("camera_fovy_error_deg", camera_fovy_error_deg, -20.0, 20.0)
        cam_geom.validate_intrinsics(self.camera_fovy + self.camera_fovy_error, self.image_width, self.image_height)
        self.camera_pos_range = tuple(_box_pair(f"camera_pos_range[{i}]", r, *CAVITY[i])
                                      for i, r in enumerate(_three(camera_pos_range)))
        organ = scene.OrganShape()
        self.vessel_shape = scene.VesselShape(
            center=tuple(check_vector("vessel_center", vessel_center, 2, -1.0, 1.0).tolist()),
            angle_deg=check_number("vessel_angle_deg", vessel_angle_deg, -180.0, 180.0),
            radius=check_number("vessel_radius", vessel_radius, 0.0005, 0.004))
        self.vessel_shape.centreline(organ)  # ValueError if off the organ
        super().__init__(scene.XML, control_freq, physics_dt, render_mode, width, height,
                         None if camera is None else camera)
        # the compiled scene: the XML edited with MjSpec (clip applier, markers, organ, vessel)
        self.vessel_on_organ = check_bool("vessel_on_organ", vessel_on_organ)
        self.stiff_clamp_contacts = check_bool("stiff_clamp_contacts", stiff_clamp_contacts)
        self.model = self._build_scene(organ)
        self.model.opt.timestep = physics_dt
        self.model.vis.global_.offwidth = max(self.width, self.image_width, int(self.model.vis.global_.offwidth))
        self.model.vis.global_.offheight = max(self.height, self.image_height,
                                               int(self.model.vis.global_.offheight))
        self.data = mujoco.MjData(self.model)
        self.horizon_s = check_number("horizon_s", horizon_s, self.control_dt, 1e5)
        self.arm = TrocarArm(self.model, self.data, **arm_kwargs)
        self.action_mode = self.arm.action_mode
        top = float(organ.base_z + organ.height)
        max_depth = self.arm.depth_range[1] if self.arm.fixed_depth is None else self.arm.fixed_depth
        incision_z = float(self.arm.physics.incision_rest[2])
        if incision_z - max_depth - scene.JAW_LENGTH - MIN_CLEARANCE_START < top:
            raise ValueError(f"depth_range / depth must keep the open jaws {MIN_CLEARANCE_START} m above the organ "
                             f"at the start: depth <= {incision_z - top - scene.JAW_LENGTH - MIN_CLEARANCE_START:.3f} "
                             f"m, got {max_depth:g}")
        self.target_mode, self.fixed_target = self._check_target(target)
        self.target_click_noise = check_number("target_click_noise_px", target_click_noise_px, 0.0, 50.0)
        self.clamp_fraction_range = check_range_pair("clamp_fraction_range", clamp_fraction_range, 0.1, 0.9)
        self.clamp_clearance = check_number("clamp_clearance", clamp_clearance, 0.0, 0.01)
        self.clearance_at = check_choice("clearance_at", clearance_at, CLEARANCE_AT)
        self.spot_dropout_prob = check_number("spot_dropout_prob", spot_dropout_prob, 0.0, 1.0)
        self.tolerances = np.array([check_number("tol_uv_px", tol_uv_px, 0.1, 100.0)] * 2
                                   + [check_number("tol_alpha_px", tol_alpha_px, 0.1, 100.0),
                                      check_number("tol_phi_deg", tol_phi_deg, 0.1, 90.0) * DEG])
        self._tolerance_list = self.tolerances.tolist()
        self.tissue_force_limit = check_number("tissue_force_limit", tissue_force_limit, 0.01, 1e3)
        self.tissue_force_hard_limit = check_number("tissue_force_hard_limit", tissue_force_hard_limit,
                                                    self.tissue_force_limit, 1e4)
        self.markers_off_image = check_bool("markers_off_image", markers_off_image)
        lo, hi = check_range_pair("clamp_opening_range", clamp_opening_range, 0.0, 2.0)
        self.clamp_opening_m = (2.0 * self.vessel_shape.radius * lo, 2.0 * self.vessel_shape.radius * hi)
        self.clamp_min_squeeze = check_number("clamp_min_squeeze_N", clamp_min_squeeze_N, 0.0, scene.JAW_FORCE_MAX)
        self.tracker = LaserFeatureTracker(check_number("pixel_noise_std", pixel_noise_std, 0.0, 50.0),
                                           self.image_width, self.image_height)
        self.rewards = RewardTerms(termination_weights(DEFAULT_REWARD_WEIGHTS, termination_charge,
                                                       termination_charge_steps), reward_weights)
        self.termination = TerminationCharge.for_rewards(self.rewards, self.reward_term_ranges(), self.horizon_s,
                                                         self.control_dt, termination_charge_steps)
        self.privileged = check_bool("privileged", privileged)
        self._build_layout()
        self.action_space = spaces.Box(-1.0, 1.0, (self.arm.action_dim + 1,), dtype=np.float32)
        self._bind()
        self._zero_state()

    # ------------------------------------------------------------ construction
    def _check_target(self, target):
        if isinstance(target, str):
            mode = check_choice("target", target, TARGETS)
            value = PAPER_TARGET.copy() if mode == "paper" else None
        else:
            mode, value = "fixed", check_vector("target", target, 4)
        if value is not None:
            w, h = self.image_width, self.image_height
            if not (0.0 <= value[0] < w and 0.0 <= value[1] < h):
                raise ValueError(f"target (u*, v*) must lie inside the {w}x{h} image (u in [0, {w}), v in [0, {h}) "
                                 f"px), got ({value[0]:g}, {value[1]:g})")
            if not 0.0 < value[2] < math.hypot(w, h):
                raise ValueError(f"target alpha* must be in (0, {math.hypot(w, h):.0f}) px, got {value[2]:g}")
            if not -math.pi < value[3] <= math.pi:
                raise ValueError(f"target phi* must be in (-pi, pi] rad, got {value[3]:g}")
        return mode, value

    def _build_layout(self) -> None:
        w, h = self.image_width, self.image_height
        diag = math.hypot(w, h)
        lo = [-w, -h, 0.0, -math.pi]
        hi = [2.0 * w, 2.0 * h, 2.0 * diag, math.pi]
        arm = self.arm
        state = [ObsBlock("target", 4, lo, hi, "px, px, px, rad", "s*"), *arm.sensor_blocks(),
                 ObsBlock("jaw_opening", 1, 0.0, 0.02, "m", "distance between the jaws' inner faces"),
                 *arm.kinematic_blocks(),
                 ObsBlock("image_size", 2, 0.0, 4096.0, "px", "endoscope image width, height")]
        if self.privileged:
            state += arm.privileged_blocks()
        if self.obs_mode == "features":
            blocks = [ObsBlock("features", 4, lo, hi, "px, px, px, rad", "measured s, Eq. 6"),
                      ObsBlock("feature_valid", 4, 0.0, 1.0, "-", "visibility mask"),
                      ObsBlock("marker_visible", 3, 0.0, 1.0, "-", "p1, p2, p3 seen"), *state]
            self.layout = ObsLayout(blocks)
            self.observation_space = self.layout.space()
        else:
            self.layout = ObsLayout(state)
            image = spaces.Box(0, 255, (h, w, 3), dtype=np.uint8)
            d = {"image": image, "state": self.layout.space()}
            if self.markers_off_image:
                d["image_off"] = image
            self.observation_space = spaces.Dict(d)

    def _build_scene(self, organ: scene.OrganShape) -> mujoco.MjModel:
        """Compile the scene (``models/clamping.py: build_model``; the native vector env overrides this to add
        read-out sensors, which do not act on the dynamics)."""
        return scene.build_model(organ, self.vessel_shape, self.vessel_on_organ, self.stiff_clamp_contacts)

    def _bind(self) -> None:
        self.arm.bind(self.model, self.data)
        self.clamp = scene.ClampingPhysics(self.model, self.data)
        self.endoscope = Camera(self.model, "endoscope", self.image_width, self.image_height,
                                sitegroups=[scene.MARKER_SITE_GROUP])
        self.spots = LaserSpots(self.model, scene.EMITTERS, [scene.TISSUE_GROUP], markers=scene.SPOT_MARKERS,
                                max_range=SHAFT_LENGTH, camera=self.endoscope,
                                occluder_groups=[0, scene.TISSUE_GROUP, scene.JAW_GROUP],
                                occlusion_tolerance=scene.SPOT_RADIUS)  # part of the spot's glow still shows
        self._cam_id = self.endoscope.cam_id
        self._incision_sid = self.arm.physics.incision_sid

    def _zero_state(self) -> None:
        self._target = np.zeros(4)
        self._s_true = np.zeros(4)
        self._reading = FeatureReading(np.zeros(4), np.zeros(4, bool), np.zeros((3, 2)), np.zeros(3, bool))
        self._spot = None
        self._led_occluded = True
        self._contacts = self.clamp.contacts()
        self._closure = 0.0
        self._clamped = False
        self._violated = False
        self._cost = 0.0
        self._action = np.zeros(self.arm.action_dim + 1)
        self._clamp_point = np.zeros(3)
        self._err = [0.0] * 4
        self._opening = self.clamp.jaw_opening()

    @property
    def physics(self):
        return self.arm.physics

    # ------------------------------------------------------------------ reset
    def _reset_task(self, options: dict) -> None:
        self._check_reset_options(options, RESET_OPTIONS)
        rng = self.np_random
        self._place_camera(rng)
        self.clamp.set_jaw_command(0.0)
        self.arm.reset(rng, options, self._settle, self.model)
        self.tracker.reset()
        self._zero_state()
        self._target = self._draw_target(rng)
        self._sense()

    def _place_camera(self, rng) -> None:
        pos = np.array([rng.uniform(lo, hi) for lo, hi in self.camera_pos_range])
        c = self.vessel_shape.center
        organ = scene.OrganShape()
        look = np.array([c[0], c[1], float(organ.height_at(c[0], c[1]))])
        look += rng.uniform(-CAMERA_LOOK_JITTER, CAMERA_LOOK_JITTER, 3)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, cam_geom.look_at_xmat(pos, look).ravel())
        self.model.cam_pos[self._cam_id] = pos
        self.model.cam_quat[self._cam_id] = quat
        self.model.cam_fovy[self._cam_id] = self.camera_fovy + self.camera_fovy_error

    def clamp_pose(self, fraction: float, x_positive: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(clamp point on the vessel axis, tool-tip position, F_c rotation)`` of the pose that clamps the vessel at
        ``fraction`` of its length: jaw tips ``clamp_clearance`` above the organ beside the vessel, shaft through the
        incision, jaws (``y_c``) across the vessel; ``x_c = y_c x z_c`` with ``y_c = z_c x t`` (``t`` the vessel's
        direction) or, with ``x_positive=False``, the pose rolled by 180 deg."""
        axis = self.clamp.vessel_axis()
        seg = np.linalg.norm(np.diff(axis, axis=0), axis=1)
        s = fraction * seg.sum()
        i = int(np.searchsorted(np.cumsum(seg), s))
        i = min(i, len(seg) - 1)
        f = (s - (np.cumsum(seg)[i] - seg[i])) / seg[i]
        point = axis[i] + f * (axis[i + 1] - axis[i])
        tangent = (axis[i + 1] - axis[i]) / seg[i]
        jaw_tips = point - np.array([0.0, 0.0, self.vessel_shape.radius - self.clamp_clearance])
        incision = self.data.site_xpos[self._incision_sid]
        z = jaw_tips - incision
        z /= np.linalg.norm(z)
        if self.clearance_at == "jaw_corners":  # v1: the lowest corner of the open jaws, not the tip's centre
            jaw_tips = jaw_tips + self._corner_shift(point, jaw_tips, z, tangent) * z
        y = np.cross(z, tangent)
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        if not x_positive:
            x, y = -x, -y
        return point, jaw_tips - scene.JAW_LENGTH * z, np.stack([x, y, z], axis=1)

    def _corner_shift(self, point, jaw_tips, z, tangent) -> float:
        """Distance along ``z`` that puts the lowest far corner of the open jaws ``clamp_clearance`` above the organ
        (moving along the shaft keeps its direction through the incision)."""
        organ = scene.OrganShape()
        y = np.cross(z, tangent)
        y /= np.linalg.norm(y)
        rot = np.stack([np.cross(y, z), y, z], axis=1)
        shift = 0.0
        for _ in range(4):
            c = scene.open_jaw_tip_corners(jaw_tips + (shift - scene.JAW_LENGTH) * z, rot)
            gap = float(np.min(c[:, 2] - organ.height_at(c[:, 0], c[:, 1])))
            shift += (self.clamp_clearance - gap) / z[2]  # z points down (z[2] < 0): a positive shift lowers
        return shift

    def features_at(self, tip_pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, bool]:
        """Noise-free ``s`` the endoscope would measure with the tool at ``(tip_pos, rot)`` (beams cast against the
        tissue as it is now) and whether the three markers would be inside the image."""
        b = scene.MARKERS.beam_half_spacing
        pts = []
        for y in (-b, b):
            origin = tip_pos + rot @ np.array([0.0, y, scene.MARKERS.beam_origin_z])
            d = mujoco.mj_ray(self.model, self.data, origin, rot[:, 2].copy(), self.spots.ray_mask, 1, -1,
                              np.zeros(1, np.int32))
            pts.append(origin + d * rot[:, 2] if d >= 0 else np.full(3, np.nan))
        pts.append(tip_pos + rot @ np.array([scene.MARKERS.led_offset_x, 0.0, scene.MARKERS.led_offset_z]))
        uv, ok = self.endoscope.project(self.data, np.array(pts))
        if not ok.all():
            return np.zeros(4), False
        return image_features(uv[0], uv[1], uv[2]), True

    def _draw_target(self, rng) -> np.ndarray:
        if self.target_mode != "clamp":
            self._clamp_point = self.clamp.vessel_axis().mean(axis=0)
            return self.fixed_target.copy()
        for _ in range(20):
            fraction = rng.uniform(*self.clamp_fraction_range)
            # of the two rolls that put the jaws across the vessel, the one with the LED (on +x_c) facing the
            # endoscope, so that the shaft and jaws do not hide it
            point, tip, rot = self.clamp_pose(fraction, True)
            if rot[:, 0] @ (self.data.cam_xpos[self._cam_id] - tip) < 0.0:
                point, tip, rot = self.clamp_pose(fraction, False)
            s, ok = self.features_at(tip, rot)
            if ok:
                self._clamp_point = point
                s[:2] += rng.normal(0.0, self.target_click_noise, 2) if self.target_click_noise else 0.0
                return s
        raise RuntimeError("no clamping point of the vessel gives a target inside the endoscope image; check "
                           "camera_pos_range and vessel_center")

    # ------------------------------------------------------------------ steps
    def _apply_action(self, a: np.ndarray) -> None:
        self._action = a
        n = self.arm.action_dim
        self.arm.apply(a[:n])
        self._closure = float(min(max(a[n], 0.0), 1.0))
        self.clamp.set_jaw_command(self._closure)

    def _sense(self) -> None:
        """Spots, LED and features from the current state; contacts and the task flags (on Python floats where
        NumPy calls on 2- to 4-vectors would cost more than the arithmetic; the same operations)."""
        self.arm.measure()
        d = self.data
        spot = self.spots.update(d)
        led = [d.site_xpos[self.clamp.led_sid].tolist()]
        led_uv, (led_in,) = self.endoscope.project_rows(d, led)
        self._led_occluded = led_in and not self.endoscope.unoccluded_rows(
            d, led, _LED_OCCLUDER_MASK, bodyexclude=self.clamp.tip_bid, tolerance=1.5e-3)[0]
        spot_visible = spot.visible.tolist()
        visible = [spot_visible[0], spot_visible[1], led_in and not self._led_occluded]
        if self.spot_dropout_prob > 0.0:
            visible = (np.array(visible) & (self.np_random.random(3) >= self.spot_dropout_prob)).tolist()
        uv = spot.uv.tolist() + [list(led_uv[0])]
        points = [[0.0 if x != x else x for x in row] for row in uv]  # no image: 0 (uv is never infinite)
        self._reading = self.tracker.measure_rows(points, visible, self.np_random)
        self._spot = spot
        hit = all(spot.hit.tolist())
        if hit and all(spot.in_image.tolist()) and led_in:
            (u1, v1), (u2, v2), (u3, v3) = uv
            self._s_true = np.array(_features(u1, v1, u2, v2, u3, v3))
        self._contacts = c = self.clamp.contacts()
        target, s = self._target.tolist(), self._s_true.tolist()
        # feature_error(target, s): phi wrapped to (-pi, pi]
        self._err = err = [target[0] - s[0], target[1] - s[1], target[2] - s[2], _wrap(target[3] - s[3])]
        self._converged = all(abs(e) <= tol for e, tol in zip(err, self._tolerance_list)) and hit
        self._opening = opening = self.clamp.jaw_opening()
        lo, hi = self.clamp_opening_m
        self._clamped = bool(self._converged and self._closure >= 0.99 and c["jaw_on_vessel"].all()
                             and lo <= opening <= hi and c["squeeze_N"].min() >= self.clamp_min_squeeze)
        over = self.arm.lateral > self.arm.force_limit or c["tissue_force_N"] > self.tissue_force_limit
        self._cost = 1.0 if over else 0.0
        self._violated = self._violated or over

    def _after_physics(self) -> None:
        self._sense()

    def _observation(self):
        sl = self.layout.slices
        state = np.empty(self.layout.size, dtype=np.float32)
        state[sl["target"]] = self._target
        self.arm.write_sensor(state, sl, self.np_random)
        state[sl["jaw_opening"]] = self._opening
        self.arm.write_kinematics(state, sl, self.np_random)
        state[sl["image_size"]] = (self.image_width, self.image_height)
        if self.privileged:
            self.arm.write_privileged(state, sl)
        if self.obs_mode == "features":
            r = self._reading
            state[sl["features"]] = r.s
            state[sl["feature_valid"]] = r.valid
            state[sl["marker_visible"]] = r.visible
            np.clip(state, self.layout.low, self.layout.high, out=state)
            return state
        np.clip(state, self.layout.low, self.layout.high, out=state)
        obs = {"image": self.endoscope.image(self.data), "state": state}
        if self.markers_off_image:
            obs["image_off"] = self.endoscope.image(self.data, sitegroups=[])
        return obs

    def _info(self) -> dict:
        err = np.array(self._err)  # feature_error(target, s_true), from _sense
        c = self._contacts
        spot = self._spot
        return {
            **self.arm.info(),
            "features": self._reading.s.copy(),
            "features_true": self._s_true.copy(),
            "target": self._target.copy(),
            "feature_error": err,
            "feature_error_px": math.hypot(self._err[0], self._err[1]),
            "alpha_error_px": abs(self._err[2]),
            "phi_error_deg": abs(self._err[3]) / DEG,
            "features_converged": self._converged,
            "marker_visible": self._reading.visible.copy(),
            "spot_in_image": spot.in_image.copy(),
            "spot_occluded": spot.occluded.copy(),
            "led_occluded": self._led_occluded,
            "jaw_opening_m": self._opening,
            "jaw_command": self._closure,
            "jaw_on_vessel": c["jaw_on_vessel"].copy(),
            "squeeze_N": c["squeeze_N"].copy(),
            "tissue_force_N": c["tissue_force_N"],
            "clamp_point": self._clamp_point.copy(),
            "clamped": self._clamped,
            "cost": self._cost,
            "success": bool(self._clamped and not self._violated),
            "sim_unstable": False,
            "time_s": float(self.data.time),
        }

    def _termination_reason(self, info: dict) -> str:
        reason = self.arm.termination_reason()
        if not reason and self._contacts["tissue_force_N"] > self.tissue_force_hard_limit:
            reason = "tissue_force_limit"
        return reason

    def _reward_terms(self, info: dict, terminated: bool) -> dict[str, float]:
        e = np.minimum((info["feature_error"] / FEATURE_SCALE) ** 2, FEATURE_TERM_CAP)
        # the means as NumPy's mean takes them (its sum, then one division), without its wrapper's cost
        terms = {"features": float(np.add.reduce(e)) / 4.0,
                 "visibility": 1.0 - sum(self._reading.visible.tolist()) / 3.0,
                 "tissue_force": (self._contacts["tissue_force_N"] / self.tissue_force_limit) ** 2,
                 "clamp": 1.0 if self._clamped else 0.0, **self.arm.reward_terms(self._action[:self.arm.action_dim])}
        if self.termination is not None:  # v2: every termination is a failure (and so is an unstable step)
            terms[TERMINATION] = self.termination.term(float(self.data.time), terminated)
        return terms

    def reward_term_ranges(self) -> dict[str, tuple[float, float]]:
        """The range of each reward term (but ``termination``) on a step that does not end the episode: the caps
        the termination charge is computed from (``features`` <= 25, each feature's clipped error; ``visibility``,
        ``clamp`` <= 1; ``tissue_force`` <= ``(tissue_force_hard_limit / tissue_force_limit)^2``, as a larger force
        terminates; the arm's ``lateral_force`` and ``action_rate``)."""
        return {"features": (0.0, FEATURE_TERM_CAP), "visibility": (0.0, 1.0),
                "tissue_force": (0.0, (self.tissue_force_hard_limit / self.tissue_force_limit) ** 2),
                "clamp": (0.0, 1.0), **self.arm.reward_term_ranges()}

    def _episode_succeeded(self, info: dict, reason: str) -> bool:
        return reason == "horizon" and info["success"]

    def _unstable_info(self) -> dict:
        return {"success": False, "clamped": False}

    def _policy_params(self) -> dict:
        """The arm's public facts plus the endoscope's nominal intrinsics ``camera_K`` (3x3, image pixels), the
        image size and the success tolerances ``feature_tolerances`` (u_c, v_c px, alpha px, phi rad)."""
        return {**self.arm.policy_params(),
                "camera_K": cam_geom.intrinsics(self.camera_fovy, self.image_width, self.image_height).tolist(),
                "image_size": (self.image_width, self.image_height),
                "feature_tolerances": self.tolerances.tolist(),
                "obs_mode": self.obs_mode}

    def close(self):
        self.endoscope.close()
        super().close()


def _three(value):
    if isinstance(value, np.ndarray):
        value = [tuple(v) for v in value] if value.ndim == 2 else value
    if not isinstance(value, (tuple, list)) or len(value) != 3:
        raise ValueError(f"camera_pos_range must be three (low, high) pairs (x, y, z) in m, got {value!r}")
    return value
