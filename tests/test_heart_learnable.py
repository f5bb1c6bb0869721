"""BeatingHeart-v2's learnable reward and the initial-offset curriculum (env behaviour only, no training)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import surg_envs  # noqa: F401
from baselines.registry import policy_for

V0, V2 = "SurgEnvs/BeatingHeart-v0", "SurgEnvs/BeatingHeart-v2"


def _feedback_rollout(env_id, steps=400, **kwargs):
    env = gym.make(env_id, horizon_s=steps / 100.0, **kwargs)
    pol = policy_for(env.unwrapped, "heart_feedback")
    pol.reset(seed=0)
    obs, _ = env.reset(seed=3)
    rewards, infos = [], []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(pol.act(obs))
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    env.close()
    return np.array(rewards), infos


def test_v2_reward_is_order_one_at_the_feedback_operating_point_and_log_of_eq12():
    rewards, infos = _feedback_rollout(V2)
    assert len(rewards) == 400
    tail = rewards[100:]  # after the initial offset is removed
    assert -1.5 < tail.mean() < -0.05
    for r, info in zip(rewards, infos):
        assert r == pytest.approx(-(math.log1p(info["J_tran"]) + math.log1p(info["J_rot"])), rel=1e-9, abs=1e-12)
    # v0 keeps Eq. 12's -J exactly
    rewards0, infos0 = _feedback_rollout(V0, steps=50)
    assert rewards0 == pytest.approx([-i["J"] for i in infos0], rel=1e-9)


def test_v2_termination_costs_the_log_reward_at_the_runaway_distance_for_the_steps_left():
    env = gym.make(V2, horizon_s=1.0, initial_offset_m=0.0, initial_offset_deg=0.0)
    env.reset(seed=0)
    action = np.zeros(6, dtype=np.float32)
    action[3] = 1.0  # full linear acceleration along x: runs away
    for _ in range(100):
        _, r, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert term and info["termination_reason"] == "runaway"
    steps_left = round((1.0 - info["time_s"]) / 0.01)
    assert steps_left > 0
    expected = steps_left * math.log1p(0.5 * 1e6 * 0.05**2)
    assert -r == pytest.approx(expected + math.log1p(info["J_tran"]) + math.log1p(info["J_rot"]), rel=1e-9)
    env.close()


def _start_errors(**kwargs):
    env = gym.make(V2, **kwargs)
    out = []
    env.reset(seed=0)
    for _ in range(6):
        _, info = env.reset()
        out.append((info["position_error_mm"], info["orientation_error_deg"]))
    env.close()
    return np.array(out)


def test_offset_curriculum_grows_the_start_offsets_linearly_to_the_full_range():
    full = _start_errors()
    cur = _start_errors(offset_curriculum_episodes=20)  # episodes 2..7 of 20: fraction 0.1 .. 0.35
    env = gym.make(V2, offset_curriculum_episodes=4).unwrapped
    fractions = []
    for _ in range(6):
        fractions.append(env.offset_fraction())
        env.reset(seed=len(fractions))
    assert fractions == pytest.approx([0.25, 0.5, 0.75, 1.0, 1.0, 1.0])
    assert gym.make(V2).unwrapped.offset_fraction() == 1.0
    # same random draws, scaled: the curriculum's offsets are its fraction of the full ones
    for k, (f_pos, f_rot) in enumerate(full):
        frac = (k + 2) / 20
        assert cur[k, 1] == pytest.approx(frac * f_rot, rel=1e-3, abs=1e-3)
        assert cur[k, 0] < 0.5 * f_pos + 0.2
    assert full[:, 1].max() > 2.0  # the full offsets are not small


def test_bad_learnable_arguments_are_refused_in_one_line():
    with pytest.raises(ValueError, match="reward_form"):
        gym.make(V2, reward_form="exp")
    with pytest.raises(ValueError, match="offset_curriculum_episodes"):
        gym.make(V2, offset_curriculum_episodes=-1)


def _hold(action, mode, steps=30):
    env = gym.make(V2, action_mode=mode, initial_offset_m=0.0, initial_offset_deg=0.0, respiration_scale=0.0,
                   cardiac_scale=0.0, pose_noise_pos_m=0.0, pose_noise_rot_deg=0.0)
    obs, _ = env.reset(seed=0)
    p0 = obs[7:10].copy()
    for _ in range(steps):
        obs, *_ = env.step(np.asarray(action, dtype=np.float32))
    env.close()
    return obs[7:10] - p0, obs[14:20]


def test_origin_twist_commands_the_tool_origin_velocity_so_rotating_leaves_the_origin_in_place():
    spin = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]  # 1 rad/s about world x at the default 2 rad/s limit
    moved_spatial, _ = _hold(spin, "twist")
    moved_origin, tw = _hold(spin, "origin_twist")
    # the spatial twist (omega, v) with v = 0 swings the origin (~0.12 m from the world origin) at omega x p
    assert np.linalg.norm(moved_spatial) > 0.02
    assert np.linalg.norm(moved_origin) < 1e-4
    assert tw[0] == pytest.approx(1.0, rel=0.02)
    # the linear part is the origin's velocity: 0.1 m/s along y for 0.3 s (the loop settles in ~0.1 s)
    moved, _ = _hold([0, 0, 0, 0, 0.5, 0], "origin_twist")
    assert moved[1] == pytest.approx(0.1 * 0.3 - 0.1 / 50.0, rel=0.05)
    assert abs(moved[0]) < 1e-4 and abs(moved[2]) < 1e-4


def test_a_linear_feedback_of_the_relative_errors_in_origin_twist_mode_tracks_as_well_as_heart_feedback():
    """Representability: ``a = -K (R_h e_p / v_max, R_h e_r / w_max)``, read from the observation only."""
    from surg_envs.geometry import se3

    env = gym.make(V2, action_mode="origin_twist", max_linear_velocity=0.1, max_angular_velocity=1.0,
                   horizon_s=6.0)
    obs, _ = env.reset(seed=10_000)
    errs = []
    while True:
        r_h = se3.quat_to_mat(obs[3:7].astype(float))
        a = np.concatenate([-40.0 * r_h @ obs[33:36] / 1.0, -40.0 * r_h @ obs[30:33] / 0.1])
        obs, _, term, trunc, info = env.step(np.clip(a, -1, 1).astype(np.float32))
        errs.append((info["position_error_mm"], info["orientation_error_deg"]))
        if term or trunc:
            break
    env.close()
    rms = np.sqrt(np.mean(np.square(errs[100:]), axis=0))
    assert len(errs) == 600 and not term
    assert rms[0] < 0.92 and rms[1] < 0.7  # heart_feedback on v2: 0.92 mm, 0.62 deg


def test_relative_obs_mode_keeps_only_the_feedback_blocks_with_the_same_values():
    full, rel = gym.make(V2), gym.make(V2, obs_mode="relative")
    layout = rel.unwrapped.policy_params()["obs_layout"]
    assert sorted(layout) == sorted(["relative_position_error", "relative_rotation_error", "tool_twist",
                                     "ventilator_phase", "cardiac_phase"])
    assert rel.observation_space.shape == (16,)
    full_layout = full.unwrapped.policy_params()["obs_layout"]
    o_full, _ = full.reset(seed=1)
    o_rel, _ = rel.reset(seed=1)
    for _ in range(5):
        a = np.full(6, 0.1, dtype=np.float32)
        o_full, *_ = full.step(a)
        o_rel, *_ = rel.step(a)
    for name, (lo, hi) in layout.items():
        assert np.array_equal(o_rel[lo:hi], o_full[slice(*full_layout[name])]), name
    assert gym.make(V2, obs_mode="relative", privileged=True).observation_space.shape == (16 + 19,)
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make(V2, obs_mode="pixels")


def _shaped_rollout(action_fn, steps, **kwargs):
    env = gym.make(V2, horizon_s=steps / 100.0, **kwargs)
    obs, info0 = env.reset(seed=4)
    rows = [(0.0, info0)]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(np.asarray(action_fn(obs), dtype=np.float32))
        rows.append((r, info))
        if term or trunc:
            break
    env.close()
    return rows, term


def test_potential_shaping_is_gamma_phi_next_minus_phi_and_telescopes():
    """``shaping_scales=(s_mm, s_deg)``: the term is ``gamma Phi(s') - Phi(s)``, ``Phi = -(e_mm / s_mm + e_deg /
    s_deg)`` from the true errors (Ng et al. 1999), the other terms unchanged; its discounted sum is
    ``gamma^T Phi(s_T) - Phi(s_0)`` whatever the policy does."""
    gamma, s_mm, s_deg = 0.8, 2.0, 0.5
    rng = np.random.default_rng(0)
    rows, term = _shaped_rollout(lambda o: rng.uniform(-0.3, 0.3, 6), 150, shaping_scales=(s_mm, s_deg),
                                 shaping_gamma=gamma, action_mode="origin_twist", max_linear_velocity=0.1,
                                 max_angular_velocity=1.0)
    assert not term and len(rows) == 151
    phi = [-(i["position_error_mm"] / s_mm + i["orientation_error_deg"] / s_deg) for _, i in rows]
    disc = 0.0
    for t, (r, info) in enumerate(rows[1:]):
        f = info["reward_terms"]["shaping"]
        assert f == pytest.approx(gamma * phi[t + 1] - phi[t], rel=1e-9, abs=1e-12)
        assert info["reward_weights"]["shaping"] == 1.0
        assert r == pytest.approx(f - math.log1p(info["J_tran"]) - math.log1p(info["J_rot"]), rel=1e-9, abs=1e-12)
        disc += gamma**t * f
    assert disc == pytest.approx(gamma**150 * phi[-1] - phi[0], rel=1e-9, abs=1e-9)
    assert abs(phi[0]) > 1.0  # the start offsets make the potential non-trivial
    # without shaping_scales there is no shaping term (v0-v3 as before)
    plain, _ = _shaped_rollout(lambda o: np.zeros(6), 3)
    assert "shaping" not in plain[1][1]["reward_terms"] and "shaping" not in plain[1][1]["reward_weights"]


def test_shaping_potential_is_zero_at_termination_and_the_charge_is_capped():
    """A terminating step: ``Phi(s') = 0`` (so the shaping term is ``-Phi(s)``) and, with
    ``termination_charge_steps = N``, the termination term charges ``min(steps left, N)`` steps at the runaway
    distance's log reward."""
    push = np.array([0, 0, 0, 1.0, 0, 0], dtype=np.float32)  # 0.1 m/s along x: runaway (5 cm) in ~0.5 s
    kw = dict(action_mode="origin_twist", max_linear_velocity=0.1, max_angular_velocity=1.0,
              initial_offset_m=0.0, initial_offset_deg=0.0)
    for cap in (0, 7):
        rows, term = _shaped_rollout(lambda o: push, 300, shaping_scales=(1.0, 1.0), termination_charge_steps=cap,
                                     **kw)
        assert term and rows[-1][1]["termination_reason"] == "runaway"
        (_, before), (r, last) = rows[-2], rows[-1]
        left = round((3.0 - last["time_s"]) / 0.01)
        assert left > 100
        charged = left if cap == 0 else cap
        assert last["reward_terms"]["termination"] == pytest.approx(charged * math.log1p(0.5e6 * 0.05**2), rel=1e-9)
        phi_before = -(before["position_error_mm"] + before["orientation_error_deg"])
        assert last["reward_terms"]["shaping"] == pytest.approx(-phi_before, rel=1e-9)


def test_bad_shaping_and_charge_arguments_are_refused_in_one_line():
    for kwargs, name in (({"shaping_scales": (1.0, -1.0)}, "shaping_scales"), ({"shaping_scales": "x"}, "shaping_scales"),
                         ({"shaping_scales": (1.0, 1.0), "shaping_gamma": 0.0}, "shaping_gamma"),
                         ({"shaping_gamma": 1.5}, "shaping_gamma"),
                         ({"termination_charge_steps": -1}, "termination_charge_steps"),
                         ({"termination_charge_steps": 2.5}, "termination_charge_steps")):
        with pytest.raises(ValueError, match=name) as exc:
            gym.make(V2, **kwargs)
        assert "\n" not in str(exc.value)


def test_the_vector_entry_point_sends_shaping_and_the_charge_cap_to_the_fallback_with_the_same_rewards():
    from surg_envs.vector.heart import BeatingHeartVectorEnv

    kw = dict(shaping_scales=(1.0, 1.0), termination_charge_steps=50, horizon_s=0.3)
    venv = gym.make_vec(V2, num_envs=2, vectorization_mode="vector_entry_point", **kw)
    assert not isinstance(venv, BeatingHeartVectorEnv)
    with pytest.raises(ValueError, match="fallback"):
        BeatingHeartVectorEnv(2, **{k: v for k, v in kw.items() if k != "horizon_s"})
    with pytest.raises(ValueError, match="fallback"):
        BeatingHeartVectorEnv(2, termination_charge_steps=50)
    env = gym.make(V2, **kw)
    venv.reset(seed=[5, 6])
    env.reset(seed=5)
    a = np.full((2, 6), 0.05, dtype=np.float32)
    for _ in range(10):
        _, r, *_ = venv.step(a)
        _, r1, *_ = env.step(a[0])
        assert r[0] == pytest.approx(r1, rel=1e-9)
    venv.close()
    env.close()
