"""User-supplied recordings: a heart-surface trajectory (``.npz``) and/or an ECG trace, validated and replayed.

Trajectory file (``.npz``), units metres and seconds:

* ``t``: (N,) strictly increasing time stamps, N >= 2;
* either ``poses``: (N, 4, 4) homogeneous matrices of the area of interest in the world frame,
  or ``points``: (N, K, 3) positions of K >= 3 tracked surface points; the pose of each frame is the least-squares
  rigid fit (Kabsch) of the points to their first-frame positions, placed at the first frame's centroid;
* optional ``ventilator_phase``: (N,) in [0, 1);
* optional ``ecg``: (M,) samples in mV with ``ecg_fs`` (Hz; ``fs`` accepted as an alias), starting at ``t[0]``.

An ECG alone can also be given as ``(samples, fs)`` or a ``.npz`` (``ecg`` and ``ecg_fs``, alias ``fs``) or
``.npy`` path (``.npy`` needs ``ecg_fs``). Nothing is resampled or dropped silently: the replay interpolates
poses at the env's sample times (``replay="linear"``: linear position, normalised-linear quaternion, whose
derivatives jump at every frame; ``replay="spline"``: the C2 spline of ``smooth_replay.py`` with analytic twist
and acceleration), and ``info`` says where phases came from.

Refused, each with a one-line ``ValueError`` naming the file: missing, empty or unreadable files, an ``.npy``
where an ``.npz`` is expected, other formats; time stamps not in seconds (median spacing outside 1 ms - 1 s),
gaps longer than ``MAX_GAP_S``, recordings shorter than two cardiac cycles, positions implausible for metres,
sampling rates that conflict (file vs ``ecg_fs``, ``ecg_fs`` vs ``fs``).
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass

import numpy as np

from surg_envs.geometry import se3
from surg_envs.physiology.smooth_replay import END_MODES, SmoothReplay
from surg_envs.physiology.surface_frame import kabsch, surface_frames

MAX_PLAUSIBLE_M = 2.0  # positions beyond 2 m from the origin are not metres (mm given by mistake?)
DT_RANGE_S = (1e-3, 1.0)  # plausible median spacing of time stamps in seconds (outside: ms or minutes?)
MAX_GAP_S = 0.5  # a longer interval between two frames is a gap in the recording
ECG_PP_RANGE_MV = (0.05, 50.0)  # plausible robust peak-to-peak of an ECG in millivolts
RATE_KEYS = ("ecg_fs", "fs")  # the ECG sampling-rate key in either file; "fs" is the old ECG-file name
REPLAYS = ("linear", "spline")
FRAMES = ("kabsch", "plane")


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
    spline: SmoothReplay | None = None  # the C2 replay (``replay="spline"``), else piecewise-linear
    deformation_rms: np.ndarray | None = None  # (N,) residual non-rigid deformation of tracked points (m)
    frame: str = "poses"  # "poses", or how the pose came from points: "kabsch" or "plane"

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def end_mode(self) -> str:
        return "end" if self.spline is None else self.spline.end_mode

    def _spline_time(self, t: float) -> float:
        # "end": the env stops at the duration; a sensing delay may ask before the start: hold the first frame
        return float(np.clip(t, 0.0, self.duration)) if self.spline.end_mode == "end" else float(t)

    def pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated ``(quat, pos)`` at time ``t`` (seconds from the start of the recording): the C2 spline
        replay if there is one, else linear position and normalised-linear quaternion, clamped at the ends."""
        if self.spline is not None:
            st = self.spline.evaluate(self._spline_time(t))
            return st.quat[0], st.pos[0]
        tt = float(np.clip(t + self.t[0], self.t[0], self.t[-1]))
        k = int(np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, self.t.size - 2))
        a = (tt - self.t[k]) / (self.t[k + 1] - self.t[k])
        q0, q1 = self.quat[k], self.quat[k + 1]
        if q0 @ q1 < 0:
            q1 = -q1
        q = se3.quat_normalize((1 - a) * q0 + a * q1)
        return q, (1 - a) * self.pos[k] + a * self.pos[k + 1]

    def twist_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Twist ``T_h^{0,0}`` and its derivative from the spline's analytic derivatives (spline replay only)."""
        st = self.spline.evaluate(self._spline_time(t))
        p, v, a, w, al = st.pos[0], st.lin_vel[0], st.lin_acc[0], st.ang_vel[0], st.ang_acc[0]
        return se3.twist_from_motion(p, v, w), se3.twist_dot_from_motion(p, v, a, w, al)

    def ventilator_phase_at(self, t: float) -> float:
        if self.spline is not None and self.spline.end_mode == "loop":
            t = float(np.mod(t, self.spline.period))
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
    med = float(np.median(d))
    if not DT_RANGE_S[0] <= med <= DT_RANGE_S[1]:
        raise RecordingError(f"{name} is not in seconds: median spacing {med:.4g} outside "
                             f"[{DT_RANGE_S[0]:g}, {DT_RANGE_S[1]:g}] s (milliseconds given?)")
    return t


def _check_span(t: np.ndarray, max_gap_s: float | None, min_duration_s: float) -> None:
    d = np.diff(t)
    if max_gap_s is not None and d.max() > max_gap_s:
        k = int(np.argmax(d))
        raise RecordingError(f"t has a gap of {d[k]:.3g} s after {t[k] - t[0]:.3g} s (longest allowed "
                             f"{max_gap_s:g} s): split the recording or fill the gap")
    if t[-1] - t[0] < min_duration_s:
        raise RecordingError(f"recording lasts {t[-1] - t[0]:.3g} s, shorter than two cardiac cycles "
                             f"({min_duration_s:.3g} s)")


def _read_npz(path, what: str) -> dict:
    """The arrays of an ``.npz`` file, or a one-line RecordingError naming the file."""
    if not os.path.isfile(path):
        raise RecordingError(f"{what} file not found: {path}")
    if os.path.getsize(path) == 0:
        raise RecordingError(f"{what} file {path} is empty (0 bytes)")
    try:
        f = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise RecordingError(f"{what} file {path} is not a readable .npz archive ({msg})") from None
    if not isinstance(f, np.lib.npyio.NpzFile):
        raise RecordingError(f"{what} file {path} is a single .npy array, expected an .npz archive with named "
                             f"arrays")
    with f:
        return {k: f[k] for k in f.files}


def _rate(data: dict, where: str) -> float | None:
    """The ECG sampling rate under ``ecg_fs`` or its alias ``fs`` (both: they must agree)."""
    vals = {k: float(np.asarray(data[k])) for k in RATE_KEYS if k in data}
    if len(set(vals.values())) > 1:
        raise RecordingError(f"{where}: conflicting sampling rates {vals} (give one, 'ecg_fs')")
    return next(iter(vals.values()), None)


def load_heart_recording(source, *, replay: str = "linear", end_mode: str = "end", frame: str = "kabsch",
                         point_index: int | None = None, frame_time_constant_s: float = 0.2,
                         instrument_dir=(0.0, 0.0, 1.0), max_gap_s: float | None = MAX_GAP_S,
                         min_duration_s: float = 0.0) -> HeartRecording:
    """Load and validate a trajectory from a path to ``.npz`` or a mapping with the same keys.

    ``replay``: ``"linear"`` (piecewise-linear poses) or ``"spline"`` (C2, ``smooth_replay.py``) with
    ``end_mode`` ``"end"``, ``"loop"`` or ``"hold"``. ``frame`` for ``points``: ``"kabsch"`` (rigid fit to the
    first frame, placed at its centroid with the world's axes) or ``"plane"`` (``surface_frame.py``: centroid or
    ``point_index``, outward plane normal towards ``instrument_dir``, rotation low-pass ``frame_time_constant_s``).
    """
    if replay not in REPLAYS or frame not in FRAMES or end_mode not in END_MODES:
        raise ValueError(f"replay must be in {REPLAYS}, frame in {FRAMES}, end_mode in {END_MODES}; got "
                         f"{replay!r}, {frame!r}, {end_mode!r}")
    if replay == "linear" and end_mode != "end":
        raise ValueError(f"end_mode={end_mode!r} needs replay='spline' (the linear replay ends with the recording)")
    if isinstance(source, (str, os.PathLike)):
        where = f"heart recording {source}"
        data = _read_npz(source, "heart recording")
    elif hasattr(source, "keys"):
        where = "heart recording (mapping)"
        data = dict(source)
    else:
        raise RecordingError(f"heart recording must be an .npz path or a mapping of arrays, got "
                             f"{type(source).__name__}")
    if "t" not in data:
        raise RecordingError(f"{where} lacks 't' (time stamps); keys present: {sorted(data)}")
    try:
        t = _check_times(data["t"], "t")
    except RecordingError as e:
        raise RecordingError(f"{where}: {e}") from None
    n = t.size
    deformation = None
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
        how = "poses"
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
        if np.abs(pts).max() > MAX_PLAUSIBLE_M:
            raise RecordingError(f"{where}: positions up to {np.abs(pts).max():.3g} are implausible for metres "
                                 f"(limit {MAX_PLAUSIBLE_M} m): convert millimetres to metres")
        if frame == "plane":
            try:
                sf = surface_frames(pts, float(np.median(np.diff(t))), point_index, instrument_dir,
                                    time_constant_s=frame_time_constant_s)
            except ValueError as e:
                raise RecordingError(f"{where}: {e}") from None
            quat, pos, deformation = se3.mat_to_quat(sf.rotation), sf.position, sf.deformation_rms
        else:
            rs, ps = zip(*(kabsch(ref, p) for p in pts))
            quat, pos = se3.mat_to_quat(np.array(rs)), np.array(ps)
        how = frame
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
        fs = _rate(data, where)
        if fs is None:
            raise RecordingError("'ecg' given without 'ecg_fs' (sampling rate, Hz)")
        ecg, fs = check_ecg(data["ecg"], fs, where)
    try:
        _check_span(t, max_gap_s, min_duration_s)
    except RecordingError as e:
        raise RecordingError(f"{where}: {e}") from None
    spline = SmoothReplay(t, pos, quat=quat, end_mode=end_mode) if replay == "spline" else None
    return HeartRecording(t, quat, pos, vent, ecg, fs, spline, deformation, how)


def check_ecg(samples, fs: float, where: str = "ECG") -> tuple[np.ndarray, float]:
    ecg = np.asarray(samples, dtype=float)
    if not np.isfinite(fs) or fs <= 0:
        raise RecordingError(f"ECG sampling rate must be positive, got {fs}")
    if ecg.ndim != 1 or ecg.size < 2:
        raise RecordingError(f"ECG must be a 1-D array, got shape {ecg.shape}")
    if not np.all(np.isfinite(ecg)):
        raise RecordingError("ECG contains NaN or inf")
    return ecg, float(fs)


def check_ecg_amplitude(ecg: np.ndarray, where: str = "ECG") -> None:
    """Refuse an ECG whose robust peak-to-peak (0.1-99.9 percentiles) is outside ``ECG_PP_RANGE_MV``:
    microvolts or volts given for millivolts, or a flat line."""
    pp = float(np.percentile(ecg, 99.9) - np.percentile(ecg, 0.1))
    if not ECG_PP_RANGE_MV[0] <= pp <= ECG_PP_RANGE_MV[1]:
        hint = "microvolts given? divide by 1000" if pp > ECG_PP_RANGE_MV[1] else "flat, or volts given?"
        raise RecordingError(f"{where}: implausible amplitude for millivolts: peak-to-peak {pp:.3g} outside "
                             f"[{ECG_PP_RANGE_MV[0]:g}, {ECG_PP_RANGE_MV[1]:g}] mV ({hint})")


def load_ecg(source, fs: float | None = None) -> tuple[np.ndarray, float]:
    """An ECG from ``(samples, fs)``, a ``.npz`` with ``ecg`` and ``ecg_fs`` (alias ``fs``), or a ``.npy`` plus
    ``fs``. A rate given both in the file and as ``fs`` must agree."""
    if isinstance(source, (str, os.PathLike)):
        path = str(source)
        where = f"ECG file {path}"
        if path.endswith(".npz"):
            data = _read_npz(path, "ECG")
            if "ecg" not in data:
                raise RecordingError(f"{where} needs 'ecg' and 'ecg_fs'; keys present: {sorted(data)}")
            file_fs = _rate(data, where)
            if file_fs is None and fs is None:
                raise RecordingError(f"{where} has no sampling rate: add 'ecg_fs' or pass ecg_fs")
            if file_fs is not None and fs is not None and float(fs) != file_fs:
                raise RecordingError(f"{where}: ecg_fs={fs:g} conflicts with the file's rate {file_fs:g} Hz")
            return check_ecg(data["ecg"], file_fs if file_fs is not None else float(fs), where)
        if not path.endswith(".npy"):
            raise RecordingError(f"{where}: unsupported format (give .npz with 'ecg' and 'ecg_fs', or .npy with "
                                 f"ecg_fs)")
        if not os.path.isfile(path):
            raise RecordingError(f"ECG file not found: {path}")
        if fs is None:
            raise RecordingError(f"{where}: an .npy ECG needs its sampling rate: pass ecg_fs")
        if os.path.getsize(path) == 0:
            raise RecordingError(f"{where} is empty (0 bytes)")
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise RecordingError(f"{where} is not a readable .npy array ({msg})") from None
        return check_ecg(arr, fs, where)
    if isinstance(source, (tuple, list)) and len(source) == 2 and np.ndim(source[1]) == 0:
        if fs is not None and float(fs) != float(source[1]):
            raise RecordingError(f"ecg_fs={fs:g} conflicts with the rate {float(source[1]):g} Hz given with the "
                                 f"samples")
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
