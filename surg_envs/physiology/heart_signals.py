"""The heart signals of one episode: what the heart does and what the monitors report.

The source of each signal is chosen once, at construction (and validated then, so that a bad file fails at
``make()`` time): the heart's motion comes from the SE(3) model (``heart_motion.py``, Eq. 7) driven by breath and
beat schedules (``timing.py``), or from a recording (``recordings.py``); the cardiac timing from a simulated ECG
or a supplied one (``ecg.py``); the phases the ventilator and the ECG monitor report, or, for a recording without
them, phases estimated causally from the motion. ``phase_source`` says which.

Two pipelines for a supplied ECG (``ecg_detector``):

* ``"threshold"`` (v0): the running-range detector of ``ecg.py``; every detection is a full-amplitude beat.
* ``"pan_tompkins"`` (v1): the Pan-Tompkins detector (``pan_tompkins.py``: band-pass, derivative, squaring,
  integration, adaptive thresholds, refractory period, search-back, either polarity). Mechanical beats follow
  the detections within physiological RR limits (``apply_rr_limits``: a detection < 0.25 s after the previous
  is dropped; an interval > 3 s, a run of missed beats, is filled with beats at the median RR); a premature beat
  (``classify_premature``: RR < 0.8 x the median of the preceding ones) contracts with
  ``premature_beat_amplitude`` (default 0.6, as the simulated premature beats) of the normal amplitude. The
  monitor sees the detections with the detector's causal latency (``detector_latency_s``, ~0.2 s), so its phase
  holds at the end of each cycle until the detection arrives. ``arrhythmia=True`` is refused with an ECG
  (the rhythm is the ECG's).

Phases from motion (``motion_phases``): ``"peaks"`` (v0, ``recordings.phases_from_motion``), ``"cycles"`` (v1,
``motion_phases.py``: counts cycles right and switches the respiratory phase off without breathing) or
``"harmonic"`` (v3, ``harmonic_phases.py``: the phase of each band's fundamental by causal sliding-window
harmonic regression, ~0.01 cycle rms instead of ~0.035 on in vivo-like tracks, breathing found after ~1.5
breaths instead of ~3).
With a recording the true phases are not known: ``recording_true_phases="unknown"`` (v1) reports NaN, and
``phase_source["true_phases"]`` says so; ``"synthetic"`` (v0) reports the unrelated synthetic schedules.
"""

from __future__ import annotations

import numpy as np

from surg_envs.geometry import se3
from surg_envs.physiology.ecg import DEFAULT_FS, MonitorPhase, SimulatedEcg, SimulatedMonitor, detect_r_peaks
from surg_envs.physiology.heart_motion import HeartMotionModel
from surg_envs.physiology.harmonic_phases import estimate_harmonic_phases
from surg_envs.physiology.motion_phases import estimate_motion_phases
from surg_envs.physiology.pan_tompkins import apply_rr_limits, classify_premature, pan_tompkins
from surg_envs.physiology.recordings import (RecordingError, check_ecg_amplitude, load_ecg, load_heart_recording,
                                             phases_from_motion)
from surg_envs.physiology.timing import CycleSchedule, random_schedule

LEAD_IN_S = 3.0  # ECG before t = 0, so that the monitor has seen beats when the episode starts
ECG_DETECTORS = ("threshold", "pan_tompkins")
MOTION_PHASES = ("peaks", "cycles", "harmonic")
TRUE_PHASES = ("synthetic", "unknown")
RR_LIMITS_S = (0.25, 3.0)  # physiological RR limits for mechanical beats (240 and 20 bpm)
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
        recording_options: keyword arguments of ``load_heart_recording`` (replay, end mode, target frame).
        ecg_detector, premature_beat_amplitude, arrhythmia, motion_phases, recording_true_phases: see the module
        docstring.
    """

    def __init__(self, motion: HeartMotionModel, *, horizon_s: float, control_dt: float, respiration_period: float,
                 heart_period: float, rate_drift_std: float, beat_jitter_std: float, beat_amplitude_std: float,
                 premature_beat_prob: float, ecg_noise_mv: float, ecg=None, ecg_fs: float | None = None,
                 heart_recording=None, recording_options: dict | None = None, ecg_detector: str = "threshold",
                 premature_beat_amplitude: float = 1.0, arrhythmia: bool = False, motion_phases: str = "peaks",
                 recording_true_phases: str = "synthetic"):
        self.motion = motion
        self.horizon_s, self.control_dt = horizon_s, control_dt
        self.respiration_period, self.heart_period = respiration_period, heart_period
        self.rate_drift_std, self.beat_jitter_std = rate_drift_std, beat_jitter_std
        self.beat_amplitude_std, self.premature_beat_prob = beat_amplitude_std, premature_beat_prob
        self.ecg_noise_mv = ecg_noise_mv
        self.ecg_detector, self.motion_phases = ecg_detector, motion_phases
        self.premature_beat_amplitude = premature_beat_amplitude
        self.recording_true_phases = recording_true_phases
        self.recording = None
        if heart_recording is not None:
            try:
                self.recording = load_heart_recording(heart_recording, min_duration_s=2.0 * heart_period,
                                                      **(recording_options or {}))
            except RecordingError as e:
                raise ValueError(f"heart_recording: {e}") from None
        self.user_ecg = None
        ecg_source = ecg
        if ecg_source is None and self.recording is not None and self.recording.ecg is not None:
            ecg_source = (self.recording.ecg, self.recording.ecg_fs)
        if ecg_source is not None:
            where = f"ECG file {ecg_source}" if isinstance(ecg_source, (str, bytes)) or hasattr(
                ecg_source, "__fspath__") else "ECG"
            if arrhythmia and ecg_detector == "pan_tompkins":
                raise ValueError("arrhythmia=True cannot apply to a supplied ECG: its rhythm, premature beats "
                                 "included, comes from the ECG")
            try:
                samples, fs = load_ecg(ecg_source, ecg_fs)
            except RecordingError as e:
                raise ValueError(f"ecg: {e}") from None
            need = LEAD_IN_S + self.horizon_s + 1.0
            if samples.size / fs < need:
                raise ValueError(f"ecg: {where}: too short ({samples.size / fs:.1f} s); needs {need:.1f} s: "
                                 f"{LEAD_IN_S:g} s lead-in + horizon_s + 1 s")
            try:
                check_ecg_amplitude(samples, where)
            except RecordingError as e:
                raise ValueError(f"ecg: {e}") from None
            try:
                pt = pan_tompkins(samples, fs)
            except ValueError as e:
                if ecg_detector == "pan_tompkins":
                    raise ValueError(f"ecg: {where}: {e}") from None
                pt = None
            if ecg_detector == "pan_tompkins":
                self.user_ecg = self._pan_tompkins_beats(samples, fs, pt)
            else:
                if pt is not None and np.mean(pt.polarity) < 0:
                    raise ValueError(f"ecg: {where}: the lead is inverted (R waves negative); the threshold "
                                     f"detector needs upright R waves: negate it or use ecg_detector='pan_tompkins'")
                peaks, det = detect_r_peaks(samples, fs)
                if peaks.size < 3:
                    raise ValueError(f"ecg: no detectable R peaks ({peaks.size} found; need at least 3)")
                times = np.arange(samples.size) / fs - LEAD_IN_S
                self.user_ecg = (samples, fs, times[peaks], times[det], np.ones(peaks.size))
        self._cache = None
        self.simulated_ecg = None

    def _pan_tompkins_beats(self, samples, fs, pt):
        """Mechanical beats and monitor detections from the Pan-Tompkins R peaks (module docstring)."""
        r = pt.r_peaks / fs - LEAD_IN_S
        kept, gap = apply_rr_limits(r, *RR_LIMITS_S)
        if kept.size < 3:
            raise ValueError(f"ecg: no detectable beats ({kept.size} within the RR limits; need at least 3)")
        amp = np.where(classify_premature(kept), self.premature_beat_amplitude, 1.0)
        rr_med = float(np.median(np.diff(kept)))
        starts, amps = [kept[0]], [amp[0]]
        for k in range(1, kept.size):
            if gap[k]:  # missed beats: fill the interval at the median RR
                m = max(1, int(round((kept[k] - kept[k - 1]) / rr_med)))
                for j in range(1, m):
                    starts.append(kept[k - 1] + j * (kept[k] - kept[k - 1]) / m)
                    amps.append(1.0)
            starts.append(kept[k])
            amps.append(amp[k])
        self.filled_beats = len(starts) - kept.size
        return samples, fs, np.array(starts), kept + pt.latency_s, np.array(amps), kept

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the breath and beat schedules, synthesise (or take) the ECG and run the monitor over it."""
        t_end = self.horizon_s + 2.0
        self.breaths = random_schedule(rng, self.respiration_period, -LEAD_IN_S, t_end, self.rate_drift_std * 0.3,
                                       0.0)
        if self.user_ecg is not None:
            samples, fs, starts, det, amps = self.user_ecg[:5]
            seen = self.user_ecg[5] if len(self.user_ecg) > 5 else starts  # the monitor's R peaks
            times = np.arange(samples.size) / fs - LEAD_IN_S
            if len(self.user_ecg) > 5:
                self.beats = CycleSchedule(starts, amps)
            else:
                self.beats = CycleSchedule(starts)
            self.ecg_t, self._ecg = times, samples
            self.simulated_ecg = None
            self.monitor = MonitorPhase(seen, det, self.heart_period)
            cardiac_source = "ecg_supplied"
        else:
            self.beats = random_schedule(rng, self.heart_period, -LEAD_IN_S, t_end, self.rate_drift_std,
                                         self.beat_jitter_std, self.beat_amplitude_std, self.premature_beat_prob)
            # the ECG and its R peaks are computed as far as the queries reach (an episode that ends early does not
            # pay for the rest); the generator's draws all happen here, as an eager synthesis makes them
            self.simulated_ecg = SimulatedEcg(self.beats, -LEAD_IN_S, t_end + 1.0, DEFAULT_FS, rng,
                                              self.ecg_noise_mv)
            self.ecg_t, self._ecg = self.simulated_ecg.t, self.simulated_ecg.x
            self.monitor = SimulatedMonitor(self.simulated_ecg, self.heart_period)
            cardiac_source = "ecg_simulated"
        self.phase_source = {"ventilator": "simulated", "cardiac": cardiac_source, "motion": "synthetic"}
        self._motion_phases = None
        rec = self.recording
        if rec is not None:
            self.phase_source["motion"] = "recording"
            end = self.horizon_s if rec.end_mode != "end" else min(self.horizon_s, rec.duration)
            times = np.arange(0.0, end + self.control_dt, self.control_dt)
            if rec.ventilator_phase is None or self.user_ecg is None:
                if self.motion_phases in ("cycles", "harmonic"):
                    self._motion_phases = self._estimated_phases(times)
                else:
                    self._motion_phases = (times, *phases_from_motion(rec, times))
            if self.recording_true_phases == "unknown":
                self.phase_source["true_phases"] = "unknown"
            self.phase_source["ventilator"] = "recording" if rec.ventilator_phase is not None else \
                "estimated_from_motion"
            if self.user_ecg is None:
                self.phase_source["cardiac"] = "estimated_from_motion"
        self._cache = None

    def _estimated_phases(self, times: np.ndarray) -> tuple:
        """Phases from the recording's motion (``motion_phases.py`` or ``harmonic_phases.py``), causal at every
        time; they depend on the recording only, so they are computed once and reused by later resets."""
        key = (self.motion_phases, times.size)
        if getattr(self, "_phase_cache", (None,))[0] != key:
            pos = np.array([self.recording.pose_at(t)[1] for t in times])
            est = estimate_harmonic_phases if self.motion_phases == "harmonic" else estimate_motion_phases
            mp = est(pos, self.control_dt)
            self._phase_cache = (key, (times, mp.phi_d, mp.phi_h, mp.period_d, mp.period_h))
        return self._phase_cache[1]

    @property
    def end_time(self) -> float | None:
        """Where the motion ends (a recording's duration, unless it loops or holds), or None for the model."""
        if self.recording is None or self.recording.end_mode != "end":
            return None
        return self.recording.duration

    def true_phases(self, t: float) -> tuple[float, float]:
        if self.recording is not None and self.recording_true_phases == "unknown":
            return float("nan"), float("nan")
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

    #: the synthetic pose by :meth:`HeartMotionModel.pose_one` (else a batch of one of :meth:`HeartMotionModel.pose`)
    one_row = True

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """True ``(quat, pos)`` of the area of interest at time ``t``."""
        if self.recording is not None:
            return self.recording.pose_at(t)
        t = float(t)
        phi_h, k = self.beats.phase_index(t)
        phi_d, amp = self.breaths.phase_index(t)[0], float(self.beats.amplitudes[k])
        # bit for bit what the native vector env computes for this episode: HeartMotionModel.pose_one, or a batch
        # of one where this machine's NumPy adds in another order (``one_row``)
        if self.one_row:
            return self.motion.pose_one(phi_d, phi_h, amp)
        q, p = self.motion.pose(np.atleast_1d(phi_d), np.atleast_1d(phi_h), np.atleast_1d(amp))
        return q[0], p[0]

    def twist(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """True twist ``T_h^{0,0}`` and its time derivative: analytic for a spline-replayed recording, else by
        central differences of the true pose."""
        if self.recording is not None and self.recording.spline is not None:
            return self.recording.twist_at(t)
        h = FD_STEP
        return twist_by_central_differences(self.pose(t - h), self.pose(t), self.pose(t + h), h)

    @property
    def ecg(self) -> np.ndarray:
        """The episode's ECG samples (mV) on ``ecg_t`` (a simulated one computed in full now if not yet)."""
        if self.simulated_ecg is not None:
            return self.simulated_ecg.samples()
        return self._ecg

    def ecg_at(self, t: float) -> float:
        """The latest ECG sample at ``t`` (mV)."""
        sim = self.simulated_ecg
        if sim is not None and t >= sim.valid_until:
            sim.ensure(t)
        return self._ecg[min(int(np.searchsorted(self.ecg_t, t, side="right")) - 1, self._ecg.size - 1)]


def twist_by_central_differences(before, now, after, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Twist ``T^{0,0}`` and its time derivative from the poses ``(quat, pos)`` at ``t - h``, ``t``, ``t + h``
    (central differences; quaternions taken to the hemisphere of the middle one; batched over leading
    dimensions)."""
    (qm, pm), (q0, p0), (qp, pp) = before, now, after
    qm = np.where(np.sum(qm * q0, axis=-1, keepdims=True) >= 0, qm, -qm)
    qp = np.where(np.sum(qp * q0, axis=-1, keepdims=True) >= 0, qp, -qp)
    q_dot, q_ddot = (qp - qm) / (2 * h), (qp - 2 * q0 + qm) / (h * h)
    p_dot, p_ddot = (pp - pm) / (2 * h), (pp - 2 * p0 + pm) / (h * h)
    w = se3.quat_angular_velocity(q0, q_dot)
    w_dot = se3.quat_angular_acceleration(q0, q_ddot)
    return se3.twist_from_motion(p0, p_dot, w), se3.twist_dot_from_motion(p0, p_dot, p_ddot, w, w_dot)
