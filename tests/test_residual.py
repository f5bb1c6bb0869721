"""Residual RL (agents/residual.py): the composition rule, train/evaluate consistency, what a run records, errors."""

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.residual import ResidualWrapper, residual_spec  # noqa: E402
from baselines import registry  # noqa: E402
from surg_envs.app.cli import main  # noqa: E402
from surg_envs.evaluation import evaluate  # noqa: E402

ENV_ID = "SurgEnvs/TrocarTeleop-v1"
SHORT = {"horizon_s": 0.5}


def test_zero_residual_reproduces_the_base_and_a_residual_is_added_scaled_and_clipped():
    spec = residual_spec(ENV_ID, "hybrid_ls", scale=0.25)
    env = gym.make(ENV_ID, **SHORT)
    wrapped = ResidualWrapper(gym.make(ENV_ID, **SHORT), spec)
    base = registry.policy_for(env, "hybrid_ls")
    obs, _ = env.reset(seed=3)
    base.reset(seed=3)
    wobs, _ = wrapped.reset(seed=3)
    n = env.action_space.shape[0]
    assert wrapped.observation_space.shape == (env.observation_space.shape[0] + n,)
    for _ in range(20):
        a = base.act(obs)
        np.testing.assert_array_equal(wobs[:-n], obs)
        np.testing.assert_allclose(wobs[-n:], a, atol=1e-7)  # the agent sees the base action it corrects
        obs, r, *_ = env.step(a)
        wobs, wr, *_, info = wrapped.step(np.zeros(n, np.float32))
        assert wr == r
    # a full residual moves each component by `scale`, and the sum is clipped to the env's bounds
    ctl = wrapped.controller
    a_base = np.array([0.0, 0.9, -0.9, 0.5, -0.1, 0.0])
    np.testing.assert_allclose(ctl.combine(a_base, np.ones(n)), [0.25, 1.0, -0.65, 0.75, 0.15, 0.25], atol=1e-6)
    np.testing.assert_allclose(ctl.combine(a_base, -3 * np.ones(n)), [-0.25, 0.65, -1.0, 0.25, -0.35, -0.25],
                               atol=1e-6)
    _, _, _, _, info = wrapped.step(np.ones(n, np.float32))
    np.testing.assert_allclose(info["residual_action"], np.clip(info["base_action"] + 0.25, -1, 1)
                               - info["base_action"], atol=1e-6)


def test_train_records_the_base_and_sb3_evaluation_acts_as_in_training(tmp_path, capsys):
    out = tmp_path / "res"
    code = main(["train", "--env", ENV_ID, "--algo", "ppo", "--timesteps", "256", "--n-envs", "1", "--out",
                 str(out), "--env-kwargs", json.dumps(SHORT), "--residual-on", "hybrid_ls", "--residual-scale",
                 "0.3", "--residual-policy-kwargs", '{"k": 0.002}', "--quiet"])
    assert code == 0, capsys.readouterr().err
    run = json.loads((out / "run.json").read_text())
    assert run["residual"]["policy"] == "hybrid_ls" and run["residual"]["scale"] == 0.3
    assert run["residual"]["params"]["k"] == 0.002 and "forgetting" in run["residual"]["params"]

    from agents.sb3_policy import SB3Policy

    def factory(env):
        return SB3Policy(env.observation_space, env.action_space, env.unwrapped.policy_params(), run_dir=str(out),
                         env_id=ENV_ID)

    # the same episode run through the training wrapper with the model's deterministic actions
    pol = factory(gym.make(ENV_ID, **SHORT))
    wrapped = ResidualWrapper(gym.make(ENV_ID, **SHORT), run["residual"])
    obs, _ = wrapped.reset(seed=7)
    total, done = 0.0, False
    while not done:
        a = pol._agent_act(obs)
        obs, r, term, trunc, _ = wrapped.step(a)
        total += r
        done = term or trunc
    res = evaluate(ENV_ID, factory, episodes=1, seed=7, env_kwargs=SHORT, progress=False, keep_traces=0)
    assert res["per_episode"][0]["metrics"]["episode_return"] == pytest.approx(total, abs=1e-9)
    assert res["policy"]["params"]["residual"]["policy"] == "hybrid_ls"
    # and it differs from the base alone (the residual is applied)
    base = evaluate(ENV_ID, lambda env: registry.policy_for(env, "hybrid_ls", k=0.002), episodes=1, seed=7,
                    env_kwargs=SHORT, progress=False, keep_traces=0)
    assert base["per_episode"][0]["metrics"]["episode_return"] != pytest.approx(total, abs=1e-9)


@pytest.mark.parametrize("argv, message", [
    (["--residual-on", "nope"], "unknown policy 'nope'"),
    (["--residual-on", "duindam_sastry"], "does not support SurgEnvs/TrocarTeleop-v1"),
    (["--residual-on", "hybrid_ls", "--residual-scale", "0"], "--residual-scale must be in (0, 2]"),
    (["--residual-on", "hybrid_ls", "--residual-policy-kwargs", '{"gain": 1}'], "has no parameter(s) ['gain']"),
    (["--residual-policy-kwargs", '{"k": 1}'], "needs --residual-on"),
    (["--residual-memory", "ft_force"], "--residual-memory needs --residual-on"),
    (["--residual-on", "hybrid_ls", "--residual-memory", "ft_force,bias"], "has no observation block(s) ['bias']"),
    (["--residual-on", "hybrid_ls", "--residual-memory", "ft_force", "--residual-memory-steps", "0"],
     "--residual-memory-steps must be an integer in [1, 100000]"),
    (["--residual-on", "hybrid_ls", "--residual-memory-steps", "3"], "needs --residual-memory"),
])
def test_residual_errors_are_one_line(argv, message, tmp_path, capsys):
    assert main(["train", "--env", ENV_ID, "--algo", "ppo", "--out", str(tmp_path / "r"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_memory_appends_the_mean_of_the_first_k_readings_and_holds_it_in_training_and_evaluation(tmp_path, capsys):
    """``--residual-memory ft_force,ft_torque --residual-memory-steps 3``: the agent's input ends with the mean of
    the episode's first 3 F/T readings (the bias at rest), held afterwards; sb3:DIR rebuilds it."""
    kw = {**SHORT, "ft_force_noise_std": 0.2, "ft_bias_random_std": 0.5}
    out = tmp_path / "mem"
    code = main(["train", "--env", ENV_ID, "--algo", "ppo", "--timesteps", "256", "--n-envs", "1", "--out",
                 str(out), "--env-kwargs", json.dumps(kw), "--residual-on", "hybrid_ls", "--residual-memory",
                 "ft_force,ft_torque", "--residual-memory-steps", "3", "--quiet"])
    assert code == 0, capsys.readouterr().err
    run = json.loads((out / "run.json").read_text())
    assert run["residual"]["memory"] == {"blocks": ["ft_force", "ft_torque"], "steps": 3}

    env = gym.make(ENV_ID, **kw)
    wrapped = ResidualWrapper(gym.make(ENV_ID, **kw), run["residual"])
    n_obs, n_act = env.observation_space.shape[0], env.action_space.shape[0]
    assert wrapped.observation_space.shape == (n_obs + n_act + 6,)
    obs, _ = env.reset(seed=5)
    wobs, _ = wrapped.reset(seed=5)
    readings = [obs[:6]]
    for t in range(8):
        np.testing.assert_array_equal(wobs[:n_obs], obs)
        np.testing.assert_allclose(wobs[-6:], np.mean(readings[:3], axis=0), atol=1e-6)
        a = np.zeros(n_act, np.float32)
        obs, *_ = env.step(wrapped.controller.combine(wrapped._a_base, a))
        wobs, *_ = wrapped.step(a)
        readings.append(obs[:6])
    assert not np.allclose(readings[0], readings[3])  # noisy readings: the held mean is not the latest reading
    # a new episode starts a new memory
    obs, _ = env.reset(seed=6)
    wobs, _ = wrapped.reset(seed=6)
    np.testing.assert_allclose(wobs[-6:], obs[:6], atol=1e-6)

    from agents.sb3_policy import SB3Policy

    def factory(e):
        return SB3Policy(e.observation_space, e.action_space, e.unwrapped.policy_params(), run_dir=str(out),
                         env_id=ENV_ID)

    pol = factory(gym.make(ENV_ID, **kw))
    obs, _ = wrapped.reset(seed=7)
    total, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = wrapped.step(pol._agent_act(obs))
        total += r
        done = term or trunc
    res = evaluate(ENV_ID, factory, episodes=1, seed=7, env_kwargs=kw, progress=False, keep_traces=0)
    assert res["per_episode"][0]["metrics"]["episode_return"] == pytest.approx(total, abs=1e-9)
