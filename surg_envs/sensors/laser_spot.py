"""Rays cast by an instrument (laser pointers, an irrigation jet...) onto the simulated tissue, and their images.

:class:`LaserSpots` holds a list of emitter sites of the model; each emits along its site's **+z axis**. Every
:meth:`LaserSpots.update` casts one ``mujoco.mj_ray`` per emitter against the geoms of the given groups (the tissue),
so the spots move and spread with the surface and the tool pose. Optionally it moves a marker to each spot (a site on
a mocap body, drawn as a small emissive dot in the camera image) and projects the spots into a
:class:`~surg_envs.sensors.camera.Camera`: pixels, in-image flags and occlusion (a second ray from the camera to the
spot, against the occluder groups). A spot is **visible** when its beam hit the tissue within ``max_range``, it lies
in front of the camera and inside the image, and nothing hides it.

Nothing here is task-specific: names of sites, markers and geom groups are arguments.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from surg_envs.sensors.camera import Camera, _group_mask

PARK = np.array([0.0, 0.0, -10.0])  # where a marker waits when its beam hits nothing (out of every view)


@dataclass(frozen=True)
class SpotReading:
    """One update. ``points`` (n, 3) world spots (origin + distance * direction; the emitter origin where nothing
    was hit), ``hit`` (n,), ``distance`` (n,) m (-1 where nothing was hit), ``geom`` (n,) geom ids (-1), and with a
    camera: ``uv`` (n, 2) px (NaN where no image), ``in_image`` (n,), ``occluded`` (n,), ``visible`` (n,)."""

    points: np.ndarray
    hit: np.ndarray
    distance: np.ndarray
    geom: np.ndarray
    uv: np.ndarray
    in_image: np.ndarray
    occluded: np.ndarray
    visible: np.ndarray


def _site_id(model, name: str, what: str) -> int:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    if i < 0:
        raise ValueError(f"{what} {name!r} is not a site of the model")
    return i


class LaserSpots:
    """Ray casts from emitter sites onto the geoms of ``ray_groups``.

    Args:
        model: the compiled model.
        emitters: names of the emitter sites (each beam runs along its site's +z axis).
        ray_groups: geom groups the beams can hit (the tissue).
        markers: names of marker sites (one per emitter, or None for no markers); each must be the only site of a
            mocap body, at its origin.
        max_range: beams longer than this (m) hit nothing.
        camera: a :class:`Camera` to project the spots into (None: no image quantities).
        occluder_groups: geom groups that can hide a spot from the camera (None: every geom).
        occlusion_tolerance: m; a hit closer to the camera than ``distance - tolerance`` occludes.
    """

    def __init__(self, model: mujoco.MjModel, emitters: Sequence[str], ray_groups: Sequence[int],
                 markers: Sequence[str] | None = None, max_range: float = 1.0, camera: Camera | None = None,
                 occluder_groups: Sequence[int] | None = None, occlusion_tolerance: float = 1e-3):
        if not emitters:
            raise ValueError("emitters must name at least one site")
        self.model = model
        self.emitter_ids = np.array([_site_id(model, n, "emitter") for n in emitters])
        self.n = len(self.emitter_ids)
        self.ray_mask = _group_mask(ray_groups, "ray_groups")
        if not np.isfinite(max_range) or max_range <= 0.0:
            raise ValueError(f"max_range must be > 0 m, got {max_range!r}")
        self.max_range = float(max_range)
        self.camera = camera
        self.occluder_groups = None if occluder_groups is None else tuple(occluder_groups)
        self._occluder_mask = _group_mask(self.occluder_groups, "occluder_groups")
        self.occlusion_tolerance = float(occlusion_tolerance)
        self.marker_sids = self.marker_mocap = None
        if markers is not None:
            if len(markers) != self.n:
                raise ValueError(f"markers must name one site per emitter ({self.n}), got {len(markers)}")
            sids = [_site_id(model, n, "marker") for n in markers]
            mocap = [int(model.body_mocapid[model.site_bodyid[s]]) for s in sids]
            if min(mocap) < 0:
                raise ValueError(f"marker sites {list(markers)} must sit on mocap bodies")
            self.marker_sids, self.marker_mocap = np.array(sids), np.array(mocap)
        self._gid = np.zeros(1, dtype=np.int32)

    def cast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(points, hit, distance, geom)`` of the beams from the current site poses (no markers, no camera)."""
        points, hit, dist, geom = self._cast(data)
        return np.array(points), np.array(hit), np.array(dist), np.array(geom, dtype=int)

    def _cast(self, data: mujoco.MjData) -> tuple[list, list, list, list]:
        """:meth:`cast` as lists (the per-step path: a beam or two do not pay for NumPy calls)."""
        ids = self.emitter_ids
        origins = data.site_xpos[ids]  # (n, 3) copies (fancy indexing)
        directions = data.site_xmat[ids][:, 2::3].copy()  # each site's +z axis (third column of its xmat)
        model, mask, gid, max_range = self.model, self.ray_mask, self._gid, self.max_range
        points, hit, dist, geom = origins.tolist(), [False] * self.n, [-1.0] * self.n, [-1] * self.n
        for k in range(self.n):
            d = mujoco.mj_ray(model, data, origins[k], directions[k], mask, 1, -1, gid)
            if 0.0 <= d <= max_range:
                (x, y, z), (dx, dy, dz) = points[k], directions[k].tolist()
                points[k] = [x + d * dx, y + d * dy, z + d * dz]
                hit[k], dist[k], geom[k] = True, d, int(gid[0])
        return points, hit, dist, geom

    def update(self, data: mujoco.MjData) -> SpotReading:
        """Cast every beam, move the markers to the spots (parked out of view where nothing was hit) and, with a
        camera, project them and test their line of sight."""
        point_list, hit, dist, geom = self._cast(data)
        if self.marker_sids is not None:
            park = PARK.tolist()
            pos = np.array([p if h else park for p, h in zip(point_list, hit)])
            data.mocap_pos[self.marker_mocap] = pos
            # the markers are drawn from site_xpos: update it now rather than at the next mj_kinematics
            data.site_xpos[self.marker_sids] = pos
        occluded = [False] * self.n
        if self.camera is not None:
            uv, in_image = self.camera.project_rows(data, point_list)
            uv = np.array(uv)
            in_image = [f and h for f, h in zip(in_image, hit)]
            check = [k for k in range(self.n) if in_image[k]]
            if check:
                clear = self.camera.unoccluded_rows(data, [point_list[k] for k in check], self._occluder_mask,
                                                    tolerance=self.occlusion_tolerance)
                for k, c in zip(check, clear):
                    occluded[k] = not c
        else:
            uv = np.full((self.n, 2), np.nan)
            in_image = [False] * self.n
        visible = [f and not o for f, o in zip(in_image, occluded)]
        return SpotReading(np.array(point_list), np.array(hit), np.array(dist), np.array(geom, dtype=int), uv,
                           np.array(in_image), np.array(occluded), np.array(visible))
