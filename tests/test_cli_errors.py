"""Bad input to every ``surg-envs`` command: one line on stderr, exit status 2, and nothing computed first."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from surg_envs.app.cli import build_parser, main

TROCAR = "SurgEnvs/TrocarTeleop-v0"
NOWHERE = "/nonexistent-dir/sub/out"  # only for inputs that must exist (never written)
BLOCKED = "{blocked}"  # replaced by a path below a regular file: unwritable even for root


def _commands() -> set[str]:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return set(sub.choices)


CASES = {
    "list": (["list", "--bogus"], "unrecognized arguments"),
    "rollout": (["rollout", "--env", TROCAR, "--seed", "-1"], "--seed"),
    "evaluate": (["evaluate", "--env", TROCAR, "--policy", "zero", "--json", BLOCKED + ".json"], "cannot be written"),
    "reproduce": (["reproduce", "krupa-fig3", "--out", BLOCKED], "cannot be written"),
    "bench": (["bench", "--quick", "--md", BLOCKED + ".md"], "cannot be written"),
    "soak": (["soak", "--env", TROCAR, "--steps", "0"], "--steps"),
    "train": (["train", "--env", TROCAR, "--algo", "ppo", "--timesteps", "0"], "--timesteps"),
    "benchmark": (["benchmark", "--envs", TROCAR, "--algos", "ppo", "--timesteps", "-10"], "--timesteps"),
    "collect": (["collect", "--env", TROCAR, "--policy", "zero", "--dataset-id", "a/b-v0", "--seed", "-3"], "--seed"),
    "configs": (["configs", "nope"], "invalid choice"),
}


def test_every_command_has_a_bad_input_case():
    assert set(CASES) == _commands(), "a new command needs a bad-input case here"


@pytest.mark.parametrize("command", sorted(CASES))
def test_bad_input_is_one_line(command, capsys, tmp_path):
    argv, message = CASES[command]
    (tmp_path / "a_file").write_text("")
    argv = [a.replace(BLOCKED, str(tmp_path / "a_file" / "out")) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "--env", TROCAR, "--policy", "zero", "--env-kwargs", '{"privileged": "false"}'], "privileged"),
    (["evaluate", "--env", TROCAR, "--policy", "zero", "--episodes", "1", "--plot", "/"], "directory"),
    (["train", "--env", TROCAR, "--algo", "ppo", "--resume", NOWHERE], "not a surg-envs training run"),
    (["train", "--env", TROCAR, "--algo", "ppo", "--config", NOWHERE + ".yml"], "no such file"),
    (["train", "--env", TROCAR, "--algo", "ppo", "--env-kwargs", '{"depth": 7}'], "depth"),
    (["train", "--env", TROCAR, "--algo", "ppo", "--seed", "x"], "--seed"),
    (["soak", "--env", TROCAR, "--policy", "nope", "--steps", "5"], "unknown policy"),
    (["soak", "--env", "SurgEnvs/Nope-v0"], "unknown env"),
])
def test_more_bad_inputs(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_a_run_json_without_env_id_is_one_line(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    (tmp_path / "run.json").write_text(json.dumps({"algo": "ppo"}))
    assert main(["evaluate", "--env", TROCAR, "--policy", f"sb3:{tmp_path}", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "lacks env_id" in err and len(err.splitlines()) == 1
    assert main(["train", "--env", TROCAR, "--algo", "ppo", "--resume", str(tmp_path)]) == 2
    assert "lacks env_id" in capsys.readouterr().err


def test_bad_zoo_hyperparameters_are_one_line(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    cfg = tmp_path / "ppo.yml"
    cfg.write_text(f"{TROCAR}:\n  n_timesteps: 100\n  policy: MlpPolicy\n  learning_rate: fast\n")
    assert main(["train", "--env", TROCAR, "--algo", "ppo", "--config", str(cfg), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert "learning_rate" in err and len(err.splitlines()) == 1
    cfg.write_text(f"{TROCAR}:\n  n_timesteps: 100\n  policy: NoSuchPolicy\n")
    assert main(["train", "--env", TROCAR, "--algo", "ppo", "--config", str(cfg), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert "rejects these hyperparameters" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "r" / "run.json").exists()


def test_a_closed_pipe_ends_quietly():
    code = "from surg_envs.app.cli import main; import sys; sys.exit(main(['list']))"
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # the reader goes away at once, like `| head -0`
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert "Traceback" not in err and "BrokenPipe" not in err, err
