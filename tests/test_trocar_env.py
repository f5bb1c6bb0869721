"""Behaviour of SurgEnvs/TrocarTeleop-v0: the simulated trocar, the F/T sensor, the task, bad input."""

import gymnasium as gym
import numpy as np
import pytest

from surg_envs.envs.trocar_teleop import TrocarTeleopEnv
from surg_envs.geometry.trocar_kinematics import tip_twist_from_command

ENV_ID = "SurgEnvs/TrocarTeleop-v0"
QUIET = dict(ft_force_noise_std=0.0, ft_torque_noise_std=0.0)


def pivot_rotation_action(env, pivot_distance, omega=0.05):
    """Tip twist of a pure rotation omega about y_c whose pivot lies ``pivot_distance`` behind the tip."""
    twist = tip_twist_from_command(np.array([0.0, 0.0, omega, 0.0]), pivot_distance)
    return (twist / np.asarray(env.unwrapped.policy_params()["twist_scale"])).astype(np.float32)


def run(env, action, steps):
    forces, infos = [], []
    for _ in range(steps):
        _, _, term, trunc, info = env.step(action)
        forces.append(info["lateral_force_N"])
        infos.append(info)
        assert not (term or trunc), info["termination_reason"]
    return np.array(forces), infos


def test_zero_action_keeps_lateral_force_near_zero(make):
    env = make(ENV_ID, depth=0.15, stiffness=600.0, **QUIET)
    env.reset(seed=0)
    forces, infos = run(env, np.zeros(6, dtype=np.float32), 300)
    assert forces.max() < 0.1
    assert max(i["closure_error_m"] for i in infos) < 1e-3


def test_rotation_about_wrong_pivot_makes_force_grow_with_pivot_error(make):
    d = 0.15
    peaks = []
    for err in (0.0, 0.03, 0.06, 0.12):
        env = make(ENV_ID, depth=d, stiffness=500.0, **QUIET)
        env.reset(seed=0)
        forces, infos = run(env, pivot_rotation_action(env, d + err), 60)
        peaks.append(forces.max())
        # the shaft stays in the incision (closure sub-millimetre) even under load
        assert max(i["closure_error_m"] for i in infos) < 1e-3
    assert peaks[0] < 0.2, peaks  # pivoting about the true incision point: almost no force
    assert all(b > 1.5 * a for a, b in zip(peaks, peaks[1:])), peaks


def test_wall_behaves_like_eq15_and_torque_force_ratio_is_l_minus_d(make):
    d, g = 0.12, 400.0
    env = make(ENV_ID, depth=d, stiffness=g, **QUIET)
    env.reset(seed=0)
    _, infos = run(env, pivot_rotation_action(env, d + 0.1), 100)
    info = infos[-1]
    f = info["lateral_force_vec_N"]
    disp = info["incision_displacement_m"]
    # Eq. 15: |f| = g |x_p| (the wall spring is the only lateral load; damping is small at these speeds)
    assert np.linalg.norm(f) == pytest.approx(g * np.linalg.norm(disp), rel=0.1)
    # Appendix 1, Eq. 10: torque/force ratio = m = l - d (sensor to incision point)
    u = env.unwrapped
    wrench = u.physics.ft_external()
    m = np.linalg.norm(wrench[3:5]) / np.linalg.norm(wrench[:2])
    assert m == pytest.approx(0.40 - info["true_depth_m"], abs=0.01)
    # and the force opposes the incision displacement (expressed in F_c, x_c = -x_world at home)
    rot = u.physics.tip_rotation()
    f_world = rot[:, :2] @ f
    assert f_world[:2] @ disp < 0


def test_tool_weight_is_compensated_or_left_in(make):
    env = make(ENV_ID, depth=0.1, **QUIET)
    obs, _ = env.reset(seed=0)
    assert abs(obs[env.unwrapped.layout.slices["ft_force"]][2]) < 0.05
    env_raw = make(ENV_ID, depth=0.1, ft_gravity_compensation=False, **QUIET)
    obs_raw, _ = env_raw.reset(seed=0)
    weight = env_raw.unwrapped.physics.tool_mass * 9.81
    # z_s points down at home: left in, the weight reads as a load along +z_s
    assert obs_raw[env.unwrapped.layout.slices["ft_force"]][2] == pytest.approx(weight, rel=0.05)


def test_sensor_noise_and_bias_are_applied(make):
    env = make(ENV_ID, depth=0.1, ft_force_noise_std=0.0, ft_torque_noise_std=0.0, ft_force_bias=(1.0, -2.0, 0.5))
    obs, _ = env.reset(seed=0)
    # at rest the true lateral force is below 0.15 N (joint-servo compliance under the tool weight)
    np.testing.assert_allclose(obs[0:3], [1.0, -2.0, 0.5], atol=0.15)
    noisy = make(ENV_ID, depth=0.1, ft_force_noise_std=0.5, ft_torque_noise_std=0.0)
    noisy.reset(seed=0)
    samples = np.array([noisy.step(np.zeros(6, dtype=np.float32))[0][0:3] for _ in range(200)])
    assert 0.4 < samples.std(axis=0).mean() < 0.6


def test_privileged_observation_and_hidden_by_default(make):
    env = make(ENV_ID, depth=0.2, stiffness=700.0, privileged=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (31,)
    assert obs[29] == pytest.approx(0.2, abs=1e-3) and obs[30] == pytest.approx(700.0)
    assert make(ENV_ID).observation_space.shape == (29,)


def test_reset_draws_depth_and_stiffness_from_ranges_and_options_override(make):
    env = make(ENV_ID, depth_range=(0.08, 0.12), stiffness_range=(300.0, 310.0))
    draws = [env.reset(seed=s)[1] for s in range(5)]
    depths = [i["true_depth_m"] for i in draws]
    assert all(0.079 < x < 0.121 for x in depths) and len(set(np.round(depths, 6))) == 5
    assert all(300.0 <= i["wall_stiffness_N_m"] <= 310.0 for i in draws)
    _, info = env.reset(seed=0, options={"depth": 0.3, "stiffness": 1000.0})
    assert info["true_depth_m"] == pytest.approx(0.3, abs=1e-3) and info["wall_stiffness_N_m"] == 1000.0


def test_square_command_profile_matches_paper(make):
    env = make(ENV_ID)
    obs, info = env.reset(seed=0)
    amp = np.deg2rad(1.5)
    cmds = [info["command"]]
    for _ in range(999):
        cmds.append(env.step(np.zeros(6, dtype=np.float32))[4]["command"])
    cmds = np.array(cmds)
    assert np.allclose(np.abs(cmds[:, 1:3]), amp)
    assert np.all(cmds[:, [0, 3]] == 0.0)
    # over a full period each rate integrates to zero (up to one sample at a switching instant)
    assert abs(cmds[:, 1].sum()) <= 2 * amp + 1e-12 and abs(cmds[:, 2].sum()) <= 2 * amp + 1e-12
    # omega_x flips at T/4 and 3T/4 (angle: zero-mean triangle); omega_y is the same wave a quarter period later
    flips_x = np.flatnonzero(np.diff(np.sign(cmds[:, 1]))) + 1
    flips_y = np.flatnonzero(np.diff(np.sign(cmds[:, 2]))) + 1
    np.testing.assert_allclose(flips_x, [250, 750], atol=1)
    np.testing.assert_allclose(flips_y, [500], atol=1)


def test_smooth_random_profile_is_bounded_and_seeded(make):
    amp = (0.005, 0.02, 0.02, 0.01)
    env = make(ENV_ID, command_profile="smooth_random", command_amplitude=amp)
    cmd = lambda: np.array([env.step(np.zeros(6, dtype=np.float32))[4]["command"] for _ in range(300)])  # noqa
    env.reset(seed=3)
    a = cmd()
    env.reset(seed=3)
    b = cmd()
    env.reset(seed=4)
    c = cmd()
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(np.abs(a) <= np.array(amp) + 1e-12) and np.all(a.std(axis=0) > 0)


def test_joint_velocity_action_mode_moves_the_joints(make):
    env = make(ENV_ID, action_mode="joint_velocity", **QUIET)
    obs, _ = env.reset(seed=0)
    a = np.zeros(6, dtype=np.float32)
    a[5] = 0.01  # slow roll of the last joint: rotation about the shaft, keeps the trocar constraint
    for _ in range(50):
        obs2, _, term, trunc, info = env.step(a)
    q = env.unwrapped.layout.slices["joint_pos"]
    assert obs2[q][5] - obs[q][5] == pytest.approx(0.01 * 3.0 * 0.5, rel=0.1)
    assert info["lateral_force_N"] < 0.2


def test_excess_force_terminates_with_reason_and_cost(make):
    env = make(ENV_ID, depth=0.1, stiffness=800.0, force_limit=2.0, hard_force_limit=6.0, **QUIET)
    env.reset(seed=0)
    push = np.array([0.5, 0, 0, 0, 0, 0], dtype=np.float32)  # lateral tip translation: drags the incision
    costs = []
    for _ in range(500):
        _, _, term, trunc, info = env.step(push)
        costs.append(info["cost"])
        if term:
            break
    assert term and info["termination_reason"] == "lateral_force_limit"
    assert info["lateral_force_N"] > 6.0 and max(costs) == 1.0 and info["success"] is False


def test_horizon_truncates(make):
    env = make(ENV_ID, horizon_s=0.5)
    env.reset(seed=0)
    for i in range(100):
        _, _, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
        if trunc:
            break
    assert trunc and not term and i == 49 and info["termination_reason"] == "horizon"


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"stiffness": -5.0}, "stiffness"),
        ({"stiffness_range": (100.0, -1.0)}, "stiffness_range"),
        ({"depth": 0.45}, "depth"),
        ({"depth": -0.1}, "depth"),
        ({"depth_range": (0.0, 0.2)}, "depth_range"),
        ({"command_profile": "zigzag"}, "command_profile"),
        ({"control_freq": 30.0}, "control_freq"),
        ({"physics_dt": 0.005}, "physics_dt"),
        ({"action_mode": "torque"}, "action_mode"),
        ({"command_amplitude": (0.0, 1.0, 0.0, 0.0)}, "command_amplitude"),
        ({"ft_force_noise_std": -1.0}, "ft_force_noise_std"),
        ({"reward_weights": {"speed": 1.0}}, "reward_weights"),
        ({"hard_force_limit": 1.0}, "hard_force_limit"),
        ({"camera": "nope"}, "camera"),
    ],
)
def test_invalid_arguments_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make(ENV_ID, **kwargs)


def test_invalid_reset_option():
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="depth"):
        env.reset(seed=0, options={"depth": 1.0})
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options={"gravity": 1.0})


def test_control_rate_is_configurable():
    env = TrocarTeleopEnv(control_freq=50.0)
    assert env.n_substeps == 10 and env.control_dt == pytest.approx(0.02)
    assert env.metadata["render_fps"] == 50


def test_is_success_is_false_after_a_step_above_the_force_limit(make):
    """The episode reaches its horizon, but the lateral force exceeded force_limit: not a success; the same
    episode with a generous limit is one."""
    for force_limit, expected in ((0.05, False), (15.0, True)):
        env = make(ENV_ID, depth=0.2, stiffness=800.0, horizon_s=0.5, force_limit=force_limit, **QUIET)
        env.reset(seed=0)
        action = pivot_rotation_action(env, 0.05)  # pivots 15 cm off the incision: drags the wall
        while True:
            _, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        assert trunc and info["termination_reason"] == "horizon"
        assert info["is_success"] is expected, info["lateral_force_N"]
