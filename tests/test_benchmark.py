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
