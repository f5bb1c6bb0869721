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


def test_reproduction_progress_says_what_how_far_and_time_left(capsys):
    import io

    from surg_envs.app.reproductions import Progress

    buf = io.StringIO()
    bar = Progress("demo", "stepping", 4, " s", every_s=0.0, stream=buf)
    bar.update(1)
    bar.update(4)
    lines = buf.getvalue().splitlines()
    assert lines[0] == "[demo] stepping: 0/4 s ..."
    assert lines[1].startswith("[demo] stepping: 1/4 s, ") and "s left" in lines[1]
    assert lines[2].endswith("done")
    quiet = io.StringIO()
    Progress("demo", "x", 2, enabled=False, stream=quiet).update(2)
    assert quiet.getvalue() == ""


def test_duindam_fig4_prints_progress_unless_quiet(capsys):
    from surg_envs.app.reproductions import duindam_fig4

    duindam_fig4.run(horizon_s=0.2, snapshots=False, progress=True)
    err = capsys.readouterr().err
    assert "[duindam-fig4] heart_perfect on BeatingHeart-v0 at 1000 Hz: 0/0.2 s simulated" in err
    assert "0.2/0.2 s simulated" in err and "done" in err
    duindam_fig4.run(horizon_s=0.05, snapshots=False, progress=False)
    assert capsys.readouterr().err == ""


def test_bench_progress_is_readable_not_raw_dicts():
    from surg_envs.app.bench import readable

    text = readable({"gymnasium_async": {"1": 716.2, "2": 1703.0},
                     "render": {"84x84": {"min": 150.0, "median": 151.0, "max": 152.0}}})
    assert text == "gymnasium_async: (1=716, 2=1,703); render: (84x84: 150 / 151 / 152 (min / median / max))"
    assert "{" not in readable({"window_s": 2.0, "triangular": {"batch_fit_s": 3.94}})


def _rows(group_key, groups, policies):
    agg = {"rms_position_error_mm": {"mean": 1.5, "std": 0.2, "n": 2}, "survived_fraction": {"mean": 1.0, "std": 0}}
    return [{group_key: g, "policy": p, "aggregate": agg, "steady_rms_position_error_mm": {"mean": 1.0, "std": 0.1}}
            for g in groups for p in policies]


def test_heart_reproductions_write_a_figure(tmp_path):
    import numpy as np

    from surg_envs.app.reproductions import heart_comparison as hc
    from surg_envs.app.reproductions import heart_recordings as hr

    t = np.linspace(0, 20, 50)
    result = {"rows": _rows("condition", list(hc.CONDITIONS), hc.POLICIES), "episodes": 2, "seed": 0,
              "traces": {(c, p): {"t": t, "position_error_mm": 1 + t} for c in hc.CONDITIONS for p in hc.POLICIES}}
    paths = hc.write(result, str(tmp_path / "hc"))
    assert (tmp_path / "hc" / "heart_comparison.png").stat().st_size > 10000 and "figure" in paths
    assert "traces" not in json.loads((tmp_path / "hc" / "heart_comparison.json").read_text())
    result = {"env_id": hr.ENV_ID, "rows": _rows("input", ["a", "b"], hr.POLICIES), "episodes": 1, "seed": 0}
    hr.write(result, str(tmp_path / "hr"))
    assert (tmp_path / "hr" / "heart_recordings.png").stat().st_size > 10000
