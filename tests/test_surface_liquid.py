"""LiquidLayer (issue 13): conservation, analytic flow cases, suction, the removal law, queries, bad input."""

import math

import numpy as np
import pytest

from surg_envs.physiology.surface_liquid import DEFAULT_SHAPE, LiquidLayer

try:
    from hypothesis import given, settings
    from hypothesis import strategies as st
except ImportError:  # pragma: no cover - hypothesis is a dev dependency
    given = None

DT = 0.01
DX = 2.5e-3


def _pool(layer, centre_xy, radius=6e-3, depth=3e-3):
    """A paraboloid pool (m) of the given centre, radius and peak depth."""
    X, Y = layer.cell_centres()
    r2 = ((X - centre_xy[0]) ** 2 + (Y - centre_xy[1]) ** 2) / radius**2
    return depth * np.clip(1.0 - r2, 0.0, None)


def _centroid(layer):
    X, Y = layer.cell_centres()
    h = layer.depth
    return float((h * X).sum() / h.sum()), float((h * Y).sum() / h.sum())


def _region(layer):
    m = np.zeros(layer.shape, bool)
    m[12:36, 10:38] = True
    return m


# ---------------------------------------------------------------- conservation
@pytest.mark.parametrize("boundary", ["outflow", "closed"])
@pytest.mark.parametrize("carry", [True, False])
def test_liquid_and_contamination_are_conserved(boundary, carry):
    layer = LiquidLayer.flat(slope=(0.25, -0.1), boundary=boundary, carry_contaminant=carry)
    layer.reset(np.random.default_rng(1), _region(layer))
    for k in range(400):
        x = 0.02 + 0.08 * abs(math.sin(0.02 * k))
        layer.step(DT, jet=(x, 0.06, 3e-6), suction=(x + 0.01, 0.05) if k % 3 == 0 else None)
    a = layer.accounting()
    assert a["sucked"] > 0 and a["on_surface"] > 0
    assert (a["outflow"] > 0) == (boundary == "outflow")
    err_liquid, err_contam = layer.conservation_error()
    assert err_liquid < 1e-12
    assert err_contam < 1e-12
    assert a["liquid_in"] == pytest.approx(a["on_surface"] + a["sucked"] + a["outflow"], rel=1e-12)


def test_jet_wholly_on_the_patch_deposits_exactly_q_dt():
    layer = LiquidLayer.flat(flow_diffusivity=0.0)
    layer.step(DT, jet=(0.06, 0.06, 2e-6))
    assert layer.volume() == pytest.approx(2e-8, rel=1e-12)
    assert layer.jet_off_patch < 1e-20


def test_jet_half_off_the_patch_counts_the_missed_half():
    layer = LiquidLayer.flat(flow_diffusivity=0.0)
    layer.step(DT, jet=(0.0, 0.06, 2e-6))  # impact on the x = 0 edge
    assert layer.volume() == pytest.approx(1e-8, rel=1e-9)
    assert layer.jet_off_patch == pytest.approx(1e-8, rel=1e-9)
    layer.step(DT, jet=(5.0, 5.0, 2e-6))  # far off: nothing lands
    assert layer.volume() == pytest.approx(1e-8, rel=1e-9)
    assert layer.conservation_error()[0] < 1e-12


# ---------------------------------------------------------------- analytic flow cases
def test_pool_on_a_flat_patch_stays_put():
    layer = LiquidLayer.flat(boundary="closed")
    centre = (0.06, 0.06)  # the patch centre: the spreading is symmetric
    layer.deposit(_pool(layer, centre))
    v0, c0 = layer.volume(), _centroid(layer)
    for _ in range(300):
        layer.step(DT)
    assert layer.volume() == pytest.approx(v0, rel=1e-12)
    assert np.allclose(_centroid(layer), c0, atol=1e-9)
    # it spreads until its depth nears the retention film, then stops: the wet blob stays bounded (a film of
    # depth h_ret holding the whole volume would have a radius of 16 mm)
    X, Y = layer.cell_centres()
    r_film = math.sqrt(v0 / (math.pi * layer.retention_depth))
    for _ in range(2):
        wet = layer.depth > 1e-9
        assert np.hypot(X[wet] - centre[0], Y[wet] - centre[1]).max() < r_film + 3 * DX
        for _ in range(300):
            layer.step(DT)
    assert np.allclose(_centroid(layer), c0, atol=1e-9)


def test_off_centre_pool_on_a_flat_patch_keeps_its_centroid():
    layer = LiquidLayer.flat(boundary="outflow")
    layer.deposit(_pool(layer, (0.043, 0.071)))
    c0 = _centroid(layer)
    for _ in range(200):
        layer.step(DT)
    assert layer.liquid_outflow == 0.0
    assert np.allclose(_centroid(layer), c0, atol=0.3 * DX)


def test_pool_on_a_slope_flows_downhill_monotonically():
    layer = LiquidLayer.flat(slope=(0.3, 0.0), boundary="closed")  # z rises with x: downhill is -x
    layer.deposit(_pool(layer, (0.08, 0.06)))
    v0 = layer.volume()
    xs, ys = [], []
    for _ in range(120):
        layer.step(DT)
        cx, cy = _centroid(layer)
        xs.append(cx)
        ys.append(cy)
    assert np.all(np.diff(xs) <= 1e-12)
    assert xs[0] - xs[-1] > 0.01  # moved more than a centimetre
    assert np.ptp(ys) < 1e-9  # no sideways drift on a slope along x
    assert layer.volume() == pytest.approx(v0, rel=1e-12)


def test_liquid_collects_in_a_valley_and_runs_off_an_open_edge():
    valley = LiquidLayer.from_function(lambda X, Y: 2.0 * (X - 0.06) ** 2, DEFAULT_SHAPE, DX, boundary="closed")
    valley.deposit(np.full(valley.shape, 1e-3))
    for _ in range(300):
        valley.step(DT)
    X, _ = valley.cell_centres()
    assert _centroid(valley)[0] == pytest.approx(0.06, abs=1e-6)
    assert valley.depth[np.abs(X - 0.06) < 0.01].mean() > 3 * valley.depth[np.abs(X - 0.06) > 0.04].mean()

    ramp = LiquidLayer.flat(slope=(0.3, 0.0), boundary="outflow")
    ramp.deposit(_pool(ramp, (0.02, 0.06)))
    for _ in range(300):
        ramp.step(DT)
    assert ramp.liquid_outflow > 0.25 * ramp.liquid_in  # the rest is mostly the retention film left on the way
    assert _centroid(ramp)[0] < 0.02
    assert ramp.conservation_error()[0] < 1e-12


def test_flow_substeps_follow_the_stability_limit():
    layer = LiquidLayer.flat()
    assert layer.max_stable_dt == pytest.approx(0.25 * DX**2 / layer.flow_diffusivity)
    assert layer.substeps_for(0.01) == 1
    assert layer.substeps_for(0.1) == math.ceil(0.1 / layer.max_stable_dt)
    # one big step and many small ones agree on conservation and stay non-negative
    layer.deposit(_pool(layer, (0.06, 0.06)))
    layer.step(1.0)
    assert layer.depth.min() >= 0 and layer.conservation_error()[0] < 1e-12


def test_suspended_load_moves_with_the_liquid():
    """Upwind transport keeps a uniform concentration s / h uniform while the liquid runs downhill."""
    layer = LiquidLayer.flat(slope=(0.3, 0.1), jet_sigma=1.0, boundary="closed", retention_depth=0.0,
                             mobility_depth=1e-6)  # so that the thin film left by one wide jet step flows freely
    layer.set_contamination(np.full(layer.shape, 0.5))
    layer.step(DT, jet=(0.06, 0.06, 1e-2))  # a jet much wider than the patch: nearly uniform h and s
    for _ in range(100):
        layer.step(DT)
    assert layer.depth.max() > 5 * layer.depth.min()  # the liquid has run downhill
    wet = layer.depth > 1e-12
    conc = layer.suspended[wet] / layer.depth[wet]
    assert np.ptp(conc) < 1e-3 * conc.mean()  # the initial non-uniformity of the wide Gaussian
    assert layer.conservation_error()[1] < 1e-12


# ---------------------------------------------------------------- suction
def test_suction_removes_at_the_rate_and_never_more_than_present():
    layer = LiquidLayer.flat(flow_diffusivity=0.0)
    layer.deposit(_pool(layer, (0.06, 0.06), radius=4e-3, depth=2e-3))
    v0 = layer.volume()
    rate = 0.1 * v0 / DT
    layer.step(DT, suction=(0.06, 0.06, rate))
    assert layer.liquid_sucked == pytest.approx(0.1 * v0, rel=1e-9)
    for _ in range(50):
        layer.step(DT, suction=(0.06, 0.06, 1e-2))  # far more than present
        assert layer.depth.min() >= 0.0
    assert layer.volume() == 0.0
    assert layer.liquid_sucked == pytest.approx(v0, rel=1e-12)


def test_suction_only_acts_within_its_radius():
    layer = LiquidLayer.flat(flow_diffusivity=0.0, suction_radius=5e-3)
    layer.deposit(np.full(layer.shape, 1e-3))
    before = layer.depth.copy()
    layer.step(DT, suction=(0.03, 0.03, 1e-2))
    X, Y = layer.cell_centres()
    far = np.hypot(X - 0.03, Y - 0.03) > 5e-3 + 1e-9
    near = np.hypot(X - 0.03, Y - 0.03) <= 5e-3
    assert np.array_equal(layer.depth[far], before[far])
    assert np.all(layer.depth[near] == 0.0)


# ---------------------------------------------------------------- removal law
def test_removal_matches_the_exponential_law_per_cell():
    layer = LiquidLayer.flat(flow_diffusivity=0.0)
    c0 = np.full(layer.shape, 0.8)
    layer.set_contamination(c0)
    rows, cols, dep = layer.jet_footprint(0.05, 0.07, 2e-6, DT)
    n = 40
    for _ in range(n):
        layer.step(DT, jet=(0.05, 0.07, 2e-6))
    expected = c0.copy()
    expected[rows, cols] = 0.8 * np.exp(-layer.removal_rate / layer.reference_flux * n * dep)
    assert np.allclose(layer.contamination, expected, rtol=1e-12, atol=0)
    assert layer.conservation_error()[1] < 1e-12


def test_uniform_jet_removal_is_the_analytic_exponential():
    """A jet much wider than the patch is uniform over it: c(t) = c0 exp(-k_r q t / q_ref), q = Q f / A."""
    layer = LiquidLayer.flat((16, 16), 1e-3, jet_sigma=1.0, flow_diffusivity=0.0, removal_rate=1e3,
                             reference_flux=1.0)
    layer.set_contamination(np.full(layer.shape, 1.0))
    n = 50
    for _ in range(n):
        layer.step(DT, jet=(0.008, 0.008, 1e-2))
    q = layer.liquid_in / (n * DT) / (16 * 16 * 1e-6)  # areal flux that landed on the patch, m/s
    expected = math.exp(-1e3 * q * n * DT / 1.0)
    assert 0.1 < expected < 0.9
    assert np.allclose(layer.contamination, expected, rtol=1e-4)  # q varies by < 3e-5 over the patch


def test_coverage_increases_under_the_jet_dwell():
    layer = LiquidLayer.flat()
    region = _region(layer)
    layer.reset(np.random.default_rng(3), region)
    assert layer.coverage(region) == 0.0
    covs = []
    for k in range(300):
        x = 0.03 + 0.06 * k / 300  # one slow pass (2 cm/s) along a line inside the region
        layer.step(DT, jet=(x, 0.06, 6e-6))
        covs.append(layer.coverage(region))
    assert np.all(np.diff(covs) >= 0)  # contamination only ever decreases
    assert covs[-1] > 0.05


# ---------------------------------------------------------------- queries, reset, rendering
def test_reset_is_deterministic_and_dirtier_inside():
    a, b = LiquidLayer.flat(), LiquidLayer.flat()
    region = _region(a)
    a.reset(np.random.default_rng(7), region)
    b.reset(np.random.default_rng(7), region)
    assert np.array_equal(a.contamination, b.contamination)
    c = a.contamination
    assert 0 <= c.min() and c.max() <= 1
    assert c[region].mean() > 2 * c[~region].mean() and c[~region].max() > 0.1
    with pytest.raises(ValueError, match="rng"):
        a.reset(7, region)


def test_pools_are_found_sorted_by_volume():
    layer = LiquidLayer.flat(flow_diffusivity=0.0)
    layer.deposit(_pool(layer, (0.03, 0.03), depth=2e-3) + _pool(layer, (0.09, 0.08), radius=8e-3, depth=3e-3))
    pools = layer.pools()
    assert len(pools) == 2
    assert pools[0].volume > pools[1].volume
    assert np.allclose(pools[0].centroid, (0.09, 0.08), atol=1e-3)
    assert np.allclose(pools[1].centroid, (0.03, 0.03), atol=1e-3)
    assert sum(p.volume for p in pools) <= layer.volume()
    assert layer.pools(min_volume=pools[0].volume * 1.01) == []
    assert LiquidLayer.flat().pools() == []


def test_region_queries_and_maps():
    layer = LiquidLayer.flat(flow_diffusivity=0.0)
    region = _region(layer)
    layer.deposit(np.where(region, 1e-3, 0.0) + np.where(region, 0.0, 2e-4))
    assert layer.spill_outside(region) == pytest.approx(2e-4 * (~region).sum() * layer.cell_area)
    assert layer.residual_liquid_fraction() == pytest.approx(1.0)
    c, h = layer.downsample((12, 12))
    assert c.shape == h.shape == (12, 12)
    assert h.mean() == pytest.approx(layer.depth.mean())
    c, h = layer.downsample((7, 5))  # sizes that do not divide
    assert h.shape == (7, 5) and h.min() >= 0
    rgba = layer.colour_map()
    assert rgba.shape == layer.shape + (4,) and rgba.dtype == np.float32
    assert np.isfinite(rgba).all() and rgba.min() >= 0 and rgba.max() <= 1
    assert rgba[24, 24, 2] > rgba[24, 24, 0]  # liquid is bluish
    layer.set_contamination(np.ones(layer.shape))
    dry = LiquidLayer.flat()
    dry.set_contamination(np.ones(dry.shape))
    assert dry.colour_map()[0, 0, 0] > dry.colour_map()[0, 0, 2]  # contamination is red-brown


@pytest.mark.parametrize("kwargs, name", [
    ({"cell_size": 0.0}, "cell_size"), ({"cell_size": 1.0}, "cell_size"),
    ({"flow_diffusivity": -1.0}, "flow_diffusivity"), ({"jet_sigma": 0.0}, "jet_sigma"),
    ({"removal_rate": math.nan}, "removal_rate"), ({"suction_rate": -1e-6}, "suction_rate"),
    ({"suction_radius": 0.0}, "suction_radius"), ({"clean_threshold": 1.0}, "clean_threshold"),
    ({"boundary": "open"}, "boundary"), ({"reference_flux": 0.0}, "reference_flux"),
    ({"shape": (2, 48)}, "shape"), ({"carry_contaminant": 1}, "carry_contaminant"), ({"kernel": "gpu"}, "kernel"),
])
def test_bad_constructor_arguments_are_named(kwargs, name):
    with pytest.raises(ValueError, match=name):
        LiquidLayer.flat(**kwargs)


def test_the_compiled_flow_kernel_runs_by_default_where_numba_is_installed():
    """The speed target (liquid <= half the CleaningSuction step) rests on the compiled sub-step: ``auto`` must pick
    it, and it must really be called (not the NumPy fallback)."""
    pytest.importorskip("numba")
    from surg_envs.physiology import liquid_kernel

    layer = LiquidLayer.flat()
    assert layer.kernel == "numba" and liquid_kernel.available()
    assert LiquidLayer.flat(kernel="numpy").kernel == "numpy"
    calls = []
    original = liquid_kernel.flow_substep
    try:
        liquid_kernel.flow_substep = lambda *a: calls.append(a) or original(*a)
        layer.deposit(np.full(layer.shape, 1e-3))
        layer.step(DT)
    finally:
        liquid_kernel.flow_substep = original
    assert len(calls) == layer.substeps_for(DT)


def test_bad_heights_and_step_inputs_are_named():
    with pytest.raises(ValueError, match="heights"):
        LiquidLayer(np.full((8, 8), np.nan), DX)
    with pytest.raises(ValueError, match="heights"):
        LiquidLayer(np.zeros(8), DX)
    layer = LiquidLayer.flat()
    for bad, name in [((DT, (0.0, 0.0, -1.0), None), "jet flow"), ((DT, (math.nan, 0.0, 1e-6), None), "jet x"),
                      ((DT, None, (0.0, math.inf)), "suction y"), ((-1.0, None, None), "dt"),
                      ((DT, (0.0, 0.0), None), "jet"), ((DT, None, (0.0, 0.0, -1.0)), "suction rate")]:
        with pytest.raises(ValueError, match=name):
            layer.step(*bad)
    with pytest.raises(ValueError, match="mask"):
        layer.coverage(np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="depth"):
        layer.deposit(-np.ones(layer.shape))
    assert layer.volume() == 0.0 and np.isfinite(layer.depth).all()


# ---------------------------------------------------------------- property-based
if given is not None:
    _jet = st.one_of(st.none(), st.tuples(st.floats(-0.05, 0.17), st.floats(-0.05, 0.17), st.floats(0.0, 1e-2)))
    _suction = st.one_of(st.none(), st.tuples(st.floats(-0.05, 0.17), st.floats(-0.05, 0.17)),
                         st.tuples(st.floats(-0.05, 0.17), st.floats(-0.05, 0.17), st.floats(0.0, 1e-2)))
    _actions = st.lists(st.tuples(st.floats(0.0, 0.2), _jet, _suction), min_size=1, max_size=25)

    @settings(max_examples=40, deadline=None)
    @given(actions=_actions, slope=st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)),
           boundary=st.sampled_from(["outflow", "closed"]), retention=st.sampled_from([0.0, 2e-4]),
           seed=st.integers(0, 2**16))
    def test_random_action_sequences_never_go_negative_or_nan_and_conserve(actions, slope, boundary, retention,
                                                                          seed):
        layer = LiquidLayer.flat((24, 24), 5e-3, slope=slope, boundary=boundary, retention_depth=retention)
        region = np.zeros(layer.shape, bool)
        region[5:18, 4:20] = True
        layer.reset(np.random.default_rng(seed), region)
        for dt, jet, suction in actions:
            layer.step(dt, jet=jet, suction=suction)
            for field in (layer.depth, layer.contamination, layer.suspended):
                assert np.isfinite(field).all()
                assert field.min() >= 0.0
            assert layer.contamination.max() <= 1.0
            err_liquid, err_contam = layer.conservation_error()
            assert err_liquid < 1e-12 and err_contam < 1e-12
        assert 0.0 <= layer.coverage(region) <= 1.0
        assert 0.0 <= layer.residual_liquid_fraction() <= 1.0 + 1e-12
        assert np.isfinite(layer.colour_map()).all()

    @settings(max_examples=30, deadline=None)
    @given(actions=_actions, slope=st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)),
           boundary=st.sampled_from(["outflow", "closed"]), retention=st.sampled_from([0.0, 5e-5, 2e-4]),
           carry=st.booleans(), seed=st.integers(0, 2**16))
    def test_compiled_flow_kernel_gives_numpys_numbers_bit_for_bit(actions, slope, boundary, retention, carry, seed):
        pytest.importorskip("numba")
        layers = [LiquidLayer.flat((20, 26), 5e-3, slope=slope, boundary=boundary, retention_depth=retention,
                                   carry_contaminant=carry, kernel=kernel) for kernel in ("numba", "numpy")]
        region = np.zeros(layers[0].shape, bool)
        region[4:16, 5:20] = True
        for layer in layers:
            layer.reset(np.random.default_rng(seed), region)
            layer.deposit(np.random.default_rng(seed).uniform(0.0, 2e-3, layer.shape))
        for dt, jet, suction in actions:
            for layer in layers:
                layer.step(dt, jet=jet, suction=suction)
            fast, ref = layers
            assert np.array_equal(fast._state, ref._state)
            assert np.array_equal(fast.contamination, ref.contamination)
            assert fast.accounting() == ref.accounting()
else:  # pragma: no cover
    def test_random_action_sequences_never_go_negative_or_nan_and_conserve():
        pytest.skip("hypothesis is not installed (pip install hypothesis)")


def test_lubrication_law_and_thin_film_constants():
    """D(h) = g h^3 / (3 nu): 3.27e-3 m^2/s for a 1 mm saline film; the thin-film constants put the ramp's top at
    the saturation depth with that diffusivity."""
    from surg_envs.physiology.surface_liquid import lubrication_diffusivity, thin_film_constants

    assert lubrication_diffusivity(1e-3) == pytest.approx(9.81e-9 / 3e-6)
    assert lubrication_diffusivity(2e-3) == pytest.approx(8 * lubrication_diffusivity(1e-3))
    c = thin_film_constants(5.5e-4, 5e-5)
    assert c["retention_depth"] + c["mobility_depth"] == pytest.approx(5.5e-4)
    assert c["flow_diffusivity"] == pytest.approx(lubrication_diffusivity(5.5e-4))
    with pytest.raises(ValueError, match="saturation_depth"):
        thin_film_constants(1e-4, 2e-4)


@pytest.mark.parametrize("slope", [0.05, 0.2])
def test_film_at_the_saturation_depth_carries_the_nusselt_flux(slope):
    """A uniform film of the saturation depth h_s on a uniform slope S: the uphill edge cell (a closed wall behind
    it) loses the film flux per unit width q = g h_s^3 S / (3 nu) (Nusselt), the interior cells keep their depth."""
    from surg_envs.physiology.surface_liquid import lubrication_diffusivity, thin_film_constants

    hs = 5.5e-4
    layer = LiquidLayer.flat((8, 16), slope=(slope, 0.0), boundary="closed", **thin_film_constants(hs, 5e-5))
    layer.deposit(np.full(layer.shape, hs))
    dt = 0.2 * layer.max_stable_dt
    layer.step(dt)
    h = layer.depth
    q_expected = lubrication_diffusivity(hs) * slope
    q_edge = (h[:, -1] - hs) * -layer.dx / dt  # the top edge (x max) drains downhill, nothing comes in
    np.testing.assert_allclose(q_edge, q_expected, rtol=1e-9)
    np.testing.assert_allclose(h[:, 1:-1], hs, rtol=1e-12)
