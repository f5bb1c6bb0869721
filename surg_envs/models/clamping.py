"""The vessel-clamping scene: built from ``assets/vessel_clamping.xml`` with ``mujoco.MjSpec``, and its task physics.

:func:`build_model` compiles the scene. On top of the shared trocar-arm parts it

* replaces the instrument's tip geoms by a **clip applier**: two jaws (``jaw_1`` on the ``-y_c`` side, ``jaw_2`` on
  ``+y_c``) on slide joints along ``y_c``, each driven by a MuJoCo position actuator (``jaw_1``/``jaw_2``, the same
  control ``c`` in [0, 1]: 0 open, 1 closed; force ``kp (q_open (1 - c) - q)`` limited to ``JAW_FORCE_MAX``);
* adds the **laser emitters** ``laser_1`` at ``(0, -b, 0)`` and ``laser_2`` at ``(0, +b, 0)`` of ``F_c`` (beams along
  ``+z_c``, the geometry of :class:`surg_envs.sensors.laser_features.MarkerGeometry`) and the **LED** ``led`` at
  ``(x_led, 0, 0)``, on the ``x_c`` axis (an emissive green site of group 4);
* replaces the abdomen's ellipsoid liver by an **organ** mesh, a smooth asymmetric dome (:class:`OrganShape`), and
  lays a **vessel** on it (:class:`VesselShape`): capsules chained by two hinge joints each (bending about the
  horizontal normal and about the vertical, with stiffness and damping), the first segment fixed to the world, the
  far end held by a ``connect`` equality (a vessel tethered at both ends). The vessel is built on the surface and
  holds its shape by its joint stiffness. By default (v0) it is gravity compensated (``gravcomp``) and does **not**
  collide with the organ: jaws pushing it down bend it through the organ against its springs. With
  ``vessel_on_organ=True`` (v1) it collides with the organ and lies on it under its weight (measured: a control
  step about 1.3 times v0's, ~10 organ-vessel contacts).

Contacts (the trocar scene disables them) are on for three geom classes only, by contype/conaffinity bits: organ
(1), vessel (2), jaws (4); organ-jaws and vessel-jaws collide, and organ-vessel with ``vessel_on_organ=True``;
nothing else (arm links, trocar chain, abdominal wall, the other organs have no contacts).

:class:`ClampingPhysics` reads the task state: jaw opening, which jaw touches the vessel, the net contact force of
the instrument on the tissue and the squeeze force, from MuJoCo's contacts (``mj_contactForce``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

from surg_envs.models.trocar import _id
from surg_envs.sensors.laser_features import MarkerGeometry

XML = "vessel_clamping.xml"
TISSUE_GROUP, JAW_GROUP, MARKER_SITE_GROUP, EMITTER_SITE_GROUP = 1, 2, 4, 5
ORGAN_BIT, VESSEL_BIT, JAW_BIT = 1, 2, 4
MARKERS = MarkerGeometry(beam_half_spacing=0.007, beam_origin_z=0.0, led_offset_x=0.007, led_offset_z=0.0)
JAW_OPEN = 0.0045  # m: travel of each jaw; inner faces 2 * JAW_OPEN apart when open, touching when closed
JAW_THICKNESS = 0.0016  # m
JAW_LENGTH = 0.014  # m: the jaws reach this far beyond the tool tip O_c along z_c
JAW_WIDTH = 0.005  # m (along x_c)
JAW_KP = 1500.0  # N/m
JAW_DAMPING = 18.0  # N s/m (about critical with the joint armature)
JAW_FORCE_MAX = 3.0  # N per jaw
#: ``stiff_contacts=True`` (v1): solref/solimp of the jaws and the vessel. MuJoCo's default (0.02 s, d <= 0.95) is
#: soft in proportion to the contact's effective mass: on the light vessel the jaws' 2 N sank 1.3 mm into each side of
#: the 3 mm capsule (opening 0.4 mm). At 5 ms and d = 0.99 the sink is a few micrometres at full squeeze.
CLAMP_SOLREF = (0.005, 1.0)
CLAMP_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
SPOT_MARKERS = ("laser_spot_1", "laser_spot_2")
SPOT_RADIUS = 0.0018  # m, the markers' size in vessel_clamping.xml
EMITTERS = ("laser_1", "laser_2")


# ------------------------------------------------------------------------------------------------ the organ
@dataclass(frozen=True)
class OrganShape:
    """A liver-like dome: ``z = base_z + height sqrt(1 - u^2)`` with ``u^2 = (dx / a)^2 + (dy / b)^2``, ``a`` =
    ``semi_x[0]`` for ``dx >= 0`` and ``semi_x[1]`` for ``dx < 0`` (an asymmetric, still concave, C1 profile, so the
    organ is convex and its MuJoCo collision hull is the surface itself). ``center`` (x, y) of the apex, m."""

    center: tuple = (0.03, 0.02)
    base_z: float = 0.12
    semi_x: tuple = (0.13, 0.09)
    semi_y: float = 0.085
    height: float = 0.045
    rings: int = 12
    sectors: int = 36

    def u2(self, x, y):
        dx = np.asarray(x, dtype=float) - self.center[0]
        dy = np.asarray(y, dtype=float) - self.center[1]
        a = np.where(dx >= 0.0, self.semi_x[0], self.semi_x[1])
        return (dx / a) ** 2 + (dy / self.semi_y) ** 2

    def height_at(self, x, y):
        """Surface height (m) over ``(x, y)``; NaN outside the organ's footprint."""
        u2 = self.u2(x, y)
        return np.where(u2 <= 1.0, self.base_z + self.height * np.sqrt(np.clip(1.0 - u2, 0.0, 1.0)), np.nan)

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices (n, 3), faces (m, 3))``, outward counter-clockwise triangles: apex, rings (denser towards
        the rim), and a flat bottom."""
        verts = [[self.center[0], self.center[1], self.base_z + self.height]]
        theta = np.linspace(0.0, 2.0 * math.pi, self.sectors, endpoint=False)
        for k in range(1, self.rings + 1):
            u = math.sin(0.5 * math.pi * k / self.rings)
            for t in theta:
                a = self.semi_x[0] if math.cos(t) >= 0.0 else self.semi_x[1]
                verts.append([self.center[0] + u * a * math.cos(t), self.center[1] + u * self.semi_y * math.sin(t),
                              self.base_z + self.height * math.sqrt(max(0.0, 1.0 - u * u))])
        verts.append([self.center[0], self.center[1], self.base_z])
        n = self.sectors
        ring = lambda k, j: 1 + (k - 1) * n + (j % n)  # noqa: E731
        faces = [[0, ring(1, j), ring(1, j + 1)] for j in range(n)]
        for k in range(1, self.rings):
            for j in range(n):
                faces.append([ring(k, j), ring(k + 1, j), ring(k + 1, j + 1)])
                faces.append([ring(k, j), ring(k + 1, j + 1), ring(k, j + 1)])
        bottom = len(verts) - 1
        faces += [[bottom, ring(self.rings, j + 1), ring(self.rings, j)] for j in range(n)]
        return np.array(verts), np.array(faces)


# ----------------------------------------------------------------------------------------------- the vessel
@dataclass(frozen=True)
class VesselShape:
    """A straight (in plan) vessel of ``length`` m through ``center`` (x, y) at ``angle_deg`` from the world x axis,
    following the organ surface; ``segments`` capsules of radius ``radius``; hinge ``stiffness`` (N m/rad) and
    ``damping`` (N m s/rad). It must lie on the organ where the surface is at most ``MAX_SLOPE_DEG`` steep."""

    center: tuple = (0.0, 0.01)
    angle_deg: float = -40.0
    length: float = 0.08
    radius: float = 0.0015
    segments: int = 8
    stiffness: float = 0.002
    damping: float = 2e-5

    MAX_SLOPE_DEG = 40.0

    def centreline(self, organ: OrganShape) -> np.ndarray:
        """Points ``(segments + 1, 3)`` of the axis on the surface (height + radius). ``ValueError`` if any part of the
        vessel is off the organ or on a slope steeper than ``MAX_SLOPE_DEG``."""
        t = np.linspace(-0.5, 0.5, 4 * self.segments + 1) * self.length
        ang = math.radians(self.angle_deg)
        xs = self.center[0] + t * math.cos(ang)
        ys = self.center[1] + t * math.sin(ang)
        z = organ.height_at(xs, ys)
        dz = np.gradient(z, t)
        slope = np.degrees(np.arctan(np.abs(dz)))
        if not np.all(np.isfinite(z)) or np.nanmax(slope) > self.MAX_SLOPE_DEG:
            raise ValueError(
                f"vessel (center={tuple(self.center)}, angle_deg={self.angle_deg:g}, length={self.length:g}) must lie "
                f"on the organ (apex {organ.center}, footprint x in [{organ.center[0] - organ.semi_x[1]:.3f}, "
                f"{organ.center[0] + organ.semi_x[0]:.3f}], y in [{organ.center[1] - organ.semi_y:.3f}, "
                f"{organ.center[1] + organ.semi_y:.3f}] m) where its slope is <= {self.MAX_SLOPE_DEG:g} deg")
        pts = np.stack([xs, ys, z + self.radius], axis=1)
        return pts[::4]


def open_jaw_tip_corners(tip_pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """World positions ``(8, 3)`` of the far (``z_c = JAW_LENGTH``) corners of both open jaws for the tool tip
    ``O_c`` at ``tip_pos`` with ``F_c`` rotation ``rot``: the points of the clip applier nearest the tissue."""
    x = 0.5 * JAW_WIDTH
    corners = np.array([[sx * x, sy * y, JAW_LENGTH] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)
                        for y in (JAW_OPEN, JAW_OPEN + JAW_THICKNESS)])
    return np.asarray(tip_pos) + corners @ np.asarray(rot).T


def _asset_path(name: str):
    return resources.files("surg_envs.models") / "assets" / name


def build_spec(organ: OrganShape = OrganShape(), vessel: VesselShape = VesselShape(),
               vessel_on_organ: bool = False, stiff_contacts: bool = False) -> mujoco.MjSpec:
    """The scene's ``MjSpec``: the XML plus the clip applier, markers, organ and vessel (see the module doc).

    ``vessel_on_organ=True`` (``VesselClamping-v1``) makes the vessel collide with the organ (contact bits
    organ-vessel on) and turns its gravity compensation off: it
    lies on the surface under its weight and is pressed against it by the jaws instead of bending through it.
    ``stiff_contacts=True`` (v1) gives the jaws and the vessel ``CLAMP_SOLREF`` / ``CLAMP_SOLIMP``, so that a closed
    clamp holds the vessel's diameter between its jaws instead of sinking into it."""
    with resources.as_file(_asset_path(XML)) as path:
        spec = mujoco.MjSpec.from_file(str(path))
    G = mujoco.mjtGeom
    # -- the clip applier replaces the generic tip geoms
    for name in ("jaw_a", "jaw_b"):
        spec.delete(spec.geom(name))
    tip = spec.body("tool_tip")
    steel = "steel"
    for k, side in ((1, -1.0), (2, 1.0)):
        jaw = tip.add_body(name=f"jaw_{k}")
        jaw.add_joint(name=f"jaw_{k}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, side, 0.0], range=[0.0, JAW_OPEN],
                      ref=JAW_OPEN, damping=JAW_DAMPING, armature=0.05)
        jaw.add_geom(name=f"jaw_{k}", type=G.mjGEOM_BOX, material=steel, group=JAW_GROUP, mass=0.003,
                     size=[0.5 * JAW_WIDTH, 0.5 * JAW_THICKNESS, 0.5 * JAW_LENGTH],
                     pos=[0.0, side * (JAW_OPEN + 0.5 * JAW_THICKNESS), 0.5 * JAW_LENGTH],
                     contype=JAW_BIT, conaffinity=ORGAN_BIT | VESSEL_BIT, condim=3, friction=[0.8, 0.005, 0.0001])
        if stiff_contacts:
            _stiffen(spec.geom(f"jaw_{k}"))
        act = spec.add_actuator(name=f"jaw_{k}", target=f"jaw_{k}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm[0] = -JAW_KP * JAW_OPEN
        act.biasprm[0], act.biasprm[1] = JAW_KP * JAW_OPEN, -JAW_KP
        act.ctrlrange = [0.0, 1.0]
        act.forcerange = [-JAW_FORCE_MAX, JAW_FORCE_MAX]
    b = MARKERS.beam_half_spacing
    for name, y in zip(EMITTERS, (-b, b)):
        tip.add_site(name=name, pos=[0.0, y, MARKERS.beam_origin_z], size=[0.0008, 0, 0], group=EMITTER_SITE_GROUP)
    tip.add_site(name="led", pos=[MARKERS.led_offset_x, 0.0, MARKERS.led_offset_z], size=[0.0012, 0, 0],
                 material="led", group=MARKER_SITE_GROUP)
    # -- organ and vessel
    spec.delete(spec.geom("liver"))
    for name in ("abdomen_floor", "bowel"):
        spec.geom(name).group = TISSUE_GROUP  # the beams may land on them too
    verts, faces = organ.mesh()
    spec.add_mesh(name="organ", uservert=verts.ravel().tolist(), userface=faces.ravel().tolist())
    organ_aff, vessel_aff = (JAW_BIT | VESSEL_BIT, JAW_BIT | ORGAN_BIT) if vessel_on_organ else (JAW_BIT, JAW_BIT)
    spec.worldbody.add_geom(name="organ", type=G.mjGEOM_MESH, meshname="organ", material="organ", group=TISSUE_GROUP,
                            contype=ORGAN_BIT, conaffinity=organ_aff, condim=3)
    pts = vessel.centreline(organ)
    parent, origin = spec.worldbody, np.zeros(3)
    horizontal = np.array([-math.sin(math.radians(vessel.angle_deg)), math.cos(math.radians(vessel.angle_deg)), 0.0])
    for i in range(vessel.segments):
        body = parent.add_body(name=f"vessel_{i}", pos=(pts[i] - origin).tolist(),
                               gravcomp=0.0 if vessel_on_organ else 1.0)
        if i > 0:
            for axis_name, axis in (("bend", horizontal), ("swing", np.array([0.0, 0.0, 1.0]))):
                body.add_joint(name=f"vessel_{i}_{axis_name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis.tolist(),
                               stiffness=vessel.stiffness, damping=vessel.damping, armature=1e-6)
        body.add_geom(name=f"vessel_{i}", type=G.mjGEOM_CAPSULE, size=[vessel.radius, 0, 0],
                      fromto=[0.0, 0.0, 0.0, *(pts[i + 1] - pts[i]).tolist()], material="vessel",
                      group=TISSUE_GROUP, density=1050.0, contype=VESSEL_BIT, conaffinity=vessel_aff,
                      condim=3, friction=[0.5, 0.005, 0.0001])
        if stiff_contacts:
            _stiffen(spec.geom(f"vessel_{i}"))
        parent, origin = body, pts[i]
    end = spec.add_equality(name="vessel_tether", type=mujoco.mjtEq.mjEQ_CONNECT, name1=f"vessel_{vessel.segments - 1}",
                            name2="world", objtype=mujoco.mjtObj.mjOBJ_BODY)
    end.data[:3] = (pts[-1] - pts[-2]).tolist()
    return spec


def _stiffen(geom) -> None:
    geom.solref = list(CLAMP_SOLREF)
    geom.solimp = list(CLAMP_SOLIMP)


def build_model(organ: OrganShape = OrganShape(), vessel: VesselShape = VesselShape(),
                vessel_on_organ: bool = False, stiff_contacts: bool = False) -> mujoco.MjModel:
    """Compile the scene (see the module doc and :func:`build_spec`)."""
    return build_spec(organ, vessel, vessel_on_organ, stiff_contacts).compile()


class ClampingPhysics:
    """Typed, by-name access to the clip applier and the tissue. Cheap to rebuild after unpickling."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        J = mujoco.mjtObj
        jaw_j = [_id(model, J.mjOBJ_JOINT, f"jaw_{k}") for k in (1, 2)]
        self.jaw_qadr = np.array([model.jnt_qposadr[j] for j in jaw_j])
        self.jaw_act = np.array([_id(model, J.mjOBJ_ACTUATOR, f"jaw_{k}") for k in (1, 2)])
        self.jaw_geoms = np.array([_id(model, J.mjOBJ_GEOM, f"jaw_{k}") for k in (1, 2)])
        self.organ_geom = _id(model, J.mjOBJ_GEOM, "organ")
        names = [mujoco.mj_id2name(model, J.mjOBJ_GEOM, g) or "" for g in range(model.ngeom)]
        self.vessel_geoms = np.array([g for g, n in enumerate(names) if n.startswith("vessel_")])
        self.vessel_bodies = np.array([int(model.geom_bodyid[g]) for g in self.vessel_geoms])
        self.is_vessel = np.zeros(model.ngeom, dtype=bool)
        self.is_vessel[self.vessel_geoms] = True
        self.is_tissue = self.is_vessel.copy()
        self.is_tissue[self.organ_geom] = True
        self.jaw_index = np.full(model.ngeom, -1)
        self.jaw_index[self.jaw_geoms] = (0, 1)
        # per-step lookups on Python lists and ints (NumPy scalar indexing costs more than the work)
        self._jaw_qadr = tuple(self.jaw_qadr.tolist())
        self._jaw_index = self.jaw_index.tolist()
        self._is_tissue = self.is_tissue.tolist()
        self._is_vessel = self.is_vessel.tolist()
        self.led_sid = _id(model, J.mjOBJ_SITE, "led")
        self.tip_bid = _id(model, J.mjOBJ_BODY, "tool_tip")
        self._f6 = np.zeros(6)

    def set_jaw_command(self, closure: float) -> None:
        """``closure`` in [0, 1]: 0 open, 1 closed (both jaws)."""
        self.data.ctrl[self.jaw_act] = closure

    def jaw_opening(self) -> float:
        """Distance between the jaws' inner faces (m)."""
        i, j = self._jaw_qadr
        qpos = self.data.qpos
        return qpos.item(i) + qpos.item(j)  # what NumPy's sum of the two adds

    def vessel_axis(self) -> np.ndarray:
        """The vessel's axis now: ``(segments + 1, 3)`` world points (segment starts and the far end)."""
        d, m = self.data, self.model
        centres = d.geom_xpos[self.vessel_geoms]
        # a fromto capsule's z axis points from its "to" end to its "from" end
        half = np.array([d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g, 1] for g in self.vessel_geoms])
        return np.vstack([centres + half, centres[-1:] - half[-1:]])

    def contacts(self) -> dict:
        """From MuJoCo's contacts: ``jaw_on_vessel`` (2,) bool, ``squeeze_N`` (2,) normal force of each jaw on the
        vessel, ``tissue_force`` (3,) the net force of the instrument on the tissue (world frame, N) and
        ``tissue_force_N`` its magnitude."""
        d = self.data
        on = np.zeros(2, dtype=bool)
        squeeze = np.zeros(2)
        net = np.zeros(3)
        if d.ncon:
            contact = d.contact  # the contact arrays, read once (not one struct per contact)
            jaw_index, is_tissue, is_vessel, frames = self._jaw_index, self._is_tissue, self._is_vessel, None
            for i, (g1, g2) in enumerate(zip(contact.geom1.tolist(), contact.geom2.tolist())):
                j1, j2 = jaw_index[g1], jaw_index[g2]
                if j1 < 0 and j2 < 0:
                    continue
                jaw, other = (j1, g2) if j1 >= 0 else (j2, g1)
                if not is_tissue[other]:
                    continue
                mujoco.mj_contactForce(self.model, d, i, self._f6)
                if frames is None:
                    frames = contact.frame
                f_world = frames[i].reshape(3, 3).T @ self._f6[:3]  # force of geom1 on geom2, world frame
                net += f_world if j1 >= 0 else -f_world  # force of the jaw on the tissue
                if is_vessel[other]:
                    on[jaw] = True
                    squeeze[jaw] += self._f6[0]
        return {"jaw_on_vessel": on, "squeeze_N": squeeze, "tissue_force": net,
                "tissue_force_N": math.sqrt(net.dot(net))}  # np.linalg.norm's own arithmetic, without its checks
