"""Synthetic ECG consistent with a beat schedule, and a causal R-peak detector that derives the cardiac phase
the way a monitor would (Duindam & Sastry's footnote: a linear ramp from 0 to 1 between QRS complexes).

A monitor cannot see the next QRS complex, so the causal phase extrapolates the ramp with the last RR interval:
``phi = (t - t_R) / RR_last``, held just below 1 until the next detection resets it to 0.
"""

from __future__ import annotations

import numpy as np

from surg_envs.physiology import ecg_kernel
from surg_envs.physiology.timing import CycleSchedule, ramp_phase

#: the largest phase the monitor reports
MONITOR_PHASE_TOP = 1.0 - 1e-9

# P, Q, R, S, T waves: (time offset from the R peak in s at RR = 1 s, amplitude mV, width s); offsets of P and T
# scale with sqrt(RR) (Bazett), the QRS does not
_WAVES = ((-0.20, 0.15, 0.025, True), (-0.025, -0.12, 0.008, False), (0.0, 1.2, 0.010, False),
          (0.025, -0.25, 0.008, False), (0.30, 0.30, 0.055, True))
DEFAULT_FS = 500.0
#: ``_WAVES`` as a float table (offset, amplitude, width, scales with sqrt(RR)) for the compiled synthesis
_WAVE_TABLE = np.array([[off, a_w, w, float(scales)] for off, a_w, w, scales in _WAVES])


def synthesize_ecg(beats: CycleSchedule, t0: float, t1: float, fs: float = DEFAULT_FS,
                   rng: np.random.Generator | None = None, noise_std: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Sample an ECG (mV) on ``[t0, t1)`` at ``fs`` Hz whose R peaks sit at the schedule's beat times.

    Returns ``(times, ecg)``. Noise: white (``noise_std`` mV) plus a slow baseline wander, from ``rng``.
    (:class:`SimulatedEcg` evaluated in full.)
    """
    sim = SimulatedEcg(beats, t0, t1, fs, rng, noise_std)
    return sim.t, sim.samples()


class SimulatedEcg:
    """The ECG of :func:`synthesize_ecg`, evaluated lazily: the generator's draws (white noise for every sample,
    the baseline wander's frequency and phase) happen at construction, in the order of an eager synthesis; the
    samples, and the causal R peaks of :class:`RPeakDetector` over them, are computed block by block as queries
    reach later times (:meth:`extend`). Every sample is a sum of per-beat Gaussian waves (P, Q, R, S, T) over the
    beat's window ``[t_R - 0.4 sqrt(RR), t_R + 0.6 sqrt(RR))``, added beat by beat and wave by wave in the same
    order whatever the blocks, so a block-wise evaluation equals a whole one bit for bit. ``n``: the samples
    computed so far; ``valid_until``: queries at ``t < valid_until`` see final samples and detections."""

    #: samples computed beyond a query at least (1 s at 500 Hz; later extensions double what is computed, so a
    #: whole episode takes a few blocks): an episode that ends early never pays for the rest
    BLOCK = 512
    #: sum the waves with the compiled pass (``physiology/ecg_kernel.py``: the same samples bit for bit): ``"auto"``
    #: (default) once it is compiled in this process (``ecg_kernel.warm``, which the native heart vector env calls:
    #: the compile, ~1-3 s, pays back over thousands of resets, not over a single env's few), True (compile on first
    #: use where Numba is available), False (never)
    compiled = "auto"

    def __init__(self, beats: CycleSchedule, t0: float, t1: float, fs: float = DEFAULT_FS,
                 rng: np.random.Generator | None = None, noise_std: float = 0.02):
        self.fs = float(fs)
        self.t = t = np.arange(int(np.floor(t0 * fs)), int(np.ceil(t1 * fs))) / fs
        starts = beats.starts
        self._tr = starts[:-1]
        self._scale = np.sqrt(np.diff(starts))
        self._lo = np.searchsorted(t, self._tr - 0.4 * self._scale)
        self._hi = np.searchsorted(t, self._tr + 0.6 * self._scale)
        # the R wave varies with the beat, by half the mechanical amplitude variation (a weak premature beat still
        # has a clear QRS complex)
        self._amp = 1.0 + 0.5 * (beats.amplitudes[:self._tr.size] - 1.0)
        # windows in order (both ends non-decreasing, the usual case): the windows holding a sample are consecutive
        self._ordered = bool(np.all(np.diff(self._lo) >= 0) and np.all(np.diff(self._hi) >= 0))
        self._noise = None
        if rng is not None:
            self._noise = noise_std * rng.standard_normal(t.size)
            self._wander = (rng.uniform(0.15, 0.3), rng.uniform(0, 2 * np.pi))
        self.x = np.zeros_like(t)
        self.n = 0
        self.detector = RPeakDetector(self.x, fs)
        self.valid_until = -np.inf

    def samples(self) -> np.ndarray:
        """Every sample (computed now if not yet)."""
        self.extend(self.t.size)
        return self.x

    def ensure(self, t: float) -> None:
        """Compute far enough for queries at ``t`` (the sample at ``t`` and every detection made by then)."""
        if t >= self.valid_until:
            self.extend(int(np.searchsorted(self.t, t, side="right")) + 1 + max(self.BLOCK, self.n))

    def extend(self, n: int) -> None:
        """Compute the samples ``[self.n, n)`` and run the detector over them."""
        a, b = self.n, min(int(n), self.t.size)
        if b <= a:
            return
        t, lo, hi = self.t, self._lo, self._hi
        ks = np.flatnonzero((lo < b) & (hi > a))
        lo_k, hi_k = np.maximum(lo[ks], a), np.minimum(hi[ks], b)
        size = np.maximum(hi_k - lo_k, 0)
        # every (beat, sample) pair of the beats' windows in the block, beat-major
        pair_k = np.repeat(ks, size)
        ii = np.repeat(lo_k - (np.cumsum(size) - size), size) + np.arange(pair_k.size)
        x = self.x
        synth = ecg_kernel.synthesis(self.compiled is True) if self.compiled else None
        if synth is not None:  # the same operations in one pass (physiology/ecg_kernel.py), NumPy's exp
            args, coefs = np.empty((len(_WAVES), ii.size)), np.empty((len(_WAVES), ii.size))
            synth[0](t, self._tr, self._scale, self._amp, ii, pair_k, _WAVE_TABLE, args, coefs)
            synth[1](x, ii, coefs, np.exp(args))
            self._finish_block(a, b)
            return
        tt = t[ii] - self._tr[pair_k]
        scale = self._scale[pair_k]
        waves = [(a_w * (self._amp[pair_k] if a_w > 0.5 else 1.0)) * np.exp(
            -0.5 * ((tt - (off * scale if scales else off)) / w) ** 2) for off, a_w, w, scales in _WAVES]
        # a sample in several windows adds them in beat order: the pairs of rank r (the r-th window holding their
        # sample) are added in round r
        if self._ordered:  # the windows holding sample i are beats searchsorted(hi, i, "right") onwards
            rank = pair_k - np.searchsorted(hi, ii, side="right")
        else:
            order = np.argsort(ii, kind="stable")
            sorted_ii = ii[order]
            rank = np.empty_like(ii)
            rank[order] = np.arange(ii.size) - np.searchsorted(sorted_ii, sorted_ii)
        for r in range(int(rank.max(initial=-1)) + 1):
            sel = np.flatnonzero(rank == r)
            at = ii[sel]
            for v in waves:
                x[at] += v[sel]
        self._finish_block(a, b)

    def _finish_block(self, a: int, b: int) -> None:
        """Noise and baseline wander on the samples ``[a, b)``, then the detector over them."""
        t, x = self.t, self.x
        if self._noise is not None:
            x[a:b] += self._noise[a:b]
            f, ph = self._wander
            x[a:b] += 0.05 * np.sin(2 * np.pi * f * t[a:b] + ph)
        self.n = b
        self.detector.update(b)
        self.valid_until = np.inf if b == t.size else float(t[b])


def running_extreme(x: np.ndarray, w: int, op=np.maximum) -> np.ndarray:
    """Causal running maximum (or minimum with ``op=np.minimum``) over the trailing window ``[i - w + 1, i]``,
    in O(n) with block prefix/suffix scans (van Herk / Gil-Werman); along the last axis of ``x``."""
    n = x.shape[-1]
    fill = -np.inf if op is np.maximum else np.inf
    lead = x.shape[:-1]
    xp = np.concatenate([x, np.full(lead + ((-n) % w,), fill)], axis=-1)
    blocks = xp.reshape(lead + (-1, w))
    prefix = op.accumulate(blocks, axis=-1).reshape(lead + (-1,))
    suffix = op.accumulate(blocks[..., ::-1], axis=-1)[..., ::-1].reshape(lead + (-1,))
    out = op.accumulate(x, axis=-1)  # windows truncated at the start of the signal
    if n >= w:  # full windows [j, j + w - 1], j = i - w + 1
        out[..., w - 1:] = op(suffix[..., :n - w + 1], prefix[..., w - 1:n])
    return out


def detect_r_peaks(ecg: np.ndarray, fs: float, refractory_s: float = 0.25, window_s: float = 2.0,
                   rel_threshold: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Causal R-peak detection: sample ``i`` is a peak when it exceeds ``rel_threshold`` of the running range
    (running maximum minus running minimum over the trailing ``window_s`` seconds, sample ``i`` included) above
    the running minimum, is a local maximum (``x[i] >= x[i-1]`` and ``x[i] > x[i+1]``), and lies beyond the
    refractory period of the previous peak. It is decided at sample ``i + 1`` (one sample of latency). Nothing
    is detected in the first ``window_s / 2`` seconds (warm-up: the running range needs a beat in it).

    Returns ``(peak_indices, detection_indices)`` (:class:`RPeakDetector` over the whole signal).
    """
    x = np.asarray(ecg, dtype=float)
    det = RPeakDetector(x, fs, refractory_s, window_s, rel_threshold)
    det.update(x.size)
    return det.peaks, det.peaks + 1


class RPeakDetector:
    """:func:`detect_r_peaks`, run causally as samples arrive: :meth:`update` with ``n`` examines every sample
    whose decision needs only ``x[:n]`` (candidates ``i <= n - 2``); ``peaks`` holds the peaks found so far.
    Running the samples in any number of updates gives the same peaks (the running extremes are exact, the
    refractory state carries over)."""

    def __init__(self, x: np.ndarray, fs: float, refractory_s: float = 0.25, window_s: float = 2.0,
                 rel_threshold: float = 0.5):
        self.x = x
        self.n_win = max(3, int(window_s * fs))
        self.refractory = int(refractory_s * fs)
        self.rel_threshold = rel_threshold
        self._last = -self.refractory - 1
        self._next = max(1, self.n_win // 2)  # the first candidate not examined yet (none in the warm-up)
        self._peaks: list[int] = []
        self.peaks = np.zeros(0, dtype=int)

    #: run the compiled detector (``physiology/ecg_kernel.py``: the same peaks): ``"auto"``, True, False as
    #: :attr:`SimulatedEcg.compiled`
    compiled = "auto"

    def update(self, n: int) -> None:
        x, w = self.x, self.n_win
        i0, i1 = self._next, min(int(n), x.size) - 1  # candidates [i0, i1): x[i + 1] is known
        if i1 <= i0:
            return
        kernel = ecg_kernel.detector(self.compiled is True) if self.compiled else None
        if kernel is not None:
            new, self._last = kernel(x, i0, i1, w, self.refractory, float(self.rel_threshold), self._last)
            self._next = i1
            if new.size:
                self._peaks.extend(new.tolist())
                self.peaks = np.array(self._peaks, dtype=int)
            return
        s = max(0, i0 - w + 1)  # from here the trailing windows of the candidates are exact
        seg = x[s:i1]
        i = np.arange(i0, i1)
        ext = running_extreme(np.stack([seg, -seg]), w, np.maximum)[:, i0 - s:]  # max(-x) = -min(x), exactly
        hi, lo = ext[0], -ext[1]
        xi = x[i0:i1]
        rng = hi - lo
        cand = i[(rng > 0) & (xi - lo > self.rel_threshold * rng) & (xi >= x[i0 - 1:i1 - 1]) & (xi > x[i0 + 1:i1 + 1])]
        last, refractory, added = self._last, self.refractory, False
        for k in cand.tolist():
            if k - last > refractory:
                self._peaks.append(k)
                last = k
                added = True
        self._last, self._next = last, i1
        if added:
            self.peaks = np.array(self._peaks, dtype=int)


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


class SimulatedMonitor(MonitorPhase):
    """The monitor over a :class:`SimulatedEcg`: the same phases as a :class:`MonitorPhase` given every detection
    of the whole signal, with the signal and its detections computed only as far as the queries reach."""

    def __init__(self, ecg: SimulatedEcg, nominal_period: float):
        self.ecg = ecg
        self.nominal_period = float(nominal_period)
        self._count = -1
        self._refresh()

    def _refresh(self) -> None:
        peaks = self.ecg.detector.peaks
        if peaks.size != self._count:
            self._count = peaks.size
            self.peak_times = self.ecg.t[peaks]
            self.detect_times = self.ecg.t[peaks + 1]

    def phase(self, t: float) -> float:
        if t >= self.ecg.valid_until:
            self.ecg.ensure(t)
            self._refresh()
        return super().phase(t)


def monitor_phases(peak_times: np.ndarray, detect_times: np.ndarray, nominal_period: float, t: np.ndarray,
                   k: np.ndarray | None = None, rows: np.ndarray | None = None) -> np.ndarray:
    """:meth:`MonitorPhase.phase` for a batch: row ``i`` holds monitor ``i``'s peak and detection times padded with
    ``inf``, ``t`` one time per row (``rows``: the rows of the arrays to use, default all; ``k``: their latest
    detection indices at ``t``, ``-1`` before the first, if known)."""
    t = np.asarray(t, dtype=float)
    if rows is None:
        rows = np.arange(t.size)
    if k is None:
        k = np.count_nonzero(detect_times[rows] <= t[:, None], axis=1) - 1
    kk = np.maximum(k, 0)
    prev = peak_times[rows, np.maximum(kk - 1, 0)]
    rr = np.where(kk >= 1, peak_times[rows, kk] - prev, nominal_period)
    return np.where(k < 0, 0.0, ramp_phase(t, peak_times[rows, kk], rr, MONITOR_PHASE_TOP))

