"""A target frame from a few tracked points on the heart surface, robust to their non-rigid deformation.

A rigid (Kabsch) fit of 3-4 points a few millimetres apart that also deform by 2-3 mm swings the orientation by
tens of degrees from frame to frame: the in-plane rotation is decided by point motions as large as the point
spacing. What a surgeon aims at is the surface: its position and its normal. So, per frame:

1. position: a chosen point, or the centroid of the points (``point_index=None``);
2. normal: least-squares plane through the points (SVD of the centred points: the right singular vector of the
   smallest singular value), signed to point towards ``instrument_dir`` (the instrument side, outward);
3. in-plane axes: ``x = normalise(ref - (ref . n) n)`` with a fixed world ``reference_dir``, ``y = n x x``, so
   the frame does not twist with the deformation (the twist of the heart is not observable from such points);
4. temporal regularisation: first-order low-pass on SO(3),
   ``R_f[k] = R_f[k-1] exp(a log(R_f[k-1]^T R[k]))``, ``a = 1 - exp(-dt / tau)`` (time constant ``tau``;
   ``tau = 0`` disables it). It attenuates a component at frequency ``f`` by ``1 / sqrt(1 + (2 pi f tau)^2)`` and
   delays slow motion by ``tau``. The default 0.2 s keeps breathing's tilt (0.2 Hz: 0.97 of it) and 0.55 of the
   heartbeat's (1.2 Hz), and cuts the tilt noise of 4 points 4 mm apart with 0.1 mm tracker noise and 2-3 mm
   deformation from ~5 deg to ~0.9 deg per 25 Hz frame (RMS; Kabsch: 7-9 deg); the position is not filtered;
5. residual non-rigid deformation: RMS distance of the points from the rigid (Kabsch) fit of their mean shape
   (``deformation_rms``), and RMS distance from the fitted plane (``plane_rms``).

``method="kabsch"`` gives the rigid fit's orientation instead (relative to the reference shape, which is placed
in the world by the first frame's plane frame, so both methods agree at the first frame), for comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from surg_envs.geometry.se3 import exp_so3, log_so3, mat_rotation_angle

METHODS = ("plane", "kabsch")


def kabsch(ref: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid transform ``(R, p)`` with ``pts ~ R ref + p`` (Kabsch/Umeyama without scale)."""
    c_ref, c_pts = ref.mean(axis=0), pts.mean(axis=0)
    u, _, vt = np.linalg.svd((pts - c_pts).T @ (ref - c_ref))
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ s @ vt
    return r, c_pts - r @ c_ref


def plane_fit(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 2 for every frame: ``(centroid (T, 3), unit normal (T, 3), RMS distance to the plane (T,))``. The
    normal's sign is arbitrary here (``orient_normals``)."""
    c = points.mean(axis=1)
    _, sv, vt = np.linalg.svd(points - c[:, None, :], full_matrices=False)
    n = vt[:, -1, :]
    return c, n, sv[:, -1] / np.sqrt(points.shape[1])


def orient_normals(normals: np.ndarray, instrument_dir) -> np.ndarray:
    """Flip each normal so that ``n . instrument_dir > 0`` (outward, towards the instrument)."""
    d = np.asarray(instrument_dir, dtype=float)
    s = np.sign(normals @ d)
    return normals * np.where(s == 0, 1.0, s)[:, None]


def frames_from_normals(normals: np.ndarray, reference_dir) -> np.ndarray:
    """Step 3: rotations ``[x y n]`` with ``x`` the projection of ``reference_dir`` onto each plane."""
    ref = np.asarray(reference_dir, dtype=float)
    x = ref - (normals @ ref)[:, None] * normals
    nx = np.linalg.norm(x, axis=1)
    if np.any(nx < 1e-3 * np.linalg.norm(ref)):
        raise ValueError("reference_dir is (nearly) parallel to the surface normal: choose another in-plane "
                         "reference direction")
    x /= nx[:, None]
    y = np.cross(normals, x)
    return np.stack([x, y, normals], axis=-1)


def lowpass_rotations(rot: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Step 4: ``R_f[k] = R_f[k-1] exp(a log(R_f[k-1]^T R[k]))``, ``a = 1 - exp(-dt / tau)``; causal,
    ``R_f[0] = R[0]``."""
    if tau <= 0:
        return rot.copy()
    a = 1.0 - np.exp(-dt / tau)
    out = np.empty_like(rot)
    out[0] = rot[0]
    for k in range(1, rot.shape[0]):
        out[k] = out[k - 1] @ exp_so3(a * log_so3(out[k - 1].T @ rot[k]))
    return out


def rigid_residual_rms(points: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Step 5: per-frame RMS distance of the points from the Kabsch fit of ``reference`` (default: the mean
    shape, each frame first aligned to frame 0, then averaged)."""
    if reference is None:
        base = points[0] - points[0].mean(axis=0)
        aligned = []
        for p in points:
            r, t = kabsch(p, base)
            aligned.append(p @ r.T + t)
        reference = np.mean(aligned, axis=0)
    out = np.empty(points.shape[0])
    for k, p in enumerate(points):
        r, t = kabsch(reference, p)
        out[k] = np.sqrt(np.mean(np.sum((p - (reference @ r.T + t)) ** 2, axis=1)))
    return out


def kabsch_rotations(points: np.ndarray, r_first: np.ndarray) -> np.ndarray:
    """Rigid-fit orientations ``R_k R_0^T r_first`` relative to the first frame's points (the recordings
    loader's choice), placed so that frame 0 has orientation ``r_first``."""
    ref = points[0] - points[0].mean(axis=0)
    return np.array([kabsch(ref, p)[0] @ r_first for p in points])


@dataclass
class SurfaceFrames:
    """Target frames: ``position`` (T, 3), ``rotation`` (T, 3, 3) with ``rotation[:, :, 2]`` the outward normal,
    ``normal`` (T, 3) the unfiltered plane normal, ``deformation_rms`` and ``plane_rms`` (T,) in metres,
    ``method`` and ``time_constant_s`` as used."""

    position: np.ndarray
    rotation: np.ndarray
    normal: np.ndarray
    deformation_rms: np.ndarray
    plane_rms: np.ndarray
    method: str
    time_constant_s: float


def surface_frames(points, dt: float, point_index: int | None = None, instrument_dir=(0.0, 0.0, 1.0),
                   reference_dir=(1.0, 0.0, 0.0), time_constant_s: float = 0.2,
                   method: str = "plane") -> SurfaceFrames:
    """Target frames from tracked points (steps 1-5 of the module docstring).

    Args:
        points: (T, K, 3) positions of K >= 3 points, not collinear. dt: frame spacing (s).
        point_index: the point the target sits on, or None for the centroid.
        instrument_dir: a world direction pointing from the surface towards the instrument side.
        reference_dir: world direction whose projection on the surface gives the frame's x axis.
        time_constant_s: rotation low-pass time constant (0: none). method: ``"plane"`` or ``"kabsch"``.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[1] < 3:
        raise ValueError(f"points must have shape (T, K >= 3, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (NaN or inf found)")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not dt > 0 or time_constant_s < 0:
        raise ValueError(f"dt must be > 0 and time_constant_s >= 0, got {dt}, {time_constant_s}")
    if point_index is not None and not 0 <= point_index < pts.shape[1]:
        raise ValueError(f"point_index must be in [0, {pts.shape[1] - 1}] or None, got {point_index}")
    centroid, n, plane_rms = plane_fit(pts)
    spread = np.linalg.svd(pts - centroid[:, None, :], compute_uv=False)
    if np.any(spread[:, 1] < 1e-6 * np.maximum(spread[:, 0], 1e-300)):
        raise ValueError("points are collinear in some frame: the surface orientation is not determined")
    n = orient_normals(n, instrument_dir)
    rot = frames_from_normals(n, reference_dir)
    if method == "kabsch":
        rot = kabsch_rotations(pts, rot[0])
    rot = lowpass_rotations(rot, dt, time_constant_s)
    pos = centroid if point_index is None else pts[:, point_index]
    return SurfaceFrames(pos, rot, n, rigid_residual_rms(pts), plane_rms, method, float(time_constant_s))


def orientation_jitter(rot: np.ndarray) -> np.ndarray:
    """Frame-to-frame rotation angles (rad), ``angle(R[k]^T R[k+1])``."""
    return mat_rotation_angle(rot[:-1], rot[1:])
