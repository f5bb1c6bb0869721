"""Trocar (remote-centre-of-motion) kinematics as pure functions.

Notation follows Krupa et al., "Towards semi-autonomy in laparoscopic surgery through vision and force feedback
control", Section 1.1:

* ``F_c`` is the tool-tip frame; its ``z_c`` axis is the penetration axis, pointing from the trocar point into the
  patient towards the tip.
* ``P`` is the point of the tool that instantaneously coincides with the trocar (incision) point.
* ``d`` is the distance from ``P`` to the origin ``O_c`` of ``F_c`` (the penetration depth), so that
  ``O_c - P = d z_c``.
* ``W_dot = (d_dot, omega_x, omega_y, omega_z)`` is the 4-DOF operational velocity of Eq. 1.
* A twist is the 6-vector ``(v, omega)``: linear velocity of a reference point, then angular velocity, both expressed
  in ``F_c``.

All functions take and return NumPy arrays and never modify their inputs.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "selection_matrix_A",
    "transport_matrix_M",
    "trocar_twist_from_command",
    "tip_twist_from_trocar_twist",
    "trocar_twist_from_tip_twist",
    "tip_twist_from_command",
    "command_from_tip_twist",
    "lateral_velocity_at_trocar",
]

_A = np.vstack([np.zeros((2, 4)), np.eye(4)])
_A.setflags(write=False)


def selection_matrix_A() -> np.ndarray:
    """Return the 6x4 matrix ``A`` of Eq. 2, ``r_dot_p = A W_dot``.

    ``A = [[0_{2x4}], [I_{4x4}]]``: the twist at the trocar point has no lateral (x_c, y_c) linear velocity, its
    z_c linear velocity is ``d_dot`` and its angular velocity is ``(omega_x, omega_y, omega_z)``.
    """
    return _A.copy()


def transport_matrix_M(d: float) -> np.ndarray:
    """Return the 6x6 matrix ``M(d)`` of Eq. 3, ``r_dot_c = M(d) r_dot_p``.

    It moves the reference point of a twist expressed in ``F_c`` from ``P`` to ``O_c = P + d z_c``:
    ``v(O_c) = v(P) + omega x (d z_c)``, i.e. ``v_x += d omega_y`` and ``v_y -= d omega_x``.
    ``M(d)^{-1} = M(-d)``.
    """
    d = float(d)
    m = np.eye(6)
    m[0, 4] = d
    m[1, 3] = -d
    return m


def trocar_twist_from_command(w_dot: np.ndarray) -> np.ndarray:
    """Eq. 2: the twist at the trocar point ``r_dot_p = A W_dot`` for a 4-DOF command ``W_dot``."""
    w_dot = np.asarray(w_dot, dtype=float)
    if w_dot.shape != (4,):
        raise ValueError(f"w_dot must have shape (4,), got {w_dot.shape}")
    return np.concatenate([[0.0, 0.0], w_dot])


def tip_twist_from_trocar_twist(r_dot_p: np.ndarray, d: float, out: np.ndarray | None = None) -> np.ndarray:
    """Eq. 3: ``r_dot_c = M(d) r_dot_p`` (reference point moved from ``P`` to the tip ``O_c``).

    With ``out`` (a float 6-vector, which may be ``r_dot_p`` itself) the result is written there without
    allocating or checking: the form for a controller's hot path."""
    if out is None:
        r = np.array(r_dot_p, dtype=float)
        if r.shape != (6,):
            raise ValueError(f"r_dot_p must have shape (6,), got {r.shape}")
    else:
        r = out
        if out is not r_dot_p:
            r[:] = r_dot_p
    r[0] += d * r[4]
    r[1] -= d * r[3]
    return r


def trocar_twist_from_tip_twist(r_dot_c: np.ndarray, d: float) -> np.ndarray:
    """Inverse of Eq. 3: ``r_dot_p = M(d)^{-1} r_dot_c = M(-d) r_dot_c``."""
    return tip_twist_from_trocar_twist(r_dot_c, -d)


def tip_twist_from_command(w_dot: np.ndarray, d: float) -> np.ndarray:
    """``M(d) A W_dot`` of Eq. 4 (before the inverse Jacobian): the tip twist that executes ``W_dot`` with the
    shaft pivoting about a trocar point at depth ``d``."""
    return tip_twist_from_trocar_twist(trocar_twist_from_command(w_dot), d)


def lateral_velocity_at_trocar(r_dot_c: np.ndarray, d: float) -> np.ndarray:
    """The (x_c, y_c) linear velocity at the point at depth ``d`` behind the tip, for a tip twist ``r_dot_c``.

    Zero exactly when the twist respects a trocar located at depth ``d`` (Eq. 2's constraint).
    """
    return trocar_twist_from_tip_twist(r_dot_c, d)[:2]


def command_from_tip_twist(r_dot_c: np.ndarray) -> np.ndarray:
    """Project a tip twist onto the 4-DOF parametrisation of Eq. 1: ``(v_z, omega_x, omega_y, omega_z)``.

    The z_c linear velocity and the angular velocity do not depend on the reference point, so this is the same at
    ``P`` and at ``O_c``; it is the left inverse of :func:`tip_twist_from_command` for any ``d``.
    """
    r = np.asarray(r_dot_c, dtype=float)
    if r.shape != (6,):
        raise ValueError(f"r_dot_c must have shape (6,), got {r.shape}")
    return r[2:].copy()
