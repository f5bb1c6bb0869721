"""C2 replay of recorded poses: cubic splines through the frames, with analytic twist and acceleration.

Differentiating a piecewise-linear interpolant of 25 Hz frames gives a velocity that jumps at every frame and an
acceleration made of spikes (hundreds of m/s^2 when the step is a few ms): dynamics that the recording does not
contain. Here every coordinate is an interpolating cubic spline, twice continuously differentiable, and the
velocity and acceleration are the spline's own derivatives, evaluated in closed form.

* Position: one cubic spline per coordinate.
* Orientation: a cubic spline of the four quaternion components, after making consecutive quaternions lie in the
  same hemisphere (``q_k . q_{k-1} >= 0``), renormalised at evaluation: ``u = q / |q|`` is C2 wherever
  ``q != 0`` (always, for frames a few degrees apart). Angular velocity and acceleration (world frame, the
  project's convention) are ``omega = 2 vec(u' u*)`` and ``alpha = 2 vec(u'' u*)`` (the ``u' u'*`` term is real for
  a unit quaternion), with ``u' = (q' - u n') / n``, ``u'' = (q'' - 2 u' n' - u n'') / n``, ``n = |q|``,
  ``n' = u . q'``, ``n'' = u' . q' + u . q''``.

Spline equations (second-derivative form): on ``[t_i, t_{i+1}]``, ``h_i = t_{i+1} - t_i``, ``a = t - t_i``,
``b = t_{i+1} - t``,
``S = M_i b^3 / (6 h) + M_{i+1} a^3 / (6 h) + (y_i / h - M_i h / 6) b + (y_{i+1} / h - M_{i+1} h / 6) a``,
and continuity of ``S'`` at the knots gives the tridiagonal system
``h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 ((y_{i+1} - y_i) / h_i - (y_i - y_{i-1}) / h_{i-1})``,
closed by the end conditions of ``end_mode``:

* ``"loop"``: periodic spline; the last frame is joined to the first over one more interval of the median frame
  spacing, so the replay has period ``duration + dt`` and is C2 everywhere, the seam included. The seam is
  only as gentle as the recording's ends agree: ``seam_gap`` reports the position (m) and angle (rad) between
  the last and first frames; trim the recording to whole cycles to keep it small.
* ``"hold"``: clamped spline with zero end velocities; before the start and after the end the pose is held with
  zero twist and acceleration. C1 at the two transitions (the acceleration steps there), C2 inside.
* ``"end"``: natural spline (``M = 0`` at the ends); evaluating outside ``[0, duration]`` raises ``ValueError``,
  so a consumer must stop (truncate the episode) at ``duration``.

Times passed to ``evaluate`` are seconds from the first frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from surg_envs.geometry.se3 import mat_to_quat, quat_conj, quat_mul, quat_to_mat

END_MODES = ("loop", "hold", "end")


def solve_tridiagonal(sub: np.ndarray, diag: np.ndarray, sup: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Thomas algorithm for ``sub[i] x[i-1] + diag[i] x[i] + sup[i] x[i+1] = rhs[i]`` (``sub[0]``, ``sup[-1]``
    unused); ``rhs`` may have extra columns. Stable for the diagonally dominant spline systems."""
    n = diag.size
    c = np.zeros(n)
    d = np.zeros_like(rhs, dtype=float)
    c[0] = sup[0] / diag[0] if n > 1 else 0.0
    d[0] = rhs[0] / diag[0]
    for i in range(1, n):
        m = diag[i] - sub[i] * c[i - 1]
        c[i] = sup[i] / m if i < n - 1 else 0.0
        d[i] = (rhs[i] - sub[i] * d[i - 1]) / m
    for i in range(n - 2, -1, -1):
        d[i] -= c[i] * d[i + 1]
    return d


def solve_cyclic_tridiagonal(sub, diag, sup, rhs) -> np.ndarray:
    """Cyclic system (``sub[0]`` couples ``x[0]`` to ``x[n-1]``, ``sup[n-1]`` couples ``x[n-1]`` to ``x[0]``) by
    Sherman-Morrison on the Thomas solver: ``A = B + u v^T``, ``x = y - z (v.y) / (1 + v.z)``."""
    n = diag.size
    alpha, beta = sup[-1], sub[0]  # A[n-1, 0] and A[0, n-1]
    gamma = -diag[0]
    b = diag.astype(float).copy()
    b[0] -= gamma
    b[-1] -= alpha * beta / gamma
    y = solve_tridiagonal(sub, b, sup, rhs)
    u = np.zeros(n)
    u[0], u[-1] = gamma, alpha
    z = solve_tridiagonal(sub, b, sup, u)
    vy = y[0] + beta / gamma * y[-1]
    vz = z[0] + beta / gamma * z[-1]
    return y - np.multiply.outer(z, vy / (1.0 + vz)).reshape(y.shape)


def spline_second_derivatives(t: np.ndarray, y: np.ndarray, bc: str) -> np.ndarray:
    """Knot second derivatives ``M`` (n, m) of the cubic spline through ``(t, y)`` with ``bc`` in
    ``{"natural", "clamped"}`` (zero end slopes), or ``"periodic"`` where ``t`` has one more knot than ``y``
    (``t[n] = t[0] + period`` and ``y[n] = y[0]`` implied)."""
    n = y.shape[0]
    if bc == "periodic":
        h = np.diff(t)  # n intervals, the last one the seam
        yn = np.concatenate([y, y[:1]])
        slope = np.diff(yn, axis=0) / h[:, None]
        h_prev = np.roll(h, 1)
        rhs = 6.0 * (slope - np.roll(slope, 1, axis=0))
        return solve_cyclic_tridiagonal(h_prev, 2.0 * (h_prev + h), h, rhs)
    h = np.diff(t)
    slope = np.diff(y, axis=0) / h[:, None]
    sub, diag, sup = np.zeros(n), np.zeros(n), np.zeros(n)
    rhs = np.zeros_like(y, dtype=float)
    sub[1:-1], diag[1:-1], sup[1:-1] = h[:-1], 2.0 * (h[:-1] + h[1:]), h[1:]
    rhs[1:-1] = 6.0 * (slope[1:] - slope[:-1])
    if bc == "natural":
        diag[0] = diag[-1] = 1.0
    elif bc == "clamped":  # S'(t_0) = S'(t_{n-1}) = 0
        diag[0], sup[0], rhs[0] = 2.0 * h[0], h[0], 6.0 * slope[0]
        sub[-1], diag[-1], rhs[-1] = h[-1], 2.0 * h[-1], -6.0 * slope[-1]
    else:
        raise ValueError(f"bc must be 'natural', 'clamped' or 'periodic', got {bc!r}")
    return solve_tridiagonal(sub, diag, sup, rhs)


def spline_evaluate(knots: np.ndarray, y: np.ndarray, m: np.ndarray, tt: np.ndarray):
    """Value, first and second derivative (each (k, m)) of the spline at ``tt`` inside ``[knots[0], knots[-1]]``
    (``y``, ``m`` have ``knots.size`` rows)."""
    i = np.clip(np.searchsorted(knots, tt, side="right") - 1, 0, knots.size - 2)
    h = (knots[i + 1] - knots[i])[:, None]
    a = (tt - knots[i])[:, None]
    b = h - a
    m0, m1, y0, y1 = m[i], m[i + 1], y[i], y[i + 1]
    val = (m0 * b**3 + m1 * a**3) / (6 * h) + (y0 / h - m0 * h / 6) * b + (y1 / h - m1 * h / 6) * a
    d1 = (-m0 * b**2 + m1 * a**2) / (2 * h) + (y1 - y0) / h - (m1 - m0) * h / 6
    d2 = (m0 * b + m1 * a) / h
    return val, d1, d2


@dataclass
class ReplayState:
    """Pose and its derivatives at the query times (world frame): ``quat`` (k, 4) ``(w, x, y, z)``, ``rot``
    (k, 3, 3), ``pos``, ``lin_vel``, ``lin_acc``, ``ang_vel``, ``ang_acc`` (k, 3)."""

    quat: np.ndarray
    rot: np.ndarray
    pos: np.ndarray
    lin_vel: np.ndarray
    lin_acc: np.ndarray
    ang_vel: np.ndarray
    ang_acc: np.ndarray


def _hemisphere_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs so that ``q_k . q_{k-1} >= 0`` along the sequence (the spline must not cross through 0)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    sign = np.ones(q.shape[0])
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    sign[1:] = np.cumprod(np.where(dots < 0, -1.0, 1.0))
    return q * sign[:, None]


def normalised_quaternion_derivatives(q, dq, ddq):
    """``(u, u', u'')`` of ``u = q / |q|`` from the spline's ``q, q', q''`` (module docstring)."""
    n = np.linalg.norm(q, axis=1, keepdims=True)
    u = q / n
    n1 = np.sum(u * dq, axis=1, keepdims=True)
    du = (dq - u * n1) / n
    n2 = np.sum(du * dq, axis=1, keepdims=True) + np.sum(u * ddq, axis=1, keepdims=True)
    ddu = (ddq - 2.0 * du * n1 - u * n2) / n
    return u, du, ddu


class SmoothReplay:
    """C2 replay of a pose recording (see the module docstring for the equations and ``end_mode``).

    Args:
        t: (N,) strictly increasing frame times (s), N >= 2 (N >= 3 for ``"loop"``).
        pos: (N, 3) positions. quat: (N, 4) quaternions ``(w, x, y, z)``, or rot: (N, 3, 3) rotation matrices.
        end_mode: ``"loop"``, ``"hold"`` or ``"end"``.
    """

    def __init__(self, t, pos, quat=None, rot=None, end_mode: str = "hold"):
        if end_mode not in END_MODES:
            raise ValueError(f"end_mode must be one of {END_MODES}, got {end_mode!r}")
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or t.size < (3 if end_mode == "loop" else 2):
            raise ValueError(f"t must be a 1-D array of at least {3 if end_mode == 'loop' else 2} frame times, "
                             f"got shape {t.shape}")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("t must be finite and strictly increasing")
        pos = np.asarray(pos, dtype=float)
        if pos.shape != (t.size, 3) or not np.all(np.isfinite(pos)):
            raise ValueError(f"pos must be finite with shape ({t.size}, 3), got {pos.shape}")
        if (quat is None) == (rot is None):
            raise ValueError("give exactly one of quat (N, 4) or rot (N, 3, 3)")
        q = mat_to_quat(np.asarray(rot, dtype=float)) if quat is None else np.asarray(quat, dtype=float)
        if q.shape != (t.size, 4) or not np.all(np.isfinite(q)) or np.any(np.linalg.norm(q, axis=1) < 1e-9):
            raise ValueError(f"orientations must be finite, non-zero, with shape ({t.size}, 4) / ({t.size}, 3, 3)")
        q = _hemisphere_continuous(q)
        self.end_mode = end_mode
        self.t0 = float(t[0])
        self.duration = float(t[-1] - t[0])
        y = np.concatenate([pos, q], axis=1)
        knots = t - t[0]
        if end_mode == "loop":
            if q[-1] @ q[0] < 0:
                raise ValueError("end_mode='loop': the orientation path does not close in quaternion space "
                                 "(the last frame is in the opposite hemisphere of the first); trim the recording")
            dt = float(np.median(np.diff(knots)))
            self.period = self.duration + dt
            knots = np.concatenate([knots, [self.period]])
            m = spline_second_derivatives(knots, y, "periodic")
            y, m = np.concatenate([y, y[:1]]), np.concatenate([m, m[:1]])
        else:
            self.period = None
            m = spline_second_derivatives(knots, y, "clamped" if end_mode == "hold" else "natural")
        self._knots, self._y, self._m = knots, y, m
        ang = 2.0 * np.degrees(np.arccos(np.clip(abs(q[-1] @ q[0]), 0.0, 1.0)))
        self.seam_gap = (float(np.linalg.norm(pos[-1] - pos[0])), float(np.radians(ang)))

    @property
    def knot_times(self) -> np.ndarray:
        """Frame times relative to the first frame (the seam knot of ``"loop"`` excluded)."""
        return self._knots[:-1] if self.end_mode == "loop" else self._knots

    def _local_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spline times for query times ``t`` and a mask of the held (outside, ``"hold"``) queries."""
        if self.end_mode == "loop":
            return np.mod(t, self.period), np.zeros(t.shape, dtype=bool)
        outside = (t < 0.0) | (t > self.duration)
        if self.end_mode == "end" and np.any(outside):
            bad = float(t[outside][0])
            raise ValueError(f"t = {bad:.6g} s is outside the recording [0, {self.duration:.6g}] s "
                             f"(end_mode='end': stop at the end of the recording)")
        return np.clip(t, 0.0, self.duration), outside

    def evaluate(self, t) -> ReplayState:
        """Pose, twist and acceleration at times ``t`` (scalar or array, seconds from the first frame)."""
        t = np.atleast_1d(np.asarray(t, dtype=float)).ravel()
        tt, held = self._local_times(t)
        val, d1, d2 = spline_evaluate(self._knots, self._y, self._m, tt)
        d1[held] = 0.0
        d2[held] = 0.0
        u, du, ddu = normalised_quaternion_derivatives(val[:, 3:], d1[:, 3:], d2[:, 3:])
        uc = quat_conj(u)
        ang_vel = 2.0 * quat_mul(du, uc)[:, 1:]
        ang_acc = 2.0 * quat_mul(ddu, uc)[:, 1:]
        return ReplayState(u, quat_to_mat(u), val[:, :3], d1[:, :3], d2[:, :3], ang_vel, ang_acc)


def linear_replay(t, pos, tq) -> np.ndarray:
    """Piecewise-linear position replay (``np.interp`` per coordinate), the baseline that ``SmoothReplay``
    replaces; differentiate it numerically to see the frame-boundary acceleration spikes."""
    t = np.asarray(t, dtype=float)
    return np.stack([np.interp(tq, t - t[0], pos[:, k]) for k in range(3)], axis=-1)
