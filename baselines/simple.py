"""Sanity-row policies: ``zero`` (hold still) and ``random`` (uniform in the action space)."""

from __future__ import annotations

import numpy as np

from surg_envs.policy import Policy


class ZeroPolicy(Policy):
    """Always the zero action (for the default twist action: the tool holds still)."""

    name = "zero"

    def act(self, observation: np.ndarray) -> np.ndarray:
        return np.zeros(self.action_space.shape, dtype=np.float32)


class RandomPolicy(Policy):
    """Uniform random actions over the action space, from the policy's own seeded generator."""

    name = "random"

    def act(self, observation: np.ndarray) -> np.ndarray:
        low = np.asarray(self.action_space.low, dtype=np.float64)
        high = np.asarray(self.action_space.high, dtype=np.float64)
        return self.rng.uniform(low, high).astype(np.float32)
