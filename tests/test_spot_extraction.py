"""Laser-spot / LED extraction by markers-on vs markers-off differencing (baselines.clamping.spot_extraction)."""

import math

import cv2
import numpy as np
import pytest

from baselines.clamping import spot_extraction as se
from surg_envs.geometry import camera as cam
from surg_envs.sensors import laser_features as lf

H, W = 240, 320
LASER = np.array([255.0, 20.0, 20.0])
LED = np.array([40.0, 255.0, 60.0])


def tissue(rng):
    """A textured, liver-like background (smooth random texture on a red-brown base)."""
    noise = rng.normal(size=(H // 8, W // 8, 3))
    texture = cv2.resize(noise, (W, H), interpolation=cv2.INTER_CUBIC)
    base = np.array([150.0, 70.0, 60.0])
    return np.clip(base + 25.0 * texture, 0, 255)


def add_blob(img, centre_uv, colour, sigma=1.6):
    """Alpha-blend a Gaussian spot centred at ``centre_uv`` (continuous pixel convention)."""
    rows, cols = np.mgrid[0:H, 0:W]
    r2 = (cols + 0.5 - centre_uv[0]) ** 2 + (rows + 0.5 - centre_uv[1]) ** 2
    alpha = np.exp(-0.5 * r2 / sigma**2)[..., None]
    return img * (1 - alpha) + colour * alpha


def image_pair(rng, markers, noise_std=2.0):
    """(on, off) uint8 images with independent sensor noise; markers = [(uv, colour), ...]."""
    background = tissue(rng)
    on = background.copy()
    for uv, colour in markers:
        on = add_blob(on, uv, colour)
    quantise = lambda img: np.clip(img + rng.normal(0, noise_std, img.shape), 0, 255).round().astype(np.uint8)  # noqa: E731
    return quantise(on), quantise(background)


def labelled_points(rng):
    """Random p1, p2, p3 obeying the documented side convention cross(p2 - p1, p3 - p1) < 0."""
    centre = rng.uniform([80, 60], [240, 180])
    phi = rng.uniform(-math.pi, math.pi)
    e = np.array([math.cos(phi), math.sin(phi)])
    half = rng.uniform(10, 30)
    p1, p2 = centre - half * e, centre + half * e
    normal = np.array([e[1], -e[0]])  # cross(e, normal) = -1
    p3 = centre + rng.uniform(-10, 10) * e + rng.uniform(15, 40) * normal
    return np.array([p1, p2, p3])


def test_subpixel_accuracy_and_identification():
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(10):
        pts = labelled_points(rng)
        on, off = image_pair(rng, [(pts[0], LASER), (pts[1], LASER), (pts[2], LED)])
        det = se.extract_spots(on, off)
        assert det.visible.all() and det.n_laser_blobs == 2 and det.n_led_blobs == 1
        errors.append(np.linalg.norm(det.points - pts, axis=1))
        s_true, s_est = lf.image_features(*pts), lf.image_features(*det.points)
        assert abs(lf.wrap_angle(s_est[3] - s_true[3])) < math.radians(1.0)  # p1/p2 not swapped
    errors = np.array(errors)
    assert errors.max() < 0.25, errors.max()  # measured ~0.05 px mean
    assert errors.mean() < 0.1


@pytest.mark.parametrize("tip_height,offset,holds", [(0.01, 0.04, True), (0.02, 0.02, True), (0.05, 0.04, False)])
def test_side_convention_of_the_nominal_geometry(tip_height, offset, holds):
    """Camera 0.15 m above planar tissue looking along the beams (Sec. 2.2's nominal case): cross(p2 - p1,
    p3 - p1) < 0 near the tissue for any roll; far above it and off-axis the tip's parallax can break the rule
    (documented limit: x_led > c h / H), which is why continuity with the previous detection comes first."""
    K = cam.intrinsics(60.0, 640, 480)
    geom = lf.MarkerGeometry(beam_half_spacing=0.005, beam_origin_z=-0.02, led_offset_x=0.004)
    correct = []
    for theta in np.linspace(-3.1, 3.1, 16):
        for direction in np.linspace(0, 2 * math.pi, 8, endpoint=False):
            c, s = math.cos(theta), math.sin(theta)
            tool = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            pos = [offset * math.cos(direction), offset * math.sin(direction), tip_height]
            rays = lf.marker_rays(geom, pos, tool)
            t_hit = -rays.beam_origins[:, 2:] / rays.beam_directions[:, 2:]
            spots = rays.beam_origins + t_hit * rays.beam_directions
            uv, _ = cam.project(np.vstack([spots, rays.led_position]), [0, 0, 0.15], np.eye(3), K)
            p1, p2 = se.order_laser_spots(uv[1], uv[0], uv[2])  # given in the wrong order on purpose
            correct.append(np.allclose([p1, p2], uv[:2]))
            # continuity overrides the LED rule
            q1, q2 = se.order_laser_spots(uv[1], uv[0], uv[2], previous=uv[:2] + 0.5)
            assert np.allclose([q1, q2], uv[:2])
    assert all(correct) == holds


def test_missing_spot_or_led_is_flagged_without_crash():
    rng = np.random.default_rng(1)
    pts = labelled_points(rng)
    full = se.extract_spots(*image_pair(rng, [(pts[0], LASER), (pts[1], LASER), (pts[2], LED)]))
    # LED missing: spots ordered by the previous detection
    det = se.extract_spots(*image_pair(rng, [(pts[1], LASER), (pts[0], LASER)]), previous=full)
    np.testing.assert_array_equal(det.visible, [True, True, False])
    np.testing.assert_allclose(det.points[:2], pts[:2], atol=0.3)
    np.testing.assert_array_equal(det.points[2], [0.0, 0.0])
    # one laser spot missing: the remaining one goes to its nearest previous slot
    det = se.extract_spots(*image_pair(rng, [(pts[1], LASER), (pts[2], LED)]), previous=full)
    np.testing.assert_array_equal(det.visible, [False, True, True])
    np.testing.assert_allclose(det.points[1], pts[1], atol=0.3)
    # nothing at all
    det = se.extract_spots(*image_pair(rng, []))
    assert not det.visible.any() and np.all(det.points == 0.0) and det.n_laser_blobs == 0
    # the features computed from it are flagged invalid, not NaN
    reading = lf.LaserFeatureTracker().measure(det.points, det.visible)
    assert not reading.valid.any() and np.all(np.isfinite(reading.s))


def test_clutter_is_rejected_and_strongest_blobs_kept():
    rng = np.random.default_rng(2)
    pts = labelled_points(rng)
    on, off = image_pair(rng, [(pts[0], LASER), (pts[1], LASER), (pts[2], LED)])
    on = on.copy()
    on[5:60, 5:60] = 255  # a large specular change (area above max_area_px)
    on[200:202, 300:302] = (255, 0, 0)  # a 2x2 laser-coloured speck: above min_area_px, removed by the opening
    det = se.extract_spots(on, off)
    assert det.visible.all() and det.n_laser_blobs == 2 and det.n_led_blobs == 1
    np.testing.assert_allclose(det.points, pts, atol=0.3)


def test_bad_input_raises_clear_errors():
    img = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(ValueError, match="image_off"):
        se.extract_spots(img, np.zeros((H, W), np.uint8))
    with pytest.raises(ValueError, match="shape"):
        se.extract_spots(img, np.zeros((H, W + 1, 3), np.uint8))
    with pytest.raises(ValueError, match="led_side"):
        se.ExtractionSettings(led_side=0)
