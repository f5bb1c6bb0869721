"""Image-space polygon checks, even-odd point test and boustrophedon waypoints (issue 13)."""

import math

import numpy as np
import pytest

from surg_envs.geometry.polygon import (points_in_polygon, polygon_area, polygon_mask, raster_waypoints,
                                        segments_intersect, validate_polygon)

W, H = 640, 480
SQUARE = [(100, 100), (300, 100), (300, 250), (100, 250)]
CONVEX = [(320, 60), (460, 140), (430, 330), (250, 380), (180, 200)]
CONCAVE_U = [(100, 100), (400, 100), (400, 400), (320, 400), (320, 180), (180, 180), (180, 400), (100, 400)]
CONCAVE_L = [(50, 50), (250, 50), (250, 120), (120, 120), (120, 300), (50, 300)]


@pytest.mark.parametrize("poly", [SQUARE, CONVEX, CONCAVE_U, CONCAVE_L, SQUARE[::-1]])
def test_convex_and_concave_polygons_are_accepted(poly):
    p = validate_polygon(poly, W, H)
    assert p.shape == (len(poly), 2) and p.dtype == float


@pytest.mark.parametrize("poly, match", [
    ([(100, 100), (300, 300), (300, 100), (100, 300)], r"outline is self-intersecting: edge 0 .* edge 2"),  # bowtie
    ([(100, 100), (700, 100), (300, 300)], r"outline is off the image: vertex 1"),
    ([(100, 100), (200, -1), (300, 300)], r"outline is off the image"),
    ([(100, 100), (105, 100), (105, 105), (100, 105)], r"outline is too small"),
    ([(100, 100), (200, 100)], r"outline must have at least 3 vertices"),
    ([(100, 100), (200, math.nan), (300, 300)], r"outline has non-finite"),
    ([(100, 100), (200, 100), (200, 100), (150, 200)], r"outline has a zero-length edge"),
    ([(100, 100), (300, 100), (200, 100), (200, 300)], r"outline is self-intersecting"),  # edge folds back
    ([(100, 100), (300, 100), (300, 300), (200, 100), (100, 300)], r"outline is self-intersecting"),  # vertex touch
    ([[1, 2, 3]], r"outline must be an \(n, 2\) array"),
])
def test_bad_polygons_are_rejected_with_a_named_one_line_error(poly, match):
    with pytest.raises(ValueError, match=match) as err:
        validate_polygon(poly, W, H, name="outline")
    assert "\n" not in str(err.value)


def test_min_area_is_configurable():
    tiny = [(100, 100), (105, 100), (105, 105), (100, 105)]
    assert validate_polygon(tiny, W, H, min_area=10).shape == (4, 2)


def test_segment_intersection_cases():
    assert segments_intersect((0, 0), (2, 2), (0, 2), (2, 0))  # proper cross
    assert segments_intersect((0, 0), (2, 0), (1, 0), (3, 0))  # collinear overlap
    assert segments_intersect((0, 0), (2, 0), (2, 0), (3, 5))  # touching at an end
    assert not segments_intersect((0, 0), (2, 0), (3, 0), (4, 0))  # collinear, disjoint
    assert not segments_intersect((0, 0), (2, 2), (1, 0), (3, 2))  # parallel


def test_area_and_point_in_polygon():
    assert abs(polygon_area(SQUARE)) == pytest.approx(200 * 150)
    assert polygon_area(SQUARE) == -polygon_area(SQUARE[::-1])
    mask = polygon_mask(SQUARE, W, H)
    assert mask.shape == (H, W) and mask.sum() == 200 * 150
    u_mask = polygon_mask(CONCAVE_U, W, H)
    assert u_mask.sum() == pytest.approx(abs(polygon_area(CONCAVE_U)), rel=0.01)
    assert points_in_polygon(250, 300, CONCAVE_U) == np.False_  # in the notch
    assert points_in_polygon(140, 300, CONCAVE_U) == np.True_  # in a leg
    pts = points_in_polygon(np.array([150.0, 350.0, 50.0]), np.array([150.0, 150.0, 150.0]), SQUARE)
    assert pts.tolist() == [True, False, False]


def _distance_to_polyline(points, path):
    """Distance of each point to the polyline through ``path``."""
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(np.einsum("pkd,kd->pk", points[:, None, :] - a[None], ab) / np.maximum((ab**2).sum(1), 1e-12), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1)


@pytest.mark.parametrize("poly", [SQUARE, CONVEX, CONCAVE_U, CONCAVE_L])
@pytest.mark.parametrize("spacing", [12.0, 25.0])
@pytest.mark.parametrize("direction", ["horizontal", "vertical"])
def test_raster_waypoints_are_inside_and_cover_the_polygon(poly, spacing, direction):
    wp = raster_waypoints(poly, spacing, direction=direction)
    assert wp.ndim == 2 and wp.shape[1] == 2 and len(wp) > 4
    assert points_in_polygon(wp[:, 0], wp[:, 1], poly).all()
    # every pixel of the polygon is within one spacing of the sweep path, and within one spacing of a waypoint
    mask = polygon_mask(poly, W, H)
    rows, cols = np.nonzero(mask)
    pix = np.stack([cols + 0.5, rows + 0.5], axis=1)[:: max(1, len(rows) // 600)]
    assert _distance_to_polyline(pix, wp).max() <= spacing
    nearest = np.linalg.norm(pix[:, None, :] - wp[None], axis=2).min(axis=1)
    assert nearest.max() <= spacing
    # consecutive scanlines are one spacing apart, in a boustrophedon order
    axis = 1 if direction == "horizontal" else 0
    levels = np.unique(wp[:, axis])
    assert np.allclose(np.diff(levels), spacing)


def test_raster_is_a_boustrophedon_on_a_rectangle():
    wp = raster_waypoints(SQUARE, 50.0, step=1000.0)
    # 3 lines (150 px / 50), each swept once, alternating direction; inset half a spacing from the sides
    assert wp.tolist() == [[125.0, 125.0], [275.0, 125.0], [275.0, 175.0], [125.0, 175.0],
                           [125.0, 225.0], [275.0, 225.0]]


def test_concave_polygon_is_swept_cell_by_cell():
    wp = raster_waypoints(CONCAVE_U, 20.0, step=1000.0)
    # the two legs below the notch are separate cells: no jump across the notch except between cells
    crossings = [k for k in range(len(wp) - 1)
                 if not points_in_polygon(*(0.5 * (wp[k] + wp[k + 1])), CONCAVE_U)]
    assert len(crossings) <= 2


@pytest.mark.parametrize("kwargs, match", [({"spacing": 0.0}, "spacing"), ({"spacing": math.inf}, "spacing"),
                                           ({"spacing": 10.0, "step": -1.0}, "step"),
                                           ({"spacing": 10.0, "direction": "diagonal"}, "direction")])
def test_raster_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        raster_waypoints(SQUARE, **kwargs)


def test_rays_through_vertices_are_counted_once():
    diamond = [(300.5, 100.5), (400.5, 200.5), (300.5, 300.5), (200.5, 200.5)]
    assert points_in_polygon(300.5, 200.5, diamond)  # the ray passes through the vertex (400.5, 200.5)
    assert points_in_polygon(210.5, 200.5, diamond)
    assert not points_in_polygon(150.5, 200.5, diamond) and not points_in_polygon(450.5, 200.5, diamond)
    assert polygon_mask(diamond, W, H)[200].sum() == 200  # the row through both side vertices: u in (200.5, 400.5)


def test_a_triangle_folded_onto_itself_is_self_intersecting():
    with pytest.raises(ValueError, match="self-intersecting"):
        validate_polygon([(100, 100), (300, 100), (200, 100)], W, H, min_area=0.0)
