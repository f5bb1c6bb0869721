"""Native vector envs (``surg_envs/vector/``): the same trajectories as the single env, Gymnasium's vector
conventions for every id that declares a ``vector_entry_point``, the same bad-input errors, the SB3 adapter."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import surg_envs  # noqa: F401
from surg_envs.physiology.lazy_compile import LazyKernel
from surg_envs.registration import ENVS, entry
from tests.vector_trajectories import single_trajectories, vector_trajectory

VECTOR_IDS = [e.id for e in ENVS if e.vector_entry_point]
#: info entries compared between the native and the single env
INFO = ("success", "is_success", "cost", "lateral_force_N", "closure_error_m", "joint_velocity_saturated", "time_s")
NATIVE_TROCAR = ["SurgEnvs/TrocarTeleop-v0", "SurgEnvs/TrocarTeleop-v1"]


def _single_trajectory(env_id, kwargs, seeds, actions):
    return single_trajectories(env_id, kwargs, seeds, actions, INFO)


@pytest.mark.parametrize("env_id,kwargs", [
    ("SurgEnvs/TrocarTeleop-v0", {"horizon_s": 0.6}),
    ("SurgEnvs/TrocarTeleop-v1", {"horizon_s": 0.6, "force_limit": 0.2, "hard_force_limit": 0.5}),
    ("SurgEnvs/TrocarTeleop-v1", {"horizon_s": 0.5, "privileged": True, "command_profile": "smooth_random"}),
])
def test_native_matches_single_env(env_id, kwargs):
    """300 steps of 3 envs with resets (horizon, terminations), out-of-range actions: observations and rewards equal
    the single env's to 1e-9, flags and end reasons exactly."""
    n, steps = 3, 300
    actions = np.random.default_rng(7).uniform(-1.3, 1.3, (steps, n, 6))
    venv, got = vector_trajectory(env_id, kwargs, 40, actions, INFO)
    venv.close()
    want = _single_trajectory(env_id, kwargs, [40 + i for i in range(n)], actions)
    ends = 0
    for i in range(n):
        np.testing.assert_allclose(np.asarray(got["obs"])[:, i], want[i]["obs"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.asarray(got["reward"])[:, i], want[i]["reward"], rtol=0, atol=1e-9)
        for k in ("terminated", "truncated"):
            np.testing.assert_array_equal(np.asarray(got[k])[:, i], want[i][k])
        assert list(np.asarray(got["reason"])[:, i]) == list(want[i]["reason"])
        for k in INFO:
            np.testing.assert_allclose(np.asarray(got[k])[:, i].astype(float), want[i][k].astype(float), rtol=0,
                                       atol=1e-9, err_msg=k)
        ends += int(want[i]["terminated"].sum() + want[i]["truncated"].sum())
    assert ends >= n  # every env went through at least one reset


def test_termination_reasons_are_exercised():
    """The low force limits of the second case really end episodes by force, not only by the horizon."""
    kwargs = {"horizon_s": 0.6, "force_limit": 0.2, "hard_force_limit": 0.5}
    actions = np.random.default_rng(7).uniform(-1.3, 1.3, (300, 1, 6))
    (rec,) = _single_trajectory("SurgEnvs/TrocarTeleop-v1", kwargs, [40], actions)
    assert "lateral_force_limit" in set(rec["reason"])


def test_same_step_autoreset_matches_next_step():
    kw = {"horizon_s": 0.3}
    actions = np.random.default_rng(3).uniform(-1, 1, (70, 2, 6))
    nxt = gym.make_vec("SurgEnvs/TrocarTeleop-v1", num_envs=2, vectorization_mode="vector_entry_point", **kw)
    same = gym.make_vec("SurgEnvs/TrocarTeleop-v1", num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode="same_step", **kw)
    nxt.reset(seed=5)
    same.reset(seed=5)
    j = 0
    finals = 0
    for a in actions:
        o1, r1, te1, tr1, i1 = nxt.step(a)
        if (te1 | tr1).any():  # next-step mode: the following step is the reset; same-step returns it now
            o_reset, *_ = nxt.step(a)
            o2, r2, te2, tr2, i2 = same.step(a)
            np.testing.assert_allclose(r2, r1, atol=1e-12)
            ended = te1 | tr1
            assert np.array_equal(i2["_final_obs"], ended)
            for i in np.flatnonzero(ended):
                np.testing.assert_array_equal(i2["final_obs"][i], o1[i])
                assert i2["final_info"]["termination_reason"][i] == i1["termination_reason"][i]
                np.testing.assert_array_equal(o2[i], o_reset[i])
                finals += 1
            break
        o2, r2, *_ = same.step(a)
        np.testing.assert_array_equal(o2, o1)
        j += 1
    assert finals >= 1


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_vector_entry_point_conventions(env_id):
    """Every id with a vector entry point: a VectorEnv with batched spaces, seeded resets reproducible per env,
    observations in the space, Gymnasium's info masks, the single env's action errors."""
    n = 3
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    assert isinstance(venv, gym.vector.VectorEnv)
    assert venv.num_envs == n
    assert venv.observation_space.shape == (n, *venv.single_observation_space.shape)
    obs, info = venv.reset(seed=11)
    single = gym.make(env_id)
    for i in range(n):
        np.testing.assert_array_equal(obs[i], single.reset(seed=11 + i)[0])
    assert venv.observation_space.contains(obs)
    assert info["_termination_reason"].shape == (n,) and info["_termination_reason"].all()
    venv.action_space.seed(0)
    for _ in range(5):
        obs, r, te, tr, info = venv.step(venv.action_space.sample())
        assert venv.observation_space.contains(obs)
        assert r.shape == (n,) and te.dtype == bool and tr.dtype == bool
        assert set(single.unwrapped._last_info) <= {k for k in info if not k.startswith("_")}
    with pytest.raises(ValueError, match="action must have shape"):
        venv.step(np.zeros((n + 1, *venv.single_action_space.shape)))
    bad = np.zeros(venv.action_space.shape)
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="action must be finite"):
        venv.step(bad)
    venv.close()
    single.close()


@pytest.mark.parametrize("env_id", NATIVE_TROCAR)
def test_native_is_registered_and_validates_kwargs_like_the_single_env(env_id):
    assert entry(env_id).vector_entry_point == "surg_envs.vector.trocar:TrocarTeleopVectorEnv"
    with pytest.raises(ValueError) as single_err:
        gym.make(env_id, depth_range=(0.3, 0.1))
    with pytest.raises(ValueError) as vec_err:
        gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", depth_range=(0.3, 0.1))
    assert str(vec_err.value) == str(single_err.value)
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec(env_id, num_envs=0, vectorization_mode="vector_entry_point")


def test_physics_advances_in_one_rollout_call_per_step(monkeypatch):
    venv = gym.make_vec("SurgEnvs/TrocarTeleop-v1", num_envs=4, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    pool = venv.physics._pool
    calls = []
    real = pool.rollout
    monkeypatch.setattr(pool, "rollout", lambda *a, **k: calls.append(1) or real(*a, **k))
    for _ in range(3):
        venv.step(np.zeros((4, 6)))
    assert len(calls) == 3
    venv.close()


def test_sb3_adapter_trains_and_reports_terminal_observations():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.vec_adapter import make_native_vec_env

    venv = make_native_vec_env("SurgEnvs/TrocarTeleop-v1", n_envs=2, seed=0, env_kwargs={"horizon_s": 0.2})
    obs = venv.reset()
    assert obs.shape == (2, 29)
    single = gym.make("SurgEnvs/TrocarTeleop-v1", horizon_s=0.2)
    np.testing.assert_array_equal(obs[1], single.reset(seed=1)[0])
    done_seen = False
    for _ in range(25):
        venv.step_async(np.zeros((2, 6)))
        obs, rew, dones, infos = venv.step_wait()
        if dones.any():
            i = int(np.flatnonzero(dones)[0])
            assert infos[i]["TimeLimit.truncated"] and infos[i]["termination_reason"] == "horizon"
            assert infos[i]["terminal_observation"].shape == (29,)
            assert not np.array_equal(infos[i]["terminal_observation"], obs[i])
            done_seen = True
    assert done_seen
    model = PPO("MlpPolicy", VecMonitor(venv), n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    assert model.num_timesteps >= 128
    venv.close()


ALL_IDS = [e.id for e in ENVS]


def test_every_registered_id_has_a_vector_entry_point():
    from surg_envs.registration import env_ids

    assert set(env_ids()) == set(ALL_IDS)
    assert all(entry(i).vector_entry_point for i in ALL_IDS)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_every_id_vectorizes_steps_autoresets_and_reproduces_its_seeds(env_id):
    """``make_vec(..., "vector_entry_point")`` for every registered id (native or fallback): it steps, an ended
    episode is followed by a reset step (next-step autoreset: reward 0, not done, the env's first observation),
    and the same seed gives the same trajectory."""
    n = 2
    horizon = {"horizon_s": 0.1}

    def run():
        venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **horizon)
        obs, _ = venv.reset(seed=21)
        out, ends, resets = [obs], 0, 0
        prev_done = np.zeros(n, dtype=bool)
        for k in range(14):
            obs, r, te, tr, info = venv.step(np.full(venv.action_space.shape, 0.05 * (k % 3 - 1)))
            assert venv.observation_space.contains(obs)
            resets += int(prev_done.sum())
            assert not (te | tr)[prev_done].any() and np.all(r[prev_done] == 0.0)
            prev_done = te | tr
            ends += int(prev_done.sum())
            out.append(obs)
        venv.close()
        return np.array(out), ends, resets

    a, ends, resets = run()
    b, _, _ = run()
    assert ends >= n and resets >= n
    np.testing.assert_array_equal(a, b)


# --- the native heart env's compiled step (surg_envs/vector/heart_kernel.py) against its NumPy path ---------------
HEART_INFO = ("J", "J_tran", "J_rot", "position_error_mm", "orientation_error_deg", "time_s", "true_cardiac_phase",
              "observed_cardiac_phase", "true_ventilator_phase", "delta_m", "is_success", "reference_changed",
              "n_clipped_actions", "true_heart_pos", "sim_unstable")
HEART_KERNEL_CASES = [
    ("SurgEnvs/BeatingHeart-v0", {"horizon_s": 15.0, "reference_schedule": "fig4",
                                  "reward_weights": {"orientation": -2.5, "termination": -0.5}}),
    ("SurgEnvs/BeatingHeart-v1", {"horizon_s": 0.5, "action_mode": "twist", "pose_noise_pos_m": 0.001,
                                  "pose_noise_rot_deg": 1.0, "arrhythmia": True}),
    ("SurgEnvs/BeatingHeart-v2", {"horizon_s": 0.6, "privileged": True, "sensing_latency_s": 0.03}),
    ("SurgEnvs/BeatingHeart-v3", {"horizon_s": 0.5, "pose_noise_rot_deg": 2.0}),
]


def _heart_kernel_or_skip():
    from surg_envs.vector import heart_kernel

    if heart_kernel.kernels() is None:
        pytest.skip("numba unavailable: the native heart env runs its NumPy path only")
    return heart_kernel


def _heart_run(env_id, kwargs, actions, compiled, seed=11, fig4_jump=False):
    from surg_envs.vector.heart import BeatingHeartVectorEnv

    venv = BeatingHeartVectorEnv(actions.shape[1], compiled=compiled, **{**entry(env_id).kwargs, **kwargs})
    assert (venv._kernels is not None) == compiled
    obs, _ = venv.reset(seed=seed)
    got = {k: [] for k in ("obs", "reward", "terminated", "truncated", "reason", *HEART_INFO)}
    got["obs"].append(obs)
    for step, a in enumerate(actions):
        if fig4_jump and step == 20:  # move the clocks past the fig. 4 stages (7 s, 14 s) without 1,400 steps
            venv.physics.state[:, 0] += 13.9
        obs, r, te, tr, info = venv.step(a)
        for k, v in zip(("obs", "reward", "terminated", "truncated", "reason"),
                        (obs, r, te, tr, info["termination_reason"])):
            got[k].append(v)
        for k in HEART_INFO:
            got[k].append(info[k])
    venv.close()
    return {k: np.asarray(v) for k, v in got.items()}


@pytest.mark.parametrize("env_id,kwargs", HEART_KERNEL_CASES)
def test_heart_compiled_step_matches_numpy_path(env_id, kwargs):
    """The compiled step (Numba kernels) and the NumPy path give the same trajectories to 1e-9 (observations,
    rewards, every info number), flags and end reasons exactly: 250 steps of 4 envs, random out-of-range actions
    half of the time (collisions, runaways, resets), noise, latency, privileged blocks, twist mode, fig. 4."""
    _heart_kernel_or_skip()
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1.5, 1.5, (250, 4, 6)) * (rng.uniform(size=(250, 4, 1)) < 0.5)
    jump = kwargs.get("reference_schedule") == "fig4"
    want = _heart_run(env_id, kwargs, actions, False, fig4_jump=jump)
    got = _heart_run(env_id, kwargs, actions, True, fig4_jump=jump)
    for k in ("terminated", "truncated", "reason", "is_success", "reference_changed", "n_clipped_actions",
              "sim_unstable"):
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    np.testing.assert_allclose(got["obs"], want["obs"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["reward"], want["reward"], rtol=1e-12, atol=1e-9)
    for k in HEART_INFO:
        np.testing.assert_allclose(got[k].astype(float), want[k].astype(float), rtol=1e-12, atol=1e-9, err_msg=k)
    assert (want["terminated"] | want["truncated"]).sum() >= 4
    if kwargs.get("action_mode") != "twist":  # the velocity loop rarely crashes
        assert want["terminated"].sum() >= 10 and "collision" in want["reason"] and "runaway" in want["reason"]
    if jump:
        assert want["reference_changed"].any() and (want["delta_m"] != want["delta_m"][0, 0]).any()


def test_heart_motion_kernel_matches_the_motion_model():
    """``heart_kernel``'s Eq. 7 (``motion_poses``) equals ``HeartMotionModel.pose`` to 1e-15 on random phases and
    beat amplitudes (scaled components included)."""
    hk = _heart_kernel_or_skip()
    from surg_envs.physiology.heart_motion import HeartMotionModel

    model = HeartMotionModel(rest_position=(0.01, -0.02, 0.1), respiration_scale=1.7, cardiac_scale=0.6)
    rng = np.random.default_rng(3)
    phi_d, phi_h, amp = rng.uniform(0, 1, 500), rng.uniform(0, 1, 500), rng.uniform(0.4, 1.6, 500)
    phi_d[:3], phi_h[:3] = 0.0, [0.0, 1.0 - 1e-12, 0.5]
    coef = [np.ascontiguousarray(np.stack([c.rot_cos, c.rot_sin, c.pos_cos, c.pos_sin]))
            for c in (model.respiratory, model.cardiac)]
    q, p = hk.kernels()[2](phi_d, phi_h, amp, *coef, model.rest_position, model.respiration_scale,
                           model.cardiac_scale)
    q_ref, p_ref = model.pose(phi_d, phi_h, amp)
    np.testing.assert_allclose(q, q_ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-15)


def test_heart_numpy_path_runs_without_numba(monkeypatch):
    """Where the kernels cannot be compiled (no Numba), the native heart env takes its NumPy path, the same
    trajectory as the single env; ``compiled`` is validated with a one-line error naming it."""
    from surg_envs.vector import heart_kernel
    from surg_envs.vector.heart import BeatingHeartVectorEnv

    def no_numba():
        raise ImportError("No module named 'numba'")

    monkeypatch.setattr(heart_kernel, "_kernels", LazyKernel(no_numba))
    actions = np.random.default_rng(2).uniform(-1.3, 1.3, (60, 2, 6))
    venv, got = vector_trajectory("SurgEnvs/BeatingHeart-v2", {"horizon_s": 0.3}, 4, actions, ("J",))
    assert venv._kernels is None
    venv.close()
    want = single_trajectories("SurgEnvs/BeatingHeart-v2", {"horizon_s": 0.3}, [4, 5], actions, ("J",))
    for i in range(2):
        np.testing.assert_allclose(got["obs"][:, i], want[i]["obs"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(got["reward"][:, i], want[i]["reward"], rtol=1e-12, atol=1e-9)
    with pytest.raises(ValueError, match="compiled"):
        BeatingHeartVectorEnv(2, compiled="yes")


@pytest.mark.parametrize("compiled", [False, True])
def test_heart_runaway_speed_ends_as_unstable(compiled):
    """A state whose speed exceeds MAX_SPEED ends that env as unstable (truncated, ``sim_unstable``, last valid
    observation) in both paths; the other envs step on."""
    if compiled:
        _heart_kernel_or_skip()
    from surg_envs.envs.mujoco_env import MAX_SPEED
    from surg_envs.vector.heart import BeatingHeartVectorEnv

    venv = BeatingHeartVectorEnv(3, compiled=compiled, horizon_s=0.5)
    obs0, _ = venv.reset(seed=1)
    ph = venv.physics
    ph.state[1, ph._qvel.start + 3] = 3 * MAX_SPEED  # angular speed of env 1's tool
    obs, r, te, tr, info = venv.step(np.zeros((3, 6)))
    venv.close()
    assert info["sim_unstable"].tolist() == [False, True, False]
    assert tr.tolist() == [False, True, False] and not te.any()
    np.testing.assert_array_equal(obs[1], obs0[1])
    assert not np.array_equal(obs[0], obs0[0]) and np.isfinite(r).all()
