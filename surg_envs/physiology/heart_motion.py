"""Quasi-periodic SE(3) motion of an area of interest on the heart surface (Duindam & Sastry, Sec. III-A).

The pose is the group product of Eq. 7, ``H_h^0(t) = H_d^0(phi_d(t)) H_h^d(phi_h(t))``: a respiratory component
periodic in the ventilator phase ``phi_d`` and a cardiac component periodic in the cardiac phase ``phi_h``
(Eq. 6). Each component has translation and rotation, each a Fourier series in its phase with several harmonics
(not a pure sinusoid), written so that the component is the identity at phase 0. That fixes the gauge of Sec.
III-A: ``p_h^d(0) = 0`` and ``R_d^0(0) = I``; the respiratory component also carries the patch's rest position.

Units: metres, radians; phases in [0, 1). Usable without the env.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from surg_envs.geometry import se3
from surg_envs.physiology import batch_rotations

DEG = np.pi / 180.0


@dataclass(frozen=True)
class PeriodicComponent:
    """A periodic rigid motion ``H(phi)``: exponential coordinates ``r(phi)`` and translation ``p(phi)``,
    ``x(phi) = sum_k a_k (cos(2 pi k phi) - 1) + b_k sin(2 pi k phi)`` (so ``H(0) = I``).

    ``rot_cos``, ``rot_sin``, ``pos_cos``, ``pos_sin`` have shape (harmonics, 3).
    """

    rot_cos: np.ndarray
    rot_sin: np.ndarray
    pos_cos: np.ndarray
    pos_sin: np.ndarray

    def coords(self, phi, scale=1.0) -> tuple[np.ndarray, np.ndarray]:
        """``(r, p)`` at phases ``phi`` (any shape); ``scale`` multiplies the displacement (beat amplitude)."""
        phi = np.asarray(phi, dtype=float)
        k = np.arange(1, self.rot_cos.shape[0] + 1)
        ang = 2.0 * np.pi * phi[..., None] * k
        c, s = np.cos(ang) - 1.0, np.sin(ang)
        # einsum, not matmul: the same summation for any batch size (BLAS blocks large batches differently), so a
        # batch of N poses equals N single ones bit for bit
        r = np.einsum("...k,kj->...j", c, self.rot_cos) + np.einsum("...k,kj->...j", s, self.rot_sin)
        p = np.einsum("...k,kj->...j", c, self.pos_cos) + np.einsum("...k,kj->...j", s, self.pos_sin)
        scale = np.asarray(scale, dtype=float)[..., None]
        return r * scale, p * scale

    def pose(self, phi, scale=1.0) -> tuple[np.ndarray, np.ndarray]:
        """``(quaternion, position)`` of ``H(phi)``."""
        r, p = self.coords(phi, scale)
        return se3.quat_from_rotvec(r), p

    def amplitude(self) -> tuple[float, float]:
        """Peak rotation angle (rad) and peak displacement (m) over one period (sampled)."""
        r, p = self.coords(np.linspace(0, 1, 721))
        return float(np.linalg.norm(r, axis=-1).max()), float(np.linalg.norm(p, axis=-1).max())


def respiratory_default() -> PeriodicComponent:
    """Breathing: about 5 mm caudal-cranial (x) translation with a smaller anterior (z) part, and a rotation of
    1.5 deg about y (Shechter et al., 2004: 4.9 +- 1.9 mm, 1.5 +- 0.9 deg); two harmonics give the longer
    expiratory plateau of mechanical ventilation."""
    z = np.zeros((3, 3))
    rot_cos, rot_sin = z.copy(), z.copy()
    pos_cos, pos_sin = z.copy(), z.copy()
    pos_cos[0] = [-2.2e-3, 0.0, -0.6e-3]
    pos_cos[1] = [-0.3e-3, 0.0, -0.1e-3]
    pos_sin[1] = [0.4e-3, 0.2e-3, 0.0]
    rot_cos[0] = [0.0, -0.70 * DEG, 0.0]
    rot_cos[1] = [-0.10 * DEG, -0.08 * DEG, 0.0]
    rot_sin[1] = [0.0, 0.12 * DEG, 0.05 * DEG]
    return PeriodicComponent(rot_cos, rot_sin, pos_cos, pos_sin)


def cardiac_default() -> PeriodicComponent:
    """Heartbeat: a few millimetres of mostly normal (z) and lateral motion with a fast systolic stroke and slow
    diastolic return (five harmonics), and a twist of a few degrees about the normal."""
    h = 5
    rot_cos, rot_sin = np.zeros((h, 3)), np.zeros((h, 3))
    pos_cos, pos_sin = np.zeros((h, 3)), np.zeros((h, 3))
    # sawtooth-like shape: harmonics decaying as 1/k give a sharp contraction
    for k in range(1, h + 1):
        w = 1.0 / k
        pos_sin[k - 1] = np.array([0.9e-3, -0.6e-3, 2.0e-3]) * w
        pos_cos[k - 1] = np.array([0.3e-3, 0.2e-3, -0.5e-3]) * w * (1 if k % 2 else -1)
        rot_sin[k - 1] = np.array([0.6 * DEG, 0.4 * DEG, 1.5 * DEG]) * w
        rot_cos[k - 1] = np.array([0.1 * DEG, -0.2 * DEG, 0.3 * DEG]) * w
    return PeriodicComponent(rot_cos, rot_sin, pos_cos, pos_sin)


class HeartMotionModel:
    """``H_h^0 = H_d^0(phi_d) H_h^d(phi_h)`` (Eq. 7) with ``H_d^0 = [R_d, rest + p_d]``.

    Args:
        respiratory, cardiac: the two periodic components.
        rest_position: position of the area of interest at phase (0, 0) in the world (m).
        respiration_scale: multiplies the respiratory displacement (set 0 to switch breathing off).
    """

    def __init__(self, respiratory: PeriodicComponent | None = None, cardiac: PeriodicComponent | None = None,
                 rest_position=(0.0, 0.0, 0.1), respiration_scale: float = 1.0, cardiac_scale: float = 1.0):
        self.respiratory = respiratory or respiratory_default()
        self.cardiac = cardiac or cardiac_default()
        self.rest_position = np.asarray(rest_position, dtype=float)
        self.respiration_scale = float(respiration_scale)
        self.cardiac_scale = float(cardiac_scale)

    def components(self, phi_d, phi_h, beat_scale=1.0):
        """``((q_d, p_d), (q_h, p_h))``: the respiratory pose ``H_d^0`` (rest position included) and the cardiac
        pose ``H_h^d``."""
        q_d, p_d = self.respiratory.pose(phi_d, self.respiration_scale)
        q_h, p_h = self.cardiac.pose(phi_h, self.cardiac_scale * np.asarray(beat_scale, dtype=float))
        return (q_d, p_d + self.rest_position), (q_h, p_h)

    def pose(self, phi_d, phi_h, beat_scale=1.0) -> tuple[np.ndarray, np.ndarray]:
        """``(q, p)`` of ``H_h^0``: ``q = q_d * q_h``, ``p = p_d + R_d p_h`` (Eq. 7)."""
        (q_d, p_d), (q_h, p_h) = self.components(phi_d, phi_h, beat_scale)
        return batch_rotations.compose_pose(q_d, p_d, q_h, p_h)  # se3.compose_pose, bit for bit

    def pose_one(self, phi_d: float, phi_h: float, beat_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`pose` of one pair of phases (floats), equal bit for bit to ``pose`` of a batch holding it (the same
        IEEE operations in the same order, the sines and cosines from the same NumPy functions) at a fraction of
        the cost of a batch of one: the single heart env's per-step pose."""
        comps = (self.respiratory, self.cardiac)
        lists = getattr(self, "_lists", None)
        if lists is None or lists[0] is not comps[0] or lists[1] is not comps[1]:
            lists = self._lists = (*comps, [_component_lists(c) for c in comps])
        (ld, kd), (lh, kh) = lists[2]
        tp = 2.0 * np.pi
        ang = [tp * phi_d * k for k in range(1, kd + 1)] + [tp * phi_h * k for k in range(1, kh + 1)]
        cs, sn = np.cos(ang).tolist(), np.sin(ang).tolist()
        r_d, p_d = _coords_one(ld, [c - 1.0 for c in cs[:kd]], sn[:kd], self.respiration_scale)
        r_h, p_h = _coords_one(lh, [c - 1.0 for c in cs[kd:]], sn[kd:], self.cardiac_scale * beat_scale)
        # quat_from_rotvec of both rotation vectors (its batched branch)
        thetas = [math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) for r in (r_d, r_h)]
        halves = [0.5 * th for th in thetas]
        sh, ch = np.sin(halves).tolist(), np.cos(halves).tolist()
        quats = []
        for r, th, s, c in zip((r_d, r_h), thetas, sh, ch):
            k = s / th if th > 1e-12 else 0.5 - th**2 / 48.0
            quats.append([c, k * r[0], k * r[1], k * r[2]])
        rest = self.rest_position.tolist()
        p_d = [p_d[i] + rest[i] for i in range(3)]
        (w1, x1, y1, z1), (w2, x2, y2, z2) = quats
        q = [w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
             w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2]
        # p_d + einsum("...ij,...j->...i", R(q_d), p_h): NumPy adds a contiguous 3-term contraction as
        # (a0 b0 + a2 b2) + a1 b1
        n = math.sqrt(w1 * w1 + x1 * x1 + y1 * y1 + z1 * z1)
        w, x, y, z = w1 / n, x1 / n, y1 / n, z1 / n
        rot = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
               (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
               (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
        v0, v1, v2 = p_h
        p = [p_d[i] + ((a * v0 + c * v2) + b * v1) for i, (a, b, c) in enumerate(rot)]
        return np.array(q), np.array(p)


def _component_lists(comp: PeriodicComponent) -> tuple:
    """A component's coefficient tables as lists of columns (for :meth:`HeartMotionModel.pose_one`)."""
    cols = [m.T.tolist() for m in (comp.rot_cos, comp.rot_sin, comp.pos_cos, comp.pos_sin)]
    return cols, comp.rot_cos.shape[0]


def _coords_one(cols, c, s, scale: float) -> tuple[list, list]:
    """:meth:`PeriodicComponent.coords` of one phase from ``cos - 1`` and ``sin`` of its harmonics: each einsum
    ``"...k,kj->...j"`` is a strided contraction that NumPy adds in order, from 0."""
    out = []
    for m_c, m_s in ((cols[0], cols[1]), (cols[2], cols[3])):
        v = []
        for col_c, col_s in zip(m_c, m_s):
            a = 0.0
            for ck, mk in zip(c, col_c):
                a += ck * mk
            b = 0.0
            for sk, mk in zip(s, col_s):
                b += sk * mk
            v.append((a + b) * scale)
        out.append(v)
    return out[0], out[1]
