"""SB3 training from the zoo configs, resume, evaluation as a policy, bad input, and a learning check."""

import json

import numpy as np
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
    assert cfg["env_kwargs"] == SHORT and cfg["hyperparameters"]["policy"] == "MlpPolicy"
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


def test_ppo_clearly_beats_random_on_trocar(tmp_path):
    """A learning test (about a minute on 2 cores): PPO's episode return and lateral force beat the random
    policy's on TrocarTeleop-v0."""
    env_kwargs = {"horizon_s": 5.0}
    out = tmp_path / "ppo"
    train(ENV_ID, "ppo", timesteps=60_000, out=str(out), env_kwargs=env_kwargs, progress=False, tensorboard=False)
    from agents.sb3_policy import SB3Policy
    from baselines.registry import make_policy

    ppo = evaluate(ENV_ID, lambda env: SB3Policy(env.observation_space, env.action_space, run_dir=str(out),
                                                 env_id=ENV_ID),
                   episodes=3, seed=100, env_kwargs=env_kwargs, progress=False, keep_traces=0)
    rnd = evaluate(ENV_ID, lambda env: make_policy("random", ENV_ID, env.observation_space, env.action_space),
                   episodes=3, seed=100, env_kwargs=env_kwargs, progress=False, keep_traces=0)
    r_ppo, r_rnd = ppo["aggregate"]["episode_return"]["mean"], rnd["aggregate"]["episode_return"]["mean"]
    f_ppo, f_rnd = (ppo["aggregate"]["rms_lateral_force_N"]["mean"], rnd["aggregate"]["rms_lateral_force_N"]["mean"])
    assert r_ppo > r_rnd + 0.5 * abs(r_rnd), (r_ppo, r_rnd)
    assert f_ppo < 0.5 * f_rnd, (f_ppo, f_rnd)
    assert np.isfinite(r_ppo)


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
    assert (out / f"curve_{ENV_ID.split('/')[-1]}.png").stat().st_size > 1000
