"""Measurement model of a 6-axis force/torque sensor: additive bias and white Gaussian noise.

The true wrench comes from MuJoCo's force and torque sensors (see ``surg_envs.models.trocar``); this module only
corrupts it. All randomness comes from the generator passed in (the env's ``np_random``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from surg_envs.validation import check_number, check_vector


@dataclass
class FTSensorModel:
    """Noise and bias of the F/T sensor.

    Attributes:
        force_noise_std: standard deviation of the white noise on each force axis (N).
        torque_noise_std: standard deviation of the white noise on each torque axis (N m).
        force_bias: constant force offset (N), one number or three.
        torque_bias: constant torque offset (N m), one number or three.
        bias_random_std: std of an extra per-episode random offset drawn at reset (force N; torque gets
            ``0.1 m`` times it, the lever of a typical tool), modelling tare drift.
    """

    force_noise_std: float = 0.0
    torque_noise_std: float = 0.0
    force_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    torque_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bias_random_std: float = 0.0

    def __post_init__(self):
        self.force_noise_std = check_number("ft_force_noise_std", self.force_noise_std, 0.0, 100.0)
        self.torque_noise_std = check_number("ft_torque_noise_std", self.torque_noise_std, 0.0, 10.0)
        self.force_bias = check_vector("ft_force_bias", self.force_bias, 3, -100.0, 100.0)
        self.torque_bias = check_vector("ft_torque_bias", self.torque_bias, 3, -10.0, 10.0)
        self.bias_random_std = check_number("ft_bias_random_std", self.bias_random_std, 0.0, 100.0)
        self._episode_bias = np.zeros(6)
        self._std = np.array([self.force_noise_std] * 3 + [self.torque_noise_std] * 3)
        self._noisy = bool(np.any(self._std > 0))

    def reset(self, rng: np.random.Generator) -> None:
        """Draw this episode's random bias (if any)."""
        bias = np.concatenate([self.force_bias, self.torque_bias])
        if self.bias_random_std > 0:
            scale = np.array([1.0] * 3 + [0.1] * 3) * self.bias_random_std
            bias = bias + rng.normal(0.0, 1.0, 6) * scale
        self._episode_bias = bias

    def measure(self, wrench: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Return ``wrench + bias + noise`` (a new array)."""
        out = wrench + self._episode_bias
        if self._noisy:
            out = out + rng.standard_normal(6) * self._std
        return out
