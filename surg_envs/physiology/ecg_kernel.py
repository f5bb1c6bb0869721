"""Compiled parts of the simulated ECG (Numba): the causal R-peak detection of
:meth:`surg_envs.physiology.ecg.RPeakDetector.update` as one loop, and the per-sample wave sums of
:meth:`~surg_envs.physiology.ecg.SimulatedEcg.extend` (:func:`synthesis`: the Gaussian waves' exponents and
amplitudes in one pass, NumPy's ``exp`` on them in one call, the sums in the NumPy path's order: the same samples
bit for bit).

The detector's rule (``ecg.detect_r_peaks``): sample ``i`` is a peak when ``x[i] - lo > rel_threshold (hi - lo)``
with ``hi``/``lo`` the running maximum/minimum over the trailing window ``[i - w + 1, i]`` (truncated at the start of
the signal), ``hi > lo``, ``x[i] >= x[i - 1]``, ``x[i] > x[i + 1]``, and it lies beyond the refractory period of the
previous peak. The running extremes come from monotonic queues (each sample enters and leaves once) instead of the
van Herk/Gil-Werman block scans of the NumPy path; a maximum or minimum is exact whatever the algorithm and the
threshold test is the same two IEEE operations, so both paths find the same peaks bit for bit
(``tests/test_ecg_kernel.py``). It runs inside every ECG extension (the single env's and the native vector env's
lazy ECG: ``ecg.SimulatedEcg``), ~20x faster than the NumPy scans on a 512-sample block. Compiled on first use (about
a second, once per process, nothing written to disk); without Numba, :func:`detector` returns None and the NumPy
path runs.
"""

from __future__ import annotations

from surg_envs.physiology.lazy_compile import LazyKernel

__all__ = ["detector", "synthesis"]


def detector(compile: bool = True):
    """The compiled ``detect(x, i0, i1, w, refractory, rel_threshold, last) -> (new peaks, last)``, or None
    (``compile=False``: only if it is compiled already in this process)."""
    return _detector.get() if compile else _detector.ready


def synthesis(compile: bool = True):
    """The compiled ``(wave_arguments, accumulate)`` of :meth:`ecg.SimulatedEcg.extend`, or None (module doc;
    ``compile=False``: only if it is compiled already in this process)."""
    return _synthesis.get() if compile else _synthesis.ready


def warm() -> bool:
    """Compile both ECG kernels now (a native heart vector env does, as its many resets pay back the one-off
    compile); True where both are available."""
    return detector() is not None and synthesis() is not None


def _compile_synthesis():
    from numba import njit

    jit = njit(cache=False, fastmath=False, nogil=True)

    @jit
    def wave_arguments(t, tr, scale, amp, ii, pair_k, waves, args, coefs):  # pragma: no cover - compiled
        """For every (beat, sample) pair ``p`` and wave ``(offset, amplitude, width, scales)`` of ``waves``: the
        Gaussian's exponent ``-0.5 ((t - t_R - c) / width)^2`` (``c`` the offset, times ``sqrt(RR)`` for P and T) and
        its amplitude (the R wave's times the beat's), the NumPy path's operations in its order."""
        for p in range(ii.shape[0]):
            k = pair_k[p]
            tt = t[ii[p]] - tr[k]
            for v in range(waves.shape[0]):
                off, a_w, w, scales = waves[v, 0], waves[v, 1], waves[v, 2], waves[v, 3]
                c = off * scale[k] if scales != 0.0 else off
                q = (tt - c) / w
                args[v, p] = -0.5 * (q * q)
                coefs[v, p] = a_w * amp[k] if a_w > 0.5 else a_w * 1.0

    @jit
    def accumulate(x, ii, coefs, e):  # pragma: no cover - compiled
        """``x[ii[p]] += coefs[v, p] e[v, p]``, pairs in order (beat-major: a sample in several beats' windows adds
        them in beat order), waves in order, as the NumPy path's rounds."""
        for p in range(ii.shape[0]):
            i = ii[p]
            acc = x[i]
            for v in range(coefs.shape[0]):
                acc = acc + coefs[v, p] * e[v, p]
            x[i] = acc

    return wave_arguments, accumulate


def _compile():
    import numpy as np
    from numba import njit

    @njit(cache=False, fastmath=False, nogil=True)
    def detect(x, i0, i1, w, refractory, rel_threshold, last):  # pragma: no cover - compiled
        """The peaks among the candidates ``[i0, i1)`` (``x[i1]`` known) after a previous peak at ``last``."""
        s = max(0, i0 - w + 1)
        m = i1 - s
        qmax = np.empty(m, dtype=np.int64)  # indices of decreasing values (front: the window's maximum)
        qmin = np.empty(m, dtype=np.int64)  # indices of increasing values (front: the window's minimum)
        hmax = tmax = hmin = tmin = 0
        out = np.empty(i1 - i0, dtype=np.int64)
        count = 0
        for i in range(s, i1):
            xi = x[i]
            while tmax > hmax and x[qmax[tmax - 1]] <= xi:
                tmax -= 1
            qmax[tmax] = i
            tmax += 1
            while tmin > hmin and x[qmin[tmin - 1]] >= xi:
                tmin -= 1
            qmin[tmin] = i
            tmin += 1
            start = i - w + 1
            while qmax[hmax] < start:
                hmax += 1
            while qmin[hmin] < start:
                hmin += 1
            if i < i0:
                continue
            hi = x[qmax[hmax]]
            lo = x[qmin[hmin]]
            rng = hi - lo
            if rng > 0 and xi - lo > rel_threshold * rng and xi >= x[i - 1] and xi > x[i + 1]:
                if i - last > refractory:
                    out[count] = i
                    count += 1
                    last = i
        return out[:count].copy(), last

    return detect


_detector = LazyKernel(_compile)
_synthesis = LazyKernel(_compile_synthesis)
