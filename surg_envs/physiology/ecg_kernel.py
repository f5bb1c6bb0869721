"""Compiled causal R-peak detection (Numba): :meth:`surg_envs.physiology.ecg.RPeakDetector.update` as one loop.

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

__all__ = ["detector"]

_kernel = None
_failed = False


def detector():
    """The compiled ``detect(x, i0, i1, w, refractory, rel_threshold, last) -> (new peaks, last)``, or None."""
    global _kernel, _failed
    if _kernel is None and not _failed:
        try:
            _kernel = _compile()
        except Exception:  # noqa: BLE001 - no Numba, or no compiler for this platform: the NumPy path runs
            _failed = True
    return _kernel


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
