"""SurgEnvs/BeatingHeart-v0: hold a tool at a fixed pose relative to a beating, breathing heart surface."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from gymnasium import spaces

from surg_envs.geometry import se3
from surg_envs.tasks.heart_pose_cost import error_terms
from surg_envs.envs.mujoco_env import MujocoTaskEnv
from surg_envs.physiology.ecg import DEFAULT_FS, MonitorPhase, detect_r_peaks, synthesize_ecg
from surg_envs.physiology.heart_motion import HeartMotionModel, PeriodicComponent, respiratory_default
from surg_envs.physiology.recordings import (
    RecordingError,
    load_ecg,
    load_heart_recording,
    phases_from_motion,
)
from surg_envs.physiology.timing import CycleSchedule, random_schedule
from surg_envs.tasks.reward_terms import RewardTerms
from surg_envs.validation import check_choice, check_number, check_positive

DEG = math.pi / 180.0
LEAD_IN_S = 3.0  # ECG before t = 0, so that the monitor has seen beats when the episode starts
ACTION_MODES = ("acceleration", "twist")
REFERENCE_SCHEDULES = ("constant", "fig4")
DEFAULT_REWARD_WEIGHTS = {"position": -1.0, "orientation": -1.0, "termination": -1.0}
# J of Eq. 12: k_p in 1/m^2 so that J_tran = 0.5 (error / 1 mm)^2; k_x = k_y = k_z in 1/rad^2 so that a 1 deg
# rotation error costs 0.5 as well (J_rot = k (3 - trace(E^T R)) ~ k theta^2)
K_P = 1e6
K_ROT = 0.5 / DEG**2
OBS_LAYOUT = {
    "heart_pos": slice(0, 3), "heart_quat": slice(3, 7), "tool_pos": slice(7, 10), "tool_quat": slice(10, 14),
    "tool_twist": slice(14, 20), "delta": slice(20, 21), "E_quat": slice(21, 25), "ventilator_phase": slice(25, 27),
    "cardiac_phase": slice(27, 29), "ecg": slice(29, 30),
    "relative_position_error": slice(30, 33), "relative_rotation_error": slice(33, 36),
}
N_OBS = 36
PRIVILEGED_LAYOUT = {"true_heart_pos": slice(36, 39), "true_heart_quat": slice(39, 43),
                     "true_heart_twist": slice(43, 49), "true_heart_twist_dot": slice(49, 55)}
FD_STEP = 1e-4  # s, central differences of the true heart motion (privileged twist and acceleration)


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
    ``max_linear_velocity``, tracked by an acceleration loop of gain ``twist_gain`` (1/s). NaN/inf raise
    ``ValueError``; out-of-range actions are clipped and counted in ``info["n_clipped_actions"]``.

    ## Observation space
    ``Box(float32)`` of 36 elements (55 with ``privileged=True``); slices in ``OBS_LAYOUT``:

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
    | 36-54 | privileged only | | true heart position, quaternion, twist ``T_h^{0,0}`` and its derivative |

    The two relative-error features are computed from the measured (noisy, delayed) heart pose, i.e. from the
    observation itself; they spare learned policies from differencing nearly equal absolute coordinates.

    ## Rewards
    ``reward = -J`` of Eq. 12 as named terms ``position`` (``J_tran = 1/2 k_p |p - Delta r_z|^2``, ``k_p`` = 1e6
    1/m^2, i.e. 0.5 per mm^2) and ``orientation`` (``J_rot = sum_i k (1 - e_i . r_i)``, ``k = 0.5/deg^2`` per axis,
    about 0.5 per deg^2), each with weight -1 (``reward_weights``); computed from the true heart pose. A third
    term, ``termination`` (weight -1), is zero except on a terminating step, where it is the J of an error of
    ``runaway_distance`` times the control steps left to the horizon: ending early costs as much as staying at
    the runaway distance, so that a crash never pays (with -J alone it would).
    ``info`` reports ``position_error_mm``, ``orientation_error_deg``, ``J``, ``reward_terms``, ``reward_weights``,
    ``phase_source``, ``reference_changed`` and the true phases.

    ## Starting state
    Phases random (through ``np_random``); the tool starts near the goal pose, offset by up to
    ``initial_offset_m`` per axis and ``initial_offset_deg`` about a random axis, at rest.

    ## Episode end
    Truncation at ``horizon_s`` (default 20 s; reason ``"horizon"``), at the end of a recording
    (``"recording_end"``), or when the simulation goes unstable (``"sim_unstable"``). Termination when the tool
    touches the heart (MuJoCo contact, ``"collision"``) or its position error exceeds ``runaway_distance``
    (``"runaway"``).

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
    ``initial_offset_deg`` (8), ``reward_weights``, ``privileged``, render options.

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
        delta: float = 0.02,
        desired_rotation_deg: float = 0.0,
        reference_schedule: str = "constant",
        delta_after_fig4: float = 0.01,
        runaway_distance: float = 0.05,
        initial_offset_m: float = 0.004,
        initial_offset_deg: float = 8.0,
        reward_weights: dict[str, float] | None = None,
        privileged: bool = False,
        width: int = 640,
        height: int = 480,
        camera: str = "overview",
    ):
        super().__init__("beating_heart.xml", control_freq, physics_dt, render_mode, width, height, camera)
        self.horizon_s = check_number("horizon_s", horizon_s, self.control_dt, 1e5)
        self.action_mode = check_choice("action_mode", action_mode, ACTION_MODES)
        self._acc_scale = np.array([check_positive("max_angular_acceleration", max_angular_acceleration)] * 3
                                   + [check_positive("max_linear_acceleration", max_linear_acceleration)] * 3)
        self._vel_scale = np.array([check_positive("max_angular_velocity", max_angular_velocity)] * 3
                                   + [check_positive("max_linear_velocity", max_linear_velocity)] * 3)
        self.twist_gain = check_number("twist_gain", twist_gain, 0.1, 0.5 / self.control_dt)
        self.respiration_period = check_number("respiration_period", respiration_period, 1.0, 20.0)
        self.heart_period = check_number("heart_period", heart_period, 0.3, 3.0)
        self.rate_drift_std = check_number("rate_drift_std", rate_drift_std, 0.0, 0.3)
        self.beat_jitter_std = check_number("beat_jitter_std", beat_jitter_std, 0.0, 0.3)
        self.beat_amplitude_std = check_number("beat_amplitude_std", beat_amplitude_std, 0.0, 0.5)
        self.arrhythmia = bool(arrhythmia)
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
        self.runaway_distance = check_positive("runaway_distance", runaway_distance)
        self.initial_offset_m = check_number("initial_offset_m", initial_offset_m, 0.0, 0.02)
        self.initial_offset = check_number("initial_offset_deg", initial_offset_deg, 0.0, 45.0) * DEG
        self.rewards = RewardTerms(DEFAULT_REWARD_WEIGHTS, reward_weights)
        self.privileged = bool(privileged)
        self._k_rot = np.full(3, K_ROT)

        # supplied signals: validated now, so that a bad file fails at make() time
        self.recording = None
        if heart_recording is not None:
            try:
                self.recording = load_heart_recording(heart_recording)
            except RecordingError as e:
                raise ValueError(f"heart_recording: {e}") from None
        self.user_ecg = None
        ecg_source = ecg
        if ecg_source is None and self.recording is not None and self.recording.ecg is not None:
            ecg_source = (self.recording.ecg, self.recording.ecg_fs)
        if ecg_source is not None:
            try:
                samples, fs = load_ecg(ecg_source, ecg_fs)
            except RecordingError as e:
                raise ValueError(f"ecg: {e}") from None
            need = LEAD_IN_S + self.horizon_s + 1.0
            if samples.size / fs < need:
                raise ValueError(f"ecg: too short ({samples.size / fs:.1f} s); needs {need:.1f} s: {LEAD_IN_S:g} s "
                                 f"lead-in + horizon_s + 1 s")
            peaks, det = detect_r_peaks(samples, fs)
            if peaks.size < 3:
                raise ValueError(f"ecg: no detectable R peaks ({peaks.size} found; need at least 3)")
            self.user_ecg = (samples, fs, peaks, det)

        self._bind()
        n_obs = N_OBS + (19 if self.privileged else 0)
        self.action_space = spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
        self._obs_bound = self._observation_bound(n_obs)
        self.observation_space = spaces.Box(-self._obs_bound, self._obs_bound, dtype=np.float32)
        self._phase_cache = None
        self._obs = np.zeros(n_obs, dtype=np.float32)

    # ------------------------------------------------------------------ setup
    def _bind(self) -> None:
        m = self.model
        self._tool_bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tool")
        self._tool_mass = float(m.body_mass[self._tool_bid])
        self._tool_inertia = m.body_inertia[self._tool_bid].copy()
        self._mocap = int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "heart")])

    @staticmethod
    def _observation_bound(n: int) -> np.ndarray:
        b = np.full(n, 1.0, dtype=np.float32)
        b[0:3] = b[7:10] = 2.0  # m
        b[14:17] = 50.0  # rad/s
        b[17:20] = 10.0  # m/s
        b[20] = 0.1
        b[29] = 20.0  # mV
        b[30:33] = 1.0  # m
        b[33:36] = np.pi
        if n > N_OBS:
            b[36:39] = 2.0
            b[43:49] = 50.0
            b[49:55] = 1e4
        return b

    # --------------------------------------------------------------- signals
    def _make_signals(self) -> None:
        rng = self.np_random
        t_end = self.horizon_s + 2.0
        self.breaths = random_schedule(rng, self.respiration_period, -LEAD_IN_S, t_end, self.rate_drift_std * 0.3,
                                       0.0)
        if self.user_ecg is not None:
            samples, fs, peaks, det = self.user_ecg
            times = np.arange(samples.size) / fs - LEAD_IN_S
            self.beats = CycleSchedule(times[peaks])
            self.ecg_t, self.ecg = times, samples
            self.monitor = MonitorPhase(times[peaks], times[det], self.heart_period)
            cardiac_source = "ecg_supplied"
        else:
            self.beats = random_schedule(rng, self.heart_period, -LEAD_IN_S, t_end, self.rate_drift_std,
                                         self.beat_jitter_std, self.beat_amplitude_std,
                                         self.premature_beat_prob if self.arrhythmia else 0.0)
            self.ecg_t, self.ecg = synthesize_ecg(self.beats, -LEAD_IN_S, t_end + 1.0, DEFAULT_FS, rng,
                                                  self.ecg_noise_mv)
            peaks, det = detect_r_peaks(self.ecg, DEFAULT_FS)
            self.monitor = MonitorPhase(self.ecg_t[peaks], self.ecg_t[det], self.heart_period)
            cardiac_source = "ecg_simulated"
        self.phase_source = {"ventilator": "simulated", "cardiac": cardiac_source, "motion": "synthetic"}
        self._motion_phases = None
        if self.recording is not None:
            self.phase_source["motion"] = "recording"
            times = np.arange(0.0, min(self.horizon_s, self.recording.duration) + self.control_dt, self.control_dt)
            need_est = self.recording.ventilator_phase is None or self.user_ecg is None
            if need_est:
                self._motion_phases = (times, *phases_from_motion(self.recording, times))
            if self.recording.ventilator_phase is not None:
                self.phase_source["ventilator"] = "recording"
            else:
                self.phase_source["ventilator"] = "estimated_from_motion"
            if self.user_ecg is None:
                self.phase_source["cardiac"] = "estimated_from_motion"

    def true_phases(self, t: float) -> tuple[float, float]:
        return float(self.breaths.phase(t)), float(self.beats.phase(t))

    def _phases_now(self, t: float) -> tuple[float, float, float, float]:
        """``(true phi_d, true phi_h, observed phi_d, observed phi_h)`` at ``t``, computed once per step."""
        cache = self._phase_cache
        if cache is None or cache[0] != t:
            cache = self._phase_cache = (t, *self.true_phases(t), *self.observed_phases(t))
        return cache[1:]

    def heart_pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """True ``(quat, pos)`` of the area of interest at time ``t``."""
        if self.recording is not None:
            return self.recording.pose_at(t)
        return self.motion.pose(self.breaths.phase(t), self.beats.phase(t), self.beats.amplitude(t))

    def heart_twist(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """True twist ``T_h^{0,0}`` and its time derivative, by central differences of the true pose."""
        h = FD_STEP
        (qm, pm), (q0, p0), (qp, pp) = self.heart_pose(t - h), self.heart_pose(t), self.heart_pose(t + h)
        qm = qm if qm @ q0 >= 0 else -qm
        qp = qp if qp @ q0 >= 0 else -qp
        q_dot, q_ddot = (qp - qm) / (2 * h), (qp - 2 * q0 + qm) / (h * h)
        p_dot, p_ddot = (pp - pm) / (2 * h), (pp - 2 * p0 + pm) / (h * h)
        w = se3.quat_angular_velocity(q0, q_dot)
        w_dot = se3.quat_angular_acceleration(q0, q_ddot)
        return se3.twist_from_motion(p0, p_dot, w), se3.twist_dot_from_motion(p0, p_dot, p_ddot, w, w_dot)

    def observed_phases(self, t: float) -> tuple[float, float]:
        """What the ventilator and the monitor report at time ``t``."""
        if self._motion_phases is not None:
            k = int(min(round(t / self.control_dt), self._motion_phases[0].size - 1))
            phi_d_est, phi_h_est = self._motion_phases[1][k], self._motion_phases[2][k]
        if self.recording is not None and self.recording.ventilator_phase is not None:
            phi_d = self.recording.ventilator_phase_at(t)
        elif self.recording is not None:
            phi_d = phi_d_est
        else:
            phi_d = float(self.breaths.phase(t))
        phi_h = phi_h_est if self.phase_source["cardiac"] == "estimated_from_motion" else self.monitor.phase(t)
        return phi_d, phi_h

    def reference(self, t: float) -> tuple[float, np.ndarray]:
        """``(Delta, E)`` at time ``t``."""
        delta, angle = self.delta0, self.rotation0
        if self.reference_schedule == "fig4":
            if t >= 7.0 - 1e-9:
                angle += 90.0 * DEG
            if t >= 14.0 - 1e-9:
                delta = self.delta_after_fig4
        return delta, se3.rot_z(angle)

    # ------------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset options are not supported by this env, got {sorted(options)}")
        rng = self.np_random
        self._make_signals()
        self._phase_cache = None
        mujoco.mj_resetData(self.model, self.data)
        q_h, p_h = self._heart_now = self.heart_pose(0.0)
        delta, e = self.reference(0.0)
        r_h = se3.quat_to_mat(q_h)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        r_off = se3.exp_so3(axis * rng.uniform(-1, 1) * self.initial_offset)
        r_tool = r_h @ e @ r_off
        p_tool = p_h + r_h @ (delta * e[:, 2]) + rng.uniform(-1, 1, 3) * self.initial_offset_m
        d = self.data
        d.qpos[:3] = p_tool
        d.qpos[3:7] = se3.mat_to_quat(r_tool)
        d.mocap_pos[self._mocap] = p_h
        d.mocap_quat[self._mocap] = q_h
        mujoco.mj_forward(self.model, d)
        self._reset_warnings()
        self._n_clipped = 0
        self._delta, self._e = delta, e
        self._e_quat = se3.mat_to_quat(e)
        obs = self._observation()
        info = self._info(0.0)
        info.update(reward_terms=self.rewards.zero_terms(), reward_weights=dict(self.rewards.weights))
        return obs, info

    def step(self, action):
        clipped = self._clip_action(action)
        if self.action_mode == "acceleration":
            acc = clipped * self._acc_scale
        else:
            acc = self.twist_gain * (clipped * self._vel_scale - self.tool_twist())
        self._apply_spatial_acceleration(acc)
        if not self._step_physics():
            return self._unstable_step()
        t = float(self.data.time)
        q_h, p_h = self._heart_now = self.heart_pose(t)
        d = self.data
        d.mocap_pos[self._mocap] = p_h
        d.mocap_quat[self._mocap] = q_h
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        prev = (self._delta, self._e)
        self._delta, self._e = self.reference(t)
        changed = prev[0] != self._delta or not np.array_equal(prev[1], self._e)
        if changed:
            self._e_quat = se3.mat_to_quat(self._e)
        obs = self._observation()
        info = self._info(t)
        reason = ""
        if d.ncon > 0:
            reason = "collision"
        elif info["position_error_mm"] * 1e-3 > self.runaway_distance:
            reason = "runaway"
        terminated = bool(reason)
        # ending the episode early is charged as if the tool stayed at the runaway distance until the horizon, so
        # that crashing is never cheaper than tracking badly (a plain -J would reward early termination)
        remaining = max(0.0, round((self.horizon_s - t) / self.control_dt)) if terminated else 0.0
        terms = {"position": info["J_tran"], "orientation": info["J_rot"],
                 "termination": remaining * 0.5 * K_P * self.runaway_distance**2}
        reward = self.rewards.combine(terms)
        truncated = False
        if not terminated:
            if self.recording is not None and t >= self.recording.duration - 1e-9:
                truncated, reason = True, "recording_end"
            elif t >= self.horizon_s - 1e-9:
                truncated, reason = True, "horizon"
        info.update(reward_terms=terms, reward_weights=dict(self.rewards.weights), termination_reason=reason,
                    reference_changed=changed)
        self._last_info = info
        return obs, reward, terminated, truncated, info

    # ---------------------------------------------------------------- pieces
    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos[3:7].copy(), self.data.qpos[:3].copy()

    def tool_twist(self) -> np.ndarray:
        """``T_r^{0,0} = (omega, p_dot - omega x p)`` in the world frame."""
        d = self.data
        r = se3.quat_to_mat(d.qpos[3:7])
        w = r @ d.qvel[3:6]
        return se3.twist_from_motion(d.qpos[:3], d.qvel[:3], w)

    def _apply_spatial_acceleration(self, acc: np.ndarray) -> None:
        """Generalised force of the free joint giving spatial acceleration ``acc = (alpha, a)``:
        ``p_ddot = a + alpha x p + omega x p_dot``, ``omega_dot = alpha``; Newton-Euler about the centre of mass
        (at the body origin): ``f = m p_ddot``, ``tau = I R^T alpha + w_b x I w_b``."""
        d = self.data
        p, p_dot = d.qpos[:3], d.qvel[:3]
        r = se3.quat_to_mat(d.qpos[3:7])
        w_b = d.qvel[3:6]
        w = r @ w_b
        alpha, a = acc[:3], acc[3:]
        p_ddot = a + se3.cross(alpha, p) + se3.cross(w, p_dot)
        d.qfrc_applied[:3] = self._tool_mass * p_ddot
        inertia = self._tool_inertia
        d.qfrc_applied[3:6] = inertia * (r.T @ alpha) + se3.cross(w_b, inertia * w_b)

    def relative_pose(self, t: float) -> np.ndarray:
        """``H_r^h`` with the true heart pose."""
        q_h, p_h = self._heart_now if t == self.data.time else self.heart_pose(t)
        q_r, p_r = self.tool_pose()
        h_h, h_r = se3.pose(se3.quat_to_mat(q_h), p_h), se3.pose(se3.quat_to_mat(q_r), p_r)
        return se3.pose_inv(h_h) @ h_r

    def _observation(self) -> np.ndarray:
        t = float(self.data.time)
        rng = self.np_random
        if self.sensing_latency_s > 0:
            q_m, p_m = self.heart_pose(max(t - self.sensing_latency_s, -LEAD_IN_S))
        else:
            q_m, p_m = self._heart_now
        if self.pose_noise_pos_m > 0:
            p_m = p_m + rng.normal(0.0, self.pose_noise_pos_m, 3)
        if self.pose_noise_rot > 0:
            q_m = se3.quat_mul(se3.quat_from_rotvec(rng.normal(0.0, self.pose_noise_rot, 3)), q_m)
        q_r, p_r = self.tool_pose()
        phi_d, phi_h = self._phases_now(t)[2:]
        ecg = self.ecg[min(int(np.searchsorted(self.ecg_t, t, side="right")) - 1, self.ecg.size - 1)]
        # relative errors of Eq. 12 from the measured heart pose
        r_m = se3.quat_to_mat(q_m)
        r_rel = r_m.T @ se3.quat_to_mat(q_r)
        p_rel = r_m.T @ (p_r - p_m)
        pos_err = p_rel - self._delta * r_rel[:, 2]
        rot_err = se3.rotvec_from_quat(se3.mat_to_quat(self._e.T @ r_rel))
        parts = [p_m, se3.quat_canonical(q_m), p_r, se3.quat_canonical(q_r), self.tool_twist(), [self._delta],
                 self._e_quat, [math.sin(2 * math.pi * phi_d), math.cos(2 * math.pi * phi_d)],
                 [math.sin(2 * math.pi * phi_h), math.cos(2 * math.pi * phi_h)], [ecg], pos_err, rot_err]
        if self.privileged:
            q_h, p_h = self._heart_now
            tw, tw_dot = self.heart_twist(t)
            parts += [p_h, se3.quat_canonical(q_h), tw, tw_dot]
        obs = np.concatenate(parts).astype(np.float32)
        np.clip(obs, -self._obs_bound, self._obs_bound, out=obs)
        self._obs = obs
        return obs

    def _info(self, t: float) -> dict:
        h_rel = self.relative_pose(t)
        j_tran, j_rot = error_terms(h_rel, self._delta, self._e, K_P, self._k_rot)  # Eq. 12
        err = h_rel[:3, 3] - self._delta * h_rel[:3, 2]
        cos_angle = (np.trace(self._e.T @ h_rel[:3, :3]) - 1.0) / 2.0
        phi_d, phi_h, obs_d, obs_h = self._phases_now(t)
        return {
            "position_error_mm": float(np.linalg.norm(err) * 1e3),
            "orientation_error_deg": float(math.degrees(math.acos(min(1.0, max(-1.0, cos_angle))))),
            "J": j_tran + j_rot, "J_tran": j_tran, "J_rot": j_rot,
            "delta_m": self._delta, "true_ventilator_phase": phi_d, "true_cardiac_phase": phi_h,
            "observed_ventilator_phase": obs_d, "observed_cardiac_phase": obs_h,
            "phase_source": dict(self.phase_source), "time_s": t, "sim_unstable": False,
            "true_heart_pos": (self._heart_now[1] if t == self.data.time else self.heart_pose(t)[1]).copy(),
            "termination_reason": "", "n_clipped_actions": self._n_clipped, "reference_changed": False,
        }

    def _unstable_step(self):
        info = dict(getattr(self, "_last_info", {}) or self._info(0.0))
        info.update(sim_unstable=True, termination_reason="sim_unstable",
                    reward_terms=self.rewards.zero_terms(), reward_weights=dict(self.rewards.weights),
                    n_clipped_actions=self._n_clipped, phase_source=dict(self.phase_source))
        return self._obs.copy(), 0.0, False, True, info

    def policy_params(self) -> dict:
        return {
            "control_dt": self.control_dt,
            "obs_layout": self._layout_ranges(OBS_LAYOUT, PRIVILEGED_LAYOUT if self.privileged else {}),
            "action_mode": self.action_mode,
            "acceleration_scale": self._acc_scale.tolist(),
            "velocity_scale": self._vel_scale.tolist(),
            "k_p": K_P, "k_rot": K_ROT,
            "respiration_period": self.respiration_period, "heart_period": self.heart_period,
        }
