"""The conventions SB3 / rl-zoo3 / Gymnasium users expect of the CLI and of training (issue 16)."""

import json
import sys

import pytest
import yaml

from surg_envs.app.cli import main

ENV_ID = "SurgEnvs/TrocarTeleop-v0"


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_version_and_help_defaults(capsys):
    import surg_envs

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and surg_envs.__version__ in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["collect", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 10)" in text and "(default: 0)" in text
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    assert "(default: 5)" in capsys.readouterr().out


def test_configs_path_points_at_the_shipped_configs(capsys):
    from pathlib import Path

    assert main(["configs", "path"]) == 0
    root = Path(capsys.readouterr().out.strip())
    assert (root / "agents" / "ppo.yml").is_file()
    assert main(["configs", "list"]) == 0
    assert "agents/ppo.yml" in capsys.readouterr().out.split()


def test_misspelt_env_kwarg_is_one_line_listing_valid_ones_and_leaves_no_run(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "run"
    assert main(["train", "--env", ENV_ID, "--algo", "ppo", "--out", str(out), "--env-kwargs",
                 '{"dpeth": 0.1}']) == 2
    line = one_line(capsys.readouterr().err)
    assert "dpeth" in line and "depth" in line and "horizon_s" in line
    assert not out.exists()
    assert main(["train", "--env", ENV_ID, "--algo", "ppo", "--out", str(out), "--env-kwargs",
                 '{"depth": 5.0}']) == 2
    assert "depth" in one_line(capsys.readouterr().err) and not out.exists()
    assert main(["evaluate", "--env", ENV_ID, "--policy", "zero", "--env-kwargs", '{"dpeth": 0.1}']) == 2
    line = one_line(capsys.readouterr().err)
    assert "dpeth" in line and "valid:" in line and "depth" in line


@pytest.mark.parametrize("argv", [
    ["evaluate", "--env", ENV_ID, "--policy", "zero", "--plot", "x.png"],
    ["reproduce", "heart-comparison"],
])
def test_missing_matplotlib_is_one_line_before_the_work(argv, monkeypatch, tmp_path, capsys):
    import surg_envs.evaluation as evaluation

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    monkeypatch.setattr(evaluation, "evaluate", lambda *a, **k: pytest.fail("the work ran"))
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert "matplotlib" in one_line(capsys.readouterr().err)


def _tiny_ppo_config(tmp_path, **extra):
    from agents.zoo_config import load_hyperparameters

    hp, _ = load_hyperparameters("ppo", ENV_ID)
    hp.update(n_envs=1, n_steps=64, batch_size=32, n_epochs=1, **extra)
    path = tmp_path / "ppo.yml"
    path.write_text(yaml.safe_dump({ENV_ID: hp}))
    return path


def test_zoo_keys_device_honoured_seed_refused(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    cfg = _tiny_ppo_config(tmp_path, seed=3)
    assert main(["train", "--env", ENV_ID, "--algo", "ppo", "--config", str(cfg), "--out", str(tmp_path / "r")]) == 2
    assert "--seed" in one_line(capsys.readouterr().err) and not (tmp_path / "r").exists()
    cfg = _tiny_ppo_config(tmp_path, device="cpu")
    assert main(["train", "--env", ENV_ID, "--algo", "ppo", "--config", str(cfg), "--out", str(tmp_path / "r"),
                 "--timesteps", "64", "--env-kwargs", '{"horizon_s": 0.3}', "--quiet"]) == 0
    assert json.loads((tmp_path / "r" / "run.json").read_text())["device"] == "cpu"


def test_train_reports_the_steps_it_trained_with_bounded_progress_and_env_scalars(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = _tiny_ppo_config(tmp_path)
    out = tmp_path / "r"
    assert main(["train", "--env", ENV_ID, "--algo", "ppo", "--config", str(cfg), "--out", str(out),
                 "--timesteps", "100", "--device", "cpu", "--env-kwargs", '{"horizon_s": 0.3}']) == 0
    cap = capsys.readouterr()
    run = json.loads((out / "run.json").read_text())
    assert run["timesteps_done"] == 128 and run["target_timesteps"] == 100  # two rollouts of 64 steps
    assert "for 128 steps (target 100" in cap.out and "on cpu" in cap.out
    progress = [line for line in cap.err.splitlines() if line.startswith("[train]")]
    assert 1 <= len(progress) <= 3, progress  # not one line per step past the target
    assert sum("target 100 reached" in line for line in progress) == 1
    events = next((out / "tb").rglob("events.out.tfevents*"))
    acc = EventAccumulator(str(events.parent))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"env/lateral_force_N", "env/cost", "env/success", "env/reward_terms/tracking"} <= tags, tags


def test_device_cuda_without_cuda_is_one_line(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    assert main(["train", "--env", ENV_ID, "--algo", "ppo", "--device", "cuda", "--out", str(tmp_path / "r")]) == 2
    assert "CUDA is not available" in one_line(capsys.readouterr().err)


def test_env_scalars_skip_strings_and_arrays():
    import numpy as np

    from agents.callbacks import scalar_items

    info = {"lateral_force_N": 0.5, "success": True, "termination_reason": "horizon", "command": np.zeros(4),
            "reward_terms": {"alive": 1.0}, "n": np.float32(2.0), "time_s": 3.0}
    assert sorted(scalar_items(info)) == [("lateral_force_N", 0.5, False), ("n", 2.0, False),
                                          ("reward_terms/alive", 1.0, False), ("success", 1.0, True)]
