"""The opt-in ``action_mode="fulcrum_twist"`` of the shared trocar arm (``TrocarArm``, Krupa et al. Eq. 5 around a
4-DOF command): the mapping, that it reads measured quantities only, that its force loop unloads the trocar, the
action spaces it gives, and that the default modes are untouched."""

import gymnasium as gym
import numpy as np
import pytest

import surg_envs  # noqa: F401
from surg_envs.envs import trocar_arm
from surg_envs.geometry.trocar_kinematics import transport_matrix_M
from surg_envs.models.trocar import TrocarPhysics

CLAMP = "SurgEnvs/VesselClamping-v2"
SUCTION = "SurgEnvs/CleaningSuction-v2"


@pytest.fixture(scope="module")
def clamp_env():
    env = gym.make(CLAMP, action_mode="fulcrum_twist")
    env.reset(seed=3)
    yield env
    env.close()


@pytest.mark.parametrize("env_id", [CLAMP, SUCTION])
def test_action_spaces(env_id):
    env = gym.make(env_id, action_mode="fulcrum_twist")
    assert env.action_space.shape == (5,)
    obs, _ = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.full(5, 0.3, np.float32))
    assert np.isfinite(r) and np.all(np.isfinite(obs))
    assert info.get("n_clipped_actions", 0) == 0
    with pytest.raises(ValueError):
        env.step(np.zeros(7, np.float32))  # the 7-d action of the default mode is refused
    env.close()
    assert gym.make(env_id).action_space.shape == (7,)  # the default stays the 6-d twist and the tool


def test_measured_force_is_the_observed_one(clamp_env):
    env = clamp_env.unwrapped
    arm = env.arm
    sl = env.layout.slices["ft_force"]
    for _ in range(5):
        obs, *_ = clamp_env.step(np.array([0.5, 0.2, -0.3, 0.1, 0.0], np.float32))
        assert np.array_equal(arm.measured_force_xy, obs[sl][:2].astype(float))
    # the observation is noisy (0.05 N): the loop's input is not the true force
    assert not np.allclose(arm.measured_force_xy, arm.true_ft[:2], atol=1e-6)


def test_mapping_is_eq5_on_measured_quantities_only(clamp_env, monkeypatch):
    """q_dot* = J_N^{-1} M(d_hat) (k f_x, k f_y, W*) with f the measured force, d_hat the constant ``fulcrum_depth``;
    true depth, stiffness, port displacement and the true wrench are poisoned and must not be read."""
    env = clamp_env.unwrapped
    arm = env.arm
    p = arm.physics
    a = np.array([0.4, -0.7, 0.2, 0.9])
    f = np.array([1.5, -2.5])
    arm.measured_force_xy = f.copy()
    w = a * arm.command_limits
    expected_twist = transport_matrix_M(trocar_arm.FULCRUM_DEPTH) @ np.concatenate([trocar_arm.FULCRUM_GAIN * f, w])
    p.update_jacobian()
    jac = p._jac.copy()
    expected_qdot = np.linalg.solve(jac, expected_twist)

    def poisoned(self):
        raise AssertionError("the fulcrum_twist mapping read a privileged quantity")

    for name in ("depth", "stiffness"):
        monkeypatch.setattr(TrocarPhysics, name, property(poisoned))
    monkeypatch.setattr(TrocarPhysics, "incision_displacement", poisoned)
    monkeypatch.setattr(TrocarPhysics, "ft_external", poisoned)
    arm.true_ft = np.full(6, np.nan)
    arm._ft_list = [float("nan")] * 6
    arm.lateral = float("nan")
    np.testing.assert_allclose(arm.fulcrum_tip_twist(a), expected_twist, rtol=1e-12, atol=1e-15)
    arm.apply(a)
    assert not arm.saturated
    np.testing.assert_allclose(p.data.ctrl[p.arm_act], expected_qdot, rtol=1e-9, atol=1e-12)


def _max_lateral(gain, steps=150):
    env = gym.make(CLAMP, action_mode="fulcrum_twist", fulcrum_gain=gain, depth=0.06, stiffness=500.0,
                   max_angular_velocity=0.35)
    env.reset(seed=1)
    a = np.array([0.0, 0.5, 0.0, 0.0, 0.0])  # 0.175 rad/s about x_c, about a point 9 cm off the true port
    peak = 0.0
    for _ in range(steps):
        *_, term, trunc, info = env.step(a)
        peak = max(peak, info["lateral_force_N"])
        if term or trunc:
            return peak, True
    env.close()
    return peak, False


def test_force_loop_unloads_the_trocar():
    """With the depth estimate 9 cm off (d_hat 0.15 m, true 0.06 m) the rotations load the wall; the loop keeps the
    lateral force near e omega / k = 1.6 N where the open loop (k = 0) loads it at e omega g = 7.9 N/s."""
    closed, closed_ended = _max_lateral(trocar_arm.FULCRUM_GAIN)
    open_, _ = _max_lateral(0.0)
    assert not closed_ended
    assert closed < 2.5
    assert open_ > 3.0 * closed


def test_bad_arguments_and_teleop():
    with pytest.raises(ValueError, match="fulcrum_gain"):
        gym.make(CLAMP, action_mode="fulcrum_twist", fulcrum_gain=-1.0)
    with pytest.raises(ValueError, match="fulcrum_depth"):
        gym.make(SUCTION, action_mode="fulcrum_twist", fulcrum_depth=1.0)
    with pytest.raises(ValueError, match="action_mode"):
        gym.make("SurgEnvs/TrocarTeleop-v1", action_mode="fulcrum_twist")


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_clamping_v2_agent_rows_use_the_fulcrum_interface(algo):
    """configs/agents/{sac,td3}.yml: the VesselClamping-v2 rows load and train and evaluate on ``fulcrum_twist``
    (evaluation kwargs = training kwargs + ``eval_env_kwargs``, a 5-d action space); on CleaningSuction-v2 the SAC row
    uses it too (with a training-only horizon, tests/test_config_env_kwargs.py), the TD3 row keeps the default
    interface (no TD3 recipe learned there)."""
    zoo_config = pytest.importorskip("agents.zoo_config")
    hp, _ = zoo_config.load_hyperparameters(algo, CLAMP)
    train_kw = hp["env_kwargs"]
    eval_kw = {**train_kw, **hp["eval_env_kwargs"]}
    for kw in (train_kw, eval_kw):
        assert kw["action_mode"] == "fulcrum_twist"
        assert (kw["max_linear_velocity"], kw["max_angular_velocity"]) == (0.01, 0.1)
    assert eval_kw["termination_charge_steps"] == 0 and train_kw["termination_charge_steps"] == 200
    env = gym.make(CLAMP, **eval_kw)
    assert env.action_space.shape == (5,)
    env.close()
    suction, _ = zoo_config.load_hyperparameters(algo, SUCTION)
    assert suction["env_kwargs"].get("action_mode", "tip_twist") == {"sac": "fulcrum_twist", "td3": "tip_twist"}[algo]


@pytest.mark.parametrize("env_id", ["SurgEnvs/VesselClamping-v2", "SurgEnvs/CleaningSuction-v2"])
def test_fulcrum_twist_vectorizes_through_the_fallback_and_the_native_env_refuses_it(env_id):
    """The native clamping/suction vector envs batch only tip_twist/joint_velocity: their entry points hand
    fulcrum_twist to the SyncVectorEnv fallback (5-d actions step), the native class names the parameter."""
    import gymnasium as gym

    from surg_envs.vector.clamping import VesselClampingVectorEnv
    from surg_envs.vector.suction import CleaningSuctionVectorEnv

    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", action_mode="fulcrum_twist")
    assert not venv.native and venv.single_action_space.shape == (5,)
    venv.reset(seed=0)
    venv.step(np.zeros((2, 5)))
    venv.close()
    native = VesselClampingVectorEnv if "Clamping" in env_id else CleaningSuctionVectorEnv
    with pytest.raises(ValueError, match="action_mode must be one of"):
        native(2, action_mode="fulcrum_twist")
