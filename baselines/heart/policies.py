"""Beating-heart synchronisation policies: Duindam & Sastry's estimator + controller, and comparators.

All four drive the same explicit controller (Eq. 16, ``baselines/heart/sync_controller.py``) and differ only in
where the heart's pose ``H_h^0``, twist ``T_h^{0,0}`` and its derivative come from:

* ``duindam_sastry``: the SE(3) quasi-periodic estimator (``baselines/heart/motion_estimation.py``), refitted
  recursively from the measured poses and the ventilator/ECG phases, predicted analytically;
* ``heart_feedback``: the current measured pose and a filtered finite-difference velocity, no prediction and no
  acceleration feed-forward;
* ``heart_linear_sum``: the separation the paper argues against, positions as a plain sum
  ``p = p_d(phi_d) + p_h(phi_h)`` (rotation ignored in the separation; the orientation is fed back as measured);
* ``heart_perfect``: the true heart motion (needs ``privileged=True``), an upper bound.

Each sees the observation and the env's ``policy_params()`` only.
"""

from __future__ import annotations

import math
from collections import deque
from types import MappingProxyType

import numpy as np

from surg_envs.geometry import se3
from baselines.heart.motion_estimation import PeriodicBasis, RecursiveMotionEstimator, ridge
from baselines.heart.sync_controller import SynchronizingController
from surg_envs.policy import Policy

PREDICTION_HORIZONS_MS = (0, 20, 100)
_NAN3 = np.full(3, np.nan)


class HeartSyncPolicy(Policy):
    """Eq. 16 on a heart-state source chosen by the subclass.

    Parameters (all policies): ``K1`` (10), ``K2`` (40) (scalars, 6-vectors or 6x6 SPD matrices), ``k_p`` (1.0,
    1/m^2) and ``k_rot`` (1.0, for k_x = k_y = k_z) of the controller's J, ``fd_tau`` (0.03 s, filter of the
    finite-difference heart velocity used by the feedback parts). K1 = 10, K2 = 40 make the error dynamics
    critically damped at 20 rad/s; the paper's Fig. 4 uses unit gains.
    """

    supported_envs = ()  # the heart env rows list these policies
    requires_env_params = frozenset({"control_dt", "obs_layout", "action_mode", "acceleration_scale"})
    requires_action_mode = "acceleration"
    _common = {"K1": 10.0, "K2": 40.0, "k_p": 1.0, "k_rot": 1.0, "fd_tau": 0.03}

    def __init__(self, observation_space, action_space, env_params=None, **params):
        super().__init__(observation_space, action_space, env_params, **params)
        p = self.env_params
        self.layout = {k: slice(*v) for k, v in p["obs_layout"].items()}
        self.dt = float(p["control_dt"])
        self.inv_scale = 1.0 / np.asarray(p["acceleration_scale"], dtype=float)
        k = float(self.params["k_rot"])
        self.controller = SynchronizingController(self.params["K1"], self.params["K2"], self.params["k_p"], (k, k, k))

    def reset(self, seed=None) -> None:
        super().reset(seed)
        self.t = 0.0
        self._prev_meas = None
        self._fd_twist = np.zeros(6)
        self._rates = [None, None]
        self._prev_phase = [None, None]

    # ---------------------------------------------------------------- reading
    def _read(self, obs):
        L = self.layout
        q_h, p_h = obs[L["heart_quat"]].astype(float), obs[L["heart_pos"]].astype(float)
        q_r, p_r = obs[L["tool_quat"]].astype(float), obs[L["tool_pos"]].astype(float)
        t_r = obs[L["tool_twist"]].astype(float)
        delta = float(obs[L["delta"]][0])
        e = se3.quat_to_mat(obs[L["E_quat"]].astype(float))
        return q_h, p_h, q_r, p_r, t_r, delta, e

    def _phases(self, obs):
        out = []
        for i, key in enumerate(("ventilator_phase", "cardiac_phase")):
            s, c = obs[self.layout[key]]
            phi = (math.atan2(float(s), float(c)) / (2 * math.pi)) % 1.0
            prev = self._prev_phase[i]
            if prev is not None:
                inc = (phi - prev) % 1.0
                # a plausible slope (not a hold at the end of a late beat, not a wrap-around jump)
                if 0.0 < inc < 0.5:
                    self._rates[i] = inc / self.dt
            self._prev_phase[i] = phi
            out.append(phi)
        return out

    def _rate(self, i: int, default: float) -> float:
        return self._rates[i] if self._rates[i] is not None else default

    def _feedback_state(self, q_h, p_h):
        """Measured pose, filtered finite-difference twist, zero acceleration."""
        if self._prev_meas is not None:
            q0, p0 = self._prev_meas
            w = se3.rotvec_from_quat(se3.quat_mul(q_h, se3.quat_conj(q0))) / self.dt
            tw = se3.twist_from_motion(p_h, (p_h - p0) / self.dt, w)
            a = self.dt / (self.params["fd_tau"] + self.dt)
            self._fd_twist = self._fd_twist + a * (tw - self._fd_twist)
        self._prev_meas = (q_h, p_h)
        return q_h, p_h, self._fd_twist.copy(), np.zeros(6)

    # ------------------------------------------------------------------- act
    def heart_state(self, obs, q_h, p_h):
        """``(q, p, T_h^{0,0}, dT_h^{0,0}/dt)`` used by the controller."""
        raise NotImplementedError

    def act(self, observation):
        obs = np.asarray(observation, dtype=float)
        q_m, p_m, q_r, p_r, t_r, delta, e = self._read(obs)
        q_h, p_h, t_h, t_h_dot = self.heart_state(obs, q_m, p_m)
        h_h = se3.pose(se3.quat_to_mat(q_h), p_h)
        h_r = se3.pose(se3.quat_to_mat(q_r), p_r)
        acc, v, j = self.controller(h_h, t_h, t_h_dot, h_r, t_r, delta, e)
        self._estimates["V"] = v
        self._estimates["J"] = j
        self.t += self.dt
        return np.clip(acc * self.inv_scale, -1.0, 1.0).astype(np.float32)


class HeartFeedbackPolicy(HeartSyncPolicy):
    """Eq. 16 driven by the current measured heart pose and its filtered finite-difference velocity; no
    prediction, no acceleration feed-forward."""

    name = "heart_feedback"
    defaults = MappingProxyType(dict(HeartSyncPolicy._common))

    def heart_state(self, obs, q_h, p_h):
        self._phases(obs)
        return self._feedback_state(q_h, p_h)


class HeartPerfectPolicy(HeartSyncPolicy):
    """Eq. 16 fed the true heart pose, twist and acceleration (privileged observation): an upper bound."""

    name = "heart_perfect"
    defaults = MappingProxyType(dict(HeartSyncPolicy._common))

    def __init__(self, observation_space, action_space, env_params=None, **params):
        super().__init__(observation_space, action_space, env_params, **params)
        if "true_heart_twist" not in self.layout:
            raise ValueError("policy 'heart_perfect' needs the env made with privileged=True")

    def heart_state(self, obs, q_h, p_h):
        L = self.layout
        return (obs[L["true_heart_quat"]].astype(float), obs[L["true_heart_pos"]].astype(float),
                obs[L["true_heart_twist"]].astype(float), obs[L["true_heart_twist_dot"]].astype(float))


class _PhaseMonitor:
    """Is an observed phase moving as a phase should? One per phase (robust mode of the estimating policies).

    Each step the increment ``inc = (phi - phi_prev) mod 1`` is compared with the expected ``rate dt``: a phase
    that has never moved is *absent* (rate 0: a recording without breathing); one that stops for longer than
    ``hold_s`` is *held* (the monitor waiting for a late beat, the pause after a premature beat); one that moves
    by more than ``jump`` cycles off the expected increment was *reset* (a detection arriving late, a premature
    beat). Held and reset are events: the caller stops feeding forward. The rate is a low-pass (time constant
    ``rate_tau``) of the increments that were neither; ``cycles`` counts the wraps since the last event.

    Monitor latency (``bridge_s`` > 0): an ECG monitor holds its phase just below 1 from the R peak until the
    detector reports it (~0.2 s for Pan-Tompkins). A hold that starts above ``bridge_from`` after at least one
    regular cycle is *bridged*: it is no event for up to ``bridge_s``; when the phase moves again, the jump is
    judged against the time elapsed since it stopped (``rate * held``), so an on-time beat reported late is
    consistent and a premature or late one is a reset. ``bridging`` is True during such a hold; a hold longer
    than ``bridge_s`` (a late beat, a pause) is an event as before.
    """

    def __init__(self, dt: float, hold_s: float, jump: float, rate_tau: float = 0.1, bridge_s: float = 0.0,
                 bridge_from: float = 0.9):
        self.dt, self.hold_s, self.jump = dt, hold_s, jump
        self.bridge_s, self.bridge_from = bridge_s, bridge_from
        self.a = dt / (rate_tau + dt)
        self.prev = None
        self.moved = False
        self.rate = None
        self.held = 0.0
        self.cycles = 0
        self.bridging = False
        self.started = self.confirmed = False

    def step(self, phi: float) -> bool:
        """Feed the observed phase; True when this step is an event (held too long, reset, or first motion)."""
        prev, self.prev = self.prev, phi
        self.started = self.confirmed = False
        if prev is None:
            return False
        inc = (phi - prev) % 1.0
        if inc < 1e-9:
            if not self.moved:  # absent, not held
                return False
            if self.held == 0.0:
                self.bridging = self.bridge_s > 0 and self.rate is not None and prev > self.bridge_from
            self.held += self.dt
            limit = self.bridge_s if self.bridging else self.hold_s
            if self.held - self.dt < limit <= self.held:
                self.bridging = False
                return self.rate is not None
            return False
        held, bridged = self.held, self.bridging
        self.held = 0.0
        self.bridging = False
        if not self.moved:  # an absent phase starts moving: a new component, everything restarts
            self.moved = self.started = True
            self.cycles = 0
            return True
        signed = inc if inc < 0.5 else inc - 1.0
        if self.rate is None:
            if 0 < signed < 0.5:
                self.rate = signed / self.dt
            return False
        if bridged:  # the detection of an on-time beat arrives: judge the jump against the time elapsed
            dev = (signed - self.rate * (held + self.dt) + 0.5) % 1.0 - 0.5
            if abs(dev) > self.jump:
                self.cycles = 0
                return True
            self.cycles += 1
            self.confirmed = True
            return False
        if abs(signed - self.rate * self.dt) > self.jump:
            self.cycles = 0
            return True
        self.rate += self.a * (signed / self.dt - self.rate)
        if phi < prev:
            self.cycles += 1
        return False

    @property
    def current_rate(self) -> float:
        return 0.0 if not self.moved or self.rate is None else self.rate


class _PredictingPolicy(HeartSyncPolicy):
    """Shared by the estimating policies: warm-up with feedback, periodic refits, predictions for logging.

    ``robust`` (True; False reproduces the v0 reference exactly) makes the feed-forward one a surgeon would let
    run: it starts only when the fit is trustworthy, that is both phases valid (``_PhaseMonitor``), at least
    ``min_cycles`` heartbeats and ``min_breaths`` breaths (of a moving phase) seen since the last phase event, and the fit's position residual on the
    last ``holdback_s`` of samples, held back from the estimator, below ``trust_residual_m``; it blends in from
    feedback over ``blend_s``; it falls back to feedback (within ~0.05 s) when the prediction for the current time
    and the measurement disagree by more than ``disagree_m`` (low-passed over 0.05 s), and for ``holdoff_s``
    after a phase is held longer than ``hold_tolerance_s`` or jumps by more than ``jump_tolerance`` cycles: it
    never extrapolates through a held phase or a phase reset. Samples with an invalid phase are not fitted.

    Additions measured on recordings (issue 14, ``surg-envs reproduce heart-recordings``):

    * ``trust_ratio`` (0.8): besides ``trust_residual_m``, the held-back residual must be below ``trust_ratio``
      times the RMS tracking error observed while running on feedback alone (2 s running mean of
      ``relative_position_error``): feed-forward only when it predicts better than feedback tracks.
    * ``noise_floor`` (True; False is the v1/v2 gate): both sides of that comparison include the measurement
      noise of the heart position (0.1 mm per axis by default, ~0.17 mm rms in 3-D, the same size as the errors
      compared); it is estimated from second differences of the measured position (``_observe_noise``) and
      subtracted from both mean squares. ``keep_ratio`` (1.2): the ratio that keeps a running feed-forward on (a
      hysteresis: a refit's 0.5 s residual is noisy, and a gate that flaps costs two blends).
    * ``rotation_gate`` (True; False is the v1/v2 behaviour): the fitted orientation passes the same test on
      its own (held-back rotation residual against feedback's observed ``relative_rotation_error``, beyond the
      orientation noise); while it fails, the feed-forward uses the predicted translation with the measured
      orientation and feedback's angular velocity (as ``heart_linear_sum`` always does). On the in vivo-like
      tracks the plane frame's orientation is dominated by deformation, which the fit predicts worse than it is
      measured.
    * ``phase_track`` (True): the phases used are the policy's own, advanced at the observed rate and pulled
      towards the observed phase (time constant ``phase_pull_s``, 0.3 s; snapped to it after every event), and,
      while the fit is trusted, the cardiac phase is refined against the fitted shape: a normalised-LMS step
      ``dphi = dt / phase_match_s * g.(p_meas - p_pred) / (|g|^2 + phase_match_floor^2)`` with
      ``g = dp/dphi_h`` of the fit (``phase_match_s`` 0.1 s, floor 2 mm/cycle, at most ``phase_match_max`` =
      0.15 cycle from the observed phase). Phases estimated from motion err by ~0.04 cycle rms; the refinement
      is what lets the fit beat feedback on the phantom.
    * ``latency_bridge_s`` (0, off; 0.3 s bridges Pan-Tompkins' latency): an ECG monitor holds its phase just below 1 from the R peak until the
      detector reports it (~0.2 s). Such a hold, starting above 0.9 of a cycle, is bridged (the own phase
      continues the ramp at the last rate: Duindam & Sastry's linear ramp between QRS complexes) and judged when
      the detection arrives: consistent within ``jump_tolerance``, the feed-forward goes on; a premature beat, or
      no detection within the bridge (a late beat, a pause), is an event as before. Samples are not fitted
      during a bridge. Off by default: on the arrhythmic ECG of the heart-recordings reproduction (15 %
      premature beats) the bridged feed-forward is trusted but loses to feedback (1.17 vs 1.14 mm rms), since
      every premature beat resets the trust and the monitor's ramp uses the last RR, not the current one.
    * A component that starts moving (the respiratory phase from motion appears after 10-20 s) restarts the
      fit: its samples so far were fitted at the wrong phase. A fit that is not finite is never warm-started.
    """

    _estimating = {"n_basis": 20, "basis": "cubic_bspline", "forgetting": 0.1, "window_s": None, "warmup_s": 4.5,
                   "refit_interval_s": 0.5, "lookahead_s": 0.0, "robust": True, "min_cycles": 2, "min_breaths": 1,
                   "holdback_s": 0.5, "trust_residual_m": 1e-3, "disagree_m": 1.5e-3, "blend_s": 1.0,
                   "holdoff_s": 0.3, "hold_tolerance_s": 0.08, "jump_tolerance": 0.1,
                   "phase_track": True, "phase_pull_s": 0.3, "phase_match_s": 0.1, "phase_match_floor": 2e-3,
                   "phase_match_max": 0.15, "latency_bridge_s": 0.0, "trust_ratio": 0.8,
                   "noise_floor": True, "keep_ratio": 1.2, "n_basis_d": 8, "rotation_gate": True}

    def reset(self, seed=None) -> None:
        super().reset(seed)
        self._fit = None
        self._last_fit_t = -math.inf
        for h in PREDICTION_HORIZONS_MS:
            self._estimates[f"pred_pos_{h}ms"] = _NAN3
        p = self.params
        self._monitors = [_PhaseMonitor(self.dt, p["hold_tolerance_s"], p["jump_tolerance"], bridge_s=b)
                          for b in (0.0, p["latency_bridge_s"])]
        self._held_back = deque()
        self._bad_until = -math.inf
        self._trusted = False
        self._weight = 0.0
        self._disagree = 0.0
        self._estimates["feedforward_weight"] = 0.0
        self._own = [None, None]
        self._fb_ms = None
        self._p_hist = deque(maxlen=2)
        self._noise_ms = None
        self._q_prev = self._r_prev = None
        self._rot_noise_ms = None
        self._fb_rot_ms = None
        self._rot_trusted = False

    def _due(self) -> bool:
        p = self.params
        return self.t >= p["warmup_s"] and self.t - self._last_fit_t >= p["refit_interval_s"] - 1e-9

    def heart_state(self, obs, q_h, p_h):
        if self.params["robust"]:
            return self._robust_state(obs, q_h, p_h)
        phi_d, phi_h = self._phases(obs)
        self._add_sample(phi_d, phi_h, q_h, p_h)
        if self._due():
            self._refit()
            self._last_fit_t = self.t
        fb = self._feedback_state(q_h, p_h)
        if self._fit is None:
            return fb
        rd = self._rate(0, 1.0 / self.env_params.get("respiration_period", 4.0))
        rh = self._rate(1, 1.0 / self.env_params.get("heart_period", 1.1))
        # one batched evaluation: the control lookahead, then the logged prediction horizons
        s = np.array([self.params["lookahead_s"]] + [h * 1e-3 for h in PREDICTION_HORIZONS_MS])
        q, p, tw, tw_dot = self._predict(phi_d + rd * s, phi_h + rh * s, rd, rh, fb)
        for i, h in enumerate(PREDICTION_HORIZONS_MS):
            self._estimates[f"pred_pos_{h}ms"] = p[i + 1]
        return q[0], p[0], tw[0], tw_dot[0]

    def _robust_state(self, obs, q_h, p_h):
        p = self.params
        phi_d, phi_h = self._phases(obs)
        events = [m.step(phi) for m, phi in zip(self._monitors, (phi_d, phi_h))]
        if any(events):
            self._bad_until = self.t + p["holdoff_s"]
            self._trusted = False
        if any(m.started for m in self._monitors):  # a new component: the samples so far have the wrong phases
            self._restart_fit()
        self._observe_feedback_error(obs)
        self._observe_noise(p_h)
        self._observe_rotation(obs, q_h)
        valid = self.t >= self._bad_until and not any(m.held > 0 and not m.bridging for m in self._monitors)
        phi_obs = (phi_d, phi_h)
        if p["phase_track"]:
            phi_d, phi_h = self._track(phi_obs, events)
        if valid and not any(m.held > 0 for m in self._monitors):  # bridged phases are not fitted
            self._held_back.append((self.t, phi_d, phi_h, q_h, p_h))
        while self._held_back and self._held_back[0][0] <= self.t - p["holdback_s"]:
            self._add_sample(*self._held_back.popleft()[1:])
        if self._due() and self._has_samples():
            self._refit()
            self._last_fit_t = self.t
            self._trusted = self._trust_check()
        fb = self._feedback_state(q_h, p_h)
        if self._fit is None:
            return fb
        rd, rh = self._monitors[0].current_rate, self._monitors[1].current_rate
        s = np.array([p["lookahead_s"]] + [h * 1e-3 for h in PREDICTION_HORIZONS_MS])
        with np.errstate(invalid="ignore", divide="ignore"):
            q, pp, tw, tw_dot = self._predict(phi_d + rd * s, phi_h + rh * s, rd, rh, fb)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(pp)) and np.all(np.isfinite(tw_dot))):
            self._trusted = False  # a phase the fit never saw (zero quaternion coefficients): no prediction
            q, pp, tw, tw_dot = (np.broadcast_to(x, (s.size,) + np.shape(x)) for x in fb)
        for i, h in enumerate(PREDICTION_HORIZONS_MS):  # published while the fit is trusted
            self._estimates[f"pred_pos_{h}ms"] = pp[i + 1] if self._trusted else _NAN3
        if p["phase_track"] and self._trusted and np.all(np.isfinite(pp)):
            self._match(phi_d, phi_h, pp[1], p_h, phi_obs[1])
        # disagreement between the prediction for now and the measurement (low-passed over 0.05 s)
        err = float(np.linalg.norm(pp[1] - p_h))
        self._disagree += self.dt / (0.05 + self.dt) * (err - self._disagree)
        if self._weight > 0 and self._disagree > p["disagree_m"]:
            self._trusted = False
        on = self._trusted and valid and self.t >= p["warmup_s"]
        step = self.dt / p["blend_s"] if on else -self.dt / 0.05
        self._weight = float(min(1.0, max(0.0, self._weight + step)))
        self._estimates["feedforward_weight"] = self._weight
        w = self._weight
        if w <= 0.0:
            return fb
        if p["rotation_gate"] and self._fits_rotation and not self._rot_trusted:
            q, tw, tw_dot = self._measured_rotation(pp, tw, tw_dot, fb)
        q_fb, p_fb, t_fb, a_fb = fb
        q0 = q[0] if q[0] @ q_fb >= 0 else -q[0]
        q_b = se3.quat_normalize((1 - w) * q_fb + w * q0)
        return q_b, (1 - w) * p_fb + w * pp[0], (1 - w) * t_fb + w * tw[0], (1 - w) * a_fb + w * tw_dot[0]

    def _restart_fit(self):
        self._held_back.clear()
        self._fit = None
        self._clear_samples()

    def _observe_feedback_error(self, obs):
        """Running mean square (2 s) of the tracking error observed while the policy runs on feedback alone."""
        if self._weight > 0:
            return
        e2 = float(np.sum(obs[self.layout["relative_position_error"]].astype(float) ** 2))
        if self._fb_ms is None:
            self._fb_ms = e2
        self._fb_ms += self.dt / 2.0 * (e2 - self._fb_ms)

    def _observe_noise(self, p_h):
        """Running mean (2 s) of the measurement noise power ``|n|^2`` of the heart position, from second
        differences: for white noise of variance s^2 per axis, ``E|p_k - 2 p_{k-1} + p_{k-2}|^2 = 6 E|n|^2``
        (the heart's own second difference over one control period is far below the noise)."""
        if len(self._p_hist) == 2:
            d2 = p_h - 2.0 * self._p_hist[1] + self._p_hist[0]
            e = float(d2 @ d2) / 6.0
            self._noise_ms = e if self._noise_ms is None else self._noise_ms + self.dt / 2.0 * (e - self._noise_ms)
        self._p_hist.append(np.array(p_h, dtype=float))

    def _observe_rotation(self, obs, q_h):
        """The rotational counterparts of ``_observe_feedback_error`` and ``_observe_noise`` (2 s running means):
        feedback's observed rotation error ``|relative_rotation_error|^2`` and the orientation noise power from
        second differences of the measured rotation (``r_k = log(q_k q_{k-1}^-1)``, ``E|r_k - r_{k-1}|^2 =
        6 E|n|^2`` for white noise)."""
        a = self.dt / 2.0
        if self._weight <= 0:
            e2 = float(np.sum(obs[self.layout["relative_rotation_error"]].astype(float) ** 2))
            self._fb_rot_ms = e2 if self._fb_rot_ms is None else self._fb_rot_ms + a * (e2 - self._fb_rot_ms)
        q = np.array(q_h, dtype=float)
        if self._q_prev is not None:
            r = se3.rotvec_from_quat(se3.quat_mul(q, se3.quat_conj(self._q_prev)))
            if self._r_prev is not None:
                e = float(np.sum((r - self._r_prev) ** 2)) / 6.0
                self._rot_noise_ms = e if self._rot_noise_ms is None else self._rot_noise_ms + a * (
                    e - self._rot_noise_ms)
            self._r_prev = r
        self._q_prev = q

    def _rotation_check(self, quats) -> bool:
        """The fitted orientation is fed forward only if its held-back residual beats feedback's observed rotation
        error as the position does (``trust_ratio``/``keep_ratio``, beyond the noise)."""
        p = self.params
        q_meas = np.array([s[3] for s in self._held_back])
        dots = np.clip(np.abs(np.sum(quats * q_meas, axis=-1)), 0.0, 1.0)
        hb = float(np.mean((2.0 * np.arccos(dots)) ** 2))
        self._estimates["holdback_rotation_residual_rad"] = math.sqrt(hb)
        if self._fb_rot_ms is None or not np.isfinite(hb):
            return False
        ratio = p["keep_ratio"] if self._rot_trusted and self._weight > 0 else p["trust_ratio"]
        noise = self._rot_noise_ms if p["noise_floor"] and self._rot_noise_ms is not None else 0.0
        return bool(hb - noise < ratio**2 * max(self._fb_rot_ms - noise, 0.0))

    @staticmethod
    def _measured_rotation(pp, tw, tw_dot, fb):
        """The predicted translation with the measured orientation and feedback's angular velocity (no angular
        acceleration): ``v = p_dot - omega x p``, ``a = p_ddot - omega x p_dot`` (``se3.twist_*_from_motion``)."""
        q_fb, _, t_fb, _ = fb
        w_p, w1_p = tw[..., :3], tw_dot[..., :3]
        p1 = tw[..., 3:] + se3.cross(w_p, pp)
        p2 = tw_dot[..., 3:] + se3.cross(w1_p, pp) + se3.cross(w_p, p1)
        w = np.broadcast_to(t_fb[:3], pp.shape)
        tw2 = se3.twist_from_motion(pp, p1, w)
        tw_dot2 = np.concatenate([np.zeros_like(pp), p2 - se3.cross(w, p1)], axis=-1)
        return np.broadcast_to(q_fb, (pp.shape[0], 4)), tw2, tw_dot2

    _fits_rotation = False  # True where the fit predicts the orientation (duindam_sastry)

    def _fit_quats(self, phi_d, phi_h):
        """Fitted orientations at the given phases, or None for a policy that feeds the measured one back."""
        return None

    def _track(self, phi_obs, events):
        p = self.params
        out = []
        for i, (m, phi, ev) in enumerate(zip(self._monitors, phi_obs, events)):
            own = self._own[i]
            if ev or own is None or not m.moved or m.rate is None or m.confirmed:
                own = phi
            else:
                own = own + m.current_rate * self.dt
                if m.held == 0:
                    d = (phi - own + 0.5) % 1.0 - 0.5
                    own += self.dt / p["phase_pull_s"] * d
            self._own[i] = own
            out.append(own % 1.0)
        return out

    def _match(self, phi_d, phi_h, p_pred, p_meas, phi_h_obs):
        p = self.params
        eps = 0.005
        with np.errstate(invalid="ignore", divide="ignore"):
            two = self._fit_positions(np.array([phi_d, phi_d]), np.array([phi_h - eps, phi_h + eps]))
        g = (two[1] - two[0]) / (2 * eps)
        if not np.all(np.isfinite(g)):
            return
        y = p_meas - p_pred
        d = self.dt / p["phase_match_s"] * float(g @ y) / (float(g @ g) + p["phase_match_floor"] ** 2)
        own = self._own[1] + float(np.clip(d, -0.01, 0.01))
        off = (own - phi_h_obs + 0.5) % 1.0 - 0.5
        lim = p["phase_match_max"]
        if abs(off) > lim:
            own -= off - math.copysign(lim, off)
        self._own[1] = own

    def _trust_check(self) -> bool:
        """Enough cycles of each moving phase, and the held-back samples predicted within the threshold."""
        p = self.params
        need = (p["min_breaths"], p["min_cycles"])
        if any(m.moved and m.cycles < k for m, k in zip(self._monitors, need)):
            return False
        if len(self._held_back) < 3:
            return False
        _, pd, ph, _, pos = zip(*self._held_back)
        with np.errstate(invalid="ignore", divide="ignore"):
            res = np.linalg.norm(self._fit_positions(np.array(pd), np.array(ph)) - np.array(pos), axis=1)
        self._estimates["holdback_residual_m"] = float(np.sqrt(np.mean(res**2)))
        hb = self._estimates["holdback_residual_m"]
        if not hb < p["trust_residual_m"]:  # False for NaN
            return False
        if p["rotation_gate"]:
            with np.errstate(invalid="ignore", divide="ignore"):
                quats = self._fit_quats(np.array(pd), np.array(ph))
            self._rot_trusted = quats is not None and self._rotation_check(quats)
        if self._fb_ms is None or self.t < p["warmup_s"]:
            return True
        ratio = p["keep_ratio"] if self._weight > 0 else p["trust_ratio"]
        if p["noise_floor"] and self._noise_ms is not None:  # compare what each gets wrong beyond the noise
            noise = self._noise_ms
            return bool(hb**2 - noise < ratio**2 * max(self._fb_ms - noise, 0.0))
        return bool(hb < ratio * math.sqrt(self._fb_ms))


class DuindamSastryPolicy(_PredictingPolicy):
    """Duindam & Sastry: SE(3) quasi-periodic motion estimation (Eqs. 8-10) + the controller of Eq. 16.

    Extra parameters: ``n_basis`` (20 per component), ``basis`` (``triangular``, or ``cubic_bspline``),
    ``forgetting`` (0.1 1/s), ``window_s`` (None), ``warmup_s`` (4.5 s: one breath plus margin, feedback before),
    ``refit_interval_s`` (0.5 s), ``n_iter`` (3 warm-started alternating least-squares iterations per refit; the
    first fit runs 30 from cold), ``lookahead_s`` (0), and the trust gate (``robust``, ``min_cycles``, ``min_breaths``,
    ``holdback_s``, ``trust_residual_m``, ``disagree_m``, ``blend_s``, ``holdoff_s``, ``hold_tolerance_s``,
    ``jump_tolerance``, ``trust_ratio``, ``phase_track``, ``phase_pull_s``, ``phase_match_s``, ``phase_match_floor``,
    ``phase_match_max``, ``latency_bridge_s``; see ``_PredictingPolicy``; ``robust=False`` is the v0 reference). The estimator is updated with every sample (recursive sums)
    and solved every ``refit_interval_s``. Phase rates are the observed phase slopes. The policy's default basis
    is ``cubic_bspline``, not the estimator's triangular default: triangular windows make the predicted
    acceleration zero between knots, which removes the acceleration feed-forward of Eq. 16.
    """

    name = "duindam_sastry"
    defaults = MappingProxyType({**HeartSyncPolicy._common, **_PredictingPolicy._estimating, "n_iter": 3})

    def reset(self, seed=None) -> None:
        super().reset(seed)
        p = self.params
        self.estimator = RecursiveMotionEstimator(p["n_basis"], p["basis"], p["window_s"], p["forgetting"],
                                                  p["n_iter"], n_basis_d=p["n_basis_d"])

    def _add_sample(self, phi_d, phi_h, q, p):
        self.estimator.update(self.t, phi_d, phi_h, q, p)

    def _clear_samples(self):
        self.estimator.reset()

    def _refit(self):
        # the first fit from the sums is cold (30 iterations), later ones warm-started
        # (a fit that is not finite, e.g. Q_d(0) unseen right after a component starts, is never warm-started)
        if self._fit is None or not (np.all(np.isfinite(self._fit.a)) and np.all(np.isfinite(self._fit.b))):
            self._fit = self.estimator.solve(n_iter=30)
        else:
            self._fit = self.estimator.solve(warm_start=self._fit, n_iter=self.params["n_iter"])

    def _predict(self, phi_d, phi_h, rd, rh, fb):
        return self._fit.predict(np.mod(phi_d, 1.0), np.mod(phi_h, 1.0), rd, rh)

    def _has_samples(self) -> bool:
        return self.estimator.count > 0

    def _fit_positions(self, phi_d, phi_h):
        return self._fit.pose(np.mod(phi_d, 1.0), np.mod(phi_h, 1.0))[1]

    _fits_rotation = True

    def _fit_quats(self, phi_d, phi_h):
        return self._fit.pose(np.mod(phi_d, 1.0), np.mod(phi_h, 1.0))[0]


class LinearSumPolicy(_PredictingPolicy):
    """The linear-sum separation: ``p = p_d(phi_d) + p_h(phi_h)`` fitted by recursive least squares on the same
    basis, rotation ignored in the separation (the orientation and angular velocity are fed back as measured).
    Same parameters as ``duindam_sastry`` (``n_iter`` unused)."""

    name = "heart_linear_sum"
    defaults = MappingProxyType({**HeartSyncPolicy._common, **_PredictingPolicy._estimating})

    def reset(self, seed=None) -> None:
        super().reset(seed)
        p = self.params
        self.basis = PeriodicBasis(p["n_basis"], p["basis"])  # cardiac
        self.basis_d = PeriodicBasis(p["n_basis"] if p["n_basis_d"] is None else p["n_basis_d"], p["basis"])
        size = self.basis_d.n + self.basis.n
        self._m = np.zeros((size, size))
        self._r = np.zeros((size, 3))

    def _add_sample(self, phi_d, phi_h, q, p):
        lam = self.params["forgetting"]
        if lam > 0:
            decay = math.exp(-lam * self.dt)
            self._m *= decay
            self._r *= decay
        nd = self.basis_d.n
        jd, vd = self.basis_d.sparse(phi_d)
        jh, vh = self.basis.sparse(phi_h)
        idx = np.concatenate([jd, jh + nd])
        val = np.concatenate([vd, vh])
        self._m[np.ix_(idx, idx)] += np.outer(val, val)
        self._r[idx] += val[:, None] * p

    def _has_samples(self) -> bool:
        return bool(np.any(self._m))

    def _clear_samples(self):
        self._m[:] = 0.0
        self._r[:] = 0.0

    def _fit_positions(self, phi_d, phi_h):
        nd = self.basis_d.n
        return (self.basis_d.dense(np.mod(phi_d, 1.0)) @ self._fit[:nd]
                + self.basis.dense(np.mod(phi_h, 1.0)) @ self._fit[nd:])

    def _refit(self):
        nd = self.basis_d.n
        m = self._m.copy()
        beta = self.basis.dense([0.0])[0]
        m[nd:, nd:] += 1e6 * np.outer(beta, beta)  # gauge p_h(0) = 0
        self._fit = np.linalg.solve(ridge(m), self._r)

    def _predict(self, phi_d, phi_h, rd, rh, fb):
        q_fb, _, t_fb, _ = fb
        nd = self.basis_d.n
        c, e = self._fit[:nd], self._fit[nd:]
        vals = []
        for order in range(3):
            bd = self.basis_d.dense(np.mod(phi_d, 1.0), order)
            bh = self.basis.dense(np.mod(phi_h, 1.0), order)
            vals.append(bd @ c * rd**order + bh @ e * rh**order)
        p, p1, p2 = vals
        w = np.broadcast_to(t_fb[:3], p.shape)
        tw = se3.twist_from_motion(p, p1, w)
        tw_dot = np.concatenate([np.zeros_like(p), p2 - se3.cross(w, p1)], axis=-1)
        return np.broadcast_to(q_fb, (p.shape[0], 4)), p, tw, tw_dot
