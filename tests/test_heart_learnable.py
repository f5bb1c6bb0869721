"""BeatingHeart-v2's learnable reward and the initial-offset curriculum (env behaviour only, no training)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import surg_envs  # noqa: F401
from baselines.registry import policy_for

V0, V2 = "SurgEnvs/BeatingHeart-v0", "SurgEnvs/BeatingHeart-v2"


def _feedback_rollout(env_id, steps=400, **kwargs):
    env = gym.make(env_id, horizon_s=steps / 100.0, **kwargs)
    pol = policy_for(env.unwrapped, "heart_feedback")
    pol.reset(seed=0)
    obs, _ = env.reset(seed=3)
    rewards, infos = [], []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(pol.act(obs))
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    env.close()
    return np.array(rewards), infos


def test_v2_reward_is_order_one_at_the_feedback_operating_point_and_log_of_eq12():
    rewards, infos = _feedback_rollout(V2)
    assert len(rewards) == 400
    tail = rewards[100:]  # after the initial offset is removed
    assert -1.5 < tail.mean() < -0.05
    for r, info in zip(rewards, infos):
        assert r == pytest.approx(-(math.log1p(info["J_tran"]) + math.log1p(info["J_rot"])), rel=1e-9, abs=1e-12)
    # v0 keeps Eq. 12's -J exactly
    rewards0, infos0 = _feedback_rollout(V0, steps=50)
    assert rewards0 == pytest.approx([-i["J"] for i in infos0], rel=1e-9)


def test_v2_termination_costs_the_log_reward_at_the_runaway_distance_for_the_steps_left():
    env = gym.make(V2, horizon_s=1.0, initial_offset_m=0.0, initial_offset_deg=0.0)
    env.reset(seed=0)
    action = np.zeros(6, dtype=np.float32)
    action[3] = 1.0  # full linear acceleration along x: runs away
    for _ in range(100):
        _, r, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert term and info["termination_reason"] == "runaway"
    steps_left = round((1.0 - info["time_s"]) / 0.01)
    assert steps_left > 0
    expected = steps_left * math.log1p(0.5 * 1e6 * 0.05**2)
    assert -r == pytest.approx(expected + math.log1p(info["J_tran"]) + math.log1p(info["J_rot"]), rel=1e-9)
    env.close()


def _start_errors(**kwargs):
    env = gym.make(V2, **kwargs)
    out = []
    env.reset(seed=0)
    for _ in range(6):
        _, info = env.reset()
        out.append((info["position_error_mm"], info["orientation_error_deg"]))
    env.close()
    return np.array(out)


def test_offset_curriculum_grows_the_start_offsets_linearly_to_the_full_range():
    full = _start_errors()
    cur = _start_errors(offset_curriculum_episodes=20)  # episodes 2..7 of 20: fraction 0.1 .. 0.35
    env = gym.make(V2, offset_curriculum_episodes=4).unwrapped
    fractions = []
    for _ in range(6):
        fractions.append(env.offset_fraction())
        env.reset(seed=len(fractions))
    assert fractions == pytest.approx([0.25, 0.5, 0.75, 1.0, 1.0, 1.0])
    assert gym.make(V2).unwrapped.offset_fraction() == 1.0
    # same random draws, scaled: the curriculum's offsets are its fraction of the full ones
    for k, (f_pos, f_rot) in enumerate(full):
        frac = (k + 2) / 20
        assert cur[k, 1] == pytest.approx(frac * f_rot, rel=1e-3, abs=1e-3)
        assert cur[k, 0] < 0.5 * f_pos + 0.2
    assert full[:, 1].max() > 2.0  # the full offsets are not small


def test_bad_learnable_arguments_are_refused_in_one_line():
    with pytest.raises(ValueError, match="reward_form"):
        gym.make(V2, reward_form="exp")
    with pytest.raises(ValueError, match="offset_curriculum_episodes"):
        gym.make(V2, offset_curriculum_episodes=-1)
