"""CleaningSuction-v0: scene, liquid coupling, bad input, observation contract, controllers."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

from baselines.registry import policy_for
from surg_envs.models.suction import OrganPose
from surg_envs.physiology.surface_liquid import LiquidLayer

ENV_ID = "SurgEnvs/CleaningSuction-v0"
SQUARE = [(260, 200), (380, 200), (380, 300), (260, 300)]


def _zero(pump=0.0):
    a = np.zeros(7, dtype=np.float32)
    a[6] = pump
    return a


def test_region_projects_onto_organ_and_maps_see_it(make):
    env = make(ENV_ID, region=SQUARE, organ_pose=OrganPose())
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    assert u._region_mask.sum() > 100
    sl = u.layout.slices
    np.testing.assert_allclose(obs[sl["outline"]][:8], np.ravel(SQUARE))
    assert obs[sl["outline_n"]][0] == 4
    cov = obs[sl["coverage_map"]]
    assert (cov == 0).sum() > 0 and (cov == -1).sum() > 0  # region blocks dirty, other blocks flagged
    assert info["coverage"] == 0.0


@pytest.mark.parametrize("region, match", [
    ([(100, 100), (300, 300), (300, 100), (100, 300)], "self-intersecting"),
    ([(100, 100), (700, 100), (300, 300)], "off the image"),
    ([(0, 0), (60, 0), (60, 40), (0, 40)], "outside the organ"),
    ([(300, 240), (304, 240), (302, 243)], "too small"),
])
def test_bad_regions(region, match):
    with pytest.raises(ValueError, match=match):
        env = gym.make(ENV_ID, region=region)
        env.reset(seed=0)


def test_bad_kwargs():
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make(ENV_ID, obs_mode="depth")
    with pytest.raises(ValueError, match="max_flow"):
        gym.make(ENV_ID, max_flow=-1.0)
    with pytest.raises(ValueError, match="liquid_kwargs may not set 'heights'"):
        gym.make(ENV_ID, liquid_kwargs={"heights": 0})
    with pytest.raises(ValueError, match="organ_pose"):
        gym.make(ENV_ID, organ_pose=(0.1, 0.2))
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="reset options"):
        env.reset(seed=0, options={"coverage": 1})


@pytest.mark.parametrize("size", [(64, 480), (48, 480), (640, 16), (16, 16), (4096, 16)])
def test_narrow_and_small_images_draw_a_region(size):
    """The drawn outline is narrowed to fit an image narrower than 4:3 and its minimum area shrinks with the image:
    every reset succeeds down to width = 0.1 x height (found by the fuzzing: width=64 at 480 used to fail)."""
    env = gym.make(ENV_ID, width=size[0], height=size[1])
    try:
        for seed in range(4):
            env.reset(seed=seed)
            assert env.unwrapped._region_mask.sum() >= 6
    finally:
        env.close()


def test_image_sizes_are_checked_before_use():
    with pytest.raises(ValueError, match=r"width must be in \[48, 4096\] px at height 480"):
        gym.make(ENV_ID, width=32)
    for name in ("obs_width", "obs_height"):  # refused in one line before the offscreen buffer is sized with it
        with pytest.raises(ValueError, match=name) as e:
            gym.make(ENV_ID, **{name: 2.0**31})
        assert "\n" not in str(e.value)
        with pytest.raises(ValueError, match=name):
            gym.make(ENV_ID, **{name: 84.5})


def test_irrigation_conserves_liquid_and_cleans_where_the_jet_points(make):
    env = make(ENV_ID, region=SQUARE, organ_pose=OrganPose(), shaft_tilt_deg=0.0)
    env.reset(seed=1)
    u = env.unwrapped
    for _ in range(150):
        _, _, _, _, info = env.step(_zero(1.0))
    lq = u.liquid
    err_l, err_c = lq.conservation_error()
    assert err_l < 1e-9 and err_c < 1e-9
    jetted = 150 * u.control_dt * u.max_flow
    assert info["liquid_jetted_m3"] == pytest.approx(jetted, rel=1e-9)
    assert lq.liquid_in + info["jet_missed_m3"] == pytest.approx(jetted, rel=1e-9)
    # the cleaned cells are around the jet's impact (the nozzle-axis ray cast)
    impact = u._impact
    X, Y = lq.cell_centres()
    clean = (lq.contamination < lq.clean_threshold) & u._region_mask  # the region starts dirty everywhere
    assert clean.any()
    r = np.hypot(X[clean] - impact[0], Y[clean] - impact[1])
    assert r.max() < 0.012
    assert info["coverage"] > 0


def test_suction_needs_the_nozzle_near_the_surface(make):
    env = make(ENV_ID, region=SQUARE, organ_pose=OrganPose())
    env.reset(seed=2)
    u = env.unwrapped
    for _ in range(50):
        env.step(_zero(1.0))
    assert u._nozzle_distance > u.suction_reach
    for _ in range(50):
        _, _, _, _, info = env.step(_zero(-1.0))
    assert info["liquid_sucked_m3"] == 0.0


def test_pressing_the_tissue_is_measured_and_sucking_it_costs(make):
    env = make(ENV_ID, region=SQUARE, organ_pose=OrganPose(), depth=0.07)
    env.reset(seed=3)
    a = _zero(-1.0)
    a[2] = 0.1  # 5 mm/s down the shaft
    info = {}
    for _ in range(1500):
        _, _, term, _, info = env.step(a)
        if info["tissue_force_N"] > 0.2 or term:
            break
    assert info["tissue_force_N"] > 0.2
    assert info["sucking_tissue"] and info["cost"] == 1.0
    assert info["reward_terms"]["tissue_suction"] == 1.0


def test_liquid_layer_pickles_with_its_views():
    layer = LiquidLayer.flat((8, 8), 1e-3, slope=(0.1, 0.0))
    layer.deposit(np.full((8, 8), 1e-3))
    twin = pickle.loads(pickle.dumps(layer))
    clone = copy.deepcopy(layer)
    for other in (layer, twin, clone):
        other.step(0.01)
    np.testing.assert_array_equal(layer.depth, twin.depth)
    np.testing.assert_array_equal(layer.depth, clone.depth)
    assert twin.conservation_error()[0] < 1e-12


def test_policy_params_hide_the_hidden_state(make):
    env = make(ENV_ID)
    p = env.unwrapped.policy_params()
    for key in p:
        assert not any(w in key for w in ("depth", "stiffness", "organ", "region_mask", "impact"))
    obs_a, _ = env.reset(seed=0, options={"depth": 0.07, "region": SQUARE})
    obs_b, _ = env.reset(seed=0, options={"depth": 0.09, "region": SQUARE})
    assert obs_a.shape == obs_b.shape and set(env.unwrapped.policy_params()) == set(p)


def test_pixels_mode_shows_the_liquid(make):
    env = make(ENV_ID, obs_mode="pixels", region=SQUARE, organ_pose=OrganPose(), obs_width=96, obs_height=72)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["state"].shape == env.observation_space["state"].shape
    before = obs["image"].astype(int)
    for _ in range(100):
        obs, *_ = env.step(_zero(1.0))
    diff = np.abs(obs["image"].astype(int) - before).sum(axis=2)
    assert (diff > 20).sum() > 5  # the irrigated spot changed colour


def test_sweep_cleans_and_the_force_loop_lowers_lateral_force(make):
    results = {}
    for name in ("sweep_and_suction", "sweep_no_force", "zero"):
        env = make(ENV_ID, region=SQUARE, organ_pose=OrganPose(), depth=0.09)
        pol = policy_for(env, name)
        obs, _ = env.reset(seed=4)
        pol.reset(seed=0)
        lat = 0.0
        for _ in range(900):
            obs, _, term, trunc, info = env.step(pol.act(obs))
            lat = max(lat, info["lateral_force_N"])
        results[name] = (info["coverage"], lat)
    assert results["sweep_and_suction"][0] > 0.15
    assert results["zero"][0] == 0.0
    assert results["sweep_no_force"][0] > 0.1
    assert results["sweep_and_suction"][1] < results["sweep_no_force"][1]


def test_reproduction_writes_table_json_and_frames(tmp_path):
    from surg_envs.app.reproductions import REPRODUCTIONS
    from surg_envs.app.reproductions import cleaning_suction as rep

    assert REPRODUCTIONS["cleaning-suction"] == rep.__name__
    res = rep.run(episodes=1, horizon_s=2.0, outlines={"square": SQUARE}, poses={"level": OrganPose()},
                  progress=False)
    assert [r["policy"] for r in res["rows"]] == list(rep.POLICIES)
    assert res["frames"] and res["frames"][0]["image"].shape == (480, 640, 3)
    paths = rep.write(res, str(tmp_path))
    table = open(paths["table"]).read()
    assert "sweep_and_suction" in table and "coverage" in table
    assert (tmp_path / "cleaning_suction.png").stat().st_size > 1000


SMALL = [(290, 225), (350, 225), (350, 275), (290, 275)]
TILTED = OrganPose(np.radians(5.0), np.radians(-3.0), (-0.015, 0.01), (0.02, -0.02))


def _jet_at_region(env, steps, pump=1.0):
    info = {}
    for _ in range(steps):
        _, _, term, _, info = env.step(_zero(pump))
        assert not term
    return info


@pytest.mark.parametrize("boundary", ["closed", "outflow"])
def test_liquid_stays_in_the_patient_until_it_is_sucked(make, boundary):
    """Nothing leaves the abdomen but through the cannula: with the default closed patch edge the runoff pools on the
    organ; with an outflow edge what drains off still counts as residual (and as spill). No suction, no finish."""
    kw = {} if boundary == "closed" else {"liquid_kwargs": {"boundary": "outflow"}}
    env = make(ENV_ID, region=SQUARE, organ_pose=TILTED, shaft_tilt_deg=0.0, coverage_goal=1e-3, residual_goal=1.0,
               **kw)
    env.reset(seed=5)
    u = env.unwrapped
    _jet_at_region(env, 150)
    info = _jet_at_region(env, 600, pump=0.0)  # 12 s: the liquid runs downhill and pools
    lq = u.liquid
    assert info["liquid_jetted_m3"] > 0 and info["coverage"] > 1e-3
    if boundary == "closed":
        assert lq.liquid_outflow == 0.0
        assert lq.volume() == pytest.approx(lq.liquid_in, rel=1e-12)
    else:
        assert lq.liquid_outflow > 0.01 * lq.liquid_in  # this slope drains through the edge
    assert info["residual_liquid"] == pytest.approx(1.0, rel=1e-12)
    assert info["spill_outside_region"] >= lq.liquid_outflow / info["liquid_jetted_m3"]
    assert not info["finished"]  # coverage and residual goals met, but nothing was sucked


def test_residual_is_what_suction_has_not_taken_back(make):
    env = make(ENV_ID, region=SQUARE, organ_pose=OrganPose(), shaft_tilt_deg=0.0, depth=0.09)
    env.reset(seed=6)
    u = env.unwrapped
    _jet_at_region(env, 100)
    a = _zero(0.0)
    a[2] = 1.0  # down the shaft (50 mm/s) until the nozzle is within suction reach
    for _ in range(200):
        env.step(a)
        if u._nozzle_distance < 0.008:
            break
    info = _jet_at_region(env, 100, pump=-1.0)
    assert info["liquid_sucked_m3"] > 0
    assert info["residual_liquid"] == pytest.approx(1.0 - info["liquid_sucked_m3"] / info["liquid_jetted_m3"],
                                                    rel=1e-9)


def test_random_shaft_tilt_starts_the_spot_off_centre_and_the_sweep_still_covers(make):
    """The v1 arm draws the port and a shaft tilt up to 15 deg: the spot (the jet's image) starts off-centre; the
    identification and the raster sweep cope (coverage goal met after the sweep), over a few seeds."""
    offsets = []
    for seed in (0, 1, 3):
        env = make(ENV_ID, region=SMALL, organ_pose=OrganPose())
        pol = policy_for(env, "sweep_and_suction")
        obs, info = env.reset(seed=seed)
        pol.reset(seed=seed)
        sl = env.unwrapped.layout.slices
        offsets.append(np.hypot(*(obs[sl["features"]][:2] - (320.0, 240.0))))
        while pol.phase in ("identify", "sweep"):
            obs, _, term, trunc, info = env.step(pol.act(obs))
            assert not (term or trunc)
        assert info["coverage"] >= env.unwrapped.coverage_goal, seed
        assert info["liquid_sucked_m3"] == 0.0
    assert max(offsets) > 50.0


def test_reference_finishes_only_after_sucking_the_pools_up(make):
    """sweep_and_suction: sweep, then suction pool by pool (touch, retract, suck); the env says finished only
    once enough liquid was sucked back; residual falls during suction; the tissue is never pressed beyond the
    limit nor sucked. Seed 1 starts with the spot ~90 px off-centre (random shaft tilt)."""
    env = make(ENV_ID, region=SMALL, organ_pose=OrganPose(), horizon_s=90.0, residual_goal=0.5)
    pol = policy_for(env, "sweep_and_suction")
    obs, info = env.reset(seed=1)
    pol.reset(seed=1)
    u = env.unwrapped
    res, pumps, costs, tissue, sucking = [], [], [], [], []
    term = trunc = False
    while not (term or trunc):
        obs, _, term, trunc, info = env.step(pol.act(obs))
        res.append(info["residual_liquid"])
        pumps.append(info["pump"])
        costs.append(info["cost"])
        tissue.append(info["tissue_force_N"])
        sucking.append(info["sucking_tissue"])
    assert info["termination_reason"] == "finished" and info["success"]
    assert info["liquid_sucked_m3"] >= 0.5 * info["liquid_jetted_m3"]
    res, pumps = np.array(res), np.array(pumps)
    first_suck = int(np.argmax(pumps < 0))
    assert pumps[first_suck] < 0 and res[first_suck - 1] == pytest.approx(1.0)  # nothing lost before suction
    assert res[-1] <= 0.5 < res[first_suck - 1]
    assert np.all(np.diff(res[first_suck:]) <= 1e-12)  # residual only falls once suction started
    assert pol.visits >= 1
    assert max(tissue) > 0.05  # the nozzle did touch the tissue (the touch-and-retract approach) ...
    assert max(tissue) < u.tissue_force_limit and not any(sucking) and sum(costs) == 0  # ... gently, never sucking it


def test_v1_reference_finishes_on_a_tilted_organ():
    """CleaningSuction-v1 (saline-film flow constants): the reference sweeps the small region on the tilted organ
    and sucks the runoff pools back within 120 s (coverage and residual goals met, the pump off), never pressing
    the tissue beyond the limit nor sucking it. (On v0, whose liquid drains ~30x slower than a saline film, the same
    episode ended at the 120 s horizon with 57 % of the liquid still in the patient, with ``aim="centre"``.)"""
    env = gym.make("SurgEnvs/CleaningSuction-v1", region=SMALL, organ_pose=TILTED, horizon_s=120.0)
    try:
        pol = policy_for(env, "sweep_and_suction")
        obs, info = env.reset(seed=1)
        pol.reset(seed=1)
        term = trunc = False
        costs = 0.0
        while not (term or trunc):
            obs, _, term, trunc, info = env.step(pol.act(obs))
            costs += info["cost"]
        assert info["termination_reason"] == "finished" and info["success"]
        assert info["residual_liquid"] <= 0.1 and info["coverage"] >= 0.9
        assert info["max_tissue_force_N"] < env.unwrapped.tissue_force_limit and costs == 0
    finally:
        env.close()
