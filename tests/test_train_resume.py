"""Issue 17, data loss: overwrite, resume (finished, interrupted, conflicting, damaged checkpoints), logs and wall time
across resumes, checkpoint retention with the replay buffer only on the newest. Tiny budgets (a few hundred
steps) so that CI stays fast; a kill is simulated by interrupting training in-process and by damaging files."""

from __future__ import annotations

import json

import pytest
import yaml

pytest.importorskip("stable_baselines3")

from agents import checkpoints as ckpt  # noqa: E402
from agents.benchmark import _train_or_reuse  # noqa: E402
from agents.run_files import RunError, owned_paths  # noqa: E402
from agents.train import learning_curve, train  # noqa: E402

ENV_ID = "SurgEnvs/TrocarTeleop-v0"
SHORT = {"horizon_s": 0.3}
PPO = {"n_timesteps": 1000, "policy": "MlpPolicy", "normalize": True, "n_envs": 1, "n_steps": 64, "batch_size": 64,
       "n_epochs": 1, "policy_kwargs": "dict(net_arch=[16])"}
SAC = {"n_timesteps": 1000, "policy": "MlpPolicy", "normalize": True, "learning_starts": 40, "buffer_size": 500,
       "batch_size": 16, "policy_kwargs": "dict(net_arch=[16])"}


@pytest.fixture
def config(tmp_path):
    def write(algo="ppo", **hp):
        path = tmp_path / f"{algo}.yml"
        path.write_text(yaml.safe_dump({ENV_ID: {**(PPO if algo == "ppo" else SAC), **hp}}))
        return str(path)
    return write


def run(config_path, out, steps, algo="ppo", **kw):
    kw.setdefault("env_kwargs", SHORT)
    return train(ENV_ID, algo, config=config_path, timesteps=steps, out=str(out), checkpoint_freq=64,
                 progress=False, tensorboard=False, log=kw.pop("log", lambda m: None), **kw)


def resume(out, steps=None, algo="ppo", **kw):
    return train(ENV_ID, algo, timesteps=steps, resume=str(out), progress=False, tensorboard=False,
                 log=kw.pop("log", lambda m: None), **kw)


def test_overwrite_removes_only_what_a_run_wrote(config, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "my_notes.txt").write_text("keep me")
    run(config(), out, 128)
    (out / "checkpoints" / "my_plot.png").write_bytes(b"png")
    (out / "monitor" / "analysis.csv").write_text("mine")
    ours = owned_paths(out)
    assert out / "run.json" in ours and out / "my_notes.txt" not in ours
    with pytest.raises(RunError, match="already holds a run"):
        run(config(), out, 128)
    run(config(), out, 128, overwrite=True)
    assert (out / "my_notes.txt").read_text() == "keep me"
    assert (out / "checkpoints" / "my_plot.png").exists() and (out / "monitor" / "analysis.csv").exists()
    assert sorted(p.name for p in (out / "monitor").glob("segment_*")) == ["segment_0"]  # the old logs went


def test_resuming_a_finished_run_is_a_no_op_and_more_timesteps_extend_it(config, tmp_path):
    out = tmp_path / "run"
    first = run(config(), out, 192)
    steps_first, _ = learning_curve(out)
    final = (out / "final_model.zip").read_bytes()
    messages = []
    again = resume(out, log=messages.append)
    assert again["timesteps_done"] == first["timesteps_done"] and "already finished" in messages[0]
    assert (out / "final_model.zip").read_bytes() == final  # not rolled back to a checkpoint
    messages.clear()
    more = resume(out, 320, log=messages.append)
    assert "from final_model.zip" in " ".join(messages)
    assert more["timesteps_done"] >= 320 and more["segments"] == 2
    # monitor logs of both segments kept and read
    segments = sorted(p.name for p in (out / "monitor").glob("segment_*"))
    assert segments == ["segment_0", "segment_1"]
    steps, _ = learning_curve(out)
    assert steps.size > steps_first.size and steps[-1] > steps_first[-1] + 90  # the second segment's episodes


class Killed(Exception):
    pass


def test_an_interrupted_run_keeps_its_wall_time_and_resumes_from_the_newest_checkpoint(config, tmp_path,
                                                                                        monkeypatch):
    out = tmp_path / "run"
    real = ckpt.save_checkpoint
    saved = []

    def save_then_die(model, d, keep):
        saved.append(real(model, d, keep))
        if len(saved) == 3:
            raise Killed  # as if killed right after the third checkpoint
        return saved[-1]

    monkeypatch.setattr(ckpt, "save_checkpoint", save_then_die)
    with pytest.raises(Killed):
        run(config(), out, 640)
    monkeypatch.setattr(ckpt, "save_checkpoint", real)
    killed = json.loads((out / "run.json").read_text())
    assert killed["status"] == "running" and killed["timesteps_done"] == saved[-2] and killed["wall_time_s"] > 0
    messages = []
    info = resume(out, log=messages.append)
    assert f"rl_model_{saved[-1]}_steps.zip" in " ".join(messages)
    assert info["status"] == "done" and info["timesteps_done"] >= 640
    assert info["wall_time_s"] > killed["wall_time_s"]


def test_resume_refuses_conflicting_arguments(config, tmp_path):
    out = tmp_path / "run"
    run(config(), out, 64)
    for kw, what in (({"seed": 3}, "--seed 3"), ({"n_envs": 2}, "--n-envs 2"),
                     ({"env_kwargs": {"horizon_s": 2.0}}, "--env-kwargs"), ({"config": "other.yml"}, "--config")):
        with pytest.raises(RunError, match="conflicts with the run") as e:
            resume(out, 128, **kw)
        assert what in str(e.value) and "\n" not in str(e.value)
    resume(out, 128, seed=0, n_envs=1, env_kwargs=SHORT)  # the run's own values are fine


def _kill_after_checkpoints(config, out):
    """A run of 256 steps killed before its end: checkpoints at 64..256, no final model, status running."""
    run(config(), out, 256)
    (out / "final_model.zip").unlink()
    info = json.loads((out / "run.json").read_text())
    (out / "run.json").write_text(json.dumps(info | {"status": "running"}))


def test_a_damaged_newest_checkpoint_falls_back_to_the_previous_intact_one(config, tmp_path):
    out = tmp_path / "run"
    _kill_after_checkpoints(config, out)
    steps = ckpt.list_checkpoints(out / "checkpoints")
    newest = ckpt.model_path(out / "checkpoints", steps[0])
    newest.write_bytes(newest.read_bytes()[:100])  # a kill mid-write
    messages = []
    info = resume(out, 320, log=messages.append)
    text = " ".join(messages)
    assert f"skipping {newest.name}" in text and f"rl_model_{steps[1]}_steps.zip" in text
    assert info["timesteps_done"] >= 320


def test_a_checkpoint_without_its_normalisation_is_not_used(config, tmp_path):
    out = tmp_path / "run"
    _kill_after_checkpoints(config, out)
    steps = ckpt.list_checkpoints(out / "checkpoints")
    ckpt.vecnormalize_path(out / "checkpoints", steps[0]).unlink()
    messages = []
    resume(out, 320, log=messages.append)
    text = " ".join(messages)
    assert "normalisation" in text and f"from rl_model_{steps[1]}_steps.zip" in text
    for s in steps[1:]:  # every remaining checkpoint damaged too: refuse, do not train unnormalised
        ckpt.vecnormalize_path(out / "checkpoints", s).unlink(missing_ok=True)
    (out / "final_model.zip").unlink()
    info = json.loads((out / "run.json").read_text())
    (out / "run.json").write_text(json.dumps(info | {"status": "running"}))
    for s in ckpt.list_checkpoints(out / "checkpoints"):
        ckpt.vecnormalize_path(out / "checkpoints", s).unlink(missing_ok=True)
    with pytest.raises(RunError, match="no intact checkpoint"):
        resume(out, 640)


def test_retention_keeps_the_last_checkpoints_and_one_replay_buffer(config, tmp_path):
    out = tmp_path / "sac"
    run(config("sac"), out, 320, algo="sac", keep_checkpoints=2)
    d = out / "checkpoints"
    steps = ckpt.list_checkpoints(d)
    assert len(steps) == 2 and steps[0] >= 320 - 64
    buffers = sorted(d.glob("rl_model_replay_buffer_*"))
    assert buffers == [ckpt.replay_buffer_path(d, steps[0])]
    assert all(ckpt.vecnormalize_path(d, s).exists() for s in steps)


def test_benchmark_reuses_its_runs_and_refuses_to_replace_another(config, tmp_path, monkeypatch):
    import agents.zoo_config as zc

    out = tmp_path / "b"
    cfg = config()
    monkeypatch.setattr(zc, "default_config_path", lambda algo: tmp_path / f"{algo}.yml")
    first = _train_or_reuse(ENV_ID, "ppo", 0, 64, str(out), False, False, lambda m: None)
    model = (out / "final_model.zip").read_bytes()
    messages = []
    again = _train_or_reuse(ENV_ID, "ppo", 0, 64, str(out), False, False, messages.append)
    assert "reusing the finished run" in messages[0] and again["timesteps_done"] == first["timesteps_done"]
    assert (out / "final_model.zip").read_bytes() == model
    with pytest.raises(RunError, match="holds another run"):
        _train_or_reuse(ENV_ID, "ppo", 1, 64, str(out), False, False, lambda m: None)
    assert cfg
