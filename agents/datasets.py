"""``surg-envs collect``: Minari datasets of a policy's episodes (a reference controller or a trained agent).

A dataset is a plain `Minari <https://minari.farama.org>`_ dataset (needs the ``datasets`` extra:
``pip install 'surg-envs[datasets]'``), stored where Minari stores datasets (``$MINARI_DATASETS_PATH``, default
``~/.minari/datasets``). Each episode holds the observations (T+1), actions, rewards, terminations, truncations
(T) and the env's ``info`` at reset and at every step (T+1); episode ``i`` is reset with seed ``seed + i``, which
Minari keeps in the episode's metadata. The dataset's metadata holds Minari's own keys (the env spec with its
kwargs, spaces, ``algorithm_name`` = the policy name) and a ``surg_envs`` key with the policy name and parameters,
the env kwargs, the seeds, the package versions, the machine and the git commit::

    import minari
    ds = minari.load_dataset("surgenvs/trocar-hybrid_ls-v0")
    env = ds.recover_environment()          # gymnasium.make(the recorded spec, kwargs included)
    ds.storage.metadata["surg_envs"]["policy"]

The actions are cast to the action space's dtype before they are applied, so the recorded actions are exactly
those the env received and :func:`replay_errors` reproduces the recorded observations bit for bit.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import time
import warnings
from collections.abc import Callable, Mapping

import numpy as np

from surg_envs.results import machine_info, package_versions, provenance, to_jsonable

DATASET_ID = re.compile(r"^[A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+-v\d+$")


class DatasetError(ValueError):
    pass


def require_minari(what: str = "datasets"):
    """Import Minari (and check its HDF5 and collection dependencies) or raise a one-line ``DatasetError``."""
    import importlib.util

    missing = [m for m in ("minari", "h5py", "jax") if importlib.util.find_spec(m) is None]
    if missing:
        raise DatasetError(f"{what} need the datasets extra (missing {', '.join(missing)}): "
                           f"pip install 'surg-envs[datasets]'")
    import minari

    return minari


def check_dataset_id(dataset_id: str) -> str:
    if not isinstance(dataset_id, str) or not DATASET_ID.match(dataset_id):
        raise DatasetError(f"--dataset-id must look like NAMESPACE/NAME-vK (e.g. surgenvs/trocar-hybrid_ls-v0), "
                           f"got {dataset_id!r}")
    return dataset_id


def local_dataset_ids() -> list[str]:
    minari = require_minari()
    return sorted(minari.list_local_datasets())


def load(dataset_id: str):
    """``minari.load_dataset`` with a one-line error listing the local datasets."""
    minari = require_minari()
    ids = local_dataset_ids()
    if dataset_id not in ids:
        from minari.storage.datasets_root_dir import get_dataset_path

        root = os.path.dirname(str(get_dataset_path()).rstrip("/"))
        raise DatasetError(f"no local Minari dataset {dataset_id!r} under {root} "
                           f"(MINARI_DATASETS_PATH); local datasets: {', '.join(ids) or 'none'}")
    return minari.load_dataset(dataset_id)


@contextlib.contextmanager
def datasets_path(path: str | os.PathLike | None):
    """Temporarily point Minari at ``path`` (``MINARI_DATASETS_PATH``); ``None`` leaves it as it is."""
    if path is None:
        yield
        return
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def reference_policy_factory(name: str, policy_kwargs: Mapping | None = None) -> Callable:
    """``env -> policy`` for a registered policy name."""
    from baselines import registry

    return lambda env: registry.policy_for(env, name, **dict(policy_kwargs or {}))


def collect(env_id: str, make_policy: Callable, dataset_id: str, *, episodes: int, seed: int = 0,
            env_kwargs: Mapping | None = None, policy_name: str = "", overwrite: bool = False,
            progress: bool = True, description: str | None = None):
    """Record ``episodes`` episodes of ``make_policy(env)`` on ``env_id`` as the Minari dataset ``dataset_id``.

    Returns the ``MinariDataset``. ``DatasetError`` (one line) for a malformed id, an existing dataset without
    ``overwrite`` or a missing extra.
    """
    import gymnasium as gym

    minari = require_minari()
    from minari import DataCollector

    check_dataset_id(dataset_id)
    if int(episodes) < 1:
        raise DatasetError(f"--episodes must be a positive integer, got {episodes}")
    if dataset_id in local_dataset_ids():
        if not overwrite:
            raise DatasetError(f"dataset {dataset_id!r} already exists; pass --overwrite to replace it or choose "
                               f"another version (-vK)")
        minari.delete_dataset(dataset_id)
    env_kwargs = dict(env_kwargs or {})
    inner = gym.make(env_id, **env_kwargs)
    policy = make_policy(inner)
    env = DataCollector(inner, record_infos=True)
    dtype = env.action_space.dtype
    log = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    t0 = time.perf_counter()
    steps = 0
    try:
        for i in range(int(episodes)):
            obs, _ = env.reset(seed=seed + i)
            policy.reset(seed=seed + i)
            ret, n = 0.0, 0
            while True:
                action = np.asarray(policy.act(obs), dtype=dtype)
                obs, reward, terminated, truncated, info = env.step(action)
                ret += float(reward)
                n += 1
                if terminated or truncated:
                    break
            steps += n
            elapsed = time.perf_counter() - t0
            left = elapsed / (i + 1) * (episodes - i - 1)
            log(f"[collect {i + 1}/{episodes}] {env_id} {policy_name}: seed {seed + i}, {n} steps, return "
                f"{ret:.4g}, {info.get('termination_reason', '') or ('terminated' if terminated else 'truncated')}"
                f"; {elapsed:.0f} s elapsed, ~{left:.0f} s left")
        params = to_jsonable(dict(getattr(policy, "params", {}) or {}))
        with warnings.catch_warnings():  # Minari asks for an author e-mail and an eval env: none to give
            warnings.filterwarnings("ignore", category=UserWarning, module=r"minari\.")
            ds = env.create_dataset(dataset_id=dataset_id, algorithm_name=policy_name or "unknown",
                                    author="surg-envs collect",
                                    description=description or f"{episodes} episodes of policy {policy_name!r} "
                                                               f"on {env_id} (env kwargs {env_kwargs}), seeds "
                                                               f"{seed}..{seed + episodes - 1}, recorded by "
                                                               f"surg-envs collect")
    finally:
        env.close()
    ds.storage.update_metadata({"surg_envs": {
        "env_id": env_id, "env_kwargs": to_jsonable(env_kwargs),
        "policy": {"name": policy_name, "params": params},
        "seed": seed, "seeds": [seed + i for i in range(int(episodes))],
        "versions": package_versions(), "machine": machine_info(),
        "provenance": provenance(seeds=[seed + i for i in range(int(episodes))],
                                 config={"env_id": env_id, "env_kwargs": to_jsonable(env_kwargs),
                                         "policy": policy_name})}})
    log(f"[collect] {dataset_id}: {episodes} episodes, {steps:,} steps in {time.perf_counter() - t0:.1f} s")
    return minari.load_dataset(dataset_id)


def surg_envs_metadata(ds) -> dict:
    """The ``surg_envs`` provenance block of a dataset recorded by :func:`collect` (empty for other datasets)."""
    return dict(ds.storage.metadata.get("surg_envs") or {})


def replay_errors(ds, episode_indices=None) -> list[float]:
    """Re-run each episode's actions in ``ds.recover_environment()`` from the episode's recorded seed; the max
    absolute difference between replayed and recorded observations, one value per episode (0.0: exact)."""
    env = ds.recover_environment()
    errors = []
    try:
        for ep in ds.iterate_episodes(episode_indices):
            seed = ds.storage.get_episode_metadata([ep.id])
            seed = next(iter(seed)).get("seed")
            obs, _ = env.reset(seed=None if seed is None else int(seed))
            err = float(np.max(np.abs(obs - ep.observations[0])))
            for t, action in enumerate(ep.actions):
                obs, *_ = env.step(action)
                err = max(err, float(np.max(np.abs(obs - ep.observations[t + 1]))))
            errors.append(err)
    finally:
        env.close()
    return errors


def transitions(ds, n_episodes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(observations, actions) of the first ``n_episodes`` episodes (all if None): the observation each action
    was taken on, concatenated in episode order."""
    total = ds.total_episodes
    if n_episodes is not None and not 1 <= int(n_episodes) <= total:
        raise DatasetError(f"the dataset has {total} episodes; asked for {n_episodes}")
    idx = list(range(total if n_episodes is None else int(n_episodes)))
    obs, act = [], []
    for ep in ds.iterate_episodes(idx):
        obs.append(np.asarray(ep.observations[:-1], dtype=np.float32))
        act.append(np.asarray(ep.actions, dtype=np.float32))
    return np.concatenate(obs), np.concatenate(act)
