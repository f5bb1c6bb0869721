"""The synthetic heart signals of N episodes as arrays (the native vector env's state, ``surg_envs/vector/heart.py``).

Each episode is drawn by the single env's own code (:meth:`HeartSignals.reset` with that env's generator) and
loaded row by row: breath and beat start times, beat amplitudes and the monitor's R-peak and detection times as
``(N, K)`` rows padded with ``inf``, the ECG samples as ``(N, M)`` on the shared sample grid (the simulated ECG and
its R peaks as far as they are computed: they are extended when a query reaches later times). Queries take the
envs' rows ``idx`` and one time per row, and evaluate the same functions the single env's objects call
(``timing.ramp_phase``, ``ecg.monitor_phases``, ``HeartMotionModel.pose`` (Eq. 7), ``twist_by_central_differences``),
with exact batched equivalents of their ``searchsorted`` look-ups.

Only the synthetic path (motion model, simulated ECG) is batched: an env with a recording or a supplied ECG is
refused (:func:`is_synthetic`; the vector entry point then falls back to the single envs).
"""

from __future__ import annotations

import numpy as np

from surg_envs.physiology.ecg import monitor_phases
from surg_envs.physiology.heart_motion import HeartMotionModel
from surg_envs.physiology.heart_signals import FD_STEP, HeartSignals, twist_by_central_differences
from surg_envs.physiology.timing import CYCLE_PHASE_TOP, padded_cycle_index, ramp_phase


def is_synthetic(signals: HeartSignals) -> bool:
    """Whether the signals come from the motion model and the simulated ECG (no recording, no supplied ECG)."""
    return signals.recording is None and signals.user_ecg is None


class PaddedRows:
    """``(N, K)`` float rows of different lengths, padded with ``fill`` (at least one pad per row); ``K`` grows as
    needed. ``k``: each row's last looked-up index, the hint of the next look-up (:meth:`BatchHeartSignals._cycle`)."""

    def __init__(self, num_envs: int, fill: float = np.inf, capacity: int = 8):
        self.fill = fill
        self.a = np.full((num_envs, capacity), fill)
        self.size = np.zeros(num_envs, dtype=np.int64)
        self.k = np.zeros(num_envs, dtype=np.int64)

    def set(self, i: int, values: np.ndarray) -> None:
        values = np.asarray(values, dtype=float)
        if values.size >= self.a.shape[1]:
            grow = np.full((self.a.shape[0], 2 * values.size + 1 - self.a.shape[1]), self.fill)
            self.a = np.concatenate([self.a, grow], axis=1)
        self.a[i] = self.fill
        self.a[i, :values.size] = values
        self.size[i] = values.size
        self.k[i] = 0


class BatchHeartSignals:
    """Heart pose, phases and ECG of N synthetic episodes (module docstring)."""

    def __init__(self, motion: HeartMotionModel, num_envs: int, heart_period: float):
        self.motion = motion
        self.heart_period = float(heart_period)
        self.breaths = PaddedRows(num_envs)
        self.beats = PaddedRows(num_envs)
        self.beat_amplitudes = PaddedRows(num_envs, fill=1.0)
        self.peaks = PaddedRows(num_envs)
        self.detections = PaddedRows(num_envs)
        self.ecg_t: np.ndarray | None = None
        self.ecg: np.ndarray | None = None
        self.num_envs = num_envs
        self._sims: list = [None] * num_envs
        self.valid_until = np.full(num_envs, -np.inf)

    def load(self, i: int, sig: HeartSignals) -> None:
        """Copy episode ``i``'s signals (after ``sig.reset(rng)``). The simulated ECG and its R peaks are computed
        lazily (:class:`~surg_envs.physiology.ecg.SimulatedEcg`): the rows hold what is computed so far and are
        extended when a query reaches ``valid_until`` (:meth:`_extend`)."""
        if not is_synthetic(sig):
            raise ValueError("BatchHeartSignals holds synthetic signals only (no recording, no supplied ECG)")
        self.breaths.set(i, sig.breaths.starts)
        self.beats.set(i, sig.beats.starts)
        self.beat_amplitudes.set(i, sig.beats.amplitudes)
        sim = sig.simulated_ecg
        if self.ecg_t is None:
            self.ecg_t = sim.t.copy()
            self.ecg = np.zeros((self.num_envs, sim.t.size))
        elif sim.t.size != self.ecg_t.size or not np.array_equal(sim.t, self.ecg_t):
            raise ValueError("the simulated ECGs of a batch must share one sample grid")
        self._sims[i] = sim
        self._copy(i)

    def _copy(self, i: int) -> None:
        sim = self._sims[i]
        peaks = sim.detector.peaks
        self.peaks.set(i, sim.t[peaks])
        self.detections.set(i, sim.t[peaks + 1])
        self.ecg[i] = sim.x
        self.valid_until[i] = sim.valid_until

    def _extend(self, idx: np.ndarray, t: np.ndarray) -> None:
        """Compute the lazy ECGs of the rows whose query time reached their ``valid_until``."""
        stale = t >= self.valid_until[idx]
        if stale.any():
            for j in np.flatnonzero(stale):
                i = int(idx[j])
                self._sims[i].ensure(float(t[j]))
                self._copy(i)

    def _cycle(self, rows: PaddedRows, idx: np.ndarray, t: np.ndarray, keep: bool = True
               ) -> tuple[np.ndarray, np.ndarray]:
        """Cycle index and phase of each row at ``t``: ``padded_cycle_index``, exactly, evaluated only for the rows
        whose hint (the index of their last look-up) does not hold ``t`` in its cycle (``keep``: store the new
        indices as hints; the queries at the current time do, the others at nearby times not)."""
        a = rows.a
        k = rows.k[idx]
        t0, t1 = a[idx, k], a[idx, k + 1]
        miss = ~((t0 <= t) & (t < t1))
        if miss.any():
            m = np.flatnonzero(miss)
            im = idx[m]
            km = padded_cycle_index(a[im], rows.size[im], t[m])
            k[m], t0[m], t1[m] = km, a[im, km], a[im, km + 1]
            if keep:
                rows.k[im] = km
        return k, ramp_phase(t, t0, t1 - t0, CYCLE_PHASE_TOP)

    def _monitor(self, idx: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The monitor's phase at ``t`` (``monitor_phases``), its detection index found from the rows' hints."""
        self._extend(idx, t)
        det = self.detections.a
        k = self.detections.k[idx]
        seen = np.where(k < 0, True, det[idx, np.maximum(k, 0)] <= t)
        miss = ~(seen & (det[idx, k + 1] > t))
        if miss.any():
            m = np.flatnonzero(miss)
            im = idx[m]
            k[m] = np.count_nonzero(det[im] <= t[m][:, None], axis=1) - 1
            self.detections.k[im] = k[m]
        return monitor_phases(self.peaks.a, det, self.heart_period, t, k=k, rows=idx)

    def phases(self, idx: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(true phi_d, true phi_h, observed phi_d, observed phi_h)`` (the ventilator reports the true phi_d)."""
        _, phi_d = self._cycle(self.breaths, idx, t)
        _, phi_h = self._cycle(self.beats, idx, t)
        return phi_d, phi_h, phi_d, self._monitor(idx, t)

    def pose(self, idx: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True ``(quat, pos)`` of the area of interest at times ``t`` other than the current one (latency, finite
        differences), Eq. 7."""
        return self.pose_and_phases(idx, t, keep=False)[:2]

    def pose_and_phases(self, idx: np.ndarray, t: np.ndarray, keep: bool = True) -> tuple[np.ndarray, ...]:
        """``(quat, pos, true phi_d, true phi_h)`` (one look-up of the schedules for both)."""
        phi_d, phi_h, amp = self.phases_and_amplitude(idx, t, keep)
        return (*self.motion.pose(phi_d, phi_h, amp), phi_d, phi_h)

    def phases_and_amplitude(self, idx: np.ndarray, t: np.ndarray, keep: bool = True) -> tuple[np.ndarray, ...]:
        """``(true phi_d, true phi_h, beat amplitude)`` at ``t``: the inputs of Eq. 7 (``keep``: :meth:`_cycle`)."""
        _, phi_d = self._cycle(self.breaths, idx, t, keep)
        k, phi_h = self._cycle(self.beats, idx, t, keep)
        return phi_d, phi_h, self.beat_amplitudes.a[idx, k]

    def monitor_phase(self, idx: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The cardiac phase the monitor reports (the observed phi_h)."""
        return self._monitor(idx, t)

    def twist(self, idx: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True twist and its derivative by central differences (as :meth:`HeartSignals.twist`)."""
        h = FD_STEP
        return twist_by_central_differences(self.pose(idx, t - h), self.pose(idx, t), self.pose(idx, t + h), h)

    def ecg_at(self, idx: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The latest ECG sample at ``t`` (mV), as :meth:`HeartSignals.ecg_at`."""
        self._extend(idx, t)
        j = np.minimum(np.searchsorted(self.ecg_t, t, side="right") - 1, self.ecg_t.size - 1)
        return self.ecg[idx, j]
