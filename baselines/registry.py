"""Name -> policy class, and construction with a clear error for unknown names or unsupported envs.

Which env a reference policy drives, and with which env kwargs, is said once, in the env's registration row
(``surg_envs/registration.py``, ``EnvEntry.policies``).
"""

from __future__ import annotations

from collections.abc import Mapping

from baselines.clamping.policies import (VisualServoDirectPolicy, VisualServoStagedPixelsPolicy,
                                         VisualServoStagedPolicy)
from baselines.heart.policies import DuindamSastryPolicy, HeartFeedbackPolicy, HeartPerfectPolicy, LinearSumPolicy
from baselines.trocar.hybrid_force_motion import HybridAdaptivePolicy, HybridConstantPolicy, HybridLeastSquaresPolicy
from baselines.simple import RandomPolicy, ZeroPolicy
from baselines.suction.sweep_and_suction import SweepAndSuctionPolicy, SweepNoForcePolicy
from surg_envs.policy import Policy
from surg_envs.registration import ENVS, entry

POLICIES: dict[str, type[Policy]] = {
    cls.name: cls
    for cls in (ZeroPolicy, RandomPolicy, HybridConstantPolicy, HybridLeastSquaresPolicy, HybridAdaptivePolicy,
                DuindamSastryPolicy, HeartFeedbackPolicy, LinearSumPolicy, HeartPerfectPolicy,
                SweepAndSuctionPolicy, SweepNoForcePolicy,
                VisualServoStagedPolicy, VisualServoDirectPolicy, VisualServoStagedPixelsPolicy)
}


def policy_class(name: str) -> type[Policy]:
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; available: {', '.join(sorted(POLICIES))}")
    return POLICIES[name]


def supports(name: str, env_id: str) -> bool:
    """Whether policy ``name`` drives ``env_id``: env-agnostic policies drive every env, the others the envs whose
    row lists them."""
    if "*" in policy_class(name).supported_envs or env_id in policy_class(name).supported_envs:
        return True
    e = entry(env_id)
    return e is not None and name in e.policies


def supported_envs(name: str) -> list[str]:
    """The suite env ids policy ``name`` drives (every id for an env-agnostic policy)."""
    return [e.id for e in ENVS if supports(name, e.id)]


def policies_for_env(env_id: str) -> list[str]:
    """Every policy that drives ``env_id`` (the env-agnostic ``zero`` and ``random`` included), sorted."""
    return [name for name in sorted(POLICIES) if supports(name, env_id)]


def reference_policies(env_id: str) -> list[str]:
    """The env-specific reference policies of ``env_id`` (its row's ``policies``), sorted."""
    e = entry(env_id)
    return sorted(e.policies) if e is not None else []


def env_kwargs_for(name: str, env_id: str) -> dict:
    """The env kwargs policy ``name`` needs on ``env_id`` (e.g. ``privileged=True`` for ``heart_perfect``)."""
    e = entry(env_id)
    return dict(e.policies.get(name, {})) if e is not None else {}


def make_policy(name: str, env_id: str, observation_space, action_space, env_params: Mapping | None = None,
                **params) -> Policy:
    """Build policy ``name`` for ``env_id``; ``ValueError`` if it does not support that env."""
    cls = policy_class(name)
    if not supports(name, env_id):
        raise ValueError(f"policy {name!r} does not support {env_id}; it supports: "
                         f"{', '.join(supported_envs(name)) or 'no registered env'}")
    return cls(observation_space, action_space, env_params, **params)


def policy_for(env, name: str, **params) -> Policy:
    """Build policy ``name`` for a made env (``gymnasium.make``), from its spaces and ``policy_params()``."""
    return make_policy(name, env.spec.id, env.observation_space, env.action_space, env.unwrapped.policy_params(),
                       **params)
