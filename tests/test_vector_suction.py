"""Native CleaningSuction vector env (issue 18, ``surg_envs/vector/suction.py``): the single env's trajectories
(to 1e-9, with resets, contacts, suction and terminations), Gymnasium's conventions, the same errors, the batched
calls (one rollout and one liquid call per step)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import surg_envs  # noqa: F401
from surg_envs.registration import entry
from tests.vector_trajectories import same_step_matches_next_step, single_trajectories, vector_trajectory

pytest.importorskip("numba")

SUCTION_IDS = ["SurgEnvs/CleaningSuction-v0", "SurgEnvs/CleaningSuction-v1", "SurgEnvs/CleaningSuction-v2"]
INFO = ("coverage", "residual_liquid", "spill_outside_region", "liquid_sucked_m3", "liquid_on_surface_m3",
        "jet_missed_m3", "tissue_force_N", "max_tissue_force_N", "sucking_tissue", "nozzle_distance_m", "cost",
        "success", "finished", "lateral_force_N", "closure_error_m", "time_s", "n_clipped_actions", "is_success")


def _actions(steps, n, seed, drift=0.35):
    """Random arm twists drifting down the shaft onto the organ (contacts, the tissue-force limit), some out of
    range (clipping); irrigation for the first 60 steps, then suction or the pump off (the finished test)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.2, 0.2, (steps, n, 7))
    a[:, :, 2] += drift
    a[::7, :, 0] = 1.4
    a[:60, :, 6] = 1.0
    a[60:, :, 6] = rng.choice([-1.0, 0.0, 0.0], size=(steps - 60, n))
    return a


def _compare(env_id, kwargs, n, steps, seed=10, action_seed=2, drift=0.35, actions=None):
    actions = _actions(steps, n, action_seed, drift) if actions is None else actions
    venv, got = vector_trajectory(env_id, kwargs, seed, actions, INFO)
    assert type(venv).__name__ == "CleaningSuctionVectorEnv"
    venv.close()
    want = single_trajectories(env_id, kwargs, [seed + i for i in range(n)], actions, INFO)
    for i in range(n):
        w = want[i]
        np.testing.assert_allclose(got["obs"][:, i], w["obs"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(got["reward"][:, i], w["reward"], rtol=1e-13, atol=1e-9)
        for k in ("terminated", "truncated"):
            np.testing.assert_array_equal(got[k][:, i], w[k])
        assert list(got["reason"][:, i]) == list(w["reason"])
        for k in INFO:  # to 1e-9 (the liquid volumes, ~1e-8 m^3: to 1e-9 of their scale, at least 1e-18 m^3)
            want_k = w[k].astype(float)
            tol = max(1e-9 * np.abs(want_k).max(initial=0.0), 1e-18) if k.endswith("_m3") else 1e-9
            np.testing.assert_allclose(got[k][:, i].astype(float), want_k, rtol=0, atol=tol, err_msg=k)
    return want


@pytest.mark.parametrize("env_id", ["SurgEnvs/CleaningSuction-v1", "SurgEnvs/CleaningSuction-v2"])
def test_native_matches_single_env_through_contacts_suction_and_resets(env_id):
    """400 steps of 3 envs: the nozzle reaches the organ (contact forces, sucking tissue, the tissue-force limit),
    the horizon ends the others; observations and rewards to 1e-9, flags and end reasons exactly."""
    want = _compare(env_id, {"horizon_s": 5.0}, 3, 400)
    reasons = {r for w in want for r in w["reason"].tolist()}
    assert {"tissue_force_limit", "horizon"} <= reasons
    assert any(w["sucking_tissue"].any() for w in want)
    assert any(w["liquid_sucked_m3"].max() > 0 for w in want)
    assert any(w["n_clipped_actions"].max() > 0 for w in want)


def test_a_deep_contact_needs_the_exact_solver_warm_start():
    """Slow twists straight down: one env presses the nozzle into the organ past the hard limit (8.7 N). With the
    rollout's finite-difference warm start its force drifts from the single env's by 1e-4 N within three steps;
    with the recomputed one it stays within 1e-9."""
    rng = np.random.default_rng(2)
    actions = rng.uniform(-0.15, 0.15, (260, 3, 7))
    actions[:, :, 2] += 0.35
    actions[:60, :, 6] = 1.0
    actions[60:, :, 6] = rng.choice([-1.0, 0.0], size=(200, 3))
    want = _compare("SurgEnvs/CleaningSuction-v1", {"horizon_s": 5.0, "coverage_goal": 0.02, "residual_goal": 1.0},
                    3, 260, actions=actions)
    assert max(w["tissue_force_N"].max() for w in want) > 8.0


def test_native_matches_single_env_when_the_task_finishes():
    """Loose goals, so some episodes end "finished" (pump off after suction, coverage reached): success flags and
    the finished reward exactly; v0's liquid model and the features' hold too."""
    kwargs = {"horizon_s": 6.0, "coverage_goal": 0.01, "residual_goal": 1.0}
    want = _compare("SurgEnvs/CleaningSuction-v0", kwargs, 3, 300, seed=3, action_seed=1, drift=0.5)
    assert any("finished" in w["reason"].tolist() for w in want)


def test_joint_velocity_actions_and_a_noise_free_tracker():
    _compare("SurgEnvs/CleaningSuction-v1", {"horizon_s": 1.0, "action_mode": "joint_velocity",
                                             "pixel_noise_std": 0.0, "ft_force_noise_std": 0.0}, 2, 120)


def test_same_step_autoreset_matches_next_step():
    kw = {"horizon_s": 0.2}
    actions = _actions(80, 2, 1)[:30]
    finals, nxt, same = same_step_matches_next_step("SurgEnvs/CleaningSuction-v1", kw, actions)
    assert finals >= 1
    nxt.close()
    same.close()


@pytest.mark.parametrize("env_id", SUCTION_IDS)
def test_registered_native_for_features_fallback_for_pixels(env_id):
    from surg_envs.vector.fallback import CleaningSuctionSyncVectorEnv
    from surg_envs.vector.suction import CleaningSuctionVectorEnv, make_cleaning_suction_vector_env

    assert entry(env_id).vector_entry_point == "surg_envs.vector.suction:make_cleaning_suction_vector_env"
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(venv, CleaningSuctionVectorEnv) and venv.native
    venv.close()
    fb = make_cleaning_suction_vector_env(1, obs_mode="pixels", obs_width=32, obs_height=32)
    assert isinstance(fb, CleaningSuctionSyncVectorEnv) and not fb.native
    fb.close()


def test_bad_input_gives_the_single_envs_errors():
    with pytest.raises(ValueError) as single_err:
        gym.make("SurgEnvs/CleaningSuction-v1", max_flow=-1.0)
    with pytest.raises(ValueError) as vec_err:
        gym.make_vec("SurgEnvs/CleaningSuction-v1", num_envs=2, vectorization_mode="vector_entry_point",
                     max_flow=-1.0)
    assert str(vec_err.value) == str(single_err.value)
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("SurgEnvs/CleaningSuction-v1", num_envs=0, vectorization_mode="vector_entry_point")
    from surg_envs.vector.suction import CleaningSuctionVectorEnv

    with pytest.raises(ValueError, match="obs_mode"):
        CleaningSuctionVectorEnv(2, obs_mode="pixels")
    venv = gym.make_vec("SurgEnvs/CleaningSuction-v1", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((2, 7)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action must have shape"):
        venv.step(np.zeros((2, 6)))
    bad = np.zeros((2, 7))
    bad[1, 6] = np.nan
    with pytest.raises(ValueError, match="action must be finite"):
        venv.step(bad)
    with pytest.raises(ValueError, match="reset options"):
        gym.make("SurgEnvs/CleaningSuction-v1").reset(options={"nope": 1})
    with pytest.raises(ValueError, match="reset options"):
        venv.reset(options={"nope": 1})
    venv.close()


def test_one_rollout_and_one_liquid_call_per_step(monkeypatch):
    venv = gym.make_vec("SurgEnvs/CleaningSuction-v1", num_envs=4, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    rollouts, liquid = [], []
    pool, lq = venv.physics._pool, venv.liquid
    real_rollout, real_kernel = pool.rollout, lq._kernel
    monkeypatch.setattr(pool, "rollout", lambda *a, **k: rollouts.append(1) or real_rollout(*a, **k))
    lq._kernel = lambda *a: liquid.append(len(a[4])) or real_kernel(*a)
    lq.nthread, lq._pool = 1, None
    a = np.zeros((4, 7))
    a[:, 6] = 1.0
    for _ in range(3):
        venv.step(a)
    assert rollouts == [1, 1, 1] and liquid == [4, 4, 4]
    venv.close()


def test_reference_policy_closed_loop_matches_the_single_env():
    """``sweep_and_suction`` (the paper's controller) driving 2 envs for 400 steps on each side: it irrigates and
    steers from the observation, so the loop only stays together if every observation does."""
    from baselines.registry import make_policy

    env_id, n, steps = "SurgEnvs/CleaningSuction-v1", 2, 400
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    obs, _ = venv.reset(seed=30)
    pols = [make_policy("sweep_and_suction", env_id, venv.single_observation_space, venv.single_action_space,
                        venv.policy_params()) for _ in range(n)]
    for i, p in enumerate(pols):
        p.reset(seed=i)
    got_obs, got_rew, got_jet = [obs], [], []
    for _ in range(steps):
        obs, r, te, tr, info = venv.step(np.stack([p.act(o) for p, o in zip(pols, obs)]))
        assert not (te | tr).any()
        got_obs.append(obs)
        got_rew.append(r)
        got_jet.append(info["liquid_jetted_m3"])
    venv.close()
    for i in range(n):
        env = gym.make(env_id).unwrapped
        o, _ = env.reset(seed=30 + i)
        p = make_policy("sweep_and_suction", env_id, env.observation_space, env.action_space, env.policy_params())
        p.reset(seed=i)
        np.testing.assert_array_equal(o, got_obs[0][i])
        for k in range(steps):
            o, r, *_ = env.step(p.act(o))
            np.testing.assert_allclose(o, got_obs[k + 1][i], rtol=0, atol=1e-9)
            assert abs(r - got_rew[k][i]) <= 1e-9
        assert got_jet[-1][i] > 0  # it irrigated
        env.close()


@pytest.mark.parametrize("env_id", ["SurgEnvs/CleaningSuction-v1", "SurgEnvs/CleaningSuction-v2"])
def test_an_unstable_step_ends_like_the_single_envs(env_id, monkeypatch):
    """A step whose physics MuJoCo resets (forced here on env 0): the last observation, the single env's
    ``_unstable_step`` reward (v2: the termination charge for the steps left), truncated, flagged; the next step
    resets env 0 while env 1 goes on."""
    actions = _actions(80, 2, 4)
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=50)
    for a in actions[:40]:
        last_obs, *_ = venv.step(a)
    real = venv.physics.step
    monkeypatch.setattr(venv.physics, "step", lambda idx=None: np.asarray(real(idx)) & (np.arange(2) != 0))
    obs, r, te, tr, info = venv.step(actions[40])
    monkeypatch.setattr(venv.physics, "step", real)
    assert tr[0] and not te[0] and info["sim_unstable"][0] and info["termination_reason"][0] == "sim_unstable"
    assert not info["sim_unstable"][1]
    np.testing.assert_array_equal(obs[0], last_obs[0])
    env = gym.make(env_id).unwrapped
    env.reset(seed=50)
    for a in actions[:40, 0]:
        env.step(a)
    env._apply_action(env._clip_action(actions[40, 0]))
    _, r_single, te_s, tr_s, info_s = env._unstable_step("forced", float(env.data.time))
    assert tr_s and not te_s
    assert abs(r[0] - r_single) <= 1e-9 * max(1.0, abs(r_single))
    for k, v in info_s["reward_terms"].items():
        assert abs(info["reward_terms"][k][0] - v) <= 1e-9 * max(1.0, abs(v)), k
    if env_id.endswith("v2"):
        assert info["reward_terms"]["termination"][0] > 0
    obs2, r2, te2, tr2, _ = venv.step(actions[41])
    assert r2[0] == 0.0 and not (te2[0] or tr2[0])  # the reset step
    np.testing.assert_array_equal(obs2[0], env.reset()[0])  # env 0's next episode, from its own generator
    venv.close()
    env.close()
