"""The policy interface shared by the reference controllers and trained agents.

A policy is built from the env's spaces and its public parameters, is reset with a seed, and maps an observation
to an action. It sees only what the env gives every agent: the observation and the static ``env_params`` (control
period, observation layout, action scaling, known geometry such as the shaft length). It never reads the env's
internal state. Randomness comes from the policy's own generator, seeded in :meth:`Policy.reset`.

Only NumPy is needed: spaces are duck-typed (``shape``, ``low``, ``high``).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np


class Policy:
    """Base class. Subclasses set ``name`` and ``supported_envs`` and implement :meth:`act`.

    Args:
        observation_space: the env's observation space (anything with ``shape``, ``low``, ``high``).
        action_space: the env's action space (same).
        env_params: the env's ``policy_params()`` dictionary (may be empty for env-agnostic policies).
        **params: the policy's own parameters; unknown names raise ``ValueError``.
    """

    name: ClassVar[str] = "policy"
    #: env ids this policy supports; ``("*",)`` means any env with a Box action space
    supported_envs: ClassVar[tuple[str, ...]] = ("*",)
    #: default values of the policy's parameters (documented in each subclass)
    defaults: ClassVar[Mapping[str, Any]] = MappingProxyType({})

    def __init__(self, observation_space, action_space, env_params: Mapping[str, Any] | None = None, **params):
        unknown = set(params) - set(self.defaults)
        if unknown:
            raise ValueError(
                f"policy {self.name!r} has no parameter(s) {sorted(unknown)}; valid: {sorted(self.defaults)}"
            )
        self.observation_space = observation_space
        self.action_space = action_space
        self.env_params = dict(env_params or {})
        self.params = {**self.defaults, **params}
        self.rng = np.random.default_rng()
        self._estimates: dict[str, float] = {}

    @classmethod
    def supports(cls, env_id: str) -> bool:
        return "*" in cls.supported_envs or env_id in cls.supported_envs

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode; re-seed the policy's own generator."""
        self.rng = np.random.default_rng(seed)
        self._estimates = {}

    def act(self, observation: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @property
    def estimates(self) -> Mapping[str, float]:
        """Read-only view of the policy's internal estimates (e.g. ``d_hat``), for logging."""
        return MappingProxyType(self._estimates)
