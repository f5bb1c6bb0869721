"""SB3 training from the zoo configs, resume, evaluation as a policy, bad input, and a learning check."""

import json
from pathlib import Path

import pytest
import yaml

pytest.importorskip("stable_baselines3")

from agents.train import train  # noqa: E402
from agents.zoo_config import ConfigError, load_hyperparameters  # noqa: E402
from surg_envs.app.cli import main  # noqa: E402
from surg_envs.evaluation import evaluate  # noqa: E402

ENV_ID = "SurgEnvs/TrocarTeleop-v0"
SHORT = {"horizon_s": 1.0}


@pytest.mark.parametrize("algo, steps", [("ppo", 2048), ("sac", 600), ("td3", 600)])
def test_smoke_train_save_reload_evaluate(algo, steps, tmp_path, capsys):
    out = tmp_path / algo
    overrides = tmp_path / f"{algo}.yml"
    hp, _ = load_hyperparameters(algo, ENV_ID)
    if algo != "ppo":
        hp.update(learning_starts=200, buffer_size=5000)
    else:
        hp.update(n_envs=2)
    overrides.write_text(yaml.safe_dump({ENV_ID: hp}))
    code = main(["train", "--env", ENV_ID, "--algo", algo, "--config", str(overrides), "--timesteps", str(steps),
                 "--out", str(out), "--env-kwargs", json.dumps(SHORT), "--quiet"])
    assert code == 0, capsys.readouterr().err
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["timesteps_done"] >= steps and run["algo"] == algo
    cfg = yaml.safe_load((out / "config.yml").read_text())
    # the row's own env kwargs (the TD3 trocar row shapes the training reward), then the command line's
    assert cfg["env_kwargs"] == {**hp.get("env_kwargs", {}), **SHORT}
    assert cfg["hyperparameters"]["policy"] == "MlpPolicy"
    assert (out / "final_model.zip").exists() and (out / "vecnormalize.pkl").exists()
    assert any((out / "tb").rglob("events.out.tfevents*"))
    assert list((out / "checkpoints").glob("rl_model_*_steps.zip"))
    code = main(["evaluate", "--env", ENV_ID, "--policy", f"sb3:{out}", "--episodes", "1", "--quiet",
                 "--env-kwargs", json.dumps(SHORT), "--json", str(tmp_path / "e.json")])
    assert code == 0
    data = json.loads((tmp_path / "e.json").read_text())
    assert data["policy"]["name"] == f"sb3:{out}" and "max_lateral_force_N" in data["per_episode"][0]["metrics"]


def test_resume_continues_an_interrupted_run(tmp_path):
    out = tmp_path / "run"
    train(ENV_ID, "ppo", timesteps=2048, n_envs=2, out=str(out), env_kwargs=SHORT, checkpoint_freq=1024,
          progress=False, tensorboard=False)
    # simulate an interruption after the first checkpoint: drop the final model and later checkpoints
    (out / "final_model.zip").unlink()
    for p in (out / "checkpoints").glob("rl_model_2048_steps.zip"):
        p.unlink()
    info = train(ENV_ID, "ppo", timesteps=3072, resume=str(out), progress=False, tensorboard=False)
    assert info["timesteps_done"] >= 3072 and (out / "final_model.zip").exists()


def test_refuses_to_overwrite_a_run_unless_asked(tmp_path, capsys):
    out = tmp_path / "run"
    train(ENV_ID, "ppo", timesteps=1024, n_envs=2, out=str(out), env_kwargs=SHORT, progress=False,
          tensorboard=False)
    assert main(["train", "--env", ENV_ID, "--algo", "ppo", "--timesteps", "1024", "--out", str(out)]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(["train", "--env", ENV_ID, "--algo", "ppo", "--timesteps", "1024", "--n-envs", "2", "--out",
                 str(out), "--overwrite", "--quiet", "--env-kwargs", json.dumps(SHORT)]) == 0
    # a checkpoint from another env or algorithm
    assert main(["evaluate", "--env", "SurgEnvs/BeatingHeart-v0", "--policy", f"sb3:{out}", "--quiet"]) == 2
    assert "trained on SurgEnvs/TrocarTeleop-v0" in capsys.readouterr().err
    assert main(["train", "--env", ENV_ID, "--algo", "sac", "--resume", str(out)]) == 2
    assert "holds a ppo run" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--env", ENV_ID, "--algo", "a2c"], "unknown algorithm"),
        (["train", "--env", "SurgEnvs/Nope-v0", "--algo", "ppo"], "unknown env"),
        (["benchmark", "--algos", "dqn"], "unknown algorithm"),
        (["evaluate", "--env", ENV_ID, "--policy", "sb3:/nonexistent/run"], "not a surg-envs training run"),
    ],
)
def test_cli_errors(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


@pytest.mark.parametrize(
    "entry, message",
    [
        ({"policy": "MlpPolicy"}, "missing required key"),
        ({"n_timesteps": 1000, "policy": "MlpPolicy", "learning_rat": 0.1}, "unknown key"),
        ({"n_timesteps": -5, "policy": "MlpPolicy"}, "positive"),
        ({"n_timesteps": 1000, "policy": "MlpPolicy", "policy_kwargs": "dict(net_arch=__import__('os'))"},
         "literal"),
    ],
)
def test_bad_configs(entry, message, tmp_path):
    path = tmp_path / "c.yml"
    path.write_text(yaml.safe_dump({ENV_ID: entry}))
    with pytest.raises(ConfigError, match=message):
        load_hyperparameters("ppo", ENV_ID, path)
    with pytest.raises(ConfigError, match="no entry"):
        load_hyperparameters("ppo", "SurgEnvs/Other-v0", path)


def test_every_configured_env_is_registered_and_configs_validate():
    from surg_envs.registration import env_ids

    for algo in ("ppo", "sac", "td3"):
        for env_id in env_ids():
            load_hyperparameters(algo, env_id)  # raises if missing or malformed


LEARN_ENV = "SurgEnvs/TrocarTeleop-v1"
# a 2 s insertion-tracking task: the surgeon commands a sine insertion speed (5 mm/s amplitude, 2 s period) and no
# rotation; tracking weighs -5 (an untracked command costs 0.625 per step), so holding still scores
# 200 x (1 - 0.625) = 75 and perfect tracking 200. Small rotation limits keep exploration from dragging the port.
LEARN_KWARGS = {"horizon_s": 2.0, "command_profile": "sine", "command_amplitude": [0.005, 0.0, 0.0, 0.0],
                "command_period_s": 2.0, "max_linear_velocity": 0.01, "max_angular_velocity": 0.02,
                "reward_weights": {"tracking": -5.0}}
LEARN_THRESHOLD = 120.0


def test_ppo_learns_insertion_tracking_on_trocar(tmp_path):
    """A learning test that fails for an untrained PPO and for holding still (about a minute on 2 cores).

    Config ``tests/data/ppo_learning_trocar.yml`` (20k steps, 4 envs x 128-step rollouts, ``log_std_init=-1``) on
    TrocarTeleop-v1 with ``LEARN_KWARGS``. Measured (mean return over 4 evaluation episodes, seeds 100+):
    zero policy 75.0, untrained PPO (deterministic, seeds 2 and 3) 75.0 and 74.9; trained PPO seeds 0-3:
    184.2, 180.8, 168.3, 151.0 (about 55 s of training each on this 2-core machine while loaded); ``hybrid_ls``
    197. The threshold 120 sits between: holding still cannot pass it, a PPO that learned to follow the
    insertion command passes it with margin. Negative results from the lead's first try: with the default
    angular limit (0.35 rad/s) exploration in rotation drags the port and PPO stayed at or below the zero policy
    at 20-40k steps."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    from agents.sb3_policy import SB3Policy
    from agents.zoo_config import parse_policy_kwargs
    from baselines.registry import make_policy
    from surg_envs.policy import Policy

    config = Path(__file__).parent / "data" / "ppo_learning_trocar.yml"
    out = tmp_path / "ppo"

    def ret(factory):
        r = evaluate(LEARN_ENV, factory, episodes=3, seed=100, env_kwargs=LEARN_KWARGS, progress=False,
                     keep_traces=0)
        return r["aggregate"]["episode_return"]["mean"]

    untrained = PPO("MlpPolicy", gym.make(LEARN_ENV, **LEARN_KWARGS), seed=0,
                    policy_kwargs=parse_policy_kwargs(yaml.safe_load(config.read_text())[LEARN_ENV]["policy_kwargs"]))

    class Untrained(Policy):
        def act(self, obs):
            return untrained.predict(obs[None], deterministic=True)[0][0]

    r_zero = ret(lambda env: make_policy("zero", LEARN_ENV, env.observation_space, env.action_space))
    r_untrained = ret(lambda env: Untrained(env.observation_space, env.action_space))
    train(LEARN_ENV, "ppo", config=str(config), seed=0, out=str(out), env_kwargs=LEARN_KWARGS, progress=False,
          tensorboard=False)
    r_ppo = ret(lambda env: SB3Policy(env.observation_space, env.action_space, run_dir=str(out), env_id=LEARN_ENV))
    assert r_zero < LEARN_THRESHOLD and r_untrained < LEARN_THRESHOLD, (r_zero, r_untrained)
    assert r_ppo > LEARN_THRESHOLD, (r_ppo, r_zero, r_untrained)


def test_benchmark_writes_table_json_and_curves(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["benchmark", "--envs", ENV_ID, "--algos", "ppo", "--seeds", "1", "--timesteps", "512",
                 "--episodes", "1", "--out", str(out), "--quiet"]) == 0
    data = json.loads((out / "results.json").read_text())
    entry = data["envs"][ENV_ID]
    assert {"hybrid_ls", "hybrid_adaptive", "hybrid_constant", "zero", "random"} <= set(entry["reference"])
    ppo = entry["agents"]["ppo"]
    assert len(ppo["runs"]) == 1 and ppo["runs"][0]["timesteps"] >= 512
    assert ppo["aggregate"]["episode_return"]["n"] == 1 and "max_lateral_force_N" in ppo["aggregate"]
    assert "ppo (1 seeds)" in (out / "results.md").read_text()
    assert data["budget"] == "512 steps (--timesteps)"  # not "small": --timesteps replaced the budget
    assert "budget `512 steps (--timesteps)`" in (out / "results.md").read_text()
    assert (out / f"curve_{ENV_ID.split('/')[-1]}.png").stat().st_size > 1000
