"""Pinhole camera math in MuJoCo's conventions (pure NumPy, no MuJoCo state).

Conventions, the same as MuJoCo's fixed cameras and ``mujoco.Renderer``:

* ``fovy`` is the **vertical** field of view in degrees; pixels are square, so the horizontal field of view follows
  from the aspect ratio; the principal point is the image centre.
* A camera frame (``data.cam_xpos``, ``data.cam_xmat``) looks along its **-z** axis, with **+y up** and +x to the
  right of the image.
* Image coordinates ``(u, v)`` are continuous pixel coordinates: ``u`` grows to the right, ``v`` grows **downwards**;
  the pixel in row ``i``, column ``j`` of the rendered array covers ``[j, j+1) x [i, i+1)``, so its centre is at
  ``(j + 0.5, i + 0.5)``. The image centre is ``(width / 2, height / 2)``. (An intensity centroid computed from array
  indices must therefore be shifted by +0.5 px to compare with :func:`project`.)

So, for a point ``p_c = R^T (p - cam_pos)`` in the camera frame with depth ``z = -p_c[2] > 0``::

    u = c_x + f * p_c[0] / z        v = c_y - f * p_c[1] / z        f = (height / 2) / tan(fovy / 2)
"""

from __future__ import annotations

import math

import numpy as np

FOVY_RANGE_DEG = (1.0, 179.0)  # open interval
IMAGE_SIZE_RANGE = (16, 4096)  # closed interval, both width and height
DEFAULT_NEAR = 1e-6  # m; points closer to the image plane than this count as behind the camera


def validate_intrinsics(fovy: float, width: int, height: int) -> None:
    """Raise a one-line ``ValueError`` naming the parameter if the camera parameters are unusable.

    ``fovy`` (deg) must lie in the open interval (1, 179); ``width`` and ``height`` must be integers in [16, 4096].
    """
    try:
        fovy_f = float(fovy)
    except (TypeError, ValueError):
        raise ValueError(f"fovy must be a number in degrees, got {fovy!r}") from None
    lo, hi = FOVY_RANGE_DEG
    if not (math.isfinite(fovy_f) and lo < fovy_f < hi):
        raise ValueError(f"fovy must be in ({lo:g}, {hi:g}) deg, got {fovy!r}")
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{name} must be an integer number of pixels, got {value!r}")
        lo_px, hi_px = IMAGE_SIZE_RANGE
        if not lo_px <= int(value) <= hi_px:
            raise ValueError(f"{name} must be in [{lo_px}, {hi_px}] px, got {value!r}")


def focal_length_px(fovy: float, height: int) -> float:
    """Focal length in pixels from MuJoCo's vertical field of view: ``f = (height / 2) / tan(fovy / 2)``."""
    return 0.5 * height / math.tan(math.radians(fovy) / 2.0)


def intrinsics(fovy: float, width: int, height: int) -> np.ndarray:
    """3x3 intrinsic matrix ``K`` of a MuJoCo camera rendered at ``width x height``.

    ``K = [[f, 0, width/2], [0, f, height/2], [0, 0, 1]]`` with ``f`` from :func:`focal_length_px`. ``K`` maps
    *image-convention* rays ``(x, -y, -z)`` of the camera frame (right, down, forward) to pixels.
    """
    validate_intrinsics(fovy, width, height)
    f = focal_length_px(float(fovy), int(height))
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def fovx_deg(fovy: float, width: int, height: int) -> float:
    """Horizontal field of view (deg) implied by MuJoCo's vertical ``fovy`` and square pixels."""
    validate_intrinsics(fovy, width, height)
    return math.degrees(2.0 * math.atan(math.tan(math.radians(fovy) / 2.0) * width / height))


def _as_rotation(cam_xmat) -> np.ndarray:
    mat = np.asarray(cam_xmat, dtype=float)
    if mat.size != 9:
        raise ValueError(f"cam_xmat must have 9 elements (3x3 rotation, row-major like data.cam_xmat), got {mat.shape}")
    return mat.reshape(3, 3)


def world_to_camera(points_world, cam_pos, cam_xmat) -> np.ndarray:
    """Points (N, 3) in the camera frame: ``p_c = R^T (p - cam_pos)`` with ``R = cam_xmat`` (columns = camera axes)."""
    pts = np.atleast_2d(np.asarray(points_world, dtype=float))
    rot = _as_rotation(cam_xmat)
    return (pts - np.asarray(cam_pos, dtype=float).reshape(1, 3)) @ rot


def project(points_world, cam_pos, cam_xmat, K, near: float = DEFAULT_NEAR) -> tuple[np.ndarray, np.ndarray]:
    """Project world points (N, 3) into the image; returns ``(uv (N, 2), in_front (N,) bool)``.

    ``in_front`` is True where the point is at least ``near`` in front of the camera (depth along -z). Points that
    are not in front get ``uv = NaN`` (they have no image); combine ``in_front`` with :func:`in_image` (which is False
    for NaN) before using a projection.
    """
    p_cam = world_to_camera(points_world, cam_pos, cam_xmat)
    K = np.asarray(K, dtype=float)
    depth = -p_cam[:, 2]
    in_front = depth > near
    uv = np.full((p_cam.shape[0], 2), np.nan)
    z = depth[in_front]
    uv[in_front, 0] = K[0, 0] * p_cam[in_front, 0] / z + K[0, 1] * (-p_cam[in_front, 1]) / z + K[0, 2]
    uv[in_front, 1] = K[1, 1] * (-p_cam[in_front, 1]) / z + K[1, 2]
    return uv, in_front


def in_image(uv, width: int, height: int) -> np.ndarray:
    """Boolean mask (N,): the image point lies inside ``[0, width) x [0, height)``; NaN/inf -> False."""
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    with np.errstate(invalid="ignore"):
        inside = (uv[:, 0] >= 0.0) & (uv[:, 0] < width) & (uv[:, 1] >= 0.0) & (uv[:, 1] < height)
    return inside & np.all(np.isfinite(uv), axis=1)


def pixel_rays(uv, cam_pos, cam_xmat, K) -> tuple[np.ndarray, np.ndarray]:
    """Back-project pixels (N, 2) to world rays; returns ``(origin (3,), unit directions (N, 3))``.

    The inverse of :func:`project` up to depth: e.g. to turn a point clicked on the screen into a ray to cast against
    the tissue.
    """
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    K = np.asarray(K, dtype=float)
    y_img = (uv[:, 1] - K[1, 2]) / K[1, 1]
    x_img = (uv[:, 0] - K[0, 2] - K[0, 1] * y_img) / K[0, 0]
    d_cam = np.stack([x_img, -y_img, -np.ones_like(x_img)], axis=1)
    d_world = d_cam @ _as_rotation(cam_xmat).T
    d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
    return np.asarray(cam_pos, dtype=float).copy(), d_world


def look_at_xmat(cam_pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Rotation (3x3, columns = camera x, y, z in world) of a camera at ``cam_pos`` looking at ``target``.

    The camera's -z points at the target and its +y is as close to ``up`` as possible (MuJoCo camera convention).
    Flatten it (``.ravel()``) for an MJCF ``xyaxes``-free comparison with ``data.cam_xmat``.
    """
    forward = np.asarray(target, dtype=float) - np.asarray(cam_pos, dtype=float)
    norm = np.linalg.norm(forward)
    if norm < 1e-12:
        raise ValueError("target must differ from cam_pos")
    z_axis = -forward / norm
    up = np.asarray(up, dtype=float)
    x_axis = np.cross(up, z_axis)
    if np.linalg.norm(x_axis) < 1e-9:
        raise ValueError("up must not be parallel to the viewing direction")
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    return np.stack([x_axis, y_axis, z_axis], axis=1)
