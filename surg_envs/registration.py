"""Registers the suite's environments with Gymnasium under the ``SurgEnvs/`` namespace.

Each id carries a version suffix. When an env's behaviour changes, add a new version with the new defaults and
keep the old entry (and its kwargs) as it is, so results obtained with an old id stay reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym

NAMESPACE = "SurgEnvs"


@dataclass(frozen=True)
class EnvEntry:
    id: str
    entry_point: str
    description: str
    kwargs: dict = field(default_factory=dict)


ENVS: tuple[EnvEntry, ...] = (
    EnvEntry(
        id=f"{NAMESPACE}/TrocarTeleop-v0",
        entry_point="surg_envs.envs.trocar_teleop:TrocarTeleopEnv",
        description="Follow a surgeon's 4-DOF command through a compliant trocar while keeping the lateral "
                    "trocar force near zero; penetration depth unknown (Krupa et al.).",
    ),
    EnvEntry(
        id=f"{NAMESPACE}/BeatingHeart-v0",
        entry_point="surg_envs.envs.beating_heart:BeatingHeartEnv",
        description="Hold a tool at a fixed pose relative to a heart surface moving with respiration composed "
                    "with heartbeat in SE(3), with ventilator and ECG phase (Duindam & Sastry).",
    ),
)


def register_all() -> None:
    """Register every env in :data:`ENVS` (idempotent)."""
    for entry in ENVS:
        if entry.id not in gym.registry:
            gym.register(id=entry.id, entry_point=entry.entry_point, kwargs=dict(entry.kwargs))


def env_ids() -> list[str]:
    """All registered ``SurgEnvs/`` ids, sorted."""
    return sorted(k for k in gym.registry if k.startswith(NAMESPACE + "/"))


def describe(env_id: str) -> str:
    for entry in ENVS:
        if entry.id == env_id:
            return entry.description
    return ""
