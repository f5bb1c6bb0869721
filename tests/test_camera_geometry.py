"""Pinhole camera math (surg_envs.geometry.camera) against hand values and against MuJoCo's own renderer."""

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from surg_envs.geometry import camera as cam  # noqa: E402

CAM_POS = np.array([0.05, -0.30, 0.25])
CAM_TARGET = np.zeros(3)

SCENE_XML = """
<mujoco>
  <statistic extent="1" center="0 0 0"/>
  <visual>
    <map znear="0.01" zfar="10"/>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
  </visual>
  <asset><material name="red" rgba="1 0 0 1" emission="1" specular="0" shininess="0"/></asset>
  <worldbody>
    <camera name="endo" pos="{pos}" xyaxes="{xyaxes}" fovy="{fovy}"/>
    <body name="ball" mocap="true" pos="0 0 0">
      <geom type="sphere" size="0.004" material="red" contype="0" conaffinity="0"/>
      <site name="centre" size="0.001" rgba="0 0 0 0"/>
    </body>
  </worldbody>
</mujoco>
"""


def _model(fovy):
    xmat = cam.look_at_xmat(CAM_POS, CAM_TARGET)
    xyaxes = " ".join(f"{x:.12f}" for x in np.concatenate([xmat[:, 0], xmat[:, 1]]))
    pos = " ".join(f"{x:.6f}" for x in CAM_POS)
    return mujoco.MjModel.from_xml_string(SCENE_XML.format(pos=pos, xyaxes=xyaxes, fovy=fovy)), xmat


def _red_centroid(img):
    """Intensity-weighted centroid of the red blob, in the continuous pixel convention (index + 0.5)."""
    red = img[..., 0].astype(float) * (img[..., 1] < 60) * (img[..., 2] < 60)
    rows, cols = np.nonzero(red > 0)
    weights = red[rows, cols]
    assert weights.sum() > 0, "sphere not rendered"
    return np.array([(cols * weights).sum() / weights.sum() + 0.5, (rows * weights).sum() / weights.sum() + 0.5])


@pytest.mark.parametrize("fovy,width,height", [(50.0, 320, 200), (35.0, 160, 160)])
def test_projection_matches_mujoco_render(fovy, width, height):
    model, xmat = _model(fovy)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.cam_xmat[0], xmat.ravel(), atol=1e-9)  # look_at == MuJoCo's camera frame
    K = cam.intrinsics(fovy, width, height)
    rng = np.random.default_rng(0)
    errors = []
    with mujoco.Renderer(model, height, width) as renderer:
        for _ in range(6):
            data.mocap_pos[0] = rng.uniform(-0.05, 0.05, 3)
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera="endo")
            img = renderer.render()
            uv, front = cam.project(data.site("centre").xpos[None], data.cam_xpos[0], data.cam_xmat[0], K)
            assert front[0] and cam.in_image(uv, width, height)[0]
            errors.append(np.abs(uv[0] - _red_centroid(img)))
    assert np.max(errors) < 1.0, errors
    assert np.mean(errors) < 0.3, errors  # measured ~0.05 px


def test_intrinsics_values_and_fovx():
    K = cam.intrinsics(90.0, 640, 480)
    np.testing.assert_allclose(K, [[240.0, 0, 320.0], [0, 240.0, 240.0], [0, 0, 1]], atol=1e-9)
    assert cam.fovx_deg(90.0, 480, 480) == pytest.approx(90.0)
    assert cam.fovx_deg(45.0, 640, 480) > 45.0


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(fovy=0.5, width=640, height=480), "fovy"),
        (dict(fovy=179.0, width=640, height=480), "fovy"),
        (dict(fovy=float("nan"), width=640, height=480), "fovy"),
        (dict(fovy=45.0, width=8, height=480), "width"),
        (dict(fovy=45.0, width=640, height=5000), "height"),
        (dict(fovy=45.0, width=64.5, height=480), "width"),
    ],
)
def test_invalid_intrinsics_raise_one_line_error_naming_parameter(kwargs, name):
    with pytest.raises(ValueError) as excinfo:
        cam.intrinsics(**kwargs)
    message = str(excinfo.value)
    assert message.startswith(name) and "\n" not in message


def test_project_conventions_axis_directions_and_behind():
    # camera at origin with identity frame: looks along -z, +y up, +x right
    K = cam.intrinsics(60.0, 200, 100)
    f = 50.0 / math.tan(math.radians(30.0))
    pts = np.array([[0, 0, -1.0], [0.1, 0, -1.0], [0, 0.1, -1.0], [0, 0, 1.0]])
    uv, front = cam.project(pts, np.zeros(3), np.eye(3), K)
    np.testing.assert_array_equal(front, [True, True, True, False])
    np.testing.assert_allclose(uv[0], [100.0, 50.0])
    np.testing.assert_allclose(uv[1], [100.0 + 0.1 * f, 50.0])  # +x -> right
    np.testing.assert_allclose(uv[2], [100.0, 50.0 - 0.1 * f])  # +y (up) -> smaller v
    assert np.all(np.isnan(uv[3]))
    np.testing.assert_array_equal(cam.in_image(uv, 200, 100), [True, True, True, False])
    np.testing.assert_array_equal(cam.in_image([[-0.1, 5], [199.9, 99.9], [200, 5]], 200, 100), [False, True, False])


def test_pixel_rays_invert_projection():
    rng = np.random.default_rng(1)
    xmat = cam.look_at_xmat(CAM_POS, CAM_TARGET)
    K = cam.intrinsics(45.0, 640, 480)
    pts = rng.uniform(-0.05, 0.05, (10, 3))
    uv, _ = cam.project(pts, CAM_POS, xmat, K)
    origin, dirs = cam.pixel_rays(uv, CAM_POS, xmat, K)
    to_pts = pts - origin
    to_pts /= np.linalg.norm(to_pts, axis=1, keepdims=True)
    np.testing.assert_allclose(dirs, to_pts, atol=1e-12)
