"""Synthetic ECG consistent with a beat schedule, and a causal R-peak detector that derives the cardiac phase
the way a monitor would (Duindam & Sastry's footnote: a linear ramp from 0 to 1 between QRS complexes).

A monitor cannot see the next QRS complex, so the causal phase extrapolates the ramp with the last RR interval:
``phi = (t - t_R) / RR_last``, held just below 1 until the next detection resets it to 0.
"""

from __future__ import annotations

import numpy as np

from surg_envs.physiology.timing import CycleSchedule, ramp_phase

#: the largest phase the monitor reports
MONITOR_PHASE_TOP = 1.0 - 1e-9

# P, Q, R, S, T waves: (time offset from the R peak in s at RR = 1 s, amplitude mV, width s); offsets of P and T
# scale with sqrt(RR) (Bazett), the QRS does not
_WAVES = ((-0.20, 0.15, 0.025, True), (-0.025, -0.12, 0.008, False), (0.0, 1.2, 0.010, False),
          (0.025, -0.25, 0.008, False), (0.30, 0.30, 0.055, True))
DEFAULT_FS = 500.0


def synthesize_ecg(beats: CycleSchedule, t0: float, t1: float, fs: float = DEFAULT_FS,
                   rng: np.random.Generator | None = None, noise_std: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Sample an ECG (mV) on ``[t0, t1)`` at ``fs`` Hz whose R peaks sit at the schedule's beat times.

    Returns ``(times, ecg)``. Noise: white (``noise_std`` mV) plus a slow baseline wander, from ``rng``.
    """
    t = np.arange(int(np.floor(t0 * fs)), int(np.ceil(t1 * fs))) / fs
    ecg = np.zeros_like(t)
    starts = beats.starts
    rr = np.diff(starts)
    for k in range(starts.size - 1):
        tr, scale = starts[k], np.sqrt(rr[k])
        lo, hi = np.searchsorted(t, [tr - 0.4 * scale, tr + 0.6 * scale])
        if hi <= lo:
            continue
        tt = t[lo:hi] - tr
        # the R wave varies with the beat, by half the mechanical amplitude variation (a weak premature beat
        # still has a clear QRS complex)
        amp = 1.0 + 0.5 * (beats.amplitudes[k] - 1.0)
        for off, a, w, scales in _WAVES:
            c = off * scale if scales else off
            ecg[lo:hi] += a * (amp if a > 0.5 else 1.0) * np.exp(-0.5 * ((tt - c) / w) ** 2)
    if rng is not None:
        ecg += noise_std * rng.standard_normal(t.size)
        f, ph = rng.uniform(0.15, 0.3), rng.uniform(0, 2 * np.pi)
        ecg += 0.05 * np.sin(2 * np.pi * f * t + ph)
    return t, ecg


def running_extreme(x: np.ndarray, w: int, op=np.maximum) -> np.ndarray:
    """Causal running maximum (or minimum with ``op=np.minimum``) over the trailing window ``[i - w + 1, i]``,
    in O(n) with block prefix/suffix scans (van Herk / Gil-Werman)."""
    n = x.size
    fill = -np.inf if op is np.maximum else np.inf
    xp = np.concatenate([x, np.full((-n) % w, fill)])
    blocks = xp.reshape(-1, w)
    prefix = op.accumulate(blocks, axis=1).ravel()
    suffix = op.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].ravel()
    i = np.arange(n)
    j = i - w + 1
    out = op.accumulate(x)  # windows truncated at the start of the signal
    full = j >= 0
    out[full] = op(suffix[j[full]], prefix[i[full]])
    return out


def detect_r_peaks(ecg: np.ndarray, fs: float, refractory_s: float = 0.25, window_s: float = 2.0,
                   rel_threshold: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Causal R-peak detection: sample ``i`` is a peak when it exceeds ``rel_threshold`` of the running range
    (running maximum minus running minimum over the trailing ``window_s`` seconds, sample ``i`` included) above
    the running minimum, is a local maximum (``x[i] >= x[i-1]`` and ``x[i] > x[i+1]``), and lies beyond the
    refractory period of the previous peak. It is decided at sample ``i + 1`` (one sample of latency). Nothing
    is detected in the first ``window_s / 2`` seconds (warm-up: the running range needs a beat in it).

    Returns ``(peak_indices, detection_indices)``.
    """
    x = np.asarray(ecg, dtype=float)
    if x.size < 3:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    n_win = max(3, int(window_s * fs))
    hi = running_extreme(x, n_win, np.maximum)
    lo = running_extreme(x, n_win, np.minimum)
    i = np.arange(1, x.size - 1)
    rng = hi[i] - lo[i]
    cand = i[(i >= n_win // 2) & (rng > 0) & (x[i] - lo[i] > rel_threshold * rng) & (x[i] >= x[i - 1])
             & (x[i] > x[i + 1])]
    refractory = int(refractory_s * fs)
    peaks = []
    last = -refractory - 1
    for k in cand.tolist():
        if k - last > refractory:
            peaks.append(k)
            last = k
    peaks = np.array(peaks, dtype=int)
    return peaks, peaks + 1


class MonitorPhase:
    """The cardiac phase a monitor derives causally from detected R peaks.

    Args:
        peak_times: times of the detected R peaks (s). detect_times: when each was detected (s).
        nominal_period: RR interval assumed before two peaks have been seen (s).
    """

    def __init__(self, peak_times: np.ndarray, detect_times: np.ndarray, nominal_period: float):
        self.peak_times = np.asarray(peak_times, dtype=float)
        self.detect_times = np.asarray(detect_times, dtype=float)
        self.nominal_period = float(nominal_period)

    def phase(self, t: float) -> float:
        k = int(np.searchsorted(self.detect_times, t, side="right")) - 1
        if k < 0:
            return 0.0
        rr = self.peak_times[k] - self.peak_times[k - 1] if k >= 1 else self.nominal_period
        return float(ramp_phase(t, self.peak_times[k], rr, MONITOR_PHASE_TOP))


def monitor_phases(peak_times: np.ndarray, detect_times: np.ndarray, nominal_period: float, t: np.ndarray
                   ) -> np.ndarray:
    """:meth:`MonitorPhase.phase` for a batch: row ``i`` holds monitor ``i``'s peak and detection times padded with
    ``inf``, ``t`` one time per row."""
    t = np.asarray(t, dtype=float)
    k = np.count_nonzero(detect_times <= t[:, None], axis=1) - 1
    rows = np.arange(t.size)
    kk = np.maximum(k, 0)
    prev = peak_times[rows, np.maximum(kk - 1, 0)]
    rr = np.where(kk >= 1, peak_times[rows, kk] - prev, nominal_period)
    return np.where(k < 0, 0.0, ramp_phase(t, peak_times[rows, kk], rr, MONITOR_PHASE_TOP))

