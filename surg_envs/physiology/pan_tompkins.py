"""R-peak detection of the Pan-Tompkins class (Pan & Tompkins, IEEE TBME 32(3), 1985), for any sampling rate.

Pipeline (one function per step, equations in their docstrings):

1. band-pass 5-15 Hz: the original integer filters, generalised from 200 Hz to any ``fs`` by scaling their
   lengths in seconds: a low-pass of two cascaded ~30 ms moving averages and a high-pass "all-pass minus a
   ~160 ms moving average" (``band_pass``);
2. five-point derivative with a tap spacing of ``round(fs / 200)`` samples, so its frequency response in Hz is
   the original's at every rate (``derivative``);
3. squaring (``y = d^2``);
4. moving-window integration over ~150 ms (``integrate``);
5. fiducial marks: local maxima of the integrated signal, each paired with the peak of the band-passed signal
   in the same window (``PEAKI`` and ``PEAKF``);
6. adaptive thresholds: running signal and noise peak levels ``SPK = 0.125 PEAK + 0.875 SPK`` /
   ``NPK = 0.125 PEAK + 0.875 NPK``, ``THRESHOLD1 = NPK + 0.25 (SPK - NPK)``, ``THRESHOLD2 = 0.5 THRESHOLD1``,
   for the integrated and the band-passed signal alike (``_Thresholds``);
7. a 200 ms refractory period after each QRS; a candidate within 360 ms of the previous QRS is a T wave when its
   maximal slope is under half that of the previous QRS;
8. search-back: when no QRS was found for ``1.66 RR_AVERAGE2``, the largest noise peak since the last QRS
   that exceeds ``THRESHOLD2`` becomes a QRS (with ``SPK = 0.25 PEAK + 0.75 SPK``);
9. the R peak is placed at the extremum of the band-passed signal in the integration window, of either sign
   (squaring makes steps 3-8 polarity-agnostic, so an inverted lead is detected the same way).

Differences from the paper, all documented where they occur: the filters are zero-phase offline (the causal
delay is reported by ``detector_latency_s``); the learning phase uses robust statistics over the first seconds
(median of per-block maxima instead of the maximum, so an artefact in the first two seconds does not blind the
detector); the "irregular rhythm halves the thresholds" rule is not applied (it raises false positives with
frequent premature beats, which the search-back already covers).

Streaming use: every step is causal except the offline zero-phase alignment, so a causal implementation decides
a QRS once the integrated signal has passed its peak. The delay from the R wave to the decision is the filter
group delay plus the half integration window plus one sample, ``detector_latency_s(fs)`` (~0.2 s at every
rate); a search-back detection comes only when ``1.66 RR_AVERAGE2`` has elapsed since the last QRS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FS_RANGE = (100.0, 2000.0)  # accepted sampling rates (Hz); validated on 250-1000 Hz
MIN_DURATION_S = 2.0
LOWPASS_S = 0.030  # each of the two low-pass moving averages (5 samples at 200 Hz: first zero near 33-40 Hz)
HIGHPASS_S = 0.160  # the high-pass moving average (32 samples at 200 Hz: -3 dB near 5 Hz)
INTEGRATION_S = 0.150
REFRACTORY_S = 0.200
T_WAVE_WINDOW_S = 0.360
SEARCH_BACK_FACTOR = 1.66
RR_LOW, RR_HIGH = 0.92, 1.16  # RR_AVERAGE2 keeps intervals within these fractions of itself
MIN_SNR = 8.0  # ``signal_to_background`` below which an ECG has no detectable beats


def _odd(n: float) -> int:
    """The nearest odd integer >= 1 (odd lengths keep moving averages centred on a sample)."""
    return max(1, 2 * int(round((n - 1) / 2.0)) + 1)


def centred_moving_average(x: np.ndarray, length: int) -> np.ndarray:
    """``y[n] = (1/L) sum_{k=-(L-1)/2}^{(L-1)/2} x[n + k]`` for odd ``L``, by cumulative sums, with the window
    shrunk at the ends (the mean of the samples available). Zero-phase: the causal version delays by
    ``(L - 1) / 2`` samples."""
    n = x.size
    h = length // 2
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(n)
    lo, hi = np.maximum(i - h, 0), np.minimum(i + h + 1, n)
    return (c[hi] - c[lo]) / (hi - lo)


def filter_lengths(fs: float) -> dict:
    """Integer lengths (samples) of every filter at ``fs``: the paper's 200 Hz lengths scaled to seconds."""
    return {"lowpass": _odd(LOWPASS_S * fs), "highpass": _odd(HIGHPASS_S * fs),
            "derivative_step": max(1, int(round(fs / 200.0))), "integration": _odd(INTEGRATION_S * fs)}


def band_pass(x: np.ndarray, fs: float) -> np.ndarray:
    """Step 1, the 5-15 Hz band-pass.

    Low-pass: two cascaded moving averages of ``L_lp ~ 30 ms`` (the paper's ``(1 - z^-6)^2 / (1 - z^-1)^2`` at
    200 Hz is two 6-sample sums). High-pass: ``y = x - MA_{L_hp}(x)`` with ``L_hp ~ 160 ms`` (the paper's
    all-pass minus a 32-sample low-pass). Removes baseline wander (residual ~1 % at 0.5 Hz before the
    derivative) and attenuates muscle noise above ~30 Hz. Zero-phase (centred averages).
    """
    lengths = filter_lengths(fs)
    lp = centred_moving_average(centred_moving_average(x, lengths["lowpass"]), lengths["lowpass"])
    return lp - centred_moving_average(lp, lengths["highpass"])


def derivative(x: np.ndarray, fs: float) -> np.ndarray:
    """Step 2, the five-point derivative ``d[n] = (-x[n-2k] - 2x[n-k] + 2x[n+k] + x[n+2k]) fs / (8k)`` with
    ``k = round(fs / 200)`` (the paper's filter at 200 Hz, ``k = 1``); centred, ends padded by edge values."""
    k = filter_lengths(fs)["derivative_step"]
    xp = np.concatenate([np.full(2 * k, x[0]), x, np.full(2 * k, x[-1])])
    n = x.size
    s = slice(2 * k, 2 * k + n)

    def sh(j):
        return xp[s.start + j:s.stop + j]

    return (-sh(-2 * k) - 2 * sh(-k) + 2 * sh(k) + sh(2 * k)) * fs / (8.0 * k)


def integrate(x: np.ndarray, fs: float) -> np.ndarray:
    """Step 4, moving-window integration ``y[n] = (1/N) sum x[n + k]`` over ``N ~ 150 ms`` (about the widest
    QRS), centred so that the integrated peak sits inside its QRS."""
    return centred_moving_average(x, filter_lengths(fs)["integration"])


def detector_latency_s(fs: float) -> float:
    """Delay from an R wave to its decision in a causal implementation: the group delays of the low-pass
    (``L_lp - 1`` samples for the two averages), the high-pass (``(L_hp - 1) / 2``), the derivative (``2k``), the
    integrator (``(N - 1) / 2``) and one sample to see the integrated signal fall. ~0.2 s at any rate."""
    L = filter_lengths(fs)
    return ((L["lowpass"] - 1) + (L["highpass"] - 1) / 2 + 2 * L["derivative_step"]
            + (L["integration"] - 1) / 2 + 1) / fs


def validate_ecg(ecg, fs) -> tuple[np.ndarray, float]:
    """One-line ``ValueError`` naming the parameter and its valid range for a bad ``fs`` or ``ecg``."""
    try:
        fs = float(fs)
    except (TypeError, ValueError):
        raise ValueError(f"fs must be a number in [{FS_RANGE[0]:g}, {FS_RANGE[1]:g}] Hz, got {fs!r}") from None
    if not np.isfinite(fs) or not FS_RANGE[0] <= fs <= FS_RANGE[1]:
        raise ValueError(f"fs must be in [{FS_RANGE[0]:g}, {FS_RANGE[1]:g}] Hz, got {fs:g}")
    x = np.asarray(ecg, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"ecg must be a 1-D array of samples, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = int(np.argmax(~np.isfinite(x)))
        raise ValueError(f"ecg must contain only finite samples, got NaN or inf (first at sample {bad})")
    if x.size < MIN_DURATION_S * fs:
        raise ValueError(f"ecg must be at least {MIN_DURATION_S:g} s long, got {x.size} samples "
                         f"({x.size / fs:.3g} s at {fs:g} Hz)")
    return x, fs


@dataclass
class _Thresholds:
    """Step 6: running signal/noise peak levels and ``THRESHOLD1 = NPK + 0.25 (SPK - NPK)``."""

    spk: float
    npk: float

    @property
    def t1(self) -> float:
        return self.npk + 0.25 * (self.spk - self.npk)

    @property
    def t2(self) -> float:
        return 0.5 * self.t1

    def signal(self, peak: float, searchback: bool = False) -> None:
        w = 0.25 if searchback else 0.125
        self.spk = w * peak + (1 - w) * self.spk

    def noise(self, peak: float) -> None:
        self.npk = 0.125 * peak + 0.875 * self.npk


def centred_running_max(y: np.ndarray, h: int) -> np.ndarray:
    """``m[i] = max(y[i-h], ..., y[i+h])`` (window clipped at the ends) in O(n), by block prefix/suffix maxima
    (van Herk / Gil-Werman)."""
    w = 2 * h + 1
    n = y.size
    yp = np.concatenate([np.full(h, -np.inf), y, np.full(h + (-(n + 2 * h)) % w, -np.inf)])
    blocks = yp.reshape(-1, w)
    prefix = np.maximum.accumulate(blocks, axis=1).ravel()
    suffix = np.maximum.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].ravel()
    i = np.arange(n)  # window [i, i + 2h] in padded coordinates
    return np.maximum(suffix[i], prefix[i + 2 * h])


def fiducial_candidates(y: np.ndarray, h: int) -> np.ndarray:
    """Step 5: local maxima ``y[i-1] < y[i] >= y[i+1]`` that are also the largest value within ``+-h`` samples
    (``h`` = half the integration window), so that the ripple of one integrated QRS gives one candidate at high
    sampling rates instead of several (which would be counted as noise peaks and raise the noise level)."""
    i = np.arange(1, y.size - 1)
    i = i[(y[i] > y[i - 1]) & (y[i] >= y[i + 1])]
    return i[y[i] >= centred_running_max(y, h)[i]]


def _initial_levels(mwi: np.ndarray, bpa: np.ndarray, fs: float) -> tuple[_Thresholds, _Thresholds]:
    """Learning phase: over the first ``min(len, 10 s)``, the signal levels start at half the median of the
    per-2-s-block maxima (robust to one artefact or premature beat) and the noise levels at the median."""
    n = min(mwi.size, int(10 * fs))
    blk = max(1, int(2 * fs))
    nb = max(1, n // blk)
    mi = np.median([mwi[k * blk:(k + 1) * blk].max() for k in range(nb)])
    mf = np.median([bpa[k * blk:(k + 1) * blk].max() for k in range(nb)])
    return (_Thresholds(0.5 * mi, float(np.median(mwi[:n]))),
            _Thresholds(0.5 * mf, float(np.median(bpa[:n]))))


@dataclass
class PanTompkinsResult:
    """Everything the detector decided. ``r_peaks``: sample indices of the R peaks (extremum of the band-passed
    signal); ``fiducials``: the integrated-signal peaks they came from; ``searchback``: whether each was found by
    search-back; ``polarity``: +1/-1, the sign of the band-passed signal at each R peak; ``noise_peaks``:
    rejected candidates; ``snr``: median signal / median noise peak of the integrated signal; ``latency_s``:
    decision delay of a causal implementation."""

    r_peaks: np.ndarray
    fiducials: np.ndarray
    searchback: np.ndarray
    polarity: np.ndarray
    noise_peaks: np.ndarray
    snr: float
    latency_s: float


def pan_tompkins(ecg, fs, searchback: bool = True, t_wave_check: bool = True) -> PanTompkinsResult:
    """Run the full detector (steps 1-9 of the module docstring) on a whole ECG and return every decision.

    Raises a one-line ``ValueError`` for bad input (``validate_ecg``) and ``"ECG ...: no detectable beats"``
    when fewer than two QRS complexes stand out of the background (``signal_to_background`` below ``MIN_SNR``).
    """
    x, fs = validate_ecg(ecg, fs)
    bp = band_pass(x - np.median(x), fs)
    d = derivative(bp, fs)
    mwi = integrate(d * d, fs)
    half = filter_lengths(fs)["integration"] // 2
    bpa = np.abs(bp)
    cand = fiducial_candidates(mwi, half)
    if cand.size == 0 or mwi.max() <= 0:
        raise ValueError(f"ECG ({x.size} samples at {fs:g} Hz): no detectable beats (flat after band-pass)")
    # per candidate: band-passed extremum and maximal slope inside the integration window around it
    lo, hi = np.maximum(cand - half, 0), np.minimum(cand + half + 1, x.size)
    r_loc = np.array([lo[j] + int(np.argmax(bpa[lo[j]:hi[j]])) for j in range(cand.size)])
    peak_f = bpa[r_loc]
    slope = np.array([np.abs(d[lo[j]:hi[j]]).max() for j in range(cand.size)])
    thr_i, thr_f = _initial_levels(mwi, bpa, fs)

    refractory = int(round(REFRACTORY_S * fs))
    t_wave = int(round(T_WAVE_WINDOW_S * fs))
    qrs, sb_flags, noise = [], [], []  # qrs: candidate indices into cand
    rr_regular = []  # the last 8 RR intervals within RR_LOW-RR_HIGH of their mean (RR_AVERAGE2)

    def is_t_wave(j, q):
        """Step 7: within 360 ms of QRS ``q`` and less than half its maximal slope."""
        return r_loc[j] - r_loc[q] < t_wave and slope[j] < 0.5 * slope[q]

    def accept(j, via_searchback):
        if qrs:
            rr = r_loc[j] - r_loc[qrs[-1]]
            avg2 = np.mean(rr_regular) if rr_regular else rr
            if not rr_regular or RR_LOW * avg2 <= rr <= RR_HIGH * avg2:
                rr_regular.append(rr)
                del rr_regular[:-8]
        qrs.append(j)
        sb_flags.append(via_searchback)
        thr_i.signal(mwi[cand[j]], via_searchback)
        thr_f.signal(peak_f[j], via_searchback)

    j = 0
    while j < cand.size:
        # step 8, search-back: a QRS overdue by 1.66 RR_AVERAGE2 before this candidate
        if searchback and len(qrs) >= 2 and rr_regular:
            limit = SEARCH_BACK_FACTOR * np.mean(rr_regular)
            last = r_loc[qrs[-1]]
            if r_loc[j] - last > limit:
                pool = [k for k in noise if k > qrs[-1] and r_loc[k] - last > refractory
                        and mwi[cand[k]] > thr_i.t2 and peak_f[k] > thr_f.t2
                        and not (t_wave_check and is_t_wave(k, qrs[-1]))]
                if pool:
                    best = max(pool, key=lambda k: mwi[cand[k]])
                    noise.remove(best)
                    accept(best, True)
                    continue  # re-examine candidate j against the new last QRS
        pi, pf = mwi[cand[j]], peak_f[j]
        is_qrs = pi > thr_i.t1 and pf > thr_f.t1
        if is_qrs and qrs:
            gap = r_loc[j] - r_loc[qrs[-1]]
            if gap <= refractory:  # step 7, refractory: physiologically impossible, keep the earlier QRS
                if pi > mwi[cand[qrs[-1]]] and gap <= half:  # same complex, a better fiducial: move it
                    qrs[-1] = j
                is_qrs = False
            elif t_wave_check and is_t_wave(j, qrs[-1]):
                is_qrs = False  # step 7, T-wave discrimination
        if is_qrs:
            accept(j, False)
        else:
            noise.append(j)
            thr_i.noise(pi)
            thr_f.noise(pf)
        j += 1

    qrs_arr = np.array(qrs, dtype=int)
    snr = signal_to_background(mwi, cand[qrs_arr])
    if qrs_arr.size < 2 or snr < MIN_SNR:
        raise ValueError(f"ECG ({x.size} samples, {x.size / fs:.3g} s at {fs:g} Hz): no detectable beats "
                         f"(QRS-to-background ratio {snr:.2g}, need >= {MIN_SNR:g})")
    order = np.argsort(r_loc[qrs_arr])
    qrs_arr = qrs_arr[order]
    r = r_loc[qrs_arr]
    return PanTompkinsResult(r, cand[qrs_arr], np.array(sb_flags, dtype=bool)[order],
                             np.where(bp[r] >= 0, 1, -1), cand[np.array(sorted(noise), dtype=int)], snr,
                             detector_latency_s(fs))


def signal_to_background(mwi: np.ndarray, fiducials: np.ndarray) -> float:
    """Detection quality: the median integrated-signal value at the QRS fiducials over the 25th percentile of the
    whole integrated signal (its background: QRS and T waves fill well under 75 % of the time even at 180 bpm,
    so tall T waves and artefacts barely move it). Measured: white, band-limited or random-walk noise alone
    gives <= 3.8; the synthetic ECGs give >= 19 (180 bpm), tall-T-wave ECGs ~22, slow or clean ones >= 70."""
    if fiducials.size == 0:
        return 0.0
    sig, bg = float(np.median(mwi[fiducials])), float(np.percentile(mwi, 25))
    return sig / bg if bg > 0 else np.inf


def detect_r_peaks_pt(ecg, fs) -> np.ndarray:
    """Sample indices of the R peaks of ``ecg`` sampled at ``fs`` Hz (offline Pan-Tompkins, ``pan_tompkins``)."""
    return pan_tompkins(ecg, fs).r_peaks


def apply_rr_limits(r_times, rr_min_s: float = 0.25, rr_max_s: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Physiological RR limits: drop a beat closer than ``rr_min_s`` to the previous kept beat (240 bpm: a
    spurious detection; the larger-amplitude one is not known here, so the earlier is kept), and flag the
    intervals longer than ``rr_max_s`` (20 bpm: missed beats, asystole or a recording gap; a consumer must not
    ramp a phase through them).

    Returns ``(kept_times, gap_before)``: ``gap_before[k]`` is True when the interval ending at kept beat ``k``
    exceeds ``rr_max_s`` (False for the first beat).
    """
    if not 0 < rr_min_s < rr_max_s:
        raise ValueError(f"RR limits must satisfy 0 < rr_min_s < rr_max_s, got {rr_min_s:g}, {rr_max_s:g}")
    t = np.sort(np.asarray(r_times, dtype=float))
    kept = []
    for ti in t:
        if not kept or ti - kept[-1] >= rr_min_s:
            kept.append(ti)
    kept = np.array(kept)
    gap = np.concatenate([[False], np.diff(kept) > rr_max_s]) if kept.size else np.zeros(0, dtype=bool)
    return kept, gap


def classify_premature(r_times, ratio: float = 0.8, history: int = 8) -> np.ndarray:
    """Flag premature beats: ``RR_k < ratio * median(RR_{k-history}, ..., RR_{k-1})`` (causal running median of
    the preceding intervals; at least one needed, so the first two beats are never flagged). The median of the
    preceding intervals stays near the sinus RR with frequent premature beats, since each early interval is
    balanced by its compensatory pause."""
    if not 0 < ratio < 1:
        raise ValueError(f"ratio must be in (0, 1), got {ratio:g}")
    t = np.asarray(r_times, dtype=float)
    rr = np.diff(t)
    flags = np.zeros(t.size, dtype=bool)
    for k in range(1, rr.size):
        ref = np.median(rr[max(0, k - history):k])
        flags[k + 1] = rr[k] < ratio * ref
    return flags
