"""Registry-wide conformance suite: every registered ``SurgEnvs/`` env is checked here, no list to edit."""

import copy
import pickle
import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

from surg_envs.registration import describe, env_ids

ENV_IDS = env_ids()
ROLLOUT_STEPS = 150


def _random_actions(env, n, seed):
    env.action_space.seed(seed)
    return [env.action_space.sample() for _ in range(n)]


def _rollout(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return np.array(out), np.array(rewards)


def test_registry_is_not_empty_and_versioned():
    assert "SurgEnvs/TrocarTeleop-v0" in ENV_IDS
    for env_id in ENV_IDS:
        assert re.fullmatch(r"SurgEnvs/[A-Za-z0-9]+-v\d+", env_id), env_id
        assert describe(env_id), f"{env_id} has no description"


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id)
    gym_check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env(env_id):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id)
    sb3_env_checker.check_env(env.unwrapped, warn=True)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_trajectory_different_seed_different(env_id, make):
    env_a, env_b = make(env_id), make(env_id)
    actions = _random_actions(env_a, 60, seed=3)
    obs_a, rew_a = _rollout(env_a, actions, seed=11)
    obs_b, rew_b = _rollout(env_b, actions, seed=11)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    obs_c, _ = _rollout(env_b, actions, seed=12)
    assert not np.array_equal(obs_a[: len(obs_c)], obs_c[: len(obs_a)])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reset_restores_start_state(env_id, make):
    env = make(env_id)
    obs0, _ = env.reset(seed=5)
    qpos0 = env.unwrapped.data.qpos.copy()
    for a in _random_actions(env, 30, seed=0):
        env.step(a)
    obs1, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs0, obs1)
    np.testing.assert_array_equal(qpos0, env.unwrapped.data.qpos)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("clone", ["pickle", "deepcopy"])
def test_pickle_and_deepcopy_round_trip(env_id, clone, make):
    env = make(env_id)
    env.reset(seed=1)
    actions = _random_actions(env, 20, seed=2)
    for a in actions[:10]:
        env.step(a)
    twin = pickle.loads(pickle.dumps(env)) if clone == "pickle" else copy.deepcopy(env)
    for a in actions[10:]:
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = twin.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
    twin.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec(env_id, mode):
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2,) + envs.single_observation_space.shape
    for _ in range(5):
        obs, rew, term, trunc, _ = envs.step(envs.action_space.sample())
    assert np.all(np.isfinite(obs)) and rew.shape == (2,)
    envs.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_subproc_vec_env(env_id):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # worker processes start fresh (forkserver): the "module:" prefix makes them import surg_envs
    venv = make_vec_env(f"surg_envs:{env_id}", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    obs = venv.reset()
    for _ in range(5):
        obs, rew, done, info = venv.step(np.array([venv.action_space.sample() for _ in range(2)]))
    assert obs.shape[0] == 2 and np.all(np.isfinite(obs))
    venv.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_random_rollout_observations_rewards_and_warnings(env_id, make):
    env = make(env_id)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    unwrapped = env.unwrapped
    for a in _random_actions(env, ROLLOUT_STEPS, seed=4):
        obs, reward, term, trunc, info = env.step(a)
        assert env.observation_space.contains(obs), obs
        assert np.all(np.isfinite(obs))
        terms, weights = info["reward_terms"], info["reward_weights"]
        assert set(terms) == set(weights)
        assert reward == pytest.approx(sum(weights[k] * terms[k] for k in terms), rel=1e-9, abs=1e-12)
        assert not info["sim_unstable"]
        assert int(unwrapped.data.warning.number.sum()) == 0, "MuJoCo raised a warning"
        if term or trunc:
            assert info["termination_reason"]
            obs, info = env.reset()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rgb_and_depth_rendering(env_id, make):
    env = make(env_id, render_mode="rgb_array", width=96, height=72)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (72, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 1.0, "rgb frame is constant"
    env_d = make(env_id, render_mode="depth_array", width=96, height=72)
    env_d.reset(seed=0)
    depth = env_d.render()
    assert depth.shape == (72, 96) and np.all(np.isfinite(depth))
    assert depth.max() > depth.min()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_actions(env_id, make):
    env = make(env_id)
    env.reset(seed=0)
    shape = env.action_space.shape
    for bad in (np.full(shape, np.nan), np.full(shape, np.inf)):
        with pytest.raises(ValueError, match="finite"):
            env.step(bad)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(shape[0] + 1))
    _, _, _, _, info = env.step(np.full(shape, 5.0, dtype=np.float32))
    assert info["n_clipped_actions"] == 1
    _, _, _, _, info = env.step(np.zeros(shape, dtype=np.float32))
    assert info["n_clipped_actions"] == 1


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_render_mode(env_id):
    with pytest.raises(ValueError, match="render_mode"):
        gym.make(env_id, render_mode="human-ish")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_unstable_simulation_is_flagged_not_nan(env_id, make, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo may log the warning to MUJOCO_LOG.TXT in the cwd: never the checkout
    env = make(env_id)
    obs, _ = env.reset(seed=0)
    data = env.unwrapped.data
    data.qvel[:] = 1e30  # corrupt the state: MuJoCo must detect it
    obs, reward, term, trunc, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert info["sim_unstable"] is True
    assert trunc and not term
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)


def _info_signature(info: dict) -> dict:
    """Keys with the type and shape of each value (what a dataset recorder stores per key)."""
    def sig(v):
        if isinstance(v, dict):
            return _info_signature(v)
        a = np.asarray(v)
        return (a.dtype.kind if a.dtype.kind != "i" else "f", a.shape)
    return {k: sig(v) for k, v in info.items()}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_info_has_the_same_keys_and_shapes_at_reset_every_step_and_unstable_step(env_id, make, tmp_path,
                                                                               monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = make(env_id)
    _, info0 = env.reset(seed=0)
    ref = _info_signature(info0)
    for a in _random_actions(env, 20, 0):
        _, _, term, trunc, info = env.step(a)
        assert _info_signature(info) == ref
        if term or trunc:
            _, info = env.reset(seed=1)
            assert _info_signature(info) == ref
    env.unwrapped.data.qvel[:] = 1e30
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert info["sim_unstable"] is True and info["is_success"] is False
    assert _info_signature(info) == ref


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_is_success_only_on_the_last_step(env_id, make):
    env = make(env_id, horizon_s=0.2)
    _, info = env.reset(seed=0)
    assert info["is_success"] is False
    while True:
        _, _, term, trunc, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        if term or trunc:
            break
        assert info["is_success"] is False
    assert isinstance(info["is_success"], bool)
    assert info["is_success"] == (trunc and info["termination_reason"] in ("horizon", "recording_end")
                                  and info.get("success", True))


def _doc_rows(doc: str) -> dict[str, str]:
    """``name -> index text`` from the ``| index | ``name`` ... |`` rows of a docstring's observation table."""
    rows = {}
    for line in doc.splitlines():
        m = re.match(r"\s*\|\s*([0-9]+(?:-[0-9]+)?)\s*\|\s*``([A-Za-z_0-9]+)``", line)
        if m:
            rows[m.group(2)] = m.group(1)
    return rows


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_docstring_observation_table_matches_the_declared_layout(env_id, make):
    from surg_envs.envs.obs_layout import ObsLayout

    for kwargs in ({}, {"privileged": True}):
        try:
            env = make(env_id, **kwargs)
        except TypeError:
            continue
        u = env.unwrapped
        rows = _doc_rows(type(u).__doc__ or "")
        layout = u.layout
        for name, sl in layout.slices.items():
            assert rows.get(name) == ObsLayout.index_text(sl), (
                f"{env_id}: docstring row for {name!r} says {rows.get(name)!r}, layout says "
                f"{ObsLayout.index_text(sl)!r}")
        assert u.policy_params()["obs_layout"] == layout.ranges()
        assert u.observation_space.shape == (layout.size,)
