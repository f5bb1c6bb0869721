"""``surg-envs benchmark --executor ray``: a tiny two-run benchmark through a local Ray, skipping finished runs on
re-run, retrying a run whose worker dies, and one-line errors for an unreachable address."""

import json
import os

import pytest

pytest.importorskip("ray")
pytest.importorskip("stable_baselines3")

from agents.executors import ExecutorError, RayExecutor, RunJob, finished_record, make_executor  # noqa: E402
from surg_envs.app.cli import main  # noqa: E402

ENV_ID = "SurgEnvs/TrocarTeleop-v1"


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the module (start-up takes seconds); executors made later reuse it."""
    ex = RayExecutor(lambda m: None, num_cpus=2)
    yield ex
    ex._owner = True
    ex.close()


def test_two_run_benchmark_through_ray_then_rerun_skips_finished_runs(local_ray, tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["benchmark", "--envs", ENV_ID, "--algos", "ppo", "--seeds", "2", "--timesteps", "256", "--episodes",
            "1", "--out", str(out), "--executor", "ray"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "submitted ppo seed 0" in err and "submitted ppo seed 1" in err and "(2/2 of this batch)" in err
    data = json.loads((out / "results.json").read_text())
    runs = data["envs"][ENV_ID]["agents"]["ppo"]["runs"]
    # the same run records as the local executor writes
    assert [r["seed"] for r in runs] == [0, 1]
    assert set(runs[0]) == {"seed", "run_dir", "timesteps", "device", "train_wall_time_s", "steps_per_s",
                            "aggregate", "curve"}
    assert runs[0]["timesteps"] >= 256 and "episode_return" in runs[0]["aggregate"]
    assert runs[0]["aggregate"] != runs[1]["aggregate"]  # two seeds, two different agents
    for r in runs:
        assert (out / "runs" / os.path.basename(r["run_dir"]) / "benchmark_run.json").is_file()
    # a re-run (the same jobs) trains nothing again and gives the same records (the CLI re-run takes this path;
    # not repeated here: the reference evaluations would double the test's time)
    model_times = [os.path.getmtime(os.path.join(r["run_dir"], "final_model.zip")) for r in runs]
    logs = []
    ex = RayExecutor(logs.append)
    for seed, r in enumerate(runs):
        job = RunJob(ENV_ID, "ppo", seed, 256, r["run_dir"], 1, True)
        assert ex.submit(job) == r
        assert finished_record(RunJob(ENV_ID, "ppo", seed, 512, r["run_dir"], 1, True)) is None  # other budget
    assert sum("skipping" in m for m in logs) == 2
    assert [os.path.getmtime(os.path.join(r["run_dir"], "final_model.zip")) for r in runs] == model_times


def test_a_run_whose_worker_dies_is_retried(local_ray, tmp_path):
    marker = tmp_path / "died_once"

    def dies_once(job, log):
        if not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)  # the worker process dies, as when killed or out of memory
        return {"seed": job.seed, "attempt": "second"}

    job = RunJob(ENV_ID, "ppo", 0, 10, str(tmp_path / "run"), 1)
    h = local_ray.submit(job, fn=dies_once)
    assert local_ray.gather([h]) == [{"seed": 0, "attempt": "second"}]
    assert marker.exists()
    assert json.loads((tmp_path / "run" / "benchmark_run.json").read_text())["run"]["attempt"] == "second"


def test_unreachable_address_and_bad_options_are_one_line_errors(tmp_path, capsys):
    with pytest.raises(ExecutorError, match="cannot reach a Ray cluster"):
        make_executor("ray", lambda m: None, "127.0.0.1:1")
    for argv, message in [(["--executor", "ray", "--address", "127.0.0.1:1"], "cannot reach a Ray cluster"),
                          (["--executor", "ray", "--address", "nohostport"], "must be HOST:PORT"),
                          (["--address", "127.0.0.1:6379"], "--address is for --executor ray")]:
        assert main(["benchmark", "--envs", ENV_ID, "--algos", "ppo", "--out", str(tmp_path / "b"), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "b").exists()
