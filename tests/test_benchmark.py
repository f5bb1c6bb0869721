"""The benchmark runs end to end in quick mode (numbers are printed, never asserted)."""

import json

import pytest

from surg_envs.app.cli import main
from surg_envs.registration import env_ids


def test_bench_quick_mode_writes_json_and_markdown(tmp_path, capsys):
    js, md = tmp_path / "b.json", tmp_path / "b.md"
    assert main(["bench", "--quick", "--quiet", "--json", str(js), "--md", str(md)]) == 0
    data = json.loads(js.read_text())
    assert set(data["envs"]) == set(env_ids())
    for r in data["envs"].values():
        # the overhead is the ratio of the two throughputs measured in the same run
        assert r["overhead_factor"] == pytest.approx(r["raw_physics_steps_per_s"]["median"]
                                                     / r["steps_per_s"]["median"])
        assert set(r["vector_steps_per_s"]["gymnasium_async"]) == {"1", "2", "4"}
        assert r["overhead_factor_cpu"] == pytest.approx(r["raw_physics_steps_per_cpu_s"]["median"]
                                                         / r["steps_per_cpu_s"]["median"])
        assert 0.0 < r["physics_share"]["median"] < 1.0
    for env_id in ("SurgEnvs/VesselClamping-v0", "SurgEnvs/CleaningSuction-v0"):  # pixels via image_size / obs_width
        r = data["envs"][env_id]
        assert r["pixels_obs_fps"]["84x84"]["median"] > 0 and r["pixels_obs_fps_cpu"]["84x84"]["median"] > 0
        assert r["pixels_obs_steps_per_s"]["84x84"]["median"] > 0
    trocar = data["envs"]["SurgEnvs/TrocarTeleop-v0"]
    assert {"hybrid_constant", "hybrid_ls", "hybrid_adaptive"} <= set(trocar["policy_act_us"])
    assert "84x84" in trocar["render_fps"]
    assert "steps/s" in md.read_text() and "Reacher-v5" in capsys.readouterr().out


def test_bench_rejects_unknown_env(capsys):
    assert main(["bench", "--quick", "--envs", "SurgEnvs/Nope-v0"]) == 2
    assert "unknown env" in capsys.readouterr().err


def test_native_vector_overhead_is_against_the_rollout_of_the_same_models():
    """An env stepped on one MjData per env (VesselClamping) is still compared with ``mujoco.rollout``: the
    reference holds the env's own per-env models and states, and advancing it leaves the env's data alone."""
    import gymnasium as gym
    import numpy as np

    from surg_envs.app.bench import rollout_reference
    from surg_envs.vector.batch_physics import BatchPhysics

    venv = gym.make_vec("SurgEnvs/VesselClamping-v1", num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=3)
    ph = venv.physics
    ref = rollout_reference(ph)
    assert isinstance(ref, BatchPhysics) and ref.models is ph.models and ref.nthread == ph.nthread
    np.testing.assert_array_equal(ref.state, ph.state)
    before = ph.state.copy()
    assert ref.step().all()
    assert (ref.state[:, 0] > before[:, 0]).all() and np.array_equal(ph.state, before)
    ref.close()
    venv.close()
    trocar = gym.make_vec("SurgEnvs/TrocarTeleop-v1", num_envs=2, vectorization_mode="vector_entry_point")
    assert rollout_reference(trocar.physics) is None  # its own core is the rollout
    trocar.close()
