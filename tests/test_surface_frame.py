"""Target frames from 4 tracked, deforming heart-surface points (surg_envs.physiology.surface_frame)."""

import numpy as np
import pytest

from surg_envs.geometry.se3 import exp_so3, mat_rotation_angle
from surg_envs.physiology.surface_frame import (kabsch, lowpass_rotations, orientation_jitter, plane_fit,
                                                rigid_residual_rms, surface_frames)
from surg_envs.physiology.synthetic_signals import synthesize_surface_tracks

DT = 1 / 25
UP = (0.0, 0.0, 1.0)  # the instrument (camera) side; the true normals are ~20 deg off it


def _deg(x):
    return np.degrees(x)


def _normal_error_deg(frames, tracks):
    return _deg(np.arccos(np.clip(np.sum(frames.rotation[:, :, 2] * tracks.normal, axis=1), -1, 1)))


@pytest.fixture(scope="module", params=[(0, True), (1, True), (2, False)], ids=["resp0", "resp1", "phantom"])
def tracks(request):
    seed, resp = request.param
    return synthesize_surface_tracks(np.random.default_rng(seed), duration_s=20.0, respiration=resp,
                                     heart_rate_hz=1.2 if resp else 1.5)


def test_plane_fit_orientation_is_far_steadier_than_kabsch(tracks):
    plane = surface_frames(tracks.points, DT, instrument_dir=UP)
    rigid = surface_frames(tracks.points, DT, instrument_dir=UP, method="kabsch", time_constant_s=0.0)
    j_plane = np.sqrt(np.mean(orientation_jitter(plane.rotation) ** 2))
    j_rigid = np.sqrt(np.mean(orientation_jitter(rigid.rotation) ** 2))
    # measured: plane 0.84-0.92 deg/frame RMS, Kabsch 7.3-8.7 deg/frame (true motion 0.3-0.6)
    assert j_rigid > 5 * j_plane, f"jitter: Kabsch {_deg(j_rigid):.2f} deg, plane {_deg(j_plane):.2f} deg"
    assert _deg(j_plane) < 1.5 and _deg(j_rigid) > 4.0


def test_plane_normal_follows_the_true_surface_normal(tracks):
    f = surface_frames(tracks.points, DT, instrument_dir=UP)
    err = _normal_error_deg(f, tracks)
    assert err.mean() < 3.0 and np.percentile(err, 95) < 6.0  # measured 1.5-1.9 mean, 3.1-4.2 p95
    # the camera axis (what a Kabsch fit placed at the identity reports) is ~20 deg off
    cam = _deg(np.arccos(np.clip(tracks.normal @ np.array(UP), -1, 1)))
    assert cam.mean() > 15.0


def test_regularisation_trades_jitter_for_lag(tracks):
    raw = surface_frames(tracks.points, DT, instrument_dir=UP, time_constant_s=0.0)
    f = surface_frames(tracks.points, DT, instrument_dir=UP, time_constant_s=0.2)
    assert np.mean(orientation_jitter(f.rotation)) < 0.3 * np.mean(orientation_jitter(raw.rotation))
    assert _normal_error_deg(f, tracks).mean() < _normal_error_deg(raw, tracks).mean()


def test_kabsch_swings_by_tens_of_degrees_under_deformation(tracks):
    rigid = surface_frames(tracks.points, DT, instrument_dir=UP, method="kabsch", time_constant_s=0.0)
    truth = tracks.R @ tracks.R[0].T @ rigid.rotation[0]  # the true rotation, in the fit's gauge
    assert _deg(mat_rotation_angle(rigid.rotation, truth)).max() > 20.0  # measured 32-43 deg


def test_normal_points_to_the_instrument_and_frame_is_orthonormal(tracks):
    f = surface_frames(tracks.points, DT, instrument_dir=UP)
    assert np.all(f.rotation[:, :, 2] @ np.array(UP) > 0)
    down = surface_frames(tracks.points, DT, instrument_dir=(0.0, 0.0, -1.0))
    np.testing.assert_allclose(down.normal, -f.normal, atol=1e-12)
    rtr = np.einsum("tji,tjk->tik", f.rotation, f.rotation)
    np.testing.assert_allclose(rtr, np.broadcast_to(np.eye(3), rtr.shape), atol=1e-9)
    assert np.allclose(np.linalg.det(f.rotation), 1.0)
    # unfiltered: z is the plane normal, x is world x projected onto the plane (in the span of world x and n)
    raw = surface_frames(tracks.points, DT, instrument_dir=UP, time_constant_s=0.0)
    np.testing.assert_allclose(raw.rotation[:, :, 2], raw.normal, atol=1e-12)
    side = np.cross(raw.normal, [1.0, 0.0, 0.0])
    assert np.abs(np.einsum("tk,tk->t", raw.rotation[:, :, 0], side)).max() < 1e-12
    assert np.all(raw.rotation[:, 0, 0] > 0)


def test_position_is_the_centroid_or_the_chosen_point(tracks):
    f = surface_frames(tracks.points, DT)
    np.testing.assert_allclose(f.position, tracks.points.mean(axis=1))
    g = surface_frames(tracks.points, DT, point_index=2)
    np.testing.assert_allclose(g.position, tracks.points[:, 2])


def test_residual_deformation_is_reported(tracks):
    f = surface_frames(tracks.points, DT)
    true_rms = np.sqrt(np.mean(np.sum(tracks.deformation**2, axis=2), axis=1))
    # the rigid-fit residual sees the deformation (minus its rigid part) plus noise: same order as the truth
    assert 0.3 * true_rms.mean() < f.deformation_rms.mean() < 1.2 * true_rms.mean() + 2e-4
    rigid_only = synthesize_surface_tracks(np.random.default_rng(9), duration_s=5.0, deformation_pp_m=(0.0, 0.0),
                                           noise_std_m=0.0)
    assert surface_frames(rigid_only.points, DT).deformation_rms.max() < 1e-9
    assert f.plane_rms.mean() < f.deformation_rms.mean()
    # the reference shape is the mean shape: frame 0's own deformation would otherwise count in every frame
    clean = tracks.p[:, None] + np.einsum("tij,nj->tni", tracks.R, tracks.rest_offsets) + tracks.deformation
    first = rigid_residual_rms(clean, clean[0] - clean[0].mean(axis=0)).mean()
    assert surface_frames(clean, DT).deformation_rms.mean() < 0.97 * first


def test_kabsch_and_plane_fit_recover_exact_rigid_data():
    rng = np.random.default_rng(3)
    ref = rng.normal(size=(5, 3)) * 3e-3
    r = exp_so3(np.array([0.3, -0.2, 0.5]))
    p = np.array([0.01, 0.02, 0.1])
    r_hat, p_hat = kabsch(ref, ref @ r.T + p)
    np.testing.assert_allclose(r_hat, r, atol=1e-12)
    np.testing.assert_allclose(p_hat, p, atol=1e-12)
    flat = np.c_[rng.normal(size=(6, 2)), np.zeros(6)][None] @ r.T
    _, n, rms = plane_fit(flat)
    assert abs(abs(n[0] @ r[:, 2]) - 1) < 1e-12 and rms[0] < 1e-12


def test_lowpass_rotation_converges_with_its_time_constant():
    target = exp_so3(np.array([0.0, 0.0, 0.2]))
    rot = np.concatenate([np.eye(3)[None], np.repeat(target[None], 200, axis=0)])
    out = lowpass_rotations(rot, 0.01, 0.1)
    ang = mat_rotation_angle(out, target)
    assert ang[10] == pytest.approx(0.2 * np.exp(-1.0), rel=0.02)  # one time constant after the step
    assert ang[-1] < 1e-6


def test_bad_arguments(tracks):
    with pytest.raises(ValueError, match=r"K >= 3"):
        surface_frames(tracks.points[:, :2], DT)
    with pytest.raises(ValueError, match="method must be one of"):
        surface_frames(tracks.points, DT, method="svd")
    line = np.zeros((3, 4, 3))
    line[:, :, 0] = np.arange(4) * 1e-3
    with pytest.raises(ValueError, match="collinear"):
        surface_frames(line, DT)
    with pytest.raises(ValueError, match="point_index"):
        surface_frames(tracks.points, DT, point_index=4)
    with pytest.raises(ValueError, match="parallel to the surface normal"):
        still = np.repeat(tracks.points[:1], 3, axis=0)
        surface_frames(still, DT, reference_dir=plane_fit(still)[1][0])
