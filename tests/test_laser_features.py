"""Eq. 6 laser-spot features and the marker geometry (surg_envs.sensors.laser_features)."""

import math

import numpy as np
import pytest

from surg_envs.geometry import camera as cam
from surg_envs.sensors import laser_features as lf


def test_eq6_hand_values():
    p1, p2, p3 = (100.0, 200.0), (140.0, 200.0), (120.0, 230.0)
    np.testing.assert_allclose(lf.image_features(p1, p2, p3), [120.0, 200.0, 30.0, 0.0])
    # p2 above p1 on screen (smaller v): phi = -90 deg; swapping the spots turns phi by 180 deg
    assert lf.spot_angle((100, 200), (100, 160)) == pytest.approx(-math.pi / 2)
    assert lf.spot_angle((100, 160), (100, 200)) == pytest.approx(math.pi / 2)
    # p2 right and below p1: positive phi (v grows downwards)
    assert lf.spot_angle((0, 0), (10, 10)) == pytest.approx(math.pi / 4)
    # alpha: unsigned distance to the *line*, not to the segment or to p_c
    assert lf.led_line_distance(p1, p2, (500.0, 170.0)) == pytest.approx(30.0)


def test_eq6_rotation_about_the_centre_shifts_phi_only():
    rng = np.random.default_rng(3)
    pts = rng.uniform(50, 400, (3, 2))
    s0 = lf.image_features(*pts)
    theta = 0.7
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    centre = s0[:2]
    rotated = (pts - centre) @ rot.T + centre
    s1 = lf.image_features(*rotated)
    np.testing.assert_allclose(s1[:3], s0[:3], atol=1e-9)
    assert lf.wrap_angle(s1[3] - s0[3]) == pytest.approx(theta)


def test_wrap_and_feature_error():
    np.testing.assert_allclose(lf.wrap_angle([3 * math.pi / 2, -math.pi, math.pi, 0.1]), [-math.pi / 2, math.pi, math.pi, 0.1])
    err = lf.feature_error([0, 0, 0, math.radians(170)], [0, 0, 0, math.radians(-170)])
    assert err[3] == pytest.approx(math.radians(-20))


# ---------------------------------------------------------------------------------------------------------------
# marker geometry + camera: the nominal configuration of Sec. 2.2 (planar scene, z_c normal to it)
# ---------------------------------------------------------------------------------------------------------------
H_CAM = 0.15  # camera height above the tissue plane z = 0, looking straight down
K = cam.intrinsics(60.0, 640, 480)
CAM_XMAT = np.eye(3)  # camera looks along -z world, image x = world x, image up = world y
GEOM = lf.MarkerGeometry(beam_half_spacing=0.005, beam_origin_z=-0.02, led_offset_x=0.004)


def _tool_xmat(theta):
    """F_c pointing down (z_c = -z world), rotated by theta about z_c."""
    base = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # columns x_c, y_c, z_c
    c, s = math.cos(theta), math.sin(theta)
    return base @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _features(tool_pos, theta):
    rays = lf.marker_rays(GEOM, tool_pos, _tool_xmat(theta))
    t = -rays.beam_origins[:, 2] / rays.beam_directions[:, 2]  # intersect the plane z = 0
    spots = rays.beam_origins + t[:, None] * rays.beam_directions
    uv, front = cam.project(np.vstack([spots, rays.led_position]), [0, 0, H_CAM], CAM_XMAT, K)
    assert front.all()
    return lf.image_features(*uv), spots


def test_marker_rays_frames():
    rays = lf.marker_rays(GEOM)
    np.testing.assert_allclose(rays.beam_origins, [[0, -0.005, -0.02], [0, 0.005, -0.02]])
    np.testing.assert_allclose(rays.beam_directions, [[0, 0, 1.0], [0, 0, 1.0]])
    np.testing.assert_allclose(rays.led_position, [0.004, 0, 0])
    world = lf.marker_rays(GEOM, [0.01, 0.02, 0.05], _tool_xmat(0.3))
    np.testing.assert_allclose(world.beam_directions, [[0, 0, -1.0]] * 2, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(world.beam_origins[1] - world.beam_origins[0]), 0.01)
    with pytest.raises(ValueError, match="tool_xmat"):
        lf.marker_rays(GEOM, tool_pos=[0, 0, 0])
    with pytest.raises(ValueError, match="beam_half_spacing"):
        lf.MarkerGeometry(beam_half_spacing=0.0)
    origin, direction, dist = lf.led_sight_ray([0.0, 0.0, 0.05], [0.0, 0.0, 0.15])
    np.testing.assert_allclose(direction, [0, 0, -1.0])
    assert dist == pytest.approx(0.10)


def test_nominal_configuration_signs_of_the_jacobian():
    """With z_c along the camera's viewing direction: omega_z > 0 increases phi 1:1, advancing (d_dot > 0) lowers
    alpha, and the tip above the optical axis gives alpha = f x_led / depth of the LED."""
    tip_h = 0.05
    s0, spots = _features([0.0, 0.0, tip_h], 0.0)
    np.testing.assert_allclose(spots[:, 2], 0.0, atol=1e-12)
    assert s0[3] == pytest.approx(math.pi / 2)  # y_c = -y world -> p1 -> p2 points down the image
    assert s0[0] == pytest.approx(320.0) and s0[1] == pytest.approx(240.0)
    assert s0[2] == pytest.approx(K[0, 0] * GEOM.led_offset_x / (H_CAM - tip_h))
    s_rot, _ = _features([0.0, 0.0, tip_h], 0.01)
    assert (s_rot[3] - s0[3]) / 0.01 == pytest.approx(1.0, rel=1e-6)  # J_i44 = +1 here
    s_adv, _ = _features([0.0, 0.0, tip_h - 0.001], 0.0)
    assert s_adv[2] < s0[2]  # J_i31 < 0 here
    np.testing.assert_allclose(s_adv[[0, 1, 3]], s0[[0, 1, 3]], atol=1e-9)  # d_dot only affects alpha (Sec. 2.2 i)


# ---------------------------------------------------------------------------------------------------------------
# the sensor: noise, visibility, hold
# ---------------------------------------------------------------------------------------------------------------
POINTS = np.array([[300.0, 280.0], [340.0, 300.0], [330.0, 250.0]])


def test_noise_statistics_and_reproducibility():
    tracker = lf.LaserFeatureTracker(pixel_noise_std=0.5)
    truth = lf.image_features(*POINTS)
    readings = np.array([tracker.measure(POINTS, rng=np.random.default_rng(10 + k)).s for k in range(2000)])
    err = readings - truth
    assert abs(err[:, 0].mean()) < 0.05
    assert err[:, 0].std() == pytest.approx(0.5 / math.sqrt(2), rel=0.1)  # centre of two noisy spots
    again = lf.LaserFeatureTracker(pixel_noise_std=0.5).measure(POINTS, rng=np.random.default_rng(10)).s
    np.testing.assert_array_equal(again, readings[0])
    with pytest.raises(ValueError, match="rng"):
        tracker.measure(POINTS)
    exact = lf.LaserFeatureTracker().measure(POINTS)
    np.testing.assert_allclose(exact.s, truth)
    assert exact.valid.all()


def test_missing_led_invalidates_alpha_only_and_holds_it():
    tracker = lf.LaserFeatureTracker()
    first = tracker.measure(POINTS)
    moved = POINTS + [5.0, 0.0]
    moved[2] += [0.0, 20.0]
    reading = tracker.measure(moved, visible=(True, True, False))
    np.testing.assert_array_equal(reading.valid, [True, True, False, True])
    assert reading.s[0] == pytest.approx(first.s[0] + 5.0)
    assert reading.s[2] == first.s[2]  # held


def test_missing_spot_invalidates_all_without_nan():
    tracker = lf.LaserFeatureTracker(width=640, height=480)
    first = tracker.measure(POINTS)
    for pts, vis in [
        (POINTS, (False, True, True)),
        (np.array([[np.nan, np.nan], POINTS[1], POINTS[2]]), (True, True, True)),
        (np.array([[700.0, 280.0], POINTS[1], POINTS[2]]), (True, True, True)),  # off the image
        (np.array([POINTS[1], POINTS[1], POINTS[2]]), (True, True, True)),  # coincident spots
    ]:
        reading = tracker.measure(pts, visible=vis)
        assert not reading.valid.any()
        assert np.all(np.isfinite(reading.s)) and np.all(np.isfinite(reading.points))
        np.testing.assert_array_equal(reading.s, first.s)
    zero = lf.LaserFeatureTracker(hold="zero")
    zero.measure(POINTS)
    np.testing.assert_array_equal(zero.measure(POINTS, visible=(True, False, True)).s, np.zeros(4))
    fresh = lf.LaserFeatureTracker()
    np.testing.assert_array_equal(fresh.measure(POINTS, visible=(False, False, False)).s, np.zeros(4))


def test_tracker_rejects_bad_settings():
    with pytest.raises(ValueError, match="pixel_noise_std"):
        lf.LaserFeatureTracker(pixel_noise_std=-1.0)
    with pytest.raises(ValueError, match="hold"):
        lf.LaserFeatureTracker(hold="nan")
    with pytest.raises(ValueError, match="width"):
        lf.LaserFeatureTracker(width=640)


def test_tracker_scalar_path_matches_eq6_and_the_noise_draw():
    """LaserFeatureTracker.measure (Python floats) gives image_features of the noisy points, with the same normal
    draw as points + rng.normal(0, std, (3, 2)); hidden markers are zeroed and invalid features hold."""
    from surg_envs.sensors.laser_features import (LaserFeatureTracker, image_features, led_line_distance, spot_angle,
                                                  spot_centre)

    pts = np.array([[100.0, 200.0], [180.0, 150.0], [140.0, 230.0]])
    tracker = LaserFeatureTracker(pixel_noise_std=0.5, width=640, height=480)
    r = tracker.measure(pts, (True, True, True), np.random.default_rng(7))
    noisy = pts + np.random.default_rng(7).normal(0.0, 0.5, (3, 2))
    np.testing.assert_allclose(r.points, noisy, rtol=0, atol=1e-12)
    p1, p2, p3 = noisy  # Eq. 6 by the NumPy reference functions
    want = [*spot_centre(p1, p2), led_line_distance(p1, p2, p3), spot_angle(p1, p2)]
    np.testing.assert_allclose(r.s, want, rtol=1e-12)
    np.testing.assert_allclose(image_features(p1, p2, p3), want, rtol=1e-12)
    assert r.valid.all() and r.visible.all()
    held = r.s.copy()
    r2 = tracker.measure(np.vstack([pts[:2], [[700.0, 10.0]]]), (True, True, True), np.random.default_rng(8))
    assert list(r2.visible) == [True, True, False] and list(r2.valid) == [True, True, False, True]
    assert r2.s[2] == held[2] and (r2.points[2] == 0).all()
