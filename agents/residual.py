"""Residual RL on top of a reference controller (``surg-envs train ... --residual-on POLICY``).

The agent does not act alone: a reference controller from :mod:`baselines.registry` (the *base*, e.g.
``hybrid_ls`` on the trocar or ``duindam_sastry`` on the heart) runs on every observation, and the agent's action
is a correction added to the base's action (Johannink et al., "Residual Reinforcement Learning for Robot
Control", ICRA 2019)::

    a_t = clip(a_base(o_t) + scale * a_res_t, low, high)          (the env's action bounds, [-1, 1])

``a_res_t`` is the agent's action in ``[-1, 1]`` and ``scale`` (``--residual-scale``, default
:data:`DEFAULT_SCALE`) is the largest correction as a fraction of the action range, so the residual can move each
action component by at most ``scale`` (in the env's normalised action units) before clipping. An agent that outputs
zero reproduces the base exactly.

The agent observes ``[o_t, a_base(o_t)]``: the env's observation followed by the base action it is correcting
(the base may hold internal state the observation lacks, e.g. ``hybrid_ls``'s least-squares depth estimate, whose
effect the agent then sees). The base sees only the env's observation and ``policy_params()``, as everywhere in the
suite, and is reset with the episode's seed, so a trained residual agent evaluated with ``--policy sb3:DIR``
(:class:`ResidualController`, used by :class:`agents.sb3_policy.SB3Policy`) acts exactly as during training.

Memory (``--residual-memory BLOCK[,BLOCK] [--residual-memory-steps K]``, off by default): the agent's input is
``[o_t, a_base(o_t), m]`` where ``m`` is the mean of the named observation blocks (``policy_params()["obs_layout"]``
names, e.g. ``ft_force,ft_torque`` on the trocar) over the episode's first ``K`` observations (the running mean
until ``K`` are seen), then held. A memoryless policy cannot see what the start of the episode showed: on the
trocar the F/T reading at rest is the sensor's bias (plus noise), which the force loop hides afterwards.

What a run records (``run.json`` and ``config.yml``, key ``residual``): the base policy's name, its parameters
(defaults filled in), the scale, the env kwargs the base needs (merged into the run's env kwargs) and, with
memory, ``memory`` (``{"blocks": [...], "steps": K}``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import gymnasium as gym
import numpy as np

DEFAULT_SCALE = 0.1
DEFAULT_MEMORY_STEPS = 10


class ResidualError(ValueError):
    pass


def residual_spec(env_id: str, policy: str, params: Mapping | None = None, scale: float = DEFAULT_SCALE,
                  memory: Sequence[str] | None = None, memory_steps: int = DEFAULT_MEMORY_STEPS) -> dict:
    """The ``residual`` record of a run: checks the base policy's name, its env support, the scale and the memory
    blocks (one-line :class:`ResidualError` otherwise) and fills in the base's default parameters and needed env
    kwargs."""
    from baselines import registry

    try:
        cls = registry.policy_class(policy)
    except ValueError as e:
        raise ResidualError(f"--residual-on: {e}") from None
    if not registry.supports(policy, env_id):
        raise ResidualError(f"--residual-on: policy {policy!r} does not support {env_id}; it supports: "
                            f"{', '.join(registry.supported_envs(policy)) or 'no registered env'}")
    params = dict(params or {})
    unknown = sorted(set(params) - set(cls.defaults))
    if unknown:
        raise ResidualError(f"--residual-policy-kwargs: policy {policy!r} has no parameter(s) {unknown}; valid: "
                            f"{sorted(cls.defaults)}")
    scale = float(scale)
    if not (0.0 < scale <= 2.0):
        raise ResidualError(f"--residual-scale must be in (0, 2] (fraction of the action range), got {scale}")
    spec = {"policy": policy, "params": {**dict(cls.defaults), **params}, "scale": scale,
            "env_kwargs": registry.env_kwargs_for(policy, env_id)}
    if memory:
        spec["memory"] = _memory_spec(env_id, spec["env_kwargs"], memory, memory_steps)
    return spec


def _memory_spec(env_id: str, env_kwargs: Mapping, blocks: Sequence[str], steps) -> dict:
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or not 1 <= steps <= 100_000:
        raise ResidualError(f"--residual-memory-steps must be an integer in [1, 100000], got {steps!r}")
    env = gym.make(env_id, **dict(env_kwargs))
    layout = env.unwrapped.policy_params()["obs_layout"]
    env.close()
    unknown = [b for b in blocks if b not in layout]
    if unknown or not blocks:
        raise ResidualError(f"--residual-memory: {env_id} has no observation block(s) {unknown or list(blocks)}; "
                            f"valid: {', '.join(layout)}")
    return {"blocks": list(dict.fromkeys(blocks)), "steps": int(steps)}


class ResidualController:
    """The base policy plus the composition rule, shared by training (:class:`ResidualWrapper`) and evaluation
    (:class:`agents.sb3_policy.SB3Policy`).

    ``base_action(obs)`` runs the base once (call it once per env step, in order: the base may be stateful);
    ``agent_observation(obs, a_base)`` is what the agent sees (call it once per step too: with memory it averages
    the episode's first observations); ``combine(a_base, a_res)`` is the action sent."""

    def __init__(self, spec: Mapping, env_id: str, observation_space, action_space, env_params: Mapping | None):
        from baselines import registry

        self.spec = dict(spec)
        self.scale = float(spec["scale"])
        self.low = np.asarray(action_space.low, dtype=np.float64)
        self.high = np.asarray(action_space.high, dtype=np.float64)
        try:
            self.base = registry.make_policy(spec["policy"], env_id, observation_space, action_space, env_params,
                                             **dict(spec.get("params") or {}))
        except ValueError as e:
            raise ResidualError(f"residual base {spec['policy']!r}: {e}") from None
        memory = spec.get("memory") or {}
        layout = dict((env_params or {}).get("obs_layout") or {})
        missing = [b for b in memory.get("blocks", ()) if b not in layout]
        if missing:
            raise ResidualError(f"residual memory: the env has no observation block(s) {missing}; valid: "
                                f"{', '.join(layout)}")
        self.memory_index = np.concatenate([np.arange(*layout[b]) for b in memory["blocks"]]) if memory else None
        self.memory_steps = int(memory.get("steps", 1))
        self._sum, self._seen = None, 0

    def reset(self, seed: int | None) -> None:
        self.base.reset(seed=seed)
        self._sum, self._seen = None, 0

    def base_action(self, obs) -> np.ndarray:
        a = np.asarray(self.base.act(obs), dtype=np.float64)
        return np.clip(a, self.low, self.high)

    def agent_observation(self, obs, a_base) -> np.ndarray:
        parts = [np.asarray(obs, dtype=np.float32), np.asarray(a_base, dtype=np.float32)]
        if self.memory_index is not None:
            if self._seen < self.memory_steps:
                block = np.asarray(obs, dtype=np.float64)[self.memory_index]
                self._sum = block if self._sum is None else self._sum + block
                self._seen += 1
            parts.append((self._sum / self._seen).astype(np.float32))
        return np.concatenate(parts)

    def observation_space(self, observation_space, action_space) -> gym.spaces.Box:
        """What the agent sees: :func:`agent_observation_space` plus the memory blocks' bounds."""
        space = agent_observation_space(observation_space, action_space)
        if self.memory_index is None:
            return space
        low = np.concatenate([space.low, observation_space.low[self.memory_index]]).astype(np.float32)
        high = np.concatenate([space.high, observation_space.high[self.memory_index]]).astype(np.float32)
        return gym.spaces.Box(low, high, dtype=np.float32)

    def combine(self, a_base, a_res) -> np.ndarray:
        a_res = np.clip(np.asarray(a_res, dtype=np.float64), -1.0, 1.0)
        return np.clip(a_base + self.scale * a_res, self.low, self.high).astype(np.float32)


def agent_observation_space(observation_space, action_space) -> gym.spaces.Box:
    """``[observation, base action]`` bounds."""
    low = np.concatenate([observation_space.low, action_space.low]).astype(np.float32)
    high = np.concatenate([observation_space.high, action_space.high]).astype(np.float32)
    return gym.spaces.Box(low, high, dtype=np.float32)


class ResidualWrapper(gym.Wrapper):
    """The env as the residual agent sees it: observation ``[o, a_base(o)]`` (plus the memory, if any), action
    ``a_res`` in ``[-1, 1]`` (the env's action shape), the env's reward. ``info["base_action"]`` and
    ``info["residual_action"]`` hold the two parts of the action sent. Episode seeds: the base is reset with the
    ``reset`` seed; unseeded resets draw the base's seed from a generator seeded by the first seeded reset (the
    env's own ``np_random`` is left alone)."""

    def __init__(self, env: gym.Env, spec: Mapping):
        super().__init__(env)
        self.controller = ResidualController(spec, env.spec.id, env.observation_space, env.action_space,
                                             env.unwrapped.policy_params())
        self.observation_space = self.controller.observation_space(env.observation_space, env.action_space)
        self.action_space = gym.spaces.Box(-1.0, 1.0, env.action_space.shape, dtype=np.float32)
        self._seeds = np.random.default_rng()
        self._a_base = None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
            base_seed = seed
        else:
            base_seed = int(self._seeds.integers(2**31))
        self.controller.reset(base_seed)
        self._a_base = self.controller.base_action(obs)
        return self.controller.agent_observation(obs, self._a_base), info

    def step(self, action):
        a_base = self._a_base
        a = self.controller.combine(a_base, action)
        obs, reward, terminated, truncated, info = self.env.step(a)
        info = dict(info, base_action=a_base.astype(np.float32), residual_action=a - a_base.astype(np.float32))
        self._a_base = self.controller.base_action(obs)
        return self.controller.agent_observation(obs, self._a_base), reward, terminated, truncated, info
