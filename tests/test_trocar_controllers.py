"""The trocar reference controllers: estimators on their own, the policies in the env, the Fig. 3 outcome."""

import json

import gymnasium as gym
import numpy as np
import pytest

from baselines.trocar.depth_estimation import AdaptiveDepth, LeastSquaresDepth
from baselines.registry import make_policy
from surg_envs.app.cli import main
from surg_envs.configs import load_config
from surg_envs.app.reproductions import krupa_fig3

ENV_ID = "SurgEnvs/TrocarTeleop-v0"
DT = 0.01


def test_least_squares_recovers_m_from_torque_force_ratio():
    est = LeastSquaresDepth(d0=0.3, dt=DT, shaft_length=0.4, f_th=0.5, t_th=0.03, hold_off=0.2)
    m_true = 0.25
    d_hats, frozen = [], []
    for i in range(300):
        f = 2.0 * np.array([np.cos(0.01 * i), np.sin(0.01 * i)])
        t = m_true * np.array([-f[1], f[0]])  # T = r_P x f with r_P = (0, 0, m)
        d_hats.append(est.update(f, t, np.zeros(4)))
        frozen.append(est.frozen)
    # hold-off T0 = 0.2 s: frozen for the first 20 samples, then exact
    assert all(frozen[:19]) and not any(frozen[21:])
    assert d_hats[-1] == pytest.approx(0.4 - m_true, abs=1e-12)


def test_least_squares_dead_zone_integrates_commanded_insertion():
    est = LeastSquaresDepth(d0=0.1, dt=DT, shaft_length=0.4)
    w = np.array([0.004, 0, 0, 0])
    for _ in range(100):  # 1 s inside the dead zone at 4 mm/s
        est.update(np.array([0.1, 0.0]), np.array([0.0, 0.01]), w)
    assert est.frozen and est.d_hat == pytest.approx(0.104)


def test_least_squares_window_forgets_old_data():
    est = LeastSquaresDepth(d0=0.2, dt=DT, shaft_length=0.4, forgetting=0.5, window=1.0, hold_off=0.0)
    f = np.array([2.0, 0.0])
    for m in (0.3, 0.1):  # m changes: after one window only the new value remains
        for _ in range(150):
            est.update(f, np.array([0.0, m * 2.0]), np.zeros(4))
    assert est.m_hat == pytest.approx(0.1, abs=1e-9)


@pytest.mark.parametrize("g_known", [True, False])
def test_adaptive_converges_on_the_eq16_model(g_known):
    """Simulate the closed loop of Eq. 16 (first order force dynamics) and check d_hat -> d (Eqs. 17 and 19)."""
    g, k, d = 500.0, 1e-3, 0.1
    est = AdaptiveDepth(d0=0.3, dt=1e-3, k=k, shaft_length=0.4, k1=3e-3 if g_known else 2.0,
                        g=g if g_known else None, g0=400.0, tau=0.02)
    f = np.zeros(2)
    w = np.deg2rad(1.5)
    for i in range(20000):
        t = i * 1e-3
        wx = w if (t % 10) < 2.5 or (t % 10) >= 7.5 else -w
        wy = w if ((t - 2.5) % 10) < 2.5 or ((t - 2.5) % 10) >= 7.5 else -w
        d_hat = est.update(f, np.zeros(2), np.array([0.0, wx, wy, 0.0]))
        f_dot = np.array([-g * k * f[0] - g * (d_hat - d) * wy, -g * k * f[1] + g * (d_hat - d) * wx])
        f = f + 1e-3 * f_dot
    assert est.d_hat == pytest.approx(d, abs=0.005)


def _policy(env, name, **kw):
    return make_policy(name, ENV_ID, env.observation_space, env.action_space, env.unwrapped.policy_params(), **kw)


@pytest.mark.parametrize("env_id", ["SurgEnvs/TrocarTeleop-v0", "SurgEnvs/TrocarTeleop-v1"])
@pytest.mark.parametrize("name", ["hybrid_constant", "hybrid_ls", "hybrid_adaptive"])
def test_policies_see_only_observations(env_id, name):
    """A policy built from an env with other hidden state (depth, stiffness, port placement) and fed the same
    observations acts identically: nothing it acts on comes from the simulator but the observation and the static
    policy_params()."""
    cfg = load_config("trocar/krupa_fig3_scenario1")
    env_a = gym.make(env_id, **cfg["env_kwargs"])
    obs_seq = [env_a.reset(seed=0)[0]]
    pol_a = _policy(env_a, name, d0=0.3)
    pol_a.reset(seed=0)
    actions_a = []
    for _ in range(150):
        actions_a.append(pol_a.act(obs_seq[-1]))
        obs_seq.append(env_a.step(actions_a[-1])[0])
    hidden = {**cfg["env_kwargs"], "depth": 0.3, "stiffness": 900.0}
    env_b = gym.make(env_id, **hidden)
    env_b.reset(seed=5)
    env_b.unwrapped.data.qvel[:] += 0.01  # simulator internals differ too
    pol_b = _policy(env_b, name, d0=0.3)
    pol_b.reset(seed=0)
    actions_b = [pol_b.act(o) for o in obs_seq[:-1]]
    np.testing.assert_array_equal(np.array(actions_a), np.array(actions_b))
    # and the estimate moved: the check is not passing on a policy that ignores its input
    assert pol_a.estimates["d_hat"] != 0.3 or name == "hybrid_constant"
    with pytest.raises(TypeError):
        pol_a.estimates["d_hat"] = 1.0  # read-only view


def test_policy_errors():
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="no parameter"):
        _policy(env, "hybrid_ls", gain=1.0)
    with pytest.raises(ValueError, match="d0"):
        _policy(env, "hybrid_constant", d0=2.0)
    with pytest.raises(ValueError, match="unknown policy"):
        _policy(env, "pid")
    env_j = gym.make(ENV_ID, action_mode="joint_velocity")
    with pytest.raises(ValueError, match="tip_twist"):
        _policy(env_j, "hybrid_ls")


@pytest.mark.parametrize("env_id", krupa_fig3.ENV_IDS)
def test_fig3_scenario1_qualitative_outcome(env_id):
    """Krupa et al. Fig. 3, first column: LS and adaptive keep the force under 2 N and under half of the constant
    case, and their d_hat ends within 10 % of d (v1: with the port at a random place and the shaft tilted)."""
    result = krupa_fig3.run(episodes=1, seed=0, progress=False, scenarios=krupa_fig3.SCENARIOS[:1],
                            which=("constant", "least squares", "adaptive (oracle g)"), env_id=env_id)
    scn = krupa_fig3.SCENARIOS[0]
    tr = {label: result["traces"][(scn, label)] for label in ("constant", "least squares", "adaptive (oracle g)")}
    f_const = krupa_fig3.max_force(tr["constant"])
    assert 3.0 < f_const < 8.0  # a few newtons, as in the paper (about +-5 N)
    for label in ("least squares", "adaptive (oracle g)"):
        f = krupa_fig3.max_force(tr[label])
        assert f < 2.0 and f < 0.5 * f_const, (label, f, f_const)
        d = tr[label]["depth"][-1]
        assert krupa_fig3.final_depth_errors(tr[label]) < 0.1 * d, label
    # the constant estimate does not move
    assert np.all(tr["constant"]["d_hat"] == 0.3)


def test_cli_evaluate_writes_json_table_and_plot(tmp_path, capsys):
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    code = main(["evaluate", "--config", "trocar/krupa_fig3_scenario1", "--policy", "hybrid_adaptive",
                 "--policy-kwargs", '{"g": 500}', "--episodes", "2", "--seed", "3", "--env-kwargs",
                 '{"horizon_s": 3.0}', "--json", str(out), "--plot", str(png), "--quiet"])
    assert code == 0
    table = capsys.readouterr().out
    assert "max_lateral_force_N" in table and "depth_convergence_time_s" in table
    data = json.loads(out.read_text())
    assert data["env_id"] == ENV_ID and data["seed"] == 3 and data["episodes"] == 2
    assert data["env_kwargs"]["depth"] == 0.1 and data["env_kwargs"]["horizon_s"] == 3.0
    assert data["policy"] == {"name": "hybrid_adaptive", "params": data["policy"]["params"]}
    assert data["policy"]["params"]["g"] == 500 and data["policy"]["params"]["d0"] == 0.3
    assert [ep["seed"] for ep in data["per_episode"]] == [3, 4]
    m = data["per_episode"][0]["metrics"]
    for key in ("max_lateral_force_N", "rms_lateral_force_N", "command_tracking_rms", "success",
                "final_depth_error_m", "depth_convergence_time_s"):
        assert key in m
    assert set(m["command_tracking_rms"]) == {"d_dot", "omega_x", "omega_y", "omega_z"}
    assert data["aggregate"]["max_lateral_force_N"]["n"] == 2
    assert "mujoco" in data["versions"] and png.stat().st_size > 10_000


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "--env", ENV_ID, "--policy", "nope"], "unknown policy"),
        (["evaluate", "--env", "SurgEnvs/Nope-v0", "--policy", "zero"], "unknown env"),
        (["evaluate", "--env", ENV_ID, "--policy", "zero", "--policy-kwargs", "{x"], "not valid JSON"),
        (["evaluate", "--config", "trocar/none", "--policy", "zero"], "named config"),
        (["evaluate", "--env", ENV_ID], "--policy is required"),
        (["reproduce", "nope"], "unknown reproduction"),
    ],
)
def test_cli_evaluate_errors(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_cli_rejects_policy_for_wrong_env(tmp_path, capsys, monkeypatch):
    from baselines import registry
    from baselines.simple import ZeroPolicy

    class OnlyOther(ZeroPolicy):
        name = "only_other"
        supported_envs = ("SurgEnvs/Other-v0",)

    monkeypatch.setitem(registry.POLICIES, "only_other", OnlyOther)
    assert main(["evaluate", "--env", ENV_ID, "--policy", "only_other"]) == 2
    assert "does not support" in capsys.readouterr().err


def test_bad_yaml_config_is_one_line_error(tmp_path, capsys):
    bad = tmp_path / "c.yaml"
    bad.write_text("env_kwargs: {depth: [0.1\n")
    assert main(["evaluate", "--config", str(bad), "--env", ENV_ID, "--policy", "zero"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not valid YAML" in err and len(err.splitlines()) == 1
