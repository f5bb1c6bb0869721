"""Surgeon command profiles ``W*(t) = (d_dot*, omega_x*, omega_y*, omega_z*)`` (Krupa et al., Eq. 1).

Units: m/s for ``d_dot*``, rad/s for the angular rates (projections of the tool's angular velocity on x_c, y_c,
z_c). Each profile is bounded by its per-component ``amplitude``.

* ``square``: the paper's experiment (Sec. 1.3): square waves of +-amplitude. omega_x* starts at +amplitude and
  flips at T/4, 3T/4, ... so that the resulting angle is a zero-mean triangle of +-amplitude*T/4; omega_y* is the
  same wave delayed by a quarter period (+ for the first half period, - for the second: its angle is a triangle
  between 0 and amplitude*T/2), so the two rates are never both switching; d_dot* and omega_z* use omega_x*'s
  timing.
* ``sine``: amplitude * cos(2 pi t / T + phase), phases (0, 0, pi/2, 0): the angles are zero-mean sinusoids.
* ``smooth_random``: per component, a sum of three sinusoids with random frequencies in [0.5/T, 3/T], random
  phases and weights, normalised so that the sum never exceeds the amplitude (drawn at reset from the env's RNG).
* ``zero``: no motion; the tool must simply hold still.
"""

from __future__ import annotations

import numpy as np

PROFILES = ("square", "sine", "smooth_random", "zero")
_QUARTER_DELAY = np.array([0.0, 0.0, 0.25, 0.0])


class SurgeonCommand:
    """A command profile: ``reset(rng)`` at episode start, then ``at(t)`` gives ``W*(t)`` (a new 4-array)."""

    def __init__(self, profile: str, amplitude: np.ndarray, period: float):
        if profile not in PROFILES:
            raise ValueError(f"command_profile must be one of {list(PROFILES)}, got {profile!r}")
        self.profile = profile
        self.amplitude = np.asarray(amplitude, dtype=float).copy()
        self.period = float(period)
        self._freq = np.zeros((4, 3))
        self._phase = np.zeros((4, 3))
        self._weight = np.zeros((4, 3))

    def reset(self, rng: np.random.Generator) -> None:
        if self.profile == "smooth_random":
            self._freq = rng.uniform(0.5, 3.0, (4, 3)) / self.period
            self._phase = rng.uniform(0.0, 2.0 * np.pi, (4, 3))
            w = rng.uniform(0.2, 1.0, (4, 3)) * rng.choice([-1.0, 1.0], (4, 3))
            self._weight = w / np.abs(w).sum(axis=1, keepdims=True)

    def at(self, t: float) -> np.ndarray:
        return command_values(self.profile, self.amplitude, self.period, np.array([t]), self._freq[None],
                              self._phase[None], self._weight[None])[0]


def command_values(profile: str, amplitude: np.ndarray, period: float, t: np.ndarray, freq: np.ndarray,
                   phase: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``W*(t)`` ``(N, 4)`` for a batch of envs at times ``t`` ``(N,)`` (s), with the per-env ``smooth_random``
    frequencies, phases and weights ``(N, 4, 3)`` (unused by the other profiles)."""
    a = amplitude
    t = t[:, None]
    if profile == "square":
        u = np.mod(t / period - _QUARTER_DELAY, 1.0)
        return np.where((u < 0.25) | (u >= 0.75), a, -a)
    if profile == "sine":
        return a * np.cos(2.0 * np.pi * t / period + 2.0 * np.pi * _QUARTER_DELAY)
    if profile == "smooth_random":
        s = np.sin(2.0 * np.pi * freq * t[:, :, None] + phase)
        return a * (weight * s).sum(axis=2)
    return np.zeros((len(t), 4))
