"""The trocar force loop of Krupa et al. (Eq. 5) as a component that any 4-DOF controller can wrap.

``TrocarCompliance(k, depth_estimator).tip_twist(f_xy, torque_xy, w_star)`` returns the tip twist
``M(d_hat) (k f_x, k f_y, W*)`` (Eqs. 3 and 5): the lateral trocar forces are servoed to zero with the apparent
damping ``k`` (m/(s N)) while the 4-DOF command ``W* = (d_dot, omega_x, omega_y, omega_z)`` is executed about the
incision point estimated at the depth ``d_hat`` (the estimator's ``update(f_xy, torque_xy, w_star)``; any of
:mod:`baselines.trocar.depth_estimation`). ``k = 0`` with a constant depth is the open-loop pivot (no force loop).
"""

from __future__ import annotations

import numpy as np

from surg_envs.geometry.trocar_kinematics import tip_twist_from_trocar_twist


class TrocarCompliance:
    """Eq. 5's force loop around a 4-DOF command; ``d_hat`` holds the latest depth estimate."""

    def __init__(self, k: float, depth_estimator):
        if not k >= 0:
            raise ValueError(f"k must be >= 0 (m/(s N)), got {k!r}")
        self.k = float(k)
        self.estimator = depth_estimator
        self.d_hat = float("nan")
        self._twist = np.zeros(6)

    def reset(self) -> None:
        self.estimator.reset()
        self.d_hat = float("nan")

    def tip_twist(self, f_xy, torque_xy, w_star) -> np.ndarray:
        """The 6-vector tip twist (m/s, rad/s) in F_c for the measured lateral force ``f_xy`` (N), torque
        ``torque_xy`` (N m) and the command ``w_star`` (4,)."""
        self.d_hat = float(self.estimator.update(f_xy, torque_xy, w_star))
        tw = self._twist
        tw[0] = self.k * f_xy[0]
        tw[1] = self.k * f_xy[1]
        tw[2:] = w_star
        return tip_twist_from_trocar_twist(tw, self.d_hat).copy()
