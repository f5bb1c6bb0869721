"""Stable-Baselines3 ``VecEnv`` over a suite's native vector env (``surg_envs/vector/``), so SB3 trains on N envs
stepped by one ``mujoco.rollout`` call instead of N processes or N Python envs.

Plain SB3 use::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    from agents.vec_adapter import make_native_vec_env

    venv = VecMonitor(make_native_vec_env("SurgEnvs/TrocarTeleop-v1", n_envs=16, seed=0))
    PPO("MlpPolicy", venv).learn(100_000)

The native env runs in Gymnasium's same-step autoreset mode, which is SB3's convention: when env ``i`` ends, the
returned observation is already the next episode's first, ``infos[i]["terminal_observation"]`` holds the last one
and ``infos[i]["TimeLimit.truncated"]`` says whether it ended by truncation. ``infos[i]`` carries the final step's
scalar ``info`` entries when env ``i`` ended and ``info_keys`` (default ``is_success`` and ``cost``) on every step
(building a full dict per env per step would cost more than the physics).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

DEFAULT_INFO_KEYS = ("is_success", "cost")


def make_native_vec_env(env_id: str, n_envs: int, seed: int | None = 0, env_kwargs: dict | None = None,
                        nthread: int | None = None, info_keys=DEFAULT_INFO_KEYS) -> NativeVecEnv:
    """``gymnasium.make_vec(env_id, n_envs, "vector_entry_point")`` in same-step autoreset mode, wrapped for SB3
    and seeded (env ``i`` gets ``seed + i``, as SB3's ``make_vec_env`` does)."""
    import surg_envs  # noqa: F401  (registers the ids)

    kwargs = dict(env_kwargs or {}, autoreset_mode="same_step")
    if nthread is not None:
        kwargs["nthread"] = nthread
    venv = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", **kwargs)
    adapter = NativeVecEnv(venv, info_keys=info_keys)
    if seed is not None:
        adapter.seed(seed)
    return adapter


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` over a Gymnasium ``VectorEnv`` in same-step autoreset mode.

    ``env_time_s`` accumulates the wall time spent inside the vector env's ``step``/``reset`` (the rest of a
    training run is SB3's own: policy inference, buffers, updates).
    """

    def __init__(self, venv: gym.vector.VectorEnv, info_keys=DEFAULT_INFO_KEYS):
        mode = venv.metadata.get("autoreset_mode")
        if mode != gym.vector.AutoresetMode.SAME_STEP:
            raise ValueError(f"venv must use autoreset_mode='same_step' (SB3's convention), got {mode}")
        self.venv = venv
        self.info_keys = tuple(info_keys)
        self.env_time_s = 0.0
        self._actions = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def reset(self):
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        t0 = time.perf_counter()
        obs, _ = self.venv.reset(seed=seeds, options=self._options[0] if self._options[0] else None)
        self.env_time_s += time.perf_counter() - t0
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs, *self.action_space.shape)

    def step_wait(self):
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        self.env_time_s += time.perf_counter() - t0
        dones = terminated | truncated
        infos = [{k: _item(info[k][i]) for k in self.info_keys if k in info} for i in range(self.num_envs)]
        if dones.any():
            final_info = info["final_info"]
            final_obs = info["final_obs"]
            scalar = [k for k, v in final_info.items() if not k.startswith("_") and isinstance(v, np.ndarray)
                      and v.ndim == 1 and v.dtype != object]
            for i in np.flatnonzero(dones):
                d = infos[i]
                d.update({k: _item(final_info[k][i]) for k in scalar})
                d["termination_reason"] = final_info["termination_reason"][i]
                d["terminal_observation"] = final_obs[i]
                d["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None):
        base = getattr(self.venv, "template", None) or self.venv
        return [getattr(base, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        raise AttributeError("the native vector env's attributes are shared by all envs and cannot be set per env")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        base = getattr(self.venv, "template", None) or self.venv
        return [getattr(base, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def _item(v):
    return v.item() if isinstance(v, np.generic) else v
