"""SurgEnvs/BeatingHeart-v0: hold a tool at a fixed pose relative to a beating, breathing heart surface."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from gymnasium import spaces

from surg_envs.envs import heart_math as hm
from surg_envs.envs.mujoco_env import MujocoTaskEnv
from surg_envs.envs.obs_layout import ObsLayout, symmetric
from surg_envs.geometry import se3
from surg_envs.models.heart import HeartToolPhysics
from surg_envs.physiology.heart_motion import HeartMotionModel, PeriodicComponent, respiratory_default
from surg_envs.physiology.heart_signals import (ECG_DETECTORS, LEAD_IN_S, MOTION_PHASES, TRUE_PHASES,
                                                HeartSignals)
from surg_envs.physiology.recordings import FRAMES, REPLAYS
from surg_envs.physiology.smooth_replay import END_MODES
from surg_envs.tasks.reward_terms import RewardTerms
from surg_envs.validation import check_bool, check_choice, check_int, check_number, check_vector

DEG = math.pi / 180.0
ACTION_MODES = ("acceleration", "twist", "origin_twist")
REFERENCE_SCHEDULES = ("constant", "fig4")
#: observation modes: ``full`` (every block, the reference controllers' input) and ``relative`` (only the blocks a
#: feedback law needs: relative errors, tool twist, the two phases; no absolute poses, constants or raw ECG)
OBS_MODES = ("full", "relative")
RELATIVE_BLOCKS = ("relative_position_error", "relative_rotation_error", "tool_twist", "ventilator_phase",
                   "cardiac_phase")
#: reward forms: ``eq12`` (v0/v1: -J of Eq. 12) and ``log`` (v2: -log(1 + J_term) per term, bounded growth)
REWARD_FORMS = ("eq12", "log")
DEFAULT_REWARD_WEIGHTS = {"position": -1.0, "orientation": -1.0, "termination": -1.0}
# J of Eq. 12: k_p in 1/m^2 so that J_tran = 0.5 (error / 1 mm)^2; k_x = k_y = k_z in 1/rad^2 so that a 1 deg
# rotation error costs 0.5 as well (J_rot = k (3 - trace(E^T R)) ~ k theta^2)
K_P = 1e6
K_ROT = 0.5 / DEG**2
OBS_BLOCKS = (
    symmetric("heart_pos", 3, 2.0, "m", "measured position of the area of interest (world), with noise and latency"),
    symmetric("heart_quat", 4, 1.0, "-", "measured orientation (w, x, y, z), w >= 0"),
    symmetric("tool_pos", 3, 2.0, "m", "tool frame origin (world)"),
    symmetric("tool_quat", 4, 1.0, "-", "tool orientation (w, x, y, z), w >= 0"),
    symmetric("tool_twist", 6, [50.0] * 3 + [10.0] * 3, "rad/s, m/s", "``T_r^{0,0} = (omega, p_dot - omega x p)`` "
              "in the world"),
    symmetric("delta", 1, 0.1, "m", "desired distance ``Delta`` along the normal"),
    symmetric("E_quat", 4, 1.0, "-", "desired relative orientation ``E``"),
    symmetric("ventilator_phase", 2, 1.0, "-", "(sin, cos) of 2 pi phi_d, from the ventilator"),
    symmetric("cardiac_phase", 2, 1.0, "-", "(sin, cos) of 2 pi phi_h, derived causally from the ECG by R-peak "
              "detection"),
    symmetric("ecg", 1, 20.0, "mV", "latest ECG sample"),
    symmetric("relative_position_error", 3, 1.0, "m", "``p - Delta r_z`` of Eq. 12 in the heart frame, from the "
              "measured heart pose"),
    symmetric("relative_rotation_error", 3, math.pi, "rad", "rotation vector of ``E^T R_r^h``, from the measured "
              "heart pose"),
)
PRIVILEGED_BLOCKS = (
    symmetric("true_heart_pos", 3, 2.0, "m", "true heart position (privileged only)"),
    symmetric("true_heart_quat", 4, 1.0, "-", "true heart orientation (privileged only)"),
    symmetric("true_heart_twist", 6, 50.0, "rad/s, m/s", "true heart twist ``T_h^{0,0}`` (privileged only)"),
    symmetric("true_heart_twist_dot", 6, 1e4, "rad/s^2, m/s^2", "its time derivative (privileged only)"),
)


class BeatingHeartEnv(MujocoTaskEnv):
    """Keep a tool at a fixed pose relative to a heart surface whose motion is respiration composed with heartbeat.

    The pose of the area of interest is ``H_h^0 = H_d^0(phi_d) H_h^d(phi_h)`` (Duindam & Sastry, Eq. 7): a
    respiratory SE(3) component periodic in the ventilator phase and a cardiac one periodic in the cardiac phase
    (``surg_envs/physiology/heart_motion.py``), with drifting rates, beat-to-beat amplitude variation and optional
    premature beats, or a recorded trajectory. The tool is an ideal rigid body simulated by MuJoCo whose input is
    its spatial acceleration (Eq. 20). The goal is the relative pose of Eq. 11-12: tool origin a distance
    ``Delta`` along the surface normal, tool axes aligned with ``E``.

    ## Action space
    ``Box(-1, 1, (6,), float32)``. ``action_mode="acceleration"`` (default): the desired spatial acceleration of the
    tool ``dT_r^{0,0}/dt = (alpha, a)`` (world frame, angular first; ``a`` is the derivative of
    ``v = p_dot - omega x p``), scaled by ``max_angular_acceleration`` (rad/s^2) and ``max_linear_acceleration``
    (m/s^2). The env applies the generalised force that produces it (held over the control period).
    ``action_mode="twist"``: the desired spatial twist ``(omega, v)`` scaled by ``max_angular_velocity`` and
    ``max_linear_velocity``, tracked by an acceleration loop of gain ``twist_gain`` (1/s).
    ``action_mode="origin_twist"``: the same loop, but the linear part of the action is the velocity ``p_dot`` of
    the tool frame's origin (world frame), as a robot's Cartesian velocity interface takes it, instead of the
    spatial ``v = p_dot - omega x p``: rotating the tool does not move its origin (with the spatial twist, an
    angular velocity swings the origin, ~0.12 m from the world origin, at ``omega x p``). NaN/inf raise
    ``ValueError``; out-of-range actions are clipped and counted in ``info["n_clipped_actions"]``.

    ## Observation space
    ``Box(float32)`` of 36 elements (55 with ``privileged=True``); slices in
    ``policy_params()["obs_layout"]`` (declared once, in ``self.layout``):

    | index | name | unit | meaning |
    |---|---|---|---|
    | 0-2 | ``heart_pos`` | m | measured position of the area of interest (world), with noise and latency |
    | 3-6 | ``heart_quat`` | - | measured orientation (w, x, y, z), w >= 0 |
    | 7-9 | ``tool_pos`` | m | tool frame origin (world) |
    | 10-13 | ``tool_quat`` | - | tool orientation (w, x, y, z), w >= 0 |
    | 14-19 | ``tool_twist`` | rad/s, m/s | ``T_r^{0,0} = (omega, p_dot - omega x p)`` in the world |
    | 20 | ``delta`` | m | desired distance ``Delta`` along the normal |
    | 21-24 | ``E_quat`` | - | desired relative orientation ``E`` |
    | 25-26 | ``ventilator_phase`` | - | (sin, cos) of 2 pi phi_d, from the ventilator |
    | 27-28 | ``cardiac_phase`` | - | (sin, cos) of 2 pi phi_h, derived causally from the ECG by R-peak detection |
    | 29 | ``ecg`` | mV | latest ECG sample |
    | 30-32 | ``relative_position_error`` | m | ``p - Delta r_z`` of Eq. 12 in the heart frame, from the measured heart pose |
    | 33-35 | ``relative_rotation_error`` | rad | rotation vector of ``E^T R_r^h``, from the measured heart pose |
    | 36-38 | ``true_heart_pos`` | m | true heart position (privileged only) |
    | 39-42 | ``true_heart_quat`` | - | true heart orientation (privileged only) |
    | 43-48 | ``true_heart_twist`` | rad/s, m/s | true heart twist ``T_h^{0,0}`` (privileged only) |
    | 49-54 | ``true_heart_twist_dot`` | rad/s^2, m/s^2 | its time derivative (privileged only) |

    The two relative-error features are computed from the measured (noisy, delayed) heart pose, i.e. from the
    observation itself; they spare learned policies from differencing nearly equal absolute coordinates.
    ``obs_mode="relative"`` keeps only ``tool_twist``, the two phases and the two relative errors (16 elements, in
    that order, the privileged blocks appended if asked for): what a feedback law needs, without the absolute
    poses, the constant ``delta``/``E`` and the raw ECG, for learning agents (README, "Learning the heart task").
    The reference controllers need the full observation. Scales (for normalisation): relative errors of order
    1e-3 m and 1e-2 rad at the reference controllers' operating point, tool twist up to ~1 rad/s and ~0.1 m/s.

    ## Rewards
    ``reward = -J`` of Eq. 12 as named terms ``position`` (``J_tran = 1/2 k_p |p - Delta r_z|^2``, ``k_p`` = 1e6
    1/m^2, i.e. 0.5 per mm^2) and ``orientation`` (``J_rot = sum_i k (1 - e_i . r_i)``, ``k = 0.5/deg^2`` per axis,
    about 0.5 per deg^2), each with weight -1 (``reward_weights``); computed from the true heart pose. A third
    term, ``termination`` (weight -1), is zero except on a terminating step, where it is the J of an error of
    ``runaway_distance`` times the control steps left to the horizon: ending early costs as much as staying at
    the runaway distance, so that a crash never pays (with -J alone it would).
    ``reward_form="log"`` (``SurgEnvs/BeatingHeart-v2``): each term is ``log(1 + J_term)`` instead (so the reward
    is ``-log(1 + J_tran) - log(1 + J_rot)``, about -0.4 per step at ``heart_feedback``'s 0.9 mm / 0.6 deg, -6.5 at
    the zero action's 7 mm / 7 deg), and the termination term is ``log(1 + J_tran(runaway_distance))`` times the
    control steps left: the same ordering of errors, with a per-step scale of order one.
    ``termination_charge_steps = N > 0`` charges at most ``N`` of the steps left (0, the default: all of them): with
    an agent's discount ``gamma``, ``N >= 1 / (1 - gamma)`` steps already make an early end cost more than staying
    at the runaway distance, and the charge no longer dwarfs every other return (up to 2000 steps x 7.1 otherwise).
    ``shaping_scales = (s_mm, s_deg)`` adds a fourth term, ``shaping`` (weight +1): potential-based shaping
    ``gamma_s Phi(s') - Phi(s)`` (Ng, Harada & Russell 1999, Theorem 1: the optimal policies of the discounted
    return are unchanged when ``gamma_s`` = the agent's discount, ``shaping_gamma``), ``Phi = -(position error /
    s_mm + orientation error / s_deg)`` from the true errors, ``Phi = 0`` at a terminal state; it credits each step
    with the error it removed (about +-0.1-0.3 per step at 1 mm / 1 deg scales, of order one at the start offsets).
    Off by default (no id uses it; ``configs/agents/ppo.yml`` passes it for learning agents).
    ``info`` reports ``position_error_mm``, ``orientation_error_deg``, ``J``, ``reward_terms``, ``reward_weights``,
    ``phase_source``, ``reference_changed`` and the true phases.

    ## Starting state
    Phases random (through ``np_random``); the tool starts near the goal pose, offset by up to
    ``initial_offset_m`` per axis and ``initial_offset_deg`` about a random axis, at rest. With
    ``offset_curriculum_episodes = N > 1`` the offsets of this env instance's k-th episode (k = 1, 2, ...) are
    scaled by ``min(1, k / N)`` (the same random draws): a linear curriculum of start offsets
    (:meth:`offset_fraction`); the count is kept across resets, not reseeded.

    ## Episode end
    Truncation at ``horizon_s`` (default 20 s; reason ``"horizon"``), at the end of a recording
    (``"recording_end"``), or when the simulation goes unstable (``"sim_unstable"``). Termination when the tool
    touches the heart (MuJoCo contact, ``"collision"``) or its position error exceeds ``runaway_distance``
    (``"runaway"``). ``info["is_success"]`` is True on the last step of an episode that reached its horizon (or the
    recording's end) without collision, runaway or instability.

    ## Arguments
    ``control_freq`` (100 Hz), ``physics_dt`` (0.002 s), ``horizon_s``, ``action_mode``, acceleration and velocity
    limits (5 m/s^2, 50 rad/s^2, 0.2 m/s, 2 rad/s), ``twist_gain``, ``respiration_period`` (4.0 s), ``heart_period`` (1.1 s), ``rate_drift_std`` (0.03),
    ``beat_jitter_std`` (0.02), ``beat_amplitude_std`` (0.05), ``arrhythmia`` (False) with
    ``premature_beat_prob`` (0.1), ``respiration_scale``/``cardiac_scale`` (1.0), ``respiration_rotation_scale``
    (1.0; multiplies the respiratory rotation only, for stress tests of the rotation coupling), ``pose_noise_pos_m`` (1e-4),
    ``pose_noise_rot_deg`` (0.1), ``sensing_latency_s`` (0), ``ecg_noise_mv`` (0.02), ``ecg`` (a real ECG:
    ``(samples, fs)`` or a ``.npz``/``.npy`` path, with ``ecg_fs`` for ``.npy``; sample 0 is at t = -3 s),
    ``heart_recording`` (``.npz`` path or mapping, see ``surg_envs/physiology/recordings.py``), ``delta``
    (0.02 m), ``desired_rotation_deg`` (E as a rotation about the normal, 0), ``reference_schedule``
    (``constant`` or ``fig4``: E turned 90 deg about the viewing axis at 7 s, Delta reduced to
    ``delta_after_fig4`` at 14 s), ``runaway_distance`` (0.05 m), ``initial_offset_m`` (0.004),
    ``initial_offset_deg`` (8), ``offset_curriculum_episodes`` (0: none), ``obs_mode`` (``"full"``), ``reward_weights``, ``reward_form``
    (``"eq12"``; ``"log"`` in v2), ``termination_charge_steps`` (0: every step left), ``shaping_scales`` (None:
    no shaping; ``(mm, deg)``, each in [1e-6, 1e6]), ``shaping_gamma`` (0.9, in (0, 1]), ``privileged``, render
    options.

    Inputs from the real world (the class defaults are v0's; ``SurgEnvs/BeatingHeart-v1`` sets the second value):
    ``replay`` (``"linear"`` / ``"spline"``: C2 cubic-spline replay of a recording with analytic twist and
    acceleration, ``surg_envs/physiology/smooth_replay.py``), ``recording_end`` (``"end"``: truncate at the end of
    the recording; ``"loop"``, ``"hold"``: spline replay only), ``target_frame`` for tracked points (``"kabsch"``
    / ``"plane"``: position at the centroid or ``target_point``, orientation from the points' least-squares plane,
    normal towards +z (the instrument side), in-plane axis from world x, rotation low-pass of
    ``frame_time_constant_s`` (0.2 s); ``surg_envs/physiology/surface_frame.py``; ``info["deformation_rms_mm"]``
    reports the points' residual non-rigid deformation), ``ecg_detector`` for a supplied ECG (``"threshold"`` /
    ``"pan_tompkins"``: mechanical beats within RR limits, ``premature_beat_amplitude`` 1.0 / 0.6, and
    ``arrhythmia=True`` refused; ``surg_envs/physiology/heart_signals.py``), ``motion_phases`` for recordings
    without phase signals (``"peaks"`` / ``"cycles"``, ``surg_envs/physiology/motion_phases.py``; v3:
    ``"harmonic"``, ``surg_envs/physiology/harmonic_phases.py``) and
    ``recording_true_phases`` (``"synthetic"`` / ``"unknown"``: with a recording the ``true_*_phase`` info entries
    are NaN and ``phase_source["true_phases"]`` is ``"unknown"``). Bad recordings and ECGs (empty, unreadable or
    wrong-format files, time not in seconds, gaps, too short, no detectable beats, implausible amplitudes,
    conflicting rates) raise a one-line ``ValueError`` naming the file, in every version. The ECG rate key is
    ``ecg_fs`` in both files (``fs`` accepted in ECG files).

    ## Version history
    * v0: initial release.
    * v1: spline replay, plane target frame, Pan-Tompkins ECG pipeline with RR limits and weaker premature beats,
      cycle-counting motion phases, true phases unknown with a recording (same class, other defaults).
    * v2: v1 with ``reward_form="log"``, a per-step reward of order one for learning agents (README, "Learning
      the heart task").
    * v3: v2 with ``motion_phases="harmonic"`` (``surg_envs/physiology/harmonic_phases.py``: the phase of each
      band's fundamental by causal sliding-window harmonic regression), so that RL and recordings share one id.
    """
    def __init__(
        self,
        render_mode: str | None = None,
        *,
        control_freq: float = 100.0,
        physics_dt: float = 0.002,
        horizon_s: float = 20.0,
        action_mode: str = "acceleration",
        max_linear_acceleration: float = 5.0,
        max_angular_acceleration: float = 50.0,
        max_linear_velocity: float = 0.2,
        max_angular_velocity: float = 2.0,
        twist_gain: float = 50.0,
        respiration_period: float = 4.0,
        heart_period: float = 1.1,
        rate_drift_std: float = 0.03,
        beat_jitter_std: float = 0.02,
        beat_amplitude_std: float = 0.05,
        arrhythmia: bool = False,
        premature_beat_prob: float = 0.1,
        respiration_scale: float = 1.0,
        respiration_rotation_scale: float = 1.0,
        cardiac_scale: float = 1.0,
        pose_noise_pos_m: float = 1e-4,
        pose_noise_rot_deg: float = 0.1,
        sensing_latency_s: float = 0.0,
        ecg_noise_mv: float = 0.02,
        ecg=None,
        ecg_fs: float | None = None,
        heart_recording=None,
        replay: str = "linear",
        recording_end: str = "end",
        target_frame: str = "kabsch",
        target_point: int | None = None,
        frame_time_constant_s: float = 0.2,
        ecg_detector: str = "threshold",
        premature_beat_amplitude: float = 1.0,
        motion_phases: str = "peaks",
        recording_true_phases: str = "synthetic",
        delta: float = 0.02,
        desired_rotation_deg: float = 0.0,
        reference_schedule: str = "constant",
        delta_after_fig4: float = 0.01,
        runaway_distance: float = 0.05,
        initial_offset_m: float = 0.004,
        initial_offset_deg: float = 8.0,
        reward_weights: dict[str, float] | None = None,
        reward_form: str = "eq12",
        offset_curriculum_episodes: int = 0,
        termination_charge_steps: int = 0,
        shaping_scales=None,
        shaping_gamma: float = 0.9,
        obs_mode: str = "full",
        privileged: bool = False,
        width: int = 640,
        height: int = 480,
        camera: str = "overview",
    ):
        super().__init__("beating_heart.xml", control_freq, physics_dt, render_mode, width, height, camera)
        self.horizon_s = check_number("horizon_s", horizon_s, self.control_dt, 1e5)
        self.action_mode = check_choice("action_mode", action_mode, ACTION_MODES)
        self._acc_scale = np.array([check_number("max_angular_acceleration", max_angular_acceleration, 0, 1e4, lo_open=True)] * 3
                                   + [check_number("max_linear_acceleration", max_linear_acceleration, 0, 1e3, lo_open=True)] * 3)
        self._vel_scale = np.array([check_number("max_angular_velocity", max_angular_velocity, 0, 100, lo_open=True)] * 3
                                   + [check_number("max_linear_velocity", max_linear_velocity, 0, 10, lo_open=True)] * 3)
        twist_loop = self.action_mode != "acceleration"
        self.twist_gain = check_number(  # its bound depends on control_freq only where it is used
            "twist_gain" if not twist_loop else f"twist_gain (at most 0.5 * control_freq with "
            f"action_mode={self.action_mode!r}, control_freq={1 / self.control_dt:g} Hz)", twist_gain, 0.1,
            0.5 / self.control_dt if twist_loop else 1e4)
        self.respiration_period = check_number("respiration_period", respiration_period, 1.0, 20.0)
        self.heart_period = check_number("heart_period", heart_period, 0.3, 3.0)
        self.rate_drift_std = check_number("rate_drift_std", rate_drift_std, 0.0, 0.3)
        self.beat_jitter_std = check_number("beat_jitter_std", beat_jitter_std, 0.0, 0.3)
        self.beat_amplitude_std = check_number("beat_amplitude_std", beat_amplitude_std, 0.0, 0.5)
        self.arrhythmia = check_bool("arrhythmia", arrhythmia)
        self.premature_beat_prob = check_number("premature_beat_prob", premature_beat_prob, 0.0, 0.5)
        resp = respiratory_default()
        rot_scale = check_number("respiration_rotation_scale", respiration_rotation_scale, 0, 10)
        resp = PeriodicComponent(resp.rot_cos * rot_scale, resp.rot_sin * rot_scale, resp.pos_cos, resp.pos_sin)
        self.motion = HeartMotionModel(resp, respiration_scale=check_number("respiration_scale", respiration_scale,
                                                                            0, 5),
                                       cardiac_scale=check_number("cardiac_scale", cardiac_scale, 0, 5))
        self.pose_noise_pos_m = check_number("pose_noise_pos_m", pose_noise_pos_m, 0.0, 0.01)
        self.pose_noise_rot = check_number("pose_noise_rot_deg", pose_noise_rot_deg, 0.0, 10.0) * DEG
        self.sensing_latency_s = check_number("sensing_latency_s", sensing_latency_s, 0.0, 1.0)
        self.ecg_noise_mv = check_number("ecg_noise_mv", ecg_noise_mv, 0.0, 1.0)
        self.delta0 = check_number("delta", delta, 0.0, 0.1)
        self.rotation0 = check_number("desired_rotation_deg", desired_rotation_deg, -180.0, 180.0) * DEG
        self.reference_schedule = check_choice("reference_schedule", reference_schedule, REFERENCE_SCHEDULES)
        self.delta_after_fig4 = check_number("delta_after_fig4", delta_after_fig4, 0.0, 0.1)
        self.runaway_distance = check_number("runaway_distance", runaway_distance, 0, 1.0, lo_open=True)
        self.initial_offset_m = check_number("initial_offset_m", initial_offset_m, 0.0, 0.02)
        self.initial_offset = check_number("initial_offset_deg", initial_offset_deg, 0.0, 45.0) * DEG
        self.termination_charge_steps = check_int("termination_charge_steps (0: every step left)",
                                                  termination_charge_steps, 0, 1e7)
        self.shaping_scales = None if shaping_scales is None else tuple(
            check_vector("shaping_scales (mm, deg)", shaping_scales, 2, 1e-6, 1e6).tolist())
        self.shaping_gamma = check_number("shaping_gamma", shaping_gamma, 0.0, 1.0, lo_open=True)
        defaults = DEFAULT_REWARD_WEIGHTS if self.shaping_scales is None else {**DEFAULT_REWARD_WEIGHTS, "shaping": 1.0}
        self.rewards = RewardTerms(defaults, reward_weights)
        self._potential = 0.0
        self.reward_form = check_choice("reward_form", reward_form, REWARD_FORMS)
        self.offset_curriculum_episodes = int(check_number("offset_curriculum_episodes", offset_curriculum_episodes,
                                                           0, 1e7))
        self._episodes_started = 0
        self.privileged = check_bool("privileged", privileged)
        self._k_rot = np.full(3, K_ROT)
        recording_options = {
            "replay": check_choice("replay", replay, REPLAYS),
            "end_mode": check_choice("recording_end", recording_end, END_MODES),
            "frame": check_choice("target_frame", target_frame, FRAMES),
            "point_index": None if target_point is None else int(check_number("target_point", target_point, 0, 1000)),
            "frame_time_constant_s": check_number("frame_time_constant_s", frame_time_constant_s, 0.0, 5.0)}
        self.signals = HeartSignals(
            self.motion, horizon_s=self.horizon_s, control_dt=self.control_dt,
            respiration_period=self.respiration_period, heart_period=self.heart_period,
            rate_drift_std=self.rate_drift_std, beat_jitter_std=self.beat_jitter_std,
            beat_amplitude_std=self.beat_amplitude_std,
            premature_beat_prob=self.premature_beat_prob if self.arrhythmia else 0.0, ecg_noise_mv=self.ecg_noise_mv,
            ecg=ecg, ecg_fs=ecg_fs, heart_recording=heart_recording, recording_options=recording_options,
            ecg_detector=check_choice("ecg_detector", ecg_detector, ECG_DETECTORS),
            premature_beat_amplitude=check_number("premature_beat_amplitude", premature_beat_amplitude, 0.1, 1.0),
            arrhythmia=self.arrhythmia, motion_phases=check_choice("motion_phases", motion_phases, MOTION_PHASES),
            recording_true_phases=check_choice("recording_true_phases", recording_true_phases, TRUE_PHASES))
        self._bind()
        self.obs_mode = check_choice("obs_mode", obs_mode, OBS_MODES)
        blocks = OBS_BLOCKS if self.obs_mode == "full" else tuple(b for b in OBS_BLOCKS if b.name in RELATIVE_BLOCKS)
        full = ObsLayout(OBS_BLOCKS).ranges()
        n_base = max(stop for _, stop in full.values())
        n_priv = sum(b.size for b in PRIVILEGED_BLOCKS) if self.privileged else 0
        self._obs_keep = None if self.obs_mode == "full" else np.concatenate(  # + the privileged blocks, if any
            [np.arange(*full[b.name]) for b in blocks] + [np.arange(n_base, n_base + n_priv)])
        self.layout = ObsLayout(blocks + (PRIVILEGED_BLOCKS if self.privileged else ()))
        self.action_space = spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
        self.observation_space = self.layout.space()
        self._changed = False

    def _bind(self) -> None:
        self.physics = HeartToolPhysics(self.model, self.data)
        # the one-row forms of the batched heart maths where they are exact on this machine (else batches of one)
        self._one_row = self.physics.one_row = self.signals.one_row = hm.one_row_forms_exact()

    @property
    def recording(self):
        return self.signals.recording

    def reference(self, t: float) -> tuple[float, np.ndarray]:
        """``(Delta, E)`` at time ``t``."""
        turned, reduced = hm.reference_stage(self.reference_schedule, t)
        return self.reference_values(bool(turned), bool(reduced))

    def reference_values(self, turned: bool, reduced: bool) -> tuple[float, np.ndarray]:
        """``(Delta, E)`` of a stage of the reference schedule (:func:`heart_math.reference_stage`); the same
        objects for the same stage and parameters (cached: the per-step query), so do not modify ``E``."""
        key = (turned, reduced, self.delta0, self.delta_after_fig4, self.rotation0)
        cache = self.__dict__.setdefault("_reference_cache", {})
        val = cache.get(key)
        if val is None:
            val = cache[key] = (self.delta_after_fig4 if reduced else self.delta0,
                                se3.rot_z(self.rotation0 + 90.0 * DEG if turned else self.rotation0))
        return val

    # ------------------------------------------------------------------ hooks
    def _reset_task(self, options: dict) -> None:
        if options:
            raise ValueError(f"reset options are not supported by this env, got {sorted(options)}")
        rng = self.np_random
        self.signals.reset(rng)
        mujoco.mj_resetData(self.model, self.data)
        q_h, p_h = self._heart_now = self.signals.pose(0.0)
        delta, e = self.reference(0.0)
        r_h = se3.quat_to_mat(q_h)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        frac = self.offset_fraction()
        self._episodes_started += 1
        r_off = se3.exp_so3(axis * rng.uniform(-1, 1) * self.initial_offset * frac)
        r_tool = r_h @ e @ r_off
        p_tool = p_h + r_h @ (delta * e[:, 2]) + rng.uniform(-1, 1, 3) * self.initial_offset_m * frac
        self.physics.place_tool(r_tool, p_tool)
        self.physics.set_heart(q_h, p_h)
        mujoco.mj_forward(self.model, self.data)
        self._reset_warnings()
        self._delta, self._e = delta, e
        self._e_quat = se3.mat_to_quat(e)
        self._changed = False

    def offset_fraction(self) -> float:
        """Fraction of ``initial_offset_m``/``initial_offset_deg`` the next reset draws from: 1 without a
        curriculum; with ``offset_curriculum_episodes = N`` it rises linearly from 1/N (this env instance's first
        episode) to 1 (its N-th and later ones)."""
        n = self.offset_curriculum_episodes
        return 1.0 if n <= 1 else min(1.0, (self._episodes_started + 1) / n)

    def _apply_action(self, a: np.ndarray) -> None:
        if self.action_mode == "acceleration":
            acc = a * self._acc_scale
        else:
            target = a * self._vel_scale
            if self.action_mode == "origin_twist":  # (omega, p_dot) -> the spatial twist (omega, p_dot - omega x p)
                target[3:] -= np.cross(target[:3], self.physics.tool_pose()[1])
            acc = self.twist_gain * (target - self.physics.tool_twist())
        self.physics.apply_spatial_acceleration(acc)

    def _after_physics(self) -> None:
        t = float(self.data.time)
        q_h, p_h = self._heart_now = self.signals.pose(t)
        self.physics.set_heart(q_h, p_h)
        self._ncon = self.physics.update_contacts()
        prev = (self._delta, self._e)
        self._delta, self._e = self.reference(t)
        self._changed = prev[0] != self._delta or (prev[1] is not self._e and not np.array_equal(prev[1], self._e))
        if self._changed:
            self._e_quat = se3.mat_to_quat(self._e)

    def _termination_reason(self, info: dict) -> str:
        if self._ncon > 0:
            return "collision"
        if info["position_error_mm"] * 1e-3 > self.runaway_distance:
            return "runaway"
        return ""

    def _reward_terms(self, info: dict, terminated: bool) -> dict[str, float]:
        # ending the episode early is charged as if the tool stayed at the runaway distance until the horizon, so
        # that crashing is never cheaper than tracking badly (a plain -J would reward early termination)
        t = float(self.data.time)
        remaining = float(hm.remaining_steps(self.horizon_s, t, self.control_dt)) if terminated else 0.0
        if self.termination_charge_steps:
            remaining = min(remaining, float(self.termination_charge_steps))
        terms = {k: float(v) for k, v in hm.reward_terms(self.reward_form, info["J_tran"], info["J_rot"], remaining,
                                                         self.j_runaway).items()}
        if self.shaping_scales is not None:
            # potential-based shaping (Ng, Harada & Russell 1999): gamma Phi(s') - Phi(s), Phi = 0 at a terminal state
            phi = 0.0 if terminated else self.potential(info)
            terms["shaping"] = self.shaping_gamma * phi - self._potential
            self._potential = phi
        return terms

    def potential(self, info: dict) -> float:
        """The shaping potential ``Phi = -(position error / s_mm + orientation error / s_deg)`` (``shaping_scales``)
        of a step's ``info`` (true errors, mm and deg)."""
        s_mm, s_deg = self.shaping_scales
        return -(info["position_error_mm"] / s_mm + info["orientation_error_deg"] / s_deg)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        if self.shaping_scales is not None:
            self._potential = self.potential(info)
        return obs, info

    @property
    def j_runaway(self) -> float:
        """J_tran of an error of ``runaway_distance`` (Eq. 12)."""
        return 0.5 * K_P * self.runaway_distance**2

    def _truncation_reason(self) -> str:
        end = self.signals.end_time
        if end is not None and self.data.time >= end - 1e-9:
            return "recording_end"
        return super()._truncation_reason()

    def _episode_succeeded(self, info: dict, reason: str) -> bool:
        return reason in ("horizon", "recording_end")

    def _unstable_info(self) -> dict:
        return {"phase_source": dict(self.signals.phase_source)}

    # ---------------------------------------------------------------- pieces
    def relative_pose(self, t: float) -> np.ndarray:
        """``H_r^h`` with the true heart pose."""
        q_h, p_h = self._heart_now if t == self.data.time else self.signals.pose(t)
        q_r, p_r = self.physics.tool_pose()
        h_h, h_r = se3.pose(se3.quat_to_mat(q_h), p_h), se3.pose(se3.quat_to_mat(q_r), p_r)
        return se3.pose_inv(h_h) @ h_r

    def _observation(self) -> np.ndarray:
        t = float(self.data.time)
        rng = self.np_random
        sig = self.signals
        if self.sensing_latency_s > 0:
            q_m, p_m = sig.pose(max(t - self.sensing_latency_s, -LEAD_IN_S))
        else:
            q_m, p_m = self._heart_now
        if self.pose_noise_pos_m > 0:
            p_m = p_m + rng.normal(0.0, self.pose_noise_pos_m, 3)
        if self.pose_noise_rot > 0:
            q_m = se3.quat_mul(se3.quat_from_rotvec(rng.normal(0.0, self.pose_noise_rot, 3)), q_m)
        q_r, p_r = self.physics.tool_pose()
        phi_d, phi_h = sig.phases(t)[2:]
        # relative errors of Eq. 12 from the measured heart pose (one-row forms of the vector env's batched
        # functions, bit for bit)
        if self._one_row:
            ql_m, ql_r = q_m.tolist(), q_r.tolist()
            r_rel, p_rel = hm.relative_pose_one(ql_m, p_m.tolist(), ql_r, p_r.tolist())
            pos_err = hm.position_error_one(r_rel, p_rel, self._delta)
            rot_err = hm.rotation_error_one(self._e_quat.tolist(), ql_m, ql_r)
        else:
            r_rel, p_rel = hm.relative_pose(q_m[None], p_m[None], q_r[None], p_r[None])
            pos_err = hm.position_error(r_rel, p_rel, self._delta)[0]
            rot_err = hm.rotation_error(self._e_quat[None], q_m[None], q_r[None])[0]
        parts = [p_m, se3.quat_canonical(q_m), p_r, se3.quat_canonical(q_r), self.physics.tool_twist(),
                 [self._delta], self._e_quat, [math.sin(2 * math.pi * phi_d), math.cos(2 * math.pi * phi_d)],
                 [math.sin(2 * math.pi * phi_h), math.cos(2 * math.pi * phi_h)], [sig.ecg_at(t)], pos_err, rot_err]
        if self.privileged:
            q_h, p_h = self._heart_now
            tw, tw_dot = sig.twist(t)
            parts += [p_h, se3.quat_canonical(q_h), tw, tw_dot]
        obs = np.concatenate(parts).astype(np.float32)
        if self._obs_keep is not None:
            obs = obs[self._obs_keep]
        np.clip(obs, self.layout.low, self.layout.high, out=obs)
        return obs

    def _info(self) -> dict:
        t = float(self.data.time)
        q_h, p_h = self._heart_now
        q_r, p_r = self.physics.tool_pose()
        if self._one_row:  # Eq. 12
            err = hm.pose_errors_one(q_h.tolist(), p_h.tolist(), q_r.tolist(), p_r.tolist(), self._delta, self._e,
                                     K_P, self._k_rot)
        else:
            err = {k: v[0] for k, v in hm.pose_errors(q_h[None], p_h[None], q_r[None], p_r[None], self._delta, self._e,
                                                      K_P, self._k_rot).items()}
        phi_d, phi_h, obs_d, obs_h = self.signals.phases(t)
        extra = {}
        rec = self.signals.recording
        if rec is not None and rec.deformation_rms is not None:
            k = min(int(np.searchsorted(rec.t - rec.t[0], t)), rec.t.size - 1)
            extra["deformation_rms_mm"] = float(rec.deformation_rms[k] * 1e3)
        return {**extra,
            "position_error_mm": float(err["position_error_mm"]),
            "orientation_error_deg": float(err["orientation_error_deg"]),
            "J": float(err["J_tran"] + err["J_rot"]), "J_tran": float(err["J_tran"]), "J_rot": float(err["J_rot"]),
            "delta_m": self._delta, "true_ventilator_phase": phi_d, "true_cardiac_phase": phi_h,
            "observed_ventilator_phase": obs_d, "observed_cardiac_phase": obs_h,
            "phase_source": dict(self.signals.phase_source), "time_s": t, "sim_unstable": False,
            "true_heart_pos": self._heart_now[1].copy(), "reference_changed": self._changed,
        }

    def _policy_params(self) -> dict:
        return {
            "acceleration_scale": self._acc_scale.tolist(),
            "velocity_scale": self._vel_scale.tolist(),
            "k_p": K_P, "k_rot": K_ROT,
            "respiration_period": self.respiration_period, "heart_period": self.heart_period,
        }

