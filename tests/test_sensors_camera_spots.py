"""Camera sensor (image, K, pose, pickling) and LaserSpots (mj_ray spots, markers, projection, occlusion)."""

import copy
import pickle

import mujoco
import numpy as np
import pytest

from surg_envs.geometry import camera as cam_geom
from surg_envs.sensors.camera import Camera
from surg_envs.sensors.laser_spot import PARK, LaserSpots

XML = """
<mujoco>
  <statistic extent="1" center="0 0 0"/>
  <visual><map znear="0.01" zfar="10"/><global offwidth="160" offheight="120"/><quality shadowsize="0"/></visual>
  <asset>
    <material name="laser" rgba="1 0 0 1" emission="1"/>
    <material name="tissue" rgba="0.5 0.3 0.3 1"/>
  </asset>
  <worldbody>
    <light pos="0 0 1" dir="0 0 -1" directional="true"/>
    <camera name="endo" pos="0.1 0 0.3" xyaxes="0 1 0 -0.95 0 0.31" fovy="60"/>
    <site name="fixed" pos="0 0 0.5"/>
    <geom name="tissue" type="plane" size="1 1 0.01" group="1" material="tissue"/>
    <geom name="blocker" type="box" pos="5 5 0.1" size="0.003 0.003 0.003" group="2" rgba="0 0 1 1"/>
    <body name="tool" mocap="true" pos="0 0 0.1">
      <site name="beam_a" pos="0 -0.01 0" quat="0 1 0 0" group="5"/>
      <site name="beam_b" pos="0 0.01 0" quat="0 1 0 0" group="5"/>
    </body>
    <body name="spot_a" mocap="true"><site name="mark_a" size="0.004" material="laser" group="4"/></body>
    <body name="spot_b" mocap="true"><site name="mark_b" size="0.004" material="laser" group="4"/></body>
  </worldbody>
</mujoco>
"""


@pytest.fixture
def scene():
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _spots(model, camera=None, **kw):
    return LaserSpots(model, ["beam_a", "beam_b"], ray_groups=[1], markers=["mark_a", "mark_b"], camera=camera,
                      occluder_groups=[1, 2], **kw)


def test_beams_hit_the_plane_below_the_emitters_and_follow_the_tool(scene):
    model, data = scene
    spots = _spots(model)
    r = spots.update(data)
    np.testing.assert_allclose(r.points, [[0, -0.01, 0], [0, 0.01, 0]], atol=1e-12)
    np.testing.assert_allclose(r.distance, [0.1, 0.1], atol=1e-12)
    assert r.hit.all() and (r.geom == model.geom("tissue").id).all()
    # markers follow the spots (mocap for the next step, site_xpos for this frame's render)
    np.testing.assert_allclose(data.mocap_pos[model.body("spot_a").mocapid[0]], r.points[0])
    np.testing.assert_allclose(data.site_xpos[model.site("mark_b").id], r.points[1])
    # tilt the tool 30 deg about x: the spots move on the plane along y by h tan(30 deg)
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([1.0, 0, 0]), np.radians(30))
    data.mocap_quat[0] = quat
    mujoco.mj_forward(model, data)
    r = spots.update(data)
    c, sn = np.cos(np.radians(30)), np.sin(np.radians(30))
    # emitter a now at (0, -0.01 c, 0.1 - 0.01 s), beam along (0, s, -c)
    assert r.points[0, 1] == pytest.approx(-0.01 * c + (0.1 - 0.01 * sn) * sn / c, abs=1e-12)
    assert r.points[:, 2] == pytest.approx([0, 0], abs=1e-12)


def test_beams_that_miss_or_exceed_the_range_hit_nothing_and_park_their_marker(scene):
    model, data = scene
    data.mocap_quat[0] = [0, 1, 0, 0]  # beams point up: nothing above
    mujoco.mj_forward(model, data)
    r = _spots(model).update(data)
    assert not r.hit.any() and (r.distance == -1).all() and (r.geom == -1).all()
    np.testing.assert_allclose(data.site_xpos[model.site("mark_a").id], PARK)
    data.mocap_quat[0] = [1, 0, 0, 0]
    mujoco.mj_forward(model, data)
    assert not _spots(model, max_range=0.05).update(data).hit.any()
    assert _spots(model, max_range=0.15).update(data).hit.all()


def test_projection_matches_the_pinhole_model_and_the_rendered_marker(scene):
    model, data = scene
    camera = Camera(model, "endo", 160, 120, sitegroups=[4])
    r = _spots(model, camera=camera).update(data)
    uv, front = cam_geom.project(r.points, data.cam_xpos[0], data.cam_xmat[0], cam_geom.intrinsics(60, 160, 120))
    np.testing.assert_allclose(r.uv, uv)
    assert r.in_image.all() and not r.occluded.any() and r.visible.all()
    np.testing.assert_allclose(camera.K, cam_geom.intrinsics(60, 160, 120))
    pos, rot = camera.pose(data)
    np.testing.assert_allclose(rot, data.cam_xmat[0].reshape(3, 3))
    on = camera.image(data)
    off = camera.image(data, sitegroups=[])
    assert on.shape == (120, 160, 3) and on.dtype == np.uint8
    diff = np.abs(on.astype(int) - off.astype(int)).max(axis=2)
    rows, cols = np.nonzero(diff > 40)
    assert rows.size > 0
    # every marker pixel lies within a few pixels of one of the projected spots
    pix = np.stack([cols + 0.5, rows + 0.5], axis=1)
    d = np.min(np.linalg.norm(pix[:, None, :] - r.uv[None], axis=2), axis=1)
    assert d.max() < 5.0
    camera.close()


def test_a_geom_between_camera_and_spot_occludes_it(scene):
    model, data = scene
    camera = Camera(model, "endo", 160, 120)
    spots = _spots(model, camera=camera)
    r = spots.update(data)
    # put the blocker on the line of sight to spot a
    mid = 0.2 * data.cam_xpos[0] + 0.8 * r.points[0]
    model.geom_pos[model.geom("blocker").id] = mid
    mujoco.mj_forward(model, data)
    r = spots.update(data)
    assert r.occluded[0] and not r.visible[0] and r.in_image[0]
    assert not r.occluded[1] and r.visible[1]
    # outside the occluder groups it does not count
    r = LaserSpots(model, ["beam_a"], [1], camera=camera, occluder_groups=[1]).update(data)
    assert r.visible[0]


def test_camera_pickles_without_its_renderer_and_renders_again(scene):
    model, data = scene
    camera = Camera(model, "endo", 32, 24)
    img = camera.image(data)
    twin = pickle.loads(pickle.dumps(camera))
    assert twin._renderer is None
    np.testing.assert_array_equal(twin.image(data), img)
    assert copy.deepcopy(camera)._renderer is None
    camera.close()
    twin.close()


def test_bad_arguments(scene):
    model, _ = scene
    with pytest.raises(ValueError, match="camera must be one of"):
        Camera(model, "nope", 64, 48)
    with pytest.raises(ValueError, match="width must be in"):
        Camera(model, "endo", 8, 48)
    with pytest.raises(ValueError, match="sitegroups"):
        Camera(model, "endo", 64, 48, sitegroups=[7])
    with pytest.raises(ValueError, match="emitter 'x'"):
        LaserSpots(model, ["x"], [1])
    with pytest.raises(ValueError, match="mocap"):
        LaserSpots(model, ["beam_a"], [1], markers=["fixed"])
    with pytest.raises(ValueError, match="one site per emitter"):
        LaserSpots(model, ["beam_a", "beam_b"], [1], markers=["mark_a"])
    with pytest.raises(ValueError, match="max_range"):
        LaserSpots(model, ["beam_a"], [1], max_range=0.0)


def test_camera_project_of_a_few_points_matches_the_pinhole_model(scene):
    """The per-step path (a few points, on Python floats) agrees with surg_envs.geometry.camera on points in view,
    outside the image, behind the camera and NaN; more points take the vectorised path, with the same answer."""
    model, data = scene
    camera = Camera(model, "endo", 160, 120)
    rng = np.random.default_rng(3)
    pts = np.vstack([rng.uniform(-0.15, 0.15, (5, 3)) * [1, 1, 0.2], [[0.1, 0, 0.5]], [[np.nan, 0, 0]]])
    want_uv, front = cam_geom.project(pts, data.cam_xpos[0], data.cam_xmat[0], cam_geom.intrinsics(60, 160, 120))
    want_in = front & cam_geom.in_image(want_uv, 160, 120)
    assert want_in.any() and not want_in.all() and not front.all()
    for chunk in (slice(0, 3), slice(3, 7), slice(0, 7)):
        uv, ok = camera.project(data, pts[chunk])
        np.testing.assert_allclose(uv, want_uv[chunk], rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(ok, want_in[chunk])
    many = np.repeat(pts, 3, axis=0)
    uv, ok = camera.project(data, many)
    np.testing.assert_allclose(uv, np.repeat(want_uv, 3, axis=0), rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(ok, np.repeat(want_in, 3))
