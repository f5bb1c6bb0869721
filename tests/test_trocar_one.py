"""The single envs' per-step fast paths are pure speed-ups: the trocar arm's one-row forms (``envs/trocar_one.py``)
equal the batched ``trocar_math`` functions bit for bit, a wrong form is caught by the start-up probe, an env on the
fast path steps exactly as on the batched path, and the base env's quick validity check only clears valid states."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import surg_envs  # noqa: F401
from surg_envs.envs import mujoco_env
from surg_envs.envs import trocar_math as tm
from surg_envs.envs import trocar_one as t1

exact_here = pytest.mark.skipif(not t1.one_row_forms_exact(), reason="this NumPy adds small contractions in another "
                                "order: the arm evaluates batches of one (slower, still exact)")


@exact_here
def test_one_row_forms_equal_batched_on_random_rows():
    rng = np.random.default_rng(1)
    n = 500
    qdot, limit = rng.normal(size=(n, 6)) * 3.0, rng.uniform(0.5, 2.0, 6)
    sat, flags = tm.saturate_joint_velocity(qdot, limit)
    wrench, xmat, com, pos = rng.normal(size=(n, 6)), rng.normal(size=(n, 9)), rng.normal(size=(n, 3)), \
        rng.normal(size=(n, 3))
    weight = np.array([0.0, 0.0, -4.9])  # the instrument's m g, as the envs have it
    comp = tm.compensate_tool_weight(wrench.copy(), xmat.reshape(n, 3, 3), weight, com, pos)
    a, prev = rng.uniform(-1, 1, (n, 6)), rng.uniform(-1, 1, (n, 6))
    _, rate = tm.arm_reward_terms(np.zeros(n), 5.0, a, prev)
    for i in range(n):
        one, flag = t1.saturate_joint_velocity_one(qdot[i].tolist(), limit.tolist())
        np.testing.assert_array_equal(one, sat[i])
        assert flag == flags[i]
        np.testing.assert_array_equal(t1.compensate_tool_weight_one(wrench[i].tolist(), xmat[i].tolist(),
                                                                    weight.tolist(), com[i].tolist(),
                                                                    pos[i].tolist()), comp[i])
        assert t1.action_rate_one(a[i].tolist(), prev[i].tolist()) == rate[i]


def test_the_probe_catches_a_form_that_is_off_by_one_ulp(monkeypatch):
    good = t1.compensate_tool_weight_one

    def off(*args):
        out = good(*args)
        out[4] = float(np.nextafter(out[4], np.inf))
        return out

    monkeypatch.setattr(t1, "compensate_tool_weight_one", off)
    assert t1.one_row_forms_exact.__wrapped__() is False
    monkeypatch.setattr(t1, "compensate_tool_weight_one", good)
    monkeypatch.setattr(t1, "termination_code_one", lambda *a: 0)  # ignores every end condition
    assert t1.one_row_forms_exact.__wrapped__() is False


def _rollout(env_id, one_row, steps, **kwargs):
    env = gym.make(env_id, **kwargs)
    u = env.unwrapped
    out = []
    obs, _ = env.reset(seed=4)
    u.arm.one_row = one_row
    rng = np.random.default_rng(2)
    for i in range(steps):
        a = rng.uniform(-1.5, 1.5, env.action_space.shape).astype(np.float32)  # some clipped
        obs, r, term, trunc, info = env.step(a)
        out.append((np.asarray(obs).copy(), r, term, trunc, {k: info[k] for k in sorted(info) if k != "reward_terms"},
                    info["reward_terms"]))
        if term or trunc:
            env.reset()
            u.arm.one_row = one_row
    env.close()
    return out


@exact_here
@pytest.mark.parametrize("env_id, kwargs", [
    ("SurgEnvs/VesselClamping-v1", {}),
    ("SurgEnvs/VesselClamping-v0", {"action_mode": "joint_velocity", "joint_velocity_noise_std": 0.0}),
    ("SurgEnvs/TrocarTeleop-v1", {"joint_position_noise_std": 0.0, "ft_gravity_compensation": False}),
    ("SurgEnvs/TrocarTeleop-v0", {"action_mode": "joint_velocity"}),
])
def test_fast_arm_path_steps_exactly_as_the_batched_one(env_id, kwargs):
    fast, batched = _rollout(env_id, True, 80, **kwargs), _rollout(env_id, False, 80, **kwargs)
    for (o1, r1, te1, tr1, i1, t1_), (o2, r2, te2, tr2, i2, t2_) in zip(fast, batched):
        np.testing.assert_array_equal(o1, o2)
        assert (r1, te1, tr1) == (r2, te2, tr2) and t1_ == t2_
        assert i1.keys() == i2.keys()
        for k in i1:
            np.testing.assert_array_equal(np.asarray(i1[k]), np.asarray(i2[k]), err_msg=k)


def test_quick_validity_check_clears_only_valid_states():
    env = gym.make("SurgEnvs/VesselClamping-v1")
    u = env.unwrapped
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape, np.float32))
    d = u.data
    assert mujoco_env.surely_valid(d) and u._invalid_reason() == ""
    for name, value, reason in (("qvel", np.nan, "non-finite qvel"), ("qvel", 600.0, ""), ("qvel", 2e3, "runaway"),
                                ("qpos", np.inf, "non-finite qpos"), ("qfrc_passive", 2e5, "absurd qfrc_passive"),
                                ("efc_force", 2e5, "absurd constraint force")):
        arr = getattr(d, name)
        keep = arr.copy()
        arr[0] = value
        assert not mujoco_env.surely_valid(d), name  # near or past a limit: the full check decides
        assert u._invalid_reason().startswith(reason), (name, value, u._invalid_reason())
        arr[:] = keep
    eq = np.flatnonzero(d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
    keep = d.efc_pos.copy()
    d.efc_pos[eq[-1]] = 0.06
    assert not mujoco_env.surely_valid(d) and u._invalid_reason().startswith("equality constraint pulled apart")
    d.efc_pos[:] = keep
    assert mujoco_env.surely_valid(d)
