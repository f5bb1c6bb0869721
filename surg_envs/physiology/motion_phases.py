"""Respiratory and cardiac phases estimated causally from the motion of a heart surface, counting cycles right.

For a recording without a ventilator signal or an ECG, the phases a controller needs must come from the motion
itself. Every value at time ``t_n`` uses samples up to ``t_n`` only (what a monitor could report live).

1. **Cardiac period** ``T_h``: every ``update_s``, the autocorrelation of the differenced positions (summed over
   the three axes; differencing weights the heartbeat ~6x over breathing) over the trailing ``cardiac_window_s``;
   ``T_h`` is the smallest lag in ``[1/hr_max, 1/hr_min]`` whose autocorrelation is a local maximum within 90 % of
   the largest in that range (so the second multiple of the period, which correlates as well, is not taken).
2. **Separation**: ``r(m) = mean(x[m-h .. m+h])`` with ``2h + 1 ~ T_h / dt`` (a centred moving average over one
   cardiac period: it removes a periodic heartbeat exactly and keeps breathing), ``c(m) = x(m) - r(m)``. Both
   are available at ``t_{m+h}``: the separation costs half a cardiac period of latency, not a lag of the signals.
3. **Fiducials**: ``c`` (or ``r``) projected on its principal axis over the trailing window (sign kept
   consistent between updates). The first fiducial is the maximum of the projection over
   ``[k - 0.85 T, k + 0.15 T]``; each later one the maximum over ``[f + 0.75 T, f + 1.25 T]`` after the previous
   one ``f``: exactly one per cycle, on the same feature of the waveform (a "local maximum of a short window"
   rule counts the secondary maxima of a harmonic-rich waveform as cycles).
4. **Phase**: free-running, ``phi += dt / T`` with the current period estimate, re-anchored at each new fiducial
   ``t_f`` to ``(t - t_f) / T`` (plus the nearest whole cycle): it never holds at 1 between detections, and
   re-anchoring moves it by the timing error of one cycle only.
5. **Respiration present?** From ``r`` over the trailing ``respiration_window_s``: its standard deviation about
   its linear trend must exceed ``max(min_respiration_m, respiration_ratio * std(c))``; otherwise (a phantom,
   an apnoea) the respiratory phase is 0 throughout, the respiratory component is switched off. Its period
   ``T_d`` comes from the autocorrelation of ``r`` (lags ``1/rr_max .. 1/rr_min``), fiducials as in step 3.

Before an estimate exists (the first ~3 s for the heartbeat, ~10 s for breathing) the phase is 0. Returned arrays
let a consumer see which: ``period_h``/``period_d`` are NaN there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HR_RANGE_HZ = (0.5, 3.0)
RR_RANGE_HZ = (0.08, 0.5)


@dataclass
class MotionPhases:
    """Causal phase estimates at the sample times: ``phi_d``, ``phi_h`` in [0, 1); ``period_d``, ``period_h``
    (s, NaN before an estimate); ``respiration`` (bool, whether breathing was detected at each time)."""

    phi_d: np.ndarray
    phi_h: np.ndarray
    period_d: np.ndarray
    period_h: np.ndarray
    respiration: np.ndarray


def autocorrelation_period(x: np.ndarray, dt: float, f_range: tuple[float, float]) -> float | None:
    """Step 1: the fundamental period (s) of the rows of ``x`` (n, d) from their summed, normalised
    autocorrelation; None when no lag in range correlates positively."""
    x = x - x.mean(axis=0)
    n = x.shape[0]
    lo, hi = int(np.ceil(1.0 / (f_range[1] * dt))), int(np.floor(1.0 / (f_range[0] * dt)))
    hi = min(hi, int(0.7 * n))
    if hi <= lo + 2:
        return None
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(x, nfft, axis=0)
    ac = np.fft.irfft(np.sum(np.abs(spec) ** 2, axis=1), nfft)[: hi + 2]
    if ac[0] <= 0:
        return None
    ac = ac / ac[0] * n / (n - np.arange(ac.size))  # unbiased
    seg = ac[lo:hi + 1]
    best = seg.max()
    if best <= 0.2:
        return None
    for k in range(1, seg.size - 1):
        if seg[k] >= seg[k - 1] and seg[k] >= seg[k + 1] and seg[k] >= 0.9 * best:
            # parabolic refinement of the peak lag
            den = seg[k - 1] - 2 * seg[k] + seg[k + 1]
            off = 0.5 * (seg[k - 1] - seg[k + 1]) / den if den < 0 else 0.0
            return (lo + k + off) * dt
    return (lo + int(np.argmax(seg))) * dt


class _Fiducials:
    """Step 3, streaming: feed projected samples in order; reports each fiducial's index once decided.

    The first fiducial is the maximum over ``[k - 0.85 T, k + 0.15 T]``; each later one is the maximum over
    ``[f + 0.75 T, f + 1.25 T]`` after the previous ``f``, decided at the window's end, so that consecutive
    fiducials mark the same feature of the waveform (a harmonic-rich cycle has several similar maxima; letting
    the largest win anywhere makes the mark hop between them)."""

    def __init__(self):
        self.values: list[float] = []
        self.last = None
        self.offset = None  # sample index of values[0]

    def push(self, index: int, value: float, period_samples: float) -> int | None:
        """Add sample ``index`` (consecutive indices); returns the fiducial's sample index when one is decided."""
        if self.offset is None:
            self.offset = index
        self.values.append(value)
        k = self._push(period_samples)
        return None if k is None else k + self.offset

    def _push(self, period_samples: float) -> int | None:
        m = len(self.values) - 1
        if self.last is None:
            back, ahead = int(0.85 * period_samples), max(1, int(0.15 * period_samples))
            k = m - ahead
            if k < back:
                return None
            v = self.values[k]
            if v >= max(self.values[k - back:m + 1]) and v > self.values[k - 1]:
                self.last = k
                return k
            return None
        lo, hi = self.last + int(0.75 * period_samples), self.last + int(1.25 * period_samples)
        if m < hi:
            return None
        k = lo + int(np.argmax(self.values[lo:hi + 1]))
        self.last = k
        return k


def _principal_axis(x: np.ndarray, prev: np.ndarray | None) -> np.ndarray:
    _, _, vt = np.linalg.svd(x - x.mean(axis=0), full_matrices=False)
    a = vt[0]
    if prev is not None and a @ prev < 0:
        a = -a
    return a


def estimate_motion_phases(pos: np.ndarray, dt: float, *, update_s: float = 0.5, cardiac_window_s: float = 8.0,
                           respiration_window_s: float = 20.0, min_respiration_m: float = 2e-4,
                           respiration_ratio: float = 0.15) -> MotionPhases:
    """Causal phases from positions ``pos`` (n, 3) sampled every ``dt`` s (steps 1-5 of the module docstring)."""
    pos = np.asarray(pos, dtype=float)
    n = pos.shape[0]
    out = MotionPhases(np.zeros(n), np.zeros(n), np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=bool))
    csum = np.concatenate([np.zeros((1, 3)), np.cumsum(pos, axis=0)])
    every = max(1, int(round(update_s / dt)))
    t_h = t_d = None
    resp_on = False
    c_list, r_list = [], []  # separated signals, index m
    axis_c = axis_r = None
    fid_c, fid_r = _Fiducials(), _Fiducials()
    last_fid_h = last_fid_d = None
    n_proc = 0  # separated samples computed so far
    acc_h = acc_d = None  # unwrapped phases
    new_h = new_d = False
    for i in range(n):
        if i % every == 0:
            w0 = max(0, i + 1 - int(cardiac_window_s / dt))
            if i + 1 - w0 >= int(3.0 / dt):
                est = autocorrelation_period(np.diff(pos[w0:i + 1], axis=0), dt, HR_RANGE_HZ)
                t_h = est if est is not None else t_h
            if t_h is not None and len(c_list) >= int(2.0 * t_h / dt):
                c_arr = np.array(c_list[-int(cardiac_window_s / dt):])
                axis_c = _principal_axis(c_arr, axis_c)
            if t_h is not None and len(r_list) >= int(8.0 / dt):
                r_arr = np.array(r_list[-int(respiration_window_s / dt):])
                tt = np.arange(r_arr.shape[0])
                detr = r_arr - np.polyval(np.polyfit(tt, r_arr, 1), tt[:, None]) if r_arr.shape[0] > 2 else r_arr
                c_std = np.sqrt(np.sum(np.var(np.array(c_list[-r_arr.shape[0]:]), axis=0)))
                r_std = np.sqrt(np.sum(np.var(detr, axis=0)))
                resp_on = r_std > max(min_respiration_m, respiration_ratio * c_std)
                est = autocorrelation_period(r_arr, dt, RR_RANGE_HZ)
                t_d = est if est is not None else t_d
                axis_r = _principal_axis(r_arr, axis_r)
        if t_h is not None:
            h = max(1, int(round(0.5 * t_h / dt)))
            while n_proc <= i - h:  # sample m = n_proc is now separable
                m = n_proc
                lo, hi = max(0, m - h), min(n, m + h + 1)
                r = (csum[hi] - csum[lo]) / (hi - lo)
                r_list.append(r)
                c_list.append(pos[m] - r)
                if axis_c is not None and (f := fid_c.push(m, float((pos[m] - r) @ axis_c), t_h / dt)) is not None:
                    last_fid_h, new_h = f, True
                if axis_r is not None and t_d is not None:
                    if (f := fid_r.push(m, float(r @ axis_r), t_d / dt)) is not None:
                        last_fid_d, new_d = f, True
                n_proc += 1
        if last_fid_h is not None:
            acc_h = _advance(acc_h, i, last_fid_h, new_h, dt, t_h)
            out.phi_h[i] = np.mod(acc_h, 1.0)
            out.period_h[i] = t_h
        out.respiration[i] = resp_on
        if resp_on and last_fid_d is not None and t_d is not None:
            acc_d = _advance(acc_d, i, last_fid_d, new_d, dt, t_d)
            out.phi_d[i] = np.mod(acc_d, 1.0)
            out.period_d[i] = t_d
        else:
            acc_d = None
        new_h = new_d = False
    return out


def _advance(acc: float | None, i: int, fid: int, anchored: bool, dt: float, period: float) -> float:
    """Step 4 on an unwrapped accumulator: advance by ``dt / T``; at a new fiducial, move to ``(t - t_f) / T``
    plus the whole cycle nearest to the free-running value (a change of ``T`` never makes the phase jump)."""
    anchor = (i - fid) * dt / period
    if acc is None:
        return anchor
    acc += dt / period
    if anchored:
        acc = anchor + np.round(acc - anchor)
    return acc


def count_wraps(phi: np.ndarray) -> int:
    """Cycles completed by a phase sequence: the number of drops by more than half a cycle."""
    return int(np.sum(np.diff(np.asarray(phi, dtype=float)) < -0.5))
