"""LiquidBatch (issue 18): N liquid patches stepped by one compiled call equal N single LiquidLayers stepped alike."""

import math

import numpy as np
import pytest

from surg_envs.physiology import liquid_batch
from surg_envs.physiology.liquid_batch import COUNTERS, LiquidBatch
from surg_envs.physiology.surface_liquid import LiquidLayer

try:
    from hypothesis import given, settings
    from hypothesis import strategies as st
except ImportError:  # pragma: no cover - hypothesis is a dev dependency
    given = None

pytest.importorskip("numba")


def _exp_is_numpys() -> bool:
    """Numba's exp gives NumPy's numbers here (then the batch is bit-identical; else within 1e-12)."""
    from numba import njit

    @njit
    def e(a):
        out = np.empty_like(a)
        for i in range(a.size):
            out[i] = math.exp(a[i])
        return out

    x = np.random.default_rng(0).uniform(-60.0, 0.0, 100_000)
    return bool(np.array_equal(e(x), np.exp(x)))


EXACT = _exp_is_numpys()


def _layers(n, seed, boundary="closed", carry=True, retention=5e-5, diffusivity=5e-4, radius=5e-3):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        layer = LiquidLayer.flat(slope=tuple(rng.uniform(-0.3, 0.3, 2)), boundary=boundary, carry_contaminant=carry,
                                 retention_depth=retention, flow_diffusivity=diffusivity, suction_radius=radius)
        mask = np.zeros(layer.shape, bool)
        mask[5 + i:30, 8:40 - i] = True
        layer.reset(np.random.default_rng(seed + i), mask)
        out.append(layer)
    return out


def _inputs(rng, n, p_jet=0.6, p_suck=0.4):
    """Random jets and suctions per env, some off the patch or at its edge, some absent (flow / rate 0)."""
    jet = np.zeros((n, 3))
    suction = np.zeros((n, 3))
    for i in range(n):
        if rng.random() < p_jet:
            jet[i] = rng.uniform(-0.01, 0.13), rng.uniform(-0.01, 0.13), rng.uniform(0.0, 3e-6)
        if rng.random() < p_suck:
            suction[i] = rng.uniform(-0.01, 0.13), rng.uniform(-0.01, 0.13), rng.uniform(0.0, 2e-5)
    return jet, suction


def _step_single(layers, dt, jet, suction):
    for layer, j, s in zip(layers, jet, suction):
        layer.step(dt, jet=tuple(j) if j[2] > 0 else None, suction=tuple(s) if s[2] > 0 else None)


def _assert_rows_equal(batch, layers):
    for i, layer in enumerate(layers):
        got = batch.layer(i)
        if EXACT:
            assert np.array_equal(got._state, layer._state), i
            assert np.array_equal(got._c, layer._c), i
            for name in COUNTERS:
                assert getattr(got, name) == getattr(layer, name), (i, name)
        else:  # pragma: no cover - a NumPy whose exp differs from libm's in the last bit
            np.testing.assert_allclose(got._state, layer._state, rtol=0, atol=1e-12 * max(layer._state.max(), 1e-3))
            np.testing.assert_allclose(got._c, layer._c, rtol=0, atol=1e-12)
        assert got.conservation_error()[0] < 1e-12 and got.conservation_error()[1] < 1e-12


def _run(n, steps, seed, dt=0.02, nthread=1, **kw):
    layers = _layers(n, seed, **kw)
    batch = LiquidBatch(layers[0], n, nthread=nthread)
    for i, layer in enumerate(layers):
        batch.load(i, layer)
    rng = np.random.default_rng(seed + 100)
    for _ in range(steps):
        jet, suction = _inputs(rng, n)
        _step_single(layers, dt, jet, suction)
        batch.step(dt, np.arange(n), jet, suction)
    return batch, layers


@pytest.mark.parametrize("boundary", ["closed", "outflow"])
@pytest.mark.parametrize("carry", [True, False])
def test_batch_rows_equal_single_layers_bit_for_bit(boundary, carry):
    batch, layers = _run(4, 200, seed=3, boundary=boundary, carry=carry)
    _assert_rows_equal(batch, layers)
    assert all(layer.liquid_sucked > 0 and layer.jet_off_patch > 0 for layer in layers)  # every path ran
    if boundary == "outflow":
        assert all(layer.liquid_outflow > 0 for layer in layers)


def test_a_suction_disk_smaller_than_a_cell_still_takes_the_cell_under_the_tip():
    batch, layers = _run(3, 150, seed=4, radius=1e-3)
    _assert_rows_equal(batch, layers)
    assert all(layer.liquid_sucked > 0 for layer in layers)


def test_a_subset_of_rows_steps_and_the_rest_stand_still():
    layers = _layers(5, seed=7)
    batch = LiquidBatch(layers[0], 5)
    for i, layer in enumerate(layers):
        batch.load(i, layer)
    rng = np.random.default_rng(1)
    idx = np.array([0, 3, 4])
    before = batch.state[[1, 2]].copy()
    for _ in range(50):
        jet, suction = _inputs(rng, 3, p_jet=1.0)
        _step_single([layers[i] for i in idx], 0.02, jet, suction)
        batch.step(0.02, idx, jet, suction)
    _assert_rows_equal(batch, layers)
    assert np.array_equal(batch.state[[1, 2]], before)


def test_threads_give_the_same_numbers():
    one, _ = _run(7, 60, seed=11)
    three, _ = _run(7, 60, seed=11, nthread=3)
    assert np.array_equal(one.state, three.state) and np.array_equal(one.counters, three.counters)
    three.close()


def test_without_numba_the_rows_are_single_layers(monkeypatch):
    monkeypatch.setattr(liquid_batch, "_get_kernel", lambda: None)
    batch, layers = _run(3, 40, seed=5)
    assert batch._rows is not None
    _assert_rows_equal(batch, layers)


def test_batch_queries_equal_the_layers():
    batch, layers = _run(3, 80, seed=2)
    masks = np.zeros((3, 48, 48), bool)
    masks[:, 10:30, 12:36] = True
    np.testing.assert_allclose(batch.volume(), [layer.volume() for layer in layers], rtol=1e-13)
    np.testing.assert_array_equal(batch.coverage(masks), [layer.coverage(m) for layer, m in zip(layers, masks)])
    np.testing.assert_allclose(batch.spill_outside(masks), [layer.spill_outside(m) for layer, m in zip(layers, masks)],
                               rtol=1e-13)
    np.testing.assert_array_equal(batch.counter("liquid_sucked"), [layer.liquid_sucked for layer in layers])


def test_bad_input():
    layer = LiquidLayer.flat()
    with pytest.raises(ValueError, match="layer"):
        LiquidBatch("x", 2)
    with pytest.raises(ValueError, match="num_envs"):
        LiquidBatch(layer, 0)
    batch = LiquidBatch(layer, 2)
    with pytest.raises(ValueError, match="boundary"):
        batch.load(0, LiquidLayer.flat(boundary="closed"))
    with pytest.raises(ValueError, match="jet and suction"):
        batch.step(0.02, np.arange(2), np.zeros((1, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="dt"):
        batch.step(1e3, np.arange(2), np.zeros((2, 3)), np.zeros((2, 3)))


if given is not None:
    @settings(max_examples=15, deadline=None)
    @given(seed=st.integers(0, 10_000), boundary=st.sampled_from(["closed", "outflow"]), carry=st.booleans(),
           retention=st.sampled_from([0.0, 5e-5, 2e-4]), diffusivity=st.sampled_from([0.0, 1e-4, 5.4e-4]),
           dt=st.sampled_from([0.005, 0.02, 0.05]))
    def test_property_batch_equals_single_layers(seed, boundary, carry, retention, diffusivity, dt):
        batch, layers = _run(3, 25, seed, dt=dt, boundary=boundary, carry=carry, retention=retention,
                             diffusivity=diffusivity)
        _assert_rows_equal(batch, layers)
