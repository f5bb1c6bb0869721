"""Breathing and heartbeat timing: cycle start times, and the phase as a linear ramp between them.

The cardiac phase follows the paper's footnote (Duindam & Sastry, Sec. III): a linear interpolation from 0 to 1
between consecutive beats. Variability (slow rate drift, beat-to-beat jitter, premature beats) is drawn from the
generator passed in (the env's ``np_random``).
"""

from __future__ import annotations

import numpy as np


#: the largest phase a cycle reports (the phase lies in [0, 1))
CYCLE_PHASE_TOP = 1.0 - 1e-12


def ramp_phase(t, t0, length, top: float):
    """The linear phase ramp of the paper's footnote, ``(t - t0) / length`` clipped to ``[0, top]`` (scalars, or
    arrays over a batch: the single env's schedules and the native vector env's padded rows call this)."""
    if np.ndim(t) == 0 and np.ndim(t0) == 0 and np.ndim(length) == 0:
        return min(max((float(t) - t0) / length, 0.0), top)
    return np.clip((np.asarray(t) - t0) / length, 0.0, top)


def padded_cycle_index(starts: np.ndarray, sizes: np.ndarray, t: np.ndarray) -> np.ndarray:
    """:meth:`CycleSchedule.index` for a batch: row ``i`` of ``starts`` holds schedule ``i``'s ``sizes[i]`` start
    times padded with ``inf``; ``t`` one time per row. ``searchsorted(side="right") - 1`` is the count of starts
    ``<= t`` minus one (exactly, ties included), clipped to ``[0, size - 2]``."""
    k = np.count_nonzero(starts <= np.asarray(t)[:, None], axis=1) - 1
    return np.clip(k, 0, sizes - 2)


class CycleSchedule:
    """Cycle start times ``t_0 < t_1 < ...``; ``phase(t) = (t - t_k) / (t_{k+1} - t_k)`` on ``[t_k, t_{k+1})``."""

    def __init__(self, starts: np.ndarray, amplitudes: np.ndarray | None = None):
        starts = np.asarray(starts, dtype=float)
        if starts.ndim != 1 or starts.size < 2 or np.any(np.diff(starts) <= 0):
            raise ValueError("cycle start times must be a strictly increasing sequence of at least two values")
        self.starts = starts
        self.amplitudes = np.ones(starts.size) if amplitudes is None else np.asarray(amplitudes, dtype=float)

    def index(self, t):
        if type(t) is float:  # the single envs' per-step query: the same look-up without NumPy's dispatch
            return min(max(int(self.starts.searchsorted(t, "right")) - 1, 0), self.starts.size - 2)
        k = np.searchsorted(self.starts, t, side="right") - 1
        if np.ndim(k) == 0:
            return min(max(int(k), 0), self.starts.size - 2)
        return np.clip(k, 0, self.starts.size - 2)

    def phase(self, t):
        if type(t) is float:
            return self.phase_index(t)[0]
        k = self.index(t)
        t0, t1 = self.starts[k], self.starts[k + 1]
        return ramp_phase(t, t0, t1 - t0, CYCLE_PHASE_TOP)

    def phase_index(self, t: float) -> tuple[float, int]:
        """``(phase(t), index(t))`` of one time (a float), from one look-up (:func:`ramp_phase`'s scalar
        branch)."""
        k = self.index(t)
        t0, t1 = float(self.starts[k]), float(self.starts[k + 1])
        return min(max((t - t0) / (t1 - t0), 0.0), CYCLE_PHASE_TOP), k

    def amplitude(self, t) -> np.ndarray:
        return self.amplitudes[self.index(t)]


def random_schedule(rng: np.random.Generator, mean_period: float, t_start: float, t_end: float,
                    drift_std: float, jitter_std: float, amplitude_std: float = 0.0,
                    premature_prob: float = 0.0) -> CycleSchedule:
    """Cycles covering ``[t_start, t_end]``: period ``mean_period * exp(drift) * (1 + jitter)`` where ``drift`` is a
    slow AR(1) process (correlation 0.95 per cycle, stationary std ``drift_std``) and ``jitter`` white
    (``jitter_std``). With ``premature_prob``, a cycle is premature (60 % of the period) and followed by a
    compensatory pause (140 %), as for a premature ventricular contraction. Amplitudes ``~ N(1, amplitude_std)``,
    premature beats weaker (60 %)."""
    rho = 0.95
    drift = rng.normal(0.0, drift_std)
    t = t_start - rng.uniform(0.0, mean_period)  # a random phase at t_start
    if premature_prob <= 0:
        return _regular_schedule(rng, mean_period, t_end, drift_std, jitter_std, amplitude_std, drift, t)
    starts, amps = [t], []
    pending_pause = False
    while starts[-1] <= t_end + 2 * mean_period:
        drift = rho * drift + np.sqrt(1 - rho**2) * drift_std * rng.standard_normal()
        period = mean_period * np.exp(drift) * (1.0 + jitter_std * rng.standard_normal())
        amp = 1.0 + amplitude_std * rng.standard_normal()
        if pending_pause:
            period *= 1.4
            pending_pause = False
        elif premature_prob > 0 and rng.random() < premature_prob:
            period *= 0.6
            amp *= 0.6
            pending_pause = True
        starts.append(starts[-1] + max(period, 0.2 * mean_period))
        amps.append(max(amp, 0.1))
    amps.append(1.0)
    return CycleSchedule(np.array(starts), np.array(amps))


def _regular_schedule(rng, mean_period, t_end, drift_std, jitter_std, amplitude_std, drift, t) -> CycleSchedule:
    """:func:`random_schedule`'s loop without premature cycles, bit for bit, from blocks of draws: each cycle takes
    three standard normals (drift, jitter, amplitude) in that order, so the cycles' normals are drawn as arrays
    (blocks of about the expected number of cycles, continued until a start passes the limit), the cycles computed
    with the loop's operations, and the generator then set back and advanced by exactly the normals the cycles
    used."""
    rho = 0.95
    limit = t_end + 2 * mean_period
    state = rng.bit_generator.state
    c = np.sqrt(1 - rho**2) * drift_std
    m_block = int((limit - t) / mean_period * 1.2) + 8
    zs, parts, last = [], [np.array([t])], t
    while True:
        z = rng.standard_normal(3 * m_block).reshape(m_block, 3)
        drifts = []
        for zk in z[:, 0].tolist():  # the AR(1) drift, in the loop's order of operations
            drift = rho * drift + c * zk
            drifts.append(drift)
        period = mean_period * np.exp(np.array(drifts)) * (1.0 + jitter_std * z[:, 1])
        starts = np.cumsum(np.concatenate([[last], np.maximum(period, 0.2 * mean_period)]))[1:]  # sequential sums
        zs.append(z)
        parts.append(starts)
        if starts[-1] > limit:
            break
        last = float(starts[-1])
    starts = np.concatenate(parts)
    z = np.concatenate(zs)
    m = int(np.argmax(starts > limit))  # cycles drawn: the loop stops at the first start beyond the limit
    rng.bit_generator.state = state
    rng.standard_normal(3 * m)
    amps = np.maximum(1.0 + amplitude_std * z[:m, 2], 0.1)
    return CycleSchedule(starts[:m + 1], np.append(amps, 1.0))
