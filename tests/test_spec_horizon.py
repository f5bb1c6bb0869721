"""``env.spec.max_episode_steps`` is the env's own horizon in steps, and ``gymnasium.make`` never cuts it.

The envs truncate themselves at ``horizon_s``; a registered ``TimeLimit`` would end the episodes of a user who
passes a longer ``horizon_s``, so the registered specs keep ``max_episode_steps=None`` and the env reports its
horizon through the spec that ``gymnasium.make`` attaches."""

import math

import gymnasium as gym
import pytest

import surg_envs  # noqa: F401  (registers the ids)
from surg_envs.registration import env_ids


@pytest.mark.parametrize("env_id", ["SurgEnvs/TrocarTeleop-v1", "SurgEnvs/BeatingHeart-v1"])
def test_spec_max_episode_steps_is_the_default_horizon(env_id):
    env = gym.make(env_id)
    u = env.unwrapped
    assert env.spec.max_episode_steps == math.ceil(u.horizon_s / u.control_dt - 1e-6) == u.max_episode_steps
    assert u.spec.max_episode_steps == u.max_episode_steps
    env.close()


def test_no_registered_time_limit_cuts_a_longer_horizon():
    for env_id in env_ids():
        assert gym.spec(env_id).max_episode_steps is None, env_id
    env = gym.make("SurgEnvs/TrocarTeleop-v1", horizon_s=0.3, control_freq=50)
    assert env.spec.max_episode_steps == 15
    assert "TimeLimit" not in str(env)
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, info = env.step(env.action_space.sample() * 0.0)
        steps += 1
        done = terminated or truncated
    assert (steps, info["termination_reason"]) == (15, "horizon")
    # a longer user horizon is reported, not cut, and gym.make(env.spec) adds a TimeLimit on that same step
    remade = gym.make(env.spec)
    assert remade.spec.max_episode_steps == 15 and remade.unwrapped.horizon_s == 0.3
    env.close()
    remade.close()
