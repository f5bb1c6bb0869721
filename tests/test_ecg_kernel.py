"""The compiled R-peak detector (``surg_envs/physiology/ecg_kernel.py``) finds exactly the NumPy detector's peaks."""

from __future__ import annotations

import numpy as np
import pytest

from surg_envs.physiology import ecg_kernel
from surg_envs.physiology.ecg import RPeakDetector, SimulatedEcg
from surg_envs.physiology.timing import random_schedule


def _peaks(x, fs, compiled, blocks, monkeypatch, **kw):
    monkeypatch.setattr(RPeakDetector, "compiled", compiled)
    det = RPeakDetector(x, fs, **kw)
    for n in blocks:
        det.update(n)
    return det.peaks.copy(), det._last, det._next


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_detector_equals_numpy_in_any_blocks(seed, monkeypatch):
    """On simulated ECGs (arrhythmic schedules, noise; quantised, with ties) and on plain noise, updated in random
    blocks: the same peaks,
    the same refractory state and the same next candidate as the NumPy path."""
    if ecg_kernel.detector() is None:
        pytest.skip("numba unavailable")
    rng = np.random.default_rng(seed)
    beats = random_schedule(rng, 0.8, -4.0, 26.0, 0.1, 0.05, 0.1, premature_prob=0.1)
    monkeypatch.setattr(RPeakDetector, "compiled", False)
    sim = SimulatedEcg(beats, -3.0, 23.0, 500.0, rng, 0.02)
    x = sim.samples().copy()
    noise = rng.standard_normal(3000)
    for sig, fs, kw in ((x, 500.0, {}), (noise, 100.0, {"refractory_s": 0.05, "window_s": 0.3}),
                        (x[:700], 500.0, {}), (np.round(x, 1), 500.0, {})):  # quantised: plateaus, ties
        cuts = np.sort(rng.integers(0, sig.size + 5, 6))
        blocks = [*cuts.tolist(), sig.size]
        want = _peaks(sig, fs, False, blocks, monkeypatch, **kw)
        got = _peaks(sig, fs, True, blocks, monkeypatch, **kw)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1:] == want[1:]
        one = _peaks(sig, fs, True, [sig.size], monkeypatch, **kw)
        np.testing.assert_array_equal(one[0], want[0])
    assert _peaks(x, 500.0, True, [x.size], monkeypatch)[0].size > 20


@pytest.mark.parametrize("seed", [0, 4])
def test_compiled_wave_sums_equal_numpy_bit_for_bit(seed, monkeypatch):
    """The compiled wave synthesis gives the NumPy path's samples bit for bit, in any blocks (arrhythmic beats,
    overlapping windows)."""
    if ecg_kernel.synthesis() is None:
        pytest.skip("numba unavailable")
    out = []
    for compiled in (False, True):
        monkeypatch.setattr(SimulatedEcg, "compiled", compiled)
        rng = np.random.default_rng(seed)
        beats = random_schedule(rng, 0.5, -4.0, 14.0, 0.1, 0.15, 0.2, premature_prob=0.2)
        sim = SimulatedEcg(beats, -3.0, 12.0, 500.0, rng, 0.02)
        for n in (1, 700, 701, 2500, 5000, sim.t.size):
            sim.extend(n)
        out.append((sim.x.copy(), sim.detector.peaks.copy()))
    assert np.array_equal(out[0][0].view(np.int64), out[1][0].view(np.int64))
    np.testing.assert_array_equal(out[0][1], out[1][1])
    assert np.abs(out[0][0]).max() > 0.5


def test_single_env_ecg_compiles_nothing_until_a_vector_env_warms_the_kernels(monkeypatch):
    """``compiled="auto"`` (the default): the ECG takes the NumPy passes while the kernels are not compiled in the
    process (no one-off compile for a single env), the compiled ones once ``warm`` has run (the native heart vector
    env calls it); ``True`` compiles on first use. The peaks are the same either way."""
    from surg_envs.physiology.lazy_compile import LazyKernel

    real = ecg_kernel.detector()
    if real is None:
        pytest.skip("no Numba")
    assert SimulatedEcg.compiled == "auto" and RPeakDetector.compiled == "auto"
    compiles, uses = [], []

    def compile_spy():
        compiles.append(1)

        def kernel(*args):
            uses.append(1)
            return real(*args)
        return kernel

    monkeypatch.setattr(ecg_kernel, "_detector", LazyKernel(compile_spy))
    monkeypatch.setattr(ecg_kernel, "_synthesis", LazyKernel(lambda: ecg_kernel._compile_synthesis()))
    x = np.sin(np.linspace(0.0, 60.0, 5000)) ** 31
    det = RPeakDetector(x, 500.0)
    det.update(5000)
    assert compiles == [] and uses == []  # auto, nothing compiled yet: NumPy
    assert ecg_kernel.warm()
    again = RPeakDetector(x, 500.0)
    again.update(5000)
    assert compiles == [1] and uses  # auto, warmed: the compiled detector
    np.testing.assert_array_equal(again.peaks, det.peaks)
    monkeypatch.setattr(ecg_kernel, "_detector", LazyKernel(compile_spy))
    monkeypatch.setattr(RPeakDetector, "compiled", True)
    RPeakDetector(x, 500.0).update(5000)
    assert compiles == [1, 1]  # True: compiled on first use
