"""SurgEnvs/CleaningSuction-v0/v1/v2: irrigate a region the surgeon outlines on the image, then suck the liquid up."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from gymnasium import spaces

from surg_envs.envs.mujoco_env import MujocoTaskEnv
from surg_envs.envs.obs_layout import ObsBlock, ObsLayout, symmetric
from surg_envs.envs.trocar_arm import ARM_KWARGS, RESET_OPTIONS, REWARD_WEIGHTS, TrocarArm
from surg_envs.geometry import camera as pinhole
from surg_envs.geometry.polygon import DEFAULT_MIN_AREA, polygon_area, points_in_polygon, validate_polygon
from surg_envs.models.suction import (
    CELL,
    ORGAN_GROUP,
    GRID,
    PATCH_HALF,
    OrganPose,
    SuctionPhysics,
    build_model,
    organ_heights,
    random_organ_pose,
)
from surg_envs.physiology.surface_liquid import LiquidLayer, thin_film_constants
from surg_envs.sensors.camera import Camera, upload_assets
from surg_envs.sensors.laser_features import LaserFeatureTracker
from surg_envs.sensors.laser_spot import LaserSpots
from surg_envs.tasks.reward_terms import TERMINATION, RewardTerms, TerminationCharge, termination_weights
from surg_envs.validation import check_bool, check_choice, check_int, check_number, check_positive

OBS_MODES = ("features", "pixels")
MAX_VERTICES = 8
MIN_REGION_CELLS = 6  # a region must cover at least this many liquid cells (~0.4 cm^2)
REF_VOLUME = 1e-6  # m^3 (1 mL): the unit of the liquid reward terms
LIQUID_MAP_MAX_UL = 5000.0  # uL: liquid-map clip value (obs bound)
#: region outlines drawn per episode when ``region`` is None: unit shapes (scaled by the drawn size, rotated)
REGION_SHAPES = {
    "quad": [(-1, -0.7), (1, -0.8), (0.9, 0.75), (-0.95, 0.8)],
    "pentagon": [(math.cos(a), math.sin(a)) for a in np.linspace(0.3, 0.3 + 2 * math.pi, 5, endpoint=False)],
    "L": [(-1, -1), (1, -1), (1, -0.1), (0.05, -0.1), (0.05, 1), (-1, 1)],
    "hexagon": [(math.cos(a), 0.75 * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 6, endpoint=False)],
}
REGION_RADIUS_PX = (60.0, 110.0)  # at 640 x 480; scaled with the image height (and narrowed in a narrower image)
#: smallest width / height: in a narrower image (fovy fixed) the organ strip seen is under ~2 liquid cells wide
MIN_ASPECT = 0.1
#: the liquid's flow constants per ``liquid_model`` (``liquid_kwargs`` overrides them key by key). ``"v0"``: the
#: LiquidLayer defaults (D0 = 1e-4 m^2/s saturating at 1.2 mm, a 0.2 mm film held by the tissue), which drain
#: ~30x slower than saline. ``"thin_film"`` (v1): the lubrication law of a saline film, D(h_s) = g h_s^3 / (3 nu)
#: at the saturation depth h_s = 0.55 mm (5.4e-4 m^2/s; h_s is where the explicit scheme's sub-steps, ~D0, keep
#: the liquid model within half of the env step), and a 50 um film held by the tissue (what a film drains to in
#: about a minute on a 5 deg slope, Jeffreys: h = sqrt(3 nu L / (g S t)) for L = 5 cm).
LIQUID_MODELS = {"v0": {}, "thin_film": thin_film_constants(saturation_depth=5.5e-4, retention_depth=5e-5)}
DEFAULT_REWARD_WEIGHTS = {"cleaning": 10.0, "residual_liquid": -0.05, "spill": -0.2, "tissue_force": -1.0,
                          "tissue_suction": -1.0, "finished": 10.0, "time": -0.01,
                          "lateral_force": REWARD_WEIGHTS["lateral_force"], "action_rate": REWARD_WEIGHTS["action_rate"]}
#: weight of the ``dirty`` term (``dirt_penalty=True``, v2): the fraction of the region still dirty, per step
DIRT_WEIGHT = -0.1


class CleaningSuctionEnv(MujocoTaskEnv):
    """Clean an organ region outlined on the endoscope image: irrigate it with the cannula's jet, then suck the
    liquid up, through a compliant trocar (Krupa et al., Introduction and Fig. 1).

    ## Scene
    The trocar scene (``TrocarArm``: 6-DOF velocity-controlled arm, F/T sensor, trocar in a compliant wall) with an
    irrigation/suction cannula on the instrument tip (``cleaning_suction_cannula.xml``: a 5 mm tube with a rounded
    nozzle, two laser pointers along ``z_c`` at ``y_c = -+4 mm`` and an LED at ``x_c = 4 mm``), an organ surface (a
    MuJoCo height field, liver-like dome with a shallow pocket on a tilted base, ``surg_envs/models/suction.py``,
    pose drawn per episode) and a fixed endoscope camera (``fovy`` 50 deg, pinhole, ``width x height`` px).
    The liquid and the contamination are a height-field model of their own on the same 48 x 48 grid as the organ
    (``surg_envs/physiology/surface_liquid.py: LiquidLayer``: jet deposit, exponential removal law in the local
    fluence, downhill flow on ``z + h`` conserving volume, suction, exact accounting); they are drawn into the organ's
    texture, so the rendered image (and the ``pixels`` observation) shows them. The patch edge is closed
    (``boundary="closed"``): the patch stands for the part of the abdomen under the camera, and liquid that runs
    off the organ's slopes does not vanish, it pools at the patch's low points (the rim, the pocket) where it must
    be sucked up. Nothing leaves the patient but through the cannula: with ``liquid_kwargs={"boundary":
    "outflow"}`` the liquid drained through the edge, and a jet that misses the organ, still count as residual.

    * The **region** is a polygon in image pixels (the surgeon's outline on the screen, ``region`` argument or drawn
      per episode: one of :data:`REGION_SHAPES`, rotated, 60-110 px radius at 480 px height, around the image of a
      random surface point); the liquid cells whose centre projects inside it form the region on the surface. The
      region starts dirty everywhere (``c = 0.4`` plus blotches), a few blotches lie outside it.
    * **Irrigation**: ``pump > 0`` projects ``pump * max_flow`` m^3/s along the shaft axis; the impact point is the
      ray cast (``mj_ray``) of the nozzle axis against the organ, like the laser spots. A jet that misses the organ
      is counted in ``info["jet_missed_m3"]``.
    * **Suction**: ``pump < 0`` removes liquid within ``suction_radius`` of the nozzle-axis impact point at
      ``-pump * suction_rate`` m^3/s when the nozzle is within ``suction_reach`` of the surface (along the axis).
      Sucking while the nozzle touches the tissue (MuJoCo contact force above ``contact_threshold``) is penalised
      (``tissue_suction``) and costs.
    * The cannula nozzle collides with the organ (soft contact); ``info["tissue_force_N"]``
      is the magnitude of the summed contact force.

    ## Action space
    ``Box(-1, 1, (7,), float32)``: the arm's 6 components (``action_mode="tip_twist"``: the tip twist in ``F_c``
    scaled by ``max_linear_velocity``/``max_angular_velocity``, through ``J_N^{-1}``; or joint velocities) and
    ``pump`` in ``[-1, 1]`` (``> 0`` irrigation, ``< 0`` suction, 0 off). ``action_mode="fulcrum_twist"`` (opt-in,
    for learning): ``Box(-1, 1, (5,))``, the 4-DOF command ``(d_dot, omega_x, omega_y, omega_z)`` executed inside
    the Eq. 5 force loop on the measured lateral force (``fulcrum_gain``, ``fulcrum_depth``; ``TrocarArm``), then
    ``pump``.

    ## Observation space
    ``obs_mode="features"`` (default): ``Box(float32)``; slices in ``policy_params()["obs_layout"]``. With the
    default 12 x 16 maps (and 8 outline vertices) it has 438 elements:

    | index | name | unit | meaning |
    |-------|------|------|---------|
    | 0-2 | ``ft_force`` | N | F/T force in F_s (noise, bias, tool weight compensated) |
    | 3-5 | ``ft_torque`` | N m | F/T torque about the sensor origin |
    | 6-9 | ``features`` | px, px, px, rad | Eq. 6 ``s = (u_c, v_c, alpha, phi)`` of the laser spots and LED, pixel noise ``pixel_noise_std``; the spot centre is the jet's image |
    | 10-13 | ``feature_valid`` | - | 1 where the feature could be measured (spots on the organ, in the image, LED unoccluded) |
    | 14-15 | ``led_pixel`` | px | image of the tip LED p3 (0 when not visible) |
    | 16 | ``pump`` | - | the pump command being executed (> 0 irrigation, < 0 suction) |
    | 17 | ``time_fraction`` | - | elapsed time / ``horizon_s`` |
    | 18 | ``outline_n`` | - | number of outline vertices |
    | 19-34 | ``outline`` | px | outline vertices (u0, v0, u1, v1, ...), padded with the last vertex |
    | 35-226 | ``coverage_map`` | - | per image block (``map_shape`` over the image, row-major): fraction of the region's cells seen there that are clean; -1 where the block shows no region cell |
    | 227-418 | ``liquid_map`` | uL | liquid volume on the surface cells seen in each block (clipped at 5000) |
    | 419-424 | ``joint_pos`` | rad | arm joints |
    | 425-430 | ``joint_vel`` | rad/s | arm joints |
    | 431-433 | ``tip_pos`` | m | tool tip O_c in the world |
    | 434-437 | ``tip_quat`` | - | orientation of F_c, w >= 0 |

    ``obs_mode="pixels"``: ``Dict(image=Box(0, 255, (obs_height, obs_width, 3), uint8), state=Box)``: the
    endoscope image (shadows off, laser spots drawn as emissive markers, liquid and contamination in the organ
    texture) and every block above except ``features``, ``feature_valid``, ``led_pixel``, ``coverage_map`` and
    ``liquid_map`` (what a policy must then see in the image).

    ## Rewards
    ``reward = sum_i w_i term_i`` (``info["reward_terms"]``, ``info["reward_weights"]``; defaults in brackets):
    ``cleaning`` (+10): increase of the coverage this step; ``residual_liquid`` (-0.05): liquid still in the patient
    (mL, see ``info``) times ``control_dt``; ``spill`` (-0.2): liquid (mL) newly outside the region, drained off the organ or jetted
    past it this step; ``tissue_force`` (-1): ``(tissue_force / tissue_force_limit)^2``; ``tissue_suction`` (-1):
    the suction command magnitude while the nozzle touches the tissue; ``finished`` (+10): 1 on the step the task is
    finished; ``time`` (-0.01): 1 per step; the arm's ``lateral_force`` (-1) and ``action_rate`` (-0.05).

    ``dirty`` (-0.1; only with ``dirt_penalty=True``, v2): ``1 - coverage``, the fraction of the region still dirty,
    every step. Without it the reward ranks holding still first: the zero action pays only the time term (-150
    over the 300 s horizon) while cleaning leaves liquid in the patient and spill (``sweep_and_suction``: -456 on
    v1). With it, leaving the region dirty costs up to 0.1 per step (1,500 over the horizon), more than the
    reference's irrigation costs.

    ``termination`` (-1; only with ``termination_charge=True``, v2): zero except on a step that ends the episode by a
    failure (every termination but ``"finished"``) or on an unstable simulation (counted as a terminating step, so
    that blowing the simulation up never pays either); not on ``"finished"`` nor on the horizon's truncation. There
    it is a per-step charge times the control steps left to ``horizon_s``: ending early costs as if every step left
    had been the worst step a policy that stays inside the limits can have. The per-step charge is
    ``-sum_i min(w_i lo_i, w_i hi_i)`` over the other terms at their ranges on a non-terminating step
    (:meth:`reward_term_ranges`), from this env's own weights and limits: ``residual_liquid`` <= the liquid the
    pump can jet within the horizon, ``V = max_flow * horizon_s`` (600 mL), times ``control_dt``; ``spill`` in
    ``[-V, V]`` (loose: no step spills all the liquid, but no tighter per-step bound holds); ``tissue_force`` <=
    ``(hard_tissue_force_limit / tissue_force_limit)^2`` = 25; ``tissue_suction``, ``time`` <= 1; the arm's
    ``lateral_force`` <= ``(hard_force_limit / force_limit)^2`` = 16 and ``action_rate`` <= 4; ``cleaning`` and
    ``finished`` >= 0 (the contamination only washes off). With the defaults: 0.05 * 12 + 0.2 * 600 + 25 + 1 +
    0.01 + 16 + 0.05 * 4 + 0.1 (``dirty``) = 162.91 per step (``self.termination.per_step``), up to 2.4e6 for a crash at the start
    of a 300 s episode. ``termination_charge_steps = N > 0`` charges at most ``N`` of the steps left (0, the
    default: all): for training with a discount gamma, ``N >= 1 / (1 - gamma)`` keeps a crash dearer than the
    discounted worst continuation (``configs/agents/*.yml`` train v2 with ``N = 200`` at gamma 0.995 and evaluate
    with 0).

    ``info``: ``coverage`` (fraction of the region's cells clean, ``c < clean_threshold``), ``residual_liquid``
    (liquid jetted and not sucked back out, i.e. on the organ, drained off it or jetted past it, / liquid jetted:
    ``1 - liquid_sucked / liquid_jetted``), ``spill_outside_region`` (liquid outside the region on the surface,
    drained off the organ or jetted past it, / liquid jetted), the liquid volumes (``liquid_*_m3``),
    ``tissue_force_N``, ``sucking_tissue``, ``nozzle_distance_m`` (along the axis, -1 if it misses),
    ``cost`` (1 when the lateral force exceeds ``force_limit``, the tissue force ``tissue_force_limit`` or the
    nozzle sucks tissue), ``success``, ``time_s`` and the arm's entries.

    ## Episode end
    Termination when the task is finished (``"finished"``: coverage >= ``coverage_goal`` and residual liquid <=
    ``residual_goal`` with the pump off and some liquid sucked: the liquid must be removed by suction), when the tissue force exceeds ``hard_tissue_force_limit``
    (``"tissue_force_limit"``) and the arm's terminations (``lateral_force_limit``, ``joint_limit``,
    ``singularity``, ``depth_limit``). Truncation at ``horizon_s`` or when the simulation goes unstable.

    ## Arguments
    The arm's (``TrocarArm``, see TrocarTeleop-v0; here ``depth_range`` defaults to (0.06, 0.10) m, which keeps
    the tip 5-11 cm above the organ), ``control_freq`` (50 Hz), ``physics_dt``, ``horizon_s`` (300: on v0 the simulated liquid drains towards the nozzle slowly, see the README), ``obs_mode``,
    ``obs_width``/``obs_height`` (84; in [16, 640] x [16, 480]), ``width``/``height`` (feature image size, 640 x 480;
    each in [16, 4096], ``width >= 0.1 height``: a narrower image sees an organ strip under ~2 liquid cells wide; a
    drawn outline is narrowed to fit an image narrower than 4:3), ``region`` (polygon
    px or None), ``organ_pose`` (:class:`OrganPose` or None: drawn), ``map_shape`` ((12, 16)), ``max_flow``
    (2e-6 m^3/s), ``suction_rate`` (5e-6 m^3/s), ``suction_radius`` (5e-3 m), ``suction_reach`` (0.015 m),
``liquid_kwargs`` (LiquidLayer physics; the grid is the organ's 48 x 48; ``boundary`` defaults to ``"closed"``; over
    the constants of) ``liquid_model`` (``"v0"`` or ``"thin_film"``, see :data:`LIQUID_MODELS`), ``pixel_noise_std`` (0.5 px),
    ``coverage_goal`` (0.9), ``residual_goal`` (0.1), ``tissue_force_limit`` (1 N), ``hard_tissue_force_limit``
    (5 N), ``contact_threshold`` (0.05 N), ``termination_charge`` (False; v2 True), ``termination_charge_steps``
    (0: every step left), ``dirt_penalty`` (False; v2 True), ``reward_weights``, ``render_mode``.
    ``reset(options=...)`` accepts ``region``, ``organ_pose``, ``depth``, ``stiffness``.

    ## Version history
    * v0: initial release.
    * v1: ``liquid_model="thin_film"``: the liquid flows and drains like a saline film (lubrication law at the
      0.55 mm saturation depth, D0 = 5.4e-4 m^2/s instead of 1e-4; the tissue holds a 50 um film instead of
      0.2 mm; :data:`LIQUID_MODELS`), so suction is no longer starved by slow inflow.
    * v2: v1 with ``termination_charge=True``: a failure (a safety limit) is charged for the steps left to the
      horizon (the ``termination`` term above). On v1 the per-step rewards are mostly penalties and a crash ends
      them, so ending early paid (``docs/results/rl/suction_v1_small_results.md``). And ``dirt_penalty=True`` (the
      ``dirty`` term above): on v1 holding still out-scored the paper's controller.
    """

    #: the trocar arm's arguments, passed through ``**arm_kwargs`` (documented in ``envs/trocar_arm.py``)
    EXTRA_KWARGS = tuple(ARM_KWARGS)

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        control_freq: float = 50.0,
        physics_dt: float = 0.002,
        horizon_s: float = 300.0,
        obs_mode: str = "features",
        obs_width: int = 84,
        obs_height: int = 84,
        width: int = 640,
        height: int = 480,
        region=None,
        organ_pose: OrganPose | None = None,
        map_shape: tuple[int, int] = (12, 16),
        max_flow: float = 2e-6,
        suction_rate: float = 5e-6,
        suction_radius: float = 5e-3,
        suction_reach: float = 0.015,
        liquid_kwargs: dict | None = None,
        liquid_model: str = "v0",
        pixel_noise_std: float = 0.5,
        coverage_goal: float = 0.9,
        residual_goal: float = 0.1,
        tissue_force_limit: float = 1.0,
        hard_tissue_force_limit: float = 5.0,
        contact_threshold: float = 0.05,
        termination_charge: bool = False,
        termination_charge_steps: int = 0,
        dirt_penalty: bool = False,
        reward_weights: dict[str, float] | None = None,
        **arm_kwargs,
    ):
        arm_kwargs.setdefault("depth_range", (0.06, 0.10))
        super().__init__("cleaning_suction.xml", control_freq, physics_dt, render_mode, width, height, "endoscope")
        if self.width < MIN_ASPECT * self.height:  # the organ's liquid grid must be seen across the image
            raise ValueError(f"width must be in [{math.ceil(MIN_ASPECT * self.height)}, 4096] px at height "
                             f"{self.height} (at least {MIN_ASPECT:g} x height), got {width!r}")
        # the scene with the cannula tip (MjSpec), replacing the plain scene the base class compiled
        self.model = self._build_model(physics_dt)
        self.obs_width = check_int("obs_width", obs_width, 16, 640)
        self.obs_height = check_int("obs_height", obs_height, 16, 480)
        self.model.vis.global_.offwidth = max(self.width, self.obs_width, 640)
        self.model.vis.global_.offheight = max(self.height, self.obs_height, 480)
        self.data = mujoco.MjData(self.model)
        self.horizon_s = check_number("horizon_s", horizon_s, self.control_dt, 1e5)
        self.obs_mode = check_choice("obs_mode", obs_mode, OBS_MODES)
        if np.ndim(map_shape) != 1 or len(map_shape) != 2:
            raise ValueError(f"map_shape must be a (rows, cols) pair of ints in [1, 64], got {map_shape!r}")
        self.map_shape = (int(check_number("map_shape[0]", map_shape[0], 1, 64)),
                          int(check_number("map_shape[1]", map_shape[1], 1, 64)))
        self.max_flow = check_number("max_flow", max_flow, 0.0, 1e-4, lo_open=True)
        self.suction_rate = check_number("suction_rate", suction_rate, 0.0, 1e-2, lo_open=True)
        self.suction_reach = check_number("suction_reach", suction_reach, 0.0, 0.1, lo_open=True)
        self.coverage_goal = check_number("coverage_goal", coverage_goal, 0.0, 1.0, lo_open=True)
        self.residual_goal = check_number("residual_goal", residual_goal, 0.0, 1.0)
        self.tissue_force_limit = check_positive("tissue_force_limit", tissue_force_limit)
        self.hard_tissue_force_limit = check_number("hard_tissue_force_limit", hard_tissue_force_limit,
                                                    self.tissue_force_limit, 1e4)
        self.contact_threshold = check_number("contact_threshold", contact_threshold, 0.0, self.tissue_force_limit)
        defaults = dict(DEFAULT_REWARD_WEIGHTS)
        if check_bool("dirt_penalty", dirt_penalty):
            defaults["dirty"] = DIRT_WEIGHT
        self.rewards = RewardTerms(termination_weights(defaults, termination_charge, termination_charge_steps),
                                   reward_weights)
        self.arm = TrocarArm(self.model, self.data, **arm_kwargs)
        self.termination = TerminationCharge.for_rewards(self.rewards, self.reward_term_ranges(), self.horizon_s,
                                                         self.control_dt, termination_charge_steps)
        self.action_mode = self.arm.action_mode
        self.physics = SuctionPhysics(self.model, self.data)
        self._make_sensors()
        self.tracker = LaserFeatureTracker(check_number("pixel_noise_std", pixel_noise_std, 0.0, 50.0),
                                           self.width, self.height)
        self.K = self.scope.K
        x0 = self.physics.centre - PATCH_HALF - 0.5 * CELL
        self._X, self._Y = self.physics.vertex_grid()
        self.liquid_model = check_choice("liquid_model", liquid_model, tuple(LIQUID_MODELS))
        if liquid_kwargs is not None and not isinstance(liquid_kwargs, dict):
            raise ValueError(f"liquid_kwargs must be a dict of LiquidLayer arguments or None, got "
                             f"{type(liquid_kwargs).__name__}")
        lk = {"boundary": "closed", **LIQUID_MODELS[self.liquid_model], **(liquid_kwargs or {})}
        for fixed in ("heights", "cell_size", "origin"):
            if fixed in lk:
                raise ValueError(f"liquid_kwargs may not set {fixed!r} (the organ fixes it)")
        self.liquid = LiquidLayer(organ_heights(OrganPose(), self._X, self._Y), CELL, tuple(x0),
                                  suction_radius=check_number("suction_radius", suction_radius, 1e-4, 0.05),
                                  suction_rate=self.suction_rate, **lk)
        self.liquid_kwargs = lk
        self._liquid_origin = tuple(x0)
        self._suction_radius = suction_radius
        self._fixed_region = None if region is None else self._check_region(region, "region")
        self._fixed_pose = self._check_pose(organ_pose, "organ_pose")
        self.layout = ObsLayout(self._blocks())
        self.action_space = spaces.Box(-1.0, 1.0, (self.arm.action_dim + 1,), dtype=np.float32)
        if self.obs_mode == "features":
            self.observation_space = self.layout.space()
        else:
            self._state_names = [b.name for b in self.layout.blocks if b.name not in PIXEL_HIDDEN]
            self._state_layout = ObsLayout([b for b in self.layout.blocks if b.name in self._state_names])
            self.observation_space = spaces.Dict({
                "image": spaces.Box(0, 255, (self.obs_height, self.obs_width, 3), dtype=np.uint8),
                "state": self._state_layout.space()})
        self._hfield_version = 0
        self._uploaded: dict[str, int] = {}  # renderer -> the organ version it shows
        self._pump = 0.0
        self._init_episode_state()

    def _build_model(self, physics_dt: float) -> mujoco.MjModel:
        """The scene with the cannula (``models/suction.py: build_model``); a subclass may add read-out sensors."""
        return build_model(physics_dt)

    # ------------------------------------------------------------ validation
    def _check_region(self, region, name: str) -> np.ndarray:
        """A valid image polygon (see :func:`validate_polygon`) of at most :data:`MAX_VERTICES` vertices; the
        geometry against the organ is checked per episode (:meth:`_project_region`)."""
        # the minimum area in px^2 shrinks with a smaller image (the same solid angle; MIN_REGION_CELLS still holds)
        p = validate_polygon(region, self.width, self.height, name=name,
                             min_area=DEFAULT_MIN_AREA * min(1.0, self.height / 480.0) ** 2)
        if len(p) > MAX_VERTICES:
            raise ValueError(f"{name} must have at most {MAX_VERTICES} vertices, got {len(p)}")
        return p

    @staticmethod
    def _check_pose(pose, name: str):
        if pose is None or isinstance(pose, OrganPose):
            return pose
        raise ValueError(f"{name} must be an OrganPose or None, got {type(pose).__name__}")

    def _blocks(self) -> list[ObsBlock]:
        arm, (mr, mc) = self.arm, self.map_shape
        big = float(max(self.width, self.height))
        return [
            *arm.sensor_blocks(),
            ObsBlock("features", 4, [-big, -big, 0.0, -math.pi], [2 * big, 2 * big, 4 * big, math.pi],
                     "px, px, px, rad", "Eq. 6 s = (u_c, v_c, alpha, phi)"),
            ObsBlock("feature_valid", 4, 0.0, 1.0, "-", "1 where the feature was measured"),
            ObsBlock("led_pixel", 2, -big, 2 * big, "px", "image of the tip LED"),
            symmetric("pump", 1, 1.0, "-", "pump command (> 0 irrigation, < 0 suction)"),
            ObsBlock("time_fraction", 1, 0.0, 1.0, "-", "elapsed time / horizon"),
            ObsBlock("outline_n", 1, 0.0, MAX_VERTICES, "-", "number of outline vertices"),
            ObsBlock("outline", 2 * MAX_VERTICES, 0.0, big, "px", "outline vertices, padded with the last"),
            ObsBlock("coverage_map", mr * mc, -1.0, 1.0, "-", "clean fraction of the region per image block"),
            ObsBlock("liquid_map", mr * mc, 0.0, LIQUID_MAP_MAX_UL, "uL", "liquid volume per image block"),
            *arm.kinematic_blocks(),
        ]

    def _make_sensors(self) -> None:
        """The endoscope (feature image size; and the ``pixels`` observation size), the two laser beams with their
        markers and the irrigation jet, cast against the organ (geom group ``ORGAN_GROUP``) by ``LaserSpots``."""
        m = self.model
        self.scope = Camera(m, "endoscope", self.width, self.height)
        self.obs_camera = Camera(m, "endoscope", self.obs_width, self.obs_height)
        self.spots = LaserSpots(m, ["cannula_laser_1", "cannula_laser_2"], [ORGAN_GROUP], markers=["spot_1", "spot_2"],
                                camera=self.scope, occluder_groups=[ORGAN_GROUP])
        self.jet_ray = LaserSpots(m, ["cannula_nozzle"], [ORGAN_GROUP])
        self._led_sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "cannula_led")

    def _bind(self) -> None:
        self.arm.bind(self.model, self.data)
        self.physics = SuctionPhysics(self.model, self.data)
        self.obs_camera.rebind(self.model)
        self.scope.rebind(self.model)
        self.spots.model = self.jet_ray.model = self.model

    def _init_episode_state(self) -> None:
        self._region = np.zeros((4, 2))
        self._region_mask = np.zeros(self.liquid.shape, dtype=bool)
        self._cell_block = np.full(self.liquid.shape, -1)
        self._n_region_block = np.zeros(self.map_shape[0] * self.map_shape[1])
        self._coverage = 0.0
        self._spilled = 0.0
        self.jet_missed = 0.0
        self.jetted = 0.0
        self._tissue_force = 0.0
        self._max_tissue = 0.0
        self._sucking_tissue = False
        self._nozzle_distance = -1.0
        self._impact = None
        self._finished = False
        self._just_finished = False
        self._cov_rewarded = 0.0
        self._success = True
        self._cost = 0.0
        self._reading = None
        self._spot_reading = None

    # ------------------------------------------------------------ episode
    def _reset_task(self, options: dict) -> None:
        self._check_reset_options(options, RESET_OPTIONS + ("region", "organ_pose"))
        rng = self.np_random
        self._init_episode_state()
        pose = self._check_pose(options.get("organ_pose", self._fixed_pose), "organ_pose")
        self.organ_pose = random_organ_pose(rng) if pose is None else pose
        heights = organ_heights(self.organ_pose, self._X, self._Y)
        self.physics.set_organ(heights)
        self.liquid = LiquidLayer(heights, CELL, self._liquid_origin, suction_radius=self._suction_radius,
                                  suction_rate=self.suction_rate, **self.liquid_kwargs)
        self._hfield_version += 1
        self.arm.reset(rng, {k: options[k] for k in RESET_OPTIONS if k in options}, self._settle, self.model)
        region = options.get("region", self._fixed_region)
        region = self._random_region(rng) if region is None else self._check_region(region, "region")
        self._project_region(region, "region")
        self.liquid.reset(rng, self._region_mask)
        self.tracker.reset()
        self._pump = 0.0
        self._coverage = self._cov_rewarded = self.liquid.coverage(self._region_mask)
        self._measure()

    def _cell_points(self) -> np.ndarray:
        """World points (GRID * GRID, 3) of the liquid cell centres on the organ surface."""
        c = self.physics.centre
        return np.stack([self._X.ravel() + c[0], self._Y.ravel() + c[1], self.liquid.z.ravel()], axis=1)

    def _project_region(self, region: np.ndarray, name: str) -> None:
        """Project the image polygon onto the organ: every vertex's pixel ray must hit the organ and the cells
        whose centre projects inside it (at least :data:`MIN_REGION_CELLS`) form the region. Also bins every
        visible cell into its image block for the observation maps."""
        cam_pos, cam_mat = self.scope.pose(self.data)
        origin, dirs = pinhole.pixel_rays(region, cam_pos, cam_mat, self.K)
        for k, d in enumerate(dirs):
            if self.physics.cast(origin, d) < 0:
                raise ValueError(f"{name} is outside the organ: vertex {k} {tuple(region[k])} px does not look "
                                 f"at the organ surface")
        uv, front = pinhole.project(self._cell_points(), cam_pos, cam_mat, self.K)
        seen = pinhole.in_image(uv, self.width, self.height) & front
        uv = np.where(seen[:, None], uv, -1.0)
        mask = (points_in_polygon(uv[:, 0], uv[:, 1], region) & seen).reshape(self.liquid.shape)
        if mask.sum() < MIN_REGION_CELLS:
            raise ValueError(f"{name} is too small on the organ: it covers {int(mask.sum())} liquid cells "
                             f"({mask.sum() * CELL * CELL * 1e4:.2f} cm^2), at least {MIN_REGION_CELLS} needed")
        mr, mc = self.map_shape
        rows = np.clip((uv[:, 1] * mr / self.height).astype(int), 0, mr - 1)
        cols = np.clip((uv[:, 0] * mc / self.width).astype(int), 0, mc - 1)
        self._cell_block = np.where(seen, rows * mc + cols, -1).reshape(self.liquid.shape)
        self._region = region
        self._region_mask = mask
        self._n_region_block = np.bincount(self._cell_block[mask], minlength=mr * mc).astype(float)

    def _random_region(self, rng: np.random.Generator) -> np.ndarray:
        """An outline drawn from :data:`REGION_SHAPES` around the image of a random point of the organ's central
        part; redrawn (up to 50 times) until it is valid and lies on the organ."""
        cam_pos, cam_mat = self.scope.pose(self.data)
        names = sorted(REGION_SHAPES)
        scale = self.height / 480.0
        squeeze = min(1.0, (self.width / self.height) / (640.0 / 480.0))
        for _ in range(50):
            shape = np.array(REGION_SHAPES[names[rng.integers(len(names))]], dtype=float)
            x, y = rng.uniform(-0.025, 0.025, size=2)
            z = float(organ_heights(self.organ_pose, np.array(x), np.array(y)))
            c = self.physics.centre
            uv, _ = pinhole.project([[x + c[0], y + c[1], z]], cam_pos, cam_mat, self.K)
            a = rng.uniform(0, 2 * math.pi)
            rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            poly = uv[0] + rng.uniform(*REGION_RADIUS_PX) * scale * shape @ rot.T
            if squeeze < 1.0:  # an image narrower than 4:3: the outline narrowed to fit it
                poly[:, 0] = uv[0, 0] + (poly[:, 0] - uv[0, 0]) * squeeze
            try:
                poly = self._check_region(poly, "region")
                self._project_region(poly, "region")
            except ValueError:
                continue
            return poly
        raise RuntimeError("could not draw a region outline on the organ in 50 tries")

    # ------------------------------------------------------------ step
    def _apply_action(self, a: np.ndarray) -> None:
        self._action = a
        n = self.arm.action_dim
        self.arm.apply(a[:n])
        self._pump = float(a[n])

    def _after_physics(self) -> None:
        self.arm.measure()
        self._measure()
        self._step_liquid()
        self._cost = 1.0 if (self.arm.cost() or self._tissue_force > self.tissue_force_limit
                             or self._sucking_tissue) else 0.0
        if self._cost:
            self._success = False

    def _measure(self) -> None:
        """Ray casts of the nozzle axis and the laser beams against the organ, the tissue contact force."""
        points, hit, dist, _ = self.jet_ray.cast(self.data)
        self._nozzle_distance = float(dist[0])
        self._impact = points[0] if hit[0] else None
        self._spot_reading = self.spots.update(self.data)
        self._tissue_force = self.physics.tissue_force()
        self._max_tissue = max(self._max_tissue, self._tissue_force)

    def _step_liquid(self) -> None:
        dt, lq = self.control_dt, self.liquid
        jet = suction = None
        self._sucking_tissue = False
        if self._pump > 0:
            flow = self._pump * self.max_flow
            self.jetted += flow * dt
            if self._impact is None:
                self.jet_missed += flow * dt
            else:
                jet = (self._impact[0], self._impact[1], flow)
        elif self._pump < 0:
            self._sucking_tissue = self._tissue_force > self.contact_threshold
            if self._impact is not None and self._nozzle_distance <= self.suction_reach:
                suction = (self._impact[0], self._impact[1], -self._pump * self.suction_rate)
        lq.step(dt, jet=jet, suction=suction)
        self._coverage = lq.coverage(self._region_mask)

    def _spilled_volume(self) -> float:
        lq = self.liquid
        return lq.spill_outside(self._region_mask) + lq.liquid_outflow + lq.jet_off_patch + self.jet_missed

    def _in_patient(self) -> float:
        """Liquid jetted into the patient and not sucked back out (m^3): on the organ patch, drained off it (only
        with ``boundary="outflow"``) or jetted past it. Nothing leaves the abdomen except through the cannula."""
        lq = self.liquid
        return lq.volume() + lq.liquid_outflow + lq.jet_off_patch + self.jet_missed

    def _residual(self) -> float:
        """``residual_liquid``: the fraction of the jetted liquid still in the patient (0 before any irrigation; at most
        1, which the sum of the volumes may exceed by round-off)."""
        return min(1.0, self._in_patient() / self.jetted) if self.jetted > 0 else 0.0

    # ------------------------------------------------------------ observation
    def _marker_pixels(self):
        """Images of the two laser spots (``LaserSpots``) and of the tip LED, with their visibility (in the image,
        spot on the organ, not hidden by the organ)."""
        r = self._spot_reading
        led = self.data.site_xpos[self._led_sid][None, :]
        uv_led, in_led = self.scope.project(self.data, led)
        vis_led = bool(in_led[0]) and bool(self.scope.unoccluded(self.data, led, [ORGAN_GROUP])[0])
        uv = np.vstack([r.uv, uv_led])
        return np.nan_to_num(uv, nan=0.0), np.append(r.visible, vis_led)

    def _maps(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.map_shape[0] * self.map_shape[1]
        blocks, lq = self._cell_block, self.liquid
        clean = self._region_mask & (lq.contamination < lq.clean_threshold)
        n_clean = np.bincount(blocks[clean], minlength=n)
        cov = np.where(self._n_region_block > 0, n_clean / np.maximum(self._n_region_block, 1), -1.0)
        seen = blocks >= 0
        vol = np.bincount(blocks[seen], weights=lq.depth[seen], minlength=n) * (lq.cell_area * 1e9)
        return cov, vol

    def _observation(self):
        sl = self.layout.slices
        obs = np.zeros(self.layout.size, dtype=np.float32)
        self.arm.write_sensor(obs, sl, self.np_random)
        uv, vis = self._marker_pixels()
        reading = self.tracker.measure(uv, vis, self.np_random)
        self._reading = reading
        obs[sl["features"]] = reading.s
        obs[sl["feature_valid"]] = reading.valid
        obs[sl["led_pixel"]] = reading.points[2]
        obs[sl["pump"]] = self._pump
        obs[sl["time_fraction"]] = min(self.data.time / self.horizon_s, 1.0)
        n = len(self._region)
        obs[sl["outline_n"]] = n
        padded = np.vstack([self._region, np.repeat(self._region[-1:], MAX_VERTICES - n, axis=0)])
        obs[sl["outline"]] = padded.ravel()
        cov, vol = self._maps()
        obs[sl["coverage_map"]] = cov
        obs[sl["liquid_map"]] = vol
        self.arm.write_kinematics(obs, sl, self.np_random)
        np.clip(obs, self.layout.low, self.layout.high, out=obs)
        if self.obs_mode == "features":
            return obs
        state = np.concatenate([obs[sl[name]] for name in self._state_names])
        return {"image": self._endoscope_image(), "state": state}

    # ------------------------------------------------------------ info, reward, end
    def _info(self) -> dict:
        lq = self.liquid
        supplied = lq.liquid_in
        jetted = self.jetted
        return {
            **self.arm.info(),
            "coverage": self._coverage,
            "residual_liquid": self._residual(),
            "spill_outside_region": self._spilled_volume() / jetted if jetted > 0 else 0.0,
            "liquid_jetted_m3": jetted,
            "liquid_supplied_m3": supplied,
            "liquid_on_surface_m3": lq.volume(),
            "liquid_sucked_m3": lq.liquid_sucked,
            "liquid_outflow_m3": lq.liquid_outflow,
            "jet_missed_m3": self.jet_missed + lq.jet_off_patch,
            "tissue_force_N": self._tissue_force,
            "max_tissue_force_N": self._max_tissue,
            "sucking_tissue": self._sucking_tissue,
            "nozzle_distance_m": self._nozzle_distance,
            "pump": self._pump,
            "cost": self._cost,
            "success": bool(self._finished and self._success),
            "finished": self._finished,
            "sim_unstable": False,
            "time_s": float(self.data.time),
        }

    def _termination_reason(self, info: dict) -> str:
        if (not self._finished and self._pump == 0.0 and self.liquid.liquid_sucked > 0
                and info["coverage"] >= self.coverage_goal and info["residual_liquid"] <= self.residual_goal):
            self._finished = self._just_finished = True
            info["finished"] = True
            info["success"] = self._success
            return "finished"
        if self._tissue_force > self.hard_tissue_force_limit:
            return "tissue_force_limit"
        return self.arm.termination_reason()

    def _reward_terms(self, info: dict, terminated: bool) -> dict[str, float]:
        spilled = self._spilled_volume()
        d_spill, self._spilled = spilled - self._spilled, spilled
        cov_prev, self._cov_rewarded = self._cov_rewarded, info["coverage"]
        finished, self._just_finished = self._just_finished, False
        terms = {
            "cleaning": info["coverage"] - cov_prev,
            "residual_liquid": self._in_patient() / REF_VOLUME * self.control_dt,
            "spill": d_spill / REF_VOLUME,
            "tissue_force": (self._tissue_force / self.tissue_force_limit) ** 2,
            "tissue_suction": abs(self._pump) if self._sucking_tissue else 0.0,
            "finished": 1.0 if finished else 0.0,
            "time": 1.0,
            **self.arm.reward_terms(self._action[:self.arm.action_dim]),
        }
        if "dirty" in self.rewards.weights:  # v2
            terms["dirty"] = 1.0 - info["coverage"]
        if self.termination is not None:  # v2: a failure (or an unstable step) is charged, finishing is not
            terms[TERMINATION] = self.termination.term(float(self.data.time), terminated and not finished)
        return terms

    def reward_term_ranges(self) -> dict[str, tuple[float, float]]:
        """The range of each reward term (but ``termination``) on a step that does not end the episode: the caps
        the termination charge is computed from. ``cleaning``, ``finished``, ``tissue_suction``, ``time`` in
        [0, 1] (the contamination only washes off, so the coverage never drops); ``residual_liquid`` and ``spill``
        up to the liquid the pump can jet within the horizon, ``max_flow * horizon_s`` (in mL; ``residual_liquid``
        times ``control_dt``; no step can newly spill more liquid than was jetted, nor suck more back than is
        spilled); ``tissue_force`` up to ``(hard_tissue_force_limit / tissue_force_limit)^2`` (a larger force
        terminates); the arm's ``lateral_force`` and ``action_rate``."""
        jet_ml = self.max_flow * self.horizon_s / REF_VOLUME
        return {"cleaning": (0.0, 1.0), "residual_liquid": (0.0, jet_ml * self.control_dt),
                "spill": (-jet_ml, jet_ml),
                "tissue_force": (0.0, (self.hard_tissue_force_limit / self.tissue_force_limit) ** 2),
                "tissue_suction": (0.0, 1.0), "finished": (0.0, 1.0), "time": (0.0, 1.0),
                **({"dirty": (0.0, 1.0)} if "dirty" in self.rewards.weights else {}),
                **self.arm.reward_term_ranges()}

    def _unstable_info(self) -> dict:
        return {"success": False}

    def _policy_params(self) -> dict:
        """The arm's public facts, the image size, the map shape, the pump's flow and suction rates, the suction
        radius and reach, the goals."""
        return {**self.arm.policy_params(), "image_size": (self.width, self.height), "map_shape": self.map_shape,
                "max_outline_vertices": MAX_VERTICES, "max_flow": self.max_flow, "suction_rate": self.suction_rate,
                "suction_reach": self.suction_reach, "coverage_goal": self.coverage_goal,
                "residual_goal": self.residual_goal, "tissue_force_limit": self.tissue_force_limit,
                "obs_mode": self.obs_mode}

    # ------------------------------------------------------------ rendering
    def _organ_assets(self, key: str, texture: bool) -> dict[str, tuple[int, ...]]:
        """The organ height field (when the renderer ``key`` has not seen the episode's organ yet) and, with
        ``texture``, the organ texture with the liquid and contamination drawn into it (written into the model here),
        as the ids to upload."""
        hfields = ()
        if self._uploaded.get(key) != self._hfield_version:
            hfields = (self.physics.hfield_id,)
            self._uploaded[key] = self._hfield_version
        textures = ()
        if texture:
            rgba = self.liquid.colour_map()
            a = rgba[..., 3:]
            rgb = TISSUE_RGB * (1.0 - a) + rgba[..., :3] * a
            self.physics.set_texture((np.clip(rgb, 0, 1) * 255).astype(np.uint8))
            textures = (self.physics.texture_id,)
        return {"hfields": hfields, "textures": textures}

    def render(self):
        """``rgb_array``: the ``camera`` view (default the endoscope) with the liquid and contamination in the organ
        texture and the laser spots; ``depth_array``: metric depth (see the base class)."""
        if self.render_mode is not None:
            if self._renderer is None:
                super().render()  # builds the renderer
            upload_assets(self._renderer, self.model,
                          **self._organ_assets("render", texture=self.render_mode == "rgb_array"))
        return super().render()

    def _endoscope_image(self) -> np.ndarray:
        """The ``pixels`` observation: the endoscope view at ``obs_width x obs_height``."""
        self.obs_camera.upload(**self._organ_assets("obs", texture=True))
        return self.obs_camera.image(self.data)

    def close(self):
        self.obs_camera.close()
        self.scope.close()
        super().close()


TISSUE_RGB = np.array([0.86, 0.52, 0.47])
#: blocks a pixels policy must see in the image instead
PIXEL_HIDDEN = ("features", "feature_valid", "led_pixel", "coverage_map", "liquid_map")
