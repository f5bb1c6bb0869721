"""SurgEnvs/TrocarTeleop-v1: the depth is not readable from the observation, the trocar closure is rigid and its
failure ends the episode; the policies' inputs carry nothing they should estimate."""

import gymnasium as gym
import numpy as np
import pytest

from tests.test_trocar_env import pivot_rotation_action

V1, V0 = "SurgEnvs/TrocarTeleop-v1", "SurgEnvs/TrocarTeleop-v0"
QUIET = dict(ft_force_noise_std=0.0, ft_torque_noise_std=0.0)


def depth_r2(env_id: str, episodes: int = 300, zero_steps: int = 0) -> float:
    """Held-out R^2 of a linear least-squares regression from the first observation (and ``zero_steps`` more under
    zero action) to the true depth: fitted on half of the episodes, scored on the other half."""
    env = gym.make(env_id)
    X, y = [], []
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        feats = [obs]
        for _ in range(zero_steps):
            obs, *_ = env.step(np.zeros(6, dtype=np.float32))
            feats.append(obs)
        X.append(np.concatenate(feats))
        y.append(info["true_depth_m"])
    env.close()
    X = np.hstack([np.asarray(X, dtype=float), np.ones((episodes, 1))])
    y = np.asarray(y)
    half = episodes // 2
    coef, *_ = np.linalg.lstsq(X[:half], y[:half], rcond=None)
    resid = y[half:] - X[half:] @ coef
    return 1.0 - float(np.mean(resid**2) / np.var(y[half:]))


def test_depth_cannot_be_regressed_from_the_first_observations():
    assert depth_r2(V1) < 0.10
    assert depth_r2(V1, episodes=300, zero_steps=2) < 0.10
    # the check can fail: on v0 (fixed incision, vertical start) the depth is read off the tip position
    assert depth_r2(V0, episodes=60) > 0.99


def test_privileged_observation_still_exposes_the_truth(make):
    env = make(V1, privileged=True)
    obs, info = env.reset(seed=3)
    sl = env.unwrapped.layout.slices
    assert obs[sl["true_depth"]][0] == pytest.approx(info["true_depth_m"], abs=1e-6)
    assert obs[sl["true_stiffness"]][0] == pytest.approx(info["wall_stiffness_N_m"], rel=1e-6)


def test_port_placement_is_drawn_per_episode_and_can_be_fixed(make):
    env = make(V1)
    bases = []
    for seed in range(5):
        env.reset(seed=seed)
        bases.append(env.unwrapped.arm.base_position.copy())
    assert np.ptp(np.array(bases), axis=0).min() > 0.01
    env = make(V1, port_position=(0.6, 0.02, 0.31), depth=0.15, shaft_tilt_deg=0.0)
    obs, info = env.reset(seed=0)
    tip = obs[env.unwrapped.layout.slices["tip_pos"]]
    # the tip starts d below the given port, straight down, in the robot base frame
    np.testing.assert_allclose(tip, (0.6, 0.02, 0.31 - 0.15), atol=2e-4)
    assert info["true_depth_m"] == pytest.approx(0.15, abs=1e-3)
    with pytest.raises(ValueError, match="tip_start_range"):
        make(V1, tip_start_range=((0.5, 0.6), (0.0, 0.1)))
    with pytest.raises(ValueError, match="shaft_tilt_deg"):
        make(V1, shaft_tilt_deg=45.0)


@pytest.mark.parametrize("depth", [0.05, 0.2, 0.35])
def test_rigid_closure_and_eq15_within_2_percent(make, depth):
    """Load the wall up to the hard force limit by rotating about a wrong pivot: the shaft stays within 1 mm of the
    incision; at rest the sensor's force (in the world) equals the wall's -g x_p within 2 % (Eq. 15)."""
    g = 500.0
    env = make(V1, depth=depth, stiffness=g, shaft_tilt_deg=0.0, hard_force_limit=25.0, **QUIET)
    env.reset(seed=0)
    u = env.unwrapped
    worst = 0.0
    action = pivot_rotation_action(env, depth - 0.15)  # the pivot 15 cm above the incision
    for _ in range(3000):
        _, _, term, trunc, info = env.step(action)
        assert not term, info["termination_reason"]
        worst = max(worst, info["closure_error_m"])
        if info["lateral_force_N"] > 20.0:
            break
    assert info["lateral_force_N"] > 20.0
    assert worst < 1e-3
    for _ in range(100):  # hold still: quasi-static
        _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    p = u.physics
    f_world = p.data.site_xmat[p.ft_sid].reshape(3, 3) @ p.ft_external()[:3]
    wall = -g * info["incision_displacement_m"]
    assert np.linalg.norm(f_world[:2] - wall) < 0.02 * np.linalg.norm(wall)
    # the trocar pushes perpendicular to the shaft, the wall spring is horizontal: the sensor's lateral force is
    # the wall force over the cosine of the shaft's tilt
    cos_tilt = abs(p.tip_rotation()[2, 2])
    assert info["lateral_force_N"] * cos_tilt == pytest.approx(np.linalg.norm(wall), rel=0.02)


def test_a_breaking_closure_ends_the_episode_with_its_reason(make):
    """A very stiff wall with the force limit raised and the legacy (soft) closure: the weld yields long before the
    force limit, and the episode ends with reason "trocar_closure" instead of running on with a separated chain
    (issue 17: v0 ran on to 9.97 m of separation)."""
    env = make(V1, depth=0.3, stiffness=1e5, hard_force_limit=1e4, shaft_tilt_deg=0.0, rigid_closure=False, **QUIET)
    env.reset(seed=0)
    action = pivot_rotation_action(env, 0.3 - 0.25, omega=0.3)
    for _ in range(500):
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert term and info["termination_reason"] == "trocar_closure"
    assert info["closure_error_m"] > 1e-3
    assert np.isfinite(info["lateral_force_N"])


def test_policy_params_hold_nothing_episode_specific():
    """What a policy may read besides the observation is the same in every episode, whatever the hidden depth,
    stiffness and port placement."""
    env = gym.make(V1)
    params = []
    for seed in range(4):
        env.reset(seed=seed)
        params.append(env.unwrapped.policy_params())
    assert all(p == params[0] for p in params)
    flat = str(params[0])
    for seed in range(4):
        env.reset(seed=seed)
        u = env.unwrapped
        for hidden in (u.arm.physics.depth, u.arm.physics.stiffness, *u.arm.base_position):
            assert f"{hidden:.6g}" not in flat


@pytest.mark.parametrize("port", [0.0, (0.6, 0.0, 0.6), (1.5, 0.0, 0.3)])
def test_unreachable_port_position_is_refused_at_make(port):
    """A port the arm cannot reach for the drawn start poses: one line naming port_position (was an IK RuntimeError
    at reset, or an episode ended by the first step)."""
    with pytest.raises(ValueError, match=r"^port_position=.*out of the arm's reach") as e:
        gym.make(V1, port_position=port)
    assert "\n" not in str(e.value)
    env = gym.make(V1, port_position=(0.6, 0.0, 0.3))  # reachable: resets and steps
    env.reset(seed=0)
    _, _, terminated, _, _ = env.step(np.zeros(env.action_space.shape))
    assert not terminated
