"""Per-episode metrics for ``surg-envs evaluate``: a recorder per env family, named in the env's registration row."""

from __future__ import annotations

from surg_envs.metrics.base import EpisodeRecorder
from surg_envs.registration import entry, load_object


def recorder_for(env_id: str) -> type[EpisodeRecorder]:
    """The recorder class named in the env's row (``EnvEntry.recorder``); the generic one for other ids."""
    e = entry(env_id)
    return EpisodeRecorder if e is None else load_object(e.recorder)
