"""Physics of the CleaningSuction scene (``assets/cleaning_suction.xml``), separated from task logic.

* :func:`build_model`: the scene with the irrigation/suction cannula (``cleaning_suction_cannula.xml``) attached to the
  instrument's ``tool_tip`` body in place of the grasper jaws, and the abdomen's ellipsoid liver removed (the organ
  height field replaces it), by ``mujoco.MjSpec``.
* :class:`OrganPose` / :func:`organ_heights`: the organ surface, a liver-like dome with a shallow pocket on a tilted
  base, sampled on the liquid grid; the same elevations are written into the MuJoCo height field, so the surface that
  the rays hit, the tip touches and the camera sees is the surface the liquid flows on.
* :class:`SuctionPhysics`: ids and views by name, the organ elevations, ray casts against the organ only
  (``mj_ray`` with the organ's geom group), and the cannula-organ contact force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

from surg_envs.models.trocar import _id

SCENE_XML = "cleaning_suction.xml"
CANNULA_XML = "cleaning_suction_cannula.xml"
ORGAN_GROUP = 2  # geom group of the organ: the only group the rays see (no other geom is in it)
GRID = 48  # hfield vertices per side (= liquid cells per side at the default grid)
PATCH_HALF = 0.05875  # m: hfield half size (vertex span), = (GRID - 1) * CELL / 2
CELL = 2 * PATCH_HALF / (GRID - 1)  # 2.5 mm
HFIELD_BASE_Z = 0.11  # m: the organ geom's z (elevation 0)
HFIELD_RANGE = 0.04  # m: elevation 1
REMOVED_GEOMS = ("liver", "jaw_a", "jaw_b")


def _asset_path(name: str):
    return resources.files("surg_envs.models") / "assets" / name


def build_model(physics_dt: float) -> mujoco.MjModel:
    """Compile the scene: ``cleaning_suction.xml`` without the ellipsoid liver and the grasper jaws, with the cannula
    body attached to ``tool_tip`` (its names prefixed ``cannula_``: body ``cannula_tip``, geom ``cannula_nozzle``...)."""
    return build_spec(physics_dt).compile()


def build_spec(physics_dt: float) -> mujoco.MjSpec:
    """The uncompiled ``MjSpec`` of :func:`build_model` (a caller may add sensors before compiling)."""
    with resources.as_file(_asset_path(SCENE_XML)) as scene, resources.as_file(_asset_path(CANNULA_XML)) as part:
        spec = mujoco.MjSpec.from_file(str(scene))
        tool = mujoco.MjSpec.from_file(str(part))
    for name in REMOVED_GEOMS:
        spec.delete(spec.geom(name))
    frame = spec.body("tool_tip").add_frame()
    frame.attach_body(tool.body("tip"), "cannula_", "")
    spec.option.timestep = physics_dt
    return spec


@dataclass(frozen=True)
class OrganPose:
    """Where the organ lies under the camera (one per episode).

    ``tilt_x``, ``tilt_y`` (rad): slope of the base plane along world x and y (``z`` grows by ``tan(tilt) * x``).
    ``dome`` (m): centre of the liver-like dome (height :data:`DOME_HEIGHT`, width :data:`DOME_WIDTH`) relative to the
    patch centre. ``pocket`` (m): centre of a shallow pocket (depth :data:`POCKET_DEPTH`, width
    :data:`POCKET_WIDTH`) where liquid may pool.
    """

    tilt_x: float = 0.0
    tilt_y: float = 0.0
    dome: tuple[float, float] = (0.01, 0.015)
    pocket: tuple[float, float] = (-0.02, -0.015)


BASE_Z = 0.125  # m: organ base plane at the patch centre
DOME_HEIGHT, DOME_WIDTH = 0.015, 0.04  # m
POCKET_DEPTH, POCKET_WIDTH = 0.006, 0.012  # m
#: documented per-episode ranges of the organ pose (rad, m)
TILT_RANGE = (-math.radians(6.0), math.radians(6.0))
DOME_RANGE = (-0.02, 0.02)
POCKET_RANGE = (-0.03, 0.03)


def random_organ_pose(rng: np.random.Generator) -> OrganPose:
    """An organ pose drawn uniformly from :data:`TILT_RANGE`, :data:`DOME_RANGE` and :data:`POCKET_RANGE`."""
    tx, ty = rng.uniform(*TILT_RANGE, size=2)
    return OrganPose(float(tx), float(ty), tuple(float(v) for v in rng.uniform(*DOME_RANGE, size=2)),
                     tuple(float(v) for v in rng.uniform(*POCKET_RANGE, size=2)))


def organ_heights(pose: OrganPose, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Surface height (m, world z) at patch-local points ``(X, Y)`` (m from the patch centre)::

        z = BASE_Z + tan(tilt_x) X + tan(tilt_y) Y + DOME_HEIGHT g(X - dome, DOME_WIDTH)
            - POCKET_DEPTH g(X - pocket, POCKET_WIDTH),          g(d, w) = exp(-|d|^2 / (2 w^2))
    """
    def bump(c, w):
        return np.exp(-((X - c[0]) ** 2 + (Y - c[1]) ** 2) / (2.0 * w * w))

    return (BASE_Z + math.tan(pose.tilt_x) * X + math.tan(pose.tilt_y) * Y + DOME_HEIGHT * bump(pose.dome, DOME_WIDTH)
            - POCKET_DEPTH * bump(pose.pocket, POCKET_WIDTH))


class SuctionPhysics:
    """Typed access to the organ and the cannula nozzle of the CleaningSuction model."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        J = mujoco.mjtObj
        self.organ_gid = _id(model, J.mjOBJ_GEOM, "organ")
        self.hfield_id = _id(model, J.mjOBJ_HFIELD, "organ")
        self.texture_id = _id(model, J.mjOBJ_TEXTURE, "organ_surface")
        self.nozzle_gid = _id(model, J.mjOBJ_GEOM, "cannula_nozzle")
        n = model.hfield_nrow[self.hfield_id]
        if n != GRID or model.hfield_ncol[self.hfield_id] != GRID:
            raise ValueError(f"the organ hfield must be {GRID} x {GRID}")
        adr = model.hfield_adr[self.hfield_id]
        self._elev = model.hfield_data[adr: adr + GRID * GRID].reshape(GRID, GRID)
        self.centre = model.geom_pos[self.organ_gid][:2].copy()
        self._geomgroup = np.zeros(6, dtype=np.uint8)
        self._geomgroup[ORGAN_GROUP] = 1
        self._geomid = np.zeros(1, dtype=np.int32)
        self._force = np.zeros(6)

    # ------------------------------------------------------------------ organ
    def vertex_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)`` of the hfield vertices relative to the patch centre (m); row ``i`` along +y, column ``j``
        along +x (MuJoCo's hfield layout: row 0 at ``-y``)."""
        v = np.linspace(-PATCH_HALF, PATCH_HALF, GRID)
        return np.meshgrid(v, v)

    def set_organ(self, heights: np.ndarray) -> None:
        """Write the world heights (m, ``(GRID, GRID)``, rows along +y) into the hfield (elevation in [0, 1])."""
        e = (np.asarray(heights, dtype=float) - HFIELD_BASE_Z) / HFIELD_RANGE
        if e.min() < 0.0 or e.max() > 1.0:
            raise ValueError(f"organ heights must lie in [{HFIELD_BASE_Z}, {HFIELD_BASE_Z + HFIELD_RANGE}] m, "
                             f"got [{float(heights.min()):.4f}, {float(heights.max()):.4f}]")
        self._elev[...] = e

    def set_texture(self, rgb: np.ndarray) -> None:
        """Write an ``(GRID, GRID, 3)`` uint8 image (rows along +y) into the organ texture (rows along -y)."""
        m = self.model
        adr, w, h = m.tex_adr[self.texture_id], m.tex_width[self.texture_id], m.tex_height[self.texture_id]
        m.tex_data[adr: adr + w * h * 3] = np.ascontiguousarray(rgb[::-1]).ravel()

    # ------------------------------------------------------------------ rays
    def cast(self, origin: np.ndarray, direction: np.ndarray) -> float:
        """Distance along the unit ``direction`` from ``origin`` to the organ surface, or -1 if it misses."""
        return mujoco.mj_ray(self.model, self.data, origin, direction, self._geomgroup, 1, -1, self._geomid)

    # ------------------------------------------------------------------ contacts
    def tissue_force(self) -> float:
        """Magnitude (N) of the summed contact force between the cannula nozzle and the organ (MuJoCo contacts)."""
        d, total = self.data, np.zeros(3)
        for i in range(d.ncon):
            c = d.contact[i]
            if {int(c.geom1), int(c.geom2)} == {self.nozzle_gid, self.organ_gid}:
                mujoco.mj_contactForce(self.model, d, i, self._force)
                total += c.frame.reshape(3, 3).T @ self._force[:3]
        return float(np.linalg.norm(total))
