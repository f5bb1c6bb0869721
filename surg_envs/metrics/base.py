"""The generic episode recorder: return, length, how the episode ended."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np


class EpisodeRecorder:
    """Collects one episode step by step; ``metrics()`` returns a flat-ish dict (floats, bools, None, or dicts of
    floats); ``traces()`` returns the time series for plots. Subclasses add env-specific metrics.

    An episode that went unstable (``info["sim_unstable"]``: the physics blew up or left its validity) is flagged
    (``sim_unstable`` metric) and scores worst in every error metric (:meth:`unless_unstable` gives ``inf``, written
    as ``null`` in JSON) and fails every success metric: a blow-up must never look like a good episode."""

    def __init__(self, env, policy):
        self.dt = float(env.unwrapped.control_dt) if hasattr(env.unwrapped, "control_dt") else 1.0
        self.ret = 0.0
        self.length = 0
        self.reason = ""
        self.cost = 0.0
        self.unstable = False
        self.t: list[float] = []
        self.last: Mapping = {}

    def on_reset(self, obs: np.ndarray, info: Mapping) -> None:
        pass

    def on_step(self, obs: np.ndarray, reward: float, info: Mapping, estimates: Mapping[str, float]) -> None:
        self.ret += float(reward)
        self.length += 1
        self.reason = info.get("termination_reason", "") or self.reason
        self.cost += float(info.get("cost", 0.0))
        self.unstable = self.unstable or bool(info.get("sim_unstable", False))
        if not info.get("sim_unstable"):
            self.last = info
            self.t.append(info["time_s"])
            self._record(info, estimates)

    def _record(self, info: Mapping, estimates: Mapping[str, float]) -> None:
        """Record a valid step's env-specific values (the time is in ``self.t``, the info in ``self.last``)."""

    def unless_unstable(self, value: float) -> float:
        """An error metric's value, or ``inf`` (the worst) if the episode went unstable."""
        return math.inf if self.unstable else value

    def metrics(self) -> dict:
        return {
            "episode_return": self.ret,
            "episode_length": self.length,
            "episode_time_s": self.length * self.dt,
            "episode_cost": self.cost,
            "termination_reason": self.reason,
            "sim_unstable": self.unstable,
        }

    def traces(self) -> dict[str, np.ndarray]:
        return {}

    @staticmethod
    def plot(traces: Mapping[str, np.ndarray], path: str, title: str) -> None:
        raise NotImplementedError("no plot for this env")
