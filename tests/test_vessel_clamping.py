"""SurgEnvs/VesselClamping-v0: scene, sensing, make-time errors, pixels mode, and the staged reference controller.

Convergence runs use a shortened schedule (FAST: gain 1/s, larger saturation, 1 s probes; the paper's timeline of
~40+ s is what ``surg-envs reproduce krupa-fig7`` runs)."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from baselines.clamping.spot_extraction import extract_spots
from baselines.registry import policy_for
from surg_envs.evaluation import evaluate
from surg_envs.models import clamping as scene
from surg_envs.sensors.laser_features import LaserFeatureTracker

ENV_ID = "SurgEnvs/VesselClamping-v0"
FAST = dict(gain=1.0, w_max=(0.01, 0.1, 0.1, 0.2), phi_probe_s=1.0, probe_s=1.0, dwell_s=0.3, close_delay_s=0.2)


def test_contacts_only_between_organ_vessel_jaws_and_the_arm_stays_contact_free(make):
    u = make(ENV_ID).unwrapped
    m = u.model
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "": g for g in range(m.ngeom)}
    colliding = {n for n, g in names.items() if m.geom_contype[g] or m.geom_conaffinity[g]}
    assert colliding == {"organ", "jaw_1", "jaw_2", *(f"vessel_{i}" for i in range(8))}
    assert "liver" not in names and "jaw_a" not in names
    assert m.nu == 8  # six arm servos and the two jaws


def test_jaws_close_by_actuator_and_touch_nothing_in_free_space(make):
    env = make(ENV_ID, horizon_s=5.0)
    env.reset(seed=0)
    a = np.zeros(7, dtype=np.float32)
    _, _, _, _, info = env.step(a)
    assert info["jaw_opening_m"] == pytest.approx(2 * scene.JAW_OPEN, abs=2e-4)
    a[6] = 1.0
    for _ in range(50):
        _, _, _, _, info = env.step(a)
    assert info["jaw_opening_m"] < 2e-4
    assert not info["jaw_on_vessel"].any() and not info["clamped"] and info["tissue_force_N"] == 0.0


def test_spots_lie_on_the_organ_and_move_with_the_tool(make):
    env = make(ENV_ID, horizon_s=5.0)
    _, info = env.reset(seed=0)
    u = env.unwrapped
    pts0 = u._spot.points.copy()
    organ = scene.OrganShape()
    assert u._spot.hit.all()
    np.testing.assert_allclose(pts0[:, 2], organ.height_at(pts0[:, 0], pts0[:, 1]), atol=5e-4)
    a = np.zeros(7, dtype=np.float32)
    a[5] = 1.0  # roll about z_c at 0.35 rad/s for 1 s: the spots turn about the shaft's axis, phi follows
    for _ in range(100):
        _, _, _, _, info2 = env.step(a)
    moved = u._spot.points
    assert np.linalg.norm(moved - pts0, axis=1).min() > 1e-3
    assert abs(info2["features_true"][3] - info["features_true"][3]) > 0.05
    # parallel beams 2 b apart: spots at least 2 b apart, more on a surface oblique to the beams (< 45 deg here)
    sep = np.linalg.norm(moved[1] - moved[0])
    assert 2 * scene.MARKERS.beam_half_spacing - 1e-9 <= sep < 2 * scene.MARKERS.beam_half_spacing / np.cos(np.pi / 4)


@pytest.mark.parametrize("kwargs, message", [
    ({"vessel_center": (0.3, 0.0)}, "vessel .* must lie on the organ"),
    ({"target": (700.0, 100.0, 30.0, 0.0)}, "target .* inside the 640x480 image"),
    ({"target": "paper", "image_size": (84, 84)}, "inside the 84x84 image"),
    ({"image_size": (8, 84)}, "width must be in"),
    ({"camera_fovy": 200.0}, "fovy must be in"),
    ({"obs_mode": "depth"}, "obs_mode must be one of"),
    ({"depth_range": (0.06, 0.12)}, "depth_range / depth must keep the open jaws"),
    ({"camera_pos_range": ((0.0, 0.1), (0.0, 0.1), (0.25, 0.4))}, r"camera_pos_range\[2\]"),
    ({"spot_dropout_prob": 1.5}, "spot_dropout_prob"),
])
def test_bad_configuration_is_a_clear_error_at_make_time(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make(ENV_ID, **kwargs)


def test_policy_sees_no_hidden_state(make):
    env = make(ENV_ID)
    obs, info = env.reset(seed=3)
    params = env.unwrapped.policy_params()
    flat = str(params)
    assert "depth" not in flat.replace("depth_estimator", "") and "stiffness" not in flat
    assert not np.any(np.isclose(obs, info["true_depth_m"], rtol=0, atol=1e-6))
    # calibration error: the published K stays the nominal one
    env2 = make(ENV_ID, camera_fovy_error_deg=5.0)
    env2.reset(seed=0)
    assert env2.unwrapped.policy_params()["camera_K"] == params["camera_K"]
    assert env2.unwrapped.endoscope.fovy == pytest.approx(65.0)


def test_pixels_mode_images_and_extraction_agree_with_the_projected_features(make):
    env = make(ENV_ID, obs_mode="pixels", markers_off_image=True, image_size=(320, 240), pixel_noise_std=0.0)
    obs, info = env.reset(seed=0)
    assert isinstance(env.observation_space, gym.spaces.Dict)
    assert obs["image"].shape == (240, 320, 3) and obs["image"].dtype == np.uint8
    assert env.observation_space.contains(obs)
    det = extract_spots(obs["image"], obs["image_off"])
    assert det.visible[:2].all()
    uv = env.unwrapped._spot.uv
    assert np.linalg.norm(det.points[:2] - uv, axis=1).max() < 1.0
    reading = LaserFeatureTracker().measure(det.points, det.visible)
    np.testing.assert_allclose(reading.s[[0, 1]], info["features_true"][[0, 1]], atol=0.7)


def test_staged_controller_converges_stage_by_stage_then_clamps():
    res = evaluate(ENV_ID, lambda env: policy_for(env, "visual_servo_staged", **FAST), episodes=1, seed=1,
                   env_kwargs={"horizon_s": 30.0}, progress=False)
    m = res["per_episode"][0]["metrics"]
    assert m["clamp_success"] and m["termination_reason"] == "horizon"
    assert m["feature_error_px"] < 3.0 and m["phi_error_deg"] < 3.0 and m["alpha_error_px"] < 2.0
    assert m["max_lateral_force_N"] < 5.0 and m["max_tissue_force_N"] < 2.0
    tr = res["traces"][0]
    stage = tr["stage"]
    assert np.all(np.diff(stage) >= 0) and stage[-1] == 6  # identify_phi .. done, in order, never back
    err = np.abs(tr["s"] - tr["target"])
    uv = np.hypot(err[:, 0], err[:, 1])
    end_phi = np.flatnonzero(stage >= 2)[0]
    # phase 1 servoes phi only: phi is at its target while (u, v) is still far from it
    assert np.degrees(err[end_phi, 3]) < 3.0 and uv[end_phi] > 5.0
    assert m["time_to_converge_s"] < m["clamp_time_s"]
