"""Packaging: registration on import, the module-prefixed id, no torch at import time, the CLI."""

import subprocess
import sys
from pathlib import Path

import pytest

from surg_envs.app.cli import main


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def test_import_does_not_import_torch_and_registers():
    r = _python(
        "import sys, gymnasium as gym, surg_envs, baselines.registry\n"
        "assert 'torch' not in sys.modules, 'torch imported'\n"
        "assert 'stable_baselines3' not in sys.modules\n"
        "env = gym.make('SurgEnvs/TrocarTeleop-v0'); env.reset(seed=0); print('ok')"
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "ok"


def test_module_prefixed_id_works_without_import():
    r = _python(
        "import gymnasium as gym\n"
        "env = gym.make('surg_envs:SurgEnvs/TrocarTeleop-v0'); env.reset(seed=0); print('ok')"
    )
    assert r.returncode == 0, r.stderr


def test_cli_list_shows_envs(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "SurgEnvs/TrocarTeleop-v0" in out and "trocar" in out.lower()


def test_cli_list_policies(capsys):
    assert main(["list", "--policies"]) == 0
    out = capsys.readouterr().out
    assert "zero" in out and "random" in out


def test_cli_rollout_prints_steps_per_second(capsys):
    assert main(["rollout", "--env", "SurgEnvs/TrocarTeleop-v0", "--policy", "zero", "--steps", "50"]) == 0
    out = capsys.readouterr().out
    assert "steps/s=" in out and "steps=50" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["rollout", "--env", "SurgEnvs/Nope-v0"], "unknown env"),
        (["rollout", "--env", "SurgEnvs/TrocarTeleop-v0", "--policy", "nope"], "unknown policy"),
        (["rollout", "--env", "SurgEnvs/TrocarTeleop-v0", "--env-kwargs", "{bad"], "not valid JSON"),
        (["rollout", "--env", "SurgEnvs/TrocarTeleop-v0", "--env-kwargs", "[1]"], "JSON object"),
        (["rollout", "--env", "SurgEnvs/TrocarTeleop-v0", "--env-kwargs", '{"depth": 2}'], "depth"),
        (["rollout", "--env", "SurgEnvs/TrocarTeleop-v0", "--policy-kwargs", '{"gain": 2}'], "no parameter"),
        (["rollout", "--env", "SurgEnvs/TrocarTeleop-v0", "--steps", "0"], "--steps"),
    ],
)
def test_cli_errors_are_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_console_script_installed():
    script = Path(sys.executable).parent / "surg-envs"
    assert script.exists(), f"console script not installed next to {sys.executable}"
    r = subprocess.run([str(script), "list"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "TrocarTeleop-v0" in r.stdout


def test_every_written_record_carries_provenance(tmp_path):
    import json

    from surg_envs.results import write_record

    paths = write_record(tmp_path / "out", "r", {"seed": 3, "value": float("nan")}, table="| a |")
    data = json.loads(open(paths["json"]).read())
    assert data["value"] is None  # non-finite numbers become null, never NaN in JSON
    assert data["provenance"]["seeds"] == 3 and "command" in data["provenance"]
    assert {"python", "mujoco", "gymnasium"} <= set(data["versions"]) and data["machine"]["cpu_count"] >= 1
    assert open(paths["table"]).read() == "| a |\n"
