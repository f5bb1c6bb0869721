"""Issue 17, env side: lifecycle, physical validity, blow-ups scoring worst, horizon counting, strict validation,
MuJoCo's log location and the soak command."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import surg_envs  # noqa: F401
from surg_envs.app.cli import main
from surg_envs.metrics import recorder_for
from surg_envs.registration import env_ids
from surg_envs.validation import check_bool, check_int, check_number, check_positive, check_range_pair

TROCAR, HEART = "SurgEnvs/TrocarTeleop-v0", "SurgEnvs/BeatingHeart-v0"
ZERO = np.zeros(6, dtype=np.float32)


def zeros(env) -> np.ndarray:
    return np.zeros(env.action_space.shape, dtype=np.float32)


@pytest.mark.parametrize("env_id", env_ids())
def test_step_before_reset_and_after_the_end_raises(env_id):
    env = gym.make(env_id, horizon_s=0.05).unwrapped  # unwrapped: not Gymnasium's OrderEnforcing
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(zeros(env))
    env.reset(seed=0)
    while True:
        _, _, term, trunc, info = env.step(zeros(env))
        if term or trunc:
            break
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step(zeros(env))
    env.reset(seed=1)
    env.step(zeros(env))  # a reset clears it


@pytest.mark.parametrize("env_id", env_ids())
def test_vector_autoreset_still_works(env_id):
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", horizon_s=0.03)
    envs.reset(seed=0)
    for _ in range(10):  # several episode ends: the vector env resets before stepping again
        envs.step(np.zeros((2,) + envs.single_action_space.shape, dtype=np.float32))
    envs.close()


@pytest.mark.parametrize("env_id", env_ids())
def test_horizon_is_counted_in_steps(env_id):
    env = gym.make(env_id, horizon_s=0.2).unwrapped
    env.reset(seed=0)
    # accumulated time drifts: the horizon must not depend on it
    n = 0
    while True:
        env.data.time += 1e-3  # accumulated time that runs fast must not end the episode early
        _, _, term, trunc, info = env.step(zeros(env))
        n += 1
        if term or trunc:
            break
    assert info["termination_reason"] in ("horizon", "recording_end") and n == round(0.2 / env.control_dt)


def test_a_separated_trocar_chain_is_flagged_with_a_reason():
    # the case: a stiff wall and the hard force limit raised within its range pull the weld apart
    env = gym.make(TROCAR, stiffness=1e5, hard_force_limit=1e4)
    env.reset(seed=0)
    a = np.array([0, 0, 1, 0, 0, 0], dtype=np.float32)
    ret = 0.0
    for _ in range(2000):
        obs, r, term, trunc, info = env.step(a)
        ret += r
        assert info["closure_error_m"] < 0.05, "the chain separated without a flag"
        if term or trunc:
            break
    assert info["sim_unstable"] is True and trunc
    assert "equality constraint" in info["unstable_reason"]
    assert np.all(np.isfinite(obs))


def test_the_default_trocar_never_trips_the_validity_check():
    env = gym.make(TROCAR)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(300):
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        assert not info["sim_unstable"], info["unstable_reason"]
        if term or trunc:
            env.reset()


def _episode_metrics(env_id, corrupt_at, **kwargs):
    """Run zero actions; at step ``corrupt_at`` blow the physics up; return the recorder's metrics and return."""
    env = gym.make(env_id, horizon_s=1.0, **kwargs)
    rec = recorder_for(env_id)(env, None)
    obs, info = env.reset(seed=0)
    rec.on_reset(obs, info)
    i = 0
    while True:
        if i == corrupt_at:
            env.unwrapped.data.qvel[:] = 1e30
        obs, r, term, trunc, info = env.step(ZERO)
        rec.on_step(obs, r, info, {})
        i += 1
        if term or trunc:
            return rec.metrics(), info


def test_a_blown_up_heart_episode_scores_worst():
    good, _ = _episode_metrics(HEART, corrupt_at=-1)
    bad, info = _episode_metrics(HEART, corrupt_at=0)
    assert info["sim_unstable"] and bad["sim_unstable"] is True and good["sim_unstable"] is False
    # the issue: return 0 and 0 mm error, a perfect score
    assert bad["episode_return"] < good["episode_return"] - 1e4
    for k in ("rms_position_error_mm", "max_position_error_mm", "rms_orientation_error_deg"):
        assert bad[k] > good[k], k


def test_a_blown_up_trocar_episode_fails():
    good, _ = _episode_metrics(TROCAR, corrupt_at=-1)
    bad, _ = _episode_metrics(TROCAR, corrupt_at=3)
    assert good["success"] is True and bad["success"] is False
    assert bad["max_lateral_force_N"] > good["max_lateral_force_N"]
    assert bad["episode_return"] < good["episode_return"]


def test_heart_blow_up_from_a_huge_acceleration_limit_is_refused_or_costly():
    with pytest.raises(ValueError, match="max_linear_acceleration"):
        gym.make(HEART, max_linear_acceleration=1e30)


@pytest.mark.parametrize("kwargs, name", [
    ({"privileged": "false"}, "privileged"), ({"ft_gravity_compensation": 0}, "ft_gravity_compensation"),
    ({"force_limit": 1e-30}, "force_limit"), ({"horizon_s": "20"}, "horizon_s"), ({"width": 64.5}, "width"),
    ({"depth_range": ["a", "b"]}, "depth_range"), ({"command_profile": 3}, "command_profile"),
])
def test_meaningless_trocar_kwargs_are_refused_in_one_line(kwargs, name):
    with pytest.raises(ValueError, match=name) as e:
        gym.make(TROCAR, **kwargs)
    assert "\n" not in str(e.value)


def test_heart_control_freq_error_names_the_real_cause():
    gym.make(HEART, control_freq=50)  # twist_gain only matters in twist mode
    with pytest.raises(ValueError, match="control_freq=50"):
        gym.make(HEART, control_freq=50, action_mode="twist")


def test_numpy_inputs_are_accepted():
    env = gym.make(TROCAR, physics_dt=np.float32(0.002), depth_range=np.array([0.1, 0.2]), width=np.int64(64))
    assert env.unwrapped.control_dt == pytest.approx(0.01, abs=1e-12)
    env.reset(seed=0)


def test_validation_helpers():
    assert check_bool("b", np.bool_(True)) is True
    for bad in ("false", 1, None):
        with pytest.raises(ValueError, match="b must be True or False"):
            check_bool("b", bad)
    assert check_number("x", np.float32(0.002), 0, 0.002) == 0.002
    for bad in ("1", True, [1.0]):
        with pytest.raises(ValueError, match="x must be a number"):
            check_number("x", bad)
    assert check_int("n", np.int64(3)) == 3 and check_int("n", 3.0) == 3
    with pytest.raises(ValueError, match="integer"):
        check_int("n", 3.5)
    with pytest.raises(ValueError, match=r"\[0.1, inf\)"):
        check_positive("f", 1e-30, minimum=0.1)
    assert check_range_pair("r", np.array([1.0, 2.0]), 0, 3) == (1.0, 2.0)


def test_mujoco_log_never_lands_in_the_cwd(tmp_path):
    code = ("import numpy as np, gymnasium as gym, surg_envs\n"
            "env = gym.make('SurgEnvs/TrocarTeleop-v0'); env.reset(seed=0)\n"
            "env.unwrapped.data.qvel[:] = 1e30\n"
            "print(env.step(np.zeros(6, dtype=np.float32))[4]['sim_unstable'])\n")
    env = {k: v for k, v in os.environ.items() if k != "SURG_ENVS_MUJOCO_LOG"}
    env["PYTHONPATH"] = os.getcwd()
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.stdout.strip() == "True", r.stderr
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    # ...unless asked
    log = tmp_path / "logs" / "mj.txt"
    log.parent.mkdir()
    env["SURG_ENVS_MUJOCO_LOG"] = str(log)
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.stdout.strip() == "True" and "WARNING" in log.read_text()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_soak_reports_counts_as_json_and_table(tmp_path, capsys):
    out = tmp_path / "soak.json"
    assert main(["soak", "--env", TROCAR, HEART, "--steps", "150", "--quiet", "--json", str(out),
                 "--env-kwargs", '{"horizon_s": 0.5}']) == 0
    table = capsys.readouterr().out
    assert "| SurgEnvs/TrocarTeleop-v0 | random | 150 |" in table and "memory growth" in table
    records = json.loads(out.read_text())["soak"]
    for r in records:
        assert r["steps"] == 150 and r["episodes"] >= 2 and r["nonfinite_observations"] == 0
        assert sum(r["termination_reasons"].values()) == r["episodes"]
        assert "memory_growth_mb" in r and r["versions"]


def test_soak_counts_instability(monkeypatch):
    from surg_envs.app import soak
    from surg_envs.envs.mujoco_env import MujocoTaskEnv

    real = MujocoTaskEnv._invalid_reason
    calls = {"n": 0}

    def flaky(self):
        calls["n"] += 1
        return "injected" if calls["n"] % 50 == 0 else real(self)

    monkeypatch.setattr(MujocoTaskEnv, "_invalid_reason", flaky)
    r = soak.soak(TROCAR, 200, progress=False)
    assert r["unstable_steps"] == 4 and r["unstable_reasons"] == {"injected": 4}
    assert r["termination_reasons"].get("sim_unstable") == 4


@pytest.mark.parametrize("env_id", env_ids())
def test_a_non_finite_observation_ends_the_episode_with_a_flag(env_id, monkeypatch):
    env = gym.make(env_id).unwrapped
    obs0, _ = env.reset(seed=0)
    real = type(env)._observation
    monkeypatch.setattr(type(env), "_observation", lambda self: real(self) * np.float32(np.nan))
    obs, reward, term, trunc, info = env.step(zeros(env))
    assert info["sim_unstable"] and trunc and "non-finite" in info["unstable_reason"]
    np.testing.assert_array_equal(obs, obs0)  # the last valid observation
    assert np.isfinite(reward)
