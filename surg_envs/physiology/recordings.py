"""User-supplied recordings: a heart-surface trajectory (``.npz``) and/or an ECG trace, validated and replayed.

Trajectory file (``.npz``), units metres and seconds:

* ``t``: (N,) strictly increasing time stamps, N >= 2;
* either ``poses``: (N, 4, 4) homogeneous matrices of the area of interest in the world frame,
  or ``points``: (N, K, 3) positions of K >= 3 tracked surface points; the pose of each frame is the least-squares
  rigid fit (Kabsch) of the points to their first-frame positions, placed at the first frame's centroid;
* optional ``ventilator_phase``: (N,) in [0, 1);
* optional ``ecg``: (M,) samples in mV with ``ecg_fs`` (Hz), starting at ``t[0]``.

An ECG alone can also be given as ``(samples, fs)`` or a ``.npz``/``.npy`` path (``.npy`` needs ``fs``).
Nothing is resampled or dropped silently: the replay interpolates poses (linear position, normalised-linear
quaternion) at the env's sample times, and ``info`` says where phases came from.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from surg_envs.geometry import se3

MAX_PLAUSIBLE_M = 2.0  # positions beyond 2 m from the origin are not metres (mm given by mistake?)


class RecordingError(ValueError):
    """A malformed recording; the message names the problem."""


@dataclass
class HeartRecording:
    t: np.ndarray  # (N,)
    quat: np.ndarray  # (N, 4)
    pos: np.ndarray  # (N, 3)
    ventilator_phase: np.ndarray | None = None
    ecg: np.ndarray | None = None
    ecg_fs: float | None = None

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated ``(quat, pos)`` at time ``t`` (seconds from the start of the recording), clamped at the
        ends."""
        tt = float(np.clip(t + self.t[0], self.t[0], self.t[-1]))
        k = int(np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, self.t.size - 2))
        a = (tt - self.t[k]) / (self.t[k + 1] - self.t[k])
        q0, q1 = self.quat[k], self.quat[k + 1]
        if q0 @ q1 < 0:
            q1 = -q1
        q = se3.quat_normalize((1 - a) * q0 + a * q1)
        return q, (1 - a) * self.pos[k] + a * self.pos[k + 1]

    def ventilator_phase_at(self, t: float) -> float:
        ph = np.unwrap(self.ventilator_phase * 2 * np.pi) / (2 * np.pi)
        return float(np.mod(np.interp(t + self.t[0], self.t, ph), 1.0))


def _check_times(t, name="t") -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise RecordingError(f"{name} must be a 1-D array of at least 2 time stamps, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise RecordingError(f"{name} contains NaN or inf")
    d = np.diff(t)
    if np.any(d == 0):
        raise RecordingError(f"{name} has duplicate time stamps (first at index {int(np.argmax(d == 0)) + 1})")
    if np.any(d < 0):
        raise RecordingError(f"{name} is not monotonic (first decrease at index {int(np.argmax(d < 0)) + 1})")
    return t


def kabsch(ref: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid transform ``(R, p)`` with ``pts ~ R ref + p`` (Kabsch/Umeyama without scale)."""
    c_ref, c_pts = ref.mean(axis=0), pts.mean(axis=0)
    u, _, vt = np.linalg.svd((pts - c_pts).T @ (ref - c_ref))
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ s @ vt
    return r, c_pts - r @ c_ref


def load_heart_recording(source) -> HeartRecording:
    """Load and validate a trajectory from a path to ``.npz`` or a mapping with the same keys."""
    if isinstance(source, (str, os.PathLike)):
        if not os.path.isfile(source):
            raise RecordingError(f"heart recording file not found: {source}")
        with np.load(source) as f:
            data = {k: f[k] for k in f.files}
    else:
        data = dict(source)
    if "t" not in data:
        raise RecordingError(f"heart recording lacks 't' (time stamps); keys present: {sorted(data)}")
    t = _check_times(data["t"])
    n = t.size
    if "poses" in data:
        poses = np.asarray(data["poses"], dtype=float)
        if poses.shape != (n, 4, 4):
            raise RecordingError(f"'poses' must have shape ({n}, 4, 4), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise RecordingError("'poses' contains NaN or inf")
        r = poses[:, :3, :3]
        if np.abs(np.einsum("nij,nik->njk", r, r) - np.eye(3)).max() > 1e-3:
            raise RecordingError("'poses' rotation blocks are not orthonormal")
        quat, pos = se3.mat_to_quat(r), poses[:, :3, 3]
    elif "points" in data:
        pts = np.asarray(data["points"], dtype=float)
        if pts.ndim != 3 or pts.shape[0] != n or pts.shape[2] != 3:
            raise RecordingError(f"'points' must have shape ({n}, K, 3), got {pts.shape}")
        if pts.shape[1] < 3:
            raise RecordingError(f"'points' needs at least 3 tracked points per frame to fit a pose, got {pts.shape[1]}")
        if not np.all(np.isfinite(pts)):
            raise RecordingError("'points' contains NaN or inf")
        ref = pts[0] - pts[0].mean(axis=0)
        if np.linalg.matrix_rank(ref, tol=1e-6) < 2:
            raise RecordingError("'points' are collinear in the first frame: the pose is not determined")
        rs, ps = zip(*(kabsch(ref, p) for p in pts))
        quat, pos = se3.mat_to_quat(np.array(rs)), np.array(ps)
    else:
        raise RecordingError(f"heart recording needs 'poses' (N,4,4) or 'points' (N,K,3); keys present: {sorted(data)}")
    if np.abs(pos).max() > MAX_PLAUSIBLE_M:
        raise RecordingError(f"positions up to {np.abs(pos).max():.3g} are implausible for metres "
                             f"(limit {MAX_PLAUSIBLE_M} m): convert millimetres to metres")
    vent = None
    if "ventilator_phase" in data:
        vent = np.asarray(data["ventilator_phase"], dtype=float)
        if vent.shape != (n,) or not np.all(np.isfinite(vent)) or vent.min() < 0 or vent.max() >= 1:
            raise RecordingError(f"'ventilator_phase' must be ({n},) finite values in [0, 1)")
    ecg = fs = None
    if "ecg" in data:
        if "ecg_fs" not in data:
            raise RecordingError("'ecg' given without 'ecg_fs' (sampling rate, Hz)")
        ecg, fs = check_ecg(data["ecg"], float(np.asarray(data["ecg_fs"])))
    return HeartRecording(t, quat, pos, vent, ecg, fs)


def check_ecg(samples, fs: float) -> tuple[np.ndarray, float]:
    ecg = np.asarray(samples, dtype=float)
    if not np.isfinite(fs) or fs <= 0:
        raise RecordingError(f"ECG sampling rate must be positive, got {fs}")
    if ecg.ndim != 1 or ecg.size < 2:
        raise RecordingError(f"ECG must be a 1-D array, got shape {ecg.shape}")
    if not np.all(np.isfinite(ecg)):
        raise RecordingError("ECG contains NaN or inf")
    return ecg, float(fs)


def load_ecg(source, fs: float | None = None) -> tuple[np.ndarray, float]:
    """An ECG from ``(samples, fs)``, a ``.npz`` with ``ecg`` and ``fs``, or a ``.npy`` plus ``fs``."""
    if isinstance(source, (str, os.PathLike)):
        if not os.path.isfile(source):
            raise RecordingError(f"ECG file not found: {source}")
        if str(source).endswith(".npz"):
            with np.load(source) as f:
                if "ecg" not in f.files or "fs" not in f.files:
                    raise RecordingError(f"ECG .npz needs 'ecg' and 'fs'; keys present: {sorted(f.files)}")
                return check_ecg(f["ecg"], float(f["fs"]))
        if fs is None:
            raise RecordingError("an ECG .npy file needs its sampling rate: pass ecg_fs")
        return check_ecg(np.load(source), fs)
    if isinstance(source, (tuple, list)) and len(source) == 2 and np.ndim(source[1]) == 0:
        return check_ecg(source[0], float(source[1]))
    if fs is None:
        raise RecordingError("an ECG array needs its sampling rate: pass (samples, fs) or ecg_fs")
    return check_ecg(source, fs)


def phases_from_motion(rec: HeartRecording, times: np.ndarray, warmup_s: float = 4.0,
                       cardiac_refractory_s: float = 0.4, resp_refractory_s: float = 2.0):
    """Estimate ventilator and cardiac phases from the motion itself, causally.

    The displacement is projected on its principal axis over the first ``warmup_s`` seconds. The respiratory
    signal is a causal moving average over 1.2 s, the cardiac signal the residual; a peak of either is accepted
    when it is the maximum of its trailing refractory window and is confirmed one sample later. Each phase is the
    causal ramp ``(t - t_peak) / last_period``. Returns ``(phi_d, phi_h, periods_d, periods_h)`` at ``times``.
    """
    dt = float(np.median(np.diff(times)))
    pos = np.array([rec.pose_at(t)[1] for t in times])
    n_w = max(2, int(warmup_s / dt))
    centred = pos - pos[:n_w].mean(axis=0)
    _, _, vt = np.linalg.svd(centred[:n_w], full_matrices=False)
    s = centred @ vt[0]
    win = max(1, int(1.2 / dt))
    csum = np.concatenate([[0.0], np.cumsum(s)])
    idx = np.arange(s.size)
    lo = np.maximum(0, idx - win + 1)
    resp = (csum[idx + 1] - csum[lo]) / (idx + 1 - lo)
    card = s - resp

    def ramp(sig, refractory):
        ref = max(2, int(refractory / dt))
        peaks = []
        phase = np.zeros(sig.size)
        period = np.full(sig.size, np.nan)
        for n in range(2, sig.size):
            i = n - 1
            if sig[i] > sig[n] and sig[i] >= sig[max(0, i - ref):i + 1].max() and (not peaks or i - peaks[-1] > ref):
                peaks.append(i)
            if len(peaks) >= 2:
                per = (peaks[-1] - peaks[-2]) * dt
                phase[n] = min((n - peaks[-1]) * dt / per, 1 - 1e-9)
                period[n] = per
        return phase, period

    phi_d, per_d = ramp(resp, resp_refractory_s)
    phi_h, per_h = ramp(card, cardiac_refractory_s)
    return phi_d, phi_h, per_d, per_h
