"""Name -> policy class, and construction with a clear error for unknown names or unsupported envs."""

from __future__ import annotations

from baselines.heart_sync import DuindamSastryPolicy, HeartFeedbackPolicy, HeartPerfectPolicy, LinearSumPolicy
from baselines.hybrid_force_motion import HybridAdaptivePolicy, HybridConstantPolicy, HybridLeastSquaresPolicy
from baselines.policy import Policy
from baselines.simple import RandomPolicy, ZeroPolicy

POLICIES: dict[str, type[Policy]] = {
    cls.name: cls
    for cls in (ZeroPolicy, RandomPolicy, HybridConstantPolicy, HybridLeastSquaresPolicy, HybridAdaptivePolicy,
                DuindamSastryPolicy, HeartFeedbackPolicy, LinearSumPolicy, HeartPerfectPolicy)
}


def policy_class(name: str) -> type[Policy]:
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; available: {', '.join(sorted(POLICIES))}")
    return POLICIES[name]


def make_policy(name: str, env_id: str, observation_space, action_space, env_params=None, **params) -> Policy:
    """Build policy ``name`` for ``env_id``; ``ValueError`` if it does not support that env."""
    cls = policy_class(name)
    if not cls.supports(env_id):
        raise ValueError(f"policy {name!r} does not support {env_id}; it supports: {', '.join(cls.supported_envs)}")
    return cls(observation_space, action_space, env_params, **params)
