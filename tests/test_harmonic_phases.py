"""Phases from motion of SurgEnvs/BeatingHeart-v3 (``surg_envs/physiology/harmonic_phases.py``, issue 14): cycles
counted right, small phase error early, breathing switched off when absent and found within two breaths when
present, causal; and the estimating policy beating feedback on an in vivo-like track with it."""

from __future__ import annotations

import numpy as np
import pytest

from surg_envs.physiology.harmonic_phases import estimate_harmonic_phases
from surg_envs.physiology.motion_phases import count_wraps
from surg_envs.physiology.recordings import load_heart_recording
from surg_envs.physiology.synthetic_signals import synthesize_surface_tracks

DT = 0.01  # the env's control period
V3 = "SurgEnvs/BeatingHeart-v3"


def _positions(tr):
    """The target position the env replays (C2 spline of the plane frame of the tracked points) every DT."""
    rec = load_heart_recording({"t": tr.t, "points": tr.points}, replay="spline", frame="plane")
    tt = np.arange(0.0, rec.duration, DT)
    return tt, np.array([rec.pose_at(t)[1] for t in tt])


def _phase_error(est, true):
    """RMS of the wrapped difference after removing its mean (the phase origin is arbitrary), in cycles."""
    e = np.exp(2j * np.pi * (est - true))
    e = np.angle(e * np.conj(np.mean(e)))
    return float(np.sqrt(np.mean(e**2)) / (2 * np.pi))


@pytest.mark.parametrize("seed, respiration, hr, rr", [(0, True, 0.8, 0.17), (1, False, 1.5, 0.2),
                                                       (2, True, 1.2, 0.25), (3, False, 0.8, 0.2)])
def test_harmonic_phases_count_cycles_with_small_error_and_find_breathing(seed, respiration, hr, rr):
    """4 points, 25 Hz, 0.1 mm tracker noise, 2-3 mm deformation, +-4 % heart-rate modulation (the generator's
    defaults). The v1 estimator (``motion_phases.py``) has 0.033-0.044 cycle rms cardiac error on such tracks and
    finds breathing after 17-22 s of 30 s."""
    tr = synthesize_surface_tracks(np.random.default_rng(seed), duration_s=30.0, respiration=respiration,
                                   heart_rate_hz=hr, resp_rate_hz=rr)
    tt, pos = _positions(tr)
    mp = estimate_harmonic_phases(pos, DT)
    true_d, true_h = tr.motion.phases(tt)
    on = np.isfinite(mp.period_h)
    k = int(np.argmax(on))
    assert tt[k] < 4.0  # the heartbeat's phase from ~3 s of motion
    assert abs(count_wraps(mp.phi_h[on]) - (np.floor(true_h[-1]) - np.floor(true_h[k]))) <= 1
    assert _phase_error(mp.phi_h[on], true_h[on]) < 0.02
    assert np.nanmedian(mp.period_h) == pytest.approx(1.0 / hr, rel=0.03)
    if respiration:
        on_d = np.isfinite(mp.period_d)
        k_d = int(np.argmax(on_d))
        assert tt[k_d] < 4.0 + 2.0 / rr  # found within two breaths of the heartbeat's phase
        assert mp.respiration[k_d:].all()
        assert abs(count_wraps(mp.phi_d[on_d]) - (np.floor(true_d[-1]) - np.floor(true_d[k_d]))) <= 1
        assert _phase_error(mp.phi_d[on_d], true_d[on_d]) < 0.02
        assert np.nanmedian(mp.period_d) == pytest.approx(1.0 / rr, rel=0.05)
    else:  # a phantom: no invented breathing
        assert not mp.respiration.any() and np.all(mp.phi_d == 0.0) and np.all(np.isnan(mp.period_d))


def test_harmonic_phases_are_causal():
    """The phases at a time do not depend on the motion after it (the env computes them once per recording)."""
    tr = synthesize_surface_tracks(np.random.default_rng(4), duration_s=16.0, heart_rate_hz=1.0, resp_rate_hz=0.25)
    _, pos = _positions(tr)
    cut = 1100
    other = pos.copy()
    other[cut:] = pos[cut:][::-1] + 1e-3 * np.random.default_rng(0).standard_normal(other[cut:].shape)
    a, b = estimate_harmonic_phases(pos, DT), estimate_harmonic_phases(other, DT)
    for name in ("phi_d", "phi_h", "period_d", "period_h", "respiration"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(x[:cut], y[:cut], err_msg=name)
    assert not np.allclose(a.phi_h[cut + 50:], b.phi_h[cut + 50:])


def test_harmonic_phases_switch_breathing_off_on_a_slow_drift():
    """A phantom whose position drifts slowly (a table moving, 2 mm over 30 s) shows no breathing."""
    tr = synthesize_surface_tracks(np.random.default_rng(5), duration_s=30.0, respiration=False, heart_rate_hz=1.2)
    tt, pos = _positions(tr)
    pos = pos + np.outer(tt / tt[-1], [2e-3, -1e-3, 0.5e-3])
    mp = estimate_harmonic_phases(pos, DT)
    assert not mp.respiration.any()


def test_estimator_beats_feedback_on_an_in_vivo_like_track():
    """Breathing (0.25 Hz) and heartbeat (1.2 Hz), 4 deforming points, 25 Hz, tracker noise, no ECG, no ventilator:
    with v3's phases from motion the estimating policy feeds forward from ~14 s and beats feedback over the
    episode, without colliding (on v2, with the v1 phases, breathing is found late and the gate stays shut)."""
    from tests.test_heart_recordings import feedback_and_estimator_on

    tr = synthesize_surface_tracks(np.random.default_rng(6), duration_s=22.0, heart_rate_hz=1.2, resp_rate_hz=0.25)
    metrics = feedback_and_estimator_on(V3, tr)
    rms = {name: m["rms_position_error_mm"] for name, m in metrics.items()}
    ret = {name: m["episode_return"] for name, m in metrics.items()}
    assert rms["duindam_sastry"] < 0.85 * rms["heart_feedback"], rms  # measured 0.80 (v2: 0.95)
    # the reward counts the orientation too: the fitted one is used only where it beats the measured one
    assert ret["duindam_sastry"] > ret["heart_feedback"], ret  # measured -689 vs -867 (rotation_gate=False: -935)


def test_trust_gate_measures_the_position_noise_it_discounts():
    """The gate's noise floor: second differences of a smooth heart motion plus white noise of 0.1 mm per axis
    give the 3-D noise power 3 (0.1 mm)^2 (to 15 %), whatever the motion's amplitude."""
    import gymnasium as gym

    from baselines import registry

    env = gym.make(V3)
    pol = registry.policy_for(env, "duindam_sastry")
    pol.reset(0)
    rng = np.random.default_rng(0)
    for k in range(1000):
        t = k * pol.dt
        p = 3e-3 * np.array([np.sin(2 * np.pi * 1.2 * t), np.cos(2 * np.pi * 0.25 * t), 0.0])
        pol._observe_noise(p + 1e-4 * rng.standard_normal(3))
    assert pol._noise_ms == pytest.approx(3e-8, rel=0.15)
    env.close()
