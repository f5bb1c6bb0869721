"""Laser-spot and LED extraction from endoscope images, as in Krupa et al. Sec. 2.1 (OpenCV).

"Robust extraction of the optical marker images can be obtained by comparing an image with and without the markers
on": :func:`extract_spots` takes an RGB image with the markers on and one with them off (uint8, H x W x 3, as
``mujoco.Renderer`` returns them) and:

1. ``absdiff`` of the two images, the largest channel difference per pixel (so a red spot on red tissue, which
   mostly *darkens* green and blue, is found as well as one that brightens red);
2. ``threshold`` it, then a morphological opening (``open_kernel_px``) to drop isolated noisy pixels;
3. ``connectedComponentsWithStats``; components outside ``[min_area_px, max_area_px]`` are rejected;
4. each component's centroid is the difference-weighted mean of its pixels (sub-pixel), reported in the continuous
   pixel convention of :mod:`surg_envs.geometry.camera` (pixel ``(row i, col j)`` centre at ``(j + 0.5, i + 0.5)``);
5. **identification by colour**: each component is labelled laser or LED by the nearest reference colour
   (``laser_rgb`` / ``led_rgb``, compared as chromaticity ``rgb / sum``) of its mean colour in the markers-on image;
   the two strongest laser components are the spots and the strongest LED component is ``p3``;
6. **which spot is p1** (beam at ``-b y_c``) and which is p2 (``+b y_c``), in this order of preference:
   (a) continuity: when a ``previous`` detection with both spots is given, the assignment that moves the spots
   least (robust at video rate); (b) geometry, using the LED: with the camera looking roughly along the beams (the
   laparoscope and the instrument both look into the abdomen), beam 1, beam 2 and the LED (on ``+x_c``) appear with
   ``cross(p2 - p1, p3 - p1) < 0`` in ``(u, v)`` (``led_side = -1``; +1 for a camera facing the instrument). The
   rule holds while the LED's offset ``x_led`` outweighs the parallax of the tip off the tissue, roughly
   ``x_led > c h / H`` (``h`` tip-to-tissue, ``H`` camera-to-tissue distance, ``c`` the camera's distance from the
   beams' plane): always near the clamping pose, not necessarily far above the tissue, hence (a) first;
   (c) without LED or history, increasing ``u``.

Missing markers are flagged in ``visible`` (their ``points`` rows are 0); nothing raises for an empty or a
cluttered image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class ExtractionSettings:
    """``threshold``: min per-pixel difference (0-255 levels); ``open_kernel_px``: side of the elliptic opening
    kernel (0 or 1: none); blob area limits in pixels; ``weight_floor`` (levels, above the sensor noise of the
    difference) and ``centroid_margin_px`` for the centroid (step 4); reference marker colours (RGB); ``led_side`` see module doc."""

    threshold: float = 40.0
    open_kernel_px: int = 3
    min_area_px: int = 3
    max_area_px: int = 2000
    laser_rgb: tuple = (255, 0, 0)
    led_rgb: tuple = (0, 255, 0)
    led_side: int = -1
    weight_floor: float = 8.0
    centroid_margin_px: int = 2

    def __post_init__(self):
        if not 0.0 < self.threshold < 255.0:
            raise ValueError(f"threshold must be in (0, 255) levels, got {self.threshold!r}")
        if self.led_side not in (-1, 1):
            raise ValueError(f"led_side must be -1 or +1, got {self.led_side!r}")
        if not 1 <= self.min_area_px <= self.max_area_px:
            raise ValueError("min_area_px must be >= 1 and <= max_area_px")


@dataclass(frozen=True)
class Blob:
    """One connected component of the difference image."""

    centroid: np.ndarray  # (u, v) px, continuous convention
    area: int
    weight: float  # summed difference
    mean_rgb: np.ndarray  # mean colour in the markers-on image


@dataclass(frozen=True)
class SpotDetections:
    """``points`` (3, 2) = (p1, p2, p3) in px (0 where missing), ``visible`` (3,), and the counts of components
    labelled laser / LED (more than 2 / 1 means clutter was dropped)."""

    points: np.ndarray
    visible: np.ndarray
    n_laser_blobs: int
    n_led_blobs: int


def _check_pair(image_on, image_off) -> None:
    for name, img in (("image_on", image_on), ("image_off", image_off)):
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"{name} must be a uint8 H x W x 3 RGB image, got {img.dtype} {img.shape}")
    if image_on.shape != image_off.shape:
        raise ValueError(f"image_on and image_off differ in shape: {image_on.shape} vs {image_off.shape}")


def difference_image(image_on, image_off) -> np.ndarray:
    """Per-pixel largest channel of ``|on - off|`` (uint8, H x W)."""
    _check_pair(image_on, image_off)
    return cv2.absdiff(image_on, image_off).max(axis=2)


def marker_mask(difference, settings: ExtractionSettings = ExtractionSettings()) -> np.ndarray:
    """Binary mask (uint8 0/255) of the thresholded, opened difference image."""
    _, mask = cv2.threshold(difference, settings.threshold, 255, cv2.THRESH_BINARY)
    if settings.open_kernel_px > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (settings.open_kernel_px,) * 2)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    return mask


def _coverage(on, off, difference, inside) -> np.ndarray:
    """Per-pixel marker coverage ``a`` in [0, 1] under the blending model ``on = (1 - a) off + a c``, with the
    marker colour ``c`` taken at the component's strongest pixel: ``a = (on - off).(c - off) / |c - off|^2``.
    Weighting by coverage rather than by raw difference removes the bias of a textured background."""
    on, off = on.astype(np.float64), off.astype(np.float64)
    peak = np.unravel_index(np.argmax(np.where(inside, difference.astype(np.int32), -1)), difference.shape)
    colour = on[peak]
    contrast = colour - off
    denom = np.maximum((contrast * contrast).sum(axis=2), 1e-9)
    return np.clip(((on - off) * contrast).sum(axis=2) / denom, 0.0, 1.0)


def find_blobs(mask, difference, image_on, image_off, settings: ExtractionSettings = ExtractionSettings()) -> list[Blob]:
    """Connected components of ``mask`` within the area limits, with difference-weighted sub-pixel centroids."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    blobs = []
    weights_img = np.maximum(difference.astype(np.float64) - settings.weight_floor, 0.0)
    pad = settings.centroid_margin_px
    height, width = difference.shape
    kernel = np.ones((2 * pad + 1, 2 * pad + 1), np.uint8)
    for label in range(1, count):
        area = int(stats[label, cv2.CC_STAT_AREA])
        if not settings.min_area_px <= area <= settings.max_area_px:
            continue
        x0 = max(int(stats[label, cv2.CC_STAT_LEFT]) - pad, 0)
        y0 = max(int(stats[label, cv2.CC_STAT_TOP]) - pad, 0)
        x1 = min(int(stats[label, cv2.CC_STAT_LEFT] + stats[label, cv2.CC_STAT_WIDTH]) + pad, width)
        y1 = min(int(stats[label, cv2.CC_STAT_TOP] + stats[label, cv2.CC_STAT_HEIGHT]) + pad, height)
        inside = labels[y0:y1, x0:x1] == label
        # the component grown by `pad` px, so the sub-threshold tails count too (no truncation bias)
        grown = cv2.dilate(inside.astype(np.uint8), kernel).astype(bool) if pad > 0 else inside
        grown &= (labels[y0:y1, x0:x1] == 0) | inside
        weights = _coverage(image_on[y0:y1, x0:x1], image_off[y0:y1, x0:x1], difference[y0:y1, x0:x1], inside)
        weights *= grown & (weights_img[y0:y1, x0:x1] > 0.0)
        total = float(weights.sum())
        if total <= 0.0:
            continue
        rows, cols = np.mgrid[y0:y1, x0:x1]
        centroid = np.array([(weights * cols).sum() / total + 0.5, (weights * rows).sum() / total + 0.5])
        colour = image_on[y0:y1, x0:x1][inside].reshape(-1, 3).mean(axis=0)
        blobs.append(Blob(centroid, area, total, colour))
    return blobs


def _chromaticity(rgb) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=float)
    return rgb / max(float(rgb.sum()), 1e-9)


def classify_blobs(blobs, settings: ExtractionSettings = ExtractionSettings()) -> tuple[list[Blob], list[Blob]]:
    """Split blobs into (laser, LED) by the nearest reference chromaticity; each list strongest first."""
    laser_c, led_c = _chromaticity(settings.laser_rgb), _chromaticity(settings.led_rgb)
    lasers, leds = [], []
    for blob in blobs:
        c = _chromaticity(blob.mean_rgb)
        (lasers if np.linalg.norm(c - laser_c) <= np.linalg.norm(c - led_c) else leds).append(blob)
    key = lambda b: -b.weight  # noqa: E731
    return sorted(lasers, key=key), sorted(leds, key=key)


def order_laser_spots(pa, pb, led=None, led_side: int = -1, previous=None) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(p1, p2)`` from two unlabelled spots (see module doc, step 6: ``previous`` (2, 2) first, then the
    LED side, then ``u``)."""
    pa, pb = np.asarray(pa, dtype=float), np.asarray(pb, dtype=float)
    if previous is not None:
        q1, q2 = np.asarray(previous[0], dtype=float), np.asarray(previous[1], dtype=float)
        keep = np.linalg.norm(pa - q1) + np.linalg.norm(pb - q2)
        swap = np.linalg.norm(pb - q1) + np.linalg.norm(pa - q2)
        return (pa, pb) if keep <= swap else (pb, pa)
    if led is not None:
        e, w = pb - pa, np.asarray(led, dtype=float) - pa
        cross = e[0] * w[1] - e[1] * w[0]
        return (pa, pb) if cross * led_side > 0 else (pb, pa)
    return (pa, pb) if pa[0] <= pb[0] else (pb, pa)


def extract_spots(
    image_on, image_off, settings: ExtractionSettings = ExtractionSettings(), previous: SpotDetections | None = None
) -> SpotDetections:
    """Image positions of the two laser spots and the LED from a markers-on / markers-off image pair."""
    difference = difference_image(image_on, image_off)
    blobs = find_blobs(marker_mask(difference, settings), difference, image_on, image_off, settings)
    lasers, leds = classify_blobs(blobs, settings)
    points = np.zeros((3, 2))
    visible = np.zeros(3, dtype=bool)
    if leds:
        points[2], visible[2] = leds[0].centroid, True
    prev_pts = None
    if previous is not None and previous.visible[:2].all():
        prev_pts = previous.points[:2]
    if len(lasers) >= 2:
        p1, p2 = order_laser_spots(
            lasers[0].centroid, lasers[1].centroid, points[2] if visible[2] else None, settings.led_side, prev_pts
        )
        points[0], points[1] = p1, p2
        visible[:2] = True
    elif len(lasers) == 1:
        slot = 0
        if previous is not None and previous.visible[:2].any():
            dist = [
                np.linalg.norm(lasers[0].centroid - previous.points[k]) if previous.visible[k] else np.inf for k in (0, 1)
            ]
            slot = int(np.argmin(dist))
        points[slot], visible[slot] = lasers[0].centroid, True
    return SpotDetections(points, visible, len(lasers), len(leds))
