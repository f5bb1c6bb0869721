"""A simulated endoscope: one named MuJoCo camera of a scene, its images, intrinsics and pose.

:class:`Camera` wraps one ``mujoco.Renderer`` for one camera of the model (``<camera name=...>``). Images are
rendered with shadows and reflections off (and without multisampling up to 128x128 pixels, where it halves the frame
rate of software rendering for no benefit); which site and geom groups are drawn is an argument, so a scene can keep
its debugging sites out of the endoscope image and switch optical markers on and off per frame
(:meth:`Camera.image`'s ``sitegroups``). Intrinsics ``K`` come from the model's ``cam_fovy`` and the image size through
:mod:`surg_envs.geometry.camera` (MuJoCo's convention: vertical field of view, principal point at the image centre,
``v`` down). The pose is read from ``data.cam_xpos`` / ``data.cam_xmat``. The renderer is dropped when the camera is
pickled or deep-copied and rebuilt lazily.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from surg_envs.geometry import camera as cam_geom

N_GROUPS = 6  # mjNGROUP
_FEW = 8  # Camera.project works on Python floats up to this many points, with NumPy above


_MASKS: dict[tuple[int, ...], np.ndarray] = {}  # validated masks by groups: per-step callers do not rebuild them


def _group_mask(groups: Sequence[int] | None, name: str) -> np.ndarray | None:
    """The ``(6,)`` uint8 group mask of ``groups`` (None: None), read-only and shared between callers."""
    if groups is None:
        return None
    key = tuple(groups) if isinstance(groups, (tuple, list)) else None
    if key is not None and all(type(g) is int for g in key):  # bool and NumPy integers take the checked path
        mask = _MASKS.get(key)
        if mask is not None:
            return mask
    else:
        key = None
    mask = np.zeros(N_GROUPS, dtype=np.uint8)
    for g in groups:
        if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or not 0 <= int(g) < N_GROUPS:
            raise ValueError(f"{name} must hold group numbers in [0, {N_GROUPS - 1}], got {list(groups)!r}")
        mask[int(g)] = 1
    mask.flags.writeable = False
    if key is not None:
        _MASKS[key] = mask
    return mask


def headless_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """An offscreen renderer for image observations: shadows and reflections off (about 10x cheaper in software
    rendering), and no multisampling up to 128x128 pixels (4x MSAA halves the frame rate of small frames for no
    benefit to an 84x84 observation)."""
    model.vis.quality.offsamples = 0 if width * height <= 128 * 128 else 4
    renderer = mujoco.Renderer(model, height=height, width=width)
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
    return renderer

def upload_assets(renderer: mujoco.Renderer, model: mujoco.MjModel, *, textures: Sequence[int] = (),
                  hfields: Sequence[int] = ()) -> None:
    """Re-upload textures and height fields (ids) of ``model`` that changed on the CPU side (``model.tex_data``,
    ``model.hfield_data``) to ``renderer``'s GPU context (``mjr_uploadTexture`` / ``mjr_uploadHField``)."""
    renderer._gl_context.make_current()
    for hid in hfields:
        mujoco.mjr_uploadHField(model, renderer._mjr_context, int(hid))
    for tid in textures:
        mujoco.mjr_uploadTexture(model, renderer._mjr_context, int(tid))


class Camera:
    """One named camera of ``model`` rendered at ``width x height``.

    Args:
        model: the compiled model (its offscreen buffer is enlarged to ``width x height`` if needed).
        name: the camera's name in the model.
        width, height: image size in pixels, each in [16, 4096].
        sitegroups: site groups drawn by default (None: MuJoCo's default, groups 0-2).
        geomgroups: geom groups drawn (None: MuJoCo's default, groups 0-2).
    """

    def __init__(self, model: mujoco.MjModel, name: str, width: int, height: int,
                 sitegroups: Sequence[int] | None = None, geomgroups: Sequence[int] | None = None):
        self.cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if self.cam_id < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
            raise ValueError(f"camera must be one of {names}, got {name!r}")
        cam_geom.validate_intrinsics(float(model.cam_fovy[self.cam_id]), width, height)
        self.model, self.name = model, name
        self.width, self.height = int(width), int(height)
        self._sitegroups = _group_mask(sitegroups, "sitegroups")
        self._geomgroups = _group_mask(geomgroups, "geomgroups")
        model.vis.global_.offwidth = max(self.width, int(model.vis.global_.offwidth))
        model.vis.global_.offheight = max(self.height, int(model.vis.global_.offheight))
        self._renderer: mujoco.Renderer | None = None
        self._option = mujoco.MjvOption()
        self._K_cache: tuple[float, np.ndarray] | None = None
        self._gid = np.zeros(1, dtype=np.int32)

    # ------------------------------------------------------------- geometry
    @property
    def fovy(self) -> float:
        """Vertical field of view (deg), read from the model (it may be changed per episode)."""
        return float(self.model.cam_fovy[self.cam_id])

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix at this camera's image size (:func:`surg_envs.geometry.camera.intrinsics`)."""
        return self._intrinsics().copy()

    def _intrinsics(self) -> np.ndarray:
        """:attr:`K`, computed again only when the model's fovy changed (read-only; :attr:`K` hands out copies)."""
        fovy = float(self.model.cam_fovy[self.cam_id])
        cache = self._K_cache
        if cache is None or cache[0] != fovy:
            K = cam_geom.intrinsics(fovy, self.width, self.height)
            K.flags.writeable = False
            self._K_cache = cache = (fovy, K)
        return cache[1]

    def pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """``(position (3,), rotation (3, 3))`` of the camera frame in the world (columns = camera x, y, z)."""
        return data.cam_xpos[self.cam_id].copy(), data.cam_xmat[self.cam_id].reshape(3, 3).copy()

    def project(self, data: mujoco.MjData, points, K: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(N, 2)`` of world points ``(N, 3)`` and a mask ``(N,)``: in front of the camera and inside the
        image. ``K`` defaults to :attr:`K`. Points without an image get NaN.

        The pinhole model of :func:`surg_envs.geometry.camera.project` and :func:`~surg_envs.geometry.camera.in_image`;
        a few points (the per-step case: laser spots, an LED) are projected on Python floats, which is several
        times cheaper than NumPy calls on 3-vectors (the same arithmetic, up to the rounding of the dot products)."""
        K = self._intrinsics() if K is None else np.asarray(K, dtype=float)
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2:
            pts = np.atleast_2d(pts)
        cam_pos, cam_xmat = data.cam_xpos[self.cam_id], data.cam_xmat[self.cam_id]
        if not 0 < len(pts) <= _FEW:
            uv, in_front = cam_geom.project(pts, cam_pos, cam_xmat, K)
            return uv, in_front & cam_geom.in_image(uv, self.width, self.height)
        uv, ok = self.project_rows(data, pts.tolist(), K)
        return np.array(uv), np.array(ok)

    def project_rows(self, data: mujoco.MjData, points: list, K: np.ndarray | None = None) -> tuple[list, list]:
        """:meth:`project` of a few points given as ``[x, y, z]`` lists, on Python floats: a list of ``(u, v)``
        pairs (NaN where no image) and a list of in-image flags."""
        K = self._intrinsics() if K is None else np.asarray(K, dtype=float)
        cx, cy, cz = data.cam_xpos[self.cam_id].tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = data.cam_xmat[self.cam_id].tolist()
        (k00, k01, k02), (_, k11, k12), _ = K.tolist()
        near, w, h = cam_geom.DEFAULT_NEAR, self.width, self.height
        uv, ok = [], []
        for px, py, pz in points:
            dx, dy, dz = px - cx, py - cy, pz - cz
            depth = -(dx * r02 + dy * r12 + dz * r22)  # camera frame: x right, y up, looking along -z
            if depth > near:  # False for NaN
                x = dx * r00 + dy * r10 + dz * r20
                y = -(dx * r01 + dy * r11 + dz * r21)  # image v points down
                u, v = k00 * x / depth + k01 * y / depth + k02, k11 * y / depth + k12
                uv.append((u, v))
                ok.append(0.0 <= u < w and 0.0 <= v < h)  # False for NaN; inf cannot pass either
            else:
                uv.append((math.nan, math.nan))
                ok.append(False)
        return uv, ok

    def unoccluded(self, data: mujoco.MjData, points, geomgroups: Sequence[int] | None = None,
                   bodyexclude: int = -1, tolerance: float = 1e-3) -> np.ndarray:
        """``(N,)`` bool: nothing of ``geomgroups`` (None: every geom) lies on the line of sight from the camera to
        each world point closer than ``distance - tolerance`` (m); geoms of body ``bodyexclude`` are ignored."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2:
            pts = np.atleast_2d(pts)
        return np.array(self.unoccluded_rows(data, pts.tolist(), _group_mask(geomgroups, "geomgroups"), bodyexclude,
                                             tolerance), dtype=bool)

    def unoccluded_rows(self, data: mujoco.MjData, points: list, mask: np.ndarray | None, bodyexclude: int = -1,
                        tolerance: float = 1e-3) -> list:
        """:meth:`unoccluded` of points given as ``[x, y, z]`` lists with a ready geom group ``mask`` (None: every
        geom): a list of bools."""
        origin = data.cam_xpos[self.cam_id].copy()
        cx, cy, cz = origin.tolist()
        out = []
        gid, model, bodyexclude = self._gid, self.model, int(bodyexclude)
        for px, py, pz in points:
            dx, dy, dz = px - cx, py - cy, pz - cz
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            if dist < 1e-9:
                out.append(True)
                continue
            hit = mujoco.mj_ray(model, data, origin, np.array((dx / dist, dy / dist, dz / dist)), mask, 1,
                                bodyexclude, gid)
            out.append(not (0.0 <= hit < dist - tolerance))
        return out

    # -------------------------------------------------------------- images
    def _ensure_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = headless_renderer(self.model, self.width, self.height)
            # an endoscope inside the body never sees the sky: no skybox and no horizon haze to draw
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_HAZE] = False
        return self._renderer

    def upload(self, *, textures: Sequence[int] = (), hfields: Sequence[int] = ()) -> None:
        """Send changed textures / height fields (ids) of the model to this camera's renderer (built if needed), so
        the next :meth:`image` shows them (see :func:`upload_assets`)."""
        upload_assets(self._ensure_renderer(), self.model, textures=textures, hfields=hfields)

    def image(self, data: mujoco.MjData, sitegroups: Sequence[int] | None = None) -> np.ndarray:
        """RGB image ``(height, width, 3)`` uint8 of the current state. ``sitegroups`` overrides the site groups
        drawn for this frame (e.g. markers off)."""
        renderer = self._ensure_renderer()
        opt = self._option
        sg = self._sitegroups if sitegroups is None else _group_mask(sitegroups, "sitegroups")
        if sg is not None:
            opt.sitegroup[:] = sg
        if self._geomgroups is not None:
            opt.geomgroup[:] = self._geomgroups
        renderer.update_scene(data, camera=self.cam_id, scene_option=opt)
        return renderer.render()  # a new array per call (mujoco.Renderer.render without ``out``)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def rebind(self, model: mujoco.MjModel) -> None:
        """Use another copy of the model (after unpickling the env that owns it)."""
        self.close()
        self.model = model

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_option"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._option = mujoco.MjvOption()
        self._K_cache = None
        self._gid = np.zeros(1, dtype=np.int32)
