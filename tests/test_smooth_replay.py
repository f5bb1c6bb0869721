"""C2 spline replay of 25 Hz pose recordings (surg_envs.physiology.smooth_replay)."""

import numpy as np
import pytest

from surg_envs.physiology.smooth_replay import SmoothReplay, linear_replay
from surg_envs.physiology.synthetic_signals import synthesize_surface_tracks

H = 1e-3


def _vee(w):
    return 0.5 * np.stack([w[..., 2, 1] - w[..., 1, 2], w[..., 0, 2] - w[..., 2, 0], w[..., 1, 0] - w[..., 0, 1]], -1)


@pytest.fixture(scope="module")
def recording():
    """Noise-free rigid motion of the synthetic heart patch (breathing + heartbeat), framed at 25 Hz."""
    return synthesize_surface_tracks(np.random.default_rng(0), duration_s=20.0, noise_std_m=0.0)


def true_derivatives(motion, t):
    """Acceleration, angular velocity and angular acceleration of the generating (C-infinity) motion, by central
    differences with a 1 ms step (truncation error ~1e-6 relative)."""
    _, p = motion.pose(t)
    _, pp = motion.pose(t + H)
    _, pm = motion.pose(t - H)

    def omega(tc):
        ra, _ = motion.pose(tc + H)
        rb, _ = motion.pose(tc - H)
        rc, _ = motion.pose(tc)
        return _vee(np.einsum("...ij,...kj->...ik", (ra - rb) / (2 * H), rc))

    return (pp - 2 * p + pm) / H**2, omega(t), (omega(t + H) - omega(t - H)) / (2 * H)


def test_passes_through_the_frames(recording):
    sr = SmoothReplay(recording.t, recording.p, rot=recording.R, end_mode="end")
    s = sr.evaluate(recording.t - recording.t[0])
    np.testing.assert_allclose(s.pos, recording.p, atol=1e-12)
    np.testing.assert_allclose(s.rot, recording.R, atol=1e-9)


@pytest.mark.parametrize("end_mode", ["loop", "hold", "end"])
def test_acceleration_is_continuous_at_the_frames(recording, end_mode):
    sr = SmoothReplay(recording.t, recording.p, rot=recording.R, end_mode=end_mode)
    knots = sr.knot_times[1:-1]
    eps = 1e-9
    a, b = sr.evaluate(knots - eps), sr.evaluate(knots + eps)
    for name, scale in (("lin_vel", 1e-8), ("ang_vel", 1e-7), ("lin_acc", 1e-6), ("ang_acc", 1e-5)):
        jump = np.abs(getattr(a, name) - getattr(b, name)).max()
        assert jump < scale, f"{name} jumps by {jump:.3g} at a frame ({end_mode})"


def test_twist_and_acceleration_are_the_derivatives_of_the_pose(recording):
    sr = SmoothReplay(recording.t, recording.p, rot=recording.R, end_mode="hold")
    tq = np.linspace(0.3, 19.0, 400)
    h = 1e-6  # the third derivative jumps at the frames: a central difference across one errs by ~h * jump
    s, sp, sm = sr.evaluate(tq), sr.evaluate(tq + h), sr.evaluate(tq - h)
    np.testing.assert_allclose((sp.pos - sm.pos) / (2 * h), s.lin_vel, atol=1e-8)
    np.testing.assert_allclose((sp.lin_vel - sm.lin_vel) / (2 * h), s.lin_acc, atol=1e-5 * np.abs(s.lin_acc).max())
    w = _vee(np.einsum("...ij,...kj->...ik", (sp.rot - sm.rot) / (2 * h), s.rot))
    np.testing.assert_allclose(w, s.ang_vel, atol=1e-5 * np.abs(s.ang_vel).max())
    np.testing.assert_allclose((sp.ang_vel - sm.ang_vel) / (2 * h), s.ang_acc, atol=1e-5 * np.abs(s.ang_acc).max())


def test_acceleration_matches_the_generating_motion_where_linear_replay_spikes(recording):
    """On a 25 Hz recording of smooth motion the spline's acceleration stays within a few percent of the true
    peak, while differentiating the piecewise-linear replay at a 2 ms physics step gives spikes at every frame."""
    sr = SmoothReplay(recording.t, recording.p, rot=recording.R, end_mode="end")
    tq = np.arange(0.5, 19.0, 0.002)
    s = sr.evaluate(tq)
    acc, omega, alpha = true_derivatives(recording.motion, tq)
    acc_err = np.abs(s.lin_acc - acc).max()
    peak = np.abs(acc).max()
    assert acc_err < 0.10 * peak  # measured 0.015 of a 0.28 m/s^2 peak
    assert np.abs(s.ang_vel - omega).max() < 0.02 * np.abs(omega).max()
    assert np.abs(s.ang_acc - alpha).max() < 0.15 * np.abs(alpha).max()  # measured 0.42 of 7.4 rad/s^2
    lin = linear_replay(recording.t, recording.p, tq)
    acc_lin = (lin[2:] - 2 * lin[1:-1] + lin[:-2]) / 0.002**2
    lin_err = np.abs(acc_lin - acc[1:-1]).max()
    assert lin_err > 5 * peak and lin_err > 100 * acc_err  # measured 4.8 m/s^2: 17x the true peak


def test_loop_is_periodic_and_smooth_across_the_seam(recording):
    sr = SmoothReplay(recording.t, recording.p, rot=recording.R, end_mode="loop")
    dt = np.median(np.diff(recording.t))
    assert sr.period == pytest.approx(recording.t[-1] - recording.t[0] + dt)
    tq = np.linspace(0.0, 3.0, 50)
    a, b = sr.evaluate(tq), sr.evaluate(tq + 2 * sr.period)
    np.testing.assert_allclose(a.pos, b.pos, atol=1e-12)
    np.testing.assert_allclose(a.ang_acc, b.ang_acc, atol=1e-6)
    eps = 1e-9
    for seam in (sr.duration, sr.period):  # the last frame and the wrap back to the first
        x, y = sr.evaluate(seam - eps), sr.evaluate(seam + eps)
        for name, tol in (("pos", 1e-9), ("lin_vel", 1e-8), ("ang_vel", 1e-7), ("lin_acc", 1e-6), ("ang_acc", 1e-5)):
            assert np.abs(getattr(x, name) - getattr(y, name)).max() < tol, f"{name} jumps at the seam {seam}"
    assert sr.seam_gap[0] == pytest.approx(np.linalg.norm(recording.p[-1] - recording.p[0]))


def test_hold_keeps_the_end_poses_with_zero_twist(recording):
    sr = SmoothReplay(recording.t, recording.p, rot=recording.R, end_mode="hold")
    s = sr.evaluate([-1.0, sr.duration + 0.5, sr.duration + 100.0])
    np.testing.assert_allclose(s.pos, recording.p[[0, -1, -1]], atol=1e-12)
    for name in ("lin_vel", "ang_vel", "lin_acc", "ang_acc"):
        assert np.all(getattr(s, name) == 0.0)
    # C1 into the hold: the velocity reaches zero at the ends
    e = sr.evaluate([0.0, sr.duration])
    assert np.abs(e.lin_vel).max() < 1e-12 and np.abs(e.ang_vel).max() < 1e-9


def test_end_refuses_times_outside_the_recording(recording):
    sr = SmoothReplay(recording.t, recording.p, rot=recording.R, end_mode="end")
    sr.evaluate([0.0, sr.duration])
    with pytest.raises(ValueError, match=r"outside the recording .*end_mode='end'"):
        sr.evaluate(sr.duration + 0.01)


def test_quaternion_sign_flips_in_the_input_are_ignored(recording):
    from surg_envs.geometry.se3 import mat_to_quat
    q = mat_to_quat(recording.R)
    flipped = q * np.where(np.arange(q.shape[0]) % 3 == 0, -1.0, 1.0)[:, None]
    a = SmoothReplay(recording.t, recording.p, quat=q).evaluate(np.linspace(0, 19, 300))
    b = SmoothReplay(recording.t, recording.p, quat=flipped).evaluate(np.linspace(0, 19, 300))
    np.testing.assert_allclose(a.rot, b.rot, atol=1e-12)
    np.testing.assert_allclose(a.ang_acc, b.ang_acc, atol=1e-9)


def test_bad_arguments(recording):
    t, p, r = recording.t, recording.p, recording.R
    with pytest.raises(ValueError, match="end_mode must be one of"):
        SmoothReplay(t, p, rot=r, end_mode="wrap")
    with pytest.raises(ValueError, match="strictly increasing"):
        SmoothReplay(t[::-1], p, rot=r)
    with pytest.raises(ValueError, match="exactly one of quat"):
        SmoothReplay(t, p)
    with pytest.raises(ValueError, match=r"pos must be finite with shape"):
        SmoothReplay(t, p[:-1], rot=r)


def test_fast_rotation_derivatives_include_the_renormalisation():
    """Large steps between frames (~17 deg at 10 Hz) make |q| of the component spline dip between knots: the
    analytic angular velocity and acceleration must still be the derivatives of the renormalised rotation."""
    t = np.arange(0, 4.0, 0.1)
    axis = np.stack([np.cos(0.7 * t), np.sin(0.7 * t), 0.5 + 0 * t], -1)
    from surg_envs.geometry.se3 import exp_so3
    rot = exp_so3(axis * (3.0 * t)[:, None] / np.linalg.norm(axis, axis=1, keepdims=True))
    sr = SmoothReplay(t, np.zeros((t.size, 3)), rot=rot, end_mode="end")
    tq = np.linspace(0.2, 3.8, 200)
    h = 1e-6
    s, sp, sm = sr.evaluate(tq), sr.evaluate(tq + h), sr.evaluate(tq - h)
    w = _vee(np.einsum("...ij,...kj->...ik", (sp.rot - sm.rot) / (2 * h), s.rot))
    np.testing.assert_allclose(w, s.ang_vel, atol=1e-6 * np.abs(s.ang_vel).max())
    np.testing.assert_allclose((sp.ang_vel - sm.ang_vel) / (2 * h), s.ang_acc, atol=1e-5 * np.abs(s.ang_acc).max())
