"""Heart motion model, timing, ECG phase and recordings (SurgEnvs/BeatingHeart-v0, issue 4)."""

import gymnasium as gym
import numpy as np
import pytest

from surg_envs.geometry import se3
from surg_envs.physiology.ecg import MonitorPhase, detect_r_peaks, synthesize_ecg
from surg_envs.physiology.heart_motion import HeartMotionModel, cardiac_default, respiratory_default
from surg_envs.physiology.recordings import kabsch, load_heart_recording
from surg_envs.physiology.timing import CycleSchedule, random_schedule

ENV_ID = "SurgEnvs/BeatingHeart-v0"


@pytest.mark.parametrize("component", [respiratory_default(), cardiac_default()])
def test_components_are_periodic_in_their_phase_and_identity_at_zero(component):
    phi = np.linspace(0, 1, 50)
    q0, p0 = component.pose(phi)
    q1, p1 = component.pose(phi + 1.0)
    np.testing.assert_allclose(p0, p1, atol=1e-15)
    np.testing.assert_allclose(se3.rotation_angle(q0, q1), 0.0, atol=1e-7)
    q, p = component.pose(0.0)
    np.testing.assert_allclose(p, 0.0, atol=1e-15)
    assert se3.rotation_angle(q, np.array([1.0, 0, 0, 0])) < 1e-12
    # not a pure sinusoid: several harmonics
    assert component.rot_cos.shape[0] >= 2


def test_default_amplitudes_follow_the_literature():
    rot_d, pos_d = respiratory_default().amplitude()
    rot_h, pos_h = cardiac_default().amplitude()
    assert 3e-3 < pos_d < 8e-3  # several mm (4.9 +- 1.9 mm)
    assert np.deg2rad(1.0) < rot_d < np.deg2rad(3.5)  # 1.5 deg, up to 3.5 deg
    assert 2e-3 < pos_h < 10e-3 and np.deg2rad(1.0) < rot_h < np.deg2rad(6.0)


def test_composition_is_the_group_product_and_rotation_couples_into_translation():
    model = HeartMotionModel()
    phi_d, phi_h = 0.37, 0.61
    (q_d, p_d), (q_h, p_h) = model.components(phi_d, phi_h)
    h = se3.pose(se3.quat_to_mat(q_d), p_d) @ se3.pose(se3.quat_to_mat(q_h), p_h)
    q, p = model.pose(phi_d, phi_h)
    np.testing.assert_allclose(p, h[:3, 3], atol=1e-15)
    np.testing.assert_allclose(se3.quat_to_mat(q), h[:3, :3], atol=1e-12)
    # the linear sum p_d + p_h is not the composed position: respiration's rotation moves the cardiac offset
    coupling = np.linalg.norm(p - (p_d + p_h))
    assert coupling > 1e-5
    assert coupling == pytest.approx(np.linalg.norm((se3.quat_to_mat(q_d) - np.eye(3)) @ p_h), rel=1e-9)


def _schedule(seed=0, premature=0.0):
    return random_schedule(np.random.default_rng(seed), 1.1, -3.0, 20.0, 0.03, 0.02, 0.05, premature)


def test_schedule_phase_is_a_ramp_between_beats():
    b = CycleSchedule(np.array([0.0, 1.0, 2.5]))
    assert b.phase(0.25) == pytest.approx(0.25) and b.phase(1.75) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        CycleSchedule(np.array([0.0, 0.0, 1.0]))


@pytest.mark.parametrize("premature", [0.0, 0.2])
def test_ecg_derived_beats_match_simulated_beat_timing_within_a_few_ms(premature):
    beats = _schedule(1, premature)
    t, ecg = synthesize_ecg(beats, -3.0, 21.0, 500.0, np.random.default_rng(2), 0.02)
    peaks, det = detect_r_peaks(ecg, 500.0)
    true = beats.starts[(beats.starts > 0.0) & (beats.starts < 20.0)]
    found = t[peaks]
    errors = np.array([np.min(np.abs(found - x)) for x in true])
    assert errors.max() < 0.004, errors.max()  # every beat found within 4 ms (2 samples at 500 Hz)
    # no spurious detections after the warm-up
    assert np.sum((found > 0.0) & (found < 20.0)) == true.size
    # detection is causal: decided after the peak, never before
    assert np.all(det > peaks)
    monitor = MonitorPhase(t[peaks], t[det], 1.1)
    # right after each detected beat the monitor phase restarts from ~0
    for x in true[2:]:
        assert monitor.phase(x + 0.01) < 0.02


def test_supplied_ecg_with_an_irregular_beat_moves_the_heartbeat(make):
    # regular 1.0 s beats except one premature beat at 9.6 s instead of 10.0 s (ECG sample 0 is t = -3 s)
    starts = np.concatenate([np.arange(-3.5, 9.0, 1.0), [9.6], np.arange(11.0, 30.0, 1.0)])
    sched = CycleSchedule(starts)
    fs = 500.0
    _, ecg = synthesize_ecg(sched, -3.0, 24.0, fs, np.random.default_rng(0), 0.01)
    env = make(ENV_ID, ecg=(ecg, fs), horizon_s=20.0, pose_noise_pos_m=0.0, pose_noise_rot_deg=0.0)
    _, info = env.reset(seed=0)
    assert info["phase_source"]["cardiac"] == "ecg_supplied"
    u = env.unwrapped
    beats = u.signals.beats.starts
    assert np.min(np.abs(beats - 9.6)) < 0.004 and np.min(np.abs(beats - 10.0)) > 0.3
    # the true cardiac phase restarts at the premature beat (a regular rhythm would be at 0.6 of its cycle)
    assert u.signals.true_phases(9.59)[1] > 0.95 and u.signals.true_phases(9.61)[1] < 0.02
    # and so does the phase the monitor derives causally from the supplied ECG
    assert u.signals.monitor.phase(9.62) < 0.03
    # the heart pose follows: the cardiac component restarts from its phase-0 pose
    phi_d, phi_h = u.signals.true_phases(9.6 + 0.002)
    q, p = u.signals.pose(9.6 + 0.002)
    q_ref, p_ref = u.motion.pose(phi_d, 0.0)
    assert np.linalg.norm(p - p_ref) < 5e-4  # mm-scale displacement elsewhere in the cycle


def test_recording_replay_reproduces_its_poses(make, tmp_path):
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 6.0, 0.005)
    model = HeartMotionModel()
    phi_d, phi_h = (t / 4.0) % 1.0, (t / 1.05) % 1.0
    q, p = model.pose(phi_d, phi_h)
    poses = se3.pose(se3.quat_to_mat(q), p)
    path = tmp_path / "rec.npz"
    np.savez(path, t=t, poses=poses, ventilator_phase=phi_d)
    env = make(ENV_ID, heart_recording=str(path), horizon_s=5.0, pose_noise_pos_m=0.0, pose_noise_rot_deg=0.0,
               privileged=True)
    obs, info = env.reset(seed=0)
    assert info["phase_source"] == {"ventilator": "recording", "cardiac": "estimated_from_motion",
                                    "motion": "recording"}
    u = env.unwrapped
    for k in range(150):
        obs, *_ = env.step(np.zeros(6, dtype=np.float32))
    tt = u.data.time
    i = int(round(tt / 0.005))
    np.testing.assert_allclose(obs[0:3], p[i], atol=1e-6)
    assert se3.rotation_angle(obs[3:7], q[i]) < 1e-5
    # the points variant fits the same poses (Kabsch)
    ref = rng.normal(size=(5, 3)) * 0.01
    ref -= ref.mean(axis=0)  # points centred on the area of interest: their centroid is its origin
    pts = np.einsum("nij,kj->nki", se3.quat_to_mat(q), ref) + p[:, None, :]
    rec = load_heart_recording({"t": t, "points": pts})
    q2, p2 = rec.pose_at(tt)
    np.testing.assert_allclose(p2 - rec.pos[0], p[i] - p[0], atol=1e-9)
    r, _ = kabsch(ref, pts[i] - pts[i].mean(0))
    np.testing.assert_allclose(r, se3.quat_to_mat(q[i]), atol=1e-9)


@pytest.mark.parametrize(
    "data, message",
    [
        ({"poses": np.tile(np.eye(4), (3, 1, 1))}, "lacks 't'"),
        ({"t": [0.0, 0.1, 0.1], "poses": np.tile(np.eye(4), (3, 1, 1))}, "duplicate"),
        ({"t": [0.0, 0.2, 0.1], "poses": np.tile(np.eye(4), (3, 1, 1))}, "not monotonic"),
        ({"t": [0.0, 0.1, 0.2]}, "needs 'poses'"),
        ({"t": [0.0, np.nan, 0.2], "poses": np.tile(np.eye(4), (3, 1, 1))}, "NaN"),
        ({"t": [0.0, 0.1, 0.2], "points": np.zeros((3, 2, 3))}, "at least 3"),
        ({"t": [0.0, 0.1, 0.2], "points": np.full((3, 3, 3), 50.0) + np.eye(3)}, "implausible for metres"),
        ({"t": [0.0, 0.1, 0.2], "poses": np.tile(np.eye(4), (3, 1, 1)), "ecg": np.zeros(10)}, "ecg_fs"),
    ],
)
def test_malformed_recordings_are_rejected_at_make(data, message):
    with pytest.raises(ValueError, match=message):
        gym.make(ENV_ID, heart_recording=data)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"ecg": (np.zeros(100), 500.0)}, "too short"),
        ({"ecg": (np.zeros(20000), 500.0), "horizon_s": 20.0}, "implausible amplitude"),
        ({"ecg": (np.zeros(20000), -5.0)}, "sampling rate must be positive"),
        ({"ecg": (np.full(20000, np.nan), 500.0)}, "NaN"),
        ({"heart_period": 0.0}, "heart_period"),
        ({"reference_schedule": "zigzag"}, "reference_schedule"),
        ({"action_mode": "torque"}, "action_mode"),
    ],
)
def test_bad_arguments_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make(ENV_ID, **kwargs)


def test_reward_is_minus_J_and_errors_reported(make):
    env = make(ENV_ID)
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert r == pytest.approx(-info["J"])
    # J_tran = 0.5 (error in mm)^2 with the documented k_p
    assert info["J_tran"] == pytest.approx(0.5 * info["position_error_mm"] ** 2, rel=1e-9)


def test_fig4_reference_schedule_changes_E_then_delta(make):
    env = make(ENV_ID, reference_schedule="fig4", horizon_s=15.0)
    obs, _ = env.reset(seed=0)
    changes = []
    for _ in range(1499):
        obs, _, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
        if info["reference_changed"]:
            changes.append((round(info["time_s"], 2), float(obs[20])))
        if term or trunc:
            break
    assert [c[0] for c in changes] == [7.0, 14.0]
    assert changes[1][1] == pytest.approx(0.01)


def test_collision_terminates(make):
    env = make(ENV_ID, max_linear_acceleration=3.0)
    env.reset(seed=0)
    down = np.array([0, 0, 0, 0, 0, -1.0], dtype=np.float32)  # accelerate towards the heart
    for _ in range(300):
        _, _, term, trunc, info = env.step(down)
        if term or trunc:
            break
    assert term and info["termination_reason"] == "collision"


def test_ideal_tool_follows_the_commanded_spatial_acceleration(make):
    env = make(ENV_ID)
    env.reset(seed=0)
    u = env.unwrapped
    a = np.array([0.1, -0.2, 0.05, 0.3, 0.1, -0.2], dtype=np.float32)
    tw0 = u.physics.tool_twist()
    for _ in range(10):
        env.step(a)
    expected = tw0 + 10 * u.control_dt * a * u._acc_scale
    np.testing.assert_allclose(u.physics.tool_twist(), expected, rtol=0.02, atol=1e-3)
