"""The heart signals of one episode: what the heart does and what the monitors report.

The source of each signal is chosen once, at construction (and validated then, so that a bad file fails at
``make()`` time): the heart's motion comes from the SE(3) model (``heart_motion.py``, Eq. 7) driven by breath and
beat schedules (``timing.py``), or from a recording (``recordings.py``); the cardiac timing from a simulated ECG
or a supplied one (``ecg.py``); the phases the ventilator and the ECG monitor report, or, for a recording without
them, phases estimated causally from the motion. ``phase_source`` says which.
"""

from __future__ import annotations

import numpy as np

from surg_envs.geometry import se3
from surg_envs.physiology.ecg import DEFAULT_FS, MonitorPhase, detect_r_peaks, synthesize_ecg
from surg_envs.physiology.heart_motion import HeartMotionModel
from surg_envs.physiology.recordings import RecordingError, load_ecg, load_heart_recording, phases_from_motion
from surg_envs.physiology.timing import CycleSchedule, random_schedule

LEAD_IN_S = 3.0  # ECG before t = 0, so that the monitor has seen beats when the episode starts
FD_STEP = 1e-4  # s, central differences of the true heart motion (privileged twist and acceleration)


class HeartSignals:
    """Heart pose, phases and ECG of an episode; :meth:`reset` draws a new episode from ``rng``.

    Args:
        motion: the SE(3) motion model (used without a recording).
        horizon_s, control_dt: the episode's length and control period (s).
        respiration_period, heart_period (s), rate_drift_std, beat_jitter_std, beat_amplitude_std,
        premature_beat_prob (0 without arrhythmia): the schedules' statistics.
        ecg_noise_mv: noise of the simulated ECG.
        ecg, ecg_fs: a supplied ECG (``(samples, fs)`` or a file path); heart_recording: a recording.
    """

    def __init__(self, motion: HeartMotionModel, *, horizon_s: float, control_dt: float, respiration_period: float,
                 heart_period: float, rate_drift_std: float, beat_jitter_std: float, beat_amplitude_std: float,
                 premature_beat_prob: float, ecg_noise_mv: float, ecg=None, ecg_fs: float | None = None,
                 heart_recording=None):
        self.motion = motion
        self.horizon_s, self.control_dt = horizon_s, control_dt
        self.respiration_period, self.heart_period = respiration_period, heart_period
        self.rate_drift_std, self.beat_jitter_std = rate_drift_std, beat_jitter_std
        self.beat_amplitude_std, self.premature_beat_prob = beat_amplitude_std, premature_beat_prob
        self.ecg_noise_mv = ecg_noise_mv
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
        self._cache = None

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the breath and beat schedules, synthesise (or take) the ECG and run the monitor over it."""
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
                                         self.beat_jitter_std, self.beat_amplitude_std, self.premature_beat_prob)
            self.ecg_t, self.ecg = synthesize_ecg(self.beats, -LEAD_IN_S, t_end + 1.0, DEFAULT_FS, rng,
                                                  self.ecg_noise_mv)
            peaks, det = detect_r_peaks(self.ecg, DEFAULT_FS)
            self.monitor = MonitorPhase(self.ecg_t[peaks], self.ecg_t[det], self.heart_period)
            cardiac_source = "ecg_simulated"
        self.phase_source = {"ventilator": "simulated", "cardiac": cardiac_source, "motion": "synthetic"}
        self._motion_phases = None
        rec = self.recording
        if rec is not None:
            self.phase_source["motion"] = "recording"
            times = np.arange(0.0, min(self.horizon_s, rec.duration) + self.control_dt, self.control_dt)
            if rec.ventilator_phase is None or self.user_ecg is None:
                self._motion_phases = (times, *phases_from_motion(rec, times))
            self.phase_source["ventilator"] = "recording" if rec.ventilator_phase is not None else \
                "estimated_from_motion"
            if self.user_ecg is None:
                self.phase_source["cardiac"] = "estimated_from_motion"
        self._cache = None

    @property
    def end_time(self) -> float | None:
        """Where the motion ends (a recording's duration), or None for the model."""
        return None if self.recording is None else self.recording.duration

    def true_phases(self, t: float) -> tuple[float, float]:
        return float(self.breaths.phase(t)), float(self.beats.phase(t))

    def observed_phases(self, t: float) -> tuple[float, float]:
        """What the ventilator and the monitor report at time ``t``."""
        rec = self.recording
        if self._motion_phases is not None:
            k = int(min(round(t / self.control_dt), self._motion_phases[0].size - 1))
            phi_d_est, phi_h_est = self._motion_phases[1][k], self._motion_phases[2][k]
        if rec is not None and rec.ventilator_phase is not None:
            phi_d = rec.ventilator_phase_at(t)
        elif rec is not None:
            phi_d = phi_d_est
        else:
            phi_d = float(self.breaths.phase(t))
        phi_h = phi_h_est if self.phase_source["cardiac"] == "estimated_from_motion" else self.monitor.phase(t)
        return phi_d, phi_h

    def phases(self, t: float) -> tuple[float, float, float, float]:
        """``(true phi_d, true phi_h, observed phi_d, observed phi_h)`` at ``t``, computed once per time."""
        cache = self._cache
        if cache is None or cache[0] != t:
            cache = self._cache = (t, *self.true_phases(t), *self.observed_phases(t))
        return cache[1:]

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """True ``(quat, pos)`` of the area of interest at time ``t``."""
        if self.recording is not None:
            return self.recording.pose_at(t)
        return self.motion.pose(self.breaths.phase(t), self.beats.phase(t), self.beats.amplitude(t))

    def twist(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """True twist ``T_h^{0,0}`` and its time derivative, by central differences of the true pose."""
        h = FD_STEP
        (qm, pm), (q0, p0), (qp, pp) = self.pose(t - h), self.pose(t), self.pose(t + h)
        qm = qm if qm @ q0 >= 0 else -qm
        qp = qp if qp @ q0 >= 0 else -qp
        q_dot, q_ddot = (qp - qm) / (2 * h), (qp - 2 * q0 + qm) / (h * h)
        p_dot, p_ddot = (pp - pm) / (2 * h), (pp - 2 * p0 + pm) / (h * h)
        w = se3.quat_angular_velocity(q0, q_dot)
        w_dot = se3.quat_angular_acceleration(q0, q_ddot)
        return se3.twist_from_motion(p0, p_dot, w), se3.twist_dot_from_motion(p0, p_dot, p_ddot, w, w_dot)

    def ecg_at(self, t: float) -> float:
        """The latest ECG sample at ``t`` (mV)."""
        return self.ecg[min(int(np.searchsorted(self.ecg_t, t, side="right")) - 1, self.ecg.size - 1)]
