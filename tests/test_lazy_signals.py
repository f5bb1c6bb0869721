"""The reset-cost shortcuts of the heart signals and the native vector envs are exact (issue 18): the lazily computed
simulated ECG and its R peaks, the block-drawn cycle schedules and the block-drawn observation noise reproduce the
straightforward computations bit for bit, the generators included."""

import numpy as np
import pytest

from surg_envs.physiology.ecg import _WAVES, RPeakDetector, SimulatedEcg, detect_r_peaks, synthesize_ecg
from surg_envs.physiology.timing import CycleSchedule, random_schedule
from surg_envs.vector.base import NoiseBlocks


def _eager_ecg(beats, t0, t1, fs, rng, noise_std):
    """The ECG synthesis as a plain loop over beats and waves (the definition the lazy one must reproduce)."""
    t = np.arange(int(np.floor(t0 * fs)), int(np.ceil(t1 * fs))) / fs
    ecg = np.zeros_like(t)
    starts = beats.starts
    rr = np.diff(starts)
    for k in range(starts.size - 1):
        tr, scale = starts[k], np.sqrt(rr[k])
        lo, hi = np.searchsorted(t, [tr - 0.4 * scale, tr + 0.6 * scale])
        tt = t[lo:hi] - tr
        amp = 1.0 + 0.5 * (beats.amplitudes[k] - 1.0)
        for off, a, w, scales in _WAVES:
            c = off * scale if scales else off
            ecg[lo:hi] += a * (amp if a > 0.5 else 1.0) * np.exp(-0.5 * ((tt - c) / w) ** 2)
    ecg += noise_std * rng.standard_normal(t.size)
    f, ph = rng.uniform(0.15, 0.3), rng.uniform(0, 2 * np.pi)
    ecg += 0.05 * np.sin(2 * np.pi * f * t + ph)
    return t, ecg


def _loop_peaks(x, fs):
    """The R-peak rule of ``detect_r_peaks`` sample by sample (running extremes by brute force)."""
    w = max(3, int(2.0 * fs))
    refractory, last, peaks = int(0.25 * fs), -int(0.25 * fs) - 1, []
    for i in range(max(1, w // 2), x.size - 1):
        win = x[max(0, i - w + 1):i + 1]
        hi, lo = win.max(), win.min()
        if hi - lo > 0 and x[i] - lo > 0.5 * (hi - lo) and x[i] >= x[i - 1] and x[i] > x[i + 1] \
                and i - last > refractory:
            peaks.append(i)
            last = i
    return np.array(peaks, dtype=int)


@pytest.mark.parametrize("seed", range(6))
def test_lazy_ecg_in_any_blocks_equals_the_eager_synthesis_bit_for_bit(seed):
    period = [1.1, 0.35, 2.5][seed % 3]
    beats = random_schedule(np.random.default_rng(seed), period, -3.0, 22.0, 0.1, 0.05, 0.1, 0.3 * (seed % 2))
    t_ref, ref = _eager_ecg(beats, -3.0, 23.0, 500.0, np.random.default_rng(seed), 0.02)
    rng = np.random.default_rng(seed)
    sim = SimulatedEcg(beats, -3.0, 23.0, 500.0, rng, 0.02)
    ref_rng = np.random.default_rng(seed)
    _eager_ecg(beats, -3.0, 23.0, 500.0, ref_rng, 0.02)
    assert rng.random() == ref_rng.random()  # the generator drew the same numbers at construction
    blocks = np.random.default_rng(100 + seed)
    while sim.n < sim.t.size:
        sim.extend(sim.n + int(blocks.integers(1, 2000)))
    np.testing.assert_array_equal(sim.t, t_ref)
    assert np.array_equal(sim.x.view(np.int64), ref.view(np.int64))
    peaks = _loop_peaks(ref, 500.0)
    np.testing.assert_array_equal(sim.detector.peaks, peaks)
    np.testing.assert_array_equal(detect_r_peaks(ref, 500.0)[0], peaks)
    _, whole = synthesize_ecg(beats, -3.0, 23.0, 500.0, np.random.default_rng(seed), 0.02)
    assert np.array_equal(whole.view(np.int64), ref.view(np.int64))


def test_lazy_ecg_queries_see_final_samples_and_every_detection_made_by_then():
    beats = random_schedule(np.random.default_rng(3), 1.1, -3.0, 22.0, 0.03, 0.02, 0.05)
    _, ref = _eager_ecg(beats, -3.0, 23.0, 500.0, np.random.default_rng(3), 0.02)
    peaks = _loop_peaks(ref, 500.0)
    sim = SimulatedEcg(beats, -3.0, 23.0, 500.0, np.random.default_rng(3), 0.02)
    for t in (0.0, 0.004, 1.5, 1.51, 7.0, 19.99):
        sim.ensure(t)
        j = int(np.searchsorted(sim.t, t, side="right")) - 1
        assert sim.n > j and sim.x[j] == ref[j] and t < sim.valid_until
        made = peaks[sim.t[peaks + 1] <= t]  # detections made by time t
        np.testing.assert_array_equal(sim.detector.peaks[:made.size], made)
        if t < 2.0:
            assert sim.n < 5000  # an episode that ends early does not pay for the rest of the signal


def test_incremental_detector_equals_one_pass_on_noise_and_short_signals():
    x = np.random.default_rng(0).standard_normal(3000)
    one = RPeakDetector(x, 100.0)
    one.update(x.size)
    inc = RPeakDetector(x, 100.0)
    for n in range(0, x.size + 7, 37):
        inc.update(n)
    np.testing.assert_array_equal(inc.peaks, one.peaks)
    np.testing.assert_array_equal(one.peaks, _loop_peaks(x, 100.0))
    for size in (0, 1, 2, 5):
        assert detect_r_peaks(np.ones(size), 500.0)[0].size == 0


def _loop_schedule(rng, mean_period, t_start, t_end, drift_std, jitter_std, amplitude_std):
    rho = 0.95
    drift = rng.normal(0.0, drift_std)
    starts, amps = [t_start - rng.uniform(0.0, mean_period)], []
    while starts[-1] <= t_end + 2 * mean_period:
        drift = rho * drift + np.sqrt(1 - rho**2) * drift_std * rng.standard_normal()
        period = mean_period * np.exp(drift) * (1.0 + jitter_std * rng.standard_normal())
        amps.append(max(1.0 + amplitude_std * rng.standard_normal(), 0.1))
        starts.append(starts[-1] + max(period, 0.2 * mean_period))
    return CycleSchedule(np.array(starts), np.array(amps + [1.0]))


@pytest.mark.parametrize("seed", range(40))
def test_block_drawn_schedule_equals_the_cycle_loop_and_leaves_the_generator_alike(seed):
    p = np.random.default_rng(seed)
    args = (float(p.uniform(0.3, 20.0)), -3.0, float(p.uniform(0.1, 60.0)), float(p.choice([0.0, 0.03, 0.3])),
            float(p.choice([0.0, 0.02, 0.3])), float(p.choice([0.0, 0.05, 0.5])))
    a_rng, b_rng = np.random.default_rng(seed), np.random.default_rng(seed)
    a, b = random_schedule(a_rng, *args), _loop_schedule(b_rng, *args)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.amplitudes, b.amplitudes)
    assert a_rng.random() == b_rng.random()


def test_noise_blocks_give_each_env_its_own_stream_and_settle_the_generator():
    k, steps = 6, [3, 64, 65, 200]
    rngs = [np.random.default_rng(s) for s in range(len(steps))]
    refs = [np.random.default_rng(s) for s in range(len(steps))]
    blocks = NoiseBlocks(rngs, k, block=64)
    for t in range(max(steps)):
        idx = np.array([i for i, s in enumerate(steps) if t < s])
        z = blocks.take(idx)
        for j, i in enumerate(idx):
            np.testing.assert_array_equal(z[j], refs[i].standard_normal(k))
    for i in range(len(steps)):
        blocks.settle(i)
        assert rngs[i].uniform() == refs[i].uniform()  # a reset's draws see the single env's generator
        blocks.settle(i)  # settling twice changes nothing
        assert rngs[i].uniform() == refs[i].uniform()


def test_lazy_ecg_with_windows_out_of_order_equals_the_eager_synthesis():
    """A short RR followed by a long one: the later beat's window starts before the earlier one's (the general
    ordering path of the block-wise sums)."""
    beats = CycleSchedule(np.array([-3.5, -2.4, -1.0, 0.0, 0.2, 3.1, 3.3, 6.2, 7.3, 8.4]))
    sim = SimulatedEcg(beats, -3.0, 8.0, 500.0, np.random.default_rng(1), 0.02)
    assert not sim._ordered
    for n in (700, 1500, 1501, 2600, 4000, 6000):
        sim.extend(n)
    _, ref = _eager_ecg(beats, -3.0, 8.0, 500.0, np.random.default_rng(1), 0.02)
    assert np.array_equal(sim.x.view(np.int64), ref.view(np.int64))


def test_batch_rotations_equal_se3_bit_for_bit_with_its_memory_layout():
    from surg_envs.geometry import se3
    from surg_envs.physiology import batch_rotations as br

    for seed in range(30):
        r = np.random.default_rng(seed)
        big = r.standard_normal((int(r.integers(1, 200)), 9)) * r.choice([1e-3, 1.0, 1e3])
        p, v = big[:, 5:9], big[:, 3:6]
        for q in (big[:, 2:6], np.ascontiguousarray(big[:, 1:5])):
            for a, b in ((se3.quat_to_mat(q), br.quat_to_mat(q)), (se3.quat_mul(q, p), br.quat_mul(q, p)),
                         (se3.compose_pose(q, v, p, v)[1], br.compose_pose(q, v, p, v)[1])):
                assert a.strides == b.strides  # later reductions sum in an order that depends on the layout
                assert np.array_equal(a.view(np.int64), b.view(np.int64))
    assert br.quat_to_mat(np.array([1.0, 0, 0, 0])).shape == (3, 3)  # other shapes: se3's own
