"""Trajectories of the single env and of its vector env, recorded the same way, for the bit-for-bit vector tests."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

FIELDS = ("obs", "reward", "terminated", "truncated", "reason")


def single_trajectories(env_id, kwargs, seeds, actions, info_keys):
    """Each env alone (env ``i`` seeded ``seeds[i]``), stepped like a next-step autoreset vector env; one dict of
    arrays per env: the fields, the end reason and the ``info_keys``."""
    out = []
    for i, seed in enumerate(seeds):
        env = gym.make(env_id, **kwargs).unwrapped
        obs, info = env.reset(seed=seed)
        rec = {k: [] for k in (*FIELDS, *info_keys)}
        rec["obs"].append(obs)
        need = False
        for a in actions[:, i]:
            if need:
                obs, info = env.reset()
                r, te, tr, need = 0.0, False, False, False
            else:
                obs, r, te, tr, info = env.step(a)
                need = te or tr
            for k, v in zip(FIELDS, (obs, r, te, tr, info.get("termination_reason", ""))):
                rec[k].append(v)
            for k in info_keys:
                rec[k].append(info[k])
        env.close()
        out.append({k: np.asarray(v) for k, v in rec.items()})
    return out


def vector_trajectory(env_id, kwargs, seed, actions, info_keys, **vec_kwargs):
    """The vector env (``num_envs = actions.shape[1]``) reset with ``seed`` and stepped with ``actions``; returns the
    env (still open) and a dict of arrays ``(steps, num_envs, ...)``."""
    venv = gym.make_vec(env_id, num_envs=actions.shape[1], vectorization_mode="vector_entry_point", **kwargs,
                        **vec_kwargs)
    obs, _ = venv.reset(seed=seed)
    got = {k: [] for k in (*FIELDS, *info_keys)}
    got["obs"].append(obs)
    for a in actions:
        obs, r, te, tr, info = venv.step(a)
        for k, v in zip(FIELDS, (obs, r, te, tr, info["termination_reason"])):
            got[k].append(v)
        for k in info_keys:
            got[k].append(info[k])
    return venv, {k: np.asarray(v) for k, v in got.items()}
