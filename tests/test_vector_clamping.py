"""The native VesselClamping vector env (``surg_envs/vector/clamping.py``): the single env's trajectories for the same
seeds (random actions with contacts, terminations and resets; the reference policy through to the clamp), Gymnasium's
autoreset conventions, the factory's fallbacks, the single env's errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import surg_envs  # noqa: F401  (registers the ids)
from baselines.registry import make_policy
from surg_envs.vector.clamping import VesselClampingVectorEnv
from tests.vector_trajectories import same_step_matches_next_step, single_trajectories, vector_trajectory

#: info entries compared between the native and the single env (floats to 1e-9, flags exactly)
INFO = ("success", "is_success", "cost", "lateral_force_N", "closure_error_m", "time_s", "tissue_force_N",
        "squeeze_N", "jaw_on_vessel", "features", "features_true", "feature_error", "features_converged",
        "marker_visible", "spot_in_image", "spot_occluded", "led_occluded", "jaw_opening_m", "clamped",
        "n_clipped_actions")
#: short episodes that start low, so that random descending actions reach the organ and the vessel, and a low hard
#: tissue force limit that ends episodes on contact
CONTACT_KW = {"horizon_s": 1.2, "depth_range": (0.088, 0.09), "tissue_force_hard_limit": 3.0}
FAST = dict(gain=1.0, w_max=(0.01, 0.1, 0.1, 0.2), phi_probe_s=1.0, probe_s=1.0, dwell_s=0.3, close_delay_s=0.2)


def _descending_actions(steps: int, n: int, seed: int = 7) -> np.ndarray:
    """Random actions with the tip moving into the patient (``a[2] > 0``), random jaw commands and, every 7th step,
    out-of-range arm components (clipped)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.4, 0.4, (steps, n, 7))
    a[..., 2] = rng.uniform(0.5, 1.3, (steps, n))
    a[..., 6] = rng.uniform(-0.5, 1.5, (steps, n))
    a[::7, :, :6] *= 3.5
    return a


def _assert_same(got: dict, want: list, n: int) -> None:
    for i in range(n):
        w = want[i]
        np.testing.assert_allclose(got["obs"][:, i], w["obs"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(got["reward"][:, i], w["reward"], rtol=0, atol=1e-9)
        for k in ("terminated", "truncated"):
            np.testing.assert_array_equal(got[k][:, i], w[k])
        assert list(got["reason"][:, i]) == list(w["reason"])
        for k in INFO:
            np.testing.assert_allclose(got[k][:, i].astype(float), w[k].astype(float), rtol=0, atol=1e-9,
                                       err_msg=k)


@pytest.mark.parametrize("env_id", ["SurgEnvs/VesselClamping-v0", "SurgEnvs/VesselClamping-v1",
                                    "SurgEnvs/VesselClamping-v2"])
def test_native_matches_single_env_with_contacts_and_resets(env_id):
    """300 steps of 3 envs: observations and rewards equal the single env's to 1e-9, flags and end reasons exactly,
    through jaw contacts with the organ and the vessel, tissue-force terminations (v2: charged), horizons and
    resets."""
    n, steps = 3, 300
    actions = _descending_actions(steps, n)
    actions[:, 2, 2] *= -0.2  # env 2 stays off the tissue: its episodes end at the horizon
    venv, got = vector_trajectory(env_id, CONTACT_KW, 40, actions, INFO)
    assert venv.native
    venv.close()
    want = single_trajectories(env_id, CONTACT_KW, [40 + i for i in range(n)], actions, INFO)
    _assert_same(got, want, n)
    reasons = {r for w in want for r in w["reason"]}
    assert {"tissue_force_limit", "horizon"} <= reasons  # both ends happen, so resets follow both
    assert sum(w["jaw_on_vessel"].any(axis=1).sum() for w in want) > 0
    assert sum(w["cost"].sum() for w in want) > 0
    assert sum((~w["marker_visible"][:, :2]).any(axis=1).sum() for w in want) > 0  # spots lost (off image/hidden)


def test_reference_policy_matches_single_env_through_the_clamp():
    """visual_servo_staged (the shortened schedule) on v1: 2,600 steps of one env from the start to a held clamp,
    the same observations, rewards and clamp flags as the single env (the LED seen, the features converged, the jaws
    squeezing the vessel)."""
    env_id, seed, steps = "SurgEnvs/VesselClamping-v1", 1, 2600
    kw = {"horizon_s": 30.0}
    venv = gym.make_vec(env_id, num_envs=1, vectorization_mode="vector_entry_point", **kw)
    single = gym.make(env_id, **kw)
    pp = venv.policy_params()
    pols = [make_policy("visual_servo_staged", env_id, venv.single_observation_space, venv.single_action_space, pp,
                        **FAST) for _ in range(2)]
    obs_v, _ = venv.reset(seed=seed)
    obs_s, _ = single.reset(seed=seed)
    for p in pols:
        p.reset(seed=seed)
    clamped = 0
    for _ in range(steps):
        a = pols[0].act(obs_s)
        np.testing.assert_array_equal(pols[1].act(obs_v[0]), a)
        obs_v, r_v, te_v, tr_v, info_v = venv.step(a[None])
        obs_s, r_s, te_s, tr_s, info_s = single.step(a)
        np.testing.assert_allclose(obs_v[0], obs_s, rtol=0, atol=1e-9)
        assert abs(r_v[0] - r_s) <= 1e-9
        assert (te_v[0], tr_v[0], info_v["clamped"][0]) == (te_s, tr_s, info_s["clamped"])
        np.testing.assert_allclose(info_v["squeeze_N"][0], info_s["squeeze_N"], rtol=0, atol=1e-9)
        clamped += bool(info_s["clamped"])
    venv.close()
    single.close()
    assert clamped > 50


def test_same_step_autoreset_matches_next_step_and_reset_mask():
    kw = dict(CONTACT_KW, horizon_s=0.3)
    actions = _descending_actions(40, 2, seed=3)
    finals, nxt, same = same_step_matches_next_step("SurgEnvs/VesselClamping-v1", kw, actions, reward_atol=0.0)
    assert finals >= 1
    # reset_mask: only env 1 is reset (to its seed's start), env 0 keeps its state
    before = same.step(actions[0])[0]
    obs, _ = same.reset(seed=[None, 9], options={"reset_mask": np.array([False, True])})
    np.testing.assert_array_equal(obs[0], before[0])
    np.testing.assert_array_equal(obs[1], gym.make("SurgEnvs/VesselClamping-v1", **kw).reset(seed=9)[0])
    nxt.close()
    same.close()


def test_seeds_are_per_env_and_reproducible():
    venv = gym.make_vec("SurgEnvs/VesselClamping-v1", num_envs=3, vectorization_mode="vector_entry_point")
    a, _ = venv.reset(seed=[3, 4, 3])
    np.testing.assert_array_equal(a[0], a[2])
    assert not np.array_equal(a[0], a[1])
    b, _ = venv.reset(seed=[3, 4, 3])
    np.testing.assert_array_equal(a, b)
    venv.close()


def test_factory_falls_back_for_what_is_not_batched():
    pix = gym.make_vec("SurgEnvs/VesselClamping-v1", num_envs=2, vectorization_mode="vector_entry_point",
                       obs_mode="pixels", image_size=(32, 32))
    drop = gym.make_vec("SurgEnvs/VesselClamping-v1", num_envs=2, vectorization_mode="vector_entry_point",
                        spot_dropout_prob=0.1)
    assert not pix.native and not drop.native
    pix.close()
    drop.close()
    with pytest.raises(ValueError, match="obs_mode='features'"):
        VesselClampingVectorEnv(2, obs_mode="pixels")


@pytest.mark.parametrize("kwargs,match", [
    ({"num_envs": 0}, "num_envs"),
    ({"nthread": -1}, "nthread"),
    ({"autoreset_mode": "sometimes"}, "autoreset_mode"),
    ({"render_mode": "rgb_array"}, "render_mode"),
    ({"vessel_radius": 0.1}, "vessel_radius"),
    ({"obs_mode": "voxels"}, "obs_mode"),
    ({"depth_range": (0.2, 0.3)}, "depth"),
])
def test_bad_arguments_give_the_single_env_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make_vec("SurgEnvs/VesselClamping-v1", vectorization_mode="vector_entry_point",
                     **{"num_envs": 2, **kwargs})


def test_step_errors_and_lifecycle():
    venv = gym.make_vec("SurgEnvs/VesselClamping-v1", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((2, 7)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action must have shape"):
        venv.step(np.zeros((2, 6)))
    bad = np.zeros((2, 7))
    bad[1, 6] = np.inf
    with pytest.raises(ValueError, match="action must be finite"):
        venv.step(bad)
    with pytest.raises(ValueError, match="reset options"):
        venv.reset(options={"vessel": 1})
    venv.close()


@pytest.mark.parametrize("env_id", ["SurgEnvs/VesselClamping-v1", "SurgEnvs/VesselClamping-v2"])
def test_unstable_physics_ends_the_episode_as_the_single_env(env_id):
    """A blow-up (gravity of 1e12 m/s^2 in env 1 from step 3: MuJoCo's acceleration check resets the state): the
    single env's unstable step (truncated, ``sim_unstable``, the last valid observation, the reward of a terminating
    step from the last valid state; v2 charged), env 0 untouched."""
    n = 2
    actions = _descending_actions(6, n, seed=11)
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    singles = [gym.make(env_id).unwrapped for _ in range(n)]
    venv.reset(seed=20)
    for i, s in enumerate(singles):
        s.reset(seed=20 + i)
    for k, a in enumerate(actions):
        if k == 3:
            venv.unwrapped.physics.models[1].opt.gravity[2] = -1e12
            singles[1].model.opt.gravity[2] = -1e12
        obs, r, te, tr, info = venv.step(a)
        for i, s in enumerate(singles):
            o_s, r_s, te_s, tr_s, info_s = s.step(a[i])
            np.testing.assert_array_equal(obs[i], o_s)
            assert abs(r[i] - r_s) <= 1e-9 * max(1.0, abs(r_s))
            assert (te[i], tr[i], info["sim_unstable"][i]) == (te_s, tr_s, info_s["sim_unstable"])
            assert info["termination_reason"][i] == info_s["termination_reason"]
            assert info["unstable_reason"][i] == info_s["unstable_reason"]
        if k == 3:
            assert tr[1] and info["sim_unstable"][1] and not info["sim_unstable"][0]
            break
    venv.close()
