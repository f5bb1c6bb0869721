"""Env scalars in TensorBoard during SB3 training, read from each step's ``info``.

:class:`EnvScalarsCallback` averages every numeric scalar of ``info`` (and of ``info["reward_terms"]``) over each
finished episode and logs the mean over the episodes that ended since the last dump, under ``env/<key>``
(e.g. ``env/lateral_force_N``, ``env/cost``, ``env/position_error_mm``, ``env/orientation_error_deg``,
``env/reward_terms/tracking``). Booleans are logged as the rate at the episode's last step
(``env/success``, ``env/is_success``, ``env/sim_unstable``): the fraction of episodes that ended successful.
Non-numeric entries (strings, arrays) are skipped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np


def scalar_items(info: Mapping, prefix: str = ""):
    """(key, float, is_bool) for every numeric scalar in ``info`` and in its ``reward_terms`` mapping."""
    for k, v in info.items():
        if k == "reward_terms" and isinstance(v, Mapping):
            yield from scalar_items(v, prefix=f"{prefix}reward_terms/")
            continue
        if isinstance(v, np.ndarray) and v.shape == ():
            v = v.item()
        if isinstance(v, (bool, np.bool_)):
            yield f"{prefix}{k}", float(v), True
        elif isinstance(v, (int, float, np.integer, np.floating)) and k not in ("time_s",):
            f = float(v)
            if math.isfinite(f):
                yield f"{prefix}{k}", f, False


def EnvScalarsCallback(prefix: str = "env"):
    """An SB3 ``BaseCallback`` logging per-episode env scalars (see the module docstring)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _EnvScalars(BaseCallback):
        def _on_training_start(self) -> None:
            self._sums: list[dict[str, float]] = []
            self._counts: list[int] = []

        def _on_step(self) -> bool:
            infos = self.locals.get("infos") or []
            dones = self.locals.get("dones")
            if len(self._sums) != len(infos):
                self._sums = [{} for _ in infos]
                self._counts = [0 for _ in infos]
            for i, info in enumerate(infos):
                sums = self._sums[i]
                self._counts[i] += 1
                last = {}
                for key, value, is_bool in scalar_items(info):
                    if is_bool:
                        last[key] = value
                    else:
                        sums[key] = sums.get(key, 0.0) + value
                if dones is not None and bool(dones[i]):
                    n = max(self._counts[i], 1)
                    for key, total in sums.items():
                        self.logger.record_mean(f"{prefix}/{key}", total / n)
                    for key, value in last.items():
                        self.logger.record_mean(f"{prefix}/{key}", value)
                    self._sums[i], self._counts[i] = {}, 0
            return True

    return _EnvScalars()
