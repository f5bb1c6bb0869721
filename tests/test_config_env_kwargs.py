"""Agent configs may carry env kwargs (``env_kwargs``, ``eval_env_kwargs``): training uses them, runs record them,
and evaluating a run (``surg-envs evaluate --policy sb3:DIR``, the benchmark) uses them unless overridden."""

import json

import pytest
import yaml

pytest.importorskip("stable_baselines3")

from agents.train import evaluation_env_kwargs, train  # noqa: E402
from agents.zoo_config import ConfigError, load_hyperparameters  # noqa: E402
from surg_envs.app.cli import main  # noqa: E402

ENV_ID = "SurgEnvs/BeatingHeart-v2"
ENV_KW = {"obs_mode": "relative", "action_mode": "origin_twist", "horizon_s": 0.5, "offset_curriculum_episodes": 5}


def _config(tmp_path, **extra):
    path = tmp_path / "ppo.yml"
    path.write_text(yaml.safe_dump({ENV_ID: {"n_timesteps": 256, "policy": "MlpPolicy", "normalize": True,
                                             "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1,
                                             **extra}}))
    return path


def test_config_env_kwargs_train_record_and_evaluate(tmp_path, capsys):
    cfg = _config(tmp_path, env_kwargs=ENV_KW, eval_env_kwargs={"offset_curriculum_episodes": 0})
    out = tmp_path / "run"
    info = train(ENV_ID, "ppo", config=str(cfg), out=str(out), env_kwargs={"horizon_s": 0.3}, progress=False,
                 tensorboard=False)
    expected = {**ENV_KW, "horizon_s": 0.3}  # the command line wins
    assert info["env_kwargs"] == expected
    assert yaml.safe_load((out / "config.yml").read_text())["env_kwargs"] == expected
    run = json.loads((out / "run.json").read_text())
    assert evaluation_env_kwargs(run) == {**expected, "offset_curriculum_episodes": 0}
    # evaluation without --env-kwargs makes the env the run was trained on (16-element observation)
    js = tmp_path / "e.json"
    assert main(["evaluate", "--env", ENV_ID, "--policy", f"sb3:{out}", "--episodes", "1", "--quiet",
                 "--json", str(js)]) == 0, capsys.readouterr().err
    assert json.loads(js.read_text())["per_episode"][0]["metrics"]["episode_length"] == 30
    # an explicit --env-kwargs still wins (here: the full observation, which the model refuses in one line)
    assert main(["evaluate", "--env", ENV_ID, "--policy", f"sb3:{out}", "--episodes", "1", "--quiet",
                 "--env-kwargs", json.dumps({"obs_mode": "full"})]) == 2
    assert "expects observations of shape" in capsys.readouterr().err


def test_config_env_kwargs_must_be_mappings(tmp_path):
    for key in ("env_kwargs", "eval_env_kwargs"):
        with pytest.raises(ConfigError, match=key):
            load_hyperparameters("ppo", ENV_ID, _config(tmp_path, **{key: ["action_mode", "twist"]}))


def test_shipped_heart_rows_shape_with_the_agents_discount_and_build_the_env():
    """The PPO rows of BeatingHeart-v2/v3 carry the learnable interface (README "Learning the heart task"):
    potential-based shaping leaves the optimal policy unchanged only with the agent's own discount."""
    import gymnasium as gym

    import surg_envs  # noqa: F401

    for env_id in ("SurgEnvs/BeatingHeart-v2", "SurgEnvs/BeatingHeart-v3"):
        hp, _ = load_hyperparameters("ppo", env_id)
        kw = hp["env_kwargs"]
        assert kw["shaping_gamma"] == hp["gamma"] == hp["normalize"]["gamma"]
        assert kw["obs_mode"] == "relative" and kw["action_mode"] == "origin_twist"
        # evaluated on the interface it trained on, default physiology, scored by v2's own reward (as the reference
        # controllers are): evaluation may switch off only the training-reward kwargs
        assert set(hp["eval_env_kwargs"]) == {"shaping_scales", "termination_charge_steps"}
        env = gym.make(env_id, **kw)
        assert env.observation_space.shape == (16,)
        env.close()
        env = gym.make(env_id, **{**kw, **hp["eval_env_kwargs"]})
        assert env.observation_space.shape == (16,)
        env.reset(seed=0)
        info = env.step(env.action_space.sample() * 0)[-1]
        assert "shaping" not in info["reward_terms"]
        env.close()


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_shipped_offpolicy_heart_rows_train_on_the_learnable_interface_and_evaluate_on_the_envs_reward(algo, tmp_path):
    """configs/agents/{sac,td3}.yml, BeatingHeart-v2/v3: origin_twist + relative observation, the termination
    term down-weighted for training only (still costlier than the discounted runaway), the env's reward in
    evaluation."""
    import gymnasium as gym

    default = gym.make(ENV_ID).unwrapped.rewards.weights
    for env_id in (ENV_ID, "SurgEnvs/BeatingHeart-v3"):
        hp, _ = load_hyperparameters(algo, env_id)
        kw = hp["env_kwargs"]
        assert kw["action_mode"] == "origin_twist" and kw["obs_mode"] == "relative"
        w_train = gym.make(env_id, **kw).unwrapped.rewards.weights
        w_eval = gym.make(env_id, **{**kw, **hp["eval_env_kwargs"]}).unwrapped.rewards.weights
        assert w_eval == default
        assert w_train["position"] == default["position"] and w_train["orientation"] == default["orientation"]
        # a crash with the 20 s horizon ahead (2000 steps) costs more than staying at the runaway distance forever
        # under the discount, per unit of that distance's reward: |w| * 2000 > 1 / (1 - gamma)
        assert 0 < -w_train["termination"] < 1 and -w_train["termination"] * 2000 > 1 / (1 - hp["gamma"])
    out = tmp_path / algo
    train(ENV_ID, algo, out=str(out), timesteps=200, env_kwargs={"horizon_s": 0.5}, progress=False,
          tensorboard=False)
    run = json.loads((out / "run.json").read_text())
    ev = evaluation_env_kwargs(run)
    assert gym.make(ENV_ID, **ev).unwrapped.rewards.weights == default and ev["obs_mode"] == "relative"


def test_shipped_td3_trocar_rows_shape_the_alive_bonus_for_training_only():
    """configs/agents/td3.yml, TrocarTeleop-v0/v1: alive bonus raised in training, the env's reward in evaluation."""
    import gymnasium as gym

    for env_id in ("SurgEnvs/TrocarTeleop-v0", "SurgEnvs/TrocarTeleop-v1"):
        default = gym.make(env_id).unwrapped.rewards.weights
        hp, _ = load_hyperparameters("td3", env_id)
        w_train = gym.make(env_id, **hp["env_kwargs"]).unwrapped.rewards.weights
        w_eval = gym.make(env_id, **{**hp["env_kwargs"], **hp["eval_env_kwargs"]}).unwrapped.rewards.weights
        assert w_eval == default
        assert w_train["alive"] > default["alive"]
        assert {k: v for k, v in w_train.items() if k != "alive"} == {k: v for k, v in default.items() if k != "alive"}


@pytest.mark.parametrize("algo", ("ppo", "sac", "td3"))
def test_shipped_v2_trocar_task_rows_cap_the_termination_charge_for_training_only(algo):
    """configs/agents/*.yml, VesselClamping-v2 / CleaningSuction-v2: v1's hyperparameters (VesselClamping-v2's SAC
    and TD3 rows and CleaningSuction-v2's SAC row: but for the keys of their fulcrum_twist recipe,
    docs/results/rl/offpolicy_clamping_suction_v3.md),
    the charge capped at 1 / (1 - gamma) steps in training, every step left in evaluation (the env's own reward)."""
    import gymnasium as gym

    recipe = {"sac": {"ent_coef"},
              "td3": {"learning_starts", "learning_rate", "noise_std", "policy_delay", "gradient_steps", "policy_kwargs"}}
    for v1, v2 in (("SurgEnvs/VesselClamping-v1", "SurgEnvs/VesselClamping-v2"),
                   ("SurgEnvs/CleaningSuction-v1", "SurgEnvs/CleaningSuction-v2")):
        hp1, _ = load_hyperparameters(algo, v1)
        hp, _ = load_hyperparameters(algo, v2)
        own = recipe.get(algo, set()) if v2 == "SurgEnvs/VesselClamping-v2" or algo == "sac" else set()
        assert {k: v for k, v in hp.items() if k not in ("env_kwargs", "eval_env_kwargs", *own)} == \
            {k: v for k, v in hp1.items() if k not in own}
        assert hp["env_kwargs"]["termination_charge_steps"] >= 1.0 / (1.0 - hp["gamma"]) - 1e-6
        u = gym.make(v2, **{**hp["env_kwargs"], **hp["eval_env_kwargs"]}).unwrapped
        assert u.termination.charge_steps == 0 and u.termination.per_step > 0


@pytest.mark.parametrize("algo", ("sac",))
def test_shipped_v2_suction_rows_shorten_the_horizon_for_training_only(algo):
    """configs/agents/sac.yml, CleaningSuction-v2 (docs/results/rl/offpolicy_clamping_suction_v3.md, round four;
    the TD3 row keeps v1's recipe: no TD3 recipe tried learnt there): the fulcrum_twist interface in training and
    evaluation alike, a horizon shorter than the env's 300 s in training only (so that the 15k-step budget holds
    several episodes), evaluation on the env's own horizon."""
    import gymnasium as gym

    env_id = "SurgEnvs/CleaningSuction-v2"
    hp, _ = load_hyperparameters(algo, env_id)
    default = gym.make(env_id).unwrapped
    train = gym.make(env_id, **hp["env_kwargs"]).unwrapped
    ev = gym.make(env_id, **{**hp["env_kwargs"], **hp["eval_env_kwargs"]}).unwrapped
    assert train.horizon_s < default.horizon_s / 5
    assert ev.horizon_s == default.horizon_s
    assert train.arm.action_mode == ev.arm.action_mode == "fulcrum_twist"
    assert train.action_space.shape == ev.action_space.shape != default.action_space.shape
