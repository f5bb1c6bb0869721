"""The single heart env's one-row fast paths equal the batched functions the native vector env calls, bit for bit
(``heart_math.*_one``, ``models/heart.py: *_one``, ``HeartMotionModel.pose_one``), on random inputs, as rows of a
batch of one and of a larger batch."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import surg_envs  # noqa: F401

from surg_envs.envs import heart_math as hm
from surg_envs.geometry import se3
from surg_envs.models import heart as mh
from surg_envs.physiology.heart_motion import HeartMotionModel, PeriodicComponent, respiratory_default

N = 400
# the one-row forms hard-code this NumPy build's summation order; where it differs the env falls back to batches
# of one (checked below), and these exact comparisons do not apply
exact_here = pytest.mark.skipif(not hm.one_row_forms_exact(), reason="this NumPy adds small contractions in another "
                                "order: the single heart env evaluates batches of one (slower, still exact)")


def _quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True) * rng.uniform(0.99, 1.01, (n, 1))


def _same(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    np.testing.assert_array_equal(a, b)


@exact_here
def test_tool_force_and_twist_one_equal_batched():
    rng = np.random.default_rng(0)
    q, p, w, v = _quats(rng, N), rng.normal(size=(N, 3)), rng.normal(size=(N, 3)) * 5, rng.normal(size=(N, 3))
    acc = rng.uniform(-50, 50, (N, 6))
    inertia = np.array([1e-5, 2e-5, 3e-5])
    force = mh.spatial_acceleration_force(q, p, w, v, acc, 0.05, inertia)
    twist = mh.tool_twist(q, p, w, v)
    for i in range(N):
        args = (q[i].tolist(), p[i].tolist(), w[i].tolist(), v[i].tolist())
        _same(mh.spatial_acceleration_force_one(*args, acc[i].tolist(), 0.05, inertia.tolist()), force[i])
        _same(mh.spatial_acceleration_force_one(*args, acc[i].tolist(), 0.05, inertia.tolist()),
              mh.spatial_acceleration_force(q[i:i + 1], p[i:i + 1], w[i:i + 1], v[i:i + 1], acc[i:i + 1], 0.05,
                                            inertia)[0])
        _same(mh.tool_twist_one(*args), twist[i])


@exact_here
def test_pose_errors_one_equal_batched():
    rng = np.random.default_rng(1)
    q_h, q_r, q_e = _quats(rng, N), _quats(rng, N), se3.mat_to_quat(se3.quat_to_mat(_quats(rng, N)))
    p_h, p_r = rng.normal(size=(N, 3)) * 0.1, rng.normal(size=(N, 3)) * 0.1
    # near-aligned poses too (the task's regime)
    q_r[::2] = q_h[::2] + rng.normal(size=(N // 2, 4)) * 1e-3
    delta = rng.uniform(0, 0.05, N)
    e = se3.quat_to_mat(q_e)
    k = np.full(3, 1641.4)
    r_rel, p_rel = hm.relative_pose(q_h, p_h, q_r, p_r)
    pos = hm.position_error(r_rel, p_rel, delta)
    rot = hm.rotation_error(q_e, q_h, q_r)
    for i in range(N):
        ei = e[i]
        err = hm.pose_errors(q_h[i:i + 1], p_h[i:i + 1], q_r[i:i + 1], p_r[i:i + 1], delta[i:i + 1], ei, 1e6, k)
        one = hm.pose_errors_one(q_h[i].tolist(), p_h[i].tolist(), q_r[i].tolist(), p_r[i].tolist(),
                                 float(delta[i]), ei, 1e6, k)
        for key, val in err.items():
            _same(one[key], val[0])
        r1, p1 = hm.relative_pose_one(q_h[i].tolist(), p_h[i].tolist(), q_r[i].tolist(), p_r[i].tolist())
        _same(r1, r_rel[i])
        _same(p1, p_rel[i])
        _same(hm.position_error_one(r1, p1, float(delta[i])), pos[i])
        _same(hm.rotation_error_one(q_e[i].tolist(), q_h[i].tolist(), q_r[i].tolist()), rot[i])


@exact_here
@pytest.mark.parametrize("scales", [(1.0, 1.0, 1.0), (0.0, 2.5, 3.0)])
def test_heart_pose_one_equals_batched(scales):
    resp = respiratory_default()
    resp = PeriodicComponent(resp.rot_cos * scales[2], resp.rot_sin * scales[2], resp.pos_cos, resp.pos_sin)
    model = HeartMotionModel(resp, respiration_scale=scales[0], cardiac_scale=scales[1])
    rng = np.random.default_rng(2)
    phi_d, phi_h, amp = rng.uniform(0, 1, N), rng.uniform(0, 1, N), rng.uniform(0.5, 1.5, N)
    phi_h[:3] = 0.0
    q, p = model.pose(phi_d, phi_h, amp)
    for i in range(N):
        q1, p1 = model.pose_one(float(phi_d[i]), float(phi_h[i]), float(amp[i]))
        _same(q1, q[i])
        _same(p1, p[i])
        qb, pb = model.pose(phi_d[i:i + 1], phi_h[i:i + 1], amp[i:i + 1])
        _same(q1, qb[0])
        _same(p1, pb[0])


def test_the_probe_detects_another_summation_order(monkeypatch):
    """``one_row_forms_exact`` (what the env uses to choose) notices a one-row form that adds in another order."""
    monkeypatch.setattr(mh, "matvec_one", lambda r, v: [a * v[0] + b * v[1] + c * v[2] for a, b, c in r])
    assert not hm.one_row_forms_exact.__wrapped__()


@pytest.mark.parametrize("kwargs", [{}, {"action_mode": "twist", "privileged": True, "sensing_latency_s": 0.02,
                                         "reference_schedule": "fig4", "horizon_s": 8.0}])
def test_single_env_fallback_to_batches_of_one_is_identical(monkeypatch, kwargs):
    """The env with the one-row forms and with batches of one (the fallback) gives the same trajectory bit for
    bit (random out-of-range actions: collisions, runaways, resets)."""
    actions = np.random.default_rng(3).uniform(-1.3, 1.3, (250, 6))

    def run():
        env = gym.make("SurgEnvs/BeatingHeart-v2", **kwargs).unwrapped
        out = [env.reset(seed=5)[0]]
        for a in actions:
            obs, r, te, tr, info = env.step(a)
            out += [obs, [r, info["J"], info["orientation_error_deg"], te, tr], info["true_heart_pos"]]
            if te or tr:
                out.append(env.reset()[0])
        return env, np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in out])

    env, fast = run()
    assert env._one_row == hm.one_row_forms_exact()
    monkeypatch.setattr(hm, "one_row_forms_exact", lambda: False)
    env, slow = run()
    assert not env._one_row and not env.physics.one_row and not env.signals.one_row
    np.testing.assert_array_equal(fast, slow)
