"""The policy interface shared by the reference controllers and trained agents.

A policy is built from the env's spaces and its public parameters, is reset with a seed, and maps an observation
to an action. It sees only what the env gives every agent: the observation and the static ``env_params`` (control
period, observation layout, action scaling, known geometry such as the shaft length). It never reads the env's
internal state. Randomness comes from the policy's own generator, seeded in :meth:`Policy.reset`.

Only NumPy is needed: spaces are duck-typed (``shape``, ``low``, ``high``).

It sits at the bottom of ``surg_envs`` so that envs, controllers (``baselines``) and agents all meet on it: the
``policy_params()`` contract of :class:`surg_envs.envs.mujoco_env.MujocoTaskEnv` is what ``env_params`` holds.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np


class Policy:
    """Base class. Subclasses set ``name`` (and ``supported_envs``, ``defaults``, ``requires_*``) and implement
    :meth:`act`.

    Args:
        observation_space: the env's observation space (anything with ``shape``, ``low``, ``high``).
        action_space: the env's action space (same).
        env_params: the env's ``policy_params()`` dictionary (may be empty for env-agnostic policies).
        **params: the policy's own parameters; unknown names raise ``ValueError``.
    """

    name: ClassVar[str] = "policy"
    #: ``("*",)``: any env with a Box action space; ``()``: the envs whose registration row
    #: (``surg_envs/registration.py``, ``EnvEntry.policies``) lists this policy
    supported_envs: ClassVar[tuple[str, ...]] = ("*",)
    #: default values of the policy's parameters (documented in each subclass)
    defaults: ClassVar[Mapping[str, Any]] = MappingProxyType({})
    #: ``policy_params()`` keys the policy cannot work without
    requires_env_params: ClassVar[frozenset[str]] = frozenset()
    #: the env ``action_mode`` the policy's actions are meant for (None: any)
    requires_action_mode: ClassVar[str | None] = None

    def __init__(self, observation_space, action_space, env_params: Mapping[str, Any] | None = None, **params):
        unknown = set(params) - set(self.defaults)
        if unknown:
            raise ValueError(
                f"policy {self.name!r} has no parameter(s) {sorted(unknown)}; valid: {sorted(self.defaults)}"
            )
        self.observation_space = observation_space
        self.action_space = action_space
        self.env_params = dict(env_params or {})
        self._check_env_params(self.env_params)
        self.params = {**self.defaults, **params}
        self.rng = np.random.default_rng()
        self._estimates: dict[str, float] = {}

    @classmethod
    def _check_env_params(cls, p: Mapping[str, Any]) -> None:
        missing = cls.requires_env_params - set(p)
        if missing:
            raise ValueError(f"policy {cls.name!r} needs the env's policy_params(); missing {sorted(missing)}")
        mode = cls.requires_action_mode
        if mode is not None and p.get("action_mode") != mode:
            raise ValueError(f"policy {cls.name!r} needs action_mode={mode!r}, got {p.get('action_mode')!r}")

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
