"""Image features of the laser-pointer instrument (Krupa et al., Sec. 2.1, Eq. 6), pure NumPy.

Marker geometry (paper Sec. 2.1, Fig. 4)
----------------------------------------
The instrument frame ``F_c`` has its origin at the instrument tip and ``z_c`` along the shaft, pointing into the
patient (the direction of ``d_dot > 0``), the same ``F_c`` as the trocar env's command ``W* = (d_dot, omega_x,
omega_y, omega_z)``. Two laser pointers emit parallel beams along ``+z_c`` in the ``(z_c, y_c)`` plane, from
``(0, -b, z0)`` (beam 1, whose spot is ``p1``) and ``(0, +b, z0)`` (beam 2, spot ``p2``). An LED sits on the tip on
the ``x_c`` axis at ``(x_led, 0, z_led)``; its image is ``p3``. See :class:`MarkerGeometry` and :func:`marker_rays`.

Image features (Eq. 6)
----------------------
From the image points ``p1, p2`` (the two laser spots on the tissue) and ``p3`` (the LED), all ``(u, v)`` pixels in
the convention of :mod:`surg_envs.geometry.camera` (``u`` right, ``v`` down)::

    s = (u_c, v_c, alpha, phi)
    (u_c, v_c) = p_c = (p1 + p2) / 2                       centre between the two laser spots        [px]
    alpha      = |cross(p2 - p1, p3 - p1)| / |p2 - p1|      distance from the LED image p3 to the line p1 p2 [px]
    phi        = atan2(v2 - v1, u2 - u1)                    angle from the image x (u) axis to the vector p1 -> p2,
                                                            in (-pi, pi] rad, positive from +u towards +v (i.e.
                                                            clockwise as the image is displayed, since v is down)

The paper's experiment targets ``u* = 350 px, v* = 300 px, phi* = -20 deg, alpha* = 30 px``
(:data:`PAPER_TARGET`, with phi in radians here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FEATURE_NAMES = ("u_c", "v_c", "alpha", "phi")
FEATURE_UNITS = ("px", "px", "px", "rad")
U_C, V_C, ALPHA, PHI = range(4)

#: s* of the paper's experiment (Sec. 2.4): u* = 350 px, v* = 300 px, alpha* = 30 px, phi* = -20 deg (in rad here).
PAPER_TARGET = np.array([350.0, 300.0, 30.0, math.radians(-20.0)])


# ----------------------------------------------------------------------------------------------------------------
# marker geometry: rays for the env to cast (mj_ray) against the tissue
# ----------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MarkerGeometry:
    """Where the lasers and the LED sit in the instrument frame ``F_c`` (metres).

    ``beam_half_spacing`` b: the beams run along ``+z_c`` at ``y_c = -b`` (beam 1 -> p1) and ``y_c = +b`` (beam 2 ->
    p2), ``x_c = 0``, starting at ``z_c = beam_origin_z`` (<= 0 puts the emitters up the shaft, behind the tip).
    ``led_offset_x``, ``led_offset_z``: the LED at ``(led_offset_x, 0, led_offset_z)``, on the ``x_c`` axis when
    ``led_offset_z`` is 0 (the paper's placement).
    """

    beam_half_spacing: float = 0.004
    beam_origin_z: float = 0.0
    led_offset_x: float = 0.004
    led_offset_z: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.beam_half_spacing) and self.beam_half_spacing > 0.0):
            raise ValueError(f"beam_half_spacing must be > 0 m, got {self.beam_half_spacing!r}")
        if not (math.isfinite(self.led_offset_x) and self.led_offset_x != 0.0):
            raise ValueError(f"led_offset_x must be a nonzero distance in m, got {self.led_offset_x!r}")
        for name in ("beam_origin_z", "led_offset_z"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class MarkerRays:
    """Beam rays and LED position, in whichever frame they were computed (see :func:`marker_rays`)."""

    beam_origins: np.ndarray  # (2, 3): beam 1 (-b, -> p1), beam 2 (+b, -> p2)
    beam_directions: np.ndarray  # (2, 3) unit vectors (both = z_c)
    led_position: np.ndarray  # (3,)


def marker_rays(geometry: MarkerGeometry = MarkerGeometry(), tool_pos=None, tool_xmat=None) -> MarkerRays:
    """Laser beam rays ``(origin, direction)`` and the LED position (Sec. 2.1 geometry).

    Without ``tool_pos``/``tool_xmat`` they are in ``F_c``; with them (the world position of the ``F_c`` origin and
    its 3x3 rotation, columns = ``x_c, y_c, z_c`` in world, i.e. MuJoCo's ``xmat`` reshaped) they are in world
    coordinates, ready for ``mujoco.mj_ray(model, data, origin, direction, ...)``. The spot is at
    ``origin + t * direction`` for the returned hit distance ``t`` (directions are unit vectors).
    """
    b = geometry.beam_half_spacing
    origins = np.array([[0.0, -b, geometry.beam_origin_z], [0.0, b, geometry.beam_origin_z]])
    directions = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    led = np.array([geometry.led_offset_x, 0.0, geometry.led_offset_z])
    if tool_pos is None and tool_xmat is None:
        return MarkerRays(origins, directions, led)
    if tool_pos is None or tool_xmat is None:
        raise ValueError("tool_pos and tool_xmat must be given together")
    rot = np.asarray(tool_xmat, dtype=float).reshape(3, 3)
    pos = np.asarray(tool_pos, dtype=float).reshape(3)
    return MarkerRays(origins @ rot.T + pos, directions @ rot.T, rot @ led + pos)


def led_sight_ray(led_world, cam_pos) -> tuple[np.ndarray, np.ndarray, float]:
    """The line of sight from the camera to the LED: ``(origin = cam_pos, unit direction, distance)``.

    Cast it with ``mj_ray`` (excluding the instrument's own geoms as needed): the LED is occluded if something is hit
    closer than ``distance`` (minus a small tolerance).
    """
    origin = np.asarray(cam_pos, dtype=float).reshape(3)
    delta = np.asarray(led_world, dtype=float).reshape(3) - origin
    distance = float(np.linalg.norm(delta))
    if distance < 1e-12:
        raise ValueError("led_world coincides with cam_pos")
    return origin.copy(), delta / distance, distance


# ----------------------------------------------------------------------------------------------------------------
# Eq. 6
# ----------------------------------------------------------------------------------------------------------------
def wrap_angle(angle):
    """Wrap angles (rad) to (-pi, pi]."""
    wrapped = np.mod(np.asarray(angle, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def _wrap(angle: float) -> float:
    """:func:`wrap_angle` of one float (Python's ``%`` is NumPy's ``mod`` for floats: fmod, then the divisor's sign)."""
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if wrapped == -math.pi else wrapped


def spot_centre(p1, p2) -> np.ndarray:
    """``p_c = (p1 + p2) / 2`` (Eq. 6), the image point ``(u_c, v_c)``."""
    return 0.5 * (np.asarray(p1, dtype=float) + np.asarray(p2, dtype=float))


def spot_angle(p1, p2) -> float:
    """``phi``: angle from the image x (u) axis to the vector ``p1 -> p2``, in (-pi, pi] (Eq. 6)."""
    du, dv = np.asarray(p2, dtype=float) - np.asarray(p1, dtype=float)
    return float(math.atan2(dv, du))


def led_line_distance(p1, p2, p3) -> float:
    """``alpha``: the (unsigned) distance in px from the LED image ``p3`` to the line through ``p1, p2`` (Eq. 6)."""
    p1 = np.asarray(p1, dtype=float)
    e = np.asarray(p2, dtype=float) - p1
    w = np.asarray(p3, dtype=float) - p1
    return float(abs(e[0] * w[1] - e[1] * w[0]) / math.hypot(e[0], e[1]))


def image_features(p1, p2, p3) -> np.ndarray:
    """Eq. 6: ``s = (u_c, v_c, alpha, phi)`` from the two laser spots ``p1, p2`` and the LED ``p3`` (pixels).

    No checks: the spots must be distinct and finite (see :class:`LaserFeatureTracker` for the guarded version).
    """
    (u1, v1), (u2, v2), (u3, v3) = (np.asarray(p, dtype=float).reshape(2).tolist() for p in (p1, p2, p3))
    return np.array(_features(u1, v1, u2, v2, u3, v3))


def _features(u1: float, v1: float, u2: float, v2: float, u3: float, v3: float) -> tuple[float, float, float, float]:
    """Eq. 6 on Python floats: the arithmetic of :func:`spot_centre`, :func:`led_line_distance` and
    :func:`spot_angle` (the per-step path; NumPy calls on 2-vectors cost more than the arithmetic)."""
    du, dv = u2 - u1, v2 - v1  # p2 - p1
    alpha = abs(du * (v3 - v1) - dv * (u3 - u1)) / math.hypot(du, dv)
    return 0.5 * (u1 + u2), 0.5 * (v1 + v2), alpha, math.atan2(dv, du)


def feature_error(s_target, s) -> np.ndarray:
    """``s* - s`` with the phi component wrapped to (-pi, pi] (so servoing takes the short way round)."""
    err = np.asarray(s_target, dtype=float) - np.asarray(s, dtype=float)
    if err.ndim == 1:
        err[PHI] = _wrap(float(err[PHI]))
    else:
        err[..., PHI] = wrap_angle(err[..., PHI])
    return err


# ----------------------------------------------------------------------------------------------------------------
# measured features: noise, visibility, hold
# ----------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FeatureReading:
    """One measurement: ``s`` (4,) never NaN, ``valid`` (4,) per feature, ``points`` (3, 2) the noisy p1, p2, p3
    (zeros where not visible) and ``visible`` (3,) per marker after all checks."""

    s: np.ndarray
    valid: np.ndarray
    points: np.ndarray
    visible: np.ndarray


class LaserFeatureTracker:
    """Eq. 6 features as a sensor: pixel noise, visibility, and a hold for invalid features.

    * Pixel noise: i.i.d. Gaussian of std ``pixel_noise_std`` px on each coordinate of each marker image, drawn from
      the ``rng`` passed to :meth:`measure` (required when the std is > 0).
    * Visibility: a marker counts as visible when the passed ``visible`` flag is True (the env sets it False when the
      spot is off the tissue, occluded or behind the camera), its position is finite and, when ``width``/``height``
      are given, its noiseless position is inside the image.
    * Validity: ``u_c, v_c, phi`` need both laser spots visible and at least ``min_separation_px`` apart; ``alpha``
      needs that and the LED. An invalid feature holds its last valid value (``hold="last"``; 0 before any) or is
      set to 0 (``hold="zero"``), and is flagged in ``valid``: the output never contains NaN.
    """

    def __init__(
        self,
        pixel_noise_std: float = 0.0,
        width: int | None = None,
        height: int | None = None,
        min_separation_px: float = 1.0,
        hold: str = "last",
    ):
        if not (math.isfinite(pixel_noise_std) and pixel_noise_std >= 0.0):
            raise ValueError(f"pixel_noise_std must be >= 0 px, got {pixel_noise_std!r}")
        if (width is None) != (height is None):
            raise ValueError("width and height must be given together")
        if hold not in ("last", "zero"):
            raise ValueError(f"hold must be 'last' or 'zero', got {hold!r}")
        if not min_separation_px > 0.0:
            raise ValueError(f"min_separation_px must be > 0, got {min_separation_px!r}")
        self.pixel_noise_std = float(pixel_noise_std)
        self.width, self.height = width, height
        self.min_separation_px = float(min_separation_px)
        self.hold = hold
        self.reset()

    def reset(self) -> None:
        """Forget the held values (start of an episode)."""
        self._last = [0.0] * 4  # the held values, as floats

    def _visible(self, points: np.ndarray, visible) -> np.ndarray:
        mask = np.asarray(visible, dtype=bool).reshape(3) & np.all(np.isfinite(points), axis=1)
        if self.width is not None:
            u, v = points[:, 0], points[:, 1]  # NaN compares False (no floating-point warning)
            mask &= (u >= 0) & (u < self.width) & (v >= 0) & (v < self.height)
        return mask

    def _add_noise(self, points: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        if self.pixel_noise_std == 0.0:
            return points
        if rng is None:
            raise ValueError("rng (np.random.Generator) is required when pixel_noise_std > 0")
        return points + rng.normal(0.0, self.pixel_noise_std, size=points.shape)

    def measure(self, points, visible=(True, True, True), rng: np.random.Generator | None = None) -> FeatureReading:
        """Features from marker images ``points`` (3, 2) = (p1, p2, p3) and their ``visible`` flags (3,).

        Runs every control step, so on Python floats: the checks of :meth:`_visible`, the noise of
        :meth:`_add_noise` (the same draw) and Eq. 6 by :func:`_features`."""
        rows = np.array(points, dtype=float).reshape(3, 2).tolist()
        flags = np.asarray(visible, dtype=bool).reshape(3).tolist()
        return self.measure_rows(rows, flags, rng)

    def measure_rows(self, rows: list, flags: list, rng: np.random.Generator | None = None) -> FeatureReading:
        """:meth:`measure` of marker images already as Python lists: ``rows`` three ``(u, v)`` pairs of floats,
        ``flags`` three bools (the per-step caller's form, without the conversions)."""
        w, h = self.width, self.height
        vis = []
        for (u, v), flag in zip(rows, flags):
            ok = flag and math.isfinite(u) and math.isfinite(v)
            vis.append(ok and (w is None or (0 <= u < w and 0 <= v < h)))
        if self.pixel_noise_std != 0.0:
            if rng is None:
                raise ValueError("rng (np.random.Generator) is required when pixel_noise_std > 0")
            noise = rng.normal(0.0, self.pixel_noise_std, size=(3, 2)).tolist()
            noisy = [(u + nu, v + nv) if ok else (0.0, 0.0) for (u, v), (nu, nv), ok in zip(rows, noise, vis)]
        else:
            noisy = [(u, v) if ok else (0.0, 0.0) for (u, v), ok in zip(rows, vis)]
        s = list(self._last) if self.hold == "last" else [0.0] * 4
        valid = [False] * 4
        if vis[0] and vis[1]:
            (u1, v1), (u2, v2), (u3, v3) = noisy
            du, dv = u2 - u1, v2 - v1
            if math.sqrt(du * du + dv * dv) >= self.min_separation_px:
                u_c, v_c, alpha, phi = _features(u1, v1, u2, v2, u3, v3) if vis[2] else \
                    (0.5 * (u1 + u2), 0.5 * (v1 + v2), 0.0, math.atan2(dv, du))
                s[U_C], s[V_C], s[PHI] = u_c, v_c, phi
                valid[U_C] = valid[V_C] = valid[PHI] = True
                if vis[2]:
                    s[ALPHA] = alpha
                    valid[ALPHA] = True
        self._last = s
        s = np.array(s)
        return FeatureReading(s=s, valid=np.array(valid), points=np.array(noisy), visible=np.array(vis))
