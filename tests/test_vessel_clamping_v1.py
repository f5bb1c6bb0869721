"""SurgEnvs/VesselClamping-v1: the vessel lies on (collides with) the organ, the clamp must hold it between the jaws.

v0's failure (issue 12): its target put the jaw tips 2 mm above the organ, 0.5 mm above the axis of the 3 mm vessel,
which did not collide with the organ; closing, the jaws' edges pushed the vessel down through the organ and met
above it (opening 0 mm, squeeze ~0.01 N from grazing contacts), which v0's ``clamped`` accepted while the grazes
lasted. Convergence runs use the shortened schedule FAST of ``tests/test_vessel_clamping.py``."""

import mujoco
import numpy as np
import pytest

from baselines.registry import policy_for
from surg_envs.evaluation import evaluate
from surg_envs.models import clamping as scene

V0, V1 = "SurgEnvs/VesselClamping-v0", "SurgEnvs/VesselClamping-v1"
FAST = dict(gain=1.0, w_max=(0.01, 0.1, 0.1, 0.2), phi_probe_s=1.0, probe_s=1.0, dwell_s=0.3, close_delay_s=0.2)


def _vessel_height_over_organ(u) -> np.ndarray:
    ax = u.clamp.vessel_axis()
    return ax[:, 2] - scene.OrganShape().height_at(ax[:, 0], ax[:, 1])


def _press_vessel(env_id, make, force=0.3):
    """Push the middle vessel segments down with ``force`` N each for 0.5 s; the vessel's height over the organ."""
    env = make(env_id, horizon_s=5.0)
    env.reset(seed=0)
    u = env.unwrapped
    bodies = u.clamp.vessel_bodies[3:5]
    u.data.xfrc_applied[bodies, 2] = -force
    for _ in range(50):
        env.step(np.zeros(7, dtype=np.float32))
    return _vessel_height_over_organ(u), u


def test_v1_vessel_rests_on_the_organ_and_is_pressed_against_it_not_through_it(make):
    m = make(V1).unwrapped.model
    organ = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "organ")
    vessel = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "vessel_3")
    assert (m.geom_contype[organ] & m.geom_conaffinity[vessel]) or (m.geom_contype[vessel] & m.geom_conaffinity[organ])
    h1, u1 = _press_vessel(V1, make)
    radius = u1.vessel_shape.radius
    assert h1.min() > radius - 6e-4  # held up by organ contacts (0.4 mm of contact softness, the organ yields)
    touching = {int(c.geom1) for c in u1.data.contact[:u1.data.ncon]} | {int(c.geom2) for c in
                                                                          u1.data.contact[:u1.data.ncon]}
    assert organ in touching and vessel in touching
    h0, u0 = _press_vessel(V0, make)  # v0: no organ contact, the same push bends the vessel into the organ
    assert h0.min() < u0.vessel_shape.radius - 2e-3  # below the organ surface


def test_v1_target_puts_the_jaws_below_the_vessel_axis_and_clear_of_the_organ(make):
    env = make(V1)
    env.reset(seed=0)
    u = env.unwrapped
    organ = scene.OrganShape()
    for fraction in (0.35, 0.5, 0.65):
        point, tip, rot = u.clamp_pose(fraction)
        corners = scene.open_jaw_tip_corners(tip, rot)
        gap = corners[:, 2] - organ.height_at(corners[:, 0], corners[:, 1])
        assert gap.min() == pytest.approx(u.clamp_clearance, abs=2e-5)
        centre = tip + scene.JAW_LENGTH * rot[:, 2]
        assert centre[2] < point[2] - 2e-4  # the inner faces span the vessel's widest section


def test_staged_controller_clamps_the_vessel_between_the_jaws_on_v1():
    res = evaluate(V1, lambda env: policy_for(env, "visual_servo_staged", **FAST), episodes=1, seed=1,
                   env_kwargs={"horizon_s": 30.0}, progress=False)
    m = res["per_episode"][0]["metrics"]
    assert m["clamp_success"] and m["termination_reason"] == "horizon"
    assert m["feature_error_px"] < 3.0 and m["phi_error_deg"] < 3.0 and m["alpha_error_px"] < 2.0
    assert m["max_lateral_force_N"] < 5.0 and m["max_tissue_force_N"] < 2.0
    tr = res["traces"][0]
    assert np.all(np.diff(tr["stage"]) >= 0) and tr["stage"][-1] == 6
    assert m["time_to_converge_s"] < m["clamp_time_s"]
    assert tr["clamped"][-200:].all()  # held to the end once clamped, not a transient


def test_v1_closed_clamp_holds_the_vessel_diameter_and_squeezes_it(make):
    env = make(V1, horizon_s=30.0)
    pol = policy_for(env, "visual_servo_staged", **FAST)
    obs, _ = env.reset(seed=1)
    pol.reset(seed=1)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(pol.act(obs))
        done = term or trunc
    diameter = 2.0 * env.unwrapped.vessel_shape.radius
    assert info["success"] and info["jaw_on_vessel"].all()
    assert 0.6 * diameter < info["jaw_opening_m"] < diameter  # the vessel between the jaws, a little squeezed
    assert info["squeeze_N"].min() > 1.0


def test_v1_clamp_needs_the_vessel_between_the_jaws(make):
    """The v0 failure mode on v1's physics: jaws closed over the top of the vessel (tips 0.2 mm below its top) touch
    it with both jaws, which v0's rule counted, but do not hold it: never clamped."""
    env = make(V1, horizon_s=30.0, clearance_at="tip", clamp_clearance=0.0038)
    pol = policy_for(env, "visual_servo_staged", **FAST)
    obs, _ = env.reset(seed=1)
    pol.reset(seed=1)
    v0_rule = 0
    diameter = 2.0 * env.unwrapped.vessel_shape.radius
    for _ in range(3000):
        obs, _, term, trunc, info = env.step(pol.act(obs))
        v0_rule += bool(info["features_converged"] and info["jaw_command"] >= 1.0 and info["jaw_on_vessel"].all()
                        and info["jaw_opening_m"] <= 2.0 * diameter)
        assert not info["clamped"]
        if term or trunc:
            break
    assert v0_rule > 100 and not info["success"]


def test_direct_comparator_cannot_identify_alpha_behind_the_tool(make):
    """At every start the LED faces away from the endoscope (the target roll turns it towards it): the up-front
    probes measure no alpha, so visual_servo_direct stops after them with J_i31..J_i34 unidentified (not fitted to
    held values)."""
    env = make(V1, horizon_s=12.0)
    pol = policy_for(env, "visual_servo_direct")
    obs, info = env.reset(seed=0)
    pol.reset(seed=0)
    assert not info["marker_visible"][2] and info["led_occluded"]
    for _ in range(950):
        obs, *_ = env.step(pol.act(obs))
    assert pol.stage == "failed"
    assert all(name in pol.servo.failure for name in ("J_i31", "J_i32", "J_i33", "J_i34"))
