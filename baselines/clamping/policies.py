"""The paper's clamping controller as policies: Eq. 9 visual servoing (staged or direct, Jacobian identified on line
by Eq. 8 probes) inside the Eq. 5 trocar force loop with an on-line depth estimate, then the clamp closes.

``W*`` comes from :class:`~baselines.clamping.visual_servo.StagedVisualServo` (Sec. 2.3: phi; then u_c, v_c holding
phi; then alpha) or :class:`~baselines.clamping.visual_servo.DirectVisualServo`; the tip twist is
``M(d_hat)(k f_x, k f_y, W*)`` (:class:`baselines.trocar.compliance.TrocarCompliance`, the same code as the trocar
controllers), ``d_hat`` from the least-squares estimator of Appendix 1 (or a constant, ``depth_estimator="constant"``).
Once the servo has converged (all features within its tolerances for ``dwell_s``) and ``close_delay_s`` later, the
jaw command goes to 1 (closed) while the servo keeps holding ``s*``.

The policies read only the observation (features and their validity, or the endoscope images; ``s*``; F/T) and
``policy_params()`` (control period, layout, action scaling, shaft length): no camera calibration, no depth, no
Jacobian.
"""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np

from baselines.clamping.spot_extraction import ExtractionSettings, extract_spots
from baselines.clamping.visual_servo import (DirectVisualServo, PhiFirstDirectVisualServo, ServoSettings,
                                             StagedVisualServo)
from baselines.trocar.compliance import TrocarCompliance
from baselines.trocar.depth_estimation import ConstantDepth, LeastSquaresDepth
from baselines.trocar.hybrid_force_motion import DEFAULT_K
from surg_envs.policy import Policy
from surg_envs.sensors.laser_features import LaserFeatureTracker, feature_error, wrap_angle

DEPTH_ESTIMATORS = ("least_squares", "constant")


class VisualServoPolicy(Policy):
    """Base: Eq. 9 servo + Eq. 5 compliance + clamp closing. Parameters (defaults in brackets):
    ``gain`` lambda (0.3 1/s), ``w_max`` ((5 mm/s, 3, 3, 5 deg/s)), ``probe_s`` (2 s), ``phi_probe_s`` (3 s, the
    paper's), ``dwell_s`` (0.5 s), ``tol_uv_px`` (1.5), ``tol_alpha_px`` (1.0), ``tol_phi_deg`` (1.5), ``k``
    (1e-3 m/(s N)), ``d0`` (0.15 m), ``depth_estimator`` (``least_squares`` or ``constant``), ``close_delay_s``
    (0.5 s), ``feature_filter_s`` (0.1 s: time constant of a first-order low-pass on the measured features, phi
    filtered through its wrapped increments; 0 turns it off; with 0.2 px of pixel noise on spots ~20 px apart, phi
    is noisy to about 1 deg, which would keep the switching conditions of Sec. 2.3 from ever holding),
    ``hold_when_closed`` (True: from the step the jaws are commanded closed the arm holds still, zero tip twist: the
    servo and the Eq. 5 loop would otherwise read the clamped vessel's and the organ's pull on the jaws in the F/T
    sensor as trocar force and drag the clamped tool, pressing the jaws into the organ; False: the servo keeps
    holding ``s*`` through the F/T loop, the v0 behaviour)."""

    supported_envs = ()
    requires_env_params = frozenset({"control_dt", "obs_layout", "twist_scale", "shaft_length", "action_mode"})
    requires_action_mode = "tip_twist"
    servo_class = StagedVisualServo
    defaults = MappingProxyType({
        "gain": 0.3, "w_max": (0.005, math.radians(3.0), math.radians(3.0), math.radians(5.0)), "probe_s": 2.0,
        "phi_probe_s": 3.0, "dwell_s": 0.5, "tol_uv_px": 1.5, "tol_alpha_px": 1.0, "tol_phi_deg": 1.5,
        "k": DEFAULT_K, "d0": 0.15, "depth_estimator": "least_squares", "close_delay_s": 0.5,
        "feature_filter_s": 0.1, "coast_s": 6.0, "hold_when_closed": True})

    def __init__(self, observation_space, action_space, env_params=None, **params):
        super().__init__(observation_space, action_space, env_params, **params)
        p, q = self.env_params, self.params
        if q["depth_estimator"] not in DEPTH_ESTIMATORS:
            raise ValueError(f"depth_estimator must be one of {DEPTH_ESTIMATORS}, got {q['depth_estimator']!r}")
        if not 0.0 <= q["d0"] <= p["shaft_length"]:
            raise ValueError(f"d0 must be in [0, {p['shaft_length']}] m, got {q['d0']}")
        self.settings = ServoSettings(gain=q["gain"], w_max=tuple(q["w_max"]), probe_s=q["probe_s"],
                                      phi_probe_s=q["phi_probe_s"], dwell_s=q["dwell_s"], tol_uv_px=q["tol_uv_px"],
                                      tol_alpha_px=q["tol_alpha_px"], tol_phi_rad=math.radians(q["tol_phi_deg"]))
        layout = p["obs_layout"]
        self._sl = {k: slice(*v) for k, v in layout.items()}
        self.dt = float(p["control_dt"])
        if q["depth_estimator"] == "constant":
            est = ConstantDepth(q["d0"], self.dt, integrate_command=True)
        else:
            est = LeastSquaresDepth(q["d0"], self.dt, p["shaft_length"])
        self.compliance = TrocarCompliance(q["k"], est)
        self._inv_scale = 1.0 / np.asarray(p["twist_scale"], dtype=float)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.servo = self.servo_class(self.settings)
        self.compliance.reset()
        self._converged_for = 0.0
        self._closure = 0.0
        self._filtered = None
        self._lost_for = np.zeros(4)

    def _state(self, observation) -> np.ndarray:
        return np.asarray(observation, dtype=float)

    def _features(self, observation, state) -> tuple[np.ndarray, np.ndarray]:
        sl = self._sl
        return state[sl["features"]], state[sl["feature_valid"]] > 0.5

    def act(self, observation) -> np.ndarray:
        state = self._state(observation)
        s, valid = self._features(observation, state)
        s = self._filter(s, valid)
        self._lost_for = np.where(valid, 0.0, self._lost_for + self.dt)
        coasting = valid | ((self._lost_for <= self.params["coast_s"] + 1e-9) & (self._filtered is not None))
        sl = self._sl
        # a probe fits only features measured now (a held value would pull the Eq. 8 slope towards 0); the servo
        # laws coast through short losses on the held value
        w_star = self.servo.step(s, state[sl["target"]], self.dt, valid if self.servo.identifying else coasting)
        if self.servo.converged:
            self._converged_for += self.dt
            if self._converged_for >= self.params["close_delay_s"] - 1e-9:
                self._closure = 1.0
        action = np.zeros(7, dtype=np.float32)
        twist = self.compliance.tip_twist(state[sl["ft_force"]][:2], state[sl["ft_torque"]][:2], w_star)
        if not (self.params["hold_when_closed"] and self._closure >= 1.0):
            action[:6] = np.clip(twist * self._inv_scale, -1.0, 1.0)
        action[6] = self._closure
        stages = [name for name, _, *_ in self.servo._stages]
        self._estimates = {**self.compliance.estimator.estimates(), "stage": float(stages.index(self.servo.stage))
                           if self.servo.stage in stages else -1.0, "closure": self._closure,
                           **{f"w_star_{i}": float(w) for i, w in enumerate(w_star)}}
        return action

    def _filter(self, s, valid) -> np.ndarray:
        tau = float(self.params["feature_filter_s"])
        if tau <= 0.0:
            return s
        if self._filtered is None:
            self._filtered = np.array(s, dtype=float)
            return self._filtered.copy()
        a = self.dt / (tau + self.dt)
        step = feature_error(s, self._filtered)  # s - filtered, phi wrapped
        self._filtered = np.where(valid, self._filtered + a * step, self._filtered)
        self._filtered[3] = float(wrap_angle(self._filtered[3]))
        return self._filtered.copy()

    @property
    def stage(self) -> str:
        return self.servo.stage


class VisualServoStagedPolicy(VisualServoPolicy):
    """Sec. 2.3's staged controller on the env's features (``obs_mode="features"``)."""

    name = "visual_servo_staged"


class VisualServoDirectPolicy(VisualServoPolicy):
    """Comparator: every Eq. 8 entry identified up front, then all four features servoed at once (Eq. 9 with the full
    identified J_i, the same saturation, Eq. 5 loop and clamp closing). ``phi_first=True``: the staged controller's
    phase 1 first (phi servoed with ``J_i44``), then the direct controller
    (:class:`~baselines.clamping.visual_servo.PhiFirstDirectVisualServo`)."""

    name = "visual_servo_direct"
    servo_class = DirectVisualServo
    defaults = MappingProxyType({**VisualServoPolicy.defaults, "phi_first": False})

    def reset(self, seed: int | None = None) -> None:
        self.servo_class = PhiFirstDirectVisualServo if self.params["phi_first"] else DirectVisualServo
        super().reset(seed)


class VisualServoStagedPixelsPolicy(VisualServoPolicy):
    """The staged controller driven from pixels alone (``obs_mode="pixels"``, ``markers_off_image=True``): the spots
    and the LED are extracted from the markers-on / markers-off images (:mod:`baselines.clamping.spot_extraction`,
    OpenCV), Eq. 6 gives the features; ``s*``, F/T come from ``obs["state"]``."""

    name = "visual_servo_staged_pixels"

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._tracker = LaserFeatureTracker()
        self._previous = None
        self._extraction = ExtractionSettings()

    def _state(self, observation) -> np.ndarray:
        if not isinstance(observation, dict) or "image_off" not in observation:
            raise ValueError("visual_servo_staged_pixels needs obs_mode='pixels' with markers_off_image=True")
        return np.asarray(observation["state"], dtype=float)

    def _features(self, observation, state):
        det = extract_spots(observation["image"], observation["image_off"], self._extraction, self._previous)
        self._previous = det
        reading = self._tracker.measure(det.points, det.visible)
        return reading.s, reading.valid
