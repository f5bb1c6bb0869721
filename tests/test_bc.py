"""Behaviour cloning from a Minari dataset (agents/bc.py), evaluated as ``sb3:DIR``, and the rl-zoo3 layout."""

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("jax")
pytest.importorskip("stable_baselines3")

from agents.bc import train_bc  # noqa: E402
from agents.datasets import collect, load, reference_policy_factory, transitions  # noqa: E402
from agents.sb3_policy import SB3Policy  # noqa: E402
from agents.zoo import read_zoo_run, write_zoo_layout  # noqa: E402
from surg_envs.app.cli import main  # noqa: E402

ENV_ID = "SurgEnvs/TrocarTeleop-v0"
SHORT = {"horizon_s": 0.5}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("minari")
    mp = pytest.MonkeyPatch()
    mp.setenv("MINARI_DATASETS_PATH", str(path))
    collect(ENV_ID, reference_policy_factory("hybrid_ls"), "test/bc-v0", episodes=3, env_kwargs=SHORT,
            policy_name="hybrid_ls", progress=False)
    yield "test/bc-v0"
    mp.undo()


@pytest.fixture(autouse=True)
def minari_path(dataset, tmp_path_factory, monkeypatch):
    import os

    monkeypatch.setenv("MINARI_DATASETS_PATH", os.environ["MINARI_DATASETS_PATH"])


def test_bc_imitates_the_demonstrations(dataset, tmp_path):
    obs, act = transitions(load(dataset), 2)
    info = train_bc(dataset, out=str(tmp_path / "bc"), n_episodes=2, epochs=40, batch_size=32, progress=False,
                    device="cpu")
    assert info["n_episodes"] == 2 and info["n_transitions"] == len(obs) == 100
    assert info["algo"] == "bc" and info["demonstrator"]["name"] == "hybrid_ls" and info["device"] == "cpu"
    # the clone's deterministic action is far closer to the demonstrations than doing nothing (zero action)
    assert info["final_action_mse"] < 0.05 * float(np.mean(act ** 2))
    assert info["history"][-1]["action_mse"] < info["history"][0]["action_mse"]
    import gymnasium as gym

    env = gym.make(ENV_ID, **SHORT)
    pol = SB3Policy(env.observation_space, env.action_space, run_dir=str(tmp_path / "bc"), env_id=ENV_ID)
    pred = np.array([pol.act(o) for o in obs[:50]])
    assert float(np.mean((pred - act[:50]) ** 2)) == pytest.approx(
        float(np.mean((np.clip(pred, -1, 1) - act[:50]) ** 2)), abs=1e-6)
    assert float(np.mean((pred - act[:50]) ** 2)) < 0.05 * float(np.mean(act[:50] ** 2))
    env.close()


def test_train_bc_cli_evaluate_and_zoo_layout(dataset, tmp_path, capsys):
    out = tmp_path / "run"
    logs = tmp_path / "logs"
    assert main(["train", "--algo", "bc", "--dataset", dataset, "--epochs", "2", "--out", str(out),
                 "--zoo-log-folder", str(logs), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert f"--policy sb3:{out}" in text and "horizon_s" in text
    zoo_dir = logs / "ppo" / "SurgEnvs-TrocarTeleop-v0_1"
    assert (zoo_dir / "SurgEnvs-TrocarTeleop-v0.zip").is_file()
    run = read_zoo_run(zoo_dir)
    # the recorded kwargs are the env's full spec kwargs: the registration row's defaults and the user's
    assert run["env_id"] == ENV_ID and run["env_kwargs"] == {**gym.spec(ENV_ID).kwargs, **SHORT}
    assert run["vecnormalize_path"]
    # the zoo copy and the surg-envs run act identically
    for policy in (f"sb3:{out}", f"sb3:{zoo_dir}"):
        assert main(["evaluate", "--env", ENV_ID, "--policy", policy, "--episodes", "1", "--quiet", "--device",
                     "cpu", "--env-kwargs", json.dumps(SHORT), "--json", str(tmp_path / "e.json")]) == 0
        data = json.loads((tmp_path / "e.json").read_text())
        ret = data["aggregate"]["episode_return"]["mean"]
        if policy.endswith(str(out)):
            first = ret
    assert ret == pytest.approx(first, abs=1e-9)
    # a second copy gets the next experiment id, as the zoo numbers them
    assert write_zoo_layout(out, logs).endswith("_2")


def test_bc_errors_are_one_line(dataset, tmp_path, capsys):
    assert main(["train", "--algo", "bc", "--out", str(tmp_path / "x")]) == 2
    assert "--dataset" in capsys.readouterr().err
    assert main(["train", "--algo", "bc", "--dataset", "test/missing-v0", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "test/bc-v0" in err  # lists the local datasets
    assert main(["train", "--algo", "bc", "--dataset", dataset, "--bc-episodes", "9", "--out",
                 str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "3 episodes" in err
    assert not (tmp_path / "x").exists()
    assert main(["train", "--algo", "ppo", "--env", ENV_ID, "--dataset", dataset]) == 2
    assert "--algo bc" in capsys.readouterr().err


def test_bc_benchmark_rows(tmp_path, monkeypatch):
    from agents.bc import bc_rows

    r = bc_rows("SurgEnvs/BeatingHeart-v0", (1, 2), out_dir=str(tmp_path), episodes=1, device="cpu",
                progress=False, env_kwargs={"horizon_s": 0.2}, epochs=1)
    assert r["reference_policy"] == "duindam_sastry" and r["demonstrations"] == 2
    assert [row["n_episodes"] for row in r["rows"]] == [1, 2]
    assert r["rows"][1]["n_transitions"] == 2 * r["rows"][0]["n_transitions"] == 40
    assert "rms_position_error_mm" in r["reference"] and "rms_position_error_mm" in r["rows"][0]["aggregate"]
    assert (tmp_path / "datasets").is_dir()  # the demonstrations live under the benchmark's output
