"""``physiology/lazy_compile.LazyKernel`` and the NumPy fallbacks of the kernels built with it, where "compiling"
fails as it does without Numba."""

import numpy as np
import pytest

from surg_envs.physiology import ecg_kernel, liquid_batch, liquid_kernel
from surg_envs.physiology.ecg import SimulatedEcg
from surg_envs.physiology.timing import random_schedule
from surg_envs.physiology.lazy_compile import LazyKernel
from surg_envs.physiology.surface_liquid import LiquidLayer


def _no_numba():
    raise ImportError("No module named 'numba'")


def test_compiles_once_and_remembers_a_failure():
    calls = []
    ok = LazyKernel(lambda: calls.append(1) or "kernel")
    assert ok.get() == "kernel" and ok.get() == "kernel" and calls == [1]
    failed = []

    def broken():
        failed.append(1)
        raise RuntimeError("no compiler")

    bad = LazyKernel(broken)
    assert bad.get() is None and bad.get() is None and failed == [1]
    with pytest.raises(ValueError, match="compile_fn"):
        LazyKernel(None)


def test_liquid_without_numba_runs_numpy(monkeypatch):
    monkeypatch.setattr(liquid_kernel, "_kernel", LazyKernel(_no_numba))
    assert not liquid_kernel.available() and liquid_batch._get_kernel() is None
    assert LiquidLayer.flat().kernel == "numpy"
    with pytest.raises(ValueError, match="kernel"):
        LiquidLayer.flat(kernel="numba")
    batch = liquid_batch.LiquidBatch(LiquidLayer.flat(), 2)
    assert batch._kernel is None and batch._rows is not None
    batch.step(0.02, np.arange(2), np.array([[0.0, 0.0, 1e-6]] * 2), np.full((2, 3), np.nan))
    assert np.all(np.isfinite(batch.state)) and batch.volume().min() > 0


def test_ecg_without_numba_gives_the_compiled_samples(monkeypatch):
    def run():
        rng = np.random.default_rng(3)
        beats = random_schedule(rng, 0.8, -4.0, 12.0, 0.1, 0.05, 0.1, premature_prob=0.1)
        sim = SimulatedEcg(beats, -3.0, 10.0, 500.0, rng, 0.02)
        sim.extend(sim.t.size)
        return sim.x.copy(), sim.detector.peaks.copy()

    want = run()
    monkeypatch.setattr(ecg_kernel, "_detector", LazyKernel(_no_numba))
    monkeypatch.setattr(ecg_kernel, "_synthesis", LazyKernel(_no_numba))
    assert ecg_kernel.detector() is None and ecg_kernel.synthesis() is None
    got = run()
    assert np.array_equal(got[0].view(np.int64), want[0].view(np.int64))
    np.testing.assert_array_equal(got[1], want[1])
    assert want[1].size > 5
