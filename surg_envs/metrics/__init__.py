"""Per-episode metrics for ``surg-envs evaluate``: a recorder per env family, chosen by env id."""

from __future__ import annotations

from surg_envs.metrics.base import EpisodeRecorder
from surg_envs.metrics.heart import HeartRecorder
from surg_envs.metrics.trocar import TrocarRecorder

_RECORDERS: dict[str, type[EpisodeRecorder]] = {"SurgEnvs/TrocarTeleop": TrocarRecorder,
                                                "SurgEnvs/BeatingHeart": HeartRecorder}


def recorder_for(env_id: str) -> type[EpisodeRecorder]:
    """The recorder class for an env id (its name without the version); the generic one otherwise."""
    base = env_id.rsplit("-v", 1)[0]
    return _RECORDERS.get(base, EpisodeRecorder)


def register_recorder(env_name: str, cls: type[EpisodeRecorder]) -> None:
    """Attach a recorder to an env name without version, e.g. ``"SurgEnvs/BeatingHeart"``."""
    _RECORDERS[env_name] = cls
