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


def same_step_matches_next_step(env_id: str, kwargs: dict, actions, reward_atol: float = 1e-12):
    """Step a next-step and a same-step autoreset vector env of ``env_id`` (2 envs, seed 5) with the same
    ``actions`` up to the first episode end: same-step must return the ended envs' last observation and info as
    ``final_obs``/``final_info``, the rewards of the next-step env, and at once the observation the next-step env
    gives one step later (its reset). Returns ``(finals, nxt, same)``: the number of final observations compared
    (the caller asserts it is >= 1) and the two envs (open, the caller closes them)."""
    nxt = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    same = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode="same_step",
                        **kwargs)
    nxt.reset(seed=5)
    same.reset(seed=5)
    finals = 0
    for a in actions:
        o1, r1, te1, tr1, i1 = nxt.step(a)
        if (te1 | tr1).any():  # next-step mode: the following step is the reset; same-step returns it now
            o_reset, r_reset, *_ = nxt.step(a)
            ended = te1 | tr1
            assert (r_reset[ended] == 0).all()
            o2, r2, te2, tr2, i2 = same.step(a)
            np.testing.assert_allclose(r2, r1, rtol=0, atol=reward_atol)
            assert np.array_equal(i2["_final_obs"], ended)
            for i in np.flatnonzero(ended):
                np.testing.assert_array_equal(i2["final_obs"][i], o1[i])
                assert i2["final_info"]["termination_reason"][i] == i1["termination_reason"][i]
                np.testing.assert_array_equal(o2[i], o_reset[i])
                finals += 1
            break
        o2, *_ = same.step(a)
        np.testing.assert_array_equal(o2, o1)
    return finals, nxt, same
