"""SurgEnvs/BeatingHeart-v1 on realistic inputs (issue 14): replay, target frame, ECG beats, motion phases, bad
input, metrics that cannot hide a crash, and the reference controllers surviving."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import surg_envs  # noqa: F401
from baselines import registry
from surg_envs.evaluation import evaluate, format_table
from surg_envs.physiology.heart_signals import LEAD_IN_S
from surg_envs.physiology.motion_phases import count_wraps, estimate_motion_phases
from surg_envs.physiology.synthetic_signals import synthesize_realistic_ecg, synthesize_surface_tracks

V1 = "SurgEnvs/BeatingHeart-v1"
V0 = "SurgEnvs/BeatingHeart-v0"


def _tracks(seed=0, **kw):
    kw = {"duration_s": 16.0, **kw}
    return synthesize_surface_tracks(np.random.default_rng(seed), **kw)


@pytest.mark.parametrize("respiration, hr", [(True, 0.8), (False, 1.5), (True, 1.2)])
def test_motion_phases_count_cycles_and_switch_breathing_off(respiration, hr):
    tr = synthesize_surface_tracks(np.random.default_rng(3), duration_s=30.0, respiration=respiration,
                                   heart_rate_hz=hr, resp_rate_hz=0.2)
    dt = 0.01
    tt = np.arange(0.0, tr.t[-1], dt)
    pos = np.stack([np.interp(tt, tr.t, tr.points.mean(axis=1)[:, k]) for k in range(3)], axis=-1)
    mp = estimate_motion_phases(pos, dt)
    true_d, true_h = tr.motion.phases(tt)
    on = np.isfinite(mp.period_h)
    k = int(np.argmax(on))
    assert abs(count_wraps(mp.phi_h[on]) - (np.floor(true_h[-1]) - np.floor(true_h[k]))) <= 1
    assert np.nanmedian(mp.period_h) == pytest.approx(1.0 / hr, rel=0.03)
    if respiration:
        assert mp.respiration[-1]
        on = np.isfinite(mp.period_d)
        k = int(np.argmax(on))
        assert abs(count_wraps(mp.phi_d[on]) - (np.floor(true_d[-1]) - np.floor(true_d[k]))) <= 1
    else:  # a phantom: no invented breathing
        assert not mp.respiration.any() and np.all(mp.phi_d == 0.0)


def test_v1_replay_is_smooth_frame_is_the_surface_and_true_phases_are_unknown():
    tr = _tracks(0)
    rec = {"t": tr.t, "points": tr.points}
    out = {}
    for env_id in (V0, V1):
        env = gym.make(env_id, heart_recording=rec, horizon_s=8.0, privileged=True)
        obs, info = env.reset(seed=0)
        u = env.unwrapped
        acc = [np.abs(u.signals.twist(t)[1][3:]).max() for t in np.arange(1.0, 3.0, 0.003)]
        normal = se3_normal(u.signals.pose(2.0)[0])
        out[env_id] = (max(acc), normal, info)
    # C2 spline: no frame-boundary acceleration spikes (the linear replay's reach hundreds of m/s^2)
    assert out[V1][0] < 20.0 and out[V0][0] > 100.0, (out[V1][0], out[V0][0])
    true_n = tr.normal[int(2.0 * 25)]
    assert np.degrees(np.arccos(abs(out[V1][1] @ true_n))) < 6.0  # plane normal: the surface's
    assert np.degrees(np.arccos(abs(out[V0][1] @ true_n))) > 12.0  # v0: the camera axis, ~20 deg off
    info = out[V1][2]
    assert np.isnan(info["true_cardiac_phase"]) and info["phase_source"]["true_phases"] == "unknown"
    assert info["deformation_rms_mm"] > 0.05
    assert not np.isnan(out[V0][2]["true_cardiac_phase"])


def se3_normal(q):
    from surg_envs.geometry import se3

    return se3.quat_to_mat(q)[:, 2]


def test_pan_tompkins_beats_drive_the_heart_with_weaker_premature_beats():
    e = synthesize_realistic_ecg(np.random.default_rng(4), duration_s=40.0, fs=360.0, pvc_prob=0.15,
                                 wander_mv=0.5, emg_rms_mv=0.1)
    env = gym.make(V1, ecg=(e.samples, e.fs), horizon_s=30.0)
    env.reset(seed=0)
    beats = env.unwrapped.signals.beats
    truth = e.r_times - LEAD_IN_S
    d = np.abs(beats.starts[:, None] - truth[None, :])
    se = np.mean(d.min(axis=0) < 0.05)
    ppv = np.mean(d.min(axis=1) < 0.05)
    assert se >= 0.99 and ppv >= 0.99, (se, ppv)
    matched = d.argmin(axis=0)[d.min(axis=0) < 0.05]
    pvc_amp = beats.amplitudes[matched[e.is_pvc[d.min(axis=0) < 0.05]]]
    assert pvc_amp.size > 3 and np.mean(pvc_amp == 0.6) >= 0.75  # the first PVC has no RR history
    assert np.all(np.diff(beats.starts) >= 0.25)
    with pytest.raises(ValueError, match="arrhythmia"):
        gym.make(V1, ecg=(e.samples, e.fs), horizon_s=30.0, arrhythmia=True)


def _ecg(**kw):
    return synthesize_realistic_ecg(np.random.default_rng(0), duration_s=30.0, fs=360.0, **kw)


@pytest.mark.parametrize("env_id", [V0, V1])
def test_bad_recordings_and_ecgs_raise_one_line_errors_naming_the_file(env_id, tmp_path):
    tr = _tracks(1, duration_s=6.0)
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    npy = tmp_path / "points.npy"
    np.save(npy, tr.points)
    text = tmp_path / "rec.npz"
    text.write_text("t,x,y,z\n0,1,2,3\n")
    ms = tmp_path / "ms.npz"
    np.savez(ms, t=tr.t * 1000.0, points=tr.points)
    gap = tmp_path / "gap.npz"
    t_gap = tr.t.copy()
    t_gap[50:] += 5.0
    np.savez(gap, t=t_gap, points=tr.points)
    short = tmp_path / "short.npz"
    np.savez(short, t=tr.t[:2], points=tr.points[:2])
    cases = [(empty, "empty"), (npy, "single .npy"), (text, "not a readable"), (ms, "not in seconds"),
             (gap, "gap of 5"), (short, "shorter than two cardiac cycles")]
    for path, msg in cases:
        with pytest.raises(ValueError, match=msg) as err:
            gym.make(env_id, heart_recording=str(path))
        assert str(path) in str(err.value) and "\n" not in str(err.value)
    e = _ecg()
    rng = np.random.default_rng(0)
    ecg_cases = [((0.05 * rng.standard_normal(e.samples.size), 360.0), "no detectable beats"),
                 ((e.samples * 1000.0, 360.0), "microvolts"),
                 ((e.samples, 360.0), "conflicts")]
    for src, msg in ecg_cases:
        kw = {"ecg_fs": 250.0} if msg == "conflicts" else {}
        if msg == "no detectable beats" and env_id == V0:
            continue  # v0's threshold detector finds "beats" in noise; v1 refuses
        with pytest.raises(ValueError, match=msg):
            gym.make(env_id, ecg=src, horizon_s=20.0, **kw)
    f = tmp_path / "ecg.npz"
    np.savez(f, ecg=e.samples, fs=360.0, ecg_fs=500.0)
    with pytest.raises(ValueError, match="conflicting sampling rates") as err:
        gym.make(env_id, ecg=str(f), horizon_s=20.0)
    assert str(f) in str(err.value)
    np.savez(f, ecg=e.samples, fs=360.0)  # the old key still works
    gym.make(env_id, ecg=str(f), horizon_s=20.0).reset(seed=0)


def test_inverted_ecg_refused_by_v0_detected_by_v1():
    e = _ecg(inverted=True)
    with pytest.raises(ValueError, match="inverted"):
        gym.make(V0, ecg=(e.samples, e.fs), horizon_s=20.0)
    env = gym.make(V1, ecg=(e.samples, e.fs), horizon_s=20.0)
    env.reset(seed=0)
    starts = env.unwrapped.signals.beats.starts
    truth = e.r_times - LEAD_IN_S
    assert np.mean(np.abs(starts[:, None] - truth[None]).min(axis=0) < 0.05) >= 0.99


def test_a_collision_is_reported_and_ranked_as_a_failure():
    class Push:
        params = {}
        estimates = {}

        def reset(self, seed=None):
            pass

        def act(self, obs):
            return np.array([0, 0, 0, 0, 0, -1.0], dtype=np.float32)  # drive the tool into the heart

    res = evaluate(V1, lambda env: Push(), episodes=1, env_kwargs={"horizon_s": 5.0}, progress=False)
    m = res["per_episode"][0]["metrics"]
    assert m["collided"] and m["survived_fraction"] < 0.5
    assert "FAILED: collided in 1 of 1" in format_table(res)
    ok = evaluate(V1, lambda env: registry.policy_for(env, "heart_feedback"), episodes=1,
                  env_kwargs={"horizon_s": 1.0}, progress=False)["per_episode"][0]["metrics"]
    assert not ok["collided"] and ok["survived_fraction"] == pytest.approx(1.0)


def test_every_heart_policy_survives_the_phantom_and_perfect_is_best():
    """(On a 14 s phantom the estimators barely start feeding forward; the 30 s comparison is the
    heart-recordings reproduction.)"""
    tr = _tracks(2, duration_s=14.0, respiration=False, heart_rate_hz=1.5)
    rec = {"t": tr.t, "points": tr.points}
    rms = {}
    for name in ("duindam_sastry", "heart_linear_sum", "heart_feedback", "heart_perfect"):
        kw = {"heart_recording": rec, "horizon_s": float(tr.t[-1]), **registry.env_kwargs_for(name, V1)}
        res = evaluate(V1, lambda env, n=name: registry.policy_for(env, n), episodes=1, env_kwargs=kw,
                       progress=False, keep_traces=0)
        m = res["per_episode"][0]["metrics"]
        assert not m["collided"] and m["survived_fraction"] == pytest.approx(1.0, abs=0.01), (name, m)
        rms[name] = m["rms_position_error_mm"]
    assert rms["heart_perfect"] < 0.5 * min(v for k, v in rms.items() if k != "heart_perfect"), rms


def test_monitor_latency_is_bridged_only_for_an_on_time_beat():
    """An ECG monitor holds its phase just below 1 until the detector reports the R peak (~0.2 s): an on-time beat
    reported late is bridged (no event), a premature beat (reset early), a late beat (hold beyond the bridge)
    and a hold in mid-cycle are events."""
    from baselines.heart.policies import _PhaseMonitor

    dt, rr, lat = 0.01, 1.0, 0.2

    def feed(phases, bridge_s=0.3):
        m = _PhaseMonitor(dt, 0.08, 0.1, bridge_s=bridge_s)
        ev = [m.step(float(x)) for x in phases]
        return m, ev[len(ramp):]  # the first motion of a phase is an event by design

    ramp = list(np.arange(0.0, 1.0, dt / rr))
    on_time = ramp + [1.0 - 1e-9] * int(lat / dt) + [(lat + dt) / rr + k * dt for k in range(20)]
    m, ev = feed(ramp + on_time)
    assert not any(ev) and m.cycles >= 1
    m, ev = feed(ramp + on_time, bridge_s=0.0)  # without the bridge every beat is an event
    assert any(ev)
    late = ramp + ramp + [1.0 - 1e-9] * 50 + [0.05 + k * dt for k in range(10)]
    assert any(feed(late)[1])
    premature = ramp + ramp[:60] + [0.2 + k * dt for k in range(20)]
    assert any(feed(premature)[1])
    wrong = ramp + ramp + [1.0 - 1e-9] * int(lat / dt) + [0.5 + k * dt for k in range(20)]
    assert any(feed(wrong)[1])  # a detection that contradicts the bridged ramp
    mid_hold = ramp + ramp[:50] + [0.5] * 20 + [0.5 + k * dt for k in range(20)]
    assert any(feed(mid_hold)[1])


def test_estimator_beats_feedback_on_the_phantom():
    """Cardiac phase from motion (~0.04 cycle rms error) refined against the fitted shape (phase tracking): the
    estimating policy beats feedback on a 20 s phantom (feed-forward from ~7 s), without colliding."""
    tr = _tracks(5, duration_s=20.0, respiration=False, heart_rate_hz=1.5)
    metrics = feedback_and_estimator_on(V1, tr)
    rms = {name: m["rms_position_error_mm"] for name, m in metrics.items()}
    assert rms["duindam_sastry"] < 0.8 * rms["heart_feedback"], rms


def feedback_and_estimator_on(env_id, tracks, names=("heart_feedback", "duindam_sastry")):
    """One episode of each policy on the recording ``tracks`` to its end; asserts each ran to the horizon without
    colliding and returns ``name -> metrics``."""
    rec = {"t": tracks.t, "points": tracks.points}
    out = {}
    for name in names:
        res = evaluate(env_id, lambda env, n=name: registry.policy_for(env, n), episodes=1,
                       env_kwargs={"heart_recording": rec, "horizon_s": float(tracks.t[-1])}, progress=False,
                       keep_traces=0)
        m = res["per_episode"][0]["metrics"]
        assert not m["collided"] and m["survived_fraction"] == pytest.approx(1.0, abs=0.01), (name, m)
        out[name] = m
    return out
