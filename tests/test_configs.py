import gymnasium as gym
import pytest

from surg_envs.configs import available_configs, load_config


@pytest.mark.parametrize("name, depth, d0", [("trocar/krupa_fig3_scenario1", 0.1, 0.3),
                                              ("trocar/krupa_fig3_scenario2", 0.2, 0.02)])
def test_fig3_scenarios_build_envs(name, depth, d0):
    cfg = load_config(name)
    assert cfg["policy_kwargs"]["d0"] == d0
    env = gym.make(cfg["env_id"], **cfg["env_kwargs"])
    _, info = env.reset(seed=0)
    assert info["true_depth_m"] == pytest.approx(depth, abs=1e-3)
    env.close()


def test_every_shipped_config_loads():
    names = available_configs()
    assert len(names) >= 2
    for name in names:
        load_config(name)


def test_bad_configs(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("env_kwargs: [1, 2\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_config(bad)
    bad.write_text("envkwargs: {}\n")
    with pytest.raises(ValueError, match="unknown key"):
        load_config(bad)
    with pytest.raises(ValueError, match="named config"):
        load_config("trocar/nope")
