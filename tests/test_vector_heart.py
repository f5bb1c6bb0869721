"""The native BeatingHeart vector env (``surg_envs/vector/heart.py``): the single env's trajectories for the same
seeds (collisions, runaways and horizons included), the contact bound that spares MuJoCo's collision calls, the
exact stepping near the heart, the fallback for recorded inputs."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import surg_envs  # noqa: F401
from surg_envs.envs.beating_heart import BeatingHeartEnv
from surg_envs.geometry import se3
from surg_envs.physiology.synthetic_signals import synthesize_surface_tracks
from surg_envs.vector.fallback import BeatingHeartSyncVectorEnv
from surg_envs.vector.heart import BeatingHeartVectorEnv
from tests.vector_trajectories import single_trajectories, vector_trajectory

INFO = ("J", "J_tran", "position_error_mm", "orientation_error_deg", "time_s", "true_cardiac_phase",
        "observed_cardiac_phase", "true_ventilator_phase", "delta_m", "is_success", "reference_changed",
        "n_clipped_actions", "true_heart_pos")
HEART_IDS = ["SurgEnvs/BeatingHeart-v0", "SurgEnvs/BeatingHeart-v1", "SurgEnvs/BeatingHeart-v2"]


def _single(env_id, kwargs, seeds, actions):
    return single_trajectories(env_id, kwargs, seeds, actions, INFO)


def _vector(env_id, kwargs, seed, actions, **vec_kwargs):
    return vector_trajectory(env_id, kwargs, seed, actions, INFO, **vec_kwargs)


CASES = [
    ("SurgEnvs/BeatingHeart-v0", {"horizon_s": 0.8}),
    ("SurgEnvs/BeatingHeart-v2", {"horizon_s": 0.6, "privileged": True, "sensing_latency_s": 0.03}),
    ("SurgEnvs/BeatingHeart-v1", {"horizon_s": 0.5, "action_mode": "twist", "offset_curriculum_episodes": 3,
                                  "arrhythmia": True}),
]


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_native_heart_matches_single_env(env_id, kwargs):
    """300 steps of 3 envs with random out-of-range actions (the tool hits the heart, runs away, or reaches the
    horizon; every env resets): observations and rewards equal the single env's to 1e-9, flags, end reasons and
    info entries exactly or to 1e-9."""
    n, steps = 3, 300
    actions = np.random.default_rng(7).uniform(-1.3, 1.3, (steps, n, 6))
    venv, got = _vector(env_id, kwargs, 40, actions)
    assert isinstance(venv.unwrapped, BeatingHeartVectorEnv)
    venv.close()
    want = _single(env_id, kwargs, [40 + i for i in range(n)], actions)
    reasons = set()
    for i in range(n):
        np.testing.assert_allclose(got["obs"][:, i], want[i]["obs"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(got["reward"][:, i], want[i]["reward"], rtol=1e-12, atol=1e-9)
        for k in ("terminated", "truncated"):
            np.testing.assert_array_equal(got[k][:, i], want[i][k])
        assert list(got["reason"][:, i]) == list(want[i]["reason"])
        for k in INFO:
            np.testing.assert_allclose(got[k][:, i].astype(float), want[i][k].astype(float), rtol=1e-12, atol=1e-9,
                                       err_msg=k)
        reasons |= set(want[i]["reason"])
        assert want[i]["terminated"].sum() + want[i]["truncated"].sum() >= 1
    assert reasons - {""}  # episodes really ended (collision / runaway / horizon)


def test_collisions_runaways_and_horizons_are_all_exercised():
    actions = np.random.default_rng(7).uniform(-1.3, 1.3, (300, 3, 6))
    reasons = set()
    for rec in _single(*CASES[0], [40, 41, 42], actions):
        reasons |= set(rec["reason"])
    assert {"collision", "runaway"} <= reasons
    (rec,) = _single("SurgEnvs/BeatingHeart-v0", {"horizon_s": 0.3}, [1], np.zeros((40, 1, 6)))
    assert "horizon" in set(rec["reason"]) and rec["is_success"].any()


def test_exact_stepping_near_the_heart_is_used_and_matches(monkeypatch):
    """Envs whose tip may touch the heart during the step leave the rollout for ``mj_step`` on their own data
    (an exact solver warm start for the contact solve), and their trajectories still equal the single env's; with
    the NumPy bound switched off (MuJoCo's collision for every env) the results are the same."""
    actions = np.random.default_rng(7).uniform(-1.3, 1.3, (300, 3, 6))
    calls = []
    real = BeatingHeartVectorEnv._exact_step
    monkeypatch.setattr(BeatingHeartVectorEnv, "_exact_step", lambda self, i: calls.append(i) or real(self, i))
    venv, got = _vector(*CASES[0], 40, actions)
    venv.close()
    assert len(calls) > 0
    monkeypatch.setattr(BeatingHeartVectorEnv, "_contacts", lambda self, idx, *a: _all_contacts(self, idx, *a))
    venv, got_all = _vector(*CASES[0], 40, actions)
    venv.close()
    np.testing.assert_array_equal(got_all["obs"], got["obs"])
    np.testing.assert_array_equal(got_all["reward"], got["reward"])


def _all_contacts(self, idx, qpos, heart_q, heart_p, scaled):
    """MuJoCo's collision for every env (no bound)."""
    d = self._scratch
    out = np.zeros(len(idx), dtype=np.int64)
    for j in range(len(idx)):
        d.qpos[:] = qpos[j]
        d.mocap_pos[self._mocap_id], d.mocap_quat[self._mocap_id] = heart_p[j], heart_q[j]
        mujoco.mj_kinematics(self.physics.models[idx[j]], d)
        mujoco.mj_collision(self.physics.models[idx[j]], d)
        out[j] = d.ncon
    return out


def test_contact_bound_is_conservative_and_tight():
    """Random tool poses around the heart: every pose MuJoCo finds in contact is flagged near by the NumPy
    bound (so ``ncon = 0`` is only ever proven, never guessed), and poses more than a few mm away are cleared."""
    venv = BeatingHeartVectorEnv(1)
    venv.reset(seed=0)
    m, d = venv.physics.models[0], mujoco.MjData(venv.physics.models[0])
    rng = np.random.default_rng(1)
    hits = cleared = 0
    for _ in range(3000):
        q_h = se3.quat_normalize(np.r_[1.0, rng.normal(0, 0.1, 3)])
        p_h = np.array([0, 0, 0.1]) + rng.normal(0, 0.003, 3)
        qpos = np.r_[p_h + rng.uniform([-0.07, -0.06, -0.08], [0.07, 0.06, 0.02]), se3.quat_normalize(
            rng.normal(size=4))]
        d.qpos[:] = qpos
        d.mocap_pos[0], d.mocap_quat[0] = p_h, q_h
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        scaled = venv._scaled_distance(qpos[None], se3.quat_to_mat(qpos[None, 3:]), p_h[None],
                                       se3.quat_to_mat(q_h[None]))
        near = bool(venv._near(scaled)[0])
        if d.ncon:
            hits += 1
            assert near
        elif not near:
            cleared += 1
    assert hits > 50 and cleared > 1000
    venv.close()


def test_one_rollout_call_per_step_and_seeds_reproduce(monkeypatch):
    venv = gym.make_vec("SurgEnvs/BeatingHeart-v0", num_envs=4, vectorization_mode="vector_entry_point")
    obs0, _ = venv.reset(seed=3)
    pool = venv.unwrapped.physics._pool
    calls = []
    real = pool.rollout
    monkeypatch.setattr(pool, "rollout", lambda *a, **k: calls.append(1) or real(*a, **k))
    run1 = [venv.step(np.full((4, 6), 0.1))[0] for _ in range(5)]
    assert len(calls) == 5
    obs1, _ = venv.reset(seed=3)
    np.testing.assert_array_equal(obs1, obs0)
    run2 = [venv.step(np.full((4, 6), 0.1))[0] for _ in range(5)]
    np.testing.assert_array_equal(np.array(run1), np.array(run2))
    venv.close()


@pytest.mark.parametrize("env_id", HEART_IDS)
def test_bad_kwargs_raise_the_single_envs_error(env_id):
    with pytest.raises(ValueError) as single_err:
        gym.make(env_id, heart_period=9.0)
    with pytest.raises(ValueError) as vec_err:
        gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", heart_period=9.0)
    assert str(vec_err.value) == str(single_err.value)
    with pytest.raises(ValueError, match="render_mode"):
        BeatingHeartVectorEnv(2, render_mode="rgb_array")


def test_fig4_reference_schedule_matches_the_single_env():
    env = BeatingHeartEnv(reference_schedule="fig4", delta_after_fig4=0.012)
    venv = BeatingHeartVectorEnv(1, reference_schedule="fig4", delta_after_fig4=0.012)
    from surg_envs.envs import heart_math as hm

    times = np.array([0.0, 6.99, 7.0 - 1e-10, 7.0, 10.0, 13.999999, 14.0, 19.0])
    turned, reduced = hm.reference_stage("fig4", times)
    for t, tu, re in zip(times, turned, reduced):
        delta, e = env.reference(float(t))
        assert delta == venv._deltas[int(re)]
        np.testing.assert_array_equal(e, venv._e_mats[int(tu)])
    assert turned.tolist() == [False, False, True, True, True, True, True, True]
    assert reduced.tolist() == [False] * 6 + [True, True]
    venv.close()


def test_recorded_inputs_use_the_documented_fallback():
    tr = synthesize_surface_tracks(np.random.default_rng(0), duration_s=8.0)
    kw = {"heart_recording": {"t": tr.t, "points": tr.points}, "horizon_s": 1.0}
    venv = gym.make_vec("SurgEnvs/BeatingHeart-v1", num_envs=2, vectorization_mode="vector_entry_point", **kw)
    assert isinstance(venv.unwrapped, BeatingHeartSyncVectorEnv) and not venv.unwrapped.native
    obs, _ = venv.reset(seed=5)
    single = gym.make("SurgEnvs/BeatingHeart-v1", **kw)
    np.testing.assert_array_equal(obs[1], single.reset(seed=6)[0])
    obs, r, te, tr_, info = venv.step(np.zeros((2, 6)))
    assert info["phase_source"]["motion"][0] == "recording"
    venv.close()
    with pytest.raises(ValueError, match="synthetic inputs only"):
        BeatingHeartVectorEnv(2, **kw)


@pytest.mark.parametrize("kw", [{"obs_mode": "relative"}, {"action_mode": "origin_twist"}])
def test_unbatched_interfaces_use_the_fallback(kw):
    """The learning-experiment interfaces the native env does not batch go to the fallback, matching the single env."""
    kw = {**kw, "horizon_s": 0.3}
    venv = gym.make_vec("SurgEnvs/BeatingHeart-v2", num_envs=2, vectorization_mode="vector_entry_point", **kw)
    assert isinstance(venv.unwrapped, BeatingHeartSyncVectorEnv)
    single = gym.make("SurgEnvs/BeatingHeart-v2", **kw)
    assert venv.single_observation_space == single.observation_space
    obs, _ = venv.reset(seed=5)
    want, _ = single.reset(seed=6)
    act = np.full((2, 6), 0.05)
    for _ in range(10):
        obs, *_ = venv.step(act)
        want, *_ = single.step(act[1])
    np.testing.assert_array_equal(obs[1], want)
    venv.close()
    with pytest.raises(ValueError, match="native BeatingHeart vector env takes obs_mode"):
        BeatingHeartVectorEnv(2, **kw)


def test_sb3_adapter_on_the_heart():
    pytest.importorskip("stable_baselines3")
    from agents.vec_adapter import make_native_vec_env

    venv = make_native_vec_env("SurgEnvs/BeatingHeart-v2", n_envs=2, seed=0, env_kwargs={"horizon_s": 0.1})
    obs = venv.reset()
    single = gym.make("SurgEnvs/BeatingHeart-v2", horizon_s=0.1)
    np.testing.assert_array_equal(obs[1], single.reset(seed=1)[0])
    ended = False
    for _ in range(12):
        venv.step_async(np.zeros((2, 6)))
        obs, rew, dones, infos = venv.step_wait()
        if dones.any():
            i = int(np.flatnonzero(dones)[0])
            assert infos[i]["TimeLimit.truncated"] and infos[i]["terminal_observation"].shape == (36,)
            ended = True
    assert ended
    venv.close()


def test_long_episodes_extend_the_lazy_ecg_and_noise_blocks_exactly(monkeypatch):
    """Episodes of a few hundred steps (the lazy simulated ECG and its R peaks extended as the time passes, the
    observation noise drawn in blocks of 64 steps and settled at the horizon reset) still equal the single env's."""
    n, steps = 2, 430
    actions = np.zeros((steps, n, 6))
    kwargs = {"horizon_s": 4.0}
    from surg_envs.physiology.ecg import SimulatedEcg

    computed, extend = [], SimulatedEcg.extend
    monkeypatch.setattr(SimulatedEcg, "extend", lambda self, k: (extend(self, k), computed.append(self.n)))
    venv, got = _vector("SurgEnvs/BeatingHeart-v0", kwargs, 11, actions)
    venv.close()
    assert max(computed) > 4000 and len(computed) >= 3 * n  # extended twice per episode at least
    want = _single("SurgEnvs/BeatingHeart-v0", kwargs, [11, 12], actions)
    for i in range(n):
        assert want[i]["truncated"].sum() == 1 and not want[i]["terminated"].any()
        np.testing.assert_allclose(got["obs"][:, i], want[i]["obs"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(got["reward"][:, i], want[i]["reward"], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(got["observed_cardiac_phase"][:, i], want[i]["observed_cardiac_phase"], rtol=0,
                                   atol=0)
