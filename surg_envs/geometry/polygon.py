"""Image-space polygons: the region the surgeon outlines on the screen (CleaningSuction-v0, issue 13).

Coordinates are pixels ``(u, v)``: ``u`` along the image width (column), ``v`` along the height (row), the image
covering ``[0, width] x [0, height]``; pixel ``(r, c)`` has its centre at ``(c + 1/2, r + 1/2)``. A polygon is an
``(n, 2)`` array of vertices in order (either orientation), implicitly closed.

* :func:`validate_polygon`: >= 3 finite vertices inside the image, no zero-length edge, not self-intersecting
  (every pair of edges is tested with exact orientation predicates; non-adjacent edges may not touch, adjacent ones
  may only share their common vertex), area at least ``min_area``; a one-line ``ValueError`` naming the polygon and
  the problem otherwise.
* :func:`points_in_polygon` / :func:`polygon_mask`: vectorised even-odd (crossing-number) rule; half-open in ``v``
  so a point is never counted twice where an edge ends.
* :func:`raster_waypoints`: a boustrophedon (raster) sweep at a line spacing, with the polygon cut into cells so
  that concave shapes are swept cell by cell.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["polygon_area", "validate_polygon", "points_in_polygon", "polygon_mask", "raster_waypoints"]

DEFAULT_MIN_AREA = 64.0
"""Smallest accepted polygon area (px^2): an 8 x 8 pixel square."""


def polygon_area(vertices) -> float:
    """Signed area (shoelace formula, px^2): positive when the vertices turn counter-clockwise in ``(u, v)``."""
    p = np.asarray(vertices, dtype=float)
    u, v = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(u, np.roll(v, -1)) - np.dot(np.roll(u, -1), v))


def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Sign of the cross product ``(b - a) x (c - a)`` (-1, 0, 1), vectorised over the leading axes."""
    ab, ac = b - a, c - a
    return np.sign(ab[..., 0] * ac[..., 1] - ab[..., 1] * ac[..., 0])


def _on_segment(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """For collinear ``a, b, c``: whether ``c`` lies on the closed segment ``ab``."""
    return ((np.minimum(a[..., 0], b[..., 0]) <= c[..., 0]) & (c[..., 0] <= np.maximum(a[..., 0], b[..., 0]))
            & (np.minimum(a[..., 1], b[..., 1]) <= c[..., 1]) & (c[..., 1] <= np.maximum(a[..., 1], b[..., 1])))


def segments_intersect(p1, p2, q1, q2) -> np.ndarray:
    """Whether the closed segments ``p1 p2`` and ``q1 q2`` share a point (touching and collinear overlap included);
    vectorised over the leading axes of the ``(..., 2)`` inputs."""
    p1, p2, q1, q2 = (np.asarray(a, dtype=float) for a in (p1, p2, q1, q2))
    d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
    d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
    proper = (d1 * d2 < 0) & (d3 * d4 < 0)
    touch = (((d1 == 0) & _on_segment(q1, q2, p1)) | ((d2 == 0) & _on_segment(q1, q2, p2))
             | ((d3 == 0) & _on_segment(p1, p2, q1)) | ((d4 == 0) & _on_segment(p1, p2, q2)))
    return proper | touch


def _first_self_intersection(p: np.ndarray) -> tuple[int, int] | None:
    """The first pair of edges ``(i, j)``, ``i < j``, that meet other than at a shared vertex (None if simple)."""
    n = len(p)
    a, b = p, np.roll(p, -1, axis=0)  # edge k runs from a[k] to b[k]
    i, j = np.triu_indices(n, k=1)
    adjacent = (j == i + 1) | ((i == 0) & (j == n - 1))
    hit = np.zeros(i.size, dtype=bool)
    far = ~adjacent
    hit[far] = segments_intersect(a[i[far]], b[i[far]], a[j[far]], b[j[far]])
    # adjacent edges share one vertex; they intersect improperly when they fold back onto each other (collinear
    # and overlapping beyond the shared vertex)
    ia, ja = i[adjacent], j[adjacent]
    first, second = np.where(ja == ia + 1, ia, ja), np.where(ja == ia + 1, ja, ia)  # second starts where first ends
    folds = (_orient(a[first], b[first], b[second]) == 0) & (
        np.einsum("ij,ij->i", b[first] - a[first], b[second] - a[second]) < 0)
    hit[adjacent] = folds
    k = np.flatnonzero(hit)
    return (int(i[k[0]]), int(j[k[0]])) if k.size else None


def validate_polygon(vertices, width: int, height: int, *, min_area: float = DEFAULT_MIN_AREA,
                     name: str = "polygon") -> np.ndarray:
    """Return the vertices as a float ``(n, 2)`` array, or raise a one-line ``ValueError`` naming ``name`` and the
    problem: fewer than 3 vertices, not finite, outside ``[0, width] x [0, height]``, a zero-length edge,
    self-intersecting (edges named), or an area below ``min_area`` (px^2, default :data:`DEFAULT_MIN_AREA`)."""
    try:
        p = np.array(vertices, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (n, 2) array of pixel coordinates (u, v), got {vertices!r}") from None
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must be an (n, 2) array of pixel coordinates (u, v), got shape {p.shape}")
    if len(p) < 3:
        raise ValueError(f"{name} must have at least 3 vertices, got {len(p)}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} has non-finite vertices (NaN or inf)")
    outside = (p[:, 0] < 0) | (p[:, 0] > width) | (p[:, 1] < 0) | (p[:, 1] > height)
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        raise ValueError(f"{name} is off the image: vertex {k} {tuple(p[k])} is outside [0, {width}] x [0, {height}]")
    zero = np.all(p == np.roll(p, -1, axis=0), axis=1)
    if zero.any():
        k = int(np.flatnonzero(zero)[0])
        raise ValueError(f"{name} has a zero-length edge: vertices {k} and {(k + 1) % len(p)} coincide at "
                         f"{tuple(p[k])}")
    pair = _first_self_intersection(p)
    if pair is not None:
        i, j = pair
        n = len(p)
        raise ValueError(f"{name} is self-intersecting: edge {i} {tuple(p[i])}-{tuple(p[(i + 1) % n])} meets edge {j} "
                         f"{tuple(p[j])}-{tuple(p[(j + 1) % n])}")
    area = abs(polygon_area(p))
    if not area >= min_area:
        raise ValueError(f"{name} is too small: area {area:.3g} px^2 < min_area {min_area:g} px^2")
    return p


def points_in_polygon(u, v, vertices) -> np.ndarray:
    """Even-odd rule for points ``(u, v)`` (arrays of any broadcastable shape): True inside. One vectorised pass per
    edge; an edge counts a crossing for ``min(v_a, v_b) <= v < max(v_a, v_b)`` (half-open)."""
    p = np.asarray(vertices, dtype=float)
    u, v = np.broadcast_arrays(np.asarray(u, dtype=float), np.asarray(v, dtype=float))
    inside = np.zeros(u.shape, dtype=bool)
    for (ua, va), (ub, vb) in zip(p, np.roll(p, -1, axis=0)):
        if va == vb:
            continue  # horizontal edges never cross a horizontal ray
        straddles = (va <= v) != (vb <= v)
        u_cross = ua + (v - va) * ((ub - ua) / (vb - va))
        inside ^= straddles & (u < u_cross)
    return inside


def polygon_mask(vertices, width: int, height: int) -> np.ndarray:
    """Boolean ``(height, width)`` image: the pixels whose centre is inside the polygon."""
    u = np.arange(width) + 0.5
    v = np.arange(height) + 0.5
    return points_in_polygon(u[None, :], v[:, None], vertices)


def _scanline_intervals(p: np.ndarray, v: float) -> list[tuple[float, float]]:
    """Inside intervals ``[u0, u1]`` of the horizontal line at ``v`` (even-odd, same half-open rule)."""
    a, b = p, np.roll(p, -1, axis=0)
    straddles = (a[:, 1] <= v) != (b[:, 1] <= v)
    a, b = a[straddles], b[straddles]
    us = np.sort(a[:, 0] + (v - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1]))
    pairs = [(float(us[k]), float(us[k + 1])) for k in range(0, len(us) - 1, 2)]
    return [(a, b) for a, b in pairs if b > a]  # a line through a vertex at a v-extreme gives an empty interval


def _cells(lines: list[tuple[float, list[tuple[float, float]]]]) -> list[list[tuple[float, float, float]]]:
    """Group the scanline intervals into boustrophedon cells: an interval continues a cell when it overlaps that
    cell's last interval one-to-one (a split or merge of the sweep starts new cells)."""
    cells: list[list[tuple[float, float, float]]] = []
    active: list[int] = []  # cell index per interval of the previous line
    prev: list[tuple[float, float]] = []
    for v, intervals in lines:
        overlaps = [[k for k, (a, b) in enumerate(prev) if a <= i1 and i0 <= b] for i0, i1 in intervals]
        counts = [sum(k in o for o in overlaps) for k in range(len(prev))]
        now = []
        for (i0, i1), o in zip(intervals, overlaps):
            if len(o) == 1 and counts[o[0]] == 1:
                cell = active[o[0]]
            else:
                cells.append([])
                cell = len(cells) - 1
            cells[cell].append((v, i0, i1))
            now.append(cell)
        active, prev = now, intervals
    return cells


def raster_waypoints(vertices, spacing: float, *, step: float | None = None, inset: float | None = None,
                     direction: str = "horizontal") -> np.ndarray:
    """Boustrophedon waypoints ``(k, 2)`` (px) over a polygon, in visiting order.

    Scanlines are ``spacing`` px apart, centred on the polygon's extent (the first and last lie within
    ``spacing / 2`` of it). Each line's inside intervals are inset by ``inset`` px (default ``spacing / 2``, at most
    half the interval; an interval shorter than that gives its midpoint) and sampled every ``step`` px at most
    (default ``spacing``). Intervals are grouped into cells (:func:`_cells`) and each cell is swept line by line,
    alternating direction; cells are visited in order of their first line. With ``inset > 0`` all waypoints are
    strictly inside the polygon; within a cell, consecutive lines are joined at the same end, so the sweep stays
    inside up to the boundary's curvature between two lines, while the jump from one cell to the next may cross
    outside a concave polygon. ``direction="vertical"`` sweeps columns instead of rows.
    """
    p = np.asarray(vertices, dtype=float)
    if not (isinstance(spacing, (int, float)) and math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing must be a finite number of pixels > 0, got {spacing!r}")
    step = spacing if step is None else step
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step must be a finite number of pixels > 0, got {step!r}")
    inset = 0.5 * spacing if inset is None else inset
    if not (math.isfinite(inset) and inset >= 0):
        raise ValueError(f"inset must be a finite number of pixels >= 0, got {inset!r}")
    if direction not in ("horizontal", "vertical"):
        raise ValueError(f"direction must be 'horizontal' or 'vertical', got {direction!r}")
    if direction == "vertical":
        return raster_waypoints(p[:, ::-1], spacing, step=step, inset=inset)[:, ::-1]
    v_lo, v_hi = float(p[:, 1].min()), float(p[:, 1].max())
    n_lines = max(1, math.ceil((v_hi - v_lo) / spacing))
    v_mid = 0.5 * (v_lo + v_hi)
    lines = [(v, _scanline_intervals(p, v)) for v in v_mid + (np.arange(n_lines) - (n_lines - 1) / 2) * spacing]
    points: list[tuple[float, float]] = []
    for cell in _cells(lines):
        for k, (v, a, b) in enumerate(cell):
            us = _interval_samples(a, b, inset, step)
            points.extend((u, v) for u in (us if k % 2 == 0 else us[::-1]))
    return np.array(points, dtype=float).reshape(-1, 2)


def _interval_samples(a: float, b: float, inset: float, step: float) -> np.ndarray:
    """Samples of ``[a + inset, b - inset]`` at most ``step`` apart, ends included (the midpoint if it is empty)."""
    lo, hi = a + min(inset, 0.5 * (b - a)), b - min(inset, 0.5 * (b - a))
    if hi - lo <= 0:
        return np.array([0.5 * (a + b)])
    return np.linspace(lo, hi, max(2, math.ceil((hi - lo) / step) + 1))
