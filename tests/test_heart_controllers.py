"""Duindam & Sastry estimator, controller and comparators (issue 5)."""

import json

import gymnasium as gym
import numpy as np
import pytest

from surg_envs.geometry import se3
from baselines.heart.motion_estimation import PeriodicBasis, RecursiveMotionEstimator, fit_batch
from baselines.heart.sync_controller import (
    SynchronizingController,
    error_function,
    error_gradient,
    error_gradient_rate_matrix,
)
from baselines.registry import make_policy
from surg_envs.app.cli import main
from surg_envs.evaluation import evaluate
from surg_envs.physiology.heart_motion import HeartMotionModel
from surg_envs.app.reproductions import duindam_fig3, duindam_fig4

ENV_ID = "SurgEnvs/BeatingHeart-v0"


def _synthetic(duration=6.0, fs=200.0):
    t = np.arange(0.0, duration, 1.0 / fs)
    phi_d, phi_h = (t / 4.0) % 1.0, (t / 1.1) % 1.0
    model = HeartMotionModel()
    q, p = model.pose(phi_d, phi_h)
    return t, phi_d, phi_h, q, p, model


@pytest.mark.parametrize("kind", ["triangular", "cubic_bspline"])
def test_basis_is_a_periodic_partition_of_unity_with_consistent_derivatives(kind):
    b = PeriodicBasis(20, kind)
    phi = np.linspace(0, 1, 997, endpoint=False)
    np.testing.assert_allclose(b.dense(phi).sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(b.dense(phi), b.dense(phi + 1.0), atol=1e-12)
    h = 1e-6
    fd = (b.dense(phi + h) - b.dense(phi - h)) / (2 * h)
    smooth = np.abs(np.mod(phi * 20, 1.0) - 0.5) < 0.45  # away from the knots (triangular kinks)
    np.testing.assert_allclose(b.dense(phi, 1)[smooth], fd[smooth], rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("kind, tol_mm, tol_deg", [("triangular", 0.3, 0.3), ("cubic_bspline", 0.03, 0.03)])
def test_estimator_recovers_known_components(kind, tol_mm, tol_deg):
    """Noise-free synthetic motion of the default model: components within the stated tolerance (the
    triangular basis is piecewise linear in phase, hence its larger tolerance)."""
    t, phi_d, phi_h, q, p, model = _synthetic()
    fit = fit_batch(phi_d, phi_h, q, p, basis=kind)
    (eq_d, ep_d), (eq_h, ep_h) = fit.components(phi_d, phi_h)
    (tq_d, tp_d), (tq_h, tp_h) = model.components(phi_d, phi_h)
    assert np.abs(ep_d - tp_d).max() * 1e3 < tol_mm
    assert np.abs(ep_h - tp_h).max() * 1e3 < tol_mm
    assert np.degrees(se3.rotation_angle(eq_d, tq_d)).max() < tol_deg
    assert np.degrees(se3.rotation_angle(eq_h, tq_h)).max() < tol_deg
    # gauge of Sec. III-A
    (g_q, _), (_, g_p) = fit.components(np.array([0.0]), np.array([0.0]))
    assert se3.rotation_angle(g_q, np.array([[1.0, 0, 0, 0]]))[0] < 1e-9 and np.abs(g_p).max() < 1e-6
    # prediction 4 s beyond the data
    tt = np.arange(6.0, 10.0, 0.01)
    qq, pp = model.pose((tt / 4.0) % 1.0, (tt / 1.1) % 1.0)
    q_pred, p_pred, _, _ = fit.predict((tt / 4.0) % 1.0, (tt / 1.1) % 1.0, 1 / 4.0, 1 / 1.1)
    assert np.abs(p_pred - pp).max() * 1e3 < tol_mm
    assert np.degrees(se3.rotation_angle(q_pred, qq)).max() < tol_deg


def test_prediction_derivatives_are_analytic_and_consistent():
    t, phi_d, phi_h, q, p, _ = _synthetic()
    fit = fit_batch(phi_d, phi_h, q, p, basis="cubic_bspline")
    rd, rh = 1 / 4.0, 1 / 1.1
    tt = np.array([6.13, 7.71, 9.03])  # away from knots, where the third derivative jumps
    h = 1e-5
    q0, p0, tw, tw_dot = fit.predict((tt * rd) % 1, (tt * rh) % 1, rd, rh)
    qm, pm, twm, _ = fit.predict(((tt - h) * rd) % 1, ((tt - h) * rh) % 1, rd, rh)
    qp, pp, twp, _ = fit.predict(((tt + h) * rd) % 1, ((tt + h) * rh) % 1, rd, rh)
    p_dot = (pp - pm) / (2 * h)
    w = se3.quat_angular_velocity(q0, (qp - qm) / (2 * h))
    np.testing.assert_allclose(tw, se3.twist_from_motion(p0, p_dot, w), atol=1e-7)
    np.testing.assert_allclose(tw_dot, (twp - twm) / (2 * h), atol=2e-5)


@pytest.mark.parametrize("window_s, forgetting", [(None, 0.0), (None, 0.3), (3.0, 0.0), (3.0, 0.5)])
def test_recursive_estimator_equals_batch_fit(window_s, forgetting):
    t, phi_d, phi_h, q, p, _ = _synthetic(duration=8.0, fs=100.0)
    rng = np.random.default_rng(0)
    p = p + rng.normal(0, 1e-4, p.shape)
    rec = RecursiveMotionEstimator(window_s=window_s, forgetting=forgetting)
    for i in range(t.size):
        rec.update(t[i], phi_d[i], phi_h[i], q[i], p[i])
    w = np.exp(-forgetting * (t[-1] - t))
    if window_s is not None:
        w = np.where(t > t[-1] - window_s, w, 0.0)
    keep = w > 0
    batch = fit_batch(phi_d[keep], phi_h[keep], q[keep], p[keep], weights=w[keep])
    fit = rec.solve()
    # the same fitted motion at every sample that carries weight (basis functions the window never visited are
    # undetermined, held near zero by the ridge, and excluded by comparing the fitted signals)
    q1, p1 = fit.pose(phi_d[keep], phi_h[keep])
    q2, p2 = batch.pose(phi_d[keep], phi_h[keep])
    assert se3.rotation_angle(q1, q2).max() < 1e-9
    assert np.abs(p1 - p2).max() < 1e-12
    if window_s is None:
        for name in ("a", "b", "c", "e"):
            ref = getattr(batch, name)
            np.testing.assert_allclose(getattr(fit, name), ref, atol=1e-9 * max(1.0, np.abs(ref).max()))


def test_error_gradient_and_its_rate_match_finite_differences():
    rng = np.random.default_rng(3)
    e = se3.exp_so3(np.array([0.1, -0.2, 0.5]))
    k = np.array([1.0, 2.0, 0.5])
    h_rel = se3.pose(se3.exp_so3(rng.normal(0, 0.3, 3)), rng.normal(0, 0.02, 3))
    twist = rng.normal(0, 1.0, 6)  # T_r^{h,h}
    dt = 1e-6

    xi = np.zeros((4, 4))
    xi[:3, :3] = se3.hat(twist[:3])
    xi[:3, 3] = twist[3:]

    def moved(s):  # H_r^h after time s moving with twist T_r^{h,h} (Eq. 14): expm(xi s) H, to second order
        a = xi * s
        return (np.eye(4) + a + a @ a / 2.0 + a @ a @ a / 6.0) @ h_rel
    j_dot = (error_function(moved(dt), 0.02, e, 3.0, k) - error_function(moved(-dt), 0.02, e, 3.0, k)) / (2 * dt)
    assert j_dot == pytest.approx(error_gradient(h_rel, 0.02, e, 3.0, k) @ twist, rel=1e-5, abs=1e-9)
    dj_dot = (error_gradient(moved(dt), 0.02, e, 3.0, k) - error_gradient(moved(-dt), 0.02, e, 3.0, k)) / (2 * dt)
    np.testing.assert_allclose(dj_dot, error_gradient_rate_matrix(h_rel, 0.02, e, 3.0, k) @ twist, atol=1e-5)


def test_controller_rejects_bad_gains():
    with pytest.raises(ValueError, match="K1"):
        SynchronizingController(K1=-1.0)
    with pytest.raises(ValueError, match="K2"):
        SynchronizingController(K2=np.ones((6, 6)) - 2 * np.eye(6))


def test_lyapunov_function_never_increases_between_reference_changes():
    """Fig. 4 conditions (ideal robot, unit gains, true heart motion): V decreases between the reference changes
    at 7 s and 14 s, up to numerical integration error (1 ms zero-order hold)."""
    result = duindam_fig4.run(snapshots=False)
    assert [round(c, 3) for c in result["changes"]] == [7.0, 14.0]
    assert duindam_fig4.max_relative_increase(result) < 1e-2
    s = duindam_fig4.summary(result)
    for name in ("before_7s", "7_to_14s", "after_14s"):
        assert s[f"V_end_{name}"] < 1e-2 * s[f"V_start_{name}"]
    assert s["orientation_error_end_7_to_14s_deg"] < 1.0 and s["position_error_end_after_14s_mm"] < 0.5


def _policy_factory(name, **kw):
    def factory(env):
        return make_policy(name, ENV_ID, env.observation_space, env.action_space, env.unwrapped.policy_params(),
                           **kw)
    return factory


def test_duindam_sastry_beats_feedback_and_linear_sum_when_respiration_rotates_the_heart():
    env_kwargs = dict(respiration_rotation_scale=6.0, cardiac_scale=2.0, beat_jitter_std=0.0, rate_drift_std=0.0,
                      beat_amplitude_std=0.0, horizon_s=16.0)
    rms = {}
    for name in ("duindam_sastry", "heart_feedback", "heart_linear_sum"):
        res = evaluate(ENV_ID, _policy_factory(name), episodes=1, seed=0, env_kwargs=env_kwargs, policy_name=name,
                       progress=False)
        tr = res["traces"][0]
        steady = tr["t"] > 6.0  # after the estimators' 4.5 s warm-up (feedback only) and their first fits
        rms[name] = float(np.sqrt(np.mean(tr["position_error_mm"][steady] ** 2)))
    assert rms["duindam_sastry"] < 0.9 * rms["heart_linear_sum"], rms
    assert rms["duindam_sastry"] < 0.5 * rms["heart_feedback"], rms


def test_perfect_knowledge_needs_privileged_observation():
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="privileged"):
        make_policy("heart_perfect", ENV_ID, env.observation_space, env.action_space, env.unwrapped.policy_params())


def test_fig3_reproduction_separates_and_predicts_below_the_noise():
    result = duindam_fig3.run(seed=0, bases=("triangular",))
    errs = result["errors"]["triangular"]
    noise = errs["measurement_noise_rms"]
    for name in ("reconstruction_0_6s", "prediction_6_12s"):
        e = errs[name]
        assert e["translation_rms"] < 0.3 * noise["translation"]
        assert e["rotation_rms_rad"] < 0.3 * noise["rotation_rad"]
        assert e["cardiac_translation_rms"] < 0.3 * noise["translation"]


def test_cli_evaluate_heart_reports_prediction_metrics(tmp_path, capsys):
    out = tmp_path / "h.json"
    assert main(["evaluate", "--env", ENV_ID, "--policy", "duindam_sastry", "--episodes", "1", "--quiet",
                 "--env-kwargs", '{"horizon_s": 8.0}', "--json", str(out)]) == 0
    m = json.loads(out.read_text())["per_episode"][0]["metrics"]
    for key in ("rms_position_error_mm", "max_position_error_mm", "rms_orientation_error_deg",
                "max_orientation_error_deg", "convergence_time_s"):
        assert key in m
    assert set(m["prediction_rms_mm"]) == {"0ms", "20ms", "100ms"}
    assert 0 < m["prediction_rms_mm"]["0ms"] < 2.0


def test_cli_reproduce_writes_figure_table_and_json(tmp_path, capsys):
    assert main(["reproduce", "duindam-fig3", "--out", str(tmp_path)]) == 0
    for name in ("duindam_fig3.png", "duindam_fig3.md", "duindam_fig3.json"):
        assert (tmp_path / name).stat().st_size > 100
    data = json.loads((tmp_path / "duindam_fig3.json").read_text())
    assert data["errors"]["triangular"]["prediction_6_12s"]["translation_rms"] > 0
    assert "prediction_6_12s" in capsys.readouterr().out
